//! Nothing lost: a recording survives SIGTERM (checkpoint + finished file) and SIGKILL
//! (readable up to its last chunk), and `resume` continues either bit for bit.

use softjam_record::Replay;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant, SystemTime};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_softjam-sim"))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("softjam-rec-{}", std::process::id()));
    std::fs::create_dir_all(&d).expect("temp dir");
    d.join(name)
}

fn config(dir: &Path) -> PathBuf {
    let p = dir.with_extension("toml");
    std::fs::write(
        &p,
        "version = 1\nn = 8192\nt_end = 400.0\nseed = 4\n[frames]\nper_decade = 5\n\
         [record]\ncheckpoint_every_steps = 300\nflush_seconds = 0.05\nchunk_size = 65536\n",
    )
    .expect("config");
    p
}

/// The stabilized integrator's run of the kill tests: long enough in wall time to be
/// interrupted (its steps are long), with a checkpoint every 20 steps.
fn rkc_config(dir: &Path) -> PathBuf {
    let p = dir.with_extension("toml");
    std::fs::write(
        &p,
        "version = 1\nn = 8192\nt_end = 30000.0\nseed = 4\nintegrator = \"rkc\"\n\
         [frames]\nper_decade = 5\n\
         [record]\ncheckpoint_every_steps = 20\nflush_seconds = 0.05\nchunk_size = 65536\n",
    )
    .expect("config");
    p
}

/// A DPD-drag run for the kill tests: its velocities come from a solve warm-started from the
/// last ones, so a resumed run must restore those to repeat the uninterrupted one.
fn dpd_config(dir: &Path, integrator: &str) -> PathBuf {
    let p = dir.with_extension("toml");
    std::fs::write(
        &p,
        format!("version = 1\nn = 4096\nt_end = 150.0\nseed = 4\ndrag = \"dpd\"\nintegrator = \"{integrator}\"\n\
         [dpd]\nzeta0 = 0.05\n[frames]\nper_decade = 5\n\
         [record]\ncheckpoint_every_steps = 10\nflush_seconds = 0.05\nchunk_size = 65536\n"),
    )
    .expect("config");
    p
}

/// (topic, log_time, sequence, data) of every message but the header.
fn messages(p: &Path) -> Vec<(String, u64, u32, Vec<u8>)> {
    Replay::open(p)
        .expect("open")
        .samples()
        .expect("samples")
        .map(|s| s.expect("readable to the end"))
        .filter(|s| s.topic != "/header")
        .map(|s| (s.topic, s.log_time, s.sequence, s.data))
        .collect()
}

/// `softjam-sim resume input [--out out]`.
fn resume(input: &Path, out: Option<&Path>) -> std::process::Output {
    let mut c = bin();
    c.args(["resume", "--quiet"]).arg(input);
    if let Some(o) = out {
        c.arg("--out").arg(o);
    }
    c.output().expect("resume runs")
}

