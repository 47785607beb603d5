//! The one pair-sum kernel and the per-particle fields built on it: F_i, V_i and dV_i/dt.

use crate::neighbour::GROUP;
use crate::potential::Lanes;
use crate::{PairPotential, PeriodicBox, Vector, VerletList};
use rayon::prelude::*;

/// Particles per parallel work item. Partial sums are formed per chunk and added in chunk
/// order, so reductions do not depend on the number of threads.
pub const CHUNK: usize = 1024;

/// Whole-system sums from one force pass.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ForceSums {
    /// Σ_i V_i = Σ_pairs V_ij.
    pub energy: f64,
    /// Σ_i |F_i|².
    pub force2: f64,
    /// max_i |F_i|².
    pub force2_max: f64,
    /// Number of ordered overlapping pairs (twice the number of contacts).
    pub contacts: u64,
}

/// The per-pair buffer cut at the half-row boundaries of each chunk of particles.
fn split_by_chunk<'a, const D: usize, T>(
    list: &VerletList<D>,
    n: usize,
    buf: &'a mut [T],
) -> Vec<&'a mut [T]> {
    crate::split_lengths(buf, (0..n.div_ceil(CHUNK)).map(|c| chunk_len(list, n, c)))
}

/// The number of half-list pairs held by chunk c of the n particles.
fn chunk_len<const D: usize>(list: &VerletList<D>, n: usize, c: usize) -> usize {
    list.half_offset(((c + 1) * CHUNK).min(n)) - list.half_offset(c * CHUNK)
}

/// Scratch of the force pass, kept between steps so the step loop does not allocate (and
/// dropped at a list build, which invalidates it): the pair force of every half-list pair, in
/// d = 2 its 1/D_ij, and per block of pairs which components may need the minimum image.
#[derive(Clone, Debug, Default)]
pub struct PairScratch<const D: usize> {
    pair_force: Vec<Vector<D>>,
    inv_d: Vec<f64>,
    /// Per block of pass 1, chunk after chunk: bit a set when a pair of the block may need
    /// the minimum image in component a (see [`image_masks`]).
    image: Vec<u8>,
    /// The first block of each chunk in `image`.
    image_at: Vec<u32>,
    /// The list generation `inv_d` and `image` were derived from.
    derived_from: Option<u64>,
    /// Every block takes the minimum image in every component (the reference for tests).
    full_image: bool,
}

impl<const D: usize> PairScratch<D> {
    pub fn bytes(&self) -> usize {
        self.pair_force.capacity() * 8 * D
            + self.inv_d.capacity() * 8
            + self.image.capacity()
            + self.image_at.capacity() * 4
    }

    /// Whether 1/D_ij is kept per pair: one load, where D_ij = R_i + R_j is two loads and an
    /// add, which the load ports feel (the d = 2 force pass is 10 % faster with it). It costs 8
    /// bytes a pair: 19 bytes a particle in d = 2, and 36 in d = 3, where it would take the
    /// peak above 300 bytes a particle (there D_ij is read from the radii, 8 % slower).
    pub const KEEPS_INVERSE_DIAMETERS: bool = D == 2;

    /// A scratch whose force pass takes the minimum image of every pair in every component:
    /// the reference the per-block shortcut is tested against.
    pub fn with_full_image() -> Self {
        Self {
            full_image: true,
            ..Self::default()
        }
    }
}

/// Pairs per block of pass 1: the block's distances and terms stay in L1. A multiple of the
/// potential's lane count, so the lane of a pair is its index within the chunk modulo the lanes.
const BLOCK: usize = 256;

