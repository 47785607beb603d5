//! `softjam-sim run`: raw arguments → validated plan → run with outputs attached.

use crate::recording;
use crate::viewer::{Colouring, Mirror, Target};
use anyhow::{Context, Result};
use clap::Args;
use softjam_record::{Recorder, Replay};
use softjam_sim::config::Cap;
use softjam_sim::init::{configuration, initial_system};
use softjam_sim::run::Start;
use softjam_sim::{
    Diagnostics, ErrorNorm, InitKind, IntegratorKind, Observer, ObserverError, Plan, RunConfig,
    Schedule, System,
};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

/// Command-line overrides of the run file; each replaces the key of the same name.
#[derive(Args, Debug, Clone, Default)]
pub struct Overrides {
    /// Run file (TOML with `version = 1`); defaults apply to every key it leaves out.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Dimension, 2 or 3.
    #[arg(long)]
    pub dim: Option<u32>,
    /// Number of particles (even).
    #[arg(long)]
    pub n: Option<u64>,
    /// Packing fraction.
    #[arg(long)]
    pub phi: Option<f64>,
    #[arg(long)]
    pub seed: Option<u64>,
    /// Adaptive step parameter: Δt = a / v_max.
    #[arg(long)]
    pub a: Option<f64>,
    /// Fixed Δt instead of the adaptive rule.
    #[arg(long)]
    pub dt: Option<f64>,
    #[arg(long)]
    pub t_end: Option<f64>,
    /// Stop after this many steps.
    #[arg(long)]
    pub steps: Option<u64>,
    /// Cap on the adaptive Δt, or `none` for the letter's literal rule.
    #[arg(long)]
    pub dt_max: Option<String>,
    /// Verlet-list skin.
    #[arg(long)]
    pub skin: Option<f64>,
    /// Start from a CSV table with columns x, y[, z], radius.
    #[arg(long)]
    pub init: Option<PathBuf>,
    /// Box side for `--init` (otherwise derived from φ and the radii).
    #[arg(long = "box")]
    pub box_side: Option<f64>,
    /// Worker threads (0 = all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// `euler` (Δt = a / v_max, capped, or a fixed `--dt`) or `rkc` (stabilized, error-controlled).
    #[arg(long)]
    pub integrator: Option<String>,
    /// Solvent temperature (k_B = 1; needs a fixed `--dt`).
    #[arg(long)]
    pub temperature: Option<f64>,
    /// `solvent` (the letter's v = F/ζ) or `dpd` (the Galilean-invariant pair drag, `[dpd]`).
    #[arg(long)]
    pub drag: Option<String>,
    /// The DPD drag's background drag ζ₀ (`dpd.zeta0`).
    #[arg(long)]
    pub zeta0: Option<f64>,
    /// The DPD drag's reach beyond contact (`dpd.range`, below the skin).
    #[arg(long)]
    pub dpd_range: Option<f64>,
    /// RKC tolerance on each step's local displacement error, in units of R_s.
    #[arg(long)]
    pub tol: Option<f64>,
    /// RKC error norm over particles: `rms` or `max`.
    #[arg(long)]
    pub error_norm: Option<String>,
}

impl Overrides {
    /// Reads the run file and applies the overrides; validation follows.
    pub fn resolve(&self) -> Result<Plan> {
        let mut c = match &self.config {
            Some(p) => {
                let text = std::fs::read_to_string(p)
                    .with_context(|| format!("cannot read config {}", p.display()))?;
                RunConfig::from_toml(&text).with_context(|| format!("in config {}", p.display()))?
            }
            None => RunConfig::default(),
        };
        macro_rules! set {
            ($($f:ident),*) => { $( if let Some(v) = self.$f.clone() { c.$f = v; } )* };
        }
        set!(dim, n, phi, seed, a, t_end, skin, threads, temperature);
        if let Some(dt) = self.dt {
            c.dt = Some(dt);
        }
        if let Some(s) = self.steps {
            c.steps = Some(s);
        }
        if let Some(m) = &self.dt_max {
            c.dt_max = Cap::parse(m)?;
        }
        if let Some(p) = &self.init {
            c.init.kind = InitKind::File;
            c.init.path = Some(p.clone());
        }
        if let Some(b) = self.box_side {
            c.init.box_side = Some(b);
        }
        if let Some(i) = &self.integrator {
            c.integrator = match i.as_str() {
                "euler" => IntegratorKind::Euler,
                "rkc" => IntegratorKind::Rkc,
                other => anyhow::bail!("invalid `--integrator` = {other}: `euler` or `rkc`"),
            };
        }
        if let Some(d) = &self.drag {
            c.drag = match d.as_str() {
                "solvent" => softjam_sim::DragKind::Solvent,
                "dpd" => softjam_sim::DragKind::Dpd,
                other => anyhow::bail!("invalid `--drag` = {other}: `solvent` or `dpd`"),
            };
        }
        if let Some(z) = self.zeta0 {
            c.dpd.zeta0 = z;
        }
        if let Some(r) = self.dpd_range {
            c.dpd.range = r;
        }
        if let Some(t) = self.tol {
            c.rkc.tol = Some(t);
        }
        if let Some(m) = &self.error_norm {
            c.rkc.norm = match m.as_str() {
                "rms" => ErrorNorm::Rms,
                "max" => ErrorNorm::Max,
                other => anyhow::bail!("invalid `--error-norm` = {other}: `rms` or `max`"),
            };
        }
        Ok(c.validate()?)
    }
}

