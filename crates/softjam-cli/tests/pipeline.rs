//! `softjam-pipeline`: runs what is missing and nothing else, and reproduces tables exactly.

mod common;

use common::files;
use std::path::{Path, PathBuf};
use std::process::Command;

/// `softjam-pipeline run file --out out`, whatever its outcome.
fn run_pipeline(file: &Path, out: &Path) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_softjam-pipeline"))
        .arg("run")
        .arg(file)
        .arg("--out")
        .arg(out)
        .output()
        .expect("runs")
}

/// A pipeline run in the background, its output discarded.
fn spawn_pipeline(file: &Path, out: &Path) -> std::process::Child {
    Command::new(env!("CARGO_BIN_EXE_softjam-pipeline"))
        .args(["run", "--out"])
        .arg(out)
        .arg(file)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("spawn")
}

/// The stdout of a pipeline run that must succeed.
fn pipeline(file: &Path, out: &Path) -> String {
    let o = run_pipeline(file, out);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn dir() -> PathBuf {
    let d = std::env::temp_dir().join(format!("softjam-pipeline-{}", std::process::id()));
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

const BASE: &str = "version = 1\nname = \"t\"\n[run]\nn = 1024\nt_end = 30.0\n[run.frames]\nper_decade = 3\n[sweep]\nphi = [0.85, 0.95]\n\
[[analysis]]\nkind = \"decay\"\nargs = [\"--fit-min\", \"2\"]\n[[analysis]]\nkind = \"msd\"\n\
[[figure]]\nname = \"decay\"\nkind = \"decay\"\n[[figure]]\nname = \"msd\"\nkind = \"msd\"\n";

#[test]
fn reruns_only_what_changed_and_reproduces_bytes() {
    let d = dir();
    let file = d.join("p.toml");
    std::fs::write(&file, BASE).expect("write");
    let out = d.join("out");
    let first = pipeline(&file, &out);
    assert_eq!(first.matches(" started").count(), 2, "{first}");
    assert!(out.join("figures/decay.svg").exists() && out.join("manifest.json").exists());
    let again = pipeline(&file, &out);
    assert!(
        !again.contains("started") && !again.contains("analysis ") && !again.contains("figure "),
        "nothing to redo: {again}"
    );
    // A figure edit re-plots only.
    std::fs::write(
        &file,
        BASE.replace(
            "name = \"msd\"\nkind = \"msd\"",
            "name = \"msd2\"\nkind = \"msd\"",
        ),
    )
    .expect("write");
    let fig = pipeline(&file, &out);
    assert!(
        !fig.contains("started") && !fig.contains("analysis ") && fig.contains("msd2.svg"),
        "{fig}"
    );
    // An analysis edit re-analyses without re-simulating.
    std::fs::write(
        &file,
        BASE.replace("\"--fit-min\", \"2\"", "\"--fit-min\", \"3\""),
    )
    .expect("write");
    let ana = pipeline(&file, &out);
    assert!(
        !ana.contains("started")
            && ana.matches("analysis decay").count() == 2
            && !ana.contains("analysis msd"),
        "{ana}"
    );
    // A fresh output folder gives byte-identical tables and figures.
    std::fs::write(&file, BASE).expect("write");
    let (a, b) = (d.join("a"), d.join("b"));
    pipeline(&file, &a);
    pipeline(&file, &b);
    let fa = files(&a);
    assert!(fa.len() >= 8);
    assert_eq!(fa, files(&b));
    for f in &fa {
        assert!(
            std::fs::read(a.join(f)).expect("a") == std::fs::read(b.join(f)).expect("b"),
            "{} differs",
            f.display()
        );
    }
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(a.join("manifest.json")).expect("manifest"))
            .expect("json");
    assert_eq!(m["artefacts"].as_array().map(Vec::len), Some(2 + 4 + 2));
}

/// A pipeline that sweeps seeds writes one long table per analysis table, with the sweep
/// parameters as columns, and an ensemble table with the mean and standard error over seeds
/// that equals what the per-run fits give; a rerun rewrites them byte for byte.
#[test]
fn seed_sweeps_write_combined_and_ensemble_tables() {
    use polars::prelude::*;
    let d = dir().join("seeds");
    std::fs::create_dir_all(&d).expect("dir");
    let file = d.join("p.toml");
    std::fs::write(
        &file,
        "version = 1\nname = \"s\"\n[run]\nn = 1024\nt_end = 30.0\n[run.frames]\nper_decade = 2\n\
         [sweep]\nseed = [1, 2, 3]\n[[analysis]]\nkind = \"decay\"\nargs = [\"--fit-min\", \"2\"]\n",
    )
    .expect("write");
    let out = d.join("out");
    pipeline(&file, &out);
    let read = |p: PathBuf| {
        ParquetReader::new(std::fs::File::open(&p).expect("table"))
            .finish()
            .expect("parquet")
    };
    let fits = read(out.join("tables/decay_fits.parquet"));
    assert_eq!(fits.height(), 3 * 2, "two fits for each of three runs");
    let seeds: Vec<u64> = fits
        .column("seed")
        .expect("seed")
        .u64()
        .expect("u64")
        .into_no_null_iter()
        .collect();
    assert_eq!(seeds, vec![1, 1, 2, 2, 3, 3]);
    let qs = fits
        .column("quantity")
        .expect("q")
        .str()
        .expect("str")
        .clone();
    let q: Vec<String> = (0..qs.len())
        .map(|k| qs.get(k).unwrap_or("").to_string())
        .collect();
    let alpha: Vec<f64> = fits
        .column("alpha")
        .expect("alpha")
        .f64()
        .expect("f64")
        .into_no_null_iter()
        .collect();
    let v: Vec<f64> = (0..6)
        .filter(|&k| q[k] == "v_rms")
        .map(|k| alpha[k])
        .collect();
    let mean = v.iter().sum::<f64>() / 3.0;
    let se = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / 2.0 / 3.0).sqrt();
    let ens = std::fs::read_to_string(out.join("tables/ensemble.csv")).expect("ensemble");
    let row = ens
        .lines()
        .find(|l| l.starts_with("all,alpha_v_rms,"))
        .expect("the v_rms row of the one group");
    let cols: Vec<&str> = row.split(',').collect();
    let (m, s): (f64, f64) = (cols[2].parse().expect("mean"), cols[3].parse().expect("se"));
    assert!(
        (m - mean).abs() < 1e-12 && (s - se).abs() < 1e-12,
        "{row}: {mean} ± {se}"
    );
    assert_eq!(cols[4], "3");
    let before = std::fs::read(out.join("tables/decay.parquet")).expect("combined");
    pipeline(&file, &out);
    assert!(before == std::fs::read(out.join("tables/decay.parquet")).expect("again"));
    let index = std::fs::read_to_string(out.join("runs/index.csv")).expect("index");
    assert_eq!(index.lines().count(), 4, "{index}");
}