/// Computes F_i = Σ_j F_ij for every particle over the Verlet list, with the system sums.
/// Pass 1 works once per unordered pair (i < j), a block of pairs at a time: the minimum-image
/// vectors and r², then the pair terms −U′/r (a batch the compiler vectorises), then the pair
/// force on i, stored once. Pass 2 gathers per particle over fixed-length rows: − the pairs
/// where it is the second particle, then + the pairs of its own half row. Both passes have a
/// fixed order.
pub fn force_pass<const D: usize, P: PairPotential>(
    pot: &P,
    pos: &[Vector<D>],
    radii: &[f64],
    list: &VerletList<D>,
    bx: &PeriodicBox<D>,
    forces: &mut [Vector<D>],
    scratch: &mut PairScratch<D>,
) -> ForceSums {
    let pair_sums = pair_pass(pot, pos, radii, list, bx, scratch);
    let pair_force: &[Vector<D>] = &scratch.pair_force;
    let particle_sums: Vec<(f64, f64, Moved)> = forces
        .par_chunks_mut(CHUNK)
        .enumerate()
        .map(|(c, out)| {
            gather_forces(list, pair_force, c * CHUNK, out);
            let (f2sum, f2max) = force_sums(out);
            (f2sum, f2max, Moved::default())
        })
        .collect();
    combine(&pair_sums, &particle_sums)
}

/// What [`force_pass_and_move`] needs to move the particles.
pub struct Move<'a, const D: usize> {
    pub dt: f64,
    pub images: &'a mut [[i32; D]],
    pub build_positions: &'a [Vector<D>],
}

/// [`force_pass`], then in the same sweep over the particles the Euler step x ← x + Δt·F
/// (wrapped, images counted), for a Δt known before the forces (a fixed step): pass 1 has read
/// every position by then, so each particle moves as soon as its force is summed. Returns the
/// sums of the forces at the old positions and the two largest squared displacements since the
/// list's build. The arithmetic is that of a force pass followed by [`euler_move`], so the
/// result is the same bit for bit.
#[allow(clippy::too_many_arguments)]
pub fn force_pass_and_move<const D: usize, P: PairPotential>(
    pot: &P,
    pos: &mut [Vector<D>],
    mv: Move<'_, D>,
    radii: &[f64],
    list: &VerletList<D>,
    bx: &PeriodicBox<D>,
    forces: &mut [Vector<D>],
    scratch: &mut PairScratch<D>,
) -> (ForceSums, Moved) {
    let pair_sums = pair_pass(pot, pos, radii, list, bx, scratch);
    let pair_force: &[Vector<D>] = &scratch.pair_force;
    let dt = mv.dt;
    let particle_sums: Vec<(f64, f64, Moved)> = forces
        .par_chunks_mut(CHUNK)
        .zip(pos.par_chunks_mut(CHUNK))
        .zip(mv.images.par_chunks_mut(CHUNK))
        .zip(mv.build_positions.par_chunks(CHUNK))
        .enumerate()
        .map(|(c, (((out, xs), ims), xb))| {
            gather_forces(list, pair_force, c * CHUNK, out);
            let (f2sum, f2max) = force_sums(out);
            let mut m = Moved::default();
            for (((x, im), f), b) in xs.iter_mut().zip(ims.iter_mut()).zip(out.iter()).zip(xb) {
                let mut step = [0.0; D];
                for a in 0..D {
                    step[a] = dt * f[a];
                }
                m.push(euler_move(bx, x, im, &step, b));
            }
            (f2sum, f2max, m)
        })
        .collect();
    let moved = particle_sums
        .iter()
        .fold(Moved::default(), |a, p| a.merge(p.2));
    (combine(&pair_sums, &particle_sums), moved)
}

/// The two largest squared displacements since the list's build, of two different particles.
/// A pair outside the list was farther apart than its cutoff R_i + R_j + skin at the build and
/// has come closer by at most |Δx_i| + |Δx_j|, so the list still holds every contact while the
/// two largest displacements add up to at most the skin: the usual rule (rebuild when one
/// exceeds half the skin) with the second largest in place of a second copy of the largest.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Moved {
    pub first: f64,
    pub second: f64,
}

impl Moved {
    #[inline(always)]
    pub fn push(&mut self, d2: f64) {
        let lower = if d2 < self.first { d2 } else { self.first };
        self.second = crate::max(self.second, lower);
        self.first = crate::max(self.first, d2);
    }

