//! `softjam-sim`: run the model, or benchmark it.

use anyhow::Result;
use clap::{Parser, Subcommand};
use softjam_cli::recording;
use softjam_cli::simulate::{frame_schedule, run_plan, Outputs, Overrides};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

#[global_allocator]
static ALLOC: softjam_cli::alloc::Counting = softjam_cli::alloc::Counting;

#[derive(Parser)]
#[command(
    name = "softjam-sim",
    version,
    about = "Simulate the aging of dense athermal soft-particle suspensions"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run a simulation and record it.
    #[command(allow_negative_numbers = true)]
    Run {
        #[command(flatten)]
        over: Overrides,
        /// The MCAP recording to write.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Also write the per-step diagnostics as CSV.
        #[arg(long)]
        csv: Option<PathBuf>,
        /// Print the resolved configuration, the schedule and the estimated size, and stop.
        #[arg(long)]
        dry_run: bool,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
        #[command(flatten)]
        view: softjam_cli::viewer::ViewArgs,
    },
    /// Print a recording's header, topics, counts, time span, compression and whether it was finished.
    Inspect {
        file: PathBuf,
        /// Also decode every message (frames, tracers, checkpoints, diagnostics) and fail at
        /// the first that does not.
        #[arg(long)]
        verify: bool,
    },
    /// Rewrite the readable part of an interrupted or damaged recording with a summary.
    Recover { input: PathBuf, output: PathBuf },
    /// Continue a recording from its last checkpoint, in the same file or in a new one.
    Resume {
        input: PathBuf,
        /// Write the continued recording here instead of replacing the input.
        #[arg(long)]
        out: Option<PathBuf>,
        #[arg(long)]
        quiet: bool,
        /// Worker threads (0 = all cores); the bits do not depend on it.
        #[arg(long, default_value_t = 0)]
        threads: usize,
    },
    /// Print particle-steps per second and peak bytes per particle.
    Bench(softjam_cli::bench::BenchArgs),
}

fn main() -> ExitCode {
    softjam_cli::report::exit_if_unsupported_cpu("softjam-sim");
    match real_main() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!(
                "softjam-sim: error: {}",
                softjam_cli::report::error_chain(&e)
            );
            ExitCode::from(2)
        }
    }
}

fn real_main() -> Result<()> {
    let cli = Cli::parse();
    match cli.cmd {
        Cmd::Run {
            over,
            out,
            csv,
            dry_run,
            quiet,
            view,
        } => {
            let plan = over.resolve()?;
            let target = view.target()?;
            if dry_run {
                return dry(&plan);
            }
            let stop = stop_flag()?;
            let o = pool(plan.config.threads)?.install(|| {
                run_plan(
                    &plan,
                    Outputs {
                        mcap: out.as_deref(),
                        csv: csv.as_deref(),
                        view: target.as_ref().map(|t| (t, view.rerun_colour)),
                    },
                    quiet,
                    stop,
                )
            })?;
            summary(&o)
        }
        Cmd::Inspect { file, verify } => recording::inspect(&file, verify),
        Cmd::Recover { input, output } => recording::recover(&input, &output),
        Cmd::Resume {
            input,
            out,
            quiet,
            threads,
        } => {
            let stop = stop_flag()?;
            let o = pool(threads)?
                .install(|| softjam_cli::simulate::resume(&input, out.as_deref(), quiet, stop))?;
            summary(&o)
        }
        Cmd::Bench(args) => softjam_cli::bench::main(&args),
    }
}

/// A pool of `threads` workers (0: one per core). The run loop is called inside it, on one of
/// its workers: a parallel loop started from outside the pool waits for it on a condition
/// variable, which cost 12 µs a loop here against 3 from inside (two threads; a force pass is
/// two loops), a tenth of a step at N = 2^14.
fn pool(threads: usize) -> Result<rayon::ThreadPool> {
    Ok(rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()?)
}

/// Ctrl-C and SIGTERM stop the run at the next step; it then writes a checkpoint and finishes
/// its recording.
fn stop_flag() -> Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    ctrlc::set_handler(move || flag.store(true, Ordering::Relaxed))?;
    Ok(stop)
}

fn dry(plan: &softjam_sim::Plan) -> Result<()> {
    let schedule = frame_schedule(plan);
    println!("{}", plan.config_toml);
    let n = match plan.config.init.kind {
        softjam_sim::InitKind::File => "from the init file".to_string(),
        _ => plan.n.to_string(),
    };
    let (bytes, steps) = recording::estimate_bytes(plan, plan.n, schedule.len());
    println!("# N = {n}; {} frames; about {steps} steps", schedule.len());
    println!(
        "# estimated recording size before compression: {:.3} GB",
        bytes as f64 / 1e9
    );
    Ok(())
}

/// The closing line; a run that stopped short of what was asked (the RKC tolerance could not
/// be met) is an error, after its recording was finished.
fn summary(o: &softjam_cli::simulate::Outcome) -> Result<()> {
    println!(
        "softjam-sim: {} steps to t = {:.6e} ({}); {} force evaluations; wall {:.3} s; {:.3e} particle-steps/s; N = {}, {} threads",
        o.summary.steps,
        o.summary.t,
        o.summary.reason,
        o.evaluations,
        o.wall_s,
        o.particle_steps_per_s(),
        o.n,
        o.threads
    );
    anyhow::ensure!(
        o.summary.reason.is_success(),
        "the run stopped at t = {:.6e}: {}",
        o.summary.t,
        o.summary.reason
    );
    Ok(())
}
