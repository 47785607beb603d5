//! The list build's distance tests four candidates at a time: positions and radii copied into
//! one array per component (padded by a group at the end), so that a group's tests are four
//! lanes of one vector operation, followed by the branch-free keep of the close ones.

use crate::{PeriodicBox, Vector};
use rayon::prelude::*;

/// Candidates per group: the four f64 lanes of an AVX2 register.
pub(super) const GROUP: usize = 4;

/// Positions by component and the radii, each `GROUP` entries longer than the particles
/// (zeros): a group that starts inside a run may read past the last particle.
#[cfg_attr(
    not(all(target_arch = "x86_64", target_feature = "avx2")),
    allow(dead_code)
)]
pub(super) struct LanePositions<const D: usize> {
    x: [Vec<f64>; D],
    r: Vec<f64>,
    skin: f64,
}

impl<const D: usize> LanePositions<D> {
    pub(super) fn new(pos: &[Vector<D>], radii: &[f64], skin: f64) -> Self {
        let n = pos.len();
        let padded = |f: &(dyn Fn(usize) -> f64 + Sync)| -> Vec<f64> {
            let mut v = Vec::with_capacity(n + GROUP);
            v.par_extend((0..n).into_par_iter().map(f));
            v.resize(n + GROUP, 0.0);
            v
        };
        Self {
            x: std::array::from_fn(|a| padded(&|i| pos[i][a])),
            r: padded(&|i| radii[i]),
            skin,
        }
    }

    /// Writes the j of the runs with r² < (R_i + R_j + skin)² to the front of `out` (at
    /// least as long as the runs together plus one group; what follows them is overwritten)
    /// and returns how many. A run is a range of particles and whether it crosses the box
    /// edge (then the differences take the minimum image). The same products and sums in each
    /// lane as the scalar scan, so the same list. One call per particle: the particle's
    /// coordinates are loaded into registers once for all its runs. Only for builds with
    /// AVX2: without it the list build takes the scalar scan and makes no `LanePositions`.
    pub(super) fn scan(
        &self,
        bx: &PeriodicBox<D>,
        i: usize,
        runs: &[Run],
        out: &mut [u32],
    ) -> usize {
        // SAFETY: `scan_avx2` only needs AVX2, which this build enables for the whole binary
        // (the cfg), and every binary checks at start that the CPU has it (crate::cpu).
        #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
        #[allow(unsafe_code)]
        return unsafe { self.scan_avx2(bx, i, runs, out) };
        #[allow(unreachable_code)]
        {
            let _ = (bx, i, runs, out);
            unreachable!("the list build asks for the vector scan only with AVX2")
        }
    }

    /// [`Self::scan`] in AVX2: a group's four tests in one register each step, the close
    /// ones' indices moved to the front by a table of the 16 masks and stored as one vector.
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    #[target_feature(enable = "avx2")]
    fn scan_avx2(&self, bx: &PeriodicBox<D>, i: usize, runs: &[Run], out: &mut [u32]) -> usize {
        use std::arch::x86_64::*;
        let load = |s: &[f64]| _mm256_set_pd(s[3], s[2], s[1], s[0]);
        let xi: [__m256d; D] = std::array::from_fn(|a| _mm256_set1_pd(self.x[a][i]));
        let ri_skin = (_mm256_set1_pd(self.r[i]), _mm256_set1_pd(self.skin));
        let (half, l) = (_mm256_set1_pd(0.5 * bx.side()), _mm256_set1_pd(bx.side()));
        let neg_half = _mm256_set1_pd(-0.5 * bx.side());
        let mut k = 0;
        for &(ref run, wraps) in runs {
            let groups = run.len().div_ceil(GROUP);
            let len = groups * GROUP;
            let xs: [&[f64]; D] = std::array::from_fn(|a| &self.x[a][run.start..run.start + len]);
            let rs = &self.r[run.start..run.start + len];
            for g in 0..groups {
                let at = g * GROUP..(g + 1) * GROUP;
                let mut r2 = _mm256_setzero_pd();
                for a in 0..D {
                    let mut d = _mm256_sub_pd(xi[a], load(&xs[a][at.clone()]));
                    if wraps {
                        // PeriodicBox::image1, lane by lane: (dx − up) + down.
                        let up = _mm256_and_pd(_mm256_cmp_pd::<_CMP_GT_OQ>(d, half), l);
                        let down = _mm256_and_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(d, neg_half), l);
                        d = _mm256_add_pd(_mm256_sub_pd(d, up), down);
                    }
                    r2 = _mm256_add_pd(r2, _mm256_mul_pd(d, d));
                }
                let c = _mm256_add_pd(_mm256_add_pd(ri_skin.0, load(&rs[at])), ri_skin.1);
                let close = _mm256_cmp_pd::<_CMP_LT_OQ>(r2, _mm256_mul_pd(c, c));
                let mut m = _mm256_movemask_pd(close) as usize;
                if g + 1 == groups {
                    m &= (1 << (run.len() - g * GROUP)) - 1;
                }
                let base = (run.start + g * GROUP) as u32;
                let o: &mut [u32; GROUP] = (&mut out[k..k + GROUP]).try_into().expect("a group");
                *o = COMPRESS[m].map(|x| base + x);
                k += m.count_ones() as usize;
            }
        }
        k
    }
}

