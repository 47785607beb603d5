//! `softjam-pipeline`: runs what is missing and nothing else, and reproduces tables exactly.

mod common;

use common::files;
use std::path::{Path, PathBuf};
use std::process::Command;

fn pipeline(file: &Path, out: &Path) -> String {
    let o = Command::new(env!("CARGO_BIN_EXE_softjam-pipeline"))
        .arg("run")
        .arg(file)
        .arg("--out")
        .arg(out)
        .output()
        .expect("runs");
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
