//! Topic names, one per stream.

pub const HEADER: &str = "/header";
pub const DIAGNOSTICS: &str = "/diagnostics";
pub const FRAMES: &str = "/frames";
pub const TRACERS: &str = "/tracers";
pub const CHECKPOINTS: &str = "/checkpoints";
/// Optional: frames as `foxglove.PointCloud`, which Foxglove and `rerun` show as points.
pub const PARTICLES: &str = "/particles";
/// Name of the metadata record that repeats the header as key-value strings.
pub const HEADER_METADATA: &str = "softjam.header";
