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
use softjam_core::{split_lengths, PeriodicBox, Vector, VerletList};

/// The weight w(r) of a pair at distance r with contact distance D = R_i + R_j.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Weight {
    /// w = 1 for r < r_c, 0 beyond: with r_c = D the drag acts between particles in contact,
    /// as in Durian's bubble model of foams. The relative normal velocity of a pair is then
    /// F/(ζ w) ∝ the overlap, so it vanishes continuously as a contact opens.
    Contact,
    /// w = (1 − r/r_c)² for r < r_c: Groot & Warren's form; with r_c = D, the cut-off of the
    /// conservative force, the normal velocity of a pair grows like 1/overlap as a contact
    /// opens (the force falls linearly, the drag quadratically), so it needs ζ₀ > 0.
    GrootWarren,
}

/// What the solver needs of the run configuration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Params {
    pub zeta: f64,
    pub zeta0: f64,
    pub weight: Weight,
    /// The drag's cut-off beyond contact: pairs with r < r_c = D + range (D = R_i + R_j).
    /// The neighbour list must hold every such pair ([`crate::System::set_drag`] sees to it).
    pub range: f64,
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
    /// |F − A v₀| / |F| of the starting guess v₀ (the last velocities, or 0): how much the
    /// warm start saved.
    pub start_residual: f64,
    pub converged: bool,
}

impl Solve {
    /// No solve yet: what [`Solve::and`] starts from.
    pub fn none() -> Solve {
        Solve {
            iterations: 0,
            residual: 0.0,
            start_residual: 0.0,
            converged: true,
        }
    }

    /// Two solves as one: iterations added, the larger residual (final and start), both
    /// converged.
    pub fn and(self, other: Solve) -> Solve {
        // The larger, and NaN once either is NaN.
        let larger = |a: f64, b: f64| if b > a || b.is_nan() { b } else { a };
        Solve {
            iterations: self.iterations.saturating_add(other.iterations),
            residual: larger(self.residual, other.residual),
            start_residual: larger(self.start_residual, other.start_residual),
            converged: self.converged && other.converged,
        }
    }
}

/// The solver's buffers, kept between steps so that a step does not allocate.
#[derive(Clone, Debug, Default)]
pub struct Solver<const D: usize> {
    /// The list generation the rows below were made for.
    generation: u64,
    /// Full rows over the half list: row i holds every partner of i, first or second.
    row_start: Vec<u32>,
    row_other: Vec<u32>,
    /// Per solve, the pairs in contact moved to the front of each row: row i's contacts are
    /// `row_start[i] .. row_start[i] + contacts[i]`, with partner `contact_j` and
    /// g = √(ζ w) δ/r, so that the pair's block is g gᵀ. Compacting them once per solve takes
    /// the pairs out of contact (most of the list in d = 2) and the indirection through pair
    /// ids out of every iteration's product; the sign of δ drops out of g gᵀ.
    contacts: Vec<u32>,
    contact_j: Vec<u32>,
    contact_g: Vec<Vector<D>>,
    /// Inverse diagonal blocks (ζ₀ > 0).
    inv_block: Vec<[[f64; D]; D]>,
    r: Vec<Vector<D>>,
    z: Vec<Vector<D>>,
    p: Vec<Vector<D>>,
    q: Vec<Vector<D>>,
}

