//! Run configuration: TOML (versioned, unknown keys rejected) plus command-line overrides,
//! resolved into a [`Plan`] that can no longer be invalid.

use serde::{Deserialize, Serialize};
use std::path::PathBuf;

pub const CONFIG_VERSION: u32 = 1;

/// Default cap on Δt. Gershgorin's bound on the Hessian gives λ_max ≤ Σ_j 2(k_ij + |U′|/r)
/// ≈ 4z/D_min² per particle; with the smallest contact D = 2 and up to z = 12 contacts that is
/// λ_max ≤ 12, so explicit Euler (stable for Δt < 2/λ_max) is stable below 0.167. 0.1 keeps a
/// margin of 1.7 and matches the capped numpy reference in MODEL.md.
pub const DEFAULT_DT_MAX: f64 = 0.1;

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ConfigError {
    #[error("invalid `{field}` = {value}: {allowed}")]
    Invalid {
        field: &'static str,
        value: String,
        allowed: String,
    },
    #[error("config is not valid TOML or has an unknown key: {0}")]
    Toml(String),
    #[error("init file {path}: {reason}")]
    InitFile { path: String, reason: String },
    #[error(
        "the configuration cannot be written as TOML (the recording's header keeps a copy): {0}"
    )]
    Unwritable(String),
}

fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

fn invalid(
    field: &'static str,
    value: impl std::fmt::Display,
    allowed: impl Into<String>,
) -> ConfigError {
    ConfigError::Invalid {
        field,
        value: value.to_string(),
        allowed: allowed.into(),
    }
}

/// A number or the word "none", for `dt_max`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Cap {
    Value(f64),
    Word(CapWord),
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CapWord {
    None,
}

impl Cap {
    pub fn parse(s: &str) -> Result<Self, ConfigError> {
        if s.eq_ignore_ascii_case("none") {
            Ok(Cap::Word(CapWord::None))
        } else {
            s.parse()
                .map(Cap::Value)
                .map_err(|_| invalid("dt_max", s, "a positive number or `none`"))
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum InitKind {
    Uniform,
    ThermalSwell,
    File,
}

/// `[init]`: how the t = 0 configuration is made.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InitConfig {
    pub kind: InitKind,
    /// thermal-swell: packing fraction of the equilibration.
    pub phi0: f64,
    /// thermal-swell: temperature of the equilibration (k_B = 1).
    pub temperature: f64,
    /// thermal-swell: equilibration time.
    pub t_equil: f64,
    /// thermal-swell: fixed Euler–Maruyama step of the equilibration.
    pub dt_equil: f64,
    /// file: a CSV table with columns x, y[, z], radius.
    pub path: Option<PathBuf>,
    /// file: the box side; derived from φ and the radii when absent.
    #[serde(rename = "box")]
    pub box_side: Option<f64>,
}

impl Default for InitConfig {
    fn default() -> Self {
        Self {
            kind: InitKind::Uniform,
            phi0: 0.5,
            temperature: 0.01,
            t_equil: 10.0,
            dt_equil: 0.01,
            path: None,
            box_side: None,
        }
    }
}

/// `[frames]`: when particle frames are taken.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FramesConfig {
    pub per_decade: u32,
    pub t_min: f64,
    pub times: Vec<f64>,
    /// Dense windows, e.g. for the aging MSD: `[{ start = 100, end = 200, every = 1 }]`.
    pub windows: Vec<Window>,
}

impl Default for FramesConfig {
    fn default() -> Self {
        Self {
            per_decade: 4,
            t_min: 1.0,
            times: Vec::new(),
            windows: Vec::new(),
        }
    }
}

/// A window of dense frames: every `every` in simulated time from `start` to `end`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Window {
    pub start: f64,
    pub end: f64,
    pub every: f64,
}

