//! Galilean-invariant drag, the overdamped limit of dissipative particle dynamics (Groot &
//! Warren, J. Chem. Phys. 107, 4423 (1997)): instead of v_i = F_i/ζ the velocities solve
//!
//!   Σ_j ζ w(r_ij) r̂_ij r̂_ijᵀ (v_i − v_j) + ζ₀ v_i = F_i,
//!
//! a sparse symmetric positive semi-definite system A v = F over the pairs within range. It is
//! solved every force evaluation by conjugate gradients, matrix-free over the neighbour list.
//!
//! With ζ₀ = 0 the matrix is singular: uniform translations, particles with no contact, and
//! relative motions tangential to every contact cost nothing. The right-hand side is
//! compatible (F is a sum of central pair forces, so it lies in the range of A), and CG started
//! from v = 0 stays in that range, so it converges to the minimum-norm solution: no velocity in
//! any direction the drag does not fix, and zero mean velocity (which is also imposed at the
//! end against round-off). A warm start from the last velocities would carry their null-space
//! part along, and a block preconditioner would add some, so ζ₀ = 0 runs plain CG from zero.
//! With ζ₀ > 0 the matrix is definite: CG starts from the previous velocities and is
//! preconditioned by the inverse of each particle's D×D diagonal block.
//!
//! Every reduction is summed per chunk of [`CHUNK`] particles and then over chunks in order,
//! so the velocities are the same bits for any number of threads.

use rayon::prelude::*;
use softjam_core::fields::CHUNK;
use softjam_core::{PeriodicBox, Vector, VerletList};

/// The weight w(r) of a pair at distance r with contact distance D = R_i + R_j.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Weight {
    /// w = 1 for r < D, 0 beyond: the drag acts between particles in contact, as in Durian's
    /// bubble model of foams. The relative normal velocity of a pair is then F/(ζ w) ∝ the
    /// overlap, so it vanishes continuously as a contact opens.
    Contact,
    /// w = (1 − r/D)² for r < D: Groot & Warren's form with the cut-off of the conservative
    /// force. The normal velocity of a pair then grows like 1/overlap as a contact opens (the
    /// force falls linearly, the drag quadratically), so it needs ζ₀ > 0 to stay finite.
    GrootWarren,
}

/// What the solver needs of the run configuration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Params {
    pub zeta: f64,
    pub zeta0: f64,
    pub weight: Weight,
    /// Stop when |F − A v| ≤ tolerance · |F|.
    pub tolerance: f64,
    pub max_iterations: u32,
}

/// The outcome of one solve.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Solve {
    pub iterations: u32,
    /// |F − A v| / |F| at the end (0 when F = 0).
    pub residual: f64,
    pub converged: bool,
}

/// The solver's buffers, kept between steps so that a step does not allocate.
#[derive(Clone, Debug, Default)]
pub struct Solver<const D: usize> {
    /// The list generation the rows below were made for.
    generation: u64,
    /// Full rows over the half list: row i holds every pair id with i as first or second.
    row_start: Vec<u32>,
    row_pair: Vec<u32>,
    row_other: Vec<u32>,
    /// Per half pair: ζ w / r² and the minimum-image x_first − x_second, so that the pair's
    /// block is coef · δ δᵀ.
    coef: Vec<f64>,
    delta: Vec<Vector<D>>,
    /// Inverse diagonal blocks (ζ₀ > 0).
    inv_block: Vec<[[f64; D]; D]>,
    r: Vec<Vector<D>>,
    z: Vec<Vector<D>>,
    p: Vec<Vector<D>>,
    q: Vec<Vector<D>>,
}

impl<const D: usize> Solver<D> {
    pub fn bytes(&self) -> usize {
        4 * (self.row_start.capacity() + self.row_pair.capacity() + self.row_other.capacity())
            + 8 * self.coef.capacity()
            + 8 * D * self.delta.capacity()
            + 8 * D * D * self.inv_block.capacity()
            + 8 * D
                * (self.r.capacity() + self.z.capacity() + self.p.capacity() + self.q.capacity())
    }

