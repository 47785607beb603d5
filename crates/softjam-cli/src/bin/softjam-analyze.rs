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
    /// Show a recording in the Rerun viewer: frames, diagnostics, the fields and displacement
    /// arrows computed on the fly (needs the `rerun` feature). Needs /frames and /diagnostics.
    View(ViewCmd),
}

#[derive(clap::Args)]
struct ViewCmd {
    /// The MCAP recording.
    input: std::path::PathBuf,
    #[command(flatten)]
    view: softjam_cli::viewer::ViewArgs,
    /// Only the particles and diagnostics: no field maps, no displacement arrows.
    #[arg(long)]
    no_fields: bool,
    /// Show the readable prefix of a truncated recording.
    #[arg(long)]
    allow_truncated: bool,
}

fn main() -> ExitCode {
    softjam_cli::report::exit_if_unsupported_cpu("softjam-analyze");
    // Inside the pool, as softjam-sim does: a parallel loop started from outside it waits on
    // a condition variable, which costs more than some of the per-frame loops here.
    let r = rayon::ThreadPoolBuilder::new()
        .build()
        .map_err(anyhow::Error::from)
        .and_then(|pool| pool.install(run));
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!(
                "softjam-analyze: error: {}",
                softjam_cli::report::error_chain(&e)
            );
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
        Cmd::View(v) => view(&v),
    }
}

#[cfg(feature = "rerun")]
fn view(v: &ViewCmd) -> Result<()> {
    let target = v.view.target()?.ok_or_else(|| {
        anyhow::anyhow!(
            "say where to show it: --rerun-spawn, --rerun-connect [URL] or --rerun-save FILE.rrd"
        )
    })?;
    softjam_cli::viewer::recording::view(
        &v.input,
        &target,
        softjam_cli::viewer::recording::Options {
            colour: v.view.rerun_colour,
            fields: !v.no_fields,
            arrows: !v.no_fields,
            allow_truncated: v.allow_truncated,
        },
    )
}

#[cfg(not(feature = "rerun"))]
fn view(v: &ViewCmd) -> Result<()> {
    let _ = (v.no_fields, v.allow_truncated, &v.input);
    v.view.target()?;
    anyhow::bail!("this softjam was built without the `rerun` feature; rebuild with `cargo build --release -p softjam-cli --features rerun`")
}
