//! A real MCAP client that is not ours (Python `mcap` + `mcap-protobuf-support`) reads a
//! recording from its embedded schemas alone and finds the values softjam wrote.

use softjam_record::Replay;
use softjam_tests::{binary, temp_dir};
use std::process::Command;

#[test]
fn python_mcap_reads_every_topic() {
    let Some(python) = softjam_tests::client(
        "SOFTJAM_PYTHON",
        "scripts/test makes a venv with mcap and mcap-protobuf-support and sets it",
    ) else {
        return;
    };
    let dir = temp_dir("interop");
    let cfg = dir.join("run.toml");
    std::fs::write(&cfg, "version = 1\nn = 1024\nt_end = 30.0\n[frames]\nper_decade = 3\n[record]\ncheckpoint_every_steps = 100\npoint_cloud = true\n[record.tracers]\ncount = 4\nevery = 20\n").expect("config");
    let (mcap, csv) = (dir.join("run.mcap"), dir.join("run.csv"));
    let o = Command::new(binary("softjam-sim"))
        .args(["run", "--quiet", "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(&mcap)
        .arg("--csv")
        .arg(&csv)
        .output()
        .expect("run");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // What softjam itself reads back, for the Python side to compare with.
    let r = Replay::open(&mcap).expect("open");
    let (mut pos, mut vel, mut times) = (0.0, 0.0, Vec::new());
    for f in r.frames::<2>().expect("frames") {
        let f = f.expect("frame");
        for i in 0..f.len() {
            pos += f.unwrapped(i).iter().sum::<f64>();
            vel += f.velocities[i].iter().map(|v| v.abs()).sum::<f64>();
        }
        times.push(f.t);
    }
    let st = r.stats().expect("stats");
    let checkpoints = st.topics.get("/checkpoints").map_or(0, |t| t.messages);
    let tracer_samples = st.topics.get("/tracers").map_or(0, |t| t.messages);
    assert!(tracer_samples > 5);
    assert_eq!(
        r.tracer_samples::<2>().expect("tracers").count() as u64,
        tracer_samples
    );
    assert!(checkpoints > 0 && times.len() > 3);
    let expected = serde_json::json!({
        "n": 1024, "dim": 2, "frame_times": times, "unwrapped_position_sum": pos,
        "velocity_sum": vel, "checkpoints": checkpoints, "tracer_samples": tracer_samples,
    });
    let exp = dir.join("expected.json");
    std::fs::write(&exp, expected.to_string()).expect("write");
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../examples/python/check_recording.py");
    let o = Command::new(&python)
        .arg(&script)
        .arg(&mcap)
        .arg(&csv)
        .arg(&exp)
        .output()
        .expect("python runs");
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "python check failed:\n{out}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(out.contains("decoded and checked"), "{out}");
    eprintln!("{out}");
    // The user-facing example runs on the same file.
    let example = script.with_file_name("read_recording.py");
    let o = Command::new(&python)
        .arg(&example)
        .arg(&mcap)
        .output()
        .expect("example runs");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}
