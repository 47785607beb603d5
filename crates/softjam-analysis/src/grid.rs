//! Long-range pair sums from FFT autocorrelations on a periodic grid (d = 2).
//!
//! A field ρ(c) = Σ_{i in cell c} w_i has the autocorrelation A(m) = Σ_c ρ(c) ρ(c + m) =
//! Σ_{i,j} w_i w_j [c_j − c_i = m], so summing A over the lags m of one distance bin gives the
//! ordered-pair sum of w_i w_j over that bin. A lag m holds pairs whose displacement is m·h
//! plus the difference of two uniform offsets within a cell (a tent of half-width h per axis);
//! each lag is spread over the distance bins by that tent, so the sums have no lattice-point
//! (Gauss circle) bias and are exact up to noise from pairs near bin edges. Rows are
//! transformed independently, so the result is the same for any number of threads.

use rayon::prelude::*;
use rustfft::num_complex::Complex;
use rustfft::{Fft, FftPlanner};
use std::sync::Arc;

/// The smallest n ≥ target with no prime factor above 7 (sizes rustfft transforms fast).
pub fn smooth_size(target: usize) -> usize {
    (target.max(1)..)
        .find(|&n| {
            let mut k = n;
            for p in [2, 3, 5, 7] {
                while k % p == 0 {
                    k /= p;
                }
            }
            k == 1
        })
        .unwrap_or(target)
}

pub struct Grid2 {
    m: usize,
    h: f64,
    fwd: Arc<dyn Fft<f64>>,
    inv: Arc<dyn Fft<f64>>,
}

impl Grid2 {
    /// An M × M grid over a box of side `l` with cells no wider than `h_max`; it serves every
    /// frame of that box.
    pub fn new(l: f64, h_max: f64) -> Self {
        let m = smooth_size((l / h_max).ceil() as usize);
        let h = l / m as f64;
        let mut planner = FftPlanner::new();
        Grid2 {
            m,
            h,
            fwd: planner.plan_fft_forward(m),
            inv: planner.plan_fft_inverse(m),
        }
    }

    pub fn cell_side(&self) -> f64 {
        self.h
    }

    fn rows(&self, data: &mut [Complex<f64>], fft: &Arc<dyn Fft<f64>>) {
        let len = fft.get_inplace_scratch_len();
        data.par_chunks_mut(self.m).for_each_init(
            || vec![Complex::new(0.0, 0.0); len],
            |s, row| fft.process_with_scratch(row, s),
        );
    }

    fn transpose(&self, from: &[Complex<f64>], to: &mut [Complex<f64>]) {
        let m = self.m;
        const B: usize = 32;
        to.par_chunks_mut(m * B)
            .enumerate()
            .for_each(|(bj, block)| {
                let j0 = bj * B;
                for i0 in (0..m).step_by(B) {
                    for (dj, row) in block.chunks_mut(m).enumerate() {
                        let j = j0 + dj;
                        for i in i0..(i0 + B).min(m) {
                            row[i] = from[i * m + j];
                        }
                    }
                }
            });
    }

    /// How each lag spreads over the bins k0..bins of width dr: (flat lag index, bin − k0,
    /// weight), from the tent of cell offsets sampled at S × S points.
    pub fn bin_table(&self, dr: f64, k0: usize, bins: usize) -> Vec<(usize, usize, f64)> {
        // 64 midpoints per axis: the quadrature error of the tent, which biases the counts of
        // every bin alike, falls below 10⁻⁴ of a bin's pairs.
        const S: usize = 64;
        let m = self.m as i64;
        let h = self.h;
        let e: Vec<(f64, f64)> = (0..S)
            .map(|i| {
                let x = ((i as f64 + 0.5) / S as f64 * 2.0 - 1.0) * h;
                (x, 1.0 - x.abs() / h)
            })
            .collect();
        let norm: f64 = e.iter().map(|p| p.1).sum::<f64>().powi(2);
        let reach = ((bins as f64 * dr) / h).ceil() as i64 + 1;
        // The weights depend on |dx| and |dy| symmetrically: compute 0 ≤ dy ≤ dx only.
        let octant: Vec<(i64, i64)> = (0..=reach)
            .flat_map(|dx| (0..=dx).map(move |dy| (dx, dy)))
            .collect();
        let spread: Vec<Vec<(usize, f64)>> = octant
            .par_iter()
            .map(|&(dx, dy)| {
                let mut acc = vec![0.0; bins];
                for &(ex, wx) in &e {
                    let x = dx as f64 * h + ex;
                    for &(ey, wy) in &e {
                        let y = dy as f64 * h + ey;
                        let k = ((x * x + y * y).sqrt() / dr) as usize;
                        if k >= k0 && k < bins {
                            acc[k] += wx * wy;
                        }
                    }
                }
                acc.iter()
                    .enumerate()
                    .filter(|(_, a)| **a > 0.0)
                    .map(|(k, a)| (k - k0, a / norm))
                    .collect()
            })
            .collect();
        let mut table = Vec::new();
        for ((dx, dy), w) in octant.iter().zip(&spread) {
            let mut images = vec![(*dx, *dy), (-dx, *dy), (*dx, -dy), (-dx, -dy)];
            images.extend([(*dy, *dx), (-dy, *dx), (*dy, -dx), (-dy, -dx)]);
            images.sort_unstable();
            images.dedup();
            for (ix, iy) in images {
                let idx = iy.rem_euclid(m) as usize * self.m + ix.rem_euclid(m) as usize;
                table.extend(w.iter().map(|&(k, a)| (idx, k, a)));
            }
        }
        table
    }