fn full_run(cfg: &Path, out: &Path) {
    let o = bin()
        .args(["run", "--quiet", "--config"])
        .arg(cfg)
        .arg("--out")
        .arg(out)
        .output()
        .expect("runs");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// A delay in [lo, hi) ms that differs from run to run; printed so a failure can be replayed.
fn random_delay(lo: u64, hi: u64) -> Duration {
    let nanos = SystemTime::now()
        .duration_since(SystemTime::UNIX_EPOCH)
        .map_or(0, |d| d.subsec_nanos() as u64);
    let ms = lo + nanos % (hi - lo);
    eprintln!("stopping the run after {ms} ms");
    Duration::from_millis(ms)
}

fn assert_same(a: &Path, b: &Path) {
    let (ma, mb) = (messages(a), messages(b));
    assert_eq!(ma.len(), mb.len(), "message counts differ");
    for (i, (x, y)) in ma.iter().zip(&mb).enumerate() {
        assert!(
            x == y,
            "message {i} differs: {} t={} step={} vs {} t={} step={}",
            x.0,
            x.1,
            x.2,
            y.0,
            y.1,
            y.2
        );
    }
}

fn start_and_stop(cfg: &Path, out: &Path, signal: &str) -> bool {
    let mut child = bin()
        .args(["run", "--quiet", "--config"])
        .arg(cfg)
        .arg("--out")
        .arg(out)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn");
    std::thread::sleep(random_delay(150, 900));
    if let Ok(Some(_)) = child.try_wait() {
        return false; // finished before the signal: nothing to test this time
    }
    let pid = child.id().to_string();
    let ok = Command::new("kill")
        .args([signal, &pid])
        .status()
        .expect("kill")
        .success();
    assert!(ok);
    let t = Instant::now();
    let status = child.wait().expect("wait");
    assert!(t.elapsed() < Duration::from_secs(20));
    if signal == "-TERM" {
        assert!(status.success(), "a run stopped by SIGTERM exits cleanly");
    }
    true
}

/// An uninterrupted recording and the same run stopped by `signal`; None when the run ended
/// before the signal came (then there is nothing to test).
fn uninterrupted_and_stopped(name: &str, signal: &str) -> Option<(PathBuf, PathBuf)> {
    stopped_with(name, signal, config(&tmp(name)))
}

fn stopped_with(name: &str, signal: &str, cfg: PathBuf) -> Option<(PathBuf, PathBuf)> {
    let a = tmp(&format!("{name}-a.mcap"));
    full_run(&cfg, &a);
    let b = tmp(&format!("{name}-b.mcap"));
    if !start_and_stop(&cfg, &b, signal) {
        eprintln!("the run ended before {signal}; nothing interrupted");
        return None;
    }
    Some((a, b))
}

#[test]
fn sigterm_checkpoints_finishes_and_resumes_bit_for_bit() {
    let Some((a, b)) = uninterrupted_and_stopped("term", "-TERM") else {
        return;
    };
    let r = Replay::open(&b).expect("open");
    assert!(r.is_finished(), "SIGTERM leaves a finished file");
    assert!(
        r.last_checkpoint::<2>().expect("read").is_some(),
        "and a checkpoint"
    );
    drop(r);
    let c = tmp("term-c.mcap");
    let o = resume(&b, Some(&c));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_same(&a, &c);
    // Resuming in place rewrites the input.
    let o = resume(&b, None);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_same(&a, &b);
}

#[test]
fn sigkill_leaves_a_readable_prefix_that_resumes_bit_for_bit() {
    let Some((a, b)) = uninterrupted_and_stopped("kill", "-KILL") else {
        return;
    };
    killed_resumes_like(&a, &b, "kill");
}

/// The same for the stabilized integrator: its checkpoints hold the controller's state, so
/// the resumed recording equals the uninterrupted one message for message.
/// Killed before its first checkpoint (none by steps or wall time in this run): `resume`
/// runs it again from the header's configuration, and the result equals the uninterrupted
/// run message for message.
#[test]
fn killed_before_any_checkpoint_resumes_from_the_header() {
    let name = "nocp";
    let cfg = tmp(name).with_extension("toml");
    std::fs::write(
        &cfg,
        "version = 1\nn = 8192\nt_end = 400.0\nseed = 4\n[frames]\nper_decade = 5\n\
         [record]\ncheckpoint_every_steps = 100000000\ncheckpoint_every_seconds = 1e9\n\
         flush_seconds = 0.05\nchunk_size = 65536\n",
    )
    .expect("config");
    let Some((a, b)) = stopped_with(name, "-KILL", cfg) else {
        return;
    };
    let r = Replay::open(&b).expect("the first chunk holds the header");
    assert!(
        r.last_checkpoint::<2>().expect("read").is_none(),
        "no checkpoint yet"
    );
    drop(r);
    let c = tmp(&format!("{name}-c.mcap"));
    let o = bin()
        .args(["resume"])
        .arg(&b)
        .arg("--out")
        .arg(&c)
        .output()
        .expect("resume");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stderr).contains("no checkpoint"));
    assert_same(&a, &c);
}

#[test]
fn rkc_sigkill_resumes_bit_for_bit() {
    let name = "rkc-kill";
    let Some((a, b)) = stopped_with(name, "-KILL", rkc_config(&tmp(name))) else {
        return;
    };
    killed_resumes_like(&a, &b, name);
}

#[test]
fn dpd_sigkill_resumes_bit_for_bit() {
    for integrator in ["euler", "rkc"] {
        let name = format!("dpd-{integrator}-kill");
        let Some((a, b)) = stopped_with(&name, "-KILL", dpd_config(&tmp(&name), integrator)) else {
            continue;
        };
        killed_resumes_like(&a, &b, &name);
    }
}

fn killed_resumes_like(a: &Path, b: &Path, name: &str) {
    let r = Replay::open(b).expect("the first chunk holds the header");
    assert!(!r.is_finished());
    let (rows, why) = r.diagnostics(true).expect("prefix");
    assert!(why.is_some() || !rows.is_empty());
    let has_checkpoint = r.last_checkpoint::<2>().expect("read").is_some();
    drop(r);
    let recovered = tmp(&format!("{name}-recovered.mcap"));
    let o = bin()
        .arg("recover")
        .arg(b)
        .arg(&recovered)
        .output()
        .expect("recover");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(Replay::open(&recovered).expect("open").is_finished());
    let c = tmp(&format!("{name}-c.mcap"));
    let o = resume(b, Some(&c));
    // Without a checkpoint, resume runs again from the header's configuration.
    eprintln!("the killed recording had a checkpoint: {has_checkpoint}");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_same(a, &c);
}