pub use softjam_run::{frame_schedule, Outcome};

/// Writes the diagnostics as CSV (the stand-in until the MCAP recorder exists).
pub struct CsvDiagnostics<W: Write> {
    out: csv::Writer<W>,
}

impl<W: Write> CsvDiagnostics<W> {
    pub fn new(w: W) -> Result<Self> {
        let mut out = csv::Writer::from_writer(w);
        out.write_record([
            "step", "t", "dt", "V", "v_rms", "v_max", "dV_dt", "z", "rebuilds", "stages",
            "rejected", "error", "rho",
        ])?;
        Ok(Self { out })
    }

    pub fn finish(mut self) -> Result<()> {
        self.out.flush()?;
        Ok(())
    }
}

impl<const D: usize, W: Write> Observer<D> for CsvDiagnostics<W> {
    fn diagnostics(&mut self, d: &Diagnostics) -> Result<(), ObserverError> {
        self.out.write_record(&[
            d.step.to_string(),
            format!("{:e}", d.t),
            format!("{:e}", d.dt),
            format!("{:e}", d.energy),
            format!("{:e}", d.v_rms),
            format!("{:e}", d.v_max),
            format!("{:e}", d.dv_dt),
            format!("{:e}", d.z),
            d.rebuilds.to_string(),
            d.stages.to_string(),
            d.rejected.to_string(),
            format!("{:e}", d.error),
            format!("{:e}", d.rho),
        ])?;
        Ok(())
    }
}

/// Where a run writes.
#[derive(Clone, Copy, Debug, Default)]
pub struct Outputs<'a> {
    /// The MCAP recording.
    pub mcap: Option<&'a Path>,
    /// Per-step diagnostics as CSV as well.
    pub csv: Option<&'a Path>,
    /// The live Rerun mirror and the field that colours its particles.
    pub view: Option<(&'a Target, Colouring)>,
}

/// Builds the initial state (every input error surfaces here, before any output exists), then
/// runs and records.
pub fn run_plan(
    plan: &Plan,
    out: Outputs<'_>,
    quiet: bool,
    stop: Arc<AtomicBool>,
) -> Result<Outcome> {
    match plan.dim {
        2 => run_dim::<2>(plan, out, quiet, stop),
        3 => run_dim::<3>(plan, out, quiet, stop),
        d => anyhow::bail!("dimension {d} is not 2 or 3"),
    }
}

fn run_dim<const D: usize>(
    plan: &Plan,
    out: Outputs<'_>,
    quiet: bool,
    stop: Arc<AtomicBool>,
) -> Result<Outcome> {
    let conf = configuration::<D>(plan)?;
    let mut sys = initial_system(plan, &conf)?;
    let schedule = frame_schedule(plan);
    let recorder = match out.mcap {
        Some(p) => {
            let header = recording::run_header(plan, conf.box_side, &conf.radii, &schedule);
            Some(Recorder::<D>::create(
                p,
                &header,
                &recording::record_options(&plan.config)?,
            )?)
        }
        None => None,
    };
    let mirror = match out.view {
        Some((target, by)) => Some(Mirror::<D>::start(
            target,
            conf.box_side,
            &conf.radii,
            by,
            quiet,
        )?),
        None => None,
    };
    drive(
        plan,
        &mut sys,
        &schedule,
        recorder,
        mirror,
        out.csv,
        quiet,
        stop,
        Start::default(),
    )
}

