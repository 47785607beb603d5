//! `softjam-sim` as a user runs it: good runs print a summary, bad input names the field and
//! its allowed range, exits non-zero and leaves no output file.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_softjam-sim"))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("softjam-cli-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

fn run(args: &[&str]) -> Output {
    bin().args(args).output().expect("runs")
}

fn assert_rejected(args: &[&str], out: &Path, expect: &[&str]) {
    let o = bin()
        .args(args)
        .arg("--out")
        .arg(out)
        .arg("--csv")
        .arg(out.with_extension("csv"))
        .arg("--quiet")
        .output()
        .expect("runs");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{args:?} should fail");
    for e in expect {
        assert!(err.contains(e), "{args:?}: expected {e:?} in {err}");
    }
    assert!(!out.exists(), "{args:?} left {} behind", out.display());
    assert!(
        !out.with_extension("csv").exists(),
        "{args:?} left a CSV behind"
    );
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn a_small_run_prints_its_summary_and_writes_diagnostics() {
    let d = tmp("ok");
    let out = d.join("run.csv");
    let rec = d.join("run.mcap");
    let o = bin()
        .args(["run", "--n", "256", "--t-end", "5", "--quiet", "--csv"])
        .arg(&out)
        .arg("--out")
        .arg(&rec)
        .output()
        .expect("runs");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("particle-steps/s") && stdout.contains("reached t_end"),
        "{stdout}"
    );
    let text = std::fs::read_to_string(&out).expect("diagnostics");
    let last = text.lines().last().expect("rows");
    assert!(
        last.split(',')
            .nth(1)
            .is_some_and(|t| t.parse::<f64>() == Ok(5.0)),
        "{last}"
    );
}

#[test]
fn bad_input_names_the_field_and_leaves_nothing() {
    let d = tmp("bad");
    let out = d.join("never.mcap");
    assert_rejected(&["run", "--n", "7"], &out, &["`n` = 7", "even"]);
    assert_rejected(&["run", "--n", "0"], &out, &["`n` = 0"]);
    assert_rejected(&["run", "--phi", "0"], &out, &["`phi` = 0", "(0, 2]"]);
    assert_rejected(&["run", "--phi", "-0.5"], &out, &["`phi` = -0.5"]);
    assert_rejected(&["run", "--dim", "4"], &out, &["`dim` = 4", "2 or 3"]);
    assert_rejected(&["run", "--a", "0"], &out, &["`a` = 0", "positive"]);
    assert_rejected(
        &["run", "--t-end", "-1"],
        &out,
        &["`t_end` = -1", "positive"],
    );
    assert_rejected(&["run", "--dt-max", "fast"], &out, &["`dt_max`", "none"]);
    // φ beyond what the box can hold: L would be smaller than twice the neighbour cutoff.
    assert_rejected(
        &["run", "--n", "8", "--phi", "1.5"],
        &out,
        &["`phi`", "box side L"],
    );
    let cfg = d.join("bad.toml");
    std::fs::write(&cfg, "version = 1\nn = 64\ncolour = 3\n").expect("write");
    assert_rejected(
        &["run", "--config", cfg.to_str().expect("utf8")],
        &out,
        &["colour", "unknown field"],
    );
    let missing = d.join("missing.csv");
    assert_rejected(
        &["run", "--init", missing.to_str().expect("utf8")],
        &out,
        &["init file", "missing.csv"],
    );
    let broken = d.join("broken.csv");
    std::fs::write(&broken, "x,y,radius\n1,2,1\n3,oops,1\n").expect("write");
    assert_rejected(
        &["run", "--init", broken.to_str().expect("utf8")],
        &out,
        &["row 3", "`y`", "oops"],
    );
    // Good syntax, bad values: two particles at one place (the second a box length away),
    // and a box given too small for the radii, which names the box, not φ.
    let dup = d.join("dup.csv");
    std::fs::write(&dup, "x,y,radius\n1,1,1\n5,5,1.4\n21,1,1\n").expect("write");
    assert_rejected(
        &["run", "--init", dup.to_str().expect("utf8"), "--box", "20"],
        &out,
        &["data rows 1 and 3", "same position"],
    );
    let three = d.join("three.csv");
    std::fs::write(&three, "x,y,radius\n1,1,1\n2,2,1.4\n3,1,1\n").expect("write");
    assert_rejected(
        &["run", "--init", three.to_str().expect("utf8"), "--box", "3"],
        &out,
        &["init.box_side", "too small"],
    );
    let noradius = d.join("noradius.csv");
    std::fs::write(&noradius, "x,y\n1,2\n3,4\n").expect("write");
    assert_rejected(
        &["run", "--init", noradius.to_str().expect("utf8")],
        &out,
        &["no column `radius`"],
    );
}

