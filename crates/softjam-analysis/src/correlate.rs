//! Spatial correlators by exact pair counting on a cell grid: C(r) of threshold fields, the
//! speed correlation, and l*.

use rayon::prelude::*;
use softjam_core::{PeriodicBox, Vector};

/// Ordered-pair counts (and Σ w_i w_j when weights are given) per bin [k·dr, (k+1)·dr) for
/// r < r_max, by exact enumeration. Requires r_max < L/2.
pub fn pair_histogram<const D: usize>(
    pos: &[Vector<D>],
    bx: &PeriodicBox<D>,
    r_max: f64,
    dr: f64,
    weights: Option<&[f64]>,
) -> (Vec<u64>, Vec<f64>) {
    let bins = (r_max / dr).ceil() as usize;
    let l = bx.side();
    // Cells of width ≥ r_max / 4 reach 4 cells out; fewer cells per side than the stencil
    // needs means a small set, counted directly.
    let mut reach = 4usize;
    let mut nc = (l / (r_max / reach as f64)).floor() as usize;
    while reach > 1 && nc < 2 * reach + 1 {
        reach -= 1;
        nc = (l / (r_max / reach as f64)).floor() as usize;
    }
    let r2max = r_max * r_max;
    let add = |c: &mut Vec<u64>, s: &mut Vec<f64>, i: usize, j: usize| {
        let d = bx.delta(&pos[i], &pos[j]);
        let r2 = softjam_core::dot(&d, &d);
        if r2 < r2max {
            let k = ((r2.sqrt() / dr) as usize).min(bins - 1);
            c[k] += 2;
            if let Some(w) = weights {
                s[k] += 2.0 * w[i] * w[j];
            }
        }
    };
    let n = pos.len();
    if nc < 3 || n < 64 {
        let mut c = vec![0u64; bins];
        let mut s = vec![0.0; bins];
        for i in 0..n {
            for j in i + 1..n {
                add(&mut c, &mut s, i, j);
            }
        }
        return (c, s);
    }
    let width = l / nc as f64;
    let cell_of = |x: &Vector<D>| {
        let mut id = 0;
        for k in (0..D).rev() {
            id = id * nc + ((x[k] / width) as usize).min(nc - 1);
        }
        id
    };
    let cells = nc.pow(D as u32);
    let mut start = vec![0usize; cells + 1];
    let keys: Vec<usize> = pos.iter().map(cell_of).collect();
    for &k in &keys {
        start[k + 1] += 1;
    }
    for c in 0..cells {
        start[c + 1] += start[c];
    }
    // Positions (and weights) copied in cell order, so each cell is one contiguous run.
    let mut fill = start.clone();
    let mut xs = vec![[0.0; D]; n];
    let mut ws = vec![0.0; if weights.is_some() { n } else { 0 }];
    for (i, &k) in keys.iter().enumerate() {
        xs[fill[k]] = pos[i];
        if let Some(w) = weights {
            ws[fill[k]] = w[i];
        }
        fill[k] += 1;
    }
    // Half of the offset box (last non-zero component positive), so each cell pair once;
    // offsets whose cells cannot hold a pair closer than r_max are dropped.
    let side = 2 * reach + 1;
    let offsets: Vec<[isize; D]> = (0..side.pow(D as u32))
        .map(|s| {
            let mut o = [0isize; D];
            let mut r = s;
            for x in o.iter_mut() {
                *x = (r % side) as isize - reach as isize;
                r /= side;
            }
            o
        })
        .filter(|o| o.iter().rev().find(|&&x| x != 0).is_some_and(|&x| x > 0))
        .filter(|o| {
            let gap2: f64 = o
                .iter()
                .map(|&x| (((x.unsigned_abs() as f64) - 1.0).max(0.0) * width).powi(2))
                .sum();
            gap2 < r2max
        })
        .collect();
    // floor(r / dr) = floor(sqrt(floor(r² / dr²))): a table instead of a square root. Pairs
    // at r ≥ r_max land in the extra bin `bins`, which is dropped: no branch per pair.
    let inv_dr2 = 1.0 / (dr * dr);
    let table_len = (r2max * inv_dr2).ceil() as usize + 2;
    let bin_of: Vec<u32> = (0..table_len)
        .map(|m| {
            if (m as f64) * dr * dr >= r2max {
                bins as u32
            } else {
                (((m as f64).sqrt() + 1e-12).floor() as usize).min(bins - 1) as u32
            }
        })
        .collect();
    let bin_of = &bin_of;
    // LANES interleaved histograms, one per candidate position mod LANES, so consecutive
    // candidates (often at nearly the same distance) do not wait on each other's increment.
    const LANES: usize = 4;
    let stride = bins + 1;
    let count = |c: &mut [u64],
                 s: &mut [f64],
                 a: &[Vector<D>],
                 wa: &[f64],
                 b: &[Vector<D>],
                 wb: &[f64],
                 shift: &Vector<D>,
                 same: bool| {
        // Candidates in blocks: first the squared distances → table rows (a loop the compiler
        // vectorises), then the histogram updates.
        const BLOCK: usize = 64;
        let top = (table_len - 1) as f64;
        let mut rows = [0usize; BLOCK];
        for (ia, xa) in a.iter().enumerate() {
            let off = if same { ia + 1 } else { 0 };
            let mut xs = *xa;
            for k in 0..D {
                xs[k] -= shift[k];
            }
            let w = wa.get(ia).copied().unwrap_or(0.0);
            for (blk, base) in b[off..].chunks(BLOCK).zip((off..).step_by(BLOCK)) {
                for (row, xb) in rows.iter_mut().zip(blk) {
                    let mut r2 = 0.0;
                    for k in 0..D {
                        let d = xs[k] - xb[k];
                        r2 += d * d;
                    }
                    // In [0, top] and finite (f64::min drops a NaN), so the cast is exact.
                    *row = (r2 * inv_dr2).min(top) as u32 as usize;
                }
                let rows = &rows[..blk.len()];
                if wa.is_empty() {
                    for (jb, &row) in rows.iter().enumerate() {
                        c[(jb % LANES) * stride + bin_of[row] as usize] += 1;
                    }
                } else {
                    for (jb, (&row, v)) in rows.iter().zip(&wb[base..]).enumerate() {
                        let k = (jb % LANES) * stride + bin_of[row] as usize;
                        c[k] += 1;
                        s[k] += w * v;
                    }
                }
            }
        }
    };
    const CELLS_PER_TASK: usize = 64;
    let (xs, ws, start) = (&xs, &ws, &start);
    let parts: Vec<(Vec<u64>, Vec<f64>)> = (0..cells.div_ceil(CELLS_PER_TASK))
        .into_par_iter()
        .map(|task| {
            let mut c = vec![0u64; LANES * stride];
            let mut s = vec![0.0; LANES * stride];
            let wslice = |r: std::ops::Range<usize>| if ws.is_empty() { &ws[0..0] } else { &ws[r] };
            for cell in task * CELLS_PER_TASK..((task + 1) * CELLS_PER_TASK).min(cells) {
                let home = start[cell]..start[cell + 1];
                if home.is_empty() {
                    continue;
                }
                count(
                    &mut c,
                    &mut s,
                    &xs[home.clone()],
                    wslice(home.clone()),
                    &xs[home.clone()],
                    wslice(home.clone()),
                    &[0.0; D],
                    true,
                );
                let mut coords = [0usize; D];
                let mut r = cell;
                for x in coords.iter_mut() {
                    *x = r % nc;
                    r /= nc;
                }
                for o in offsets.iter() {
                    // The periodic shift of the whole neighbour cell replaces a per-pair
                    // minimum image.
                    let mut id = 0;
                    let mut shift = [0.0; D];
                    for k in (0..D).rev() {
                        let x = coords[k] as isize + o[k];
                        let w = x.rem_euclid(nc as isize);
                        shift[k] = ((x - w) / nc as isize) as f64 * l;
                        id = id * nc + w as usize;
                    }
                    let other = start[id]..start[id + 1];
                    count(
                        &mut c,
                        &mut s,
                        &xs[home.clone()],
                        wslice(home.clone()),
                        &xs[other.clone()],
                        wslice(other),
                        &shift,
                        false,
                    );
                }
            }
            // Unordered pairs → ordered: ×2; lanes added in a fixed order.
            let mut cs = vec![0u64; bins];
            let mut ss = vec![0.0; bins];
            for lane in 0..LANES {
                for k in 0..bins {
                    cs[k] += 2 * c[lane * stride + k];
                    ss[k] += 2.0 * s[lane * stride + k];
                }
            }
            (cs, ss)
        })
        .collect();
    // Integer counts add exactly; float sums are added in task order, so the result does not
    // depend on the number of threads.
    let mut c = vec![0u64; bins];
    let mut s = vec![0.0; bins];
    for (pc, ps) in parts {
        for k in 0..bins {
            c[k] += pc[k];
            s[k] += ps[k];
        }
    }
    (c, s)
}