    /// The two largest of both.
    pub fn merge(mut self, other: Moved) -> Moved {
        self.push(other.first);
        self.push(other.second);
        self
    }

    /// Whether the list may miss a contact now: the two largest displacements exceed the skin.
    pub fn exceeds(&self, skin: f64) -> bool {
        self.first.sqrt() + self.second.sqrt() > skin
    }
}

/// x ← x + step wrapped into the box, with the crossings added to the image counts; returns
/// the squared minimum-image distance from `x_build`. The one Euler update of the simulator.
#[inline(always)]
pub fn euler_move<const D: usize>(
    bx: &PeriodicBox<D>,
    x: &mut Vector<D>,
    im: &mut [i32; D],
    step: &Vector<D>,
    x_build: &Vector<D>,
) -> f64 {
    for a in 0..D {
        let (y, w) = bx.wrap1(x[a] + step[a]);
        x[a] = y;
        im[a] += w;
    }
    // The plain difference is the minimum image unless the particle crossed a face since the
    // build (then some component, so the whole, exceeds L/2): the image only for those few.
    let mut d2 = 0.0;
    for a in 0..D {
        let d = x[a] - x_build[a];
        d2 += d * d;
    }
    if d2 > bx.half_side() * bx.half_side() {
        let d = bx.delta(x, x_build);
        d2 = crate::dot(&d, &d);
    }
    d2
}

/// (Σ |F_i|², max |F_i|²) of a chunk, in order.
fn force_sums<const D: usize>(forces: &[Vector<D>]) -> (f64, f64) {
    let (mut f2sum, mut f2max) = (0.0f64, 0.0f64);
    for fi in forces {
        let f2 = crate::dot(fi, fi);
        f2sum += f2;
        f2max = crate::max(f2max, f2);
    }
    (f2sum, f2max)
}

/// The system sums from the per-chunk pair and particle sums, added in chunk order.
fn combine(pair_sums: &[(f64, u64)], particle_sums: &[(f64, f64, Moved)]) -> ForceSums {
    let mut s = ForceSums::default();
    for &(e, c) in pair_sums {
        s.energy += e;
        s.contacts += 2 * c;
    }
    for &(f2, m, _) in particle_sums {
        s.force2 += f2;
        s.force2_max = s.force2_max.max(m);
    }
    s
}

