//! Whether a list whose displacement criterion has tripped still holds every contact: at the
//! protocol's rebuilds one to four particles have moved more than half the skin while the mean
//! displacement is a tenth of it, so most of them are set off by pairs that are nowhere near
//! touching. The sweep that moved the particles records each block's largest displacement, so
//! a check costs a pass over those and the blocks that hold a fast particle, and a look around
//! each fast particle.

use super::{Grid, VerletList};
use crate::fields::{fast_blocks, FAST_BLOCK};
use crate::{dot, PeriodicBox, Vector};

/// Each block's largest squared displacement of `pos` from `x_build` (the record the sweeps
/// write, [`crate::fields::moved_and_fast`]), worked out in one pass: for tests and tools.
pub fn block_tops<const D: usize>(
    pos: &[Vector<D>],
    x_build: &[Vector<D>],
    bx: &PeriodicBox<D>,
) -> Vec<f64> {
    let mut tops = vec![0.0; fast_blocks(pos.len())];
    for (i, (x, x0)) in pos.iter().zip(x_build).enumerate() {
        let d = bx.delta(x, x0);
        let t = &mut tops[i / FAST_BLOCK];
        *t = crate::max(*t, dot(&d, &d));
    }
    tops
}

impl<const D: usize> VerletList<D> {
    /// The squared displacement up to which [`Self::covers_contacts`] with this `reach` counts a
    /// particle as slow: h² for h = (skin − reach)/2, taken a part in 10⁹ short so that
    /// rounding in a displacement cannot call a particle slow that is not (0 where the skin
    /// does not exceed the reach).
    fn slow2(&self, reach: f64) -> f64 {
        let h = 0.5 * (self.skin - reach) * (1.0 - 1e-9);
        if h > 0.0 {
            h * h
        } else {
            0.0
        }
    }

    /// Whether every pair closer than R_i + R_j + `reach` at `pos` is in the list, where that
    /// can be told cheaply; false where it cannot (then the caller rebuilds). `tops` holds
    /// each block's largest squared displacement since the build ([`block_tops`], or the sweep
    /// that moved them).
    ///
    /// A particle that has moved at most h = (skin − reach)/2 since the build is slow. A pair
    /// outside the list was at least R_i + R_j + skin apart at the build, so two slow particles
    /// of such a pair are still at least R_i + R_j + reach apart. Every other pair has a fast
    /// particle, and there are few of them (more than N/64 or 256 and this says false): each
    /// fast particle is tested against the particles that sat, at the build, in the cells next
    /// to the cell it is in now: while no particle has moved farther than skin − reach (past
    /// that this says false), a particle within reach of it was within 2·R_max + skin of it at
    /// the build, and the cells are at least that wide. A pair counts as in the list when its
    /// build positions pass the build's own test (the same differences, squares and sums), so
    /// the answer is exact, not a bound.
    /// Needs a list built from radii in cell order ([`Self::build_sorted`], or [`Self::build`]
    /// of particles already in cell order, as a checkpoint's are); false for any other.
    pub fn covers_contacts(
        &self,
        pos: &[Vector<D>],
        radii: &[f64],
        bx: &PeriodicBox<D>,
        reach: f64,
        tops: &[f64],
    ) -> bool {
        let n = pos.len();
        if n == 0 || self.x_build.len() != n || radii.len() != n {
            return false;
        }
        let slow2 = self.slow2(reach);
        if !self.from_radii || tops.len() != fast_blocks(n) || slow2 == 0.0 {
            return false;
        }
        let most = (n / 64).min(256);
        // Each block that holds a fast particle holds at least one: too many blocks is too
        // many particles, told from the record alone (how most lists end).
        let fast = tops.iter().filter(|&&t| t > slow2).count();
        if fast > most {
            return false;
        }
        let grid = Grid::new(bx, self.cutoff);
        let cells_fit = grid.nc >= 3 && self.build_cells.len() == grid.cells() + 1;
        let check = Check {
            list: self,
            pos,
            radii,
            bx,
            reach,
            far: self.skin - reach,
            tops,
            slow2,
            most,
            grid: cells_fit.then_some(&grid),
        };
        // The two halves of the blocks on two threads where there are enough fast ones to
        // pay for it: the half nearer the start is the caller's, which is the part of the box
        // its sweep moved (the other half is the other thread's), so each reads what is in
        // its own cache. The answer does not depend on the split: each half finds its own
        // fast particles and whether any of them is far or misses a pair.
        let blocks = tops.len();
        let (a, b) = if fast >= PARALLEL_FROM && rayon::current_num_threads() > 1 {
            rayon::join(
                || check.blocks(0..blocks / 2),
                || check.blocks(blocks / 2..blocks),
            )
        } else {
            let none = Part {
                fast: 0,
                covered: true,
            };
            (check.blocks(0..blocks), none)
        };
        a.covered && b.covered && a.fast + b.fast <= most
    }
}