/// A typo in an analysis's `args` stops the pipeline before its first simulation, naming the
/// analysis and the argument.
#[test]
fn analysis_args_are_checked_before_any_run() {
    let d = dir().join("args");
    std::fs::create_dir_all(&d).expect("dir");
    let file = d.join("p.toml");
    std::fs::write(
        &file,
        BASE.replace("\"--fit-min\", \"2\"", "\"--fit-minn\", \"2\""),
    )
    .expect("write");
    let out = d.join("out");
    let o = run_pipeline(&file, &out);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && e.contains("decay") && e.contains("--fit-minn"),
        "{e}"
    );
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(!stdout.contains("started"), "no run started: {stdout}");
    assert!(
        !out.join("runs").exists()
            || std::fs::read_dir(out.join("runs"))
                .expect("dir")
                .next()
                .is_none()
    );
}

/// A run whose recording went missing is simulated again, and the tables made from it are
/// made again too (their cache marks belong to the old recording), byte for byte the same.
#[test]
fn a_resimulated_run_is_analysed_again() {
    let d = dir().join("resim");
    std::fs::create_dir_all(&d).expect("dir");
    let file = d.join("p.toml");
    std::fs::write(&file, BASE).expect("write");
    let out = d.join("out");
    pipeline(&file, &out);
    let rec = std::fs::read_dir(out.join("runs"))
        .expect("runs")
        .map(|e| e.expect("entry").path())
        .find(|p| p.extension().is_some_and(|x| x == "mcap"))
        .expect("a recording");
    let key = rec
        .file_stem()
        .expect("stem")
        .to_string_lossy()
        .into_owned();
    let table =
        |out: &Path| std::fs::read(out.join("tables/decay.parquet")).expect("combined table");
    let before = table(&out);
    std::fs::remove_file(&rec).expect("remove");
    let again = pipeline(&file, &out);
    assert_eq!(again.matches(" started").count(), 1, "{again}");
    assert_eq!(
        again.matches(&format!("of {key} done")).count(),
        2,
        "both analyses of the re-simulated run: {again}"
    );
    assert_eq!(table(&out), before);
}

