//! Helpers of the end-to-end tests: where the built binaries are.

use std::path::PathBuf;

/// A binary of the workspace, built into the same target directory as this test
/// (`cargo test --workspace` builds every binary before running any test).
pub fn binary(name: &str) -> PathBuf {
    let exe = std::env::current_exe().unwrap_or_default();
    // target/<profile>/deps/<test>-<hash> → target/<profile>/<name>
    let dir = exe
        .parent()
        .and_then(|d| d.parent())
        .map(PathBuf::from)
        .unwrap_or_default();
    let p = dir.join(name);
    assert!(
        p.exists(),
        "{} is not built: run `cargo build --release --workspace --bins` first",
        p.display()
    );
    p
}

pub fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("softjam-e2e-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap_or_else(|e| panic!("cannot create {}: {e}", d.display()));
    d
}

/// The client program named by environment variable `var` (set by `scripts/test`), or `None`
/// after saying on stderr that the test is skipped and why (`how`: how the variable gets set).
pub fn client(var: &str, how: &str) -> Option<std::ffi::OsString> {
    let v = std::env::var_os(var);
    if v.is_none() {
        skip(&format!("{var} is not set ({how})"));
    }
    v
}

/// Says on stderr that the calling test is skipped and why, and appends the line to the file
/// named by SOFTJAM_SKIPPED (set by scripts/test), so the summary counts it as skipped, not
/// passed.
pub fn skip(why: &str) {
    let test = std::thread::current()
        .name()
        .unwrap_or("a test")
        .to_string();
    let line = format!("skipped: {test}: {why}");
    eprintln!("{line}");
    if let Some(p) = std::env::var_os("SOFTJAM_SKIPPED") {
        use std::io::Write;
        if let Ok(mut f) = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(p)
        {
            let _ = writeln!(f, "{line}");
        }
    }
}

/// Rerun's command line, from the project venv (`SOFTJAM_RERUN`).
pub fn rerun() -> Option<std::ffi::OsString> {
    client(
        "SOFTJAM_RERUN",
        "scripts/test installs rerun-sdk into its venv and sets it",
    )
}
