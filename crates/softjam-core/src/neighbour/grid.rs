//! The cell grid: cell of a position, counting sort into cell order, the forward stencil.

use crate::{PeriodicBox, Vector};
use rayon::prelude::*;
use std::sync::atomic::{AtomicU32, Ordering::Relaxed};

/// Stable permutation that sorts particles by the cell they sit in (new index → old index).
/// Nearby particles then sit nearby in memory, which is what makes the force loop cache-friendly.
pub fn cell_order<const D: usize>(pos: &[Vector<D>], bx: &PeriodicBox<D>, r_cut: f64) -> Vec<u32> {
    cell_sort(pos, bx, r_cut).order
}

/// [`cell_order`] with what a list build of the re-sorted particles would otherwise work out
/// again: where each cell begins ([`super::VerletList::build_sorted`]).
#[derive(Clone, Debug)]
pub struct CellSort {
    /// New index → old index.
    pub order: Vec<u32>,
    /// Where each cell's particles begin in the new order, one entry past the last cell.
    pub(super) cell_start: Vec<u32>,
    /// The cutoff the cells were sized for.
    pub(super) r_cut: f64,
}

/// The cell order of `pos` for cells of side ≥ `r_cut` (see [`CellSort`]).
pub fn cell_sort<const D: usize>(pos: &[Vector<D>], bx: &PeriodicBox<D>, r_cut: f64) -> CellSort {
    let grid = Grid::new(bx, r_cut);
    let keys = grid.keys(pos);
    let (order, cell_start) = stable_order(&keys, grid.cells());
    CellSort {
        order,
        cell_start,
        r_cut,
    }
}

/// The indices 0..n stably sorted by key (each below `cells`), a counting sort in parallel,
/// with where each key's items begin (one entry past the last). Each piece of the keys counts
/// its cells; a cell's items then start after those of the earlier cells and of the same cell
/// in earlier pieces, so every piece scatters its own indices, and the order is the same for
/// any number of pieces.
pub(super) fn stable_order(keys: &[u32], cells: usize) -> (Vec<u32>, Vec<u32>) {
    let n = keys.len();
    let pieces = rayon::current_num_threads().clamp(1, n.div_ceil(8192).max(1));
    let len = n.div_ceil(pieces).max(1);
    let mut starts: Vec<Vec<u32>> = keys
        .par_chunks(len)
        .map(|ks| {
            let mut count = vec![0u32; cells];
            for &k in ks {
                count[k as usize] += 1;
            }
            count
        })
        .collect();
    let mut cell_start = Vec::with_capacity(cells + 1);
    let mut at = 0u32;
    for cell in 0..cells {
        cell_start.push(at);
        for s in starts.iter_mut() {
            let c = s[cell];
            s[cell] = at;
            at += c;
        }
    }
    cell_start.push(at);
    // Pieces write to interleaved places: relaxed atomic stores (plain stores on x86-64).
    let items: Vec<AtomicU32> = (0..n).map(|_| AtomicU32::new(0)).collect();
    keys.par_chunks(len)
        .zip(starts.par_iter_mut())
        .enumerate()
        .for_each(|(p, (ks, next))| {
            for (k, &key) in ks.iter().enumerate() {
                let slot = &mut next[key as usize];
                items[*slot as usize].store((p * len + k) as u32, Relaxed);
                *slot += 1;
            }
        });
    let order = items.into_par_iter().map(AtomicU32::into_inner).collect();
    (order, cell_start)
}

/// Where each key's items begin once sorted by key (each below `keys_below`), one entry past
/// the last: the offsets [`stable_order`] returns, for keys that are already sorted.
pub(super) fn key_starts(keys: &[u32], keys_below: usize) -> Vec<u32> {
    let mut start = vec![0u32; keys_below + 1];
    for &k in keys {
        start[k as usize + 1] += 1;
    }
    for c in 0..keys_below {
        start[c + 1] += start[c];
    }
    start
}

/// Cells of side ≥ r_cut, at least 3 per side for the stencil to be correct; boxes narrower
/// than 3 cells fall back to an all-pairs search.
pub(super) struct Grid<const D: usize> {
    pub(super) nc: usize,
    pub(super) inv_width: f64,
    pub(super) forward: Vec<[isize; D]>,
    /// The forward cells of a cell away from the box edges, as index offsets from it in runs
    /// of consecutive cells [a, b): 2 runs in d = 2, 5 in d = 3 (all positive: the last
    /// non-zero component of a forward offset is +1).
    pub(super) forward_runs: Vec<(usize, usize)>,
}

