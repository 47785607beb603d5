//! Pipeline files (`pipelines/*.toml`): runs as a base configuration plus sweeps, analyses with
//! their parameters, figures naming the tables they plot. Each artefact is keyed by a hash of
//! what it depends on, so a second execution redoes only what changed.
//!
//! Without the default feature `execute` the crate only reads and plans pipeline files (no
//! polars tables of its own, no figures, no executor): what the fuzz target for pipeline files
//! needs, built without the figures' SVG and font stack.

#[cfg(feature = "execute")]
pub mod ensemble;
#[cfg(feature = "execute")]
pub mod ensemble_figures;
#[cfg(feature = "execute")]
pub mod execute;
#[cfg(feature = "execute")]
pub mod figure;
#[cfg(feature = "execute")]
pub mod figures;
pub mod plan;

pub use plan::{Artefact, Pipeline, PipelineError, Plan};