/// A run of candidates: consecutive particles, and whether they are reached across the box
/// edge.
pub(super) type Run = (std::ops::Range<usize>, bool);

/// For each mask of four lanes, the lanes that are set, first to last (the rest padding).
#[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
const COMPRESS: [[u32; GROUP]; 16] = {
    let mut t = [[0u32; GROUP]; 16];
    let mut m = 0;
    while m < 16 {
        let (mut l, mut k) = (0, 0);
        while l < GROUP {
            if m & (1 << l) != 0 {
                t[m][k] = l as u32;
                k += 1;
            }
            l += 1;
        }
        m += 1;
    }
    t
};

#[cfg(all(test, target_arch = "x86_64", target_feature = "avx2"))]
mod tests {
    use super::super::build::{scan_run, RadiiCut};
    use super::*;
    use crate::rng::{uniform, Purpose};

    /// The vector scan keeps the same candidates as the list build's scalar scan, in and
    /// across the box edge, for runs of every length from empty to a few groups.
    #[test]
    fn avx2_scan_keeps_what_the_scalar_scan_keeps() {
        let n = 200;
        let bx = PeriodicBox::<3>::new(12.0);
        let pos: Vec<[f64; 3]> = (0..n)
            .map(|i| {
                std::array::from_fn(|a| {
                    12.0 * uniform(7, Purpose::InitialPosition, 0, (3 * i + a) as u64)
                })
            })
            .collect();
        let radii: Vec<f64> = (0..n).map(|i| if i % 2 == 0 { 1.0 } else { 1.4 }).collect();
        let lanes = LanePositions::new(&pos, &radii, 0.3);
        let cut = RadiiCut {
            radii: &radii,
            skin: 0.3,
        };
        let (mut a, mut b) = (vec![0u32; 2 * n], vec![0u32; 2 * n]);
        let mut kept = 0;
        for i in 0..n {
            for len in 0..13 {
                let start = (i * 7) % (n - len);
                // The run twice, once through the edge, once not (its second half).
                let (wrapped, plain) = (start..start + len, start + len / 2..start + len);
                let runs = [(wrapped.clone(), true), (plain.clone(), false)];
                let ka = lanes.scan(&bx, i, &runs, &mut a);
                let kb = scan_run::<3, _, true>(&bx, &pos, &cut, i, wrapped, &mut b);
                let kb = kb + scan_run::<3, _, false>(&bx, &pos, &cut, i, plain, &mut b[kb..]);
                assert_eq!(a[..ka], b[..kb], "i {i} runs {runs:?}");
                kept += ka;
            }
        }
        assert!(kept > 100, "the test keeps some candidates: {kept}");
    }
}
