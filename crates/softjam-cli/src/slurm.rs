//! `softjam-pipeline slurm`: a pipeline's runs as one Slurm job array (task k runs run k of the
//! plan), and its analyses and figures as a job that starts when every task has succeeded.
//! Both jobs call this same `softjam-pipeline` on a frozen copy of the pipeline file, so the
//! results equal those of `softjam-pipeline run` on one machine, byte for byte.

use crate::pipeline::{load, out_dir};
use anyhow::{bail, Context, Result};
use std::path::{Path, PathBuf};
use std::process::Command;

#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    pub file: PathBuf,
    /// Output folder (default results/<pipeline name>); must be on a file system every node sees.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Submit the two jobs with sbatch (otherwise only write the scripts).
    #[arg(long)]
    pub submit: bool,
    /// With --submit: wait until the analyses job has ended, and fail if it failed.
    #[arg(long)]
    pub wait: bool,
    /// Cores per array task (each run's threads).
    #[arg(long, default_value_t = 2)]
    pub cpus_per_task: usize,
    /// Slurm partition (default: the cluster's default).
    #[arg(long)]
    pub partition: Option<String>,
    /// Time limit per job, in any format sbatch takes (e.g. 2:00:00).
    #[arg(long)]
    pub time: Option<String>,
}

fn absolute(p: &Path) -> Result<PathBuf> {
    Ok(if p.is_absolute() {
        p.to_path_buf()
    } else {
        std::env::current_dir()?.join(p)
    })
}

fn quote(p: &Path) -> String {
    format!("'{}'", p.display().to_string().replace('\'', r"'\''"))
}

fn header(name: &str, log: &Path, a: &Args) -> String {
    let mut s = format!(
        "#!/bin/bash\n#SBATCH --job-name={name}\n#SBATCH --output={}\n",
        log.display()
    );
    if let Some(p) = &a.partition {
        s += &format!("#SBATCH --partition={p}\n");
    }
    if let Some(t) = &a.time {
        s += &format!("#SBATCH --time={t}\n");
    }
    s
}

pub fn main(a: &Args) -> Result<()> {
    anyhow::ensure!(a.cpus_per_task >= 1, "--cpus-per-task must be at least 1");
    anyhow::ensure!(!a.wait || a.submit, "--wait needs --submit");
    let plan = load(&a.file, &[])?;
    let out = absolute(&out_dir(&plan, a.out.as_deref()))?;
    let dir = out.join("slurm");
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    // The jobs read this copy, so editing the pipeline after submitting changes nothing.
    let frozen = dir.join("pipeline.toml");
    std::fs::copy(&a.file, &frozen)
        .with_context(|| format!("cannot copy {} to {}", a.file.display(), frozen.display()))?;
    let exe = std::env::current_exe()?;
    let runs = dir.join("runs.sh");
    let mut s = header(
        &format!("softjam-{}-runs", plan.name),
        &dir.join("run-%a.log"),
        a,
    );
    s += &format!(
        "#SBATCH --array=0-{}\n#SBATCH --cpus-per-task={}\nset -euo pipefail\nexec {} run {} --out {} --only-run \"$SLURM_ARRAY_TASK_ID\" --threads {}\n",
        plan.runs.len().saturating_sub(1),
        a.cpus_per_task,
        quote(&exe),
        quote(&frozen),
        quote(&out),
        a.cpus_per_task
    );
    std::fs::write(&runs, s)?;
    let analyses = dir.join("analyses.sh");
    let mut s = header(
        &format!("softjam-{}-analyses", plan.name),
        &dir.join("analyses.log"),
        a,
    );
    s += &format!(
        "#SBATCH --cpus-per-task={}\nset -euo pipefail\nexec {} run {} --out {}\n",
        a.cpus_per_task,
        quote(&exe),
        quote(&frozen),
        quote(&out)
    );
    std::fs::write(&analyses, s)?;
    println!(
        "wrote {} ({} array tasks) and {}",
        runs.display(),
        plan.runs.len(),
        analyses.display()
    );
    if !a.submit {
        println!(
            "submit with: id=$(sbatch --parsable {}) && sbatch --dependency=afterok:${{id%%;*}} {}",
            runs.display(),
            analyses.display()
        );
        return Ok(());
    }
    let id = sbatch(&[], &runs)?;
    println!("submitted the runs as job array {id}");
    let dep = format!("--dependency=afterok:{id}");
    let mut extra = vec![dep.as_str(), "--kill-on-invalid-dep=yes"];
    if a.wait {
        extra.push("--wait");
    }
    let id2 = sbatch(&extra, &analyses)?;
    println!("submitted the analyses and figures as job {id2}, after {id}");
    Ok(())
}

/// Submits `script`; the job id (sbatch --parsable prints `id[;cluster]`).
fn sbatch(extra: &[&str], script: &Path) -> Result<String> {
    let o = Command::new("sbatch")
        .arg("--parsable")
        .args(extra)
        .arg(script)
        .output()
        .context("cannot run sbatch (is Slurm installed and on PATH?)")?;
    let text = String::from_utf8_lossy(&o.stdout);
    if !o.status.success() {
        bail!(
            "sbatch {} failed ({}): {}{}",
            script.display(),
            o.status,
            text,
            String::from_utf8_lossy(&o.stderr)
        );
    }
    // With --wait the id line comes first, and the exit status tells how the job ended.
    let id = text
        .lines()
        .next()
        .and_then(|l| l.split(';').next())
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .ok_or_else(|| anyhow::anyhow!("sbatch printed no job id: {text}"))?;
    Ok(id.to_string())
}
