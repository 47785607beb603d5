//! `softjam-pipeline slurm` against a real one-node Slurm (scripts/slurm-local starts one): a
//! small sweep submitted as a job array plus a dependent analyses job gives the same tables and
//! figures, byte for byte, as `softjam-pipeline run` on this machine.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

const SWEEP: &str =
    "version = 1\nname = \"s\"\n[run]\nn = 512\nt_end = 10.0\n[run.frames]\nper_decade = 3\n\
[sweep]\nphi = [0.85, 0.9, 0.95]\n[[analysis]]\nkind = \"decay\"\nargs = [\"--fit-min\", \"1\"]\n\
[[analysis]]\nkind = \"msd\"\n[[figure]]\nname = \"decay\"\nkind = \"decay\"\n";

fn slurm_ready() -> bool {
    Command::new("sinfo")
        .args(["-h", "-o", "%t"])
        .output()
        .is_ok_and(|o| {
            o.status.success() && {
                let s = String::from_utf8_lossy(&o.stdout);
                s.contains("idle") || s.contains("mix") || s.contains("alloc")
            }
        })
}

/// The tables and figures under `root` with their bytes.
fn files(root: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    common::files(root)
        .into_iter()
        .map(|p| {
            let bytes = std::fs::read(root.join(&p)).expect("read");
            (p, bytes)
        })
        .collect()
}

#[test]
fn a_slurm_job_array_gives_the_tables_of_a_local_run() {
    if !slurm_ready() {
        softjam_tests::skip(
            "no Slurm cluster answers `sinfo` here (scripts/test starts one with scripts/slurm-local when it is root with apt-get)",
        );
        return;
    }
    let d = std::env::temp_dir().join(format!("softjam-slurm-{}", std::process::id()));
    std::fs::create_dir_all(&d).expect("dir");
    let file = d.join("p.toml");
    std::fs::write(&file, SWEEP).expect("write");
    let exe = env!("CARGO_BIN_EXE_softjam-pipeline");
    let via = d.join("slurm-out");
    // `timeout`: a job that never leaves the queue fails the test instead of hanging CI.
    let o = Command::new("timeout")
        .arg("600")
        .arg(exe)
        .args(["slurm", "--submit", "--wait", "--cpus-per-task", "1"])
        .arg(&file)
        .arg("--out")
        .arg(&via)
        .output()
        .expect("slurm");
    let log = |p: &str| std::fs::read_to_string(via.join("slurm").join(p)).unwrap_or_default();
    assert!(
        o.status.success(),
        "{}{}\nanalyses.log:\n{}\nrun-0.log:\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr),
        log("analyses.log"),
        log("run-0.log")
    );
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains("3 array tasks") && out.contains("after"),
        "{out}"
    );
    for k in 0..3 {
        assert!(
            log(&format!("run-{k}.log")).contains("finished"),
            "array task {k} did not run its simulation"
        );
    }
    let local = d.join("local-out");
    let o = Command::new(exe)
        .arg("run")
        .arg(&file)
        .arg("--out")
        .arg(&local)
        .output()
        .expect("run");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (a, b) = (files(&via), files(&local));
    assert!(a.len() >= 7, "{} files", a.len());
    assert_eq!(
        a.iter().map(|x| &x.0).collect::<Vec<_>>(),
        b.iter().map(|x| &x.0).collect::<Vec<_>>()
    );
    for ((p, x), (_, y)) in a.iter().zip(&b) {
        assert!(x == y, "{} differs between Slurm and local", p.display());
    }
}
