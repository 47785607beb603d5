//! `softjam-pipeline run`: reads the file, checks each analysis's arguments as
//! `softjam-analyze` would parse them, and hands the plan to `softjam_pipeline::execute`.

use anyhow::{bail, Context, Result};
use softjam_pipeline::execute::Executor;
pub use softjam_pipeline::execute::{out_dir, RunOptions};
use softjam_pipeline::{Pipeline, Plan};
use std::path::{Path, PathBuf};

fn sibling(name: &str) -> Result<PathBuf> {
    let exe = std::env::current_exe()?;
    let p = exe.with_file_name(name);
    anyhow::ensure!(p.exists(), "{} not found next to {}", name, exe.display());
    Ok(p)
}

/// Reads and resolves a pipeline file, with `--set key.path=value` overrides.
pub fn load(file: &Path, sets: &[String]) -> Result<Plan> {
    let text =
        std::fs::read_to_string(file).with_context(|| format!("cannot read {}", file.display()))?;
    Ok(Pipeline::from_toml_with(&text, sets)
        .with_context(|| format!("in {}", file.display()))?
        .plan()?)
}

/// Parses an analysis's `args` as `softjam-analyze <kind>` would, so that a typo fails before
/// any simulation starts rather than after all of them.
fn check_analysis_args(kind: &str, args: &[String]) -> Result<()> {
    use crate::analyze::*;
    use clap::{Args, Parser};
    #[derive(Parser)]
    struct One<T: Args> {
        #[command(flatten)]
        inner: T,
    }
    fn parse<T: Args>(kind: &str, args: &[String]) -> Result<()> {
        let argv = [kind, "recording.mcap"]
            .into_iter()
            .map(String::from)
            .chain(args.iter().cloned());
        One::<T>::try_parse_from(argv)
            .map(|_| ())
            .map_err(|e| anyhow::anyhow!("analysis `{kind}` args {args:?}: {e}"))
    }
    match kind {
        "decay" => parse::<DecayArgs>(kind, args),
        "speeds" => parse::<SpeedsArgs>(kind, args),
        "fields" => parse::<FieldsArgs>(kind, args),
        "correlate" => parse::<CorrelateArgs>(kind, args),
        "msd" => parse::<MsdArgs>(kind, args),
        "intermittency" => parse::<IntermittencyArgs>(kind, args),
        "displacements" => parse::<DisplacementArgs>(kind, args),
        "all" => parse::<Common>(kind, args),
        other => bail!("unknown analysis kind `{other}`"),
    }
}

pub fn run(file: &Path, out: Option<&Path>, sets: &[String], opt: RunOptions) -> Result<()> {
    let plan = load(file, sets)?;
    for a in &plan.analyses {
        check_analysis_args(&a.spec.kind, &a.spec.args)?;
    }
    let out = out_dir(&plan, out);
    let ex = Executor {
        sim: sibling("softjam-sim")?,
        analyze: sibling("softjam-analyze")?,
        say: &|line| println!("{line}"),
        warn: &|line| eprintln!("{line}"),
    };
    ex.run(&plan, &out, opt)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    /// The pipeline's list of analysis kinds and the argument parsers here are kept in step:
    /// a kind the planner accepts but this file cannot check would fail only after the runs.
    #[test]
    fn every_pipeline_analysis_kind_has_an_argument_parser() {
        let unknown = |k: &str| {
            super::check_analysis_args(k, &[])
                .is_err_and(|e| e.to_string().contains("unknown analysis kind"))
        };
        for k in softjam_pipeline::plan::ANALYSES {
            assert!(!unknown(k), "{k}");
        }
        assert!(unknown("nope"));
    }
}
