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
    },
}

fn main() -> ExitCode {
    let r: Result<()> = match Cli::parse().cmd {
        Cmd::Run { file, out, dry_run } => {
            softjam_cli::pipeline::run(&file, out.as_deref(), dry_run)
        }
    };
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("softjam-pipeline: error: {e:#}");
            ExitCode::from(2)
        }
    }
}
