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
    /// Loads and stores through pointers, the bounds checked once per run instead of per
    /// group (per group they were a third of the scan's instructions); a run's full groups
    /// first, then its last, partial one with the lanes past the run masked off.
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    #[target_feature(enable = "avx2")]
    fn scan_avx2(&self, bx: &PeriodicBox<D>, i: usize, runs: &[Run], out: &mut [u32]) -> usize {
        use std::arch::x86_64::*;
        let n = self.r.len() - GROUP;
        let probe = Probe::<D> {
            xi: std::array::from_fn(|a| _mm256_set1_pd(self.x[a][i])),
            ri: _mm256_set1_pd(self.r[i]),
            skin: _mm256_set1_pd(self.skin),
            half: _mm256_set1_pd(0.5 * bx.side()),
            neg_half: _mm256_set1_pd(-0.5 * bx.side()),
            l: _mm256_set1_pd(bx.side()),
            xs: std::array::from_fn(|a| self.x[a].as_ptr()),
            rs: self.r.as_ptr(),
            out: out.as_mut_ptr(),
        };
        let mut k = 0;
        for &(ref run, wraps) in runs {
            // Each group adds at most four to k and the last stores four from at most
            // k + run.len() − 1, so room for the run and a group covers every store.
            assert!(
                run.end <= n && k + run.len() + GROUP <= out.len(),
                "a run inside the particles, and room for it in out"
            );
            let full = run.start + run.len() / GROUP * GROUP;
            let mut at = run.start;
            #[allow(unsafe_code)]
            while at < full {
                // SAFETY: at < run.end ≤ n and the room in out (asserted above).
                unsafe { probe.group(at, 0b1111, wraps, &mut k) };
                at += GROUP;
            }
            if at < run.end {
                // SAFETY: as above.
                #[allow(unsafe_code)]
                unsafe {
                    probe.group(at, (1 << (run.end - at)) - 1, wraps, &mut k)
                };
            }
        }
        k
    }
}

/// What a particle's scan tests each group against, and where it reads and writes.
#[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
struct Probe<const D: usize> {
    xi: [std::arch::x86_64::__m256d; D],
    ri: std::arch::x86_64::__m256d,
    skin: std::arch::x86_64::__m256d,
    half: std::arch::x86_64::__m256d,
    neg_half: std::arch::x86_64::__m256d,
    l: std::arch::x86_64::__m256d,
    xs: [*const f64; D],
    rs: *const f64,
    out: *mut u32,
}

#[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
impl<const D: usize> Probe<D> {
    /// The close ones of the four candidates from `at` (of their lanes, those in `keep`)
    /// stored at `k`, and `k` advanced past them.
    ///
    /// # Safety
    /// `at` + GROUP is within the position and radius arrays (they are n + GROUP long, so
    /// at ≤ n will do), and `out` holds `k` + GROUP entries.
    #[inline(always)]
    #[allow(unsafe_code)]
    unsafe fn group(&self, at: usize, keep: i32, wraps: bool, k: &mut usize) {
        use std::arch::x86_64::*;
        // SAFETY: the caller's contract; AVX2 is enabled for the whole build (the cfg).
        unsafe {
            let mut r2 = _mm256_setzero_pd();
            for a in 0..D {
                let mut d = _mm256_sub_pd(self.xi[a], _mm256_loadu_pd(self.xs[a].add(at)));
                if wraps {
                    // PeriodicBox::image1, lane by lane: (dx − up) + down.
                    let up = _mm256_and_pd(_mm256_cmp_pd::<_CMP_GT_OQ>(d, self.half), self.l);
                    let down = _mm256_and_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(d, self.neg_half), self.l);
                    d = _mm256_add_pd(_mm256_sub_pd(d, up), down);
                }
                r2 = _mm256_add_pd(r2, _mm256_mul_pd(d, d));
            }
            let rj = _mm256_loadu_pd(self.rs.add(at));
            let c = _mm256_add_pd(_mm256_add_pd(self.ri, rj), self.skin);
            let close = _mm256_cmp_pd::<_CMP_LT_OQ>(r2, _mm256_mul_pd(c, c));
            let m = (_mm256_movemask_pd(close) & keep) as usize;
            // A row of COMPRESS is four u32, the 16 bytes loaded.
            let lanes = _mm_loadu_si128(COMPRESS[m].as_ptr().cast());
            let j = _mm_add_epi32(_mm_set1_epi32(at as i32), lanes);
            _mm_storeu_si128(self.out.add(*k).cast(), j);
            *k += m.count_ones() as usize;
        }
    }
}

/// `f` of each item, then `GROUP` zeros. Generic rather than through a `dyn Fn`, which cost a
/// call per element.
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
    /// across the box edge, for runs of every length from empty to a few groups, in d = 2
    /// and d = 3.
    #[test]
    fn avx2_scan_keeps_what_the_scalar_scan_keeps() {
        keeps_what_the_scalar_scan_keeps::<2>();
        keeps_what_the_scalar_scan_keeps::<3>();
    }

    fn keeps_what_the_scalar_scan_keeps<const D: usize>() {
        let (n, side) = (200, 12.0);
        let bx = PeriodicBox::<D>::new(side);
        let pos: Vec<[f64; D]> = (0..n)
            .map(|i| {
                std::array::from_fn(|a| {
                    side * uniform(7, Purpose::InitialPosition, 0, (D * i + a) as u64)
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
                let kb = scan_run::<D, _, true>(&bx, &pos, &cut, i, wrapped, &mut b);
                let kb = kb + scan_run::<D, _, false>(&bx, &pos, &cut, i, plain, &mut b[kb..]);
                assert_eq!(a[..ka], b[..kb], "d {D} i {i} runs {runs:?}");
                kept += ka;
            }
        }
        assert!(
            kept > 100,
            "the test keeps some candidates in d = {D}: {kept}"
        );
    }
}
