//! Helpers shared by more than one test or bench binary: `views` (tests/domain's calibration,
//! tests/cli's console), `scratch` (tests/service, tests/cli, the load bench), `postgres` and
//! `adversarial` (tests/service, the load bench). A dev-dependency of `workcell`; the helpers of one
//! binary only are in that binary's own `support` module.

use std::path::Path;

pub mod adversarial;
pub mod postgres;
pub mod scratch;
pub mod views;

/// The repository's root (this crate is its `tests/support/`), where the helpers read their data.
pub fn repo_root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .ancestors()
        .nth(2)
        .expect("tests/support/ inside the repository")
}