impl<const D: usize> Grid<D> {
    pub(super) fn new(bx: &PeriodicBox<D>, r_cut: f64) -> Self {
        let nc = ((bx.side() / r_cut).floor() as usize).clamp(1, i32::MAX as usize);
        let forward: Vec<[isize; D]> = (0..3usize.pow(D as u32))
            .map(|s| {
                let mut o = [0isize; D];
                let mut r = s;
                for x in o.iter_mut() {
                    *x = (r % 3) as isize - 1;
                    r /= 3;
                }
                o
            })
            .filter(|o| o.iter().rev().find(|&&x| x != 0).is_some_and(|&x| x > 0))
            .collect();
        let width = bx.side() / nc as f64;
        let mut forward_runs: Vec<(usize, usize)> = Vec::new();
        for o in &forward {
            let c = (0..D).rev().fold(0isize, |a, k| a * nc as isize + o[k]) as usize;
            match forward_runs.last_mut() {
                Some(r) if r.1 == c => r.1 = c + 1,
                _ => forward_runs.push((c, c + 1)),
            }
        }
        Self {
            nc,
            inv_width: 1.0 / width,
            forward,
            forward_runs,
        }
    }

    pub(super) fn cells(&self) -> usize {
        self.nc.pow(D as u32)
    }

    pub(super) fn coords(&self, x: &Vector<D>) -> [usize; D] {
        let mut c = [0; D];
        // Through i32: Rust's saturating cast from f64 to usize takes about twice the
        // instructions (x86-64 has no unsigned conversion), and this runs several times per
        // particle and build. Positions lie in [0, L) and nc < 2^31 (Grid::new).
        let top = self.nc as i32 - 1;
        for k in 0..D {
            c[k] = ((x[k] * self.inv_width) as i32).clamp(0, top) as usize;
        }
        c
    }

    pub(super) fn index(&self, c: &[usize; D]) -> usize {
        let mut id = 0;
        for k in (0..D).rev() {
            id = id * self.nc + c[k];
        }
        id
    }

    pub(super) fn cell_of(&self, x: &Vector<D>) -> u32 {
        self.index(&self.coords(x)) as u32
    }

    /// Start offsets per cell: where each cell's particles begin once sorted by cell.
    pub(super) fn cell_starts(&self, keys: &[u32]) -> Vec<u32> {
        key_starts(keys, self.cells())
    }

    /// The cell of every position, in parallel.
    pub(super) fn keys(&self, pos: &[Vector<D>]) -> Vec<u32> {
        pos.par_iter().map(|x| self.cell_of(x)).collect()
    }

    /// [`Self::cell_starts`] when `keys` are already in cell order; None otherwise.
    pub(super) fn sorted_cell_starts(&self, keys: &[u32]) -> Option<Vec<u32>> {
        keys.par_windows(2)
            .all(|w| w[0] <= w[1])
            .then(|| self.cell_starts(keys))
    }

    /// Returns (start offsets per cell, particle indices grouped by cell in index order).
    pub(super) fn counting_sort(&self, keys: &[u32]) -> (Vec<u32>, Vec<u32>) {
        let (items, cell_start) = stable_order(keys, self.cells());
        (cell_start, items)
    }

    /// The 3^d cells around cell c, c itself among them, wrapped at the box edges by compares
    /// (not an integer modulo per axis and cell), in a fixed order: offsets −1, 0, +1 along
    /// each axis, the first axis fastest. Needs at least 3 cells per side.
    pub(super) fn around(&self, c: &[usize; D]) -> impl Iterator<Item = usize> + '_ {
        let nc = self.nc;
        let steps: [[usize; 3]; D] = std::array::from_fn(|k| {
            let x = c[k];
            [
                if x == 0 { nc - 1 } else { x - 1 },
                x,
                if x + 1 == nc { 0 } else { x + 1 },
            ]
        });
        (0..3usize.pow(D as u32)).map(move |o| {
            let mut cc = [0usize; D];
            let mut rest = o;
            for k in 0..D {
                cc[k] = steps[k][rest % 3];
                rest /= 3;
            }
            self.index(&cc)
        })
    }

    /// Whether the forward cells of c are reached without crossing the box edge (then they
    /// are [`Self::forward_runs`] from c).
    #[inline]
    pub(super) fn inside(&self, c: &[usize; D]) -> bool {
        (0..D).all(|k| c[k] + 1 < self.nc && (k + 1 == D || c[k] >= 1))
    }

    /// The (3^d − 1)/2 "forward" neighbour cells of c (offsets whose last non-zero component is
    /// +1), in a fixed order, written into `out` with whether reaching them crosses the box
    /// edge; returns how many. With at least 3 cells per side every unordered pair of adjacent
    /// cells appears exactly once. Wraps with compares: an integer modulo here would cost more
    /// than the distance checks. For cells at the edges; the others take [`Self::forward_runs`].
    #[inline]
    pub(super) fn forward_stencil(&self, c: &[usize; D], out: &mut [(usize, bool); 13]) -> usize {
        for (slot, o) in out.iter_mut().zip(&self.forward) {
            let mut cc = [0; D];
            let mut wraps = false;
            for k in 0..D {
                let mut x = c[k] as isize + o[k];
                if x < 0 {
                    x += self.nc as isize;
                    wraps = true;
                } else if x >= self.nc as isize {
                    x -= self.nc as isize;
                    wraps = true;
                }
                cc[k] = x as usize;
            }
            *slot = (self.index(&cc), wraps);
        }
        self.forward.len()
    }
}
