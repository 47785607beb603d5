//! The pair pass itself: tiles of the half list in phase order, each block's pair terms by
//! lanes, scattered into the per-particle accumulators.

use super::*;
use crate::potential::Lanes;
use crate::tiles::PHASES;
use std::sync::atomic::{AtomicU64, Ordering::Relaxed};
use std::sync::OnceLock;

/// The pairs of the force pass, added into `scratch.acc`; per tile in phase order
/// (Σ V_ij, contacts).
pub(super) fn pair_pass<const D: usize, P: PairPotential>(
    pot: &P,
    pos: &[Vector<D>],
    radii: &[f64],
    list: &VerletList<D>,
    bx: &PeriodicBox<D>,
    scratch: &mut PairScratch<D>,
    sweep: Sweep<'_, D>,
) -> Vec<(f64, u64)> {
    pair_pass_with::<D, P, false>(pot, pos, radii, list, bx, scratch, None, false, sweep)
}

/// A sweep over the particles in chunks of [`CHUNK`] that runs in the pair pass's parallel
/// region once every pair is in: `(chunks, f)`, `f(c, acc)` for chunk c.
pub(super) type Sweep<'a, const D: usize> = Option<(usize, &'a (dyn Fn(usize, &[Slot<D>]) + Sync))>;

/// The pair pass; with `STIFF` each contact also adds 4/D_ij² to both particles' entries of
/// `scratch.stiff` (a contact is a pair with a positive force term, r < D_ij) and its block
/// of K·probe to `scratch.probe` (each only when asked for).
#[allow(clippy::too_many_arguments)]
pub(super) fn pair_pass_with<const D: usize, P: PairPotential, const STIFF: bool>(
    pot: &P,
    pos: &[Vector<D>],
    radii: &[f64],
    list: &VerletList<D>,
    bx: &PeriodicBox<D>,
    scratch: &mut PairScratch<D>,
    probe: Option<&[Vector<D>]>,
    bound: bool,
    sweep: Sweep<'_, D>,
) -> Vec<(f64, u64)> {
    let n = pos.len();
    let radii = &radii[..n];
    if scratch.acc.len() != n {
        scratch.acc = slots(n);
        scratch.taken = locks(n);
    }
    if STIFF && scratch.stiff.len() != n {
        scratch.stiff = (0..n).into_par_iter().map(|_| AtomicU64::new(0)).collect();
    }
    if STIFF && probe.is_some() && scratch.probe.len() != n {
        scratch.probe = zeros(n);
    }
    assert!(
        probe.is_none_or(|w| w.len() == n),
        "one probe entry per particle"
    );
    // A list built from the radii carries the pairs' 1/D_ij (the radii a pass is given are
    // the ones its list was built with: the list's cutoffs come from them too).
    let from_list = list.inverse_diameters().len() == list.half_pairs();
    if scratch.derived_from != Some(list.generation()) {
        if from_list {
            scratch.inv_d = Vec::new();
        } else {
            fill_inverse_diameters(radii, list, &mut scratch.inv_d);
        }
        image_masks(list, bx, scratch);
        scratch.derived_from = Some(list.generation());
    }
    let tiles = list.tiles();
    let (firsts, seconds) = (list.pair_firsts(), list.pair_seconds());
    let inv_d = if from_list {
        list.inverse_diameters()
    } else {
        &scratch.inv_d
    };
    let (acc, image, image_at) = (&scratch.acc[..n], &scratch.image, &scratch.image_at);
    let (stiff, kw) = (&scratch.stiff, &scratch.probe);
    let tile = |t: usize| -> (f64, u64) {
        let mut lanes = Lanes::default();
        let mut r2 = [0.0f64; BLOCK];
        let mut dist2 = [0.0f64; BLOCK];
        let mut d = [[0.0f64; D]; BLOCK];
        let masks = &image[image_at[t] as usize..image_at[t + 1] as usize];
        for (&mask, block) in masks.iter().zip(tile_blocks(list, t)) {
            let len = block.len();
            let ends = (&firsts[block.clone()], &seconds[block.clone()]);
            let mut v = Vectors {
                d: &mut d,
                r2: &mut r2,
            };
            match mask {
                0 => v.fill::<0>(bx, pos, ends),
                1 => v.fill::<1>(bx, pos, ends),
                _ => v.fill::<ALL>(bx, pos, ends),
            }
            if STIFF && probe.is_some() {
                dist2[..len].copy_from_slice(&r2[..len]);
            }
            pot.batch(&mut r2[..len], &inv_d[block.clone()], &mut lanes);
            scatter(acc, ends, &d[..len], &r2[..len]);
            if STIFF {
                if bound {
                    scatter_bound(stiff, ends, &r2[..len], &inv_d[block.clone()]);
                }
                if let Some(w) = probe {
                    let terms = (&r2[..len], &dist2[..len], &inv_d[block]);
                    scatter_probe(kw, w, ends, &d[..len], terms);
                }
            }
        }
        lanes.total()
    };
    // One parallel region: the tile phases, then the sweep (phases::run_phases).
    let mut items: Vec<usize> = (0..PHASES).map(|p| tiles.phase(p).len()).collect();
    items.push(sweep.map_or(0, |s| s.0));
    let sums: Vec<OnceLock<(f64, u64)>> = (0..tiles.count()).map(|_| OnceLock::new()).collect();
    crate::phases::run_phases(&items, |p, k| {
        if p < PHASES {
            let t = tiles.phase(p).start + k;
            let _ = sums[t].set(tile(t));
        } else if let Some((_, f)) = sweep {
            f(k, acc);
        }
    });
    // Tiles are numbered phase after phase, so this is phase order.
    super::taken(sums)
}