    /// Solves A v = f for the configuration (`pos`, `radii`) over the pairs of `list`; `v`
    /// holds the starting guess on entry (ignored when ζ₀ = 0) and the solution on return.
    #[allow(clippy::too_many_arguments)]
    pub fn solve(
        &mut self,
        params: &Params,
        pos: &[Vector<D>],
        radii: &[f64],
        list: &VerletList<D>,
        bx: &PeriodicBox<D>,
        f: &[Vector<D>],
        v: &mut [Vector<D>],
    ) -> Solve {
        let n = pos.len();
        self.rows(list, n);
        self.pair_blocks(params, pos, radii, list, bx);
        let precondition = params.zeta0 > 0.0;
        if precondition {
            self.blocks(params.zeta0, n);
        }
        for b in [&mut self.r, &mut self.z, &mut self.p, &mut self.q] {
            b.resize(n, [0.0; D]);
        }
        let b_norm = dot(f, f).sqrt();
        if b_norm == 0.0 {
            v.iter_mut().for_each(|x| *x = [0.0; D]);
            return Solve {
                iterations: 0,
                residual: 0.0,
                converged: true,
            };
        }
        if !precondition {
            v.iter_mut().for_each(|x| *x = [0.0; D]);
        }
        // r = f − A v
        self.apply(params.zeta0, v);
        self.r
            .par_iter_mut()
            .zip(f.par_iter())
            .zip(self.q.par_iter())
            .for_each(|((r, f), q)| {
                for a in 0..D {
                    r[a] = f[a] - q[a];
                }
            });
        let mut rr = dot(&self.r, &self.r);
        let goal = params.tolerance * b_norm;
        let mut rz = self.precondition(precondition);
        self.p.clone_from(&self.z);
        let mut iterations = 0;
        while rr.sqrt() > goal && iterations < params.max_iterations {
            iterations += 1;
            let p = std::mem::take(&mut self.p);
            self.apply(params.zeta0, &p);
            self.p = p;
            let pq = dot(&self.p, &self.q);
            if !(pq > 0.0) {
                // No direction of descent left (round-off in a singular system).
                break;
            }
            let alpha = rz / pq;
            rr = update(v, &mut self.r, &self.p, &self.q, alpha);
            if rr.sqrt() <= goal {
                break;
            }
            let rz_new = self.precondition(precondition);
            let beta = rz_new / rz;
            rz = rz_new;
            self.p
                .par_iter_mut()
                .zip(self.z.par_iter())
                .for_each(|(p, z)| {
                    for a in 0..D {
                        p[a] = z[a] + beta * p[a];
                    }
                });
        }
        if !precondition {
            remove_mean(v);
        }
        let residual = rr.sqrt() / b_norm;
        Solve {
            iterations,
            residual,
            converged: residual <= params.tolerance,
        }
    }

    /// The full rows of the current list build (once per build).
    fn rows(&mut self, list: &VerletList<D>, n: usize) {
        if self.generation == list.generation() && self.row_start.len() == n + 1 {
            return;
        }
        let (first, second) = (list.pair_firsts(), list.pair_seconds());
        let mut start = vec![0u32; n + 1];
        for (&a, &b) in first.iter().zip(second) {
            start[a as usize + 1] += 1;
            start[b as usize + 1] += 1;
        }
        for i in 0..n {
            start[i + 1] += start[i];
        }
        let mut fill = start.clone();
        let m = 2 * first.len();
        self.row_pair.resize(m, 0);
        self.row_other.resize(m, 0);
        for (k, (&a, &b)) in first.iter().zip(second).enumerate() {
            for (i, j) in [(a, b), (b, a)] {
                let at = fill[i as usize] as usize;
                self.row_pair[at] = k as u32;
                self.row_other[at] = j;
                fill[i as usize] += 1;
            }
        }
        self.row_start = start;
        self.generation = list.generation();
    }

