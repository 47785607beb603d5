//! Whether a list whose displacement criterion has tripped still holds every contact: at the
//! protocol's rebuilds one to four particles have moved more than half the skin while the mean
//! displacement is a tenth of it, so most of them are set off by pairs that are nowhere near
//! touching. `System` does not ask it yet: wired into its rebuild decision it halved the
//! rebuilds of the peer protocol's window, but the scan for the fast particles, at every step
//! past the criterion, cost about as much as the rebuilds saved (docs/performance.md); that
//! scan belongs in the sweep, which works out every displacement already.

use super::{Grid, VerletList, CHUNK};
use crate::{dot, PeriodicBox, Vector};
use rayon::prelude::*;

impl<const D: usize> VerletList<D> {
    /// Whether every pair closer than R_i + R_j + `reach` at `pos` is in the list, where that
    /// can be told cheaply; false where it cannot (then the caller rebuilds).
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
    ) -> bool {
        let n = pos.len();
        if n == 0 || self.x_build.len() != n || radii.len() != n {
            return false;
        }
        if !self.from_radii {
            return false;
        }
        let grid = Grid::new(bx, self.cutoff);
        if grid.nc < 3 {
            return false;
        }
        let cell_start = self.build_cells.get_or_init(|| {
            grid.sorted_cell_starts(&grid.keys(&self.x_build))
                .unwrap_or_default()
        });
        if cell_start.len() != grid.cells() + 1 {
            return false;
        }
        let h = 0.5 * (self.skin - reach);
        if !(h > 0.0) {
            return false;
        }
        let h2 = h * h;
        let x_build = &self.x_build;
        let fast = pos
            .par_chunks(CHUNK)
            .zip(x_build.par_chunks(CHUNK))
            .enumerate()
            .map(|(c, (xs, x0s))| {
                // The squared displacements of a block first, in a loop without branches that
                // can go to vectors; then the rare ones past h picked out.
                let mut f = Vec::new();
                let mut d2 = [0.0f64; 64];
                let mut top = 0.0f64;
                for (b, (xb, x0b)) in xs.chunks(64).zip(x0s.chunks(64)).enumerate() {
                    for ((r, x), x0) in d2.iter_mut().zip(xb).zip(x0b) {
                        let d = bx.delta(x, x0);
                        *r = dot(&d, &d);
                    }
                    for (k, &r) in d2[..xb.len()].iter().enumerate() {
                        top = crate::max(top, r);
                        if r > h2 {
                            f.push((c * CHUNK + b * 64 + k) as u32);
                        }
                    }
                }
                (f, top)
            })
            .reduce(
                || (Vec::new(), 0.0),
                |mut a, b| {
                    a.0.extend(b.0);
                    (a.0, crate::max(a.1, b.1))
                },
            );
        let (fast, top) = fast;
        // A particle that moved farther than skin − reach could meet another fast one whose
        // build cell is not next to it: not told, so not covered.
        let far = self.skin - reach;
        if fast.len() > (n / 64).min(256) || top.is_nan() || top > far * far {
            return false;
        }
        let skin = self.skin;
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
        let nc = grid.nc;
        for &i in &fast {
            let i = i as usize;
            let cc = grid.coords(&pos[i]);
            for o in 0..3usize.pow(D as u32) {
                let mut c = [0usize; D];
                let mut rest = o;
                for k in 0..D {
                    c[k] = (cc[k] + nc + rest % 3 - 1) % nc;
                    rest /= 3;
                }
                let cell = grid.index(&c);
                let run = cell_start[cell] as usize..cell_start[cell + 1] as usize;
                if run.into_iter().any(|j| j != i && missing(i, j)) {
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
        assert!(
            list.covers_contacts(&pos, &radii, &bx, 0.0),
            "nothing moved"
        );
        let i = at(&pos, [6.1, 6.1]);
        let j = at(&pos, [7.6, 6.1]);
        pos[i][0] += 0.2;
        assert!(
            list.covers_contacts(&pos, &radii, &bx, 0.0),
            "fast, touching nothing"
        );
        pos[i][0] += 0.03;
        pos[j][0] -= 0.23;
        assert!(list.covers_contacts(&pos, &radii, &bx, 0.0), "1.04 apart");
        assert!(
            !list.covers_contacts(&pos, &radii, &bx, 0.05),
            "within a reach of 0.05"
        );
        pos[i][0] += 0.03;
        pos[j][0] -= 0.03;
        assert!(
            !list.covers_contacts(&pos, &radii, &bx, 0.0),
            "touching, not listed"
        );
        let (mut pos, radii, bx, list) = lattice(12, 1.5);
        let e = at(&pos, [0.1, 6.1]);
        let w = at(&pos, [16.6, 6.1]);
        pos[e][0] = bx.side() - 0.16;
        pos[w][0] += 0.26;
        assert!(
            !list.covers_contacts(&pos, &radii, &bx, 0.0),
            "touching across the edge"
        );

        let (mut pos, radii, bx, list) = lattice(12, 1.2);
        assert!(list.half_pairs() > 0);
        let i = at(&pos, [6.1, 6.1]);
        pos[i][0] += 0.25;
        assert!(
            list.covers_contacts(&pos, &radii, &bx, 0.0),
            "touching a listed neighbour"
        );
        // More than N/64 fast particles.
        for p in pos.iter_mut().take(3) {
            p[1] += 0.2;
        }
        assert!(
            !list.covers_contacts(&pos, &radii, &bx, 0.0),
            "too many to check"
        );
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
        assert!(list.covers_contacts(&pos, &radii, &bx, 0.0), "1.1 apart");
        pos[a][0] += 0.08;
        pos[b][0] -= 0.08;
        assert!(!list.covers_contacts(&pos, &radii, &bx, 0.0), "0.94 apart");
        let (mut pos, radii, bx, list) = lattice(20, 4.0);
        let a = at(&pos, [8.1, 8.1]);
        pos[a][0] += 1.0;
        assert!(!list.covers_contacts(&pos, &radii, &bx, 0.0), "moved 1.0");
        pos[a][0] -= 0.75;
        assert!(list.covers_contacts(&pos, &radii, &bx, 0.0), "moved 0.25");
    }

    /// A list built with a cutoff function, or out of cell order, cannot be told: not covered.
    #[test]
    fn lists_it_cannot_check_are_not_covered() {
        let (pos, radii, bx, _) = lattice(12, 1.5);
        let mut list = VerletList::<2>::new(0.3);
        list.build_with(&pos, &bx, 1.3, |_, _| 1.69).expect("list");
        assert!(!list.covers_contacts(&pos, &radii, &bx, 0.0));
        let mut shuffled = pos.clone();
        shuffled.reverse();
        let mut list = VerletList::<2>::new(0.3);
        list.build(&shuffled, &radii, &bx).expect("list");
        assert!(!list.covers_contacts(&shuffled, &radii, &bx, 0.0));
    }
}