/// Pass 1 of the force pass: the pair force of every half-list pair into `scratch`, and per
/// chunk (Σ V_ij, contacts).
fn pair_pass<const D: usize, P: PairPotential>(
    pot: &P,
    pos: &[Vector<D>],
    radii: &[f64],
    list: &VerletList<D>,
    bx: &PeriodicBox<D>,
    scratch: &mut PairScratch<D>,
) -> Vec<(f64, u64)> {
    let n = pos.len();
    // Of the same length as `pos`, so the bounds check of pos[i] covers radii[i] too.
    let radii = &radii[..n];
    let m = list.half_pairs();
    // One entry past the pairs: the zero term that the padding of the gather rows points at.
    crate::fill_exact(&mut scratch.pair_force, m + 1, [0.0; D]);
    scratch.pair_force[m] = [0.0; D];
    if scratch.derived_from != Some(list.generation()) {
        if PairScratch::<D>::KEEPS_INVERSE_DIAMETERS {
            fill_inverse_diameters(radii, list, &mut scratch.inv_d);
        }
        image_masks(list, bx, scratch);
        scratch.derived_from = Some(list.generation());
    }
    let kept = &scratch.inv_d;
    let (image, image_at) = (&scratch.image, &scratch.image_at);
    let pieces = split_by_chunk(list, n, &mut scratch.pair_force[..m]);
    let pair_sums: Vec<(f64, u64)> = pieces
        .into_par_iter()
        .enumerate()
        .map(|(c, out)| {
            // One flat loop over the chunk's pairs: no per-particle inner loop whose varying
            // length the branch predictor would miss.
            let (lo, firsts, seconds) = chunk_pairs(list, c, out.len());
            let kept = PairScratch::<D>::KEEPS_INVERSE_DIAMETERS.then(|| &kept[lo..lo + out.len()]);
            let image = &image[image_at[c] as usize..];
            let mut lanes = Lanes::default();
            let mut r2 = [0.0f64; BLOCK];
            let mut d = [[0.0f64; D]; BLOCK];
            let mut diam = [0.0f64; BLOCK];
            for (b, fo) in out.chunks_mut(BLOCK).enumerate() {
                let k0 = b * BLOCK;
                let len = fo.len();
                let ends = (&firsts[k0..k0 + len], &seconds[k0..k0 + len]);
                let mut v = Vectors {
                    d: &mut d,
                    r2: &mut r2,
                    diam: &mut diam,
                };
                match (image[b], kept.is_none()) {
                    (0, false) => v.fill::<0, false>(bx, pos, radii, ends),
                    (1, false) => v.fill::<1, false>(bx, pos, radii, ends),
                    (_, false) => v.fill::<ALL, false>(bx, pos, radii, ends),
                    (0, true) => v.fill::<0, true>(bx, pos, radii, ends),
                    (1, true) => v.fill::<1, true>(bx, pos, radii, ends),
                    (_, true) => v.fill::<ALL, true>(bx, pos, radii, ends),
                }
                match kept {
                    Some(inv_d) => pot.batch(&mut r2[..len], &inv_d[k0..k0 + len], &mut lanes),
                    None => pot.batch_from_diameters(&mut r2[..len], &diam[..len], &mut lanes),
                }
                for k in 0..len {
                    for a in 0..D {
                        fo[k][a] = d[k][a] * r2[k];
                    }
                }
            }
            lanes.total()
        })
        .collect();
    pair_sums
}

/// Every component needs the minimum image.
const ALL: u8 = u8::MAX;

/// A block's pair vectors r_i − r_j, their r² and (with `RADII`) D_ij = R_i + R_j.
struct Vectors<'a, const D: usize> {
    d: &'a mut [Vector<D>; BLOCK],
    r2: &'a mut [f64; BLOCK],
    diam: &'a mut [f64; BLOCK],
}

impl<const D: usize> Vectors<'_, D> {
    /// For the pairs (firsts[k], seconds[k]), with the minimum image only in the components
    /// of `IMAGE`'s bits: in the others it would give back the plain difference anyway
    /// ([`image_masks`]), so the values are those of [`PeriodicBox::delta`] bit for bit.
    #[inline(always)]
    fn fill<const IMAGE: u8, const RADII: bool>(
        &mut self,
        bx: &PeriodicBox<D>,
        pos: &[Vector<D>],
        radii: &[f64],
        (firsts, seconds): (&[u32], &[u32]),
    ) {
        for (k, (&i, &j)) in firsts.iter().zip(seconds).enumerate() {
            let (i, j) = (i as usize, j as usize);
            let (a, b) = (&pos[i], &pos[j]);
            let d = &mut self.d[k];
            for c in 0..D {
                let x = a[c] - b[c];
                d[c] = if IMAGE & (1 << c) != 0 {
                    bx.image1(x)
                } else {
                    x
                };
            }
            self.r2[k] = crate::dot(d, d);
            if RADII {
                self.diam[k] = radii[i] + radii[j];
            }
        }
    }
}

