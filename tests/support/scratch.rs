//! Scratch copies of the repository's calibration/ for tests that edit or write cell files.

use std::path::{Path, PathBuf};

/// Copies `from` into `to`, recursively.
pub fn copy_tree(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let dst = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_tree(&e.path(), &dst);
        } else {
            std::fs::copy(e.path(), dst).unwrap();
        }
    }
}

/// calibration/ copied to a temporary directory of its own, named by `prefix` and `tag`, so a
/// calibration write or an edited file cannot touch the repository.
pub fn calibration_copy(prefix: &str, tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("workcell_{prefix}_{tag}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    copy_tree(&crate::repo_root().join("calibration"), &dir);
    dir
}
