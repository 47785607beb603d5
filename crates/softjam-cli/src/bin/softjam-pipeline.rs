//! `softjam-pipeline`: run a pipeline file, redoing only what changed.

use anyhow::Result;
use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "softjam-pipeline",
    version,
    about = "Runs → analyses → figures, cached by content keys"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Execute what is missing of a pipeline.
    Run {
        file: PathBuf,
        /// Output folder (default results/<pipeline name>).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Print the plan (each artefact, its key, cached or to do) and stop.
        #[arg(long)]
        dry_run: bool,
        /// Execute only the run with this index in the plan and nothing else (what each task of
        /// a Slurm job array does).
        #[arg(long)]
        only_run: Option<usize>,
        /// Threads per run (default: the cores shared among the concurrent runs).
        #[arg(long)]
        threads: Option<usize>,
        /// Override a key of the file, e.g. `--set run.n=65536` for a quick look at a smaller
        /// system (TOML value; repeatable). Overridden runs get keys of their own.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        sets: Vec<String>,
    },
    /// Write a Slurm job array (one task per run) and a dependent job for the analyses and
    /// figures; `--submit` submits both.
    Slurm(softjam_cli::slurm::Args),
}

/// `softjam-pipeline run … | head` ends quietly when head closes the pipe, as other Unix
/// tools do, instead of panicking in println! (Rust ignores SIGPIPE). Only here: the other
/// binaries may hold a Rerun socket, whose closing must not kill a run.
fn default_sigpipe() {
    #[cfg(unix)]
    // SAFETY: the first call in main, before any other thread exists; SIG_DFL is valid.
    #[allow(unsafe_code)]
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

fn main() -> ExitCode {
    default_sigpipe();
    softjam_cli::report::exit_if_unsupported_cpu("softjam-pipeline");
    let r: Result<()> = match Cli::parse().cmd {
        Cmd::Run {
            file,
            out,
            dry_run,
            only_run,
            threads,
            sets,
        } => softjam_cli::pipeline::run(
            &file,
            out.as_deref(),
            &sets,
            softjam_cli::pipeline::RunOptions {
                dry_run,
                only_run,
                threads,
            },
        ),
        Cmd::Slurm(a) => softjam_cli::slurm::main(&a),
    };
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!(
                "softjam-pipeline: error: {}",
                softjam_cli::report::error_chain(&e)
            );
            ExitCode::from(2)
        }
    }
}
