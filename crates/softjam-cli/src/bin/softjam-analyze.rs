//! `softjam-analyze`: from a recording to Polars frames written as Parquet (or CSV).

use anyhow::Result;
use clap::{Parser, Subcommand};
use softjam_cli::analyze;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "softjam-analyze",
    version,
    about = "Analyse a softjam recording into long tables (Parquet or CSV)"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Diagnostics over time (t, V, v_rms, v_max, −dV/dt, Δt) and power-law fits of v_rms and −dV/dt. Needs /diagnostics.
    Decay(analyze::DecayArgs),
    /// Log-speed distributions per frame, and shifted to their mode. Needs /frames.
    Speeds(analyze::SpeedsArgs),
    /// Per-particle maps per frame: speed, D², V_i, dV_i/dt and the thresholded χ fields. Needs /frames.
    Fields(analyze::FieldsArgs),
    /// C(r) of each χ field, the speed correlation, l*(t) and its growth exponent γ. Needs /frames.
    Correlate(analyze::CorrelateArgs),
    /// The aging MSD for waiting times t_w, its local exponent ν and the collapse variable. Needs /frames.
    Msd(analyze::MsdArgs),
    /// D² and dV_i/dt of the tracer particles over time, and the joint histogram at one time. Needs /tracers and /frames.
    Intermittency(analyze::IntermittencyArgs),
    /// The displacement field between two frames, optionally in a sub-box. Needs /frames.
    Displacements(analyze::DisplacementArgs),
    /// Every analysis the recording supports, with default parameters.
    All(analyze::Common),
    /// Timings of the kernels on a synthetic configuration.
    Bench(softjam_cli::analyze_bench::Args),
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("softjam-analyze: error: {e:#}");
            ExitCode::from(2)
        }
    }
}

fn run() -> Result<()> {
    match Cli::parse().cmd {
        Cmd::Decay(a) => analyze::decay(&a),
        Cmd::Speeds(a) => analyze::speeds(&a),
        Cmd::Fields(a) => analyze::fields(&a),
        Cmd::Correlate(a) => analyze::correlate(&a),
        Cmd::Msd(a) => analyze::msd(&a),
        Cmd::Intermittency(a) => analyze::intermittency(&a),
        Cmd::Displacements(a) => analyze::displacements(&a),
        Cmd::All(c) => analyze::all(&c),
        Cmd::Bench(a) => softjam_cli::analyze_bench::main(&a),
    }
}
