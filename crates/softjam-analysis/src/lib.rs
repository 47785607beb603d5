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

/// What an analysis of this kind writes, where it changed since the first release: a part of
/// the pipeline's analysis keys, so that results cached before the change are made again.
pub fn revision(kind: &str) -> Option<&'static str> {
    match kind {
        // The `msd_crossing` table.
        "msd" => Some("tables-2"),
        _ => None,
    }
}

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