    /// Σ_{i,j} w_i w_j over ordered pairs of the particles at `pos` per bin of `table` (from
    /// [`Self::bin_table`]).
    pub fn pair_sums(
        &self,
        pos: &[[f64; 2]],
        w: &[f64],
        table: &[(usize, usize, f64)],
        out_bins: usize,
    ) -> Vec<f64> {
        let m = self.m;
        let idx = |x: f64| ((x / self.h) as usize).min(m - 1);
        let mut a = vec![Complex::new(0.0, 0.0); m * m];
        for (p, &x) in pos.iter().zip(w) {
            a[idx(p[1]) * m + idx(p[0])].re += x;
        }
        let mut b = vec![Complex::new(0.0, 0.0); m * m];
        self.rows(&mut a, &self.fwd);
        self.transpose(&a, &mut b);
        self.rows(&mut b, &self.fwd);
        b.par_iter_mut()
            .for_each(|z| *z = Complex::new(z.norm_sqr(), 0.0));
        self.rows(&mut b, &self.inv);
        self.transpose(&b, &mut a);
        self.rows(&mut a, &self.inv);
        let norm = 1.0 / (m * m) as f64;
        let mut out = vec![0.0; out_bins];
        for &(idx, k, wt) in table {
            out[k] += a[idx].re * norm * wt;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn smooth_sizes() {
        assert_eq!(smooth_size(2324), 2352);
        assert_eq!(smooth_size(1024), 1024);
        assert_eq!(smooth_size(11), 12);
    }

    #[test]
    fn the_bin_table_spreads_each_lag_by_its_whole_weight_and_the_total_pairs_are_kept() {
        let l = 40.0;
        let g = Grid2::new(l, 1.0);
        // Out to r = 15 every lag with |m| h + √2 h < 15 keeps all of its weight.
        let table = g.bin_table(1.0, 0, 15);
        let mut per_lag = std::collections::BTreeMap::<usize, f64>::new();
        for &(idx, _, w) in &table {
            *per_lag.entry(idx).or_default() += w;
        }
        assert!((per_lag[&0] - 1.0).abs() < 1e-12);
        assert!((per_lag[&(3 * 40 + 4)] - 1.0).abs() < 1e-12, "lag (4, 3)");
        // Uniform points: the spread grid counts match exact counting bin by bin, to a noise
        // of order 1/√N (each particle's offset within its cell moves all its pairs at once).
        let pos: Vec<[f64; 2]> = (0..4000u64)
            .map(|i| {
                let u = |k| {
                    softjam_core::rng::uniform(
                        3,
                        softjam_core::rng::Purpose::ThermalNoise,
                        0,
                        2 * i + k,
                    )
                };
                [u(0) * l, u(1) * l]
            })
            .collect();
        let g = Grid2::new(l, 1.0);
        let w = vec![1.0; pos.len()];
        let s = g.pair_sums(&pos, &w, &g.bin_table(1.0, 3, 19), 16);
        let bx = softjam_core::PeriodicBox::<2>::new(l);
        let (exact, _) = crate::correlate::pair_histogram(&pos, &bx, 19.0, 1.0, None);
        for k in 3..19 {
            let rel = s[k - 3] / exact[k] as f64 - 1.0;
            assert!(rel.abs() < 0.03, "bin {k}: {} vs {}", s[k - 3], exact[k]);
        }
    }
}
