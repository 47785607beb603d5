//! The recording side of `softjam-sim`: run headers, `inspect`, `recover`, `resume`, and the
//! size estimate of `--dry-run`.

use anyhow::{bail, Context, Result};
use softjam_core::RunHeader;
use softjam_record::{topics, RecordOptions, Recorder, Replay, ReplayError};
use softjam_sim::{Plan, RunConfig, Schedule};
use std::path::{Path, PathBuf};

pub use softjam_run::VERSION;
pub const GIT_COMMIT: &str = env!("SOFTJAM_GIT_COMMIT");

/// The header of a recording of this plan, naming this build's commit.
pub fn run_header(plan: &Plan, box_side: f64, radii: &[f64], frames: &Schedule) -> RunHeader {
    softjam_run::run_header(plan, box_side, radii, frames, GIT_COMMIT)
}

pub fn record_options(c: &RunConfig) -> Result<RecordOptions> {
    Ok(softjam_run::record_options(c))
}

pub fn plan_of(r: &Replay) -> Result<Plan> {
    let c = RunConfig::from_toml(&r.header().config_toml)
        .with_context(|| format!("the configuration in {}", r.path().display()))?;
    Ok(c.validate()?)
}

/// The integrator and its parameters, as `inspect` prints them.
pub fn integrator_line(c: &RunConfig) -> String {
    match (c.integrator, c.dt) {
        (softjam_sim::IntegratorKind::Rkc, _) => format!(
            "rkc (tol = {}, norm = {}, max_stages = {})",
            c.rkc.tol_for(c.dim),
            c.rkc.norm,
            c.rkc.max_stages
        ),
        (_, Some(dt)) => format!("euler, fixed dt = {dt}"),
        (_, None) => format!(
            "euler, dt = a / v_max with a = {}, dt_max = {}",
            c.a,
            match c.dt_max {
                softjam_sim::config::Cap::Value(v) => v.to_string(),
                softjam_sim::config::Cap::Word(_) => "none".to_string(),
            }
        ),
    }
}

/// `softjam-sim inspect`.
pub fn inspect(path: &Path, verify: bool) -> Result<()> {
    let r = Replay::open(path)?;
    let h = r.header();
    let st = r.stats()?;
    println!("file        {}", path.display());
    println!(
        "softjam     {} (commit {}), format v{}",
        h.softjam_version, h.git_commit, h.format_version
    );
    println!(
        "system      d = {}, N = {}, L = {:.6}, phi = {:.6}, seed = {}",
        h.dim, h.n, h.box_side, h.phi, h.seed
    );
    println!(
        "positions   {}; velocities {}",
        h.position_convention, h.velocity_precision
    );
    if let Ok(c) = RunConfig::from_toml(&h.config_toml) {
        println!("integrator  {}", integrator_line(&c));
    }
    if let Some(s) = &h.schedule {
        println!(
            "schedule    {} frame times, diagnostics every {} steps, checkpoints every {} steps",
            s.frame_times.len(),
            s.diagnostics_every,
            s.checkpoint_every_steps
        );
    }
    println!("time span   t = {:.6e} .. {:.6e}", st.t_first, st.t_last);
    println!("{:<14} {:>10} {:>16}", "topic", "messages", "bytes");
    for (t, s) in &st.topics {
        println!("{:<14} {:>10} {:>16}", t, s.messages, s.bytes);
    }
    println!(
        "size        {} bytes on disk, {} bytes of messages, compression ratio {:.2}",
        st.file_bytes,
        st.message_bytes,
        st.message_bytes as f64 / st.file_bytes.max(1) as f64
    );
    match (&st.truncated, st.finished) {
        (None, true) => println!("finished    yes (summary, chunk index and statistics present)"),
        (None, false) => println!("finished    no: no summary section (recover it with `softjam-sim recover`)"),
        (Some(why), _) => println!("finished    no: {why}\n            (`softjam-sim recover` rewrites the readable part with a summary; `resume` continues from its last checkpoint)"),
    }
    if verify {
        let counts = r
            .verify()
            .with_context(|| format!("verifying {}", path.display()))?;
        let total: u64 = counts.values().sum();
        println!("verified    all {total} messages decode");
    }
    Ok(())
}

