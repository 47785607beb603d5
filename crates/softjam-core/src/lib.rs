//! Geometry, potential, neighbour search and per-particle fields of the softjam model
//! (`shared/docs/MODEL.md`). No I/O and no integrator: the analysis side links this crate alone.

pub mod fields;
pub mod frame;
pub mod geometry;
pub mod neighbour;
pub mod pbc;
pub mod potential;
pub mod rng;

pub use frame::Frame;
pub use geometry::{box_length, species_radii, R_LARGE, R_SMALL};
pub use neighbour::{NeighbourError, VerletList};
pub use pbc::PeriodicBox;
pub use potential::{Harmonic, PairPotential};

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
