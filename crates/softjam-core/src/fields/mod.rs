//! The one pair-sum kernel and the per-particle fields built on it: F_i, V_i and dV_i/dt.

use crate::{PairPotential, PeriodicBox, Vector, VerletList};
use rayon::prelude::*;
use std::sync::atomic::{AtomicU64, Ordering::Relaxed};
use std::sync::{Mutex, OnceLock};

mod pair_pass;
mod slot;
use pair_pass::*;
use slot::Slot;

/// Particles per parallel work item of the per-particle sweep. Partial sums are formed per
/// chunk and added in chunk order, so reductions do not depend on the number of threads.
pub const CHUNK: usize = 1024;

/// Particles per block of the sweeps' record of displacements ([`moved_and_fast`]): block b
/// is particles FAST_BLOCK·b up to FAST_BLOCK·(b + 1). A divisor of [`CHUNK`], so a chunk's
/// blocks are its own.
pub const FAST_BLOCK: usize = 16;

/// The number of blocks of the displacement record of `n` particles ([`FAST_BLOCK`]).
pub fn fast_blocks(n: usize) -> usize {
    n.div_ceil(FAST_BLOCK)
}

/// `f(q)` for each particle q of a chunk of `len`, in order, each giving the particle's squared
/// displacement since the build: returns the chunk's [`Moved`] and writes into `tops` each
/// block's largest, so that `VerletList::covers_contacts` finds the few fast particles in the
/// blocks that hold one instead of in a pass over all particles (which cost about as much as
/// the rebuilds it saved). Block by block, the block's largest in a register and stored once:
/// a store per particle, or a bit per fast particle, made the fused Euler step 8 % slower at
/// N = 2¹⁴ (`--example step_times`).
#[inline(always)]
pub fn moved_and_fast(tops: &mut [f64], len: usize, mut f: impl FnMut(usize) -> f64) -> Moved {
    debug_assert_eq!(tops.len(), fast_blocks(len));
    let mut m = Moved::default();
    for (b, top) in tops.iter_mut().enumerate() {
        let lo = b * FAST_BLOCK;
        let mut bt = 0.0f64;
        for q in lo..(lo + FAST_BLOCK).min(len) {
            let d2 = f(q);
            m.push(d2);
            bt = crate::max(bt, d2);
        }
        *top = bt;
    }
    m
}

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
    /// max_i |F_i − F_i′|², F_i′ the force this pass overwrote (the previous evaluation's,
    /// in the same internal order): the stepper's error estimate, for nothing extra.
    pub change2_max: f64,
}

/// Scratch of the force pass, kept between steps so the step loop does not allocate: the
/// forces being summed, the 1/D_ij of every pair, and per block of pairs which components may
/// need the minimum image (those two derived from one list build). 1/D_ij is one load where
/// R_i + R_j is two and an add (the d = 3 force pass is 13 % faster with it, for 8 bytes a
/// pair).
#[derive(Debug, Default)]
pub struct PairScratch<const D: usize> {
    /// F_i while the pairs are added in ([`Slot`]), zero between passes. The pass itself holds
    /// the scratch mutably; once it is over, [`take_chunk`] and [`take_each`] take a chunk's
    /// forces out under that chunk's lock in `taken`.
    acc: Vec<Slot<D>>,
    /// One per [`CHUNK`] of `acc`.
    taken: Vec<Mutex<()>>,
    /// Σ_j 4/D_ij² over the contacts of each particle, as f64 bits, for a pass that asks for
    /// the stiffness bound ([`pair_terms_with_stiffness`]); empty otherwise, zero between passes.
    stiff: Vec<AtomicU64>,
    /// K·w for the power iteration on the contact stiffness ([`pair_terms_with_stiffness`]),
    /// as f64 bits like `acc`; empty otherwise, zero between passes.
    probe: Vec<[AtomicU64; D]>,
    inv_d: Vec<f64>,
    /// Per block of pairs, tile after tile: bit a set when a pair of the block may need the
    /// minimum image in component a (see [`image_masks`]).
    image: Vec<u8>,
    /// The first block of each tile in `image`.
    image_at: Vec<u32>,
    /// The list generation `inv_d` and `image` were derived from.
    derived_from: Option<u64>,
    /// Every block takes the minimum image in every component (the reference for tests).
    full_image: bool,
    /// The positions before the last [`force_pass_and_move`] (it writes the moved ones here
    /// and swaps): contents unused, kept to avoid allocating per step.
    spare: Vec<Vector<D>>,
}