/// The positions of the particles flagged in χ.
fn hot<const D: usize>(pos: &[Vector<D>], chi: &[u8]) -> Vec<Vector<D>> {
    pos.iter()
        .zip(chi)
        .filter(|(_, &c)| c == 1)
        .map(|(x, _)| *x)
        .collect()
}

/// C_k = (G_k − p²)/(p − p²) with G_k = hot_k / all_k; NaN for empty bins.
fn chi_c(all: &[u64], hot: &[f64], p: f64) -> Vec<f64> {
    all.iter()
        .zip(hot)
        .map(|(&a, &h)| {
            if a == 0 || p <= 0.0 || p >= 1.0 {
                f64::NAN
            } else {
                (h / a as f64 - p * p) / (p - p * p)
            }
        })
        .collect()
}

/// Σ δq_i δq_j / (pairs · ⟨δq²⟩) per bin; NaN for empty bins.
fn value_c(pairs: &[u64], sums: &[f64], var: f64) -> Vec<f64> {
    pairs
        .iter()
        .zip(sums)
        .map(|(&n, &w)| {
            if n == 0 || var == 0.0 {
                f64::NAN
            } else {
                w / n as f64 / var
            }
        })
        .collect()
}

/// C_k of a threshold field by exact counting, given the ordered-pair histogram `all` of
/// every particle.
pub fn threshold_correlation<const D: usize>(
    pos: &[Vector<D>],
    chi: &[u8],
    bx: &PeriodicBox<D>,
    r_max: f64,
    dr: f64,
    all: &[u64],
) -> Vec<f64> {
    let h = hot(pos, chi);
    let p = h.len() as f64 / pos.len() as f64;
    let (hh, _) = pair_histogram(&h, bx, r_max, dr, None);
    let hh: Vec<f64> = hh.into_iter().map(|c| c as f64).collect();
    chi_c(all, &hh, p)
}

