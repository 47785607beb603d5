//! The letter's analyses (MODEL.md, "Observables", with exactly those conventions) as functions
//! of frames, and their tables as Polars frames. Depends on the frame format and the shared
//! geometry, never on the integrator.

pub mod analyze;
pub mod colour;
pub mod correlate;
pub mod fit;
pub mod grid;
pub mod msd;
pub mod nonaffine;
pub mod speeds;
pub mod synthetic;
pub mod table;
pub mod threshold;

/// The version written into every table's metadata (the workspace's).
pub const VERSION: &str = env!("CARGO_PKG_VERSION");

#[derive(Debug, thiserror::Error)]
pub enum AnalysisError {
    #[error("invalid `{field}` = {value}: {allowed}")]
    Invalid {
        field: &'static str,
        value: String,
        allowed: String,
    },
    #[error("{0}")]
    Replay(#[from] softjam_record::ReplayError),
    #[error("{0}")]
    Polars(#[from] polars::error::PolarsError),
    #[error("cannot write {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{0}")]
    Neighbour(#[from] softjam_core::NeighbourError),
    #[error("{0}")]
    Other(String),
}

pub fn invalid(
    field: &'static str,
    value: impl std::fmt::Display,
    allowed: impl Into<String>,
) -> AnalysisError {
    AnalysisError::Invalid {
        field,
        value: value.to_string(),
        allowed: allowed.into(),
    }
}