/// Which integrator moves the particles.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum IntegratorKind {
    /// Explicit Euler: Δt = min(a / v_max, dt_max), or a fixed `dt`.
    Euler,
    /// Second-order Runge–Kutta–Chebyshev with an embedded error estimate (`[rkc]`).
    Rkc,
}

/// How velocities follow from forces.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DragKind {
    /// The letter's solvent drag, v_i = F_i/ζ (ζ = 1).
    #[default]
    Solvent,
    /// The Galilean-invariant drag of dissipative particle dynamics (`[dpd]`, [`crate::dpd`]).
    Dpd,
}

impl DragKind {
    fn is_solvent(&self) -> bool {
        *self == DragKind::Solvent
    }
}

/// `[dpd]`: the pair drag Σ_j ζ w(r_ij) r̂r̂ᵀ(v_i − v_j) + ζ₀ v_i = F_i and its solver.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DpdConfig {
    /// ζ of a pair, in units of the solvent drag (so that a particle with a few contacts has
    /// a drag of the order of the letter's).
    pub zeta: f64,
    /// Background drag ζ₀ ≥ 0. 0 (default) is the invariant form the letter checked; ζ₀ > 0
    /// breaks the invariance by that amount and makes the system definite, so the solver can
    /// start from the last velocities and use a block preconditioner.
    pub zeta0: f64,
    /// `contact` (default, w = 1 within the cut-off) or `groot-warren` (w = (1 − r/r_c)²,
    /// needs ζ₀ > 0).
    pub weight: crate::dpd::Weight,
    /// The cut-off beyond contact, r_c = R_i + R_j + range (default 0: the drag acts between
    /// particles in contact, as the conservative force does). Must be below `skin`. With
    /// range > 0 the pairs just out of contact damp the near-floppy motions of the contact
    /// network, which at ζ₀ = 0 otherwise carry huge velocities and stall CG. Left out of
    /// the written TOML when 0, so the run keys of runs from before the option are kept.
    #[serde(skip_serializing_if = "is_zero")]
    pub range: f64,
    /// Relative residual |F − A v| / |F| at which CG stops.
    pub tolerance: f64,
    pub max_iterations: u32,
}

impl DpdConfig {
    /// These settings as the solver's parameters (unchecked: [`RunConfig::validate`] checks
    /// them).
    pub fn params(&self) -> crate::dpd::Params {
        crate::dpd::Params {
            zeta: self.zeta,
            zeta0: self.zeta0,
            weight: self.weight,
            range: self.range,
            tolerance: self.tolerance,
            max_iterations: self.max_iterations,
        }
    }
}

impl Default for DpdConfig {
    fn default() -> Self {
        Self {
            zeta: 1.0,
            zeta0: 0.0,
            weight: crate::dpd::Weight::Contact,
            range: 0.0,
            tolerance: 1e-6,
            max_iterations: 10_000,
        }
    }
}

impl DpdConfig {
    fn is_default(&self) -> bool {
        *self == DpdConfig::default()
    }
}

/// How the RKC error estimate of a step is reduced over particles.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ErrorNorm {
    /// The root mean square over particles of |error_i|.
    Rms,
    /// The largest |error_i|.
    Max,
}

impl std::fmt::Display for ErrorNorm {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            ErrorNorm::Rms => "rms",
            ErrorNorm::Max => "max",
        })
    }
}

/// Default RKC tolerance on the local displacement error per step, in units of R_s, per
/// dimension: the loosest that kept every ensemble number of `pipelines/integrators.toml`
/// (d = 2) and `integrators-3d.toml` (d = 3) within two standard errors of Euler at a = 0.005
/// (in d = 3, 10⁻³ lowered α in both ensembles run, by 4.3 standard errors with the stage
/// count from the Gershgorin bound and by 1.1 with the power-iteration estimate; 3·10⁻⁴ and
/// 10⁻⁴ did not).
pub fn default_rkc_tol(dim: u32) -> f64 {
    if dim == 3 {
        3e-4
    } else {
        1e-3
    }
}

