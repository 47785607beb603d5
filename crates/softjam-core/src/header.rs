//! What a recording says about its run before any frame: the application's view of the
//! header message (`softjam-schema` converts it to and from the wire).

/// The units every recorded number is in, as words.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Units {
    pub length: String,
    pub time: String,
    pub energy: String,
}

/// A window of simulated time in which tracers are sampled every `every`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TracerWindow {
    pub t_start: f64,
    pub t_end: f64,
    pub every: f64,
}

/// When the run writes what.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RecordingSchedule {
    /// Every scheduled frame time, sorted.
    pub frame_times: Vec<f64>,
    pub diagnostics_every: u64,
    pub tracers_every: u64,
    pub tracer_windows: Vec<TracerWindow>,
    /// Checkpoints every this many steps (0: only at the end).
    pub checkpoint_every_steps: u64,
}

/// The run header: versions, the resolved configuration, the system and the conventions.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RunHeader {
    pub format_version: u32,
    pub softjam_version: String,
    pub git_commit: String,
    /// The fully resolved run configuration (every key, defaults included) as TOML.
    pub config_toml: String,
    pub seed: u64,
    pub dim: u32,
    pub n: u64,
    pub box_side: f64,
    pub phi: f64,
    /// Radius of every particle, in particle-identity order.
    pub radii: Vec<f64>,
    pub units: Option<Units>,
    /// Absent in a header written without one.
    pub schedule: Option<RecordingSchedule>,
    pub position_convention: String,
    pub velocity_precision: String,
    pub log_time_convention: String,
    /// Ids of the tracer particles, sorted.
    pub tracer_ids: Vec<u32>,
    /// Simulated time and step the recording starts at (non-zero for a resumed run).
    pub t_start: f64,
    pub step_start: u64,
}