impl<const D: usize> Solver<D> {
    pub fn bytes(&self) -> usize {
        4 * (self.row_start.capacity()
            + self.row_other.capacity()
            + self.contacts.capacity()
            + self.contact_j.capacity())
            + 8 * D * self.contact_g.capacity()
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
        let precondition = params.zeta0 > 0.0;
        self.contact_rows(params, pos, radii, bx);
        for b in [&mut self.r, &mut self.z, &mut self.p, &mut self.q] {
            b.resize(n, [0.0; D]);
        }
        let b_norm = dot(f, f).sqrt();
        if b_norm == 0.0 {
            v.iter_mut().for_each(|x| *x = [0.0; D]);
            return Solve::none();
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
        let goal = params.tolerance * b_norm;
        let (mut rr, mut rz) = self.precondition(precondition);
        let start_residual = rr.sqrt() / b_norm;
        if precondition {
            self.p.clone_from(&self.z);
        } else {
            self.p.clone_from(&self.r);
        }
        let mut iterations = 0;
        while rr.sqrt() > goal && iterations < params.max_iterations {
            iterations += 1;
            let p = std::mem::take(&mut self.p);
            let pq = self.apply(params.zeta0, &p);
            self.p = p;
            if !(pq > 0.0) {
                // No direction of descent left (round-off in a singular system).
                break;
            }
            let alpha = rz / pq;
            let (rr_new, rz_new) = self.update(v, alpha, precondition);
            rr = rr_new;
            if rr.sqrt() <= goal {
                break;
            }
            let beta = rz_new / rz;
            rz = rz_new;
            let z = if precondition { &self.z } else { &self.r };
            self.p.par_iter_mut().zip(z.par_iter()).for_each(|(p, z)| {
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
            start_residual,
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
        self.row_other.resize(m, 0);
        for (&a, &b) in first.iter().zip(second) {
            for (i, j) in [(a, b), (b, a)] {
                let at = fill[i as usize] as usize;
                self.row_other[at] = j;
                fill[i as usize] += 1;
            }
        }
        self.row_start = start;
        self.generation = list.generation();
    }

    /// Each row's pairs within the drag's cut-off at the current positions, with their g, and
    /// (ζ₀ > 0) the inverse of each particle's diagonal block ζ₀ I + Σ_j g gᵀ.
    fn contact_rows(
        &mut self,
        params: &Params,
        pos: &[Vector<D>],
        radii: &[f64],
        bx: &PeriodicBox<D>,
    ) {
        let n = pos.len();
        let m = self.row_other.len();
        self.contacts.resize(n, 0);
        self.contact_j.resize(m, 0);
        self.contact_g.resize(m, [0.0; D]);
        let blocks = params.zeta0 > 0.0;
        self.inv_block
            .resize(if blocks { n } else { 0 }, [[0.0; D]; D]);
        // The row storage cut at chunk boundaries, so that chunks fill their rows in parallel.
        let start = &self.row_start;
        let chunks = n.div_ceil(CHUNK);
        let edge = |c: usize| (c * CHUNK).min(n);
        let entries = (0..chunks).map(|c| (start[edge(c + 1)] - start[edge(c)]) as usize);
        let js = split_lengths(&mut self.contact_j, entries.clone());
        let gs = split_lengths(&mut self.contact_g, entries);
        let invs = split_lengths(
            &mut self.inv_block,
            (0..chunks).map(|c| if blocks { edge(c + 1) - edge(c) } else { 0 }),
        );
        let (other, zeta, zeta0, weight, range) = (
            &self.row_other,
            params.zeta,
            params.zeta0,
            params.weight,
            params.range,
        );
        let pieces = self
            .contacts
            .par_chunks_mut(CHUNK)
            .zip(js)
            .zip(gs)
            .zip(invs);
        pieces
            .enumerate()
            .for_each(|(c, (((counts, js), gs), invs))| {
                let lo = c * CHUNK;
                let base = start[lo] as usize;
                for (q, count) in counts.iter_mut().enumerate() {
                    let i = lo + q;
                    let (s, e) = (start[i] as usize, start[i + 1] as usize);
                    let mut at = s;
                    for &j in &other[s..e] {
                        let j = j as usize;
                        let d = bx.delta(&pos[i], &pos[j]);
                        let r2: f64 = d.iter().map(|x| x * x).sum();
                        // With range = 0 this is the contact distance itself, bit for bit.
                        let cut = radii[i] + radii[j] + range;
                        if !(r2 < cut * cut && r2 > 0.0) {
                            continue;
                        }
                        let w = match weight {
                            Weight::Contact => 1.0,
                            Weight::GrootWarren => {
                                let s = 1.0 - r2.sqrt() / cut;
                                s * s
                            }
                        };
                        let scale = (zeta * w / r2).sqrt();
                        let mut g = [0.0; D];
                        for a in 0..D {
                            g[a] = scale * d[a];
                        }
                        js[at - base] = j as u32;
                        gs[at - base] = g;
                        at += 1;
                    }
                    *count = (at - s) as u32;
                    if !invs.is_empty() {
                        let mut b = [[0.0; D]; D];
                        for a in 0..D {
                            b[a][a] = zeta0;
                        }
                        for g in &gs[s - base..at - base] {
                            for a in 0..D {
                                for c in 0..D {
                                    b[a][c] += g[a] * g[c];
                                }
                            }
                        }
                        invs[q] = invert(&b);
                    }
                }
            });
    }

    /// q = A x, a row per particle (a gather, so no two threads write the same element);
    /// returns x·q, summed per chunk and then over chunks in order.
    fn apply(&mut self, zeta0: f64, x: &[Vector<D>]) -> f64 {
        let (start, count) = (&self.row_start, &self.contacts);
        let (cj, cg) = (&self.contact_j, &self.contact_g);
        self.q
            .par_chunks_mut(CHUNK)
            .enumerate()
            .map(|(c, ys)| {
                let mut xq = 0.0;
                for (q, y) in ys.iter_mut().enumerate() {
                    let i = c * CHUNK + q;
                    let xi = &x[i];
                    let mut acc = [0.0; D];
                    for a in 0..D {
                        acc[a] = zeta0 * xi[a];
                    }
                    let s = start[i] as usize;
                    let e = s + count[i] as usize;
                    for (g, &j) in cg[s..e].iter().zip(&cj[s..e]) {
                        let xj = &x[j as usize];
                        let mut proj = 0.0;
                        for a in 0..D {
                            proj += (xi[a] - xj[a]) * g[a];
                        }
                        for a in 0..D {
                            acc[a] += proj * g[a];
                        }
                    }
                    for a in 0..D {
                        xq += xi[a] * acc[a];
                    }
                    *y = acc;
                }
                xq
            })
            .collect::<Vec<f64>>()
            .into_iter()
            .sum()
    }

    /// z = M⁻¹ r (or nothing without preconditioning, where z is r); returns (r·r, r·z).
    fn precondition(&mut self, blocks: bool) -> (f64, f64) {
        if !blocks {
            let rr = dot(&self.r, &self.r);
            return (rr, rr);
        }
        let inv = &self.inv_block;
        let sums: Vec<(f64, f64)> = self
            .z
            .par_chunks_mut(CHUNK)
            .zip(self.r.par_chunks(CHUNK))
            .enumerate()
            .map(|(c, (zs, rs))| {
                let (mut rr, mut rz) = (0.0, 0.0);
                for (q, (z, r)) in zs.iter_mut().zip(rs).enumerate() {
                    precondition_one(&inv[c * CHUNK + q], r, z, &mut rr, &mut rz);
                }
                (rr, rz)
            })
            .collect();
        sums.into_iter()
            .fold((0.0, 0.0), |(a, b), (c, d)| (a + c, b + d))
    }

    /// v += α p, r −= α q, and z = M⁻¹ r, in one pass; returns (r·r, r·z).
    fn update(&mut self, v: &mut [Vector<D>], alpha: f64, blocks: bool) -> (f64, f64) {
        let inv = &self.inv_block;
        let sums: Vec<(f64, f64)> = v
            .par_chunks_mut(CHUNK)
            .zip(self.r.par_chunks_mut(CHUNK))
            .zip(self.z.par_chunks_mut(CHUNK))
            .zip(self.p.par_chunks(CHUNK).zip(self.q.par_chunks(CHUNK)))
            .enumerate()
            .map(|(c, (((vs, rs), zs), (ps, qs)))| {
                let (mut rr, mut rz) = (0.0, 0.0);
                for (k, (v, r)) in vs.iter_mut().zip(rs.iter_mut()).enumerate() {
                    let (p, q) = (&ps[k], &qs[k]);
                    for a in 0..D {
                        v[a] += alpha * p[a];
                        r[a] -= alpha * q[a];
                    }
                    if blocks {
                        precondition_one(&inv[c * CHUNK + k], r, &mut zs[k], &mut rr, &mut rz);
                    } else {
                        for a in 0..D {
                            rr += r[a] * r[a];
                        }
                    }
                }
                if !blocks {
                    rz = rr;
                }
                (rr, rz)
            })
            .collect();
        sums.into_iter()
            .fold((0.0, 0.0), |(a, b), (c, d)| (a + c, b + d))
    }

    /// A x for a caller's x (tests, and the residual check of a run), over the contacts of
    /// the last solve.
    pub fn multiply(&mut self, zeta0: f64, x: &[Vector<D>]) -> Vec<Vector<D>> {
        self.q.resize(x.len(), [0.0; D]);
        self.apply(zeta0, x);
        self.q.clone()
    }
}

/// z = m r for one particle, adding r·r and r·z to the sums.
#[inline(always)]
fn precondition_one<const D: usize>(
    m: &[[f64; D]; D],
    r: &Vector<D>,
    z: &mut Vector<D>,
    rr: &mut f64,
    rz: &mut f64,
) {
    for a in 0..D {
        let mut acc = 0.0;
        for b in 0..D {
            acc += m[a][b] * r[b];
        }
        z[a] = acc;
        *rr += r[a] * r[a];
        *rz += r[a] * acc;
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
