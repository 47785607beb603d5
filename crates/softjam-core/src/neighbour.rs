//! Cell list plus Verlet list with a skin. Each pair is stored once (its terms are computed once),
//! under a particle whose cell is the other's or a forward one, and the holders are grouped
//! into tiles ([`Tiles`]) that the force pass works through in parallel phases, each tile in a
//! fixed order, which keeps results bit-identical for any number of threads.

use crate::tiles::Tiles;
use crate::{PeriodicBox, Vector};
use rayon::prelude::*;
use std::sync::OnceLock;

/// Particles per parallel work item when building.
const CHUNK: usize = 2048;

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum NeighbourError {
    #[error(
        "box side L = {l:.4} is too small for the neighbour cutoff {cutoff:.4} \
         (largest contact distance plus skin): L must exceed twice the cutoff, {min:.4}; \
         use more particles, a lower packing fraction or a smaller skin"
    )]
    BoxTooSmall { l: f64, cutoff: f64, min: f64 },
}

/// Stable permutation that sorts particles by the cell they sit in (new index → old index).
/// Nearby particles then sit nearby in memory, which is what makes the force loop cache-friendly.
pub fn cell_order<const D: usize>(pos: &[Vector<D>], bx: &PeriodicBox<D>, r_cut: f64) -> Vec<u32> {
    let grid = Grid::new(bx, r_cut);
    let keys: Vec<u32> = pos.par_iter().map(|x| grid.cell_of(x)).collect();
    stable_order(&keys, grid.cells())
}

/// The indices 0..n stably sorted by key (each below `cells`): a counting sort in parallel.
/// Each piece of the keys counts its cells; a cell's items then start after those of the
/// earlier cells and of the same cell in earlier pieces, so every piece scatters its own
/// indices, and the order is the same for any number of pieces.
fn stable_order(keys: &[u32], cells: usize) -> Vec<u32> {
    use std::sync::atomic::{AtomicU32, Ordering::Relaxed};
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
    let mut at = 0u32;
    for cell in 0..cells {
        for s in starts.iter_mut() {
            let c = s[cell];
            s[cell] = at;
            at += c;
        }
    }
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
    items.into_par_iter().map(AtomicU32::into_inner).collect()
}

