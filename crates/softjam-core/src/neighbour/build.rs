//! Building the Verlet list: per chunk of particles (in cell order) the close candidates of
//! the forward cells, then the rows, the tiles and the build positions.

use super::lanes::{LanePositions, Run, GROUP};
use super::{CellSort, Grid, NeighbourError, VerletList, CHUNK, GENERATIONS};
use crate::tiles::Tiles;
use crate::{PeriodicBox, Vector};
use rayon::prelude::*;
use std::sync::OnceLock;

impl<const D: usize> VerletList<D> {
    /// Builds the list of pairs with r < R_i + R_j + skin.
    pub fn build(
        &mut self,
        pos: &[Vector<D>],
        radii: &[f64],
        bx: &PeriodicBox<D>,
    ) -> Result<(), NeighbourError> {
        let skin = self.skin;
        let cutoff = Self::contact_cutoff(radii, skin);
        self.build_cut(pos, bx, cutoff, &RadiiCut { radii, skin }, None)
    }

    /// [`Self::build`] for particles that `sort` has just put in cell order (`pos` and `radii`
    /// permuted by `sort.order`): where each cell begins is taken from the sort instead of
    /// each particle's cell being worked out again. A sort for another cutoff or another
    /// number of particles is ignored (the list is then built as by [`Self::build`]).
    pub fn build_sorted(
        &mut self,
        pos: &[Vector<D>],
        radii: &[f64],
        bx: &PeriodicBox<D>,
        sort: &CellSort,
    ) -> Result<(), NeighbourError> {
        let skin = self.skin;
        let cutoff = Self::contact_cutoff(radii, skin);
        let fits = sort.r_cut == cutoff && sort.cell_start.last() == Some(&(pos.len() as u32));
        let sort = fits.then_some(sort);
        self.build_cut(pos, bx, cutoff, &RadiiCut { radii, skin }, sort)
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
        self.build_cut(pos, bx, cutoff, &FnCut(cut2), None)
    }