/// Fast blocks from which [`VerletList::covers_contacts`] splits its look around the fast
/// particles between two threads (fewer take a microsecond or two, less than the split).
const PARALLEL_FROM: usize = 16;

/// What [`VerletList::covers_contacts`] looks at, for one stretch of blocks at a time.
struct Check<'a, const D: usize> {
    list: &'a VerletList<D>,
    pos: &'a [Vector<D>],
    radii: &'a [f64],
    bx: &'a PeriodicBox<D>,
    reach: f64,
    /// skin − reach: a particle that moved farther could meet another fast one whose build
    /// cell is not next to it, and is not told (so not covered; NaN neither).
    far: f64,
    tops: &'a [f64],
    slow2: f64,
    most: usize,
    /// The build's grid, None where the build did not keep cells it can be used with.
    grid: Option<&'a Grid<D>>,
}

/// A stretch of blocks: its fast particles, and whether none of them has moved too far or
/// meets a particle within reach that the list does not hold (false as well once it finds
/// more fast particles than the whole check allows, or fast ones without the build's cells;
/// true for a stretch without fast particles).
struct Part {
    fast: usize,
    covered: bool,
}

impl<const D: usize> Check<'_, D> {
    fn blocks(&self, blocks: std::ops::Range<usize>) -> Part {
        let (pos, bx, tops, slow2) = (self.pos, self.bx, self.tops, self.slow2);
        let x_build = &self.list.x_build;
        let n = pos.len();
        let not_covered = |fast| Part {
            fast,
            covered: false,
        };
        let far = self.far;
        // The fast particles with their displacements.
        let mut ids: Vec<(usize, f64)> = Vec::new();
        for b in blocks {
            let top = tops[b];
            if top <= slow2 {
                continue;
            }
            if !(top <= far * far) {
                return not_covered(ids.len());
            }
            for i in b * FAST_BLOCK..((b + 1) * FAST_BLOCK).min(n) {
                let d = bx.delta(&pos[i], &x_build[i]);
                let d2 = dot(&d, &d);
                // NaN counts as fast (and then fails the far test above for its block).
                if !(d2 <= slow2) {
                    ids.push((i, d2.sqrt()));
                }
            }
            if ids.len() > self.most {
                return not_covered(ids.len());
            }
        }
        let fast = ids.len();
        let covered = match self.grid {
            _ if fast == 0 => true,
            Some(grid) => self.around(grid, &ids),
            None => false,
        };
        Part { fast, covered }
    }

    /// Whether no particle near one of the fast ones `ids` is within reach of it and out of
    /// the list.
    fn around(&self, grid: &Grid<D>, ids: &[(usize, f64)]) -> bool {
        let (pos, radii, bx, tops, reach) = (self.pos, self.radii, self.bx, self.tops, self.reach);
        let (x_build, skin) = (&self.list.x_build, self.list.skin);
        let cell_start = &self.list.build_cells;
        // The build's test: r² < (R_i + R_j + skin)² at the build positions (the order of a
        // pair changes neither the square of a difference nor the sum of two radii).
        let listed = |i: usize, j: usize| {
            let d = bx.delta(&x_build[i], &x_build[j]);
            let c = radii[i] + radii[j] + skin;
            dot(&d, &d) < c * c
        };
        let missing = |i: usize, j: usize| {
            let d = bx.delta(&pos[i], &pos[j]);
            let c = radii[i] + radii[j] + reach;
            dot(&d, &d) < c * c && !listed(i, j)
        };
        // A pair out of the list can touch only if its two displacements add up to more than
        // skin − reach (less a part in 10⁹ for rounding); a candidate's displacement is at
        // most its block's largest, so most candidates, and most cells, are passed over on a
        // load or two.
        let gap = self.far * (1.0 - 1e-9);
        for &(i, a) in ids {
            let need = gap - a;
            let need2 = if need > 0.0 { need * need } else { -1.0 };
            for cell in grid.around(&grid.coords(&pos[i])) {
                let (lo, hi) = (cell_start[cell] as usize, cell_start[cell + 1] as usize);
                // A cell's particles are consecutive (cell order), one or two blocks: passed
                // over whole when none of them has moved far enough.
                if lo == hi
                    || tops[lo / FAST_BLOCK..=(hi - 1) / FAST_BLOCK]
                        .iter()
                        .all(|&t| t <= need2)
                {
                    continue;
                }
                let hit = (lo..hi).any(|j| j != i && tops[j / FAST_BLOCK] > need2 && missing(i, j));
                if hit {
                    return false;
                }
            }
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::neighbour::cell_sort;

    /// A square lattice of unit disks `spacing` apart, in cell order, with its list.
    fn lattice(
        side: usize,
        spacing: f64,
    ) -> (Vec<Vector<2>>, Vec<f64>, PeriodicBox<2>, VerletList<2>) {
        let bx = PeriodicBox::<2>::new(side as f64 * spacing);
        let pos: Vec<Vector<2>> = (0..side * side)
            .map(|k| {
                [
                    (k % side) as f64 * spacing + 0.1,
                    (k / side) as f64 * spacing + 0.1,
                ]
            })
            .collect();
        let radii = vec![0.5; pos.len()];
        let cut = VerletList::<2>::contact_cutoff(&radii, 0.3);
        let sort = cell_sort(&pos, &bx, cut);
        let pos: Vec<Vector<2>> = sort.order.iter().map(|&o| pos[o as usize]).collect();
        let mut list = VerletList::<2>::new(0.3);
        list.build_sorted(&pos, &radii, &bx, &sort).expect("list");
        (pos, radii, bx, list)
    }

    /// [`VerletList::covers_contacts`] with the displacement record worked out from `pos`.
    fn covered(
        list: &VerletList<2>,
        pos: &[Vector<2>],
        radii: &[f64],
        bx: &PeriodicBox<2>,
        reach: f64,
    ) -> bool {
        let tops = block_tops(pos, list.build_positions(), bx);
        list.covers_contacts(pos, radii, bx, reach, &tops)
    }

    /// The particle nearest to `x`.
    fn at(pos: &[Vector<2>], x: Vector<2>) -> usize {
        let d = |p: &Vector<2>| (p[0] - x[0]).powi(2) + (p[1] - x[1]).powi(2);
        (0..pos.len())
            .min_by(|&a, &b| d(&pos[a]).total_cmp(&d(&pos[b])))
            .expect("particles")
    }

    /// Spacing 1.5: neighbours are 0.2 beyond the list's reach (1 + skin), so no pair is in it.
    /// A particle moved 0.2 (past half the skin) touches nothing: covered. Two neighbours moved
    /// 0.23 towards each other are 1.04 apart: covered, but not within a reach of 0.05; 0.26
    /// each and they overlap: not covered, inside the box and across its edge. Spacing 1.2 puts
    /// the neighbours in the list, and an overlap with one is covered. Too many fast particles:
    /// not told, so not covered.
    #[test]
    fn a_contact_is_missing_only_when_a_pair_out_of_the_list_touches() {
        let (mut pos, radii, bx, list) = lattice(12, 1.5);
        assert_eq!(list.half_pairs(), 0);
        assert!(covered(&list, &pos, &radii, &bx, 0.0), "nothing moved");
        let i = at(&pos, [6.1, 6.1]);
        let j = at(&pos, [7.6, 6.1]);
        pos[i][0] += 0.2;
        assert!(
            covered(&list, &pos, &radii, &bx, 0.0),
            "fast, touching nothing"
        );
        pos[i][0] += 0.03;
        pos[j][0] -= 0.23;
        assert!(covered(&list, &pos, &radii, &bx, 0.0), "1.04 apart");
        assert!(
            !covered(&list, &pos, &radii, &bx, 0.05),
            "within a reach of 0.05"
        );
        pos[i][0] += 0.03;
        pos[j][0] -= 0.03;
        assert!(
            !covered(&list, &pos, &radii, &bx, 0.0),
            "touching, not listed"
        );
        let (mut pos, radii, bx, list) = lattice(12, 1.5);
        let e = at(&pos, [0.1, 6.1]);
        let w = at(&pos, [16.6, 6.1]);
        pos[e][0] = bx.side() - 0.16;
        pos[w][0] += 0.26;
        assert!(
            !covered(&list, &pos, &radii, &bx, 0.0),
            "touching across the edge"
        );

        let (mut pos, radii, bx, list) = lattice(12, 1.2);
        assert!(list.half_pairs() > 0);
        let i = at(&pos, [6.1, 6.1]);
        pos[i][0] += 0.25;
        assert!(
            covered(&list, &pos, &radii, &bx, 0.0),
            "touching a listed neighbour"
        );
        // More than N/64 fast particles.
        for p in pos.iter_mut().take(3) {
            p[1] += 0.2;
        }
        assert!(!covered(&list, &pos, &radii, &bx, 0.0), "too many to check");
    }

    /// Two fast particles that meet are found; a particle that has moved farther than the skin
    /// is not told (its neighbours now need not have sat next to it at the build).
    #[test]
    fn fast_pairs_are_found_and_far_moves_are_not_told() {
        let (mut pos, radii, bx, list) = lattice(20, 1.5);
        let a = at(&pos, [9.1, 9.1]);
        let b = at(&pos, [10.6, 9.1]);
        pos[a][0] += 0.2;
        pos[b][0] -= 0.2;
        assert!(covered(&list, &pos, &radii, &bx, 0.0), "1.1 apart");
        pos[a][0] += 0.08;
        pos[b][0] -= 0.08;
        assert!(!covered(&list, &pos, &radii, &bx, 0.0), "0.94 apart");
        let (mut pos, radii, bx, list) = lattice(20, 4.0);
        let a = at(&pos, [8.1, 8.1]);
        pos[a][0] += 1.0;
        assert!(!covered(&list, &pos, &radii, &bx, 0.0), "moved 1.0");
        pos[a][0] -= 0.75;
        assert!(covered(&list, &pos, &radii, &bx, 0.0), "moved 0.25");
    }

    /// A list built with a cutoff function cannot be told; one out of cell order can be while
    /// no particle is fast, and not once one is (its neighbours cannot be found by cell).
    #[test]
    fn lists_it_cannot_check_are_not_covered() {
        let (pos, radii, bx, _) = lattice(12, 1.5);
        let mut list = VerletList::<2>::new(0.3);
        list.build_with(&pos, &bx, 1.3, |_, _| 1.69).expect("list");
        assert!(!covered(&list, &pos, &radii, &bx, 0.0));
        let mut shuffled = pos.clone();
        shuffled.reverse();
        let mut list = VerletList::<2>::new(0.3);
        list.build(&shuffled, &radii, &bx).expect("list");
        assert!(covered(&list, &shuffled, &radii, &bx, 0.0), "nothing fast");
        shuffled[40][0] += 0.2;
        assert!(!covered(&list, &shuffled, &radii, &bx, 0.0), "one fast");
    }

    /// The displacements of a particle's candidates come from the record it is given: a
    /// touching pair is found when the record holds the partner's displacement, and a record
    /// that says nothing moved is believed (it is the caller's to keep right).
    #[test]
    fn the_record_decides_which_candidates_are_looked_at() {
        let (mut pos, radii, bx, list) = lattice(20, 1.5);
        let a = at(&pos, [9.1, 9.1]);
        let b = at(&pos, [9.1, 10.6]);
        pos[a][1] += 0.28;
        pos[b][1] -= 0.25;
        let mut tops = block_tops(&pos, list.build_positions(), &bx);
        assert_ne!(a / FAST_BLOCK, b / FAST_BLOCK);
        assert!(
            !list.covers_contacts(&pos, &radii, &bx, 0.0, &tops),
            "0.97 apart"
        );
        tops[b / FAST_BLOCK] = 0.0;
        assert!(
            list.covers_contacts(&pos, &radii, &bx, 0.0, &tops),
            "b said still"
        );
    }

    /// With enough fast particles the look around them is split between two threads, one
    /// half of the blocks each: a missing contact in either half is found, the answer is the
    /// one thread's, and fast particles that touch nothing are covered.
    #[test]
    fn the_split_check_finds_a_missing_contact_in_either_half() {
        let (mut pos, radii, bx, list) = lattice(64, 1.5);
        let blocks = fast_blocks(pos.len());
        // One fast particle in every sixth block: 43, over PARALLEL_FROM and under N/64.
        for b in (0..blocks).step_by(6) {
            pos[b * FAST_BLOCK][1] += 0.2;
        }
        let on = |threads: usize, pos: &[Vector<2>], reach: f64| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .expect("pool");
            pool.install(|| covered(&list, pos, &radii, &bx, reach))
        };
        assert!(on(2, &pos, 0.0), "fast, touching nothing");
        assert!(on(1, &pos, 0.0));
        for (y, upper) in [(10.6, false), (85.6, true)] {
            let mut moved = pos.clone();
            let a = at(&moved, [40.6, y]);
            let b = at(&moved, [42.1, y]);
            assert_eq!(a / FAST_BLOCK >= blocks / 2, upper, "the half meant");
            assert_eq!(b / FAST_BLOCK >= blocks / 2, upper, "the half meant");
            moved[a][0] += 0.26;
            moved[b][0] -= 0.26;
            assert!(!on(2, &moved, 0.0), "touching, not listed (y {y})");
            assert!(!on(1, &moved, 0.0), "touching, not listed (y {y})");
        }
    }
}
