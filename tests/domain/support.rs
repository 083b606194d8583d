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

/// The `p` quantile of `v` (nearest rank; sorts `v`).
pub fn pct(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * p).round() as usize]
}
