//! Holder ranges of the force pass, grouped into tiles and phases so that the tiles of one phase
//! can add their pair forces to both particles of each pair in parallel without ever writing
//! the same particle.
//!
//! The half list holds each pair under a particle whose cell is the other's or one of its
//! forward cells: offsets −1, 0 or +1 in every component, the last non-zero one +1. So a holder
//! in cell c writes to cells within ±1 of c in the component d − 2 (the "band" axis) and c or
//! c + 1 in the slowest component d − 1 (the layer axis). The layers are cut into chunks of at
//! least two consecutive layers. The holders of a chunk's layers but its last write only
//! inside the chunk; those of its last layer write that layer and the first of the next chunk.
//! So the chunks' bodies can run side by side, then the chunks' last layers: two chunks' last
//! layers are at least two layers apart. Along the band axis a tile is one band (a run of
//! rows); with an even number of bands, each at least two rows wide, two bands of the same
//! parity are a whole band of ≥ 2 rows apart (past the ±1 rows). A phase is (body or last
//! layer) × band parity. Bodies and last layers, rather than the even and odd layers of slabs
//! one layer thick, because that splits evenly over two threads whatever the number of
//! layers: 26 one-layer slabs (d = 3, N = 2^16) make two phases of 13 tiles, 7 for one thread
//! and 6 for the other.
//! The tiling depends on the grid only, never on the number of threads, and each tile is worked
//! through in order, so the sums come out the same for any number of threads.

/// Phases per force pass ((body or last layer) × band parity).
pub const PHASES: usize = 4;

/// Tiles wanted per phase, so that a phase splits evenly over the threads: the number of
/// chunks (an even number, so that halves of the chunks hold halves of the layers). Bands are
/// cut only when the box has too few layers for that many chunks (small boxes in d = 3): two
/// more phases, each a wait for the slowest thread. 12: of 8, 12, 16, 32 and 64 the fastest at
/// N = 2^14 and 2^16 in d = 3 with one-layer slabs.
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
        // Chunks of at least two layers, an even number of them where there is room.
        let chunks = (TILES_PER_PHASE.min(nc / 2) & !1).max(1);
        let chunk_of = |z: usize| z * chunks / nc;
        let last = |z: usize| z + 1 == nc || chunk_of(z + 1) != chunk_of(z);
        let bands = if chunks >= TILES_PER_PHASE || nc < 4 {
            1
        } else {
            (2 * TILES_PER_PHASE.div_ceil(chunks)).min((nc / 2) & !1)
        };
        // The rows y0..y1 of each band, the same in every layer: worked out once (per row of
        // every layer it was an integer division, 19 µs of a 2^14 rebuild in d = 2).
        let band_rows: Vec<(usize, usize)> = {
            let band_of = |y: usize| y * bands / nc;
            let mut rows = Vec::with_capacity(bands);
            let mut y = 0;
            while y < nc {
                let mut y1 = y;
                while y1 < nc && band_of(y1) == band_of(y) {
                    y1 += 1;
                }
                rows.push((y, y1));
                y = y1;
            }
            rows
        };
        let row = nc.pow(D as u32 - 2);
        let layer = row * nc;
        // Per tile (chunk, last layer or not, band), one cell range per layer (rows of a band
        // are consecutive), joined where the next layer's range follows on (one band).
        let mut tiles: Vec<Vec<(u32, u32)>> = vec![Vec::new(); chunks * 2 * bands];
        for z in 0..nc {
            let first = (2 * chunk_of(z) + usize::from(last(z))) * bands;
            for (b, &(y, y1)) in band_rows.iter().enumerate() {
                let (c0, c1) = (z * layer + y * row, z * layer + y1 * row);
                let (lo, hi) = (cell_start[c0], cell_start[c1]);
                let tile = &mut tiles[first + b];
                match tile.last_mut() {
                    Some(r) if r.1 == lo => r.1 = hi,
                    _ if hi > lo => tile.push((lo, hi)),
                    _ => {}
                }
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

    /// The tiles of a grid of nc^d cells with one particle each, so that particle = cell.
    fn grid_tiles(nc: usize, d: u32) -> Tiles {
        let starts: Vec<u32> = (0..=nc.pow(d) as u32).collect();
        match d {
            2 => Tiles::for_cells::<2>(nc, &starts),
            _ => Tiles::for_cells::<3>(nc, &starts),
        }
    }

    /// The cells a holder in cell c may write: c and its forward cells (offsets −1, 0 or +1,
    /// the last non-zero one +1), periodic.
    fn written(c: usize, nc: usize, d: u32) -> Vec<usize> {
        let coords: Vec<usize> = (0..d).map(|k| c / nc.pow(k) % nc).collect();
        let mut out = Vec::new();
        for code in 0..3usize.pow(d) {
            let off: Vec<i64> = (0..d)
                .map(|k| (code / 3usize.pow(k) % 3) as i64 - 1)
                .collect();
            if off.iter().rev().find(|&&o| o != 0).is_some_and(|&o| o < 0) {
                continue;
            }
            let cell = (0..d as usize)
                .map(|k| {
                    (coords[k] as i64 + off[k]).rem_euclid(nc as i64) as usize * nc.pow(k as u32)
                })
                .sum();
            out.push(cell);
        }
        out
    }

    /// On every grid from 3 to 39 cells a side: each cell is in one tile, no two tiles of a
    /// phase may write the same cell, and a phase has enough tiles to share out where the box
    /// has the room.
    #[test]
    fn tiles_of_a_phase_write_disjoint_cells() {
        for nc in 3..40 {
            for d in [2, 3] {
                let t = grid_tiles(nc, d);
                let cells = nc.pow(d);
                let mut seen = vec![0; cells];
                for p in 0..PHASES {
                    let mut writer = vec![usize::MAX; cells];
                    for k in t.phase(p) {
                        for &(lo, hi) in t.ranges(k) {
                            for c in lo as usize..hi as usize {
                                seen[c] += 1;
                                for w in written(c, nc, d) {
                                    assert!(
                                        writer[w] == usize::MAX || writer[w] == k,
                                        "nc {nc}, d {d}, phase {p}: cell {w} by tiles {} and {k}",
                                        writer[w]
                                    );
                                    writer[w] = k;
                                }
                            }
                        }
                    }
                    if nc >= 8 && !t.phase(p).is_empty() {
                        assert!(t.phase(p).len() >= TILES_PER_PHASE.min(nc / 2), "nc {nc}");
                    }
                }
                assert!(seen.iter().all(|&s| s == 1), "nc {nc}, d {d}");
            }
        }
    }
}