/// Two pipelines on one --out: the second says the folder is in use (with the holder's pid)
/// and leaves it alone; the first finishes as if it ran alone (its tables equal a run in a
/// folder of its own, byte for byte).
#[test]
fn a_second_pipeline_on_the_same_folder_is_refused() {
    let d = dir().join("lock");
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("dir");
    let file = d.join("p.toml");
    std::fs::write(&file, BASE.replace("t_end = 30.0", "t_end = 3000.0")).expect("write");
    let out = d.join("out");
    let mut first = spawn_pipeline(&file, &out);
    let lock = out.join(".lock");
    let t0 = std::time::Instant::now();
    while !std::fs::read_to_string(&lock).is_ok_and(|s| s.ends_with('\n')) {
        assert!(t0.elapsed().as_secs() < 60, "no lock file");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let second = run_pipeline(&file, &out);
    let e = String::from_utf8_lossy(&second.stderr);
    let pid = first.id().to_string();
    assert!(
        !second.status.success() && e.contains("in use") && e.contains(&pid),
        "{e}"
    );
    assert!(first.wait().expect("wait").success());
    let alone = d.join("alone");
    pipeline(&file, &alone);
    for t in ["decay.parquet", "msd.parquet"] {
        let a = std::fs::read(out.join("tables").join(t)).expect("table");
        let b = std::fs::read(alone.join("tables").join(t)).expect("table");
        assert!(a == b, "{t} differs");
    }
    // The lock went with the process: a rerun takes the folder and finds everything done.
    let again = pipeline(&file, &out);
    assert!(!again.contains("started"), "{again}");
}

/// A pipeline killed with SIGKILL at random moments and rerun each time ends with the same
/// tables and figures, byte for byte, as a clean run. A rerun that finishes before its kill
/// is compared, and the folder started afresh, until ten kills have landed.
#[test]
fn a_pipeline_killed_anywhere_and_rerun_equals_a_clean_run() {
    let d = dir().join("kill");
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("dir");
    let file = d.join("p.toml");
    std::fs::write(&file, BASE.replace("t_end = 30.0", "t_end = 300.0")).expect("write");
    let clean = d.join("clean");
    let t0 = std::time::Instant::now();
    pipeline(&file, &clean);
    let full_ms = t0.elapsed().as_millis() as u64;
    let same_as_clean = |out: &Path, kills: u32| {
        for rel in common::files(&clean) {
            let a = std::fs::read(clean.join(&rel)).expect("clean");
            let b = std::fs::read(out.join(&rel))
                .unwrap_or_else(|_| panic!("{rel:?} missing after {kills} kills"));
            assert!(a == b, "{rel:?} differs after {kills} kills");
        }
    };
    let out = d.join("killed");
    let (mut seed, mut kills, mut finished) = (5u64, 0u32, 0u32);
    for _ in 0..60 {
        if kills >= 10 {
            break;
        }
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let after = (seed >> 33) % full_ms.max(1);
        let mut child = spawn_pipeline(&file, &out);
        std::thread::sleep(std::time::Duration::from_millis(after));
        if child.try_wait().expect("poll").is_none() {
            // The pipeline only, as `kill -9` or the OOM killer would: the simulator or
            // analysis it started must not outlive it.
            let _ = child.kill();
            let _ = child.wait();
            kills += 1;
        } else {
            assert!(child.wait().expect("wait").success(), "a rerun failed");
            same_as_clean(&out, kills);
            finished += 1;
            std::fs::remove_dir_all(&out).expect("start afresh");
        }
    }
    pipeline(&file, &out);
    same_as_clean(&out, kills);
    assert!(
        kills >= 10,
        "only {kills} kills landed ({finished} reruns finished first)"
    );
}
