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

mod build;
mod cover;
mod grid;
mod lanes;
mod query;

pub use cover::block_tops;
pub use grid::{cell_order, cell_sort, CellSort};
use grid::{stable_order, Grid};
pub use query::{brute_force, RadiusQuery};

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
    /// 1/(R_i + R_j) of every pair in pair-id order, worked out while the rows are copied
    /// (the force pass's 1/D_ij) when the list is built from radii; empty after
    /// [`Self::build_with`].
    inv_diameters: Vec<f64>,
    /// The holders in tiles and phases for the force pass.
    tiles: Tiles,
    /// For [`Self::neighbours`] (the analyses): per particle the holders of the pairs it is
    /// second in, made on first use; the simulator never needs it.
    incoming: OnceLock<Incoming>,
    x_build: Vec<Vector<D>>,
    /// Whether the pairs were chosen by the radii ([`Self::build`], [`Self::build_sorted`]).
    from_radii: bool,
    /// For [`Self::covers_contacts`]: where each cell's particles began at the build (empty
    /// when the build was not in cell order).
    build_cells: Vec<u32>,
    /// No pair of the list was farther apart than this at its build.
    cutoff: f64,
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

    /// No pair of the list was farther apart (minimum image) than this at its build.
    pub fn cutoff(&self) -> f64 {
        self.cutoff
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
            let (order, start) = stable_order(&self.half, self.len());
            Incoming {
                start,
                holders: order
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

    /// 1/(R_i + R_j) of every half-list pair, in pair-id order, for the radii the list was
    /// built with; empty when it was built with a cutoff function ([`Self::build_with`]).
    #[inline(always)]
    pub fn inverse_diameters(&self) -> &[f64] {
        &self.inv_diameters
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
            .map_or(0, |c| c.start.capacity() + c.holders.capacity())
            + self.build_cells.capacity();
        4 * (self.hstart.capacity() + self.half.capacity() + self.half_first.capacity() + inc)
            + 8 * self.inv_diameters.capacity()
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
}