/// l*: the first non-empty bin (increasing r) with C below `threshold`, linearly interpolated
/// from the previous non-empty bin (bin centres); NaN if there is none.
pub fn correlation_length(c: &[f64], dr: f64, threshold: f64) -> f64 {
    let mut prev: Option<(f64, f64)> = None;
    for (k, &ck) in c.iter().enumerate() {
        if ck.is_nan() {
            continue;
        }
        let r = (k as f64 + 0.5) * dr;
        if ck < threshold {
            return match prev {
                Some((r0, c0)) => r0 + (c0 - threshold) / (c0 - ck) * (r - r0),
                None => r,
            };
        }
        prev = Some((r, ck));
    }
    f64::NAN
}

/// Default split and grid cell of [`Method::Hybrid`].
pub const SPLIT: f64 = 20.0;
pub const CELL: f64 = 1.0;
/// Unordered pairs within r_max up to which [`Method::auto`] counts exactly (about 0.7 s on
/// two cores: N = 10⁵ at the φ = 0.9 density to r_max = 50 has 7.6×10⁷).
pub const EXACT_PAIRS: f64 = 2e8;

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Method::Exact => write!(f, "exact"),
            Method::Hybrid { split, cell } => write!(
                f,
                "hybrid (exact below r = {split}, FFT cells <= {cell:.3} beyond)"
            ),
        }
    }
}

impl Method {
    /// Exact counting while the pairs within r_max number at most [`EXACT_PAIRS`] (and always in
    /// d = 3); beyond, the hybrid with grid cells of 0.4·√(N/10⁵), at most [`CELL`]. The FFT
    /// part's error in C(r) falls like h/√N (the value correlation's, the larger, measured
    /// 2.0e-3 at N = 10⁵, h = 1 and 7.6e-4 at 10⁶), so this keeps it below 10⁻³ at every N.
    pub fn auto(d: usize, n: usize, volume: f64, r_max: f64) -> Method {
        let ball = softjam_core::geometry::ball_volume(d, r_max);
        let pairs = 0.5 * n as f64 * (n as f64 / volume) * ball;
        if d != 2 || r_max <= SPLIT || pairs <= EXACT_PAIRS {
            Method::Exact
        } else {
            Method::Hybrid {
                split: SPLIT,
                cell: (0.4 * (n as f64 / 1e5).sqrt()).min(CELL),
            }
        }
    }
}