impl<const D: usize> Clone for PairScratch<D> {
    /// The derived caches; the sums in progress are zero between passes anyway.
    fn clone(&self) -> Self {
        Self {
            acc: slots(self.acc.len()),
            taken: locks(self.acc.len()),
            stiff: (0..self.stiff.len()).map(|_| AtomicU64::new(0)).collect(),
            probe: zeros(self.probe.len()),
            inv_d: self.inv_d.clone(),
            image: self.image.clone(),
            image_at: self.image_at.clone(),
            derived_from: self.derived_from,
            full_image: self.full_image,
            spare: Vec::new(),
        }
    }
}

fn slots<const D: usize>(n: usize) -> Vec<Slot<D>> {
    (0..n).into_par_iter().map(|_| Slot::default()).collect()
}

fn locks(n: usize) -> Vec<Mutex<()>> {
    (0..n.div_ceil(CHUNK)).map(|_| Mutex::new(())).collect()
}

fn zeros<const D: usize>(n: usize) -> Vec<[AtomicU64; D]> {
    (0..n)
        .into_par_iter()
        .map(|_| std::array::from_fn(|_| AtomicU64::new(0)))
        .collect()
}

impl<const D: usize> PairScratch<D> {
    pub fn bytes(&self) -> usize {
        self.acc.capacity() * std::mem::size_of::<Slot<D>>()
            + self.taken.capacity() * std::mem::size_of::<Mutex<()>>()
            + self.stiff.capacity() * 8
            + self.probe.capacity() * 8 * D
            + self.inv_d.capacity() * 8
            + self.image.capacity()
            + self.image_at.capacity() * 4
            + self.spare.capacity() * 8 * D
    }

    /// A scratch whose force pass takes the minimum image of every pair in every component:
    /// the reference the per-block shortcut is tested against.
    pub fn with_full_image() -> Self {
        Self {
            full_image: true,
            ..Self::default()
        }
    }

    /// Forgets what was derived from a list build, and the spare positions (kept: the buffer
    /// of the sums, which a rebuild does not change in size).
    pub fn invalidate(&mut self) {
        self.inv_d = Vec::new();
        self.image = Vec::new();
        self.image_at = Vec::new();
        self.spare = Vec::new();
        self.derived_from = None;
    }
}

/// Pairs per block: the block's distances and terms stay in L1, and its image mask covers a
/// short stretch of holders (more blocks away from the faces need no minimum image). A
/// multiple of the potential's lane count. 64: of 32, 64, 128, 256 and 512 the fastest or
/// level with it (kernel example, force pass at d = 3, N = 2^16: 50.5 ns/particle with 256,
/// 46.7 with 64 on one thread; 28.6 and 27.8 on two).
const BLOCK: usize = 64;

/// Computes F_i = Σ_j F_ij for every particle over the Verlet list, with the system sums.
/// The pairs are worked through once each (i < j), tile by tile ([`crate::tiles::Tiles`]), a block of pairs
/// at a time: the minimum-image vectors and r², then the pair terms −U′/r (a batch the
/// compiler vectorises), then F_ij added to F_i and subtracted from F_j. Each tile has a fixed
/// order and the phases run one after the other, so every sum has a fixed order.
pub fn force_pass<const D: usize, P: PairPotential>(
    pot: &P,
    pos: &[Vector<D>],
    radii: &[f64],
    list: &VerletList<D>,
    bx: &PeriodicBox<D>,
    forces: &mut [Vector<D>],
    scratch: &mut PairScratch<D>,
) -> ForceSums {
    let chunks: Vec<Mutex<&mut [Vector<D>]>> = forces.chunks_mut(CHUNK).map(Mutex::new).collect();
    let particle_sums: Vec<OnceLock<ParticleSums>> =
        chunks.iter().map(|_| OnceLock::new()).collect();
    let sweep = |c: usize, acc: &[Slot<D>]| {
        let mut out = chunks[c].lock().expect("one claim per chunk");
        // SAFETY: the sweep runs once per chunk, after every tile phase (pair_pass).
        #[allow(unsafe_code)]
        let change2 = unsafe { take_forces(&acc[c * CHUNK..], &mut out) };
        let (f2sum, f2max) = force_sums(&out);
        let _ = particle_sums[c].set((f2sum, f2max, change2, Moved::default()));
    };
    let pair_sums = pair_pass(
        pot,
        pos,
        radii,
        list,
        bx,
        scratch,
        Some((chunks.len(), &sweep)),
    );
    combine(&pair_sums, &taken(particle_sums))
}

