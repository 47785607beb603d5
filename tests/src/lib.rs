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