/// Per block of pass 1, which components of its pair vectors may need the minimum image
/// until the list's next build. Component a of pair (i, j) does not when at the build both
/// particles sat at least two skins inside the box in a and |x_i,a − x_j,a| < L/2 − 4·skin:
/// until the next build each moves less than a skin ([`Moved`]), so neither wraps in a and the
/// plain difference stays under L/2, where the minimum image is the identity. In cell order
/// most blocks are away from the faces of the box, where only the x rows end.
fn image_masks<const D: usize>(
    list: &VerletList<D>,
    bx: &PeriodicBox<D>,
    scratch: &mut PairScratch<D>,
) {
    let n = list.len();
    let chunks = n.div_ceil(CHUNK);
    crate::reset_exact(&mut scratch.image_at, chunks + 1);
    let mut at = 0u32;
    scratch.image_at.push(0);
    for c in 0..chunks {
        at += chunk_len(list, n, c).div_ceil(BLOCK) as u32;
        scratch.image_at.push(at);
    }
    crate::fill_exact(&mut scratch.image, at as usize, ALL);
    if scratch.full_image {
        scratch.image.fill(ALL);
        return;
    }
    let xb = list.build_positions();
    // A particle moves less than a skin between builds ([`Moved`]); twice that leaves room
    // for rounding.
    let margin = 2.0 * list.skin();
    let (l, reach) = (bx.side(), 0.5 * bx.side() - 2.0 * margin);
    let inside = |x: f64| x >= margin && x < l - margin;
    let image_at = &scratch.image_at;
    let pieces = crate::split_lengths(
        &mut scratch.image,
        (0..chunks).map(|c| (image_at[c + 1] - image_at[c]) as usize),
    );
    pieces.into_par_iter().enumerate().for_each(|(c, masks)| {
        let len = chunk_len(list, n, c);
        let (_, firsts, seconds) = chunk_pairs(list, c, len);
        for (b, mask) in masks.iter_mut().enumerate() {
            let range = b * BLOCK..((b + 1) * BLOCK).min(len);
            *mask = 0;
            for (&i, &j) in firsts[range.clone()].iter().zip(&seconds[range]) {
                let (a, b) = (&xb[i as usize], &xb[j as usize]);
                for k in 0..D {
                    let safe = inside(a[k]) && inside(b[k]) && (a[k] - b[k]).abs() < reach;
                    *mask |= u8::from(!safe) << k;
                }
            }
        }
    });
}

/// Chunk c's `len` pairs: the first pair id and the two particles of each pair.
fn chunk_pairs<const D: usize>(
    list: &VerletList<D>,
    c: usize,
    len: usize,
) -> (usize, &[u32], &[u32]) {
    let lo = list.half_offset(c * CHUNK);
    (
        lo,
        &list.pair_firsts()[lo..lo + len],
        &list.pair_seconds()[lo..lo + len],
    )
}

/// 1/D_ij for every pair of the half list, in pair-id order.
fn fill_inverse_diameters<const D: usize>(radii: &[f64], list: &VerletList<D>, out: &mut Vec<f64>) {
    let n = radii.len();
    crate::fill_exact(out, list.half_pairs(), 0.0);
    split_by_chunk(list, n, out)
        .into_par_iter()
        .enumerate()
        .for_each(|(c, piece)| {
            let (_, firsts, seconds) = chunk_pairs(list, c, piece.len());
            for ((x, &i), &j) in piece.iter_mut().zip(firsts).zip(seconds) {
                *x = 1.0 / (radii[i as usize] + radii[j as usize]);
            }
        });
}

/// F_i for the particles `first..first + out.len()` (`first` a multiple of [`GROUP`]): minus
/// the pair forces of its incoming row, then plus those of its own row, in row order. The
/// members of a group are summed side by side over rows of one length (padding adds zero), so
/// their add chains overlap and the loop exits once per group.
fn gather_forces<const D: usize>(
    list: &VerletList<D>,
    pair_force: &[Vector<D>],
    first: usize,
    out: &mut [Vector<D>],
) {
    for (g, fo) in out.chunks_mut(GROUP).enumerate() {
        let g = first / GROUP + g;
        let (inc, wi) = list.incoming_block(g);
        let mut f = [[0.0; D]; GROUP];
        debug_assert_eq!(inc.len(), wi * GROUP);
        accumulate_rows::<D, true>(&mut f, inc, pair_force);
        if VerletList::<D>::STORES_OWN_ROWS {
            accumulate_rows::<D, false>(&mut f, list.own_block(g).0, pair_force);
        } else {
            let (base, len) = list.own_rows(g);
            let pad = list.pad();
            let wo = len.iter().copied().fold(0, u32::max);
            for e in 0..wo {
                // Past the end of a member's row: the zero pair term, as in the incoming rows.
                let row: [u32; GROUP] =
                    std::array::from_fn(|k| if e < len[k] { base[k] + e } else { pad });
                add_row::<D, false>(&mut f, &row, pair_force);
            }
        }
        for (k, o) in fo.iter_mut().enumerate() {
            *o = f[k];
        }
    }
}

