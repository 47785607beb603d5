//! The one pair-sum kernel and the per-particle fields built on it: F_i, V_i and dV_i/dt.

use crate::{PairPotential, PeriodicBox, Vector, VerletList};
use rayon::prelude::*;

/// Particles per parallel work item. Partial sums are formed per chunk and added in chunk
/// order, so reductions do not depend on the number of threads.
pub const CHUNK: usize = 1024;

/// Whole-system sums from one force pass.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ForceSums {
    /// Σ_i V_i = Σ_pairs V_ij.
    pub energy: f64,
    /// Σ_i |F_i|².
    pub force2: f64,
    /// max_i |F_i|².
    pub force2_max: f64,
    /// Number of ordered overlapping pairs (twice the number of contacts).
    pub contacts: u64,
}

impl ForceSums {
    fn add(mut self, o: &ForceSums) -> Self {
        self.energy += o.energy;
        self.force2 += o.force2;
        self.force2_max = self.force2_max.max(o.force2_max);
        self.contacts += o.contacts;
        self
    }
}

/// Computes F_i = Σ_j F_ij for every particle over the Verlet list, with the system sums.
pub fn force_pass<const D: usize, P: PairPotential>(
    pot: &P,
    pos: &[Vector<D>],
    radii: &[f64],
    list: &VerletList<D>,
    bx: &PeriodicBox<D>,
    forces: &mut [Vector<D>],
) -> ForceSums {
    let partials: Vec<ForceSums> = forces
        .par_chunks_mut(CHUNK)
        .enumerate()
        .map(|(c, out)| {
            let mut s = ForceSums::default();
            let mut e2 = 0.0; // Σ over ordered pairs, halved at the end
            for (k, f) in out.iter_mut().enumerate() {
                let i = c * CHUNK + k;
                let xi = pos[i];
                let ri = radii[i];
                let mut fi = [0.0; D];
                for &j in list.neighbours(i) {
                    let j = j as usize;
                    let d = bx.delta(&xi, &pos[j]);
                    let r2 = crate::dot(&d, &d);
                    let dij = ri + radii[j];
                    if r2 < dij * dij {
                        let (e, f_over_r) = pot.energy_and_force_over_r(r2, dij);
                        e2 += e;
                        s.contacts += 1;
                        for k in 0..D {
                            fi[k] += f_over_r * d[k];
                        }
                    }
                }
                *f = fi;
                let f2 = crate::dot(&fi, &fi);
                s.force2 += f2;
                s.force2_max = s.force2_max.max(f2);
            }
            s.energy = 0.5 * e2;
            s
        })
        .collect();
    partials.iter().fold(ForceSums::default(), |a, b| a.add(b))
}

/// V_i = ½ Σ_j V_ij for every particle.
pub fn particle_energies<const D: usize, P: PairPotential>(
    pot: &P,
    pos: &[Vector<D>],
    radii: &[f64],
    list: &VerletList<D>,
    bx: &PeriodicBox<D>,
) -> Vec<f64> {
    (0..pos.len())
        .into_par_iter()
        .map(|i| {
            let mut e = 0.0;
            for &j in list.neighbours(i) {
                let d = bx.delta(&pos[i], &pos[j as usize]);
                e += pot.energy(crate::dot(&d, &d).sqrt(), radii[i] + radii[j as usize]);
            }
            0.5 * e
        })
        .collect()
}

/// dV_i/dt = ½ Σ_j U′(r_ij) r̂_ij·(v_i − v_j), exact from one frame (MODEL.md, "Observables").
pub fn energy_rates<const D: usize, P: PairPotential>(
    pot: &P,
    pos: &[Vector<D>],
    vel: &[Vector<D>],
    radii: &[f64],
    list: &VerletList<D>,
    bx: &PeriodicBox<D>,
) -> Vec<f64> {
    (0..pos.len())
        .into_par_iter()
        .map(|i| {
            let mut s = 0.0;
            for &j in list.neighbours(i) {
                let j = j as usize;
                let d = bx.delta(&pos[i], &pos[j]);
                let r = crate::dot(&d, &d).sqrt();
                let du = pot.derivative(r, radii[i] + radii[j]);
                if du != 0.0 {
                    let mut dv = [0.0; D];
                    for k in 0..D {
                        dv[k] = vel[i][k] - vel[j][k];
                    }
                    s += du * crate::dot(&d, &dv) / r;
                }
            }
            0.5 * s
        })
        .collect()
}

/// Total energy Σ_pairs V_ij by brute force over all pairs: the reference for tests.
pub fn energy_brute_force<const D: usize, P: PairPotential>(pot: &P, pos: &[Vector<D>], radii: &[f64], bx: &PeriodicBox<D>) -> f64 {
    let mut e = 0.0;
    for i in 0..pos.len() {
        for j in i + 1..pos.len() {
            let d = bx.delta(&pos[i], &pos[j]);
            e += pot.energy(crate::dot(&d, &d).sqrt(), radii[i] + radii[j]);
        }
    }
    e
}
