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

    /// Pair terms of many pairs at once: on entry `terms[k]` holds r², on return −U′(r)/r
    /// (zero beyond contact); `inv_d[k]` = 1/D of the pair. V_ij and the contacts are added to
    /// `acc`, pair k into lane k mod [`LANES`]: called on consecutive slices whose lengths are
    /// multiples of [`LANES`] (the last one excepted), the sums are those of one call on the
    /// whole, in a fixed order. The default calls `energy_and_force_over_r`; a potential may
    /// override it with a branch-free loop the compiler can vectorise.
    fn batch(&self, terms: &mut [f64], inv_d: &[f64], acc: &mut Lanes) {
        for (k, (t, &inv)) in terms.iter_mut().zip(inv_d).enumerate() {
            let d = 1.0 / inv;
            *t = if *t < d * d {
                let (v, f) = self.energy_and_force_over_r(*t, d);
                acc.e[k % LANES] += v;
                acc.c[k % LANES] += 1;
                f
            } else {
                0.0
            };
        }
    }
}

/// Lanes of the energy and contact sums of [`PairPotential::batch`].
pub const LANES: usize = 4;

#[derive(Clone, Copy, Debug, Default)]
pub struct Lanes {
    pub e: [f64; LANES],
    pub c: [u64; LANES],
}

impl Lanes {
    /// (Σ V_ij, contacts), the lanes added in a fixed pattern.
    pub fn total(&self) -> (f64, u64) {
        let e = &self.e;
        ((e[0] + e[1]) + (e[2] + e[3]), self.c.iter().sum())
    }
}

/// V_ij(r) = (1 − r/D)² for r < D (units R_s = ζ = G = 1).
#[derive(Clone, Copy, Debug, Default)]
pub struct Harmonic;

impl PairPotential for Harmonic {
    /// s = max(1 − r/D, 0), V = s², −U′/r = 2s/(D r): no branch, so the square roots and
    /// divisions of neighbouring pairs go through the vector unit together. Energies are summed
    /// in four lanes with a fixed pattern, so the result does not depend on threads.
    fn batch(&self, terms: &mut [f64], inv_d: &[f64], acc: &mut Lanes) {
        const W: usize = LANES;
        let (e, c) = (&mut acc.e, &mut acc.c);
        let n = terms.len().min(inv_d.len());
        let (head, tail) = terms[..n].split_at_mut(n - n % W);
        for (t, inv) in head.chunks_exact_mut(W).zip(inv_d.chunks_exact(W)) {
            // r² = 0 (coincident centres) would divide by zero; their force is along a zero
            // vector anyway. 1e-150 keeps the product of two such r normal.
            let r: [f64; W] = std::array::from_fn(|k| crate::max(t[k].sqrt(), 1e-150));
            // One division for two pairs: 1/r_a = r_b / (r_a r_b).
            let q: [f64; 2] = std::array::from_fn(|k| 1.0 / (r[k] * r[k + 2]));
            let inv_r = [r[2] * q[0], r[3] * q[1], r[0] * q[0], r[1] * q[1]];
            for k in 0..W {
                let s = crate::max(1.0 - r[k] * inv[k], 0.0);
                e[k] += s * s;
                c[k] += u64::from(s > 0.0);
                t[k] = 2.0 * inv[k] * s * inv_r[k];
            }
        }
        for (k, t) in tail.iter_mut().enumerate() {
            let inv = inv_d[n - n % W + k];
            let r = crate::max(t.sqrt(), 1e-300);
            let s = crate::max(1.0 - r * inv, 0.0);
            e[k] += s * s;
            c[k] += u64::from(s > 0.0);
            *t = 2.0 * inv * s / r;
        }
    }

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