/// F_i += t·d and F_j −= t·d for each pair (i, j) of a block, in order: each as whole vectors
/// (the same adds per component, so the same bits as component by component).
#[inline(always)]
pub(super) fn scatter<const D: usize>(
    acc: &[Slot<D>],
    (firsts, seconds): (&[u32], &[u32]),
    d: &[Vector<D>],
    terms: &[f64],
) {
    for (((&i, &j), d), &t) in firsts.iter().zip(seconds).zip(d).zip(terms) {
        let (fi, fj) = (&acc[i as usize], &acc[j as usize]);
        let q: [f64; D] = std::array::from_fn(|c| d[c] * t);
        // SAFETY: a block belongs to one tile, and the tiles that run at once (those of one
        // phase) write disjoint particles (`Tiles`; tested in tiles.rs); phases follow one
        // another through run_phases' release and acquire counts, and the pass holds the
        // scratch mutably, so nothing else touches the slots meanwhile.
        #[allow(unsafe_code)]
        unsafe {
            fi.add(&q);
            fj.sub(&q);
        }
    }
}

/// k_i += 4/D² and k_j += 4/D² for each pair of a block in contact (force term > 0).
#[inline(always)]
pub(super) fn scatter_bound(
    stiff: &[AtomicU64],
    (firsts, seconds): (&[u32], &[u32]),
    terms: &[f64],
    inv_d: &[f64],
) {
    for (((&i, &j), &t), &inv) in firsts.iter().zip(seconds).zip(terms).zip(inv_d) {
        if t > 0.0 {
            let k = 4.0 * inv * inv;
            for p in [i, j] {
                let s = &stiff[p as usize];
                s.store((f64::from_bits(s.load(Relaxed)) + k).to_bits(), Relaxed);
            }
        }
    }
}

/// (K·w)_i += y and (K·w)_j −= y with y = (2/D²) (r̂·(w_i − w_j)) r̂ for each pair of a block
/// in contact (force term > 0), in order.
#[inline(always)]
pub(super) fn scatter_probe<const D: usize>(
    kw: &[[AtomicU64; D]],
    w: &[Vector<D>],
    (firsts, seconds): (&[u32], &[u32]),
    d: &[Vector<D>],
    (terms, r2, inv_d): (&[f64], &[f64], &[f64]),
) {
    for k in 0..terms.len() {
        if terms[k] > 0.0 {
            let (i, j) = (firsts[k] as usize, seconds[k] as usize);
            let inv = inv_d[k];
            let mut proj = 0.0;
            for a in 0..D {
                proj += d[k][a] * (w[i][a] - w[j][a]);
            }
            let c = 2.0 * inv * inv * proj / r2[k];
            let (ui, uj) = (&kw[i], &kw[j]);
            for a in 0..D {
                let y = c * d[k][a];
                ui[a].store((f64::from_bits(ui[a].load(Relaxed)) + y).to_bits(), Relaxed);
                uj[a].store((f64::from_bits(uj[a].load(Relaxed)) - y).to_bits(), Relaxed);
            }
        }
    }
}

/// Tile t's pairs in blocks of at most [`BLOCK`] pair ids, each holder range of the tile cut
/// on its own: the order in which the force pass works through them and the image masks are
/// kept.
pub(super) fn tile_blocks<const D: usize>(
    list: &VerletList<D>,
    t: usize,
) -> impl Iterator<Item = std::ops::Range<usize>> + '_ {
    list.tiles().ranges(t).iter().flat_map(|&(lo, hi)| {
        let (p0, p1) = (list.half_offset(lo as usize), list.half_offset(hi as usize));
        (p0..p1)
            .step_by(BLOCK)
            .map(move |k0| k0..(k0 + BLOCK).min(p1))
    })
}

