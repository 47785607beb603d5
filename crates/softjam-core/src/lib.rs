//! Geometry, potential, neighbour search and per-particle fields of the softjam model
//! (`shared/docs/MODEL.md`). No I/O and no integrator: the analysis side links this crate alone.

pub mod cpu;
pub mod fields;
pub mod frame;
pub mod geometry;
pub mod header;
pub mod neighbour;
pub mod pbc;
pub mod phases;
pub mod potential;
pub mod record_types;
pub mod rng;
pub mod stiffness;
pub mod tiles;

pub use frame::Frame;
pub use geometry::{box_length, species_radii, R_LARGE, R_SMALL};
pub use header::RunHeader;
pub use neighbour::{NeighbourError, VerletList};
pub use pbc::PeriodicBox;
pub use potential::{Harmonic, PairPotential};
pub use record_types::{Checkpoint, Diagnostics, Observer, ObserverError, StepState, TracerSample};

use rayon::iter::ParallelExtend;

/// A position or velocity in d dimensions.
pub type Vector<const D: usize> = [f64; D];

#[inline(always)]
pub fn dot<const D: usize>(a: &Vector<D>, b: &Vector<D>) -> f64 {
    let mut s = 0.0;
    for k in 0..D {
        s += a[k] * b[k];
    }
    s
}

/// `s` cut into consecutive pieces of the given lengths (the rest, if any, is left out), so
/// that each can go to its own parallel task.
pub fn split_lengths<T>(s: &mut [T], lengths: impl IntoIterator<Item = usize>) -> Vec<&mut [T]> {
    let mut rest = s;
    let mut pieces = Vec::new();
    for len in lengths {
        let (head, tail) = std::mem::take(&mut rest).split_at_mut(len);
        pieces.push(head);
        rest = tail;
    }
    pieces
}

/// max(a, b) for numbers that are never NaN, as one instruction (`f64::max` adds the NaN
/// handling IEEE asks of it, three more on x86-64 at every pair).
#[inline(always)]
pub fn max(a: f64, b: f64) -> f64 {
    if a > b {
        a
    } else {
        b
    }
}

/// Empties `v` and makes its capacity exactly `len` unless it is already within 25 % above:
/// lists shrink a lot after the first steps from a random start, and amortised growth would
/// otherwise keep up to twice the memory they need.
pub fn reset_exact<T>(v: &mut Vec<T>, len: usize) {
    v.clear();
    if v.capacity() < len || v.capacity() > len + len / 4 + 64 {
        // The old buffer goes first, so old and new are never held at once.
        *v = Vec::new();
        v.reserve_exact(len);
    }
}

/// `v` resized to `len` copies of `x` with the capacity rule of [`reset_exact`]. When it already
/// has that length its contents are left as they are: for buffers that are overwritten anyway.
/// The copies are written in parallel: a fresh buffer of a million pairs is megabytes, and one
/// thread writing it (and taking its page faults) was a visible part of a list rebuild.
pub fn fill_exact<T: Clone + Send + Sync>(v: &mut Vec<T>, len: usize, x: T) {
    if v.len() == len && v.capacity() <= len + len / 4 + 64 {
        return;
    }
    reset_exact(v, len);
    v.par_extend(rayon::iter::repeat_n(x, len));
}