/// The per-item outputs of one parallel region (tiles or chunks), in index order.
fn taken<T>(slots: Vec<OnceLock<T>>) -> Vec<T> {
    // run_phases returns only after every item of every phase has run.
    slots
        .into_iter()
        .map(|s| s.into_inner().expect("every item ran"))
        .collect()
}

/// Per chunk: Σ |F_i|², max |F_i|², max |ΔF_i|², the displacements.
pub type ParticleSums = (f64, f64, f64, Moved);

/// Per tile in phase order: (Σ V_ij, contacts), from [`pair_terms`].
pub struct PairTotals(Vec<(f64, u64)>);

/// The first half of a force pass, for a caller that fuses its own sweep over the particles
/// into the second half: the pair terms summed into `scratch`, to be taken out chunk by chunk
/// ([`take_chunk`]) and the sums formed with [`finish_sums`]. Together they do what
/// [`force_pass`] does, bit for bit.
pub fn pair_terms<const D: usize, P: PairPotential>(
    pot: &P,
    pos: &[Vector<D>],
    radii: &[f64],
    list: &VerletList<D>,
    bx: &PeriodicBox<D>,
    scratch: &mut PairScratch<D>,
) -> PairTotals {
    PairTotals(pair_pass(pot, pos, radii, list, bx, scratch, None))
}

/// [`pair_terms`], and in the same pass per particle Σ_j 4/D_ij² over its contacts, to be
/// taken out with [`take_stiffness`]: the bound ρ(H) ≤ max_i Σ_j 4/D_ij² of
/// [`crate::stiffness`], for the cost of a few adds per contact; and the product K·w of the
/// contact stiffness matrix K = Σ_contacts (2/D_ij²) (e_i − e_j)(e_i − e_j)ᵀ ⊗ r̂r̂ᵀ with
/// `probe` (one power iteration towards ρ(K) ≥ ρ(H); K drops the tangential terms, which are
/// negative in contact), to be taken out with [`take_probe`]. The sums have the force pass's
/// fixed order, so both are the same for any number of threads. Without `bound` the
/// Gershgorin sums are skipped, without `probe` the product (they stay zero).
#[allow(clippy::too_many_arguments)]
pub fn pair_terms_with_stiffness<const D: usize, P: PairPotential>(
    pot: &P,
    pos: &[Vector<D>],
    radii: &[f64],
    list: &VerletList<D>,
    bx: &PeriodicBox<D>,
    scratch: &mut PairScratch<D>,
    probe: Option<&[Vector<D>]>,
    bound: bool,
) -> PairTotals {
    PairTotals(pair_pass_with::<D, P, true>(
        pot, pos, radii, list, bx, scratch, probe, bound, None,
    ))
}

/// Chunk `c`'s K·w out of `scratch` after [`pair_terms_with_stiffness`], leaving those entries
/// zero: `w` (the chunk's slice of the probe the pass read) is overwritten with `scale`·K·w.
/// Returns (Σ |w|² before, Σ |K·w|²) over the chunk, in order.
pub fn take_probe<const D: usize>(
    scratch: &PairScratch<D>,
    c: usize,
    w: &mut [Vector<D>],
    scale: f64,
) -> (f64, f64) {
    let (mut old2, mut new2) = (0.0f64, 0.0f64);
    for (x, a) in w.iter_mut().zip(&scratch.probe[c * CHUNK..]) {
        for k in 0..D {
            let u = f64::from_bits(a[k].load(Relaxed));
            a[k].store(0, Relaxed);
            old2 += x[k] * x[k];
            new2 += u * u;
            x[k] = scale * u;
        }
    }
    (old2, new2)
}

