//! Fixed-radius queries: brute force (the tests' reference) and a cell grid around a few
//! particles.

use super::{Grid, NeighbourError};
use crate::{PeriodicBox, Vector};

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
        for cell in self.grid.around(&self.grid.coords(&xi)) {
            for &j in
                &self.items[self.cell_start[cell] as usize..self.cell_start[cell + 1] as usize]
            {
                test(j);
            }
        }
    }
}
