//! The one pair-sum kernel and the per-particle fields built on it: F_i, V_i and dV_i/dt.

use crate::neighbour::SECOND;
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

/// 1/D_ij for every pair of the half list, in pair-id order; recomputed after each list build
/// so the force pass needs no division by D.
pub fn pair_inverse_diameters<const D: usize>(
    radii: &[f64],
    list: &VerletList<D>,
    out: &mut Vec<f64>,
) {
    crate::fill_exact(out, list.half_pairs(), 0.0);
    let n = radii.len();
    for_each_chunk_of_pairs(list, n, out, |c, piece| {
        let mut k = 0;
        for i in c * CHUNK..((c + 1) * CHUNK).min(n) {
            for &j in list.half_neighbours(i) {
                piece[k] = 1.0 / (radii[i] + radii[j as usize]);
                k += 1;
            }
        }
    });
}

/// Runs `f(chunk, pair slice)` in parallel over chunks of particles, each with the part of a
/// per-pair buffer that holds its half rows.
fn for_each_chunk_of_pairs<const D: usize, T, R, F>(
    list: &VerletList<D>,
    n: usize,
    buf: &mut [T],
    f: F,
) -> Vec<R>
where
    T: Send,
    R: Send,
    F: Fn(usize, &mut [T]) -> R + Sync,
{
    split_by_chunk(list, n, buf)
        .into_iter()
        .enumerate()
        .collect::<Vec<_>>()
        .into_par_iter()
        .map(|(c, p)| f(c, p))
        .collect()
}

/// The per-pair buffer cut at the half-row boundaries of each chunk of particles.
fn split_by_chunk<'a, const D: usize, T>(
    list: &VerletList<D>,
    n: usize,
    buf: &'a mut [T],
) -> Vec<&'a mut [T]> {
    let chunks = n.div_ceil(CHUNK);
    let mut pieces = Vec::with_capacity(chunks);
    let mut rest = buf;
    for c in 0..chunks {
        let (lo, hi) = (
            list.half_offset(c * CHUNK),
            list.half_offset(((c + 1) * CHUNK).min(n)),
        );
        let (head, tail) = rest.split_at_mut(hi - lo);
        pieces.push(head);
        rest = tail;
    }
    pieces
}

/// Scratch buffers of the force pass, one entry per half-list pair; kept between steps so the
/// step loop does not allocate.
#[derive(Clone, Debug, Default)]
pub struct PairScratch<const D: usize> {
    terms: Vec<f64>,
    vectors: Vec<Vector<D>>,
}

impl<const D: usize> PairScratch<D> {
    pub fn bytes(&self) -> usize {
        self.terms.capacity() * 8 + self.vectors.capacity() * 8 * D
    }
}

/// Computes F_i = Σ_j F_ij for every particle over the Verlet list, with the system sums.
/// Pass 1 works once per unordered pair (i < j): the minimum-image vector, the pair term
/// −U′/r (a batch the compiler vectorises), and the pair force on i. Pass 2 gathers per
/// particle: + the pairs of its own half row, − the pairs where it is the second particle.
/// Both passes have a fixed order. `inv_d` comes from [`pair_inverse_diameters`].
pub fn force_pass<const D: usize, P: PairPotential>(
    pot: &P,
    pos: &[Vector<D>],
    list: &VerletList<D>,
    inv_d: &[f64],
    bx: &PeriodicBox<D>,
    forces: &mut [Vector<D>],
    scratch: &mut PairScratch<D>,
) -> ForceSums {
    let n = pos.len();
    let m = list.half_pairs();
    crate::fill_exact(&mut scratch.terms, m, 0.0);
    crate::fill_exact(&mut scratch.vectors, m, [0.0; D]);
    let terms = split_by_chunk(list, n, &mut scratch.terms);
    let vectors = split_by_chunk(list, n, &mut scratch.vectors);
    let pair_sums: Vec<(f64, u64)> = terms
        .into_par_iter()
        .zip(vectors)
        .enumerate()
        .map(|(c, (w, v))| {
            // One flat loop over the chunk's pairs: no per-particle inner loop whose varying
            // length the branch predictor would miss.
            let lo = list.half_offset(c * CHUNK);
            let (firsts, seconds) = (
                &list.pair_firsts()[lo..lo + w.len()],
                &list.pair_seconds()[lo..lo + w.len()],
            );
            for (k, (&i, &j)) in firsts.iter().zip(seconds).enumerate() {
                let d = bx.delta(&pos[i as usize], &pos[j as usize]);
                w[k] = crate::dot(&d, &d);
                v[k] = d;
            }
            let sums = pot.batch(w, &inv_d[lo..lo + w.len()]);
            for (vk, &wk) in v.iter_mut().zip(w.iter()) {
                for a in 0..D {
                    vk[a] *= wk;
                }
            }
            sums
        })
        .collect();
    let pair_force: &[Vector<D>] = &scratch.vectors;
    let particle_sums: Vec<(f64, f64)> = forces
        .par_chunks_mut(CHUNK)
        .enumerate()
        .map(|(c, out)| {
            let (mut f2sum, mut f2max) = (0.0f64, 0.0f64);
            for (k, f) in out.iter_mut().enumerate() {
                let i = c * CHUNK + k;
                let mut fi = [0.0; D];
                for &p in list.signed_pairs(i) {
                    // ±1 without a branch; multiplying by ±1 is exact.
                    let sign = 1.0 - 2.0 * f64::from(p >> 31);
                    let q = &pair_force[(p & !SECOND) as usize];
                    for a in 0..D {
                        fi[a] += sign * q[a];
                    }
                }
                *f = fi;
                let f2 = crate::dot(&fi, &fi);
                f2sum += f2;
                f2max = f2max.max(f2);
            }
            (f2sum, f2max)
        })
        .collect();
    let mut s = ForceSums::default();
    for &(e, c) in &pair_sums {
        s.energy += e;
        s.contacts += 2 * c;
    }
    for &(f2, m) in &particle_sums {
        s.force2 += f2;
        s.force2_max = s.force2_max.max(m);
    }
    s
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
            for j in list.neighbours(i) {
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
            for j in list.neighbours(i) {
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
pub fn energy_brute_force<const D: usize, P: PairPotential>(
    pot: &P,
    pos: &[Vector<D>],
    radii: &[f64],
    bx: &PeriodicBox<D>,
) -> f64 {
    let mut e = 0.0;
    for i in 0..pos.len() {
        for j in i + 1..pos.len() {
            let d = bx.delta(&pos[i], &pos[j]);
            e += pot.energy(crate::dot(&d, &d).sqrt(), radii[i] + radii[j]);
        }
    }
    e
}
