/// A radial pair potential whose only inputs are the distance r and the contact distance
/// D_ij = R_i + R_j (jax-md's `soft_sphere` style).
pub trait PairPotential: Copy + Send + Sync {
    /// V_ij(r); zero beyond contact.
    fn energy(&self, r: f64, d: f64) -> f64;
    /// U'(r) = dV_ij/dr; zero beyond contact.
    fn derivative(&self, r: f64, d: f64) -> f64;

    /// (V_ij, −U′(r)/r) from r², for a pair already known to overlap (r < D). The force on i
    /// is then (−U′/r)·(r_i − r_j). Override to save a square root or a division.
    #[inline(always)]
    fn energy_and_force_over_r(&self, r2: f64, d: f64) -> (f64, f64) {
        let r = r2.sqrt();
        (self.energy(r, d), -self.derivative(r, d) / r)
    }
}

/// V_ij(r) = (1 − r/D)² for r < D (units R_s = ζ = G = 1).
#[derive(Clone, Copy, Debug, Default)]
pub struct Harmonic;

impl PairPotential for Harmonic {
    #[inline(always)]
    fn energy_and_force_over_r(&self, r2: f64, d: f64) -> (f64, f64) {
        let r = r2.sqrt();
        let inv_d = 1.0 / d;
        let s = 1.0 - r * inv_d;
        (s * s, 2.0 * inv_d * s / r)
    }

    #[inline(always)]
    fn energy(&self, r: f64, d: f64) -> f64 {
        if r < d {
            let s = 1.0 - r / d;
            s * s
        } else {
            0.0
        }
    }

    #[inline(always)]
    fn derivative(&self, r: f64, d: f64) -> f64 {
        if r < d {
            -(2.0 / d) * (1.0 - r / d)
        } else {
            0.0
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derivative_matches_finite_difference() {
        let p = Harmonic;
        for &(r, d) in &[(1.5, 2.0), (2.1, 2.4), (0.3, 2.8)] {
            let h = 1e-6;
            let fd = (p.energy(r + h, d) - p.energy(r - h, d)) / (2.0 * h);
            assert!((fd - p.derivative(r, d)).abs() < 1e-8);
        }
        assert_eq!(p.energy(2.4, 2.4), 0.0);
        assert_eq!(p.derivative(3.0, 2.4), 0.0);
    }
}