/// Runs `sys` from `start` with the recorder, CSV and progress bar attached, and closes them.
#[allow(clippy::too_many_arguments)]
fn drive<const D: usize>(
    plan: &Plan,
    sys: &mut System<D>,
    schedule: &Schedule,
    recorder: Option<Recorder<D>>,
    mut mirror: Option<Mirror<D>>,
    csv_path: Option<&Path>,
    quiet: bool,
    stop: Arc<AtomicBool>,
    start: Start,
) -> Result<Outcome> {
    let mut progress = crate::progress::Progress::new(plan.config.t_end, quiet);
    let mut csv = match csv_path {
        Some(p) => {
            let f = std::fs::File::create(p)
                .with_context(|| format!("cannot create {}", p.display()))?;
            Some(CsvDiagnostics::new(std::io::BufWriter::new(f))?)
        }
        None => None,
    };
    let outcome = {
        let mut extra: Vec<&mut dyn Observer<D>> = Vec::new();
        if let Some(c) = csv.as_mut() {
            extra.push(c);
        }
        if let Some(m) = mirror.as_mut() {
            extra.push(m);
        }
        extra.push(&mut progress);
        softjam_run::drive(plan, sys, schedule, recorder, &mut extra, &stop, start)
    };
    progress.finish();
    // Close the outputs even when the run failed, then report the first error.
    let csv_done = csv.map(|c| c.finish());
    let mirror_done = mirror.map(|m| m.finish());
    let outcome = outcome?;
    if let Some(c) = csv_done {
        c.context("cannot finish the diagnostics file")?;
    }
    if let Some(m) = mirror_done {
        m.context("the Rerun mirror could not be finished")?;
    }
    Ok(outcome)
}

/// `softjam-sim resume`: continues a recording from its last checkpoint, bit for bit as if it
/// had never stopped. Writes `out`, or rewrites `input` when `out` is absent.
pub fn resume(
    input: &Path,
    out: Option<&Path>,
    quiet: bool,
    stop: Arc<AtomicBool>,
) -> Result<Outcome> {
    let r = Replay::open(input)?;
    match r.dim() {
        2 => resume_dim::<2>(r, input, out, quiet, stop),
        3 => resume_dim::<3>(r, input, out, quiet, stop),
        d => anyhow::bail!("{} records d = {d}", input.display()),
    }
}

/// Where `resume` starts: the recording's last checkpoint, or its header's configuration.
enum ResumeFrom<const D: usize> {
    Checkpoint(softjam_core::Checkpoint<D>),
    Header(softjam_sim::init::Configuration<D>),
}

fn resume_dim<const D: usize>(
    r: Replay,
    input: &Path,
    out: Option<&Path>,
    quiet: bool,
    stop: Arc<AtomicBool>,
) -> Result<Outcome> {
    let plan = recording::plan_of(&r)?;
    // Without a checkpoint (killed before its first one) the run starts again from its
    // header's configuration, which gives the same bits since runs are deterministic; the
    // initial radii and box must still be the header's (an init file changed since is an
    // error, not a different run under the old name).
    let from = match r.last_checkpoint::<D>()? {
        Some(cp) => {
            anyhow::ensure!(
                cp.step <= u32::MAX as u64,
                "resume supports runs of fewer than 2^32 steps"
            );
            ResumeFrom::Checkpoint(cp)
        }
        None => {
            let conf = configuration::<D>(&plan)?;
            let h = r.header();
            let same = conf.radii.len() == h.radii.len()
                && conf
                    .radii
                    .iter()
                    .zip(&h.radii)
                    .all(|(a, b)| a.to_bits() == b.to_bits())
                && conf.box_side.to_bits() == h.box_side.to_bits();
            anyhow::ensure!(
                same,
                "{} holds no checkpoint, and its header's configuration no longer gives the \
                 recorded initial state (was the init file changed?): cannot restart it",
                input.display()
            );
            ResumeFrom::Header(conf)
        }
    };
    let target = out.unwrap_or(input);
    let partial = recording::partial_path(target);
    let schedule = frame_schedule(&plan);
    let rec = Recorder::<D>::create(
        &partial,
        r.header(),
        &recording::record_options(&plan.config)?,
    )?;
    let (mut sys, start) = match from {
        ResumeFrom::Checkpoint(cp) => {
            // Keep what the uninterrupted run had written before the checkpoint's step, and
            // the checkpoint itself when it was a scheduled one.
            let every = plan.config.record.checkpoint_every_steps;
            let s = cp.step as u32;
            let scheduled = every > 0 && cp.step % every == 0;
            let (copied, _) = recording::copy_messages(&r, &rec, |m| match m.topic.as_str() {
                softjam_record::topics::CHECKPOINTS => {
                    m.sequence < s || (m.sequence == s && scheduled)
                }
                _ => m.sequence < s,
            })?;
            if !quiet {
                eprintln!(
                    "resuming at step {} (t = {:.6e}) after {copied} copied messages",
                    cp.step, cp.t
                );
            }
            (System::restore(&cp)?, Start::from_checkpoint(&cp))
        }
        ResumeFrom::Header(conf) => {
            if !quiet {
                eprintln!(
                    "{} holds no checkpoint: running again from its header's configuration (the same bits)",
                    input.display()
                );
            }
            (initial_system(&plan, &conf)?, Start::default())
        }
    };
    drop(r);
    let o = drive(
        &plan,
        &mut sys,
        &schedule,
        Some(rec),
        None,
        None,
        quiet,
        stop,
        start,
    )?;
    std::fs::rename(&partial, target)
        .with_context(|| format!("cannot move {} to {}", partial.display(), target.display()))?;
    Ok(o)
}