/// f[k] −= (or, without `SUBTRACT`, +=) the pair force of entry e·GROUP + k of a group's block,
/// entry by entry. Fixed-size rows and constant indices, so the accumulators stay in registers.
#[inline(always)]
fn accumulate_rows<const D: usize, const SUBTRACT: bool>(
    f: &mut [Vector<D>; GROUP],
    block: &[u32],
    pair_force: &[Vector<D>],
) {
    for row in block.chunks_exact(GROUP) {
        let Ok(row) = <&[u32; GROUP]>::try_from(row) else {
            continue;
        };
        add_row::<D, SUBTRACT>(f, row, pair_force);
    }
}

/// f[k] ∓= the pair force of pair row[k], for each member k of a group.
#[inline(always)]
fn add_row<const D: usize, const SUBTRACT: bool>(
    f: &mut [Vector<D>; GROUP],
    row: &[u32; GROUP],
    pair_force: &[Vector<D>],
) {
    for k in 0..GROUP {
        let q = &pair_force[row[k] as usize];
        for a in 0..D {
            if SUBTRACT {
                f[k][a] -= q[a];
            } else {
                f[k][a] += q[a];
            }
        }
    }
}

/// V_i = ½ Σ_j V_ij for every particle.
pub fn particle_energies<const D: usize, P: PairPotential>(
    pot: &P,
    pos: &[Vector<D>],
    radii: &[f64],
    list: &VerletList<D>,
    bx: &PeriodicBox<D>,
) -> Vec<f64> {
    (0..pos.len())
        .into_par_iter()
        .map(|i| {
            let mut e = 0.0;
            for j in list.neighbours(i) {
                let d = bx.delta(&pos[i], &pos[j as usize]);
                e += pot.energy(crate::dot(&d, &d).sqrt(), radii[i] + radii[j as usize]);
            }
            0.5 * e
        })
        .collect()
}

/// dV_i/dt = ½ Σ_j U′(r_ij) r̂_ij·(v_i − v_j), exact from one frame (MODEL.md, "Observables").
pub fn energy_rates<const D: usize, P: PairPotential>(
    pot: &P,
    pos: &[Vector<D>],
    vel: &[Vector<D>],
    radii: &[f64],
    list: &VerletList<D>,
    bx: &PeriodicBox<D>,
) -> Vec<f64> {
    (0..pos.len())
        .into_par_iter()
        .map(|i| {
            let mut s = 0.0;
            for j in list.neighbours(i) {
                let j = j as usize;
                let d = bx.delta(&pos[i], &pos[j]);
                let r = crate::dot(&d, &d).sqrt();
                let du = pot.derivative(r, radii[i] + radii[j]);
                if du != 0.0 {
                    let mut dv = [0.0; D];
                    for k in 0..D {
                        dv[k] = vel[i][k] - vel[j][k];
                    }
                    s += du * crate::dot(&d, &dv) / r;
                }
            }
            0.5 * s
        })
        .collect()
}

/// Total energy Σ_pairs V_ij by brute force over all pairs: the reference for tests.
pub fn energy_brute_force<const D: usize, P: PairPotential>(
    pot: &P,
    pos: &[Vector<D>],
    radii: &[f64],
    bx: &PeriodicBox<D>,
) -> f64 {
    let mut e = 0.0;
    for i in 0..pos.len() {
        for j in i + 1..pos.len() {
            let d = bx.delta(&pos[i], &pos[j]);
            e += pot.energy(crate::dot(&d, &d).sqrt(), radii[i] + radii[j]);
        }
    }
    e
}