#[test]
fn inspect_reports_an_unfinished_file_and_a_garbage_one() {
    let a = tmp("insp.mcap");
    let cfg = config(&tmp("insp"));
    full_run(&cfg, &a);
    let o = bin().arg("inspect").arg(&a).output().expect("inspect");
    let s = String::from_utf8_lossy(&o.stdout);
    assert!(
        s.contains("finished    yes") && s.contains("/frames") && s.contains("N = 8192"),
        "{s}"
    );
    let bytes = std::fs::read(&a).expect("read");
    let cut = tmp("insp-cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).expect("write");
    let o = bin().arg("inspect").arg(&cut).output().expect("inspect");
    let s = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success() && s.contains("finished    no"), "{s}");
    let junk = tmp("junk.mcap");
    std::fs::write(&junk, b"nope").expect("write");
    let o = bin().arg("inspect").arg(&junk).output().expect("inspect");
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && e.contains("not an MCAP recording") && !e.contains("panicked"),
        "{e}"
    );
}

/// The kill soak: one run with tracers, SIGKILLed at random moments of wall time (during the
/// run, during `resume` continuing it in place, and during `recover`), resumed after each
/// kill; the final recording equals the uninterrupted one message for message (frames,
/// tracers, diagnostics, checkpoints). `scripts/soak` runs it longer and larger through
/// SOFTJAM_SOAK_KILLS, SOFTJAM_SOAK_N and SOFTJAM_SOAK_T (t_end).
#[test]
fn a_run_killed_again_and_again_resumes_to_the_uninterrupted_recording() {
    let env = |k: &str, d: u64| {
        std::env::var(k)
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(d)
    };
    let (kills_wanted, n) = (env("SOFTJAM_SOAK_KILLS", 10), env("SOFTJAM_SOAK_N", 8192));
    let t_end = env("SOFTJAM_SOAK_T", 600);
    let name = "soak";
    let cfg = tmp(name).with_extension("toml");
    std::fs::write(
        &cfg,
        format!(
            "version = 1\nn = {n}\nt_end = {t_end}.0\nseed = 6\n[frames]\nper_decade = 5\n\
             [record]\ncheckpoint_every_steps = 500\ncheckpoint_every_seconds = 0.0\n\
             flush_seconds = 0.05\nchunk_size = 65536\n\
             [record.tracers]\ncount = 8\nevery = 10\n"
        ),
    )
    .expect("config");
    let a = tmp(&format!("{name}-a.mcap"));
    let t0 = Instant::now();
    full_run(&cfg, &a);
    let full_ms = t0.elapsed().as_millis() as u64;
    let b = tmp(&format!("{name}-b.mcap"));
    let _ = std::fs::remove_file(&b);
    let mut seed = SystemTime::now()
        .duration_since(SystemTime::UNIX_EPOCH)
        .map_or(1, |d| d.as_nanos() as u64);
    eprintln!("soak: N = {n}, {kills_wanted} kills, seed {seed}, full run {full_ms} ms");
    let mut next = move || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        seed >> 33
    };
    // Start the run, then resume it in place until it finishes, killing at random moments.
    let (mut kills, mut started, mut attempts) = (0, false, 0);
    loop {
        attempts += 1;
        assert!(
            attempts < 20 * kills_wanted + 20,
            "{kills} kills in {attempts} tries"
        );
        let mut c = bin();
        if started {
            c.args(["resume", "--quiet"]).arg(&b);
        } else {
            c.args(["run", "--quiet", "--config"])
                .arg(&cfg)
                .arg("--out")
                .arg(&b);
        }
        let mut child = c
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn");
        started = true;
        if kills >= kills_wanted {
            let o = child.wait_with_output().expect("wait");
            assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
            break;
        }
        std::thread::sleep(Duration::from_millis(next() % full_ms.max(1)));
        if child.try_wait().expect("poll").is_some() {
            let o = child.wait_with_output().expect("wait");
            assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
            if Replay::open(&b).expect("open").is_finished() {
                // Finished before the kill: start afresh so every kill lands mid-run.
                assert_same(&a, &b);
                std::fs::remove_file(&b).expect("remove");
                started = false;
            }
            continue;
        }
        child.kill().expect("SIGKILL");
        let _ = child.wait();
        kills += 1;
        if !b.exists() {
            // Killed before its header reached the disk: the recording is only ever created
            // with its header in it, so there is nothing to resume, and `run` starts again.
            started = false;
            continue;
        }
        // Every third kill, also kill a `recover` of the partial file part-way: it writes a
        // file of its own and must leave the one being resumed as it was.
        if kills % 3 == 0 {
            let r = tmp(&format!("{name}-recovered.mcap"));
            let mut rec = bin()
                .arg("recover")
                .arg(&b)
                .arg(&r)
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .expect("recover");
            std::thread::sleep(Duration::from_millis(next() % 50));
            let _ = rec.kill();
            let _ = rec.wait();
        }
    }
    assert_same(&a, &b);
    eprintln!("soak: {kills} kills survived in {attempts} starts");
}
