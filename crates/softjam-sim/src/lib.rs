//! The softjam simulator: initial conditions, the explicit-Euler and Runge–Kutta–Chebyshev
//! integrators, the recording schedule and the validated run plan. It never touches files
//! except to read an initial configuration; frames and diagnostics leave through the [`Observer`] trait.

pub mod config;
pub mod dpd;
pub mod init;
#[cfg(feature = "parquet")]
mod parquet_footer;
pub mod rkc;
mod rkc_run;
pub mod run;
pub mod schedule;
pub mod system;

pub use config::{
    ChunkCompression, ConfigError, DragKind, ErrorNorm, InitKind, IntegratorKind, Plan, RunConfig,
    TimeStep, VelocityPrecision,
};
pub use run::{run, Diagnostics, Observer, ObserverError, RunSummary, SimError, StopReason};
pub use schedule::Schedule;

/// The revision of an integrator's numbers: raised whenever a change makes a run of the same
/// configuration produce different bits, so that caches keyed on the configuration (the
/// pipeline's) rerun it. None for the first revision, which older keys were made without.
/// RKC 2: the stage count from the power-iteration estimate of ρ instead of the Gershgorin
/// bound alone. Euler 2 and RKC 3: the neighbour list kept past the displacement criterion
/// while no pair outside it touches (fewer rebuilds, so sums in another order).
pub fn numerics_revision(integrator: IntegratorKind) -> Option<&'static str> {
    match integrator {
        IntegratorKind::Euler => Some("euler-2"),
        IntegratorKind::Rkc => Some("rkc-3"),
    }
}
pub use system::System;