/// V per diagnostics row of a run from `init` in a box of side 12 up to `t_end`.
fn energies_from(init: &Path, dir: &Path, t_end: &str) -> Vec<f64> {
    let out = dir.join("run.csv");
    let o = bin()
        .args(["run", "--box", "12", "--t-end", t_end, "--quiet", "--init"])
        .arg(init)
        .arg("--csv")
        .arg(&out)
        .output()
        .expect("runs");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&out).expect("diagnostics");
    text.lines()
        .skip(1)
        .map(|l| {
            l.split(',')
                .nth(3)
                .and_then(|v| v.parse::<f64>().ok())
                .expect("V column")
        })
        .collect()
}

#[test]
fn a_configuration_from_a_file_relaxes() {
    let d = tmp("file");
    let init = d.join("init.csv");
    // Three overlapping particles of any radii in a box given on the command line.
    std::fs::write(&init, "x,y,radius\n5,5,1.0\n6.2,5,0.7\n5.5,6.1,1.2\n").expect("write");
    let v = energies_from(&init, &d, "50");
    assert!(v[0] > 0.01, "starts overlapping");
    assert!(v[v.len() - 1] < 1e-3 * v[0], "relaxes");
}

#[test]
fn help_lists_the_overrides() {
    let o = run(&["run", "--help"]);
    let s = String::from_utf8_lossy(&o.stdout);
    for flag in [
        "--dim",
        "--n",
        "--phi",
        "--seed",
        "--a",
        "--dt",
        "--t-end",
        "--steps",
        "--dt-max",
        "--skin",
        "--init",
        "--threads",
        "--quiet",
    ] {
        assert!(s.contains(flag), "missing {flag}");
    }
}

#[test]
fn a_configuration_from_a_parquet_table_relaxes() {
    use polars::prelude::*;
    let d = tmp("parquet");
    let init = d.join("init.parquet");
    let mut df = df!("x" => [5.0, 6.2, 5.5], "y" => [5.0, 5.0, 6.1], "radius" => [1.0, 0.7, 1.2])
        .expect("frame");
    ParquetWriter::new(std::fs::File::create(&init).expect("create"))
        .finish(&mut df)
        .expect("write");
    let v = energies_from(&init, &d, "20");
    assert!(v[0] > 0.01, "starts overlapping");
    let bad = d.join("bad.parquet");
    let mut df = df!("x" => [1.0, 2.0], "y" => [1.0, 2.0]).expect("frame");
    ParquetWriter::new(std::fs::File::create(&bad).expect("create"))
        .finish(&mut df)
        .expect("write");
    let o = bin()
        .args(["run", "--quiet", "--init"])
        .arg(&bad)
        .output()
        .expect("runs");
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && e.contains("no column `radius`"),
        "{e}"
    );
}

/// An RKC run that cannot meet its tolerance exits with an error naming it, and its recording
/// is finished (readable to the end).
#[test]
fn an_rkc_run_that_cannot_meet_its_tolerance_fails_with_a_finished_recording() {
    let d = tmp("tol");
    let rec = d.join("run.mcap");
    let o = bin()
        .args([
            "run",
            "--n",
            "256",
            "--t-end",
            "5",
            "--quiet",
            "--integrator",
            "rkc",
            "--tol",
            "1e-30",
            "--out",
        ])
        .arg(&rec)
        .output()
        .expect("runs");
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("rkc.tol") && !err.contains("panicked"),
        "{err}"
    );
    let r = softjam_record::Replay::open(&rec).expect("opens");
    assert!(r.is_finished(), "the recording was finished");
    let (rows, why) = r.diagnostics(false).expect("diagnostics");
    assert!(why.is_none() && !rows.is_empty());
    let o = run(&["run", "--n", "256", "--integrator", "rk4"]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("`--integrator`"));
}