/// The largest per-particle stiffness sum of chunk `c` after [`pair_terms_with_stiffness`],
/// leaving those entries zero.
pub fn take_stiffness<const D: usize>(scratch: &PairScratch<D>, c: usize, len: usize) -> f64 {
    let mut max = 0.0f64;
    for s in &scratch.stiff[c * CHUNK..c * CHUNK + len] {
        max = crate::max(max, f64::from_bits(s.load(Relaxed)));
        s.store(0, Relaxed);
    }
    max
}

/// Chunk `c`'s forces (particles c·CHUNK onwards) out of `scratch` into `out`, leaving those
/// zero; returns the chunk's sums (with no displacements).
pub fn take_chunk<const D: usize>(
    scratch: &PairScratch<D>,
    c: usize,
    out: &mut [Vector<D>],
) -> ParticleSums {
    let acc = &scratch.acc[c * CHUNK..c * CHUNK + out.len()];
    let _mine = scratch.taken[c]
        .lock()
        .expect("a chunk's forces taken whole");
    // SAFETY: under the chunk's lock, and no pass runs while `scratch` is shared.
    #[allow(unsafe_code)]
    let change2 = unsafe { take_forces(acc, out) };
    let (f2sum, f2max) = force_sums(out);
    (f2sum, f2max, change2, Moved::default())
}

/// Chunk `c`'s forces out of `scratch` one particle at a time, `f(k, F)` for the k-th particle
/// of the chunk, leaving those entries zero: for a caller that uses each force once and needs
/// no copy of it (an intermediate stage of a multi-stage step) nor the sums. Each `f` moves
/// its particle and gives its squared displacement since the build, which come back as the
/// chunk's [`Moved`] and its blocks' largest ([`moved_and_fast`]).
#[inline(always)]
pub fn take_each<const D: usize>(
    scratch: &PairScratch<D>,
    c: usize,
    len: usize,
    tops: &mut [f64],
    mut f: impl FnMut(usize, &Vector<D>) -> f64,
) -> Moved {
    let _mine = scratch.taken[c]
        .lock()
        .expect("a chunk's forces taken whole");
    let acc = &scratch.acc[c * CHUNK..c * CHUNK + len];
    moved_and_fast(tops, len, |k| {
        // SAFETY: under the chunk's lock, and no pass runs while `scratch` is shared.
        #[allow(unsafe_code)]
        let v = unsafe { acc[k].take() };
        f(k, &v)
    })
}

/// The system sums of a pass from its pair totals and its chunks' sums in chunk order.
pub fn finish_sums(pair: &PairTotals, chunks: &[ParticleSums]) -> ForceSums {
    combine(&pair.0, chunks)
}

/// The summed forces out of `acc` into `out`, leaving `acc` zero for the next pass; returns
/// max |new − old|² over the chunk.
///
/// # Safety
/// No other thread touches the first `out.len()` slots of `acc` during the call.
#[allow(unsafe_code)]
#[inline(always)]
unsafe fn take_forces<const D: usize>(acc: &[Slot<D>], out: &mut [Vector<D>]) -> f64 {
    let mut change2 = 0.0f64;
    for (o, a) in out.iter_mut().zip(acc) {
        // SAFETY: the caller's contract.
        let (f, d2) = unsafe { take_new_force(a, o) };
        *o = f;
        change2 = crate::max(change2, d2);
    }
    change2
}

/// One particle's summed force out of its accumulator, leaving the accumulator zero, with
/// |new − old|² against `old`.
///
/// # Safety
/// No other thread touches `a` during the call.
#[allow(unsafe_code)]
#[inline(always)]
unsafe fn take_new_force<const D: usize>(a: &Slot<D>, old: &Vector<D>) -> (Vector<D>, f64) {
    // SAFETY: the caller's contract.
    let f = unsafe { a.take() };
    let mut d2 = 0.0;
    for c in 0..D {
        let d = f[c] - old[c];
        d2 += d * d;
    }
    (f, d2)
}