    /// ζ w / r² and δ of every pair at the current positions.
    fn pair_blocks(
        &mut self,
        params: &Params,
        pos: &[Vector<D>],
        radii: &[f64],
        list: &VerletList<D>,
        bx: &PeriodicBox<D>,
    ) {
        let (first, second) = (list.pair_firsts(), list.pair_seconds());
        let m = first.len();
        self.coef.resize(m, 0.0);
        self.delta.resize(m, [0.0; D]);
        let (zeta, weight) = (params.zeta, params.weight);
        self.coef
            .par_iter_mut()
            .zip(self.delta.par_iter_mut())
            .enumerate()
            .for_each(|(k, (c, d))| {
                let (i, j) = (first[k] as usize, second[k] as usize);
                *d = bx.delta(&pos[i], &pos[j]);
                let r2: f64 = d.iter().map(|x| x * x).sum();
                let contact = radii[i] + radii[j];
                *c = if r2 < contact * contact && r2 > 0.0 {
                    let w = match weight {
                        Weight::Contact => 1.0,
                        Weight::GrootWarren => {
                            let s = 1.0 - r2.sqrt() / contact;
                            s * s
                        }
                    };
                    zeta * w / r2
                } else {
                    0.0
                };
            });
    }

    /// Inverse of each particle's diagonal block ζ₀ I + Σ_j coef δδᵀ.
    fn blocks(&mut self, zeta0: f64, n: usize) {
        self.inv_block.resize(n, [[0.0; D]; D]);
        let (start, pair) = (&self.row_start, &self.row_pair);
        let (coef, delta) = (&self.coef, &self.delta);
        self.inv_block
            .par_iter_mut()
            .enumerate()
            .for_each(|(i, out)| {
                let mut b = [[0.0; D]; D];
                for a in 0..D {
                    b[a][a] = zeta0;
                }
                for e in start[i] as usize..start[i + 1] as usize {
                    let k = pair[e] as usize;
                    let (c, d) = (coef[k], &delta[k]);
                    for a in 0..D {
                        for b2 in 0..D {
                            b[a][b2] += c * d[a] * d[b2];
                        }
                    }
                }
                *out = invert(&b);
            });
    }

    /// q = A x, a row per particle (a gather, so no two threads write the same element).
    fn apply(&mut self, zeta0: f64, x: &[Vector<D>]) {
        let (start, pair, other) = (&self.row_start, &self.row_pair, &self.row_other);
        let (coef, delta) = (&self.coef, &self.delta);
        self.q.par_iter_mut().enumerate().for_each(|(i, y)| {
            let xi = &x[i];
            let mut acc = [0.0; D];
            for a in 0..D {
                acc[a] = zeta0 * xi[a];
            }
            for e in start[i] as usize..start[i + 1] as usize {
                let k = pair[e] as usize;
                let c = coef[k];
                if c == 0.0 {
                    continue;
                }
                let (d, xj) = (&delta[k], &x[other[e] as usize]);
                let mut proj = 0.0;
                for a in 0..D {
                    proj += (xi[a] - xj[a]) * d[a];
                }
                let s = c * proj;
                for a in 0..D {
                    acc[a] += s * d[a];
                }
            }
            *y = acc;
        });
    }

    /// z = M⁻¹ r (or z = r without preconditioning); returns r·z.
    fn precondition(&mut self, blocks: bool) -> f64 {
        if !blocks {
            self.z.clone_from(&self.r);
            return dot(&self.r, &self.r);
        }
        let inv = &self.inv_block;
        self.z
            .par_chunks_mut(CHUNK)
            .zip(self.r.par_chunks(CHUNK))
            .enumerate()
            .map(|(c, (zs, rs))| {
                let mut s = 0.0;
                for (q, (z, r)) in zs.iter_mut().zip(rs).enumerate() {
                    let m = &inv[c * CHUNK + q];
                    for a in 0..D {
                        let mut acc = 0.0;
                        for b in 0..D {
                            acc += m[a][b] * r[b];
                        }
                        z[a] = acc;
                        s += r[a] * acc;
                    }
                }
                s
            })
            .collect::<Vec<f64>>()
            .into_iter()
            .sum()
    }

    /// A x for a caller's x (tests, and the residual check of a run).
    pub fn multiply(&mut self, zeta0: f64, x: &[Vector<D>]) -> Vec<Vector<D>> {
        self.q.resize(x.len(), [0.0; D]);
        self.apply(zeta0, x);
        self.q.clone()
    }
}

