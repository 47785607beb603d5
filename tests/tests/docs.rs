//! Every command the user docs show runs as written, so the docs cannot rot.
//!
//! A command is a line `$ …` inside a ```console block of README.md or docs/*.md. The blocks of
//! one file run in order, in one scratch folder (so a walk-through's later commands see the
//! files of the earlier ones), with the workspace's binaries first on PATH and the project's
//! `pipelines/` and `examples/` linked in. A command that would be long carries
//! `# test: ARGS`: the test appends ARGS (a smaller N, `--quick`, `--dry-run`) and says so.

use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(PathBuf::from)
        .unwrap_or_default()
}

/// The commands of a Markdown file, in order: (line number, command with test arguments).
pub fn commands(text: &str) -> Vec<(usize, String)> {
    let mut out = Vec::new();
    let mut inside = false;
    for (k, line) in text.lines().enumerate() {
        let t = line.trim_start();
        if t.starts_with("```") {
            inside = !inside && t.trim_start_matches('`').trim() == "console";
            continue;
        }
        if let (true, Some(cmd)) = (inside, t.strip_prefix("$ ")) {
            let cmd = match cmd.split_once("# test:") {
                Some((c, extra)) => format!("{} {}", c.trim_end(), extra.trim()),
                None => cmd.to_string(),
            };
            out.push((k + 1, cmd));
        }
    }
    out
}

#[test]
fn the_parser_finds_console_commands_only() {
    let md = "text\n```console\n$ softjam-sim run --n 8  # test: --steps 2\nout\n```\n```\n$ not this\n```\n";
    assert_eq!(
        commands(md),
        vec![(3, "softjam-sim run --n 8 --steps 2".to_string())]
    );
}

#[test]
fn every_documented_command_runs() {
    let root = root();
    let bin_dir = softjam_tests::binary("softjam-sim")
        .parent()
        .map(PathBuf::from)
        .unwrap_or_default();
    let path = format!(
        "{}:{}",
        bin_dir.display(),
        std::env::var("PATH").unwrap_or_default()
    );
    let mut files = vec![root.join("README.md")];
    let mut docs: Vec<PathBuf> = std::fs::read_dir(root.join("docs"))
        .expect("docs/")
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "md"))
        .collect();
    docs.sort();
    files.extend(docs);
    let mut ran = 0;
    for file in files {
        let text = std::fs::read_to_string(&file).expect("readable");
        let name = file.file_stem().and_then(|s| s.to_str()).unwrap_or("doc");
        let dir = softjam_tests::temp_dir(&format!("docs-{name}"));
        for sub in ["pipelines", "examples"] {
            let link = dir.join(sub);
            if !link.exists() {
                std::os::unix::fs::symlink(root.join(sub), &link).expect("link");
            }
        }
        for (line, cmd) in commands(&text) {
            eprintln!("{}:{line}: {cmd}", file.display());
            let o = Command::new("sh")
                .arg("-c")
                .arg(&cmd)
                .current_dir(&dir)
                .env("PATH", &path)
                .output()
                .expect("sh runs");
            assert!(
                o.status.success(),
                "{}:{line}: `{cmd}` failed:\n{}\n{}",
                file.display(),
                String::from_utf8_lossy(&o.stdout),
                String::from_utf8_lossy(&o.stderr)
            );
            ran += 1;
        }
    }
    assert!(ran >= 6, "only {ran} documented commands found");
}