/// How pairs are counted.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Method {
    /// Every pair enumerated out to r_max.
    Exact,
    /// Hot–hot pairs exact out to r_max; all pairs and the value correlation exact below
    /// `split` and from an FFT on a grid of cells no wider than `cell` beyond it (d = 2; in
    /// d = 3 this is `Exact`). The grid moves pairs near a bin edge to the next bin; for the
    /// huge all-pair counts that changes C(r) of a χ field by far less than 10⁻³, while a
    /// grid estimate of the sparse hot–hot counts would not.
    Hybrid { split: f64, cell: f64 },
}

/// Every correlator of one frame, computed in one pass over the pairs.
#[derive(Clone, Debug, PartialEq)]
pub struct Correlations {
    /// Ordered pairs per bin (in grid bins: pairs by cell distance).
    pub pairs: Vec<u64>,
    /// C(r) of each threshold field, as `threshold_correlation`.
    pub chi: Vec<Vec<f64>>,
    /// The normalised correlation of the fluctuations of q, as `value_correlation`.
    pub value: Vec<f64>,
}

/// The correlators of one box: for `Method::Hybrid` the FFT grid and its bin table are built
/// once here and serve every frame.
pub struct Correlator<const D: usize> {
    bx: PeriodicBox<D>,
    r_max: f64,
    dr: f64,
    bins: usize,
    split_bins: usize,
    grid: Option<(crate::grid::Grid2, Vec<(usize, usize, f64)>)>,
}

impl<const D: usize> Correlator<D> {
    pub fn new(bx: PeriodicBox<D>, r_max: f64, dr: f64, method: Method) -> Self {
        let bins = (r_max / dr).ceil() as usize;
        let (split_bins, grid) = match method {
            Method::Hybrid { split, cell } if D == 2 => {
                let k = ((split / dr).ceil() as usize).clamp(1, bins);
                let grid = (k < bins).then(|| {
                    let g = crate::grid::Grid2::new(bx.side(), cell);
                    let table = g.bin_table(dr, k, bins);
                    (g, table)
                });
                (k, grid)
            }
            _ => (bins, None),
        };
        Correlator {
            bx,
            r_max,
            dr,
            bins,
            split_bins,
            grid,
        }
    }

    /// C(r) of each χ in `chis` and of the fluctuations of `q`, per bin [k·dr, (k+1)·dr) to
    /// r_max.
    pub fn run(&self, pos: &[Vector<D>], chis: &[Vec<u8>], q: &[f64]) -> Correlations {
        let (bx, dr) = (&self.bx, self.dr);
        let n = pos.len() as f64;
        let mean = q.iter().sum::<f64>() / n;
        let dq: Vec<f64> = q.iter().map(|v| v - mean).collect();
        let var = dq.iter().map(|v| v * v).sum::<f64>() / n;
        let r_exact = self.split_bins as f64 * dr;
        let (mut pairs, mut qq) = pair_histogram(pos, bx, r_exact, dr, Some(&dq));
        let hot_pairs: Vec<Vec<f64>> = chis
            .iter()
            .map(|chi| {
                pair_histogram(&hot(pos, chi), bx, self.r_max, dr, None)
                    .0
                    .into_iter()
                    .map(|c| c as f64)
                    .collect()
            })
            .collect();
        if let Some((g, table)) = &self.grid {
            let p2: Vec<[f64; 2]> = pos.iter().map(|x| [x[0], x[1]]).collect();
            let out = self.bins - self.split_bins;
            let ones = vec![1.0; pos.len()];
            pairs.extend(
                g.pair_sums(&p2, &ones, table, out)
                    .into_iter()
                    .map(|c| c.round().max(0.0) as u64),
            );
            qq.extend(g.pair_sums(&p2, &dq, table, out));
        }
        let chi = chis
            .iter()
            .zip(&hot_pairs)
            .map(|(c, h)| chi_c(&pairs, h, c.iter().filter(|&&x| x == 1).count() as f64 / n))
            .collect();
        let value = value_c(&pairs, &qq, var);
        Correlations { pairs, chi, value }
    }
}

/// One frame's correlators (see [`Correlator`], which keeps the grid for many frames).
pub fn correlations<const D: usize>(
    pos: &[Vector<D>],
    bx: &PeriodicBox<D>,
    r_max: f64,
    dr: f64,
    chis: &[Vec<u8>],
    q: &[f64],
    method: Method,
) -> Correlations {
    Correlator::new(*bx, r_max, dr, method).run(pos, chis, q)
}
