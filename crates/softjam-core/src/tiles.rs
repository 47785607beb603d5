//! Holder ranges of the force pass, grouped into tiles and phases so that the tiles of one phase
//! can add their pair forces to both particles of each pair in parallel without ever writing
//! the same particle.
//!
//! The half list holds each pair under a particle whose cell is the other's or one of its
//! forward cells: offsets −1, 0 or +1 in every component, the last non-zero one +1. So a holder
//! in cell c writes to cells within ±1 of c in the component d − 2 (the "band" axis) and c or
//! c + 1 in the slowest component d − 1 (the "slab" axis). A tile is the cells of one slab (a
//! run of layers along d − 1) and one band (a run of rows along d − 2). With an even number of
//! slabs and an even number of bands, each band at least two rows wide, two tiles whose slabs
//! have the same parity and whose bands have the same parity write disjoint sets of particles:
//! a same-parity slab is at least one whole slab away (past the +1 layer), a same-parity band
//! one whole band of ≥ 2 rows (past the ±1 rows). The four parity classes are the phases.
//! The tiling depends on the grid only, never on the number of threads, and each tile is worked
//! through in order, so the sums come out the same for any number of threads.

/// Phases per force pass (slab parity × band parity).
pub const PHASES: usize = 4;

/// Tiles wanted per phase, so that a phase splits evenly over the threads. Bands are cut only
/// when the slabs alone give fewer (small boxes in d = 3): two more phases, each a wait for the
/// slowest thread. 12: of 8, 12, 16, 32 and 64 the fastest at N = 2^14 and 2^16 in d = 3
/// (16 and 13 tiles a phase there).
const TILES_PER_PHASE: usize = 12;

#[derive(Clone, Debug, Default, PartialEq)]
pub struct Tiles {
    /// Holder ranges (particles lo..hi), tile after tile, phase after phase.
    ranges: Vec<(u32, u32)>,
    /// Per tile, its first range; one entry past the last tile.
    tile_start: Vec<u32>,
    /// Per phase, its first tile; one entry past the last phase.
    phase_start: [u32; PHASES + 1],
}

impl Tiles {
    /// All n particles as one tile (a list not built in cell order): worked through serially.
    pub fn single(n: usize) -> Self {
        Self {
            ranges: vec![(0, n as u32)],
            tile_start: vec![0, 1],
            phase_start: [0, 1, 1, 1, 1],
        }
    }

    /// The tiles of particles sorted by cell on a grid of `nc ≥ 3` cells a side (cell index
    /// Σ c_k nc^k), cell c holding particles `cell_start[c]..cell_start[c + 1]`.
    pub fn for_cells<const D: usize>(nc: usize, cell_start: &[u32]) -> Self {
        assert!(nc >= 3 && D >= 2, "tiles need at least 3 cells a side");
        assert_eq!(cell_start.len(), nc.pow(D as u32) + 1);
        // An even number of slabs, one layer each; the last takes two when nc is odd.
        let slabs = nc & !1;
        let slab_of = |z: usize| z.min(slabs - 1);
        let per_phase = slabs / 2;
        let bands = if per_phase >= TILES_PER_PHASE || nc < 4 {
            1
        } else {
            (2 * TILES_PER_PHASE.div_ceil(per_phase)).min((nc / 2) & !1)
        };
        let band_of = |y: usize| y * bands / nc;
        let row = nc.pow(D as u32 - 2);
        let layer = row * nc;
        // Per tile (slab, band), one cell range per layer: rows of a band are consecutive.
        let mut tiles: Vec<Vec<(u32, u32)>> = vec![Vec::new(); slabs * bands];
        for z in 0..nc {
            let mut y = 0;
            while y < nc {
                let b = band_of(y);
                let mut y1 = y;
                while y1 < nc && band_of(y1) == b {
                    y1 += 1;
                }
                let (c0, c1) = (z * layer + y * row, z * layer + y1 * row);
                let (lo, hi) = (cell_start[c0], cell_start[c1]);
                if hi > lo {
                    tiles[slab_of(z) * bands + b].push((lo, hi));
                }
                y = y1;
            }
        }
        let phase_of = |t: usize| 2 * ((t / bands) % 2) + (t % bands) % 2;
        let mut out = Self::default();
        out.tile_start.push(0);
        for p in 0..PHASES {
            out.phase_start[p] = (out.tile_start.len() - 1) as u32;
            for (t, ranges) in tiles.iter().enumerate() {
                if phase_of(t) == p && !ranges.is_empty() {
                    out.ranges.extend_from_slice(ranges);
                    out.tile_start.push(out.ranges.len() as u32);
                }
            }
        }
        out.phase_start[PHASES] = (out.tile_start.len() - 1) as u32;
        out
    }

    pub fn count(&self) -> usize {
        self.tile_start.len().saturating_sub(1)
    }

    /// The tiles of phase p.
    pub fn phase(&self, p: usize) -> std::ops::Range<usize> {
        self.phase_start[p] as usize..self.phase_start[p + 1] as usize
    }

    /// Tile t's holder ranges, in the order they are worked through.
    pub fn ranges(&self, t: usize) -> &[(u32, u32)] {
        &self.ranges[self.tile_start[t] as usize..self.tile_start[t + 1] as usize]
    }

    pub fn bytes(&self) -> usize {
        self.ranges.capacity() * 8 + self.tile_start.capacity() * 4
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Cells a side → (slabs, bands) as the tiling cuts them: the counts the write-disjointness
    /// argument needs (even, bands at least two rows wide).
    fn cut(nc: usize, d: u32) -> (usize, usize) {
        let starts: Vec<u32> = (0..=nc.pow(d) as u32).collect();
        let t = match d {
            2 => Tiles::for_cells::<2>(nc, &starts),
            _ => Tiles::for_cells::<3>(nc, &starts),
        };
        let row = nc.pow(d - 2) as u32;
        let layer = row * nc as u32;
        // Each range is one layer's rows of one band; count the distinct layers and bands.
        let mut layers = std::collections::BTreeSet::new();
        let mut widths = std::collections::BTreeSet::new();
        let mut tiles_per_layer = std::collections::BTreeMap::new();
        for k in 0..t.count() {
            for &(lo, hi) in t.ranges(k) {
                layers.insert(lo / layer);
                widths.insert((hi - lo) / row);
                *tiles_per_layer.entry(lo / layer).or_insert(0usize) += 1;
            }
        }
        assert_eq!(layers.len(), nc);
        let bands = *tiles_per_layer.values().next().expect("a layer");
        assert!(tiles_per_layer.values().all(|&b| b == bands));
        if bands > 1 {
            assert!(
                bands % 2 == 0 && widths.iter().all(|&w| w >= 2),
                "nc {nc}: {widths:?}"
            );
        }
        (nc & !1, bands)
    }

    #[test]
    fn bands_are_even_and_at_least_two_rows_wide() {
        for nc in 3..40 {
            for d in [2, 3] {
                let (slabs, bands) = cut(nc, d);
                assert_eq!(slabs % 2, 0);
                assert!(bands == 1 || bands * 2 <= nc, "nc {nc}: {bands} bands");
                // Enough tiles per phase to share out, where the box has the room.
                if nc >= 8 {
                    assert!(slabs / 2 * bands.div_ceil(2) >= TILES_PER_PHASE.min(nc / 2));
                }
            }
        }
    }
}
