//! Real full disks: small tmpfs file systems mounted by the test (as root; skipped, and
//! counted so, otherwise). A run that fills its disk fails naming it and leaves a recording
//! that recovers; an analysis onto a full disk fails with a message, not a panic; a pipeline
//! on a full disk fails without a cache entry that looks complete, and once space is freed
//! its rerun equals a clean run byte for byte.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// A tmpfs mounted at `dir` for the life of the value.
struct Tmpfs(PathBuf);

impl Tmpfs {
    fn mount(dir: &Path, size: &str) -> Option<Self> {
        std::fs::create_dir_all(dir).ok()?;
        let ok = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(dir)
            .output()
            .is_ok_and(|o| o.status.success());
        ok.then(|| Self(dir.to_path_buf()))
    }

    fn resize(&self, size: &str) {
        let o = Command::new("mount")
            .args(["-o", &format!("remount,size={size}")])
            .arg(&self.0)
            .output()
            .expect("remount");
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

fn exe(name: &str) -> Command {
    Command::new(match name {
        "sim" => env!("CARGO_BIN_EXE_softjam-sim"),
        "analyze" => env!("CARGO_BIN_EXE_softjam-analyze"),
        _ => env!("CARGO_BIN_EXE_softjam-pipeline"),
    })
}

fn pipeline(file: &Path, out: &Path) -> Output {
    exe("pipeline")
        .arg("run")
        .arg(file)
        .arg("--out")
        .arg(out)
        .output()
        .expect("pipeline")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn mount_or_skip(dir: &Path, size: &str) -> Option<Tmpfs> {
    let m = Tmpfs::mount(dir, size);
    if m.is_none() {
        softjam_tests::skip("cannot mount a tmpfs here (needs root)");
    }
    m
}

#[test]
fn a_full_disk_fails_clearly_and_loses_nothing() {
    let d = std::env::temp_dir().join(format!("softjam-disk-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("dir");
    let Some(small) = mount_or_skip(&d.join("small"), "3m") else {
        return;
    };
    // A run onto 3 MB: a clear error naming the file, and a recording that recovers.
    let rec = small.0.join("run.mcap");
    let o = exe("sim")
        .args(["run", "--quiet", "--n", "65536", "--t-end", "50", "--out"])
        .arg(&rec)
        .output()
        .expect("run");
    let e = stderr(&o);
    assert!(
        !o.status.success()
            && e.contains("No space left on device")
            && e.contains(&rec.display().to_string())
            && !e.contains("panicked"),
        "{e}"
    );
    let recovered = d.join("recovered.mcap");
    let o = exe("sim")
        .arg("recover")
        .arg(&rec)
        .arg(&recovered)
        .output()
        .expect("recover");
    assert!(o.status.success(), "{}", stderr(&o));
    let r = softjam_record::Replay::open(&recovered).expect("recovered");
    assert!(r.is_finished() && r.header().n == 65536);
    std::fs::remove_file(&rec).expect("free the space");

    // An analysis whose tables do not fit.
    let good = d.join("good.mcap");
    let o = exe("sim")
        .args(["run", "--quiet", "--n", "4096", "--t-end", "100", "--out"])
        .arg(&good)
        .output()
        .expect("run");
    assert!(o.status.success(), "{}", stderr(&o));
    std::fs::write(small.0.join("filler"), vec![0u8; 3 << 20]).ok();
    let o = exe("analyze")
        .arg("fields")
        .arg(&good)
        .arg("--out")
        .arg(small.0.join("fields"))
        .output()
        .expect("analyze");
    let e = stderr(&o);
    assert!(!o.status.success() && !e.contains("panicked"), "{e}");
    assert!(e.contains("No space left on device"), "{e}");
    std::fs::remove_file(small.0.join("filler")).ok();

    // A pipeline on a disk too small for it, then with room: the same bytes as a clean run.
    let file = d.join("p.toml");
    std::fs::write(
        &file,
        "version = 1\nname = \"t\"\n[run]\nn = 2048\nt_end = 100.0\n[run.frames]\nper_decade = 3\n\
         [sweep]\nphi = [0.85, 0.95]\n[[analysis]]\nkind = \"decay\"\n[[analysis]]\nkind = \"fields\"\n\
         [[figure]]\nname = \"decay\"\nkind = \"decay\"\n",
    )
    .expect("write");
    let clean = d.join("clean");
    let o = pipeline(&file, &clean);
    assert!(o.status.success(), "{}", stderr(&o));
    small.resize("1m");
    let out = small.0.join("out");
    let o = pipeline(&file, &out);
    let e = stderr(&o);
    assert!(!o.status.success() && !e.contains("panicked"), "{e}");
    small.resize("64m");
    let o = pipeline(&file, &out);
    assert!(o.status.success(), "{}", stderr(&o));
    for rel in common::files(&clean) {
        let a = std::fs::read(clean.join(&rel)).expect("clean");
        let b = std::fs::read(out.join(&rel)).unwrap_or_else(|_| panic!("{rel:?} missing"));
        assert!(a == b, "{rel:?} differs after the disk filled");
    }
}