/// Every component needs the minimum image.
pub(super) const ALL: u8 = u8::MAX;

/// A block's pair vectors r_i − r_j and their r².
pub(super) struct Vectors<'a, const D: usize> {
    d: &'a mut [Vector<D>; BLOCK],
    r2: &'a mut [f64; BLOCK],
}

impl<const D: usize> Vectors<'_, D> {
    /// For the pairs (firsts[k], seconds[k]), with the minimum image only in the components
    /// of `IMAGE`'s bits: in the others it would give back the plain difference anyway
    /// ([`image_masks`]), so the values are those of [`PeriodicBox::delta`] bit for bit.
    #[inline(always)]
    fn fill<const IMAGE: u8>(
        &mut self,
        bx: &PeriodicBox<D>,
        pos: &[Vector<D>],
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
        }
    }
}

/// Per block of pairs, which components of its pair vectors may need the minimum image
/// until the list's next build. Component a of a pair does not when at the build both
/// particles sat at least m = cutoff + 2·skin inside the box in a, and cutoff + 4·skin < L/2:
/// their minimum-image distance was under the cutoff, and through the faces it would have been
/// at least 2m, so it was the plain difference; until the next build each moves less than a
/// skin ([`Moved`]), so neither wraps in a and the plain difference stays under L/2, where the
/// minimum image is the identity (twice the skin in both margins leaves room for rounding).
/// A flag per particle and component, so a pair costs two byte loads. In cell order most
/// blocks are away from the faces of the box, where only the x rows end.
pub(super) fn image_masks<const D: usize>(
    list: &VerletList<D>,
    bx: &PeriodicBox<D>,
    scratch: &mut PairScratch<D>,
) {
    let tiles = list.tiles();
    crate::reset_exact(&mut scratch.image_at, tiles.count() + 1);
    let mut at = 0u32;
    scratch.image_at.push(0);
    for t in 0..tiles.count() {
        at += tile_blocks(list, t).count() as u32;
        scratch.image_at.push(at);
    }
    crate::fill_exact(&mut scratch.image, at as usize, ALL);
    let (skin, l) = (list.skin(), bx.side());
    let margin = list.cutoff() + 2.0 * skin;
    if scratch.full_image || list.cutoff() + 4.0 * skin >= 0.5 * l {
        scratch.image.fill(ALL);
        return;
    }
    // Bit a set: the particle sat at least `margin` inside the box in component a.
    let deep: Vec<u8> = list
        .build_positions()
        .par_iter()
        .map(|x| {
            let mut bits = 0u8;
            for (a, &v) in x.iter().enumerate() {
                bits |= u8::from(v >= margin && v < l - margin) << a;
            }
            bits
        })
        .collect();
    let every = ((1u16 << D) - 1) as u8;
    let image_at = &scratch.image_at;
    let pieces = crate::split_lengths(
        &mut scratch.image,
        (0..tiles.count()).map(|t| (image_at[t + 1] - image_at[t]) as usize),
    );
    let (firsts, seconds) = (list.pair_firsts(), list.pair_seconds());
    pieces.into_par_iter().enumerate().for_each(|(t, masks)| {
        for (mask, block) in masks.iter_mut().zip(tile_blocks(list, t)) {
            let mut both = every;
            for (&i, &j) in firsts[block.clone()].iter().zip(&seconds[block]) {
                both &= deep[i as usize] & deep[j as usize];
            }
            *mask = every & !both;
        }
    });
}

/// 1/D_ij for every pair of the half list, in pair-id order.
pub(super) fn fill_inverse_diameters<const D: usize>(
    radii: &[f64],
    list: &VerletList<D>,
    out: &mut Vec<f64>,
) {
    crate::fill_exact(out, list.half_pairs(), 0.0);
    let (firsts, seconds) = (list.pair_firsts(), list.pair_seconds());
    out.par_chunks_mut(BLOCK * 64)
        .enumerate()
        .for_each(|(c, piece)| {
            let at = c * BLOCK * 64;
            let ends = firsts[at..].iter().zip(&seconds[at..]);
            for (x, (&i, &j)) in piece.iter_mut().zip(ends) {
                *x = 1.0 / (radii[i as usize] + radii[j as usize]);
            }
        });
}