/// Copies the readable messages of `input` that `keep` accepts into `rec` (not the header,
/// which the recorder writes itself). Returns (copied, truncation reason).
pub fn copy_messages<const D: usize>(
    r: &Replay,
    rec: &Recorder<D>,
    keep: impl Fn(&softjam_record::Sample) -> bool,
) -> Result<(u64, Option<String>)> {
    let mut n = 0;
    for s in r.samples()? {
        match s {
            Ok(s) if s.topic == topics::HEADER => {}
            Ok(s) => {
                if keep(&s) {
                    rec.raw(&s.topic, s.log_time, s.sequence, s.data)?;
                    n += 1;
                }
            }
            Err(e @ ReplayError::Truncated { .. }) => return Ok((n, Some(e.to_string()))),
            Err(e) => return Err(e.into()),
        }
    }
    Ok((n, None))
}

/// `softjam-sim recover in out`: the readable part of a damaged recording, finished properly.
pub fn recover(input: &Path, output: &Path) -> Result<()> {
    if input == output {
        bail!("recover writes a new file: give an output path other than the input");
    }
    let r = Replay::open(input)?;
    let plan = plan_of(&r)?;
    let opts = record_options(&plan.config)?;
    let (n, why) = match r.dim() {
        2 => {
            let rec = Recorder::<2>::create(output, r.header(), &opts)?;
            let out = copy_messages(&r, &rec, |_| true)?;
            rec.finish()?;
            out
        }
        3 => {
            let rec = Recorder::<3>::create(output, r.header(), &opts)?;
            let out = copy_messages(&r, &rec, |_| true)?;
            rec.finish()?;
            out
        }
        d => bail!("{} records d = {d}", input.display()),
    };
    println!(
        "recovered {n} messages from {} into {}",
        input.display(),
        output.display()
    );
    match why {
        Some(w) => println!("the input ends early: {w}"),
        None => println!("the input was readable to its end"),
    }
    Ok(())
}

/// Where `resume` writes: a sibling temporary file, renamed over the target when done.
pub fn partial_path(target: &Path) -> PathBuf {
    let mut s = target.as_os_str().to_owned();
    s.push(".partial");
    PathBuf::from(s)
}

/// Estimated bytes of a recording of this plan before compression, and the steps it assumes.
pub fn estimate_bytes(plan: &Plan, n: usize, frames: usize) -> (u64, u64) {
    let c = &plan.config;
    let d = plan.dim as u64;
    let n = n as u64;
    let vel = c.record.velocities.bytes();
    // positions f64, images as zig-zag varints (1 byte while |image| < 64), velocities.
    let frame = n * d * (8 + 1 + vel) + 64;
    let steps = match plan.time_step {
        softjam_sim::TimeStep::Fixed(dt) => (c.t_end / dt).ceil() as u64,
        // At least t_end / Δt_max steps; early steps are shorter (a / v_max), so add a tenth.
        softjam_sim::TimeStep::Adaptive { cap: Some(m), .. } => (c.t_end / m * 1.1).ceil() as u64,
        softjam_sim::TimeStep::Adaptive { cap: None, .. } => (c.t_end * 10.0).ceil() as u64,
    };
    let steps = c.steps.map_or(steps, |s| s.min(steps));
    let diag = steps / c.record.diagnostics_every.max(1) * 90;
    let checkpoints = if c.record.checkpoint_every_steps > 0 {
        steps / c.record.checkpoint_every_steps
    } else {
        0
    };
    let checkpoint = n * (4 + 8 + 8 * d + 2 * d + 8 * d) + 64;
    (
        frames as u64 * frame + diag + checkpoints * checkpoint + n * 8,
        steps,
    )
}
