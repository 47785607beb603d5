//! Rerun's own `rerun` command (rerun-sdk 0.36) reads the .rrd files softjam saves: the live
//! mirror of `softjam-sim run --rerun-save` and `softjam-analyze view --rerun-save`.

use softjam_tests::{binary, temp_dir};
use std::path::Path;
use std::process::Command;

fn rerun(args: &[&str], rrd: &Path) -> (bool, String) {
    let exe = std::env::var_os("SOFTJAM_RERUN").expect("checked by the caller");
    let o = Command::new(exe)
        .args(args)
        .arg(rrd)
        .output()
        .expect("rerun");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    (o.status.success(), text)
}

/// `rrd verify` passes, and `rrd print` names each of the (entity, component) pairs.
fn check(rrd: &Path, want: &[(&str, &str)]) {
    let (ok, v) = rerun(&["rrd", "verify"], rrd);
    assert!(ok && v.contains("1 file verified"), "verify: {v}");
    let (ok, p) = rerun(&["rrd", "print"], rrd);
    assert!(ok, "print: {p}");
    for (entity, component) in want {
        assert!(
            p.lines()
                .any(|l| l.contains(entity) && l.contains(component)),
            "no {component} on {entity} in `rerun rrd print`:\n{}",
            &p[..p.len().min(4000)]
        );
    }
}

#[test]
fn the_live_mirror_and_the_viewer_of_a_recording_save_rrd_files_rerun_reads() {
    if std::env::var_os("SOFTJAM_RERUN").is_none() {
        eprintln!("skipped: SOFTJAM_RERUN is not set (scripts/test installs rerun-sdk into its venv and sets it)");
        return;
    }
    let dir = temp_dir("rrd");
    let mcap = dir.join("run.mcap");
    let live = dir.join("live.rrd");
    let o = Command::new(binary("softjam-sim"))
        .args(["run", "--quiet", "--n", "512", "--t-end", "10", "--out"])
        .arg(&mcap)
        .arg("--rerun-save")
        .arg(&live)
        .output()
        .expect("run");
    assert!(
        o.status.success(),
        "softjam-sim run --rerun-save (is it built with --features softjam-cli/rerun?): {}",
        String::from_utf8_lossy(&o.stderr)
    );
    check(
        &live,
        &[
            ("/particles", "Points2D:positions"),
            ("/particles", "Points2D:radii"),
            ("/particles", "Points2D:colors"),
            ("/box", "Boxes2D"),
            ("/diagnostics/V", "Scalars:scalars"),
            ("/diagnostics/log10_v_rms", "Scalars:scalars"),
            ("/diagnostics/dt", "Scalars:scalars"),
        ],
    );
    let viewed = dir.join("view.rrd");
    let o = Command::new(binary("softjam-analyze"))
        .arg("view")
        .arg(&mcap)
        .arg("--rerun-save")
        .arg(&viewed)
        .output()
        .expect("view");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    check(
        &viewed,
        &[
            ("/particles", "Points2D:positions"),
            ("/particles", "Points2D:radii"),
            ("/fields/D2", "Points2D:colors"),
            ("/fields/chi_abs_dV_dt", "Points2D:positions"),
            ("/displacements", "Arrows2D:vectors"),
            ("/diagnostics/v_max", "Scalars:scalars"),
        ],
    );
}
