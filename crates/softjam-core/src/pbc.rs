use crate::Vector;

/// A periodic cubic box of side `l`, positions in [0, l)^d.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PeriodicBox<const D: usize> {
    l: f64,
    half: f64,
}

impl<const D: usize> PeriodicBox<D> {
    pub fn new(l: f64) -> Self {
        assert!(
            l > 0.0 && l.is_finite(),
            "box side must be positive and finite"
        );
        Self { l, half: 0.5 * l }
    }

    /// L/2.
    #[inline(always)]
    pub fn half_side(&self) -> f64 {
        self.half
    }

    pub fn side(&self) -> f64 {
        self.l
    }

    pub fn volume(&self) -> f64 {
        self.l.powi(D as i32)
    }

    /// Minimum image of one component. Valid for |dx| < 1.5 L, which holds for any two wrapped
    /// positions; written with comparisons because `f64::round` is a libm call on baseline
    /// x86-64, and as selects rather than branches, so that it compiles to masks the vector unit
    /// can do for all components at once. dx − L, dx + L or dx exactly (± 0 adds nothing).
    #[inline(always)]
    pub fn image1(&self, dx: f64) -> f64 {
        let up = if dx > self.half { self.l } else { 0.0 };
        let down = if dx < -self.half { self.l } else { 0.0 };
        (dx - up) + down
    }

    /// Minimum-image displacement a − b.
    #[inline(always)]
    pub fn delta(&self, a: &Vector<D>, b: &Vector<D>) -> Vector<D> {
        let mut d = [0.0; D];
        for k in 0..D {
            d[k] = self.image1(a[k] - b[k]);
        }
        d
    }

    /// Wraps one component into [0, L) and returns how many box sides were crossed
    /// (positive for crossing the upper face). Handles any finite value.
    #[inline(always)]
    pub fn wrap1(&self, x: f64) -> (f64, i32) {
        if (0.0..self.l).contains(&x) {
            return (x, 0);
        }
        let n = (x / self.l).floor();
        let mut y = x - n * self.l;
        let mut n = n as i32;
        // x slightly below 0 can round up to exactly L.
        if y >= self.l {
            y -= self.l;
            n += 1;
        }
        if y < 0.0 {
            y = 0.0;
        }
        (y, n)
    }

    pub fn wrap(&self, x: &Vector<D>) -> (Vector<D>, [i32; D]) {
        let mut y = [0.0; D];
        let mut img = [0; D];
        for k in 0..D {
            (y[k], img[k]) = self.wrap1(x[k]);
        }
        (y, img)
    }

    /// Unwrapped position x + img·L.
    pub fn unwrap(&self, x: &Vector<D>, img: &[i32; D]) -> Vector<D> {
        let mut y = [0.0; D];
        for k in 0..D {
            y[k] = x[k] + f64::from(img[k]) * self.l;
        }
        y
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn minimum_image_is_shortest() {
        let b = PeriodicBox::<2>::new(10.0);
        let d = b.delta(&[9.5, 0.2], &[0.5, 9.9]);
        assert!((d[0] + 1.0).abs() < 1e-12 && (d[1] - 0.3).abs() < 1e-12);
    }

    #[test]
    fn wrap_counts_images_and_unwraps_back() {
        let b = PeriodicBox::<3>::new(4.0);
        for &x in &[-9.3, -4.0, -1e-300, 0.0, 3.999, 4.0, 17.5] {
            let (y, n) = b.wrap1(x);
            assert!((0.0..4.0).contains(&y), "{x} -> {y}");
            assert!((y + f64::from(n) * 4.0 - x).abs() < 1e-12, "{x}");
        }
    }
}
