//! Pipeline files (`pipelines/*.toml`): runs as a base configuration plus sweeps, analyses with
//! their parameters, figures naming the tables they plot. Each artefact is keyed by a hash of
//! what it depends on, so a second execution redoes only what changed.

pub mod ensemble;
pub mod ensemble_figures;
pub mod execute;
pub mod figure;
pub mod figures;
pub mod plan;

pub use plan::{Artefact, Pipeline, PipelineError, Plan};
