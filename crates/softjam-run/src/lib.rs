//! A run recorded to an MCAP file: the recording's header from a plan, the recorder's options
//! from `[record]`, the frame schedule, and the run loop with the recorder and any other
//! outputs attached. `softjam-sim` adds its progress bar, CSV and Rerun mirror as further
//! outputs; the Python package (`softjam.run`) adds a Ctrl-C check.

use softjam_core::header::{RecordingSchedule, TracerWindow, Units};
use softjam_core::RunHeader;
use softjam_record::{Compression, RecordError, RecordOptions, Recorder};
use softjam_sim::init::{configuration, initial_system};
use softjam_sim::run::Start;
use softjam_sim::{
    ChunkCompression, ConfigError, Observer, Plan, RunSummary, Schedule, SimError, System,
    VelocityPrecision,
};
use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

pub const VERSION: &str = env!("CARGO_PKG_VERSION");

#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Sim(#[from] SimError),
    #[error("{0}")]
    Record(#[from] RecordError),
    #[error("the recording could not be finished: {0}")]
    Finish(RecordError),
    #[error("dimension {0} is not 2 or 3")]
    Dimension(usize),
}

/// Frame times: log-spaced per `[frames]` plus the listed times, within (0, t_end].
pub fn frame_schedule(plan: &Plan) -> Schedule {
    let f = &plan.config.frames;
    let mut times = Schedule::log_spaced(f.t_min, plan.config.t_end, f.per_decade);
    times.extend(&f.times);
    for w in &f.windows {
        // Multiples of `every` from the start, computed from the index so they do not drift.
        let k = ((w.end - w.start) / w.every + 1e-9).floor() as u64;
        times.extend((0..=k).map(|i| w.start + i as f64 * w.every));
    }
    Schedule::new(times)
}

/// The header of a recording of this plan; `git_commit` names the build that writes it.
pub fn run_header(
    plan: &Plan,
    box_side: f64,
    radii: &[f64],
    frames: &Schedule,
    git_commit: &str,
) -> RunHeader {
    let c = &plan.config;
    RunHeader {
        format_version: softjam_schema::FORMAT_VERSION,
        softjam_version: VERSION.into(),
        git_commit: git_commit.into(),
        config_toml: plan.config_toml.clone(),
        seed: c.seed,
        dim: plan.dim as u32,
        n: radii.len() as u64,
        box_side,
        phi: softjam_core::geometry::packing_fraction(plan.dim, radii, box_side),
        radii: radii.to_vec(),
        units: Some(Units {
            length: "small-particle radius R_s = 1".into(),
            time: "drag / modulus, zeta = G = 1".into(),
            energy: "pair energy (1 - r/D)^2, V per particle".into(),
        }),
        schedule: Some(RecordingSchedule {
            frame_times: frames.times().to_vec(),
            diagnostics_every: c.record.diagnostics_every,
            tracers_every: if c.record.tracers.count > 0 {
                c.record.tracers.every
            } else {
                0
            },
            tracer_windows: c
                .record
                .tracers
                .windows
                .iter()
                .map(|w| TracerWindow {
                    t_start: w[0],
                    t_end: w[1],
                    every: c.record.tracers.every as f64,
                })
                .collect(),
            checkpoint_every_steps: c.record.checkpoint_every_steps,
        }),
        position_convention: "wrapped_with_images".into(),
        velocity_precision: c.record.velocities.name().into(),
        log_time_convention: "log_time = round(t * 1e9) ns: simulated time shows as seconds".into(),
        tracer_ids: softjam_sim::system::choose_tracers(
            radii.len(),
            c.record.tracers.count as usize,
            c.record.tracers.seed,
        ),
        t_start: 0.0,
        step_start: 0,
    }
}

/// The recorder's options from `[record]`.
pub fn record_options(c: &softjam_sim::RunConfig) -> RecordOptions {
    RecordOptions {
        compression: match c.record.compression {
            ChunkCompression::Zstd => Compression::Zstd,
            ChunkCompression::Lz4 => Compression::Lz4,
            ChunkCompression::None => Compression::None,
        },
        chunk_size: c.record.chunk_size,
        flush_every: Duration::from_secs_f64(c.record.flush_seconds),
        f32_velocities: c.record.velocities == VelocityPrecision::F32,
        energies: c.record.energies,
        point_cloud: c.record.point_cloud,
        frames_in_flight: 2,
    }
}

/// What a run did in this process.
#[derive(Clone, Copy, Debug)]
pub struct Outcome {
    pub summary: RunSummary,
    pub n: usize,
    pub wall_s: f64,
    /// Steps taken in this process (a resumed run counts from its checkpoint).
    pub steps_run: u64,
    /// Force evaluations in this process (one per Euler step; s per s-stage RKC step, and
    /// those of rejected attempts).
    pub evaluations: u64,
    /// Worker threads the run had.
    pub threads: usize,
}

impl Outcome {
    pub fn particle_steps_per_s(&self) -> f64 {
        self.n as f64 * self.steps_run as f64 / self.wall_s
    }
}

/// A plan's initial state (every input error surfaces here, before any output exists), its
/// frame schedule and, given a path, the recorder writing there.
pub struct Prepared<const D: usize> {
    pub system: System<D>,
    pub schedule: Schedule,
    pub recorder: Option<Recorder<D>>,
    pub box_side: f64,
    pub radii: Vec<f64>,
}

pub fn prepare<const D: usize>(
    plan: &Plan,
    mcap: Option<&Path>,
    git_commit: &str,
) -> Result<Prepared<D>, RunError> {
    let conf = configuration::<D>(plan)?;
    let system = initial_system(plan, &conf)?;
    let schedule = frame_schedule(plan);
    let recorder = match mcap {
        Some(p) => {
            let header = run_header(plan, conf.box_side, &conf.radii, &schedule, git_commit);
            Some(Recorder::<D>::create(
                p,
                &header,
                &record_options(&plan.config),
            )?)
        }
        None => None,
    };
    Ok(Prepared {
        system,
        schedule,
        recorder,
        box_side: conf.box_side,
        radii: conf.radii,
    })
}

/// Runs `sys` from `start` with the recorder and the `extra` outputs attached; the recorder
/// is finished (its file readable to the end) whether the run succeeded or not, and the first
/// error is the one reported. A set `stop` ends the run cleanly at the next step.
pub fn drive<const D: usize>(
    plan: &Plan,
    sys: &mut System<D>,
    schedule: &Schedule,
    mut recorder: Option<Recorder<D>>,
    extra: &mut [&mut dyn Observer<D>],
    stop: &AtomicBool,
    start: Start,
) -> Result<Outcome, RunError> {
    let t0 = Instant::now();
    let evaluations0 = sys.evaluations();
    let summary = {
        let mut obs: Vec<&mut dyn Observer<D>> = Vec::new();
        if let Some(r) = recorder.as_mut() {
            obs.push(r);
        }
        for e in extra.iter_mut() {
            obs.push(&mut **e);
        }
        softjam_sim::run(plan, sys, schedule, &mut obs, stop, start)
    };
    let wall_s = t0.elapsed().as_secs_f64();
    let finished = recorder.map(|r| r.finish());
    let summary = summary?;
    if let Some(r) = finished {
        r.map_err(RunError::Finish)?;
    }
    Ok(Outcome {
        summary,
        n: sys.len(),
        wall_s,
        steps_run: summary.steps - start.step,
        evaluations: sys.evaluations() - evaluations0,
        threads: rayon::current_num_threads(),
    })
}