/// Where each key's items begin once sorted by key (each below `keys_below`), one entry past
/// the last: the offsets that go with [`stable_order`].
fn key_starts(keys: &[u32], keys_below: usize) -> Vec<u32> {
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
struct Grid<const D: usize> {
    nc: usize,
    inv_width: f64,
    forward: Vec<[isize; D]>,
    /// The forward cells of a cell away from the box edges, as index offsets from it in runs
    /// of consecutive cells [a, b): 2 runs in d = 2, 5 in d = 3 (all positive: the last
    /// non-zero component of a forward offset is +1).
    forward_runs: Vec<(usize, usize)>,
}

impl<const D: usize> Grid<D> {
    fn new(bx: &PeriodicBox<D>, r_cut: f64) -> Self {
        let nc = ((bx.side() / r_cut).floor() as usize).max(1);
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

    fn cells(&self) -> usize {
        self.nc.pow(D as u32)
    }

    fn coords(&self, x: &Vector<D>) -> [usize; D] {
        let mut c = [0; D];
        for k in 0..D {
            c[k] = ((x[k] * self.inv_width) as usize).min(self.nc - 1);
        }
        c
    }

    fn index(&self, c: &[usize; D]) -> usize {
        let mut id = 0;
        for k in (0..D).rev() {
            id = id * self.nc + c[k];
        }
        id
    }

    fn cell_of(&self, x: &Vector<D>) -> u32 {
        self.index(&self.coords(x)) as u32
    }

    /// Start offsets per cell: where each cell's particles begin once sorted by cell.
    fn cell_starts(&self, keys: &[u32]) -> Vec<u32> {
        key_starts(keys, self.cells())
    }

    /// Returns (start offsets per cell, particle indices grouped by cell in index order).
    fn counting_sort(&self, keys: &[u32]) -> (Vec<u32>, Vec<u32>) {
        (self.cell_starts(keys), stable_order(keys, self.cells()))
    }

    /// Whether the forward cells of c are reached without crossing the box edge (then they
    /// are [`Self::forward_runs`] from c).
    #[inline]
    fn inside(&self, c: &[usize; D]) -> bool {
        (0..D).all(|k| c[k] + 1 < self.nc && (k + 1 == D || c[k] >= 1))
    }

    /// The (3^d − 1)/2 "forward" neighbour cells of c (offsets whose last non-zero component is
    /// +1), in a fixed order, written into `out` with whether reaching them crosses the box
    /// edge; returns how many. With at least 3 cells per side every unordered pair of adjacent
    /// cells appears exactly once. Wraps with compares: an integer modulo here would cost more
    /// than the distance checks. For cells at the edges; the others take [`Self::forward_runs`].
    #[inline]
    fn forward_stencil(&self, c: &[usize; D], out: &mut [(usize, bool); 13]) -> usize {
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

/// A Verlet list in compressed rows, each unordered pair once: each pair under one of its
/// particles (the later one inside a cell, the one in the backward cell across cells), in the
/// half rows `half[hstart[i]..hstart[i+1]]`; a pair's position there is its pair id. Pair terms
/// (the square root and the divisions) are computed once per pair in this order.
#[derive(Clone, Debug, Default)]
pub struct VerletList<const D: usize> {
    skin: f64,
    hstart: Vec<u32>,
    half: Vec<u32>,
    half_first: Vec<u32>,
    /// The holders in tiles and phases for the force pass.
    tiles: Tiles,
    /// For [`Self::neighbours`] (the analyses): per particle the holders of the pairs it is
    /// second in, made on first use; the simulator never needs it.
    incoming: OnceLock<Incoming>,
    x_build: Vec<Vector<D>>,
    builds: u64,
    /// Different for every build of every list in the process, so that what was derived from
    /// one build (the force pass's caches) can tell it is stale.
    generation: u64,
}

/// Compressed rows of the holders of each particle's incoming pairs, in pair-id order.
#[derive(Clone, Debug, Default)]
struct Incoming {
    start: Vec<u32>,
    holders: Vec<u32>,
}

/// The source of [`VerletList`] generations.
static GENERATIONS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(1);

impl<const D: usize> VerletList<D> {
    pub fn new(skin: f64) -> Self {
        Self {
            skin,
            ..Self::default()
        }
    }

    pub fn skin(&self) -> f64 {
        self.skin
    }

    /// Number of builds so far.
    pub fn builds(&self) -> u64 {
        self.builds
    }

    /// Identifies this build of this list (see the field).
    pub fn generation(&self) -> u64 {
        self.generation
    }

    /// Restores the build count of a checkpoint.
    pub fn set_builds(&mut self, builds: u64) {
        self.builds = builds;
    }

    /// Positions at the last build (for the displacement criterion, `fields::Moved`).
    pub fn build_positions(&self) -> &[Vector<D>] {
        &self.x_build
    }

    pub fn len(&self) -> usize {
        self.hstart.len().saturating_sub(1)
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Ordered pairs (twice the number of unordered pairs).
    pub fn pairs(&self) -> usize {
        2 * self.half.len()
    }

    /// Unordered pairs: the length of the half list.
    pub fn half_pairs(&self) -> usize {
        self.half.len()
    }

    /// Every neighbour of i: first the holders of its incoming pairs (in pair-id order), then
    /// its own half row.
    pub fn neighbours(&self, i: usize) -> impl Iterator<Item = u32> + '_ {
        let inc = self.incoming();
        inc.holders[inc.start[i] as usize..inc.start[i + 1] as usize]
            .iter()
            .copied()
            .chain(self.half_neighbours(i).iter().copied())
    }

    fn incoming(&self) -> &Incoming {
        self.incoming.get_or_init(|| {
            // The pair ids sorted by their second particle, stably: each particle's incoming
            // pairs in pair-id order.
            let n = self.len();
            Incoming {
                start: key_starts(&self.half, n),
                holders: stable_order(&self.half, n)
                    .into_par_iter()
                    .map(|p| self.half_first[p as usize])
                    .collect(),
            }
        })
    }

    /// The holders grouped for the force pass (see [`Tiles`]).
    pub fn tiles(&self) -> &Tiles {
        &self.tiles
    }

    /// The first particle of every half-list pair, in pair-id order (the second is `half`).
    #[inline(always)]
    pub fn pair_firsts(&self) -> &[u32] {
        &self.half_first
    }

    /// The second particle of every half-list pair, in pair-id order.
    #[inline(always)]
    pub fn pair_seconds(&self) -> &[u32] {
        &self.half
    }

    /// The neighbours whose pair i holds; pair ids are `half_offset(i)` onwards.
    #[inline(always)]
    pub fn half_neighbours(&self, i: usize) -> &[u32] {
        &self.half[self.hstart[i] as usize..self.hstart[i + 1] as usize]
    }

    /// Pair id of the first pair in i's half row.
    #[inline(always)]
    pub fn half_offset(&self, i: usize) -> usize {
        self.hstart[i] as usize
    }

    /// Heap bytes held by the list.
    pub fn bytes(&self) -> usize {
        let inc = self
            .incoming
            .get()
            .map_or(0, |c| c.start.capacity() + c.holders.capacity());
        4 * (self.hstart.capacity() + self.half.capacity() + self.half_first.capacity() + inc)
            + self.tiles.bytes()
            + self.x_build.capacity() * 8 * D
    }

    /// The largest contact cutoff the list needs: 2·R_max + skin.
    pub fn contact_cutoff(radii: &[f64], skin: f64) -> f64 {
        2.0 * radii.iter().cloned().fold(0.0, f64::max) + skin
    }

    /// Checks that the box is wide enough for minimum-image pairs within `cutoff`.
    pub fn check_box(bx: &PeriodicBox<D>, cutoff: f64) -> Result<(), NeighbourError> {
        if bx.side() > 2.0 * cutoff {
            Ok(())
        } else {
            Err(NeighbourError::BoxTooSmall {
                l: bx.side(),
                cutoff,
                min: 2.0 * cutoff,
            })
        }
    }

    /// Builds the list of pairs with r < R_i + R_j + skin.
    pub fn build(
        &mut self,
        pos: &[Vector<D>],
        radii: &[f64],
        bx: &PeriodicBox<D>,
    ) -> Result<(), NeighbourError> {
        let skin = self.skin;
        let cutoff = Self::contact_cutoff(radii, skin);
        self.build_cut(pos, bx, cutoff, &RadiiCut { radii, skin })
    }

    /// Builds the list of pairs with r² < `cut2(i, j)`, where no pair cutoff exceeds `cutoff`.
    pub fn build_with<F>(
        &mut self,
        pos: &[Vector<D>],
        bx: &PeriodicBox<D>,
        cutoff: f64,
        cut2: F,
    ) -> Result<(), NeighbourError>
    where
        F: Fn(usize, usize) -> f64 + Sync,
    {
        self.build_cut(pos, bx, cutoff, &FnCut(cut2))
    }

    fn build_cut<C: PairCut>(
        &mut self,
        pos: &[Vector<D>],
        bx: &PeriodicBox<D>,
        cutoff: f64,
        cut: &C,
    ) -> Result<(), NeighbourError> {
        let cut2 = |i: usize, j: usize| cut.cut2(i, j);
        Self::check_box(bx, cutoff)?;
        let n = pos.len();
        assert!(n < u32::MAX as usize, "fewer than 2^32 particles");
        let grid = Grid::new(bx, cutoff);
        let close = |i: usize, j: usize| {
            let d = bx.delta(&pos[i], &pos[j]);
            crate::dot(&d, &d) < cut2(i, j)
        };
        let chunks = n.div_ceil(CHUNK);
        // Half rows (j > i), built per chunk of particles in parallel, concatenated in order.
        let (rows, tiles): (Vec<ChunkRows>, Tiles) = if grid.nc < 3 {
            let rows = (0..chunks)
                .into_par_iter()
                .map(|c| {
                    let mut counts = Vec::with_capacity(CHUNK);
                    let mut list = Vec::new();
                    for i in c * CHUNK..((c + 1) * CHUNK).min(n) {
                        let before = list.len();
                        list.extend((i + 1..n).filter(|&j| close(i, j)).map(|j| j as u32));
                        counts.push((list.len() - before) as u32);
                    }
                    (counts, list)
                })
                .collect();
            (rows, Tiles::single(n))
        } else {
            let keys: Vec<u32> = pos.par_iter().map(|x| grid.cell_of(x)).collect();
            // In cell order already (the simulator re-sorts at every build): the items of a
            // cell are the particles start..end themselves, and no sort is needed.
            let sorted = keys.par_windows(2).all(|w| w[0] <= w[1]);
            let (cell_start, items) = if sorted {
                (grid.cell_starts(&keys), Vec::new())
            } else {
                grid.counting_sort(&keys)
            };
            // Where each particle sits in its cell's item list: pairs inside a cell go to the
            // earlier item, pairs with a forward cell to the particle of this cell.
            let mut slot = Vec::new();
            if !sorted {
                slot = vec![0u32; n];
                for (k, &i) in items.iter().enumerate() {
                    slot[i as usize] = k as u32;
                }
            }
            // Tiles need the holders in cell order; otherwise one tile, worked through serially.
            let tiles = if sorted {
                Tiles::for_cells::<D>(grid.nc, &cell_start)
            } else {
                Tiles::single(n)
            };
            let (items, slot, cell_start, keys) = (&items, &slot, &cell_start, &keys);
            let rows = (0..chunks)
                .into_par_iter()
                .map(|c| {
                    let mut counts = Vec::with_capacity(CHUNK);
                    // Rows written in place behind a cursor: the list is kept longer than its
                    // content (zeros), so no copy and no fill per particle.
                    let mut list = vec![0u32; CHUNK * 4];
                    let mut w = 0;
                    let mut st = [(0usize, false); 13];
                    let mut fwd: Vec<(std::ops::Range<usize>, bool)> = Vec::with_capacity(13);
                    let mut fwd_cell = usize::MAX;
                    let mut fwd_total = 0;
                    for i in c * CHUNK..((c + 1) * CHUNK).min(n) {
                        let cell = keys[i] as usize;
                        let me = if sorted { i } else { slot[i] as usize };
                        // The candidates as runs of item positions, in stencil order; cells
                        // that follow each other in memory (the next cell in x, a row of three)
                        // make one run. The forward runs are the same for every particle of a
                        // cell, so they are worked out once per cell. A run that does not cross
                        // the box edge needs no minimum image: with cells at least as wide as
                        // the cutoff and at least three a side, a pair of neighbouring cells
                        // closer than the cutoff through the edge would be more than two cells
                        // apart inside the box, so the plain difference is the minimum image
                        // whenever the pair can be close.
                        if cell != fwd_cell {
                            fwd_cell = cell;
                            fwd.clear();
                            let mut add =
                                |r: std::ops::Range<usize>, wraps: bool| match fwd.last_mut() {
                                    Some((last, w)) if last.end == r.start => {
                                        last.end = r.end;
                                        *w |= wraps;
                                    }
                                    _ => fwd.push((r, wraps)),
                                };
                            let cc = grid.coords(&pos[i]);
                            if grid.inside(&cc) {
                                // Away from the edges: the forward cells as a few runs of
                                // consecutive cells, two loads each.
                                for &(a, b) in &grid.forward_runs {
                                    add(
                                        cell_start[cell + a] as usize
                                            ..cell_start[cell + b] as usize,
                                        false,
                                    );
                                }
                            } else {
                                let m = grid.forward_stencil(&cc, &mut st);
                                for &(cell, wraps) in &st[..m] {
                                    add(
                                        cell_start[cell] as usize..cell_start[cell + 1] as usize,
                                        wraps,
                                    );
                                }
                            }
                            fwd_total = fwd.iter().map(|r| r.0.len()).sum();
                        }
                        // Every candidate is written and the cursor advances only for a close
                        // one: no branch on the outcome of each distance test.
                        let own = me + 1..cell_start[cell + 1] as usize;
                        let total = own.len() + fwd_total;
                        if w + total > list.len() {
                            list.resize(2 * list.len() + total, 0);
                        }
                        let out = &mut list[w..];
                        let mut k = 0;
                        if sorted {
                            // The rest of i's cell, and with it the next cell when that is the
                            // first forward run (the neighbour in x, most often): one run.
                            let (end, skip, wraps) = match fwd.first() {
                                Some((r, wraps)) if r.start == own.end => (r.end, 1, *wraps),
                                _ => (own.end, 0, false),
                            };
                            let scan =
                                |run: std::ops::Range<usize>, wraps: bool, out: &mut [u32]| {
                                    if wraps {
                                        scan_run::<D, C, true>(bx, pos, cut, i, run, out)
                                    } else {
                                        scan_run::<D, C, false>(bx, pos, cut, i, run, out)
                                    }
                                };
                            k += scan(own.start..end, wraps, out);
                            for (r, wraps) in &fwd[skip..] {
                                k += scan(r.clone(), *wraps, &mut out[k..]);
                            }
                        } else {
                            for r in std::iter::once(own).chain(fwd.iter().map(|r| r.0.clone())) {
                                for q in r {
                                    let j = items[q];
                                    out[k] = j;
                                    k += usize::from(close(i, j as usize));
                                }
                            }
                        }
                        w += k;
                        counts.push(k as u32);
                    }
                    list.truncate(w);
                    (counts, list)
                })
                .collect();
            (rows, tiles)
        };
        crate::reset_exact(&mut self.hstart, n + 1);
        self.hstart.push(0);
        let mut acc = 0u32;
        for (counts, _) in &rows {
            for &c in counts {
                acc += c;
                self.hstart.push(acc);
            }
        }
        let total = acc as usize;
        crate::fill_exact(&mut self.half, total, 0);
        crate::fill_exact(&mut self.half_first, total, 0);
        // Each chunk's rows copied into its own part of the flat arrays, in parallel.
        let half_parts = crate::split_lengths(&mut self.half, rows.iter().map(|r| r.1.len()));
        let first_parts =
            crate::split_lengths(&mut self.half_first, rows.iter().map(|r| r.1.len()));
        let hstart = &self.hstart;
        half_parts
            .into_par_iter()
            .zip(first_parts)
            .zip(&rows)
            .enumerate()
            .for_each(|(c, ((hp, fp), (counts, list)))| {
                hp.copy_from_slice(list);
                let mut k = 0;
                for (i, &len) in (c * CHUNK..).zip(counts) {
                    fp[k..k + len as usize].fill(i as u32);
                    k += len as usize;
                }
                debug_assert_eq!(
                    hstart[c * CHUNK + counts.len()] - hstart[c * CHUNK],
                    k as u32
                );
            });
        drop(rows);
        self.tiles = tiles;
        self.incoming = OnceLock::new();
        crate::reset_exact(&mut self.x_build, n);
        self.x_build.par_extend(pos.par_iter().copied());
        self.builds += 1;
        self.generation = GENERATIONS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        Ok(())
    }
}

/// One chunk's half rows: the row lengths and the rows one after the other.
type ChunkRows = (Vec<u32>, Vec<u32>);

/// The squared cutoff of each pair.
trait PairCut: Sync {
    fn cut2(&self, i: usize, j: usize) -> f64;

    /// cut2(i, j) for the j of a run, in order.
    fn cut2_run(&self, i: usize, run: std::ops::Range<usize>) -> impl Iterator<Item = f64> + '_ {
        run.map(move |j| self.cut2(i, j))
    }
}

/// (R_i + R_j + skin)², the simulator's list.
struct RadiiCut<'a> {
    radii: &'a [f64],
    skin: f64,
}

impl PairCut for RadiiCut<'_> {
    #[inline(always)]
    fn cut2(&self, i: usize, j: usize) -> f64 {
        let c = self.radii[i] + self.radii[j] + self.skin;
        c * c
    }

    /// The radii of the run read in step with the positions, R_i once.
    #[inline(always)]
    fn cut2_run(&self, i: usize, run: std::ops::Range<usize>) -> impl Iterator<Item = f64> + '_ {
        let (ri, skin) = (self.radii[i], self.skin);
        self.radii[run].iter().map(move |&rj| {
            let c = ri + rj + skin;
            c * c
        })
    }
}