/// x·y summed per chunk, then over chunks in order.
fn dot<const D: usize>(x: &[Vector<D>], y: &[Vector<D>]) -> f64 {
    x.par_chunks(CHUNK)
        .zip(y.par_chunks(CHUNK))
        .map(|(a, b)| {
            let mut s = 0.0;
            for (u, w) in a.iter().zip(b) {
                for k in 0..D {
                    s += u[k] * w[k];
                }
            }
            s
        })
        .collect::<Vec<f64>>()
        .into_iter()
        .sum()
}

/// v += α p, r −= α q; returns |r|².
fn update<const D: usize>(
    v: &mut [Vector<D>],
    r: &mut [Vector<D>],
    p: &[Vector<D>],
    q: &[Vector<D>],
    alpha: f64,
) -> f64 {
    v.par_chunks_mut(CHUNK)
        .zip(r.par_chunks_mut(CHUNK))
        .zip(p.par_chunks(CHUNK))
        .zip(q.par_chunks(CHUNK))
        .map(|(((vs, rs), ps), qs)| {
            let mut s = 0.0;
            for (((v, r), p), q) in vs.iter_mut().zip(rs.iter_mut()).zip(ps).zip(qs) {
                for a in 0..D {
                    v[a] += alpha * p[a];
                    r[a] -= alpha * q[a];
                    s += r[a] * r[a];
                }
            }
            s
        })
        .collect::<Vec<f64>>()
        .into_iter()
        .sum()
}

fn remove_mean<const D: usize>(v: &mut [Vector<D>]) {
    if v.is_empty() {
        return;
    }
    let sums: Vec<Vector<D>> = v
        .par_chunks(CHUNK)
        .map(|c| {
            let mut s = [0.0; D];
            for x in c {
                for a in 0..D {
                    s[a] += x[a];
                }
            }
            s
        })
        .collect();
    let mut mean = [0.0; D];
    for s in &sums {
        for a in 0..D {
            mean[a] += s[a];
        }
    }
    let n = v.len() as f64;
    for m in &mut mean {
        *m /= n;
    }
    v.par_iter_mut().for_each(|x| {
        for a in 0..D {
            x[a] -= mean[a];
        }
    });
}

/// Inverse of a small symmetric positive-definite matrix (d = 1, 2, 3), by cofactors.
fn invert<const D: usize>(m: &[[f64; D]; D]) -> [[f64; D]; D] {
    let mut out = [[0.0; D]; D];
    match D {
        1 => out[0][0] = 1.0 / m[0][0],
        2 => {
            let det = m[0][0] * m[1][1] - m[0][1] * m[1][0];
            out[0][0] = m[1][1] / det;
            out[1][1] = m[0][0] / det;
            out[0][1] = -m[0][1] / det;
            out[1][0] = -m[1][0] / det;
        }
        3 => {
            let c = |a: usize, b: usize| {
                let (a1, a2) = ((a + 1) % 3, (a + 2) % 3);
                let (b1, b2) = ((b + 1) % 3, (b + 2) % 3);
                m[a1][b1] * m[a2][b2] - m[a1][b2] * m[a2][b1]
            };
            let det = m[0][0] * c(0, 0) + m[0][1] * c(0, 1) + m[0][2] * c(0, 2);
            for a in 0..3 {
                for b in 0..3 {
                    out[b][a] = c(a, b) / det;
                }
            }
        }
        _ => unreachable!("d is 2 or 3"),
    }
    out
}

#[cfg(test)]
mod tests {
    use super::invert;

    #[test]
    fn the_inverse_of_a_block_times_the_block_is_the_identity() {
        let m = [[4.0, 1.0, 0.5], [1.0, 3.0, 0.25], [0.5, 0.25, 2.0]];
        let inv = invert(&m);
        for a in 0..3 {
            for b in 0..3 {
                let s: f64 = (0..3).map(|k| m[a][k] * inv[k][b]).sum();
                let want = if a == b { 1.0 } else { 0.0 };
                assert!((s - want).abs() < 1e-14, "({a},{b}) = {s}");
            }
        }
        let m2 = [[2.0, -0.5], [-0.5, 1.0]];
        let inv2 = invert(&m2);
        let s: f64 = m2[0][0] * inv2[0][1] + m2[0][1] * inv2[1][1];
        assert!(s.abs() < 1e-15);
    }
}