/// What [`force_pass_and_move`] needs to move the particles.
pub struct Move<'a, const D: usize> {
    pub dt: f64,
    pub images: &'a mut [[i32; D]],
    pub build_positions: &'a [Vector<D>],
    /// Each block's largest squared displacement, written ([`moved_and_fast`]); [`fast_blocks`]
    /// long.
    pub tops: &'a mut [f64],
}

/// [`force_pass`], then in the same sweep over the particles the Euler step x ← x + Δt·F
/// (wrapped, images counted), for a Δt known before the forces (a fixed step): the pairs have
/// all been read by then, so each particle moves as soon as its force is taken. Returns the
/// sums of the forces at the old positions and the two largest squared displacements since the
/// list's build. The arithmetic is that of a force pass followed by [`euler_move`], so the
/// result is the same bit for bit.
#[allow(clippy::too_many_arguments)]
pub fn force_pass_and_move<const D: usize, P: PairPotential>(
    pot: &P,
    pos: &mut Vec<Vector<D>>,
    mv: Move<'_, D>,
    radii: &[f64],
    list: &VerletList<D>,
    bx: &PeriodicBox<D>,
    forces: &mut [Vector<D>],
    scratch: &mut PairScratch<D>,
) -> (ForceSums, Moved) {
    let dt = mv.dt;
    type Pieces<'a, const D: usize> = (
        &'a mut [Vector<D>],
        &'a mut [Vector<D>],
        &'a mut [[i32; D]],
        &'a mut [f64],
    );
    let n = pos.len();
    assert_eq!(
        mv.tops.len(),
        fast_blocks(n),
        "one top per FAST_BLOCK particles"
    );
    // The moves run in the pair pass's parallel region, while the pairs may still be reading
    // the old positions: the new ones go into a second buffer, swapped in at the end.
    let mut spare = std::mem::take(&mut scratch.spare);
    if spare.len() != n {
        crate::reset_exact(&mut spare, n);
        spare.resize(n, [0.0; D]);
    }
    let old: &[Vector<D>] = pos;
    let chunks: Vec<Mutex<Pieces<'_, D>>> = forces
        .chunks_mut(CHUNK)
        .zip(spare.chunks_mut(CHUNK))
        .zip(mv.images.chunks_mut(CHUNK))
        .zip(mv.tops.chunks_mut(CHUNK / FAST_BLOCK))
        .map(|(((f, x), im), b)| Mutex::new((f, x, im, b)))
        .collect();
    let particle_sums: Vec<OnceLock<ParticleSums>> =
        chunks.iter().map(|_| OnceLock::new()).collect();
    let xb = mv.build_positions;
    let sweep = |c: usize, acc: &[Slot<D>]| {
        let mut guard = chunks[c].lock().expect("one claim per chunk");
        let (out, xs, ims, tops) = &mut *guard;
        // One pass: take the force, its sums (in particle order, as `take_forces` and
        // `force_sums` add them) and the move, while the particle is in registers.
        let (mut change2, mut f2sum, mut f2max) = (0.0f64, 0.0f64, 0.0f64);
        let mut m = Moved::default();
        let at = c * CHUNK;
        let len = out.len();
        let blocks = (out.chunks_mut(FAST_BLOCK))
            .zip(xs.chunks_mut(FAST_BLOCK))
            .zip(ims.chunks_mut(FAST_BLOCK))
            .zip(
                acc[at..at + len]
                    .chunks(FAST_BLOCK)
                    .zip(old[at..at + len].chunks(FAST_BLOCK))
                    .zip(xb[at..at + len].chunks(FAST_BLOCK)),
            )
            .zip(tops.iter_mut());
        for ((((out, xs), ims), ((acc, old), xb)), top) in blocks {
            // Block by block, as [`moved_and_fast`].
            let mut bt = 0.0f64;
            let rows = (out.iter_mut().zip(xs.iter_mut()).zip(ims.iter_mut()))
                .zip(acc.iter().zip(old).zip(xb));
            for (((o, x), im), ((a, x0), b)) in rows {
                // The force in registers: read back from `out`, the 8-byte stores just made
                // would be loaded as one 16-byte vector, which the CPU cannot forward from its
                // store buffer (perf: 38 % of the sweep stalled on that load at d = 3).
                // SAFETY: the sweep runs once per chunk, after every tile phase (pair_pass),
                // and reads only its own chunk's slots.
                #[allow(unsafe_code)]
                let (f, d2) = unsafe { take_new_force(a, o) };
                *o = f;
                change2 = crate::max(change2, d2);
                let step: Vector<D> = std::array::from_fn(|c| dt * f[c]);
                let f2 = crate::dot(&f, &f);
                f2sum += f2;
                f2max = crate::max(f2max, f2);
                let r2 = euler_step(bx, x0, x, im, &step, b);
                m.push(r2);
                bt = crate::max(bt, r2);
            }
            *top = bt;
        }
        let _ = particle_sums[c].set((f2sum, f2max, change2, m));
    };
    let pair_sums = pair_pass(
        pot,
        old,
        radii,
        list,
        bx,
        scratch,
        Some((chunks.len(), &sweep)),
    );
    drop(chunks);
    std::mem::swap(pos, &mut spare);
    scratch.spare = spare;
    let particle_sums = taken(particle_sums);
    let moved = particle_sums
        .iter()
        .fold(Moved::default(), |a, p| a.merge(p.3));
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
    let from = *x;
    euler_step(bx, &from, x, im, step, x_build)
}

