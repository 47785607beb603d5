//! `softjam-analyze` end to end: tables, their metadata, and clear errors.

use polars::prelude::*;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn sim() -> Command {
    Command::new(env!("CARGO_BIN_EXE_softjam-sim"))
}

fn analyze(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_softjam-analyze"))
        .args(args)
        .output()
        .expect("runs")
}

fn dir() -> PathBuf {
    let d = std::env::temp_dir().join(format!("softjam-analyze-{}", std::process::id()));
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

fn record(name: &str, tracers: bool) -> PathBuf {
    record_with(name, tracers, "")
}

/// A small recording; `top` goes at the top of the run file (e.g. the integrator).
fn record_with(name: &str, tracers: bool, top: &str) -> PathBuf {
    let d = dir();
    let cfg = d.join(format!("{name}.toml"));
    let extra = if tracers {
        "[record.tracers]\ncount = 10\nevery = 4\nwindows = [[20.0, 30.0]]\n"
    } else {
        ""
    };
    std::fs::write(
        &cfg,
        format!("version = 1\nn = 2048\nt_end = 100.0\n{top}\n[frames]\nper_decade = 3\n{extra}"),
    )
    .expect("config");
    let out = d.join(format!("{name}.mcap"));
    let o = sim()
        .args(["run", "--quiet", "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(&out)
        .output()
        .expect("sim");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    out
}

fn read(p: &Path) -> DataFrame {
    let f = std::fs::File::open(p).expect("table exists");
    ParquetReader::new(f).finish().expect("parquet reads")
}

/// The key-value metadata of a Parquet file.
fn metadata(p: &Path) -> Vec<(String, Option<String>)> {
    let mut r = ParquetReader::new(std::fs::File::open(p).expect("open"));
    let md = r
        .get_metadata()
        .expect("metadata")
        .key_value_metadata()
        .clone()
        .unwrap_or_default();
    md.into_iter().map(|kv| (kv.key, kv.value)).collect()
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf8")
}

#[test]
fn all_writes_every_table_with_provenance() {
    let rec = record("all", true);
    let out = dir().join("all-out");
    let o = analyze(&["all", s(&rec), "--out", s(&out)]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for t in [
        "decay",
        "decay_fits",
        "speeds",
        "fields",
        "correlation",
        "l_star",
        "msd",
        "msd_nu",
        "msd_crossing",
        "tracer_signals",
        "joint_histogram",
    ] {
        assert!(out.join(format!("{t}.parquet")).exists(), "{t} missing");
    }
    let fields = read(&out.join("fields.parquet"));
    let frames = 7; // t = 1 .. 100 at 3 per decade
    assert_eq!(fields.height(), 2048 * frames);
    // Exactly floor(0.1 N + 0.5) = 205 hot particles per frame in each χ.
    let ca = fields
        .column("chi_D2")
        .expect("column")
        .i32()
        .expect("i32")
        .clone();
    let chi: i64 = (0..ca.len()).filter_map(|k| ca.get(k)).map(i64::from).sum();
    assert_eq!(chi, 205 * frames as i64);
    // Provenance in the Parquet key-value metadata.
    let md = metadata(&out.join("fields.parquet"));
    // The box side, for plots (n = 2048 at the default φ = 0.9, d = 2).
    let l: f64 = md
        .iter()
        .find(|kv| kv.0 == "box_side")
        .and_then(|kv| kv.1.as_deref())
        .and_then(|v| v.parse().ok())
        .expect("box_side in the metadata");
    let want = softjam_core::box_length(2, &softjam_core::species_radii(2048), 0.9);
    assert!((l - want).abs() < 1e-12, "box_side {l} vs L = {want}");
    let keys: Vec<String> = md.into_iter().map(|kv| kv.0).collect();
    for k in [
        "softjam_version",
        "input_messages_blake3",
        "param.fraction",
        "input_truncated",
    ] {
        assert!(keys.iter().any(|x| x == k), "{k} missing from {keys:?}");
    }
    let decay = read(&out.join("decay_fits.parquet"));
    let alpha = decay
        .column("alpha")
        .expect("alpha")
        .f64()
        .expect("f64")
        .get(0)
        .expect("row");
    assert!(alpha > 0.5 && alpha < 1.2, "v_rms exponent {alpha}");
}

/// A recording of the stabilized integrator goes through every analysis as an Euler one does:
/// frames land on their times, tracers are sampled, and the decay table carries the
/// integrator's columns.
#[test]
fn rkc_recordings_analyse_like_euler_ones() {
    let rec = record_with("rkc", true, "integrator = \"rkc\"");
    let out = dir().join("rkc-out");
    let o = analyze(&["all", s(&rec), "--out", s(&out)]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for t in [
        "decay",
        "fields",
        "l_star",
        "msd",
        "tracer_signals",
        "joint_histogram",
    ] {
        assert!(out.join(format!("{t}.parquet")).exists(), "{t} missing");
    }
    let fields = read(&out.join("fields.parquet"));
    assert_eq!(
        fields.height(),
        2048 * 7,
        "7 frames, each at its scheduled time"
    );
    let decay = read(&out.join("decay.parquet"));
    let stages = decay
        .column("stages")
        .expect("stages")
        .u32()
        .expect("u32")
        .clone();
    let most = (0..stages.len())
        .filter_map(|k| stages.get(k))
        .max()
        .unwrap_or(0);
    assert!(most >= 3, "RKC steps take several stages: at most {most}");
    let rho = decay
        .column("rho")
        .expect("rho")
        .f64()
        .expect("f64")
        .clone();
    assert!(rho.get(0).is_some_and(|r| r > 0.0), "ρ bound recorded");
    let tracers = read(&out.join("tracer_signals.parquet"));
    assert!(
        tracers.height() >= 10,
        "tracer samples: {}",
        tracers.height()
    );
}

#[test]
fn errors_say_what_is_wrong() {
    let rec = record("errors", false);
    let o = analyze(&["intermittency", s(&rec)]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("/tracers"), "{e}");
    let o = analyze(&["correlate", s(&rec), "--r-max", "1000"]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && e.contains("`r_max` = 1000") && e.contains("L/2"),
        "{e}"
    );
    let o = analyze(&["fields", s(&rec), "--times", "5000"]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("`times` = 5000"), "{e}");
    // Analyses that choose their own frames refuse `--times` instead of dropping it.
    let o = analyze(&["msd", s(&rec), "--times", "10"]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("--waiting"), "{e}");
    let o = analyze(&["fields", s(&rec), "--fraction", "1.5"]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("`fraction` = 1.5"));
    let bytes = std::fs::read(&rec).expect("read");
    let cut = dir().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 3 / 4]).expect("write");
    let o = analyze(&["speeds", s(&cut)]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success()
            && e.contains("truncated")
            && e.contains("--allow-truncated")
            && !e.contains("panicked"),
        "{e}"
    );
    let out = dir().join("cut-out");
    let o = analyze(&["speeds", s(&cut), "--allow-truncated", "--out", s(&out)]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let md = metadata(&out.join("speeds.parquet"));
    assert!(
        md.contains(&("input_truncated".to_string(), Some("true".to_string()))),
        "{md:?}"
    );
}

#[test]
fn each_subcommand_says_which_topics_it_needs() {
    let o = analyze(&["--help"]);
    let h = String::from_utf8_lossy(&o.stdout);
    for line in ["Needs /diagnostics", "Needs /frames", "Needs /tracers"] {
        assert!(h.contains(line), "{h}");
    }
}
