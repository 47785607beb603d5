//! A bound on the spectral radius of the Hessian from the current contacts, for the
//! stabilized integrator's stage count.

use crate::{PeriodicBox, Vector, VerletList};
use rayon::prelude::*;
use std::sync::atomic::{AtomicU64, Ordering::Relaxed};

/// Holders per parallel task.
const HOLDERS: usize = 4096;

/// Fixed-point scale of the per-particle sums: integer adds are associative, so the sums (and
/// the bound) are the same for any number of threads and any order of the pairs.
const SCALE: f64 = 4_294_967_296.0; // 2^32

/// ρ(H) ≤ max_i Σ_j 4/D_ij² over the contacts j of i (r_ij < D_ij).
///
/// Why this bounds the largest eigenvalue of H: each contact adds (e_i − e_j)(e_i − e_j)ᵀ ⊗ B_ij
/// with B_ij = (2/D²) r̂r̂ᵀ + (U′/r)(I − r̂r̂ᵀ), and U′ < 0 in contact, so dropping the
/// tangential part can only raise the eigenvalues; Gershgorin on what is left gives row sums
/// Σ_j 2 · 2/D_ij². The negative eigenvalues of H (unstable directions of the flow itself) do
/// not limit an explicit method's stability; the error control takes care of them. Each term is
/// rounded up to a multiple of 2^−32, so the result is still a bound.
pub fn stiffness_bound<const D: usize>(
    pos: &[Vector<D>],
    radii: &[f64],
    list: &VerletList<D>,
    bx: &PeriodicBox<D>,
) -> f64 {
    let n = pos.len();
    let sums: Vec<AtomicU64> = (0..n).into_par_iter().map(|_| AtomicU64::new(0)).collect();
    (0..n.div_ceil(HOLDERS)).into_par_iter().for_each(|c| {
        for i in c * HOLDERS..((c + 1) * HOLDERS).min(n) {
            for &j in list.half_neighbours(i) {
                let j = j as usize;
                let d = bx.delta(&pos[i], &pos[j]);
                let r2 = crate::dot(&d, &d);
                let dij = radii[i] + radii[j];
                if r2 < dij * dij {
                    let q = (4.0 / (dij * dij) * SCALE).ceil() as u64;
                    sums[i].fetch_add(q, Relaxed);
                    sums[j].fetch_add(q, Relaxed);
                }
            }
        }
    });
    let max = sums.par_iter().map(|s| s.load(Relaxed)).max().unwrap_or(0);
    max as f64 / SCALE
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A particle touching k others of the same size has the bound k · 4/D², whatever the
    /// positions of the others, and pairs farther than D add nothing.
    #[test]
    fn counts_contacts_of_the_most_loaded_particle() {
        let bx = PeriodicBox::<2>::new(40.0);
        // A centre touching three at distance 1.5 (D = 2), and a far pair at distance 2.1.
        let pos = vec![
            [10.0, 10.0],
            [11.5, 10.0],
            [10.0, 11.5],
            [8.5, 10.0],
            [30.0, 30.0],
            [32.1, 30.0],
        ];
        let radii = vec![1.0; 6];
        let mut list = VerletList::new(0.5);
        list.build(&pos, &radii, &bx).expect("list");
        assert_eq!(stiffness_bound(&pos, &radii, &list, &bx), 3.0);
        let mut far = pos.clone();
        far[1] = [12.5, 10.0];
        list.build(&far, &radii, &bx).expect("list");
        assert_eq!(stiffness_bound(&far, &radii, &list, &bx), 2.0);
    }
}