/// `[rkc]`: the stabilized integrator's parameters (used when `integrator = "rkc"`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RkcConfig {
    /// Tolerance on the local error of a step's displacements, in units of R_s (default
    /// [`default_rkc_tol`]: 10⁻³ in d = 2, 10⁻⁴ in d = 3).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tol: Option<f64>,
    /// How the per-particle errors are reduced: `rms` or `max`.
    pub norm: ErrorNorm,
    /// Most stages a step may take; a step that would need more is shortened to fit.
    pub max_stages: u32,
    /// The first step tried (later ones come from the controller).
    pub h0: f64,
}

impl RkcConfig {
    /// The tolerance in force for a run in `dim` dimensions.
    pub fn tol_for(&self, dim: u32) -> f64 {
        self.tol.unwrap_or_else(|| default_rkc_tol(dim))
    }
}

impl Default for RkcConfig {
    fn default() -> Self {
        Self {
            tol: None,
            norm: ErrorNorm::Rms,
            max_stages: 500,
            h0: 1e-3,
        }
    }
}

/// `[record.tracers]`: the tracer stream for intermittency (D² and dV_i/dt of a few particles
/// at every sampled step).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TracerConfig {
    /// How many tracer particles (0: no tracer stream).
    pub count: u64,
    /// Seed of the choice of tracers (independent of the run's seed).
    pub seed: u64,
    /// A sample every this many steps inside the windows.
    pub every: u64,
    /// Windows of simulated time `[[start, end], ...]`; empty means the whole run.
    pub windows: Vec<[f64; 2]>,
    /// Neighbours within this distance of a tracer are recorded with it (3 for D²).
    pub radius: f64,
}

impl Default for TracerConfig {
    fn default() -> Self {
        Self {
            count: 0,
            seed: 0,
            every: 10,
            windows: Vec::new(),
            radius: 3.0,
        }
    }
}

impl TracerConfig {
    /// True when a tracer sample is due at (step, t).
    pub fn due(&self, step: u64, t: f64) -> bool {
        self.count > 0
            && step % self.every.max(1) == 0
            && (self.windows.is_empty() || self.windows.iter().any(|w| t >= w[0] && t <= w[1]))
    }
}

/// `record.compression`: how chunks are compressed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ChunkCompression {
    #[default]
    Zstd,
    Lz4,
    None,
}

/// `record.velocities`: the precision of the velocities in frames.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum VelocityPrecision {
    #[default]
    F64,
    F32,
}

impl VelocityPrecision {
    /// As written in recording headers (`velocity_precision`).
    pub fn name(self) -> &'static str {
        match self {
            Self::F64 => "f64",
            Self::F32 => "f32",
        }
    }

    /// Bytes per stored component.
    pub fn bytes(self) -> u64 {
        match self {
            Self::F64 => 8,
            Self::F32 => 4,
        }
    }
}

/// `[record]`: how the recording is written.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecordConfig {
    /// Chunk compression: `zstd`, `lz4` or `none`.
    pub compression: ChunkCompression,
    /// Uncompressed bytes per chunk.
    pub chunk_size: u64,
    /// A chunk is closed (and so safe on disk) at least this often, in seconds of wall time.
    pub flush_seconds: f64,
    /// Diagnostics every this many steps (and on the last one).
    pub diagnostics_every: u64,
    /// Velocities in frames as `f64` or `f32`.
    pub velocities: VelocityPrecision,
    /// A checkpoint every this many steps (0: only when interrupted).
    pub checkpoint_every_steps: u64,
    /// A checkpoint at least this often in seconds of wall time (0: none by time), so that a
    /// large run killed early can still be resumed. Checkpoints never change the trajectory.
    pub checkpoint_every_seconds: f64,
    /// Per-particle energies V_i in every frame.
    pub energies: bool,
    /// Frames also as `foxglove.PointCloud` on `/particles` (for Foxglove and `rerun`).
    pub point_cloud: bool,
    pub tracers: TracerConfig,
}

