//! Cell list plus Verlet list with a skin. The list is full (each pair appears under both
//! particles), so forces can be summed per particle in parallel with a fixed order and no
//! scatter, which keeps results bit-identical for any number of threads.

use crate::{PeriodicBox, Vector};
use rayon::prelude::*;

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
    let keys: Vec<u32> = pos.iter().map(|x| grid.cell_of(x)).collect();
    let (cell_start, items) = grid.counting_sort(&keys);
    debug_assert_eq!(cell_start.len(), grid.cells() + 1);
    items
}

/// Cells of side ≥ r_cut, at least 3 per side for the stencil to be correct; boxes narrower
/// than 3 cells fall back to an all-pairs search.
struct Grid<const D: usize> {
    nc: usize,
    width: f64,
}

impl<const D: usize> Grid<D> {
    fn new(bx: &PeriodicBox<D>, r_cut: f64) -> Self {
        let nc = ((bx.side() / r_cut).floor() as usize).max(1);
        Self { nc, width: bx.side() / nc as f64 }
    }

    fn cells(&self) -> usize {
        self.nc.pow(D as u32)
    }

    fn coords(&self, x: &Vector<D>) -> [usize; D] {
        let mut c = [0; D];
        for k in 0..D {
            c[k] = ((x[k] / self.width) as usize).min(self.nc - 1);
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

    /// Returns (start offsets per cell, particle indices grouped by cell in index order).
    fn counting_sort(&self, keys: &[u32]) -> (Vec<u32>, Vec<u32>) {
        let mut start = vec![0u32; self.cells() + 1];
        for &k in keys {
            start[k as usize + 1] += 1;
        }
        for c in 0..self.cells() {
            start[c + 1] += start[c];
        }
        let mut fill = start.clone();
        let mut items = vec![0u32; keys.len()];
        for (i, &k) in keys.iter().enumerate() {
            items[fill[k as usize] as usize] = i as u32;
            fill[k as usize] += 1;
        }
        (start, items)
    }

    /// The 3^d neighbouring cells of c (c included), in a fixed order.
    fn stencil(&self, c: &[usize; D]) -> Vec<usize> {
        let mut out = Vec::with_capacity(3usize.pow(D as u32));
        for s in 0..3usize.pow(D as u32) {
            let mut cc = [0; D];
            let mut r = s;
            for k in 0..D {
                let o = r % 3;
                r /= 3;
                cc[k] = (c[k] + self.nc + o - 1) % self.nc;
            }
            out.push(self.index(&cc));
        }
        out
    }
}

/// A Verlet list in compressed rows: the neighbours of i are `nbr[start[i]..start[i+1]]`.
#[derive(Clone, Debug, Default)]
pub struct VerletList<const D: usize> {
    skin: f64,
    start: Vec<u32>,
    nbr: Vec<u32>,
    x_build: Vec<Vector<D>>,
    builds: u64,
}

impl<const D: usize> VerletList<D> {
    pub fn new(skin: f64) -> Self {
        Self { skin, ..Self::default() }
    }

    pub fn skin(&self) -> f64 {
        self.skin
    }

    /// Number of builds so far.
    pub fn builds(&self) -> u64 {
        self.builds
    }

    /// Positions at the last build (for the half-skin displacement criterion).
    pub fn build_positions(&self) -> &[Vector<D>] {
        &self.x_build
    }

    pub fn len(&self) -> usize {
        self.start.len().saturating_sub(1)
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn pairs(&self) -> usize {
        self.nbr.len()
    }

    #[inline(always)]
    pub fn neighbours(&self, i: usize) -> &[u32] {
        &self.nbr[self.start[i] as usize..self.start[i + 1] as usize]
    }

    /// Heap bytes held by the list.
    pub fn bytes(&self) -> usize {
        self.start.capacity() * 4 + self.nbr.capacity() * 4 + self.x_build.capacity() * 8 * D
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
            Err(NeighbourError::BoxTooSmall { l: bx.side(), cutoff, min: 2.0 * cutoff })
        }
    }

    /// Builds the list of pairs with r < R_i + R_j + skin.
    pub fn build(&mut self, pos: &[Vector<D>], radii: &[f64], bx: &PeriodicBox<D>) -> Result<(), NeighbourError> {
        let skin = self.skin;
        let cutoff = Self::contact_cutoff(radii, skin);
        self.build_with(pos, bx, cutoff, |i, j| {
            let c = radii[i] + radii[j] + skin;
            c * c
        })
    }

    /// Builds the list of pairs with r² < `cut2(i, j)`, where no pair cutoff exceeds `cutoff`.
    pub fn build_with<F>(&mut self, pos: &[Vector<D>], bx: &PeriodicBox<D>, cutoff: f64, cut2: F) -> Result<(), NeighbourError>
    where
        F: Fn(usize, usize) -> f64 + Sync,
    {
        Self::check_box(bx, cutoff)?;
        let n = pos.len();
        let grid = Grid::new(bx, cutoff);
        let rows: Vec<(Vec<u32>, Vec<u32>)> = if grid.nc < 3 {
            (0..n)
                .collect::<Vec<_>>()
                .par_chunks(CHUNK)
                .map(|is| {
                    let mut counts = Vec::with_capacity(is.len());
                    let mut list = Vec::new();
                    for &i in is {
                        let before = list.len();
                        for j in 0..n {
                            if j != i && crate::dot(&bx.delta(&pos[i], &pos[j]), &bx.delta(&pos[i], &pos[j])) < cut2(i, j) {
                                list.push(j as u32);
                            }
                        }
                        counts.push((list.len() - before) as u32);
                    }
                    (counts, list)
                })
                .collect()
        } else {
            let keys: Vec<u32> = pos.iter().map(|x| grid.cell_of(x)).collect();
            let (cell_start, items) = grid.counting_sort(&keys);
            (0..n)
                .collect::<Vec<_>>()
                .par_chunks(CHUNK)
                .map(|is| {
                    let mut counts = Vec::with_capacity(is.len());
                    let mut list = Vec::with_capacity(is.len() * 16);
                    for &i in is {
                        let before = list.len();
                        let xi = pos[i];
                        for c in grid.stencil(&grid.coords(&xi)) {
                            for &j in &items[cell_start[c] as usize..cell_start[c + 1] as usize] {
                                let j = j as usize;
                                if j == i {
                                    continue;
                                }
                                let d = bx.delta(&xi, &pos[j]);
                                if crate::dot(&d, &d) < cut2(i, j) {
                                    list.push(j as u32);
                                }
                            }
                        }
                        counts.push((list.len() - before) as u32);
                    }
                    (counts, list)
                })
                .collect()
        };
        self.start.clear();
        self.start.reserve(n + 1);
        self.start.push(0);
        self.nbr.clear();
        let mut acc = 0u32;
        for (counts, list) in &rows {
            for &c in counts {
                acc += c;
                self.start.push(acc);
            }
            self.nbr.extend_from_slice(list);
        }
        self.x_build.clear();
        self.x_build.extend_from_slice(pos);
        self.builds += 1;
        Ok(())
    }

    /// Largest squared displacement since the last build.
    pub fn max_displacement2(&self, pos: &[Vector<D>], bx: &PeriodicBox<D>) -> f64 {
        pos.par_iter()
            .zip(self.x_build.par_iter())
            .map(|(a, b)| {
                let d = bx.delta(a, b);
                crate::dot(&d, &d)
            })
            .reduce(|| 0.0, f64::max)
    }

    /// True when some particle moved more than half the skin since the last build.
    pub fn is_stale(&self, pos: &[Vector<D>], bx: &PeriodicBox<D>) -> bool {
        self.x_build.len() != pos.len() || self.max_displacement2(pos, bx) > 0.25 * self.skin * self.skin
    }
}

/// All pairs j ≠ i with r² < cut2(i, j) by brute force, each row sorted: the reference for tests.
pub fn brute_force<const D: usize>(pos: &[Vector<D>], bx: &PeriodicBox<D>, cut2: impl Fn(usize, usize) -> f64) -> Vec<Vec<u32>> {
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
