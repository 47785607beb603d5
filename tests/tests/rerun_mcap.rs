//! Rerun's own `rerun` command (rerun-sdk 0.36) converts a softjam recording: it finds the
//! protobuf schemas in the file and turns the optional foxglove.PointCloud channel into a
//! Points3D entity.

use softjam_tests::{binary, temp_dir};
use std::process::Command;

#[test]
fn rerun_mcap_convert_finds_the_schemas_and_the_points() {
    let Some(rerun) = softjam_tests::rerun() else {
        return;
    };
    let dir = temp_dir("rerun");
    let cfg = dir.join("run.toml");
    std::fs::write(&cfg, "version = 1\nn = 512\nt_end = 10.0\n[frames]\nper_decade = 2\n[record]\npoint_cloud = true\n").expect("config");
    let mcap = dir.join("run.mcap");
    let o = Command::new(binary("softjam-sim"))
        .args(["run", "--quiet", "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(&mcap)
        .output()
        .expect("run");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rrd = dir.join("run.rrd");
    // `rerun mcap convert` exits 0 even when it decodes nothing, so its output is read below.
    let o = Command::new(&rerun)
        .args(["mcap", "convert"])
        .arg(&mcap)
        .arg("-o")
        .arg(&rrd)
        .output()
        .expect("convert");
    assert!(
        o.status.success() && rrd.exists(),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let o = Command::new(&rerun)
        .args(["rrd", "verify"])
        .arg(&rrd)
        .output()
        .expect("verify");
    let v = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(o.status.success() && v.contains("1 file verified"), "{v}");
    let o = Command::new(&rerun)
        .args(["rrd", "print"])
        .arg(&rrd)
        .output()
        .expect("print");
    let p = String::from_utf8_lossy(&o.stdout);
    for want in [
        "softjam.v1.Frame:message",
        "softjam.v1.Diagnostics:message",
        "softjam.v1.RunHeader:message",
    ] {
        assert!(
            p.contains(want),
            "the protobuf schemas were not decoded: no {want}"
        );
    }
    assert!(
        p.lines()
            .any(|l| l.contains("/particles") && l.contains("Points3D:positions")),
        "no Points3D entity at /particles"
    );
}