/// [`euler_move`] from `from` into `to`, for a sweep that writes the moved positions to
/// another buffer.
#[inline(always)]
pub fn euler_step<const D: usize>(
    bx: &PeriodicBox<D>,
    from: &Vector<D>,
    to: &mut Vector<D>,
    im: &mut [i32; D],
    step: &Vector<D>,
    x_build: &Vector<D>,
) -> f64 {
    // A step rarely crosses a face: the wrap (and the image counts, not even read otherwise)
    // out of line, working on what was written to `to`, so that the common path keeps the new
    // position in registers. (When it went to the wrap as an array, it lived on the stack,
    // written in 8-byte pieces and read back as a 16-byte vector, which the store buffer
    // cannot forward: half of the d = 3 sweep's samples.)
    let l = bx.side();
    let mut outside = false;
    // The plain difference is the minimum image unless the particle crossed a face since the
    // build (then some component, so the whole, exceeds L/2): the image only for those few.
    let mut d2 = 0.0;
    for a in 0..D {
        let y = from[a] + step[a];
        to[a] = y;
        outside |= !(y >= 0.0 && y < l);
        let d = y - x_build[a];
        d2 += d * d;
    }
    if outside {
        return crossed(bx, to, im, x_build);
    }
    if d2 > bx.half_side() * bx.half_side() {
        d2 = image_distance2(bx, to, x_build);
    }
    d2
}

/// The rest of [`euler_step`] for an x ← x + step outside the box: every component wrapped
/// ([`PeriodicBox::wrap1`] leaves one inside as it is), the crossings added to `im`, and the
/// squared minimum-image distance from the build position.
#[cold]
#[inline(never)]
fn crossed<const D: usize>(
    bx: &PeriodicBox<D>,
    x: &mut Vector<D>,
    im: &mut [i32; D],
    x_build: &Vector<D>,
) -> f64 {
    for a in 0..D {
        let (v, w) = bx.wrap1(x[a]);
        x[a] = v;
        im[a] += w;
    }
    // The same bits as the common path's plain difference wherever that is taken: the image
    // leaves each component under L/2 as it is.
    image_distance2(bx, x, x_build)
}

#[cold]
#[inline(never)]
fn image_distance2<const D: usize>(bx: &PeriodicBox<D>, x: &Vector<D>, x_build: &Vector<D>) -> f64 {
    let d = bx.delta(x, x_build);
    crate::dot(&d, &d)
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
fn combine(pair_sums: &[(f64, u64)], particle_sums: &[ParticleSums]) -> ForceSums {
    let mut s = ForceSums::default();
    for &(e, c) in pair_sums {
        s.energy += e;
        s.contacts += 2 * c;
    }
    for &(f2, m, c, _) in particle_sums {
        s.force2 += f2;
        s.force2_max = s.force2_max.max(m);
        s.change2_max = s.change2_max.max(c);
    }
    s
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