struct FnCut<F>(F);

impl<F: Fn(usize, usize) -> f64 + Sync> PairCut for FnCut<F> {
    #[inline(always)]
    fn cut2(&self, i: usize, j: usize) -> f64 {
        (self.0)(i, j)
    }
}

/// Writes every j of `run` (particles in cell order) to `out` and keeps the close ones at the
/// front; returns how many. Not inlined: as a function of its own its slices are known not to
/// overlap `out`, so they stay in registers instead of being reloaded per candidate. Without
/// `WRAP` the plain difference is taken (a run that does not cross the box edge).
#[inline(never)]
fn scan_run<const D: usize, C: PairCut, const WRAP: bool>(
    bx: &PeriodicBox<D>,
    pos: &[Vector<D>],
    cut: &C,
    i: usize,
    run: std::ops::Range<usize>,
    out: &mut [u32],
) -> usize {
    let xi = pos[i];
    let mut k = 0;
    let out = &mut out[..run.len()];
    let cuts = cut.cut2_run(i, run.clone());
    for ((j, xj), c2) in (run.start..).zip(&pos[run]).zip(cuts) {
        let mut r2 = 0.0;
        for a in 0..D {
            let d = xi[a] - xj[a];
            let d = if WRAP { bx.image1(d) } else { d };
            r2 += d * d;
        }
        out[k] = j as u32;
        k += usize::from(r2 < c2);
    }
    k
}

