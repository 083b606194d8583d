//! Helpers shared by this binary's modules (those shared with other binaries are in the
//! `workcell_test_support` crate, tests/support/).

use std::path::PathBuf;
use workcell::config::Cell;

/// The repository's root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The demo cell, `calibration/cells/demo.toml`.
pub fn demo_cell() -> Cell {
    Cell::load(&root().join("calibration/cells/demo.toml")).unwrap()
}

/// The demo image (tag 5 on the plate, a bracket and a washer), PNG bytes.
pub fn demo_png() -> Vec<u8> {
    std::fs::read(root().join("images/demo/scene_1_0000.png")).unwrap()
}