    fn build_cut<C: PairCut>(
        &mut self,
        pos: &[Vector<D>],
        bx: &PeriodicBox<D>,
        cutoff: f64,
        cut: &C,
        sort: Option<&CellSort>,
    ) -> Result<(), NeighbourError> {
        let cut2 = |i: usize, j: usize| cut.cut2(i, j);
        Self::check_box(bx, cutoff)?;
        // The old build's 1/D_ij go first, so the build's transient buffers take their place
        // instead of adding to the peak (the force pass's other caches went before the sort).
        self.inv_diameters = Vec::new();
        self.build_cells.clear();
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
            // In cell order already (the simulator re-sorts at every build and hands over its
            // sort): the items of a cell are the particles start..end themselves, and no sort
            // is needed.
            let (keys, own_start, items, sorted) = match sort {
                Some(_) => (Vec::new(), Vec::new(), Vec::new(), true),
                None => {
                    let keys = grid.keys(pos);
                    match grid.sorted_cell_starts(&keys) {
                        Some(start) => (keys, start, Vec::new(), true),
                        None => {
                            let (start, items) = grid.counting_sort(&keys);
                            (keys, start, items, false)
                        }
                    }
                }
            };
            let cell_start: &[u32] = sort.map_or(&own_start, |s| &s.cell_start);
            debug_assert_eq!(cell_start.len(), grid.cells() + 1);
            if sorted {
                // Kept for `covers_contacts`, in the capacity of the last build's (made fresh
                // for each list, they came back as new pages: eleven more faults a rebuild).
                self.build_cells.extend_from_slice(cell_start);
            }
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
                Tiles::for_cells::<D>(grid.nc, cell_start)
            } else {
                Tiles::single(n)
            };
            let (items, slot) = (&items, &slot);
            // Runs of consecutive particles in d = 3: their distance tests go four at a time
            // where the build has AVX2. In d = 2 the same vector scan takes 10 % fewer
            // instructions for the whole build (callgrind), but the copy it needs (three arrays
            // of N + 4 values, just above glibc's mmap threshold at N = 2^14) comes back as
            // fresh pages at every rebuild: 52 minor faults a rebuild at 2^14, and the
            // simulator's rebuild was 6 % slower there on one thread, and no faster on two or
            // at 2^16; so d = 2 keeps the scalar scan.
            let avx2 = cfg!(all(target_arch = "x86_64", target_feature = "avx2"));
            let lanes = if sorted && D == 3 && avx2 {
                cut.lanes(pos)
            } else {
                None
            };
            let lanes = lanes.as_ref();
            let rows = (0..chunks)
                .into_par_iter()
                .map(|c| {
                    let mut counts = Vec::with_capacity(CHUNK);
                    // Rows written in place behind a cursor: the list is kept longer than its
                    // content (zeros), so no copy and no fill per particle.
                    let mut list = vec![0u32; CHUNK * 4];
                    let mut w = 0;
                    let mut st = [(0usize, false); 13];
                    let mut fwd: Vec<Run> = Vec::with_capacity(13);
                    let mut runs: Vec<Run> = Vec::with_capacity(14);
                    let mut fwd_cell = usize::MAX;
                    let mut fwd_total = 0;
                    let mut walk = cell_start.partition_point(|&s| s as usize <= c * CHUNK) - 1;
                    for i in c * CHUNK..((c + 1) * CHUNK).min(n) {
                        // In cell order a particle's cell is the last one starting at or
                        // before it: walked to from the chunk's first, no key per particle.
                        let cell = if sorted {
                            while cell_start[walk + 1] as usize <= i {
                                walk += 1;
                            }
                            debug_assert_eq!(grid.cell_of(&pos[i]) as usize, walk);
                            walk
                        } else {
                            keys[i] as usize
                        };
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
                        // Room for a whole group after the last close candidate.
                        if w + total + GROUP > list.len() {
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
                            if let Some(lanes) = lanes {
                                runs.clear();
                                runs.push((own.start..end, wraps));
                                runs.extend_from_slice(&fwd[skip..]);
                                k = lanes.scan(bx, i, &runs, out);
                            } else {
                                let scan = |run: std::ops::Range<usize>, wraps, out: &mut [u32]| {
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
        let radii = cut.radii();
        crate::fill_exact(&mut self.half, total, 0);
        crate::fill_exact(&mut self.half_first, total, 0);
        crate::fill_exact(&mut self.inv_diameters, radii.map_or(0, |_| total), 0.0);
        // Each chunk's rows copied into its own part of the flat arrays, in parallel, with
        // the pairs' 1/D_ij while the rows are in cache.
        let lengths = || rows.iter().map(|r| r.1.len());
        let half_parts = crate::split_lengths(&mut self.half, lengths());
        let first_parts = crate::split_lengths(&mut self.half_first, lengths());
        let inv_parts = match radii {
            Some(_) => crate::split_lengths(&mut self.inv_diameters, lengths()),
            None => rows.iter().map(|_| &mut [][..]).collect(),
        };
        let hstart = &self.hstart;
        half_parts
            .into_par_iter()
            .zip(first_parts)
            .zip(inv_parts)
            .zip(&rows)
            .enumerate()
            .for_each(|(c, (((hp, fp), ip), (counts, list)))| {
                hp.copy_from_slice(list);
                let mut k = 0;
                for (i, &len) in (c * CHUNK..).zip(counts) {
                    let row = k..k + len as usize;
                    fp[row.clone()].fill(i as u32);
                    if let Some(radii) = radii {
                        let ri = radii[i];
                        for (x, &j) in ip[row.clone()].iter_mut().zip(&list[row]) {
                            *x = 1.0 / (ri + radii[j as usize]);
                        }
                    }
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
        self.from_radii = cut.radii().is_some();
        crate::reset_exact(&mut self.x_build, n);
        self.x_build.par_extend(pos.par_iter().copied());
        self.cutoff = cutoff;
        self.builds += 1;
        self.generation = GENERATIONS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        Ok(())
    }
}

/// One chunk's half rows: the row lengths and the rows one after the other.
type ChunkRows = (Vec<u32>, Vec<u32>);

/// The squared cutoff of each pair.
pub(super) trait PairCut: Sync {
    fn cut2(&self, i: usize, j: usize) -> f64;

    /// The radii the cutoffs come from, if they do.
    fn radii(&self) -> Option<&[f64]> {
        None
    }

    /// The positions and radii for the four-lane scan, when the cutoffs come from radii.
    fn lanes<const D: usize>(&self, _pos: &[Vector<D>]) -> Option<LanePositions<D>> {
        None
    }

    /// cut2(i, j) for the j of a run, in order.
    fn cut2_run(&self, i: usize, run: std::ops::Range<usize>) -> impl Iterator<Item = f64> + '_ {
        run.map(move |j| self.cut2(i, j))
    }
}

/// (R_i + R_j + skin)², the simulator's list.
pub(super) struct RadiiCut<'a> {
    pub(super) radii: &'a [f64],
    pub(super) skin: f64,
}

impl PairCut for RadiiCut<'_> {
    #[inline(always)]
    fn cut2(&self, i: usize, j: usize) -> f64 {
        let c = self.radii[i] + self.radii[j] + self.skin;
        c * c
    }

    fn radii(&self) -> Option<&[f64]> {
        Some(self.radii)
    }

    fn lanes<const D: usize>(&self, pos: &[Vector<D>]) -> Option<LanePositions<D>> {
        Some(LanePositions::new(pos, self.radii, self.skin))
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
pub(super) fn scan_run<const D: usize, C: PairCut, const WRAP: bool>(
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
