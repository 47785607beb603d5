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
        Self {
            x: std::array::from_fn(|a| padded(pos, |p| p[a])),
            r: padded(radii, |&r| r),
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
    /// Loads and stores through pointers, the bounds checked once per call instead of per
    /// group (per group they were a third of the scan's instructions).
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    #[target_feature(enable = "avx2")]
    fn scan_avx2(&self, bx: &PeriodicBox<D>, i: usize, runs: &[Run], out: &mut [u32]) -> usize {
        use std::arch::x86_64::*;
        let n = self.r.len() - GROUP;
        let total: usize = runs.iter().map(|r| r.0.len()).sum();
        assert!(
            runs.iter().all(|r| r.0.start <= r.0.end && r.0.end <= n),
            "runs inside the particles"
        );
        assert!(
            out.len() >= total + GROUP,
            "room for a whole group after the runs"
        );
        let xi: [__m256d; D] = std::array::from_fn(|a| _mm256_set1_pd(self.x[a][i]));
        let ri_skin = (_mm256_set1_pd(self.r[i]), _mm256_set1_pd(self.skin));
        let (half, l) = (_mm256_set1_pd(0.5 * bx.side()), _mm256_set1_pd(bx.side()));
        let neg_half = _mm256_set1_pd(-0.5 * bx.side());
        let xs: [*const f64; D] = std::array::from_fn(|a| self.x[a].as_ptr());
        let rs = self.r.as_ptr();
        let o = out.as_mut_ptr();
        let mut k = 0;
        for &(ref run, wraps) in runs {
            let mut at = run.start;
            while at < run.end {
                // SAFETY: at < run.end ≤ n, and each array holds n + GROUP values, so the four
                // from `at` are inside it (asserted above).
                #[allow(unsafe_code)]
                let (r2, rj) = unsafe {
                    let mut r2 = _mm256_setzero_pd();
                    for a in 0..D {
                        let mut d = _mm256_sub_pd(xi[a], _mm256_loadu_pd(xs[a].add(at)));
                        if wraps {
                            // PeriodicBox::image1, lane by lane: (dx − up) + down.
                            let up = _mm256_and_pd(_mm256_cmp_pd::<_CMP_GT_OQ>(d, half), l);
                            let down = _mm256_and_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(d, neg_half), l);
                            d = _mm256_add_pd(_mm256_sub_pd(d, up), down);
                        }
                        r2 = _mm256_add_pd(r2, _mm256_mul_pd(d, d));
                    }
                    (r2, _mm256_loadu_pd(rs.add(at)))
                };
                let c = _mm256_add_pd(_mm256_add_pd(ri_skin.0, rj), ri_skin.1);
                let close = _mm256_cmp_pd::<_CMP_LT_OQ>(r2, _mm256_mul_pd(c, c));
                let mut m = _mm256_movemask_pd(close) as usize;
                let left = run.end - at;
                if left < GROUP {
                    m &= (1 << left) - 1;
                }
                // SAFETY: a row of COMPRESS is four u32, the 16 bytes loaded; k counts the
                // close candidates so far, at most `total`, and `out` holds total + GROUP
                // (asserted above), so the four stored are inside it.
                #[allow(unsafe_code)]
                unsafe {
                    let lanes = _mm_loadu_si128(COMPRESS[m].as_ptr().cast());
                    let j = _mm_add_epi32(_mm_set1_epi32(at as i32), lanes);
                    _mm_storeu_si128(o.add(k).cast(), j);
                }
                k += m.count_ones() as usize;
                at += GROUP;
            }
        }
        k
    }
}

/// `f` of each item, then `GROUP` zeros. Generic rather than through a `dyn Fn`, which cost a
/// call per element (callgrind: a fifth of a d = 2 list build's instructions).
fn padded<T: Sync>(items: &[T], f: impl Fn(&T) -> f64 + Sync + Send) -> Vec<f64> {
    let mut v = Vec::with_capacity(items.len() + GROUP);
    v.par_extend(items.par_iter().map(f));
    v.resize(items.len() + GROUP, 0.0);
    v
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
