//! `softjam-sim`: run the model, or benchmark it.

use anyhow::Result;
use std::process::ExitCode;
use clap::{Parser, Subcommand};
use softjam_cli::simulate::{run_plan, Overrides};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

#[global_allocator]
static ALLOC: softjam_cli::alloc::Counting = softjam_cli::alloc::Counting;

#[derive(Parser)]
#[command(name = "softjam-sim", version, about = "Simulate the aging of dense athermal soft-particle suspensions")]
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
        /// Output file (per-step diagnostics as CSV).
        #[arg(long)]
        out: Option<PathBuf>,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
    },
    /// Print particle-steps per second and peak bytes per particle.
    Bench(softjam_cli::bench::BenchArgs),
}

fn main() -> ExitCode {
    match real_main() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("softjam-sim: error: {e:#}");
            ExitCode::from(2)
        }
    }
}

fn real_main() -> Result<()> {
    let cli = Cli::parse();
    match cli.cmd {
        Cmd::Run { over, out, quiet } => {
            let plan = over.resolve()?;
            if plan.config.threads > 0 {
                rayon::ThreadPoolBuilder::new().num_threads(plan.config.threads).build_global()?;
            }
            let stop = Arc::new(AtomicBool::new(false));
            let flag = stop.clone();
            ctrlc::set_handler(move || flag.store(true, Ordering::Relaxed))?;
            let o = run_plan(&plan, out.as_deref(), quiet, stop)?;
            println!(
                "softjam-sim: {} steps to t = {:.6e} ({}); wall {:.3} s; {:.3e} particle-steps/s; N = {}, {} threads",
                o.summary.steps,
                o.summary.t,
                o.summary.reason,
                o.wall_s,
                o.particle_steps_per_s(),
                o.n,
                rayon::current_num_threads()
            );
            Ok(())
        }
        Cmd::Bench(args) => softjam_cli::bench::main(&args),
    }
}