/// All pairs j ≠ i with r² < cut2(i, j) by brute force, each row sorted: the reference for tests.
pub fn brute_force<const D: usize>(
    pos: &[Vector<D>],
    bx: &PeriodicBox<D>,
    cut2: impl Fn(usize, usize) -> f64,
) -> Vec<Vec<u32>> {
    (0..pos.len())
        .map(|i| {
            (0..pos.len())
                .filter(|&j| {
                    let d = bx.delta(&pos[i], &pos[j]);
                    j != i && crate::dot(&d, &d) < cut2(i, j)
                })
                .map(|j| j as u32)
                .collect()
        })
        .collect()
}

/// A cell grid over all particles for fixed-radius queries around a few of them (tracers):
/// O(N) to build, O(3^d cells) per query.
pub struct RadiusQuery<'a, const D: usize> {
    pos: &'a [Vector<D>],
    bx: PeriodicBox<D>,
    radius: f64,
    grid: Grid<D>,
    cell_start: Vec<u32>,
    items: Vec<u32>,
}

impl<'a, const D: usize> RadiusQuery<'a, D> {
    /// `radius` must be below L/2 so that minimum images are unique.
    pub fn new(
        pos: &'a [Vector<D>],
        bx: &PeriodicBox<D>,
        radius: f64,
    ) -> Result<Self, NeighbourError> {
        if !(bx.side() > 2.0 * radius) {
            return Err(NeighbourError::BoxTooSmall {
                l: bx.side(),
                cutoff: radius,
                min: 2.0 * radius,
            });
        }
        let grid = Grid::new(bx, radius);
        let keys: Vec<u32> = pos.iter().map(|x| grid.cell_of(x)).collect();
        let (cell_start, items) = grid.counting_sort(&keys);
        Ok(Self {
            pos,
            bx: *bx,
            radius,
            grid,
            cell_start,
            items,
        })
    }

    /// Indices j ≠ i with |r_i − r_j| < radius, unsorted.
    pub fn around(&self, i: usize, out: &mut Vec<u32>) {
        let xi = self.pos[i];
        let r2 = self.radius * self.radius;
        let mut test = |j: u32| {
            let d = self.bx.delta(&xi, &self.pos[j as usize]);
            if j as usize != i && crate::dot(&d, &d) < r2 {
                out.push(j);
            }
        };
        if self.grid.nc < 3 {
            (0..self.pos.len() as u32).for_each(&mut test);
            return;
        }
        let c = self.grid.coords(&xi);
        for s in 0..3usize.pow(D as u32) {
            let mut cc = [0; D];
            let mut r = s;
            for k in 0..D {
                let o = r % 3;
                r /= 3;
                cc[k] = (c[k] + self.grid.nc + o - 1) % self.grid.nc;
            }
            let cell = self.grid.index(&cc);
            for &j in
                &self.items[self.cell_start[cell] as usize..self.cell_start[cell + 1] as usize]
            {
                test(j);
            }
        }
    }
}
