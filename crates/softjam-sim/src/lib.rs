//! The softjam simulator: initial conditions, the explicit-Euler and Runge–Kutta–Chebyshev
//! integrators, the recording schedule and the validated run plan. It never touches files
//! except to read an initial configuration; frames and diagnostics leave through the [`Observer`] trait.

pub mod config;
pub mod init;
pub mod rkc;
mod rkc_run;
pub mod run;
pub mod schedule;
pub mod system;

pub use config::{ConfigError, ErrorNorm, InitKind, IntegratorKind, Plan, RunConfig, TimeStep};
pub use run::{run, Diagnostics, Observer, ObserverError, RunSummary, SimError, StopReason};
pub use schedule::Schedule;
pub use system::System;
