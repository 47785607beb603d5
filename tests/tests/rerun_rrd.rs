//! Rerun's own `rerun` command (rerun-sdk 0.36) reads the .rrd files softjam saves: the live
//! mirror of `softjam-sim run --rerun-save` and `softjam-analyze view --rerun-save`.

use softjam_tests::{binary, temp_dir};
use std::os::unix::process::CommandExt;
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
    check_print(rrd, want);
}

fn check_print(rrd: &Path, want: &[(&str, &str)]) {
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
    if softjam_tests::rerun().is_none() {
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

#[test]
fn the_live_mirror_streams_to_a_running_rerun_over_grpc() {
    let Some(exe) = softjam_tests::rerun() else {
        return;
    };
    let dir = temp_dir("grpc");
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port");
    let got = dir.join("got.rrd");
    // `rerun --port P --save F` is Rerun's headless receiver: it saves what SDKs send it. The
    // venv's `rerun` is a Python wrapper around the real binary, so the receiver gets its own
    // process group, which is killed as a whole at the end.
    let mut server = Command::new(&exe)
        .args(["--port", &port.to_string(), "--save"])
        .arg(&got)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .process_group(0)
        .spawn()
        .expect("rerun server");
    let group = format!("-{}", server.id());
    let stop = |server: &mut std::process::Child| {
        let _ = Command::new("kill").args(["-KILL", "--", &group]).status();
        let _ = server.wait();
    };
    let url = format!("rerun+http://127.0.0.1:{port}/proxy");
    let listening = (0..100).any(|_| {
        std::thread::sleep(std::time::Duration::from_millis(100));
        std::net::TcpStream::connect(("127.0.0.1", port)).is_ok()
    });
    if !listening {
        stop(&mut server);
        panic!("rerun did not listen on {port}");
    }
    let o = Command::new(binary("softjam-sim"))
        .args([
            "run",
            "--quiet",
            "--n",
            "512",
            "--t-end",
            "10",
            "--rerun-connect",
            &url,
        ])
        .output()
        .expect("run");
    // The receiver writes as data arrives; give it a moment to write the last of it.
    let arrived = (0..50).any(|_| {
        std::thread::sleep(std::time::Duration::from_millis(200));
        rerun(&["rrd", "print"], &got)
            .1
            .contains("/diagnostics/v_rms")
    });
    stop(&mut server);
    assert!(arrived, "nothing arrived at the receiver in 10 s");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // Rerun's receiver writes no RRD footer when it is interrupted (`rrd verify` then says
    // "Missing RRD footer"), so only the content is checked here.
    check_print(
        &got,
        &[
            ("/particles", "Points2D:positions"),
            ("/particles", "Points2D:radii"),
            ("/diagnostics/v_rms", "Scalars:scalars"),
        ],
    );
}
