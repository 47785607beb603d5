//! Helpers shared by the pipeline tests.

use std::path::{Path, PathBuf};

/// Every file under `root`/tables and `root`/figures, relative to `root`, sorted.
pub fn files(root: &Path) -> Vec<PathBuf> {
    let mut v = Vec::new();
    for sub in ["tables", "figures"] {
        let mut stack = vec![root.join(sub)];
        while let Some(d) = stack.pop() {
            for e in std::fs::read_dir(&d).expect("dir").flatten() {
                let p = e.path();
                if p.is_dir() {
                    stack.push(p);
                } else {
                    v.push(p.strip_prefix(root).expect("inside").to_path_buf());
                }
            }
        }
    }
    v.sort();
    v
}
