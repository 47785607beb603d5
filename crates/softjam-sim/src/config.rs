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
    /// `contact` (default, w = 1 in contact) or `groot-warren` (w = (1 − r/D)², needs ζ₀ > 0).
    pub weight: crate::dpd::Weight,
    /// Relative residual |F − A v| / |F| at which CG stops.
    pub tolerance: f64,
    pub max_iterations: u32,
}

impl Default for DpdConfig {
    fn default() -> Self {
        Self {
            zeta: 1.0,
            zeta0: 0.0,
            weight: crate::dpd::Weight::Contact,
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

impl RunConfig {
    fn drag_params(&self) -> Result<Option<crate::dpd::Params>, ConfigError> {
        if self.drag == DragKind::Solvent {
            if !self.dpd.is_default() {
                return Err(invalid(
                    "dpd",
                    "(set)",
                    "`[dpd]` applies to drag = \"dpd\" only: set drag = \"dpd\" or remove the table",
                ));
            }
            return Ok(None);
        }
        let d = &self.dpd;
        if !(d.zeta > 0.0 && d.zeta.is_finite()) {
            return Err(invalid("dpd.zeta", d.zeta, "must be positive and finite"));
        }
        if !(d.zeta0 >= 0.0 && d.zeta0.is_finite()) {
            return Err(invalid("dpd.zeta0", d.zeta0, "must be ≥ 0 and finite"));
        }
        if d.weight == crate::dpd::Weight::GrootWarren && d.zeta0 == 0.0 {
            return Err(invalid(
                "dpd.zeta0",
                d.zeta0,
                "weight = \"groot-warren\" needs zeta0 > 0: its drag vanishes faster than the force as a contact opens, so without a background drag the velocity diverges",
            ));
        }
        if !(d.tolerance > 0.0 && d.tolerance < 1.0) {
            return Err(invalid("dpd.tolerance", d.tolerance, "must be in (0, 1)"));
        }
        if d.max_iterations == 0 {
            return Err(invalid("dpd.max_iterations", 0, "must be at least 1"));
        }
        if self.temperature > 0.0 {
            return Err(invalid(
                "temperature",
                self.temperature,
                "thermal noise is implemented for the solvent drag only (with drag = \"dpd\" it would have to be correlated between particles)",
            ));
        }
        if self.integrator == IntegratorKind::Rkc && d.weight == crate::dpd::Weight::GrootWarren {
            return Err(invalid(
                "dpd.weight",
                "groot-warren",
                "the stabilized integrator needs weight = \"contact\" with drag = \"dpd\": its stage count uses the bound ρ ≤ 2/(ζ D_min²), which a weight vanishing at contact does not have",
            ));
        }
        Ok(Some(crate::dpd::Params {
            zeta: d.zeta,
            zeta0: d.zeta0,
            weight: d.weight,
            tolerance: d.tolerance,
            max_iterations: d.max_iterations,
        }))
    }

    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        toml::from_str(text).map_err(|e| ConfigError::Toml(e.to_string()))
    }

    /// The configuration as TOML; an error for what TOML cannot hold (an init path that is
    /// not UTF-8).
    pub fn to_toml(&self) -> Result<String, ConfigError> {
        toml::to_string(self).map_err(|e| ConfigError::Unwritable(e.to_string()))
    }

    /// Checks every field and resolves the plan.
    pub fn validate(self) -> Result<Plan, ConfigError> {
        if self.version != CONFIG_VERSION {
            return Err(invalid(
                "version",
                self.version,
                format!("this softjam reads version {CONFIG_VERSION}"),
            ));
        }
        let dim = match self.dim {
            2 | 3 => self.dim as usize,
            d => return Err(invalid("dim", d, "must be 2 or 3")),
        };
        let file_init = self.init.kind == InitKind::File;
        if !file_init && (self.n < 2 || self.n % 2 != 0 || self.n > u32::MAX as u64) {
            return Err(invalid(
                "n",
                self.n,
                "must be even and in [2, 4294967294]: N/2 small and N/2 large particles",
            ));
        }
        let phi_given = !(file_init && self.init.box_side.is_some());
        if phi_given && !(self.phi > 0.0 && self.phi <= 2.0) {
            return Err(invalid("phi", self.phi, "must be in (0, 2]"));
        }
        let time_step = match self.dt {
            Some(dt) if !(dt > 0.0 && dt.is_finite()) => {
                return Err(invalid(
                    "dt",
                    dt,
                    "a fixed step must be positive and finite",
                ))
            }
            Some(dt) => TimeStep::Fixed(dt),
            None => {
                if !(self.a > 0.0 && self.a.is_finite()) {
                    return Err(invalid(
                        "a",
                        self.a,
                        "must be positive and finite (Δt = a / v_max)",
                    ));
                }
                let cap = match self.dt_max {
                    Cap::Value(c) if c > 0.0 && c.is_finite() => Some(c),
                    Cap::Value(c) => {
                        return Err(invalid(
                            "dt_max",
                            c,
                            "must be positive and finite, or `none`",
                        ))
                    }
                    Cap::Word(CapWord::None) => None,
                };
                TimeStep::Adaptive { a: self.a, cap }
            }
        };
        let k = &self.rkc;
        let tol = k.tol_for(self.dim);
        if !(tol > 0.0 && tol <= 1.0) {
            return Err(invalid("rkc.tol", tol, "must be in (0, 1] (units of R_s)"));
        }
        if !(2..=100_000).contains(&k.max_stages) {
            return Err(invalid(
                "rkc.max_stages",
                k.max_stages,
                "must be in [2, 100000]",
            ));
        }
        if !(k.h0 > 0.0 && k.h0.is_finite()) {
            return Err(invalid("rkc.h0", k.h0, "must be positive and finite"));
        }
        if !(self.temperature >= 0.0 && self.temperature.is_finite()) {
            return Err(invalid(
                "temperature",
                self.temperature,
                "must be ≥ 0 and finite",
            ));
        }
        if self.temperature > 0.0 {
            if self.integrator == IntegratorKind::Rkc {
                return Err(invalid(
                    "temperature",
                    self.temperature,
                    "the stabilized integrator has no stochastic variant: use integrator = \"euler\" with a fixed `dt` for T > 0",
                ));
            }
            if self.dt.is_none() {
                return Err(invalid(
                    "temperature",
                    self.temperature,
                    "T > 0 needs a fixed `dt`: with noise v_max is set by the noise, so the adaptive rule Δt = a / v_max is meaningless",
                ));
            }
        }
        let rkc = match self.integrator {
            IntegratorKind::Euler => None,
            IntegratorKind::Rkc => {
                if let Some(dt) = self.dt {
                    return Err(invalid(
                        "dt",
                        dt,
                        "integrator = \"rkc\" chooses its own steps: leave `dt` out, or use euler",
                    ));
                }
                Some(Rkc {
                    tol,
                    norm: k.norm,
                    max_stages: k.max_stages,
                    h0: k.h0,
                })
            }
        };
        if !(self.t_end > 0.0 && self.t_end.is_finite()) {
            return Err(invalid("t_end", self.t_end, "must be positive and finite"));
        }
        if self.steps == Some(0) {
            return Err(invalid("steps", 0, "must be at least 1 (or left out)"));
        }
        if !(self.skin > 0.0 && self.skin.is_finite()) {
            return Err(invalid("skin", self.skin, "must be positive and finite"));
        }
        let i = &self.init;
        if i.kind == InitKind::ThermalSwell {
            if !(i.phi0 > 0.0 && i.phi0 <= self.phi) {
                return Err(invalid(
                    "init.phi0",
                    i.phi0,
                    format!("must be in (0, phi = {}]", self.phi),
                ));
            }
            if !(i.temperature >= 0.0 && i.temperature.is_finite()) {
                return Err(invalid(
                    "init.temperature",
                    i.temperature,
                    "must be ≥ 0 and finite",
                ));
            }
            if !(i.t_equil >= 0.0 && i.t_equil.is_finite()) {
                return Err(invalid("init.t_equil", i.t_equil, "must be ≥ 0 and finite"));
            }
            if !(i.dt_equil > 0.0 && i.dt_equil <= DEFAULT_DT_MAX) {
                return Err(invalid(
                    "init.dt_equil",
                    i.dt_equil,
                    format!("must be in (0, {DEFAULT_DT_MAX}]"),
                ));
            }
        }
        if file_init && i.path.is_none() {
            return Err(invalid(
                "init.path",
                "(missing)",
                "kind = \"file\" needs a path to a CSV table",
            ));
        }
        if let Some(b) = i.box_side {
            if !(b > 0.0 && b.is_finite()) {
                return Err(invalid("init.box", b, "must be positive and finite"));
            }
        }
        let f = &self.frames;
        if f.per_decade > 0 && !(f.t_min > 0.0 && f.t_min.is_finite()) {
            return Err(invalid(
                "frames.t_min",
                f.t_min,
                "must be positive and finite",
            ));
        }
        if let Some(t) = f
            .times
            .iter()
            .find(|t| !(t.is_finite() && **t >= 0.0 && **t <= self.t_end))
        {
            return Err(invalid(
                "frames.times",
                t,
                format!("each time must be in [0, t_end = {}]", self.t_end),
            ));
        }
        for w in &f.windows {
            if !(w.start >= 0.0
                && w.end >= w.start
                && w.end <= self.t_end
                && w.every > 0.0
                && w.every.is_finite())
            {
                return Err(invalid(
                    "frames.windows",
                    format!(
                        "{{ start = {}, end = {}, every = {} }}",
                        w.start, w.end, w.every
                    ),
                    format!(
                        "need 0 ≤ start ≤ end ≤ t_end = {} and every > 0",
                        self.t_end
                    ),
                ));
            }
            if (w.end - w.start) / w.every > 1e7 {
                return Err(invalid(
                    "frames.windows",
                    w.every,
                    "at most 10^7 frames per window",
                ));
            }
        }
        let r = &self.record;
        if r.chunk_size < 1024 || r.chunk_size > 1 << 31 {
            return Err(invalid(
                "record.chunk_size",
                r.chunk_size,
                "in [1024, 2^31] bytes",
            ));
        }
        if !(r.flush_seconds > 0.0 && r.flush_seconds.is_finite()) {
            return Err(invalid(
                "record.flush_seconds",
                r.flush_seconds,
                "must be positive and finite",
            ));
        }
        if !(r.checkpoint_every_seconds >= 0.0 && r.checkpoint_every_seconds.is_finite()) {
            return Err(invalid(
                "record.checkpoint_every_seconds",
                r.checkpoint_every_seconds,
                "must be ≥ 0 and finite (0: no checkpoints by wall time)",
            ));
        }
        if r.diagnostics_every == 0 {
            return Err(invalid("record.diagnostics_every", 0, "must be at least 1"));
        }
        let tr = &r.tracers;
        if tr.count > 0 {
            if !file_init && tr.count > self.n {
                return Err(invalid(
                    "record.tracers.count",
                    tr.count,
                    format!("at most n = {}", self.n),
                ));
            }
            if tr.every == 0 {
                return Err(invalid("record.tracers.every", 0, "must be at least 1"));
            }
            if !(tr.radius > 0.0 && tr.radius.is_finite()) {
                return Err(invalid(
                    "record.tracers.radius",
                    tr.radius,
                    "must be positive and finite",
                ));
            }
            if let Some(w) = tr.windows.iter().find(|w| !(w[0] >= 0.0 && w[1] >= w[0])) {
                return Err(invalid(
                    "record.tracers.windows",
                    format!("[{}, {}]", w[0], w[1]),
                    "each window needs 0 ≤ start ≤ end",
                ));
            }
        }
        let n = self.n as usize;
        let config_toml = self.to_toml()?;
        let drag = self.drag_params()?;
        Ok(Plan {
            dim,
            n,
            time_step,
            rkc,
            drag,
            config_toml,
            config: self,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A configuration TOML cannot hold (an init path that is not UTF-8) is an error, not a
    /// comment that would stand in for the configuration in the header and the cache key.
    #[cfg(unix)]
    #[test]
    fn an_unwritable_configuration_is_an_error() {
        use std::os::unix::ffi::OsStrExt;
        let mut c = RunConfig::default();
        c.init.kind = InitKind::File;
        c.init.path = Some(std::ffi::OsStr::from_bytes(b"init-\xff.csv").into());
        let e = c.to_toml().expect_err("not UTF-8");
        assert!(matches!(e, ConfigError::Unwritable(_)), "{e}");
        assert!(c.validate().is_err());
    }

    #[test]
    fn record_formats_are_typed_and_written_as_before() {
        let c = RunConfig::from_toml("version = 1\n[record]\ncompression = \"lz4\"\nvelocities = \"f32\"\n")
            .expect("parses");
        assert_eq!(c.record.compression, ChunkCompression::Lz4);
        assert_eq!(c.record.velocities, VelocityPrecision::F32);
        // The same text as when these were strings, so headers and run keys are unchanged.
        let text = c.to_toml().expect("writable");
        assert!(text.contains("compression = \"lz4\""), "{text}");
        assert!(text.contains("velocities = \"f32\""), "{text}");
        let e = RunConfig::from_toml("version = 1\n[record]\ncompression = \"gzip\"\n")
            .expect_err("unknown compression")
            .to_string();
        assert!(e.contains("compression") && e.contains("`zstd`, `lz4`"), "{e}");
    }

    #[test]
    fn defaults_validate_and_round_trip() {
        let c = RunConfig::default();
        let back =
            RunConfig::from_toml(&c.to_toml().expect("writable")).expect("own output parses");
        assert_eq!(back, c);
        assert!(c.validate().is_ok());
    }

    #[test]
    fn sections_take_defaults_for_missing_keys() {
        let c = RunConfig::from_toml(
            "version = 1\n[init]\nkind = \"thermal-swell\"\n[frames]\nper_decade = 2\n",
        )
        .expect("parses");
        assert_eq!(c.init.phi0, 0.5);
        assert_eq!(c.frames.t_min, 1.0);
        assert!(RunConfig::from_toml("[init]\nknd = 1").is_err());
    }

    #[test]
    fn unknown_keys_and_bad_values_are_named() {
        let e = RunConfig::from_toml("version = 1\nnn = 4").expect_err("unknown key");
        assert!(e.to_string().contains("nn"), "{e}");
        let bad = |f: fn(&mut RunConfig), field: &str| {
            let mut c = RunConfig::default();
            f(&mut c);
            let e = c.validate().expect_err(field);
            assert!(e.to_string().contains(&format!("`{field}`")), "{e}");
        };
        bad(|c| c.n = 3, "n");
        bad(|c| c.n = 0, "n");
        bad(|c| c.phi = 0.0, "phi");
        bad(|c| c.phi = -1.0, "phi");
        bad(|c| c.dim = 4, "dim");
        bad(|c| c.a = 0.0, "a");
        bad(|c| c.t_end = 0.0, "t_end");
        bad(|c| c.version = 2, "version");
        bad(|c| c.dt_max = Cap::Value(-1.0), "dt_max");
        bad(|c| c.rkc.tol = Some(0.0), "rkc.tol");
        bad(|c| c.temperature = -1.0, "temperature");
        bad(|c| c.temperature = 1e-4, "temperature");
        bad(
            |c| {
                c.temperature = 1e-4;
                c.dt = Some(0.05);
                c.integrator = IntegratorKind::Rkc;
            },
            "temperature",
        );
        bad(|c| c.rkc.max_stages = 1, "rkc.max_stages");
        bad(
            |c| {
                c.integrator = IntegratorKind::Rkc;
                c.dt = Some(0.1);
            },
            "dt",
        );
        let c = RunConfig::from_toml("integrator = \"rkc\"\n[rkc]\ntol = 1e-4\nnorm = \"max\"")
            .expect("rkc parses");
        let p = c.validate().expect("valid");
        assert_eq!(p.rkc.map(|r| (r.tol, r.norm)), Some((1e-4, ErrorNorm::Max)));
        assert!(RunConfig::from_toml("integrator = \"rk4\"").is_err());
        assert!(RunConfig::from_toml("[rkc]\ntoll = 1").is_err());
        assert_eq!(Cap::parse("none"), Ok(Cap::Word(CapWord::None)));
        let c = RunConfig::from_toml("dt_max = \"none\"").expect("none parses");
        assert_eq!(
            c.validate().map(|p| p.time_step),
            Ok(TimeStep::Adaptive { a: 0.02, cap: None })
        );
    }
}