impl Default for RecordConfig {
    fn default() -> Self {
        Self {
            compression: ChunkCompression::Zstd,
            chunk_size: 4 << 20,
            flush_seconds: 2.0,
            diagnostics_every: 1,
            velocities: VelocityPrecision::F64,
            checkpoint_every_steps: 10_000,
            checkpoint_every_seconds: 300.0,
            energies: false,
            point_cloud: false,
            tracers: TracerConfig::default(),
        }
    }
}

/// The run file as written by a user; every key has a default.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunConfig {
    pub version: u32,
    pub dim: u32,
    pub n: u64,
    pub phi: f64,
    pub seed: u64,
    /// Adaptive step Δt = a / v_max.
    pub a: f64,
    /// A fixed Δt instead of the adaptive rule (for comparisons with other codes).
    pub dt: Option<f64>,
    /// Temperature of the solvent (k_B = 1): Euler–Maruyama noise √(2TΔt)·ξ on every step; needs
    /// a fixed `dt` and the Euler integrator.
    pub temperature: f64,
    /// `solvent` (default) or `dpd`. Left out of the written TOML when default, so the run
    /// keys of solvent runs are those they had before the option existed.
    #[serde(skip_serializing_if = "DragKind::is_solvent")]
    pub drag: DragKind,
    #[serde(skip_serializing_if = "DpdConfig::is_default")]
    pub dpd: DpdConfig,
    /// `euler` (default) or `rkc`.
    pub integrator: IntegratorKind,
    pub rkc: RkcConfig,
    pub dt_max: Cap,
    pub t_end: f64,
    /// Stop after this many steps even before t_end.
    pub steps: Option<u64>,
    pub skin: f64,
    /// Worker threads; 0 = all cores. How to run, not what: results are the same bits for
    /// any count, so it is read but not written back (a recording's header, and with it the
    /// recording's bytes, does not depend on the machine's cores).
    #[serde(skip_serializing)]
    pub threads: usize,
    pub init: InitConfig,
    pub frames: FramesConfig,
    pub record: RecordConfig,
}

impl Default for RunConfig {
    fn default() -> Self {
        Self {
            version: CONFIG_VERSION,
            dim: 2,
            n: 4096,
            phi: 0.9,
            seed: 1,
            a: 0.02,
            dt: None,
            temperature: 0.0,
            drag: DragKind::Solvent,
            dpd: DpdConfig::default(),
            integrator: IntegratorKind::Euler,
            rkc: RkcConfig::default(),
            dt_max: Cap::Value(DEFAULT_DT_MAX),
            t_end: 100.0,
            steps: None,
            skin: 0.3,
            threads: 0,
            init: InitConfig::default(),
            frames: FramesConfig::default(),
            record: RecordConfig::default(),
        }
    }
}

/// How Δt is chosen.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TimeStep {
    /// Δt = min(a / v_max, cap).
    Adaptive {
        a: f64,
        cap: Option<f64>,
    },
    Fixed(f64),
}

/// The stabilized integrator's validated parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rkc {
    pub tol: f64,
    pub norm: ErrorNorm,
    pub max_stages: u32,
    pub h0: f64,
}

/// A validated run: every field is within its allowed range.
#[derive(Clone, Debug, PartialEq)]
pub struct Plan {
    pub config: RunConfig,
    pub dim: usize,
    pub n: usize,
    /// Euler's step rule (unused when `rkc` is set).
    pub time_step: TimeStep,
    /// The stabilized integrator, when `integrator = "rkc"`.
    pub rkc: Option<Rkc>,
    /// The configuration as TOML, for the recording's header.
    pub config_toml: String,
    /// The DPD drag's parameters, when `drag = "dpd"`.
    pub drag: Option<crate::dpd::Params>,
}

mod validate;

#[cfg(test)]
mod tests;
