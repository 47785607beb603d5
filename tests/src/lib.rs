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
        eprintln!("skipped: {var} is not set ({how})");
    }
    v
}

/// Rerun's command line, from the project venv (`SOFTJAM_RERUN`).
pub fn rerun() -> Option<std::ffi::OsString> {
    client(
        "SOFTJAM_RERUN",
        "scripts/test installs rerun-sdk into its venv and sets it",
    )
}
