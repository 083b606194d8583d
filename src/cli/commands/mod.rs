//! One file per command (as cargo's `src/bin/cargo/commands/`): each defines its flags
//! (`#[derive(clap::Args)]`, or a `Subcommand` enum for a group) and an `exec` that reads the files
//! the command names, calls one library function and returns the answer to print. The helpers they
//! share are here.

use crate::api::{self, Error};
use crate::config::Cell;
use crate::error::ErrorCode;
use std::path::Path;

pub(super) mod analyze;
pub(super) mod batch;
pub(super) mod calibrate;
pub(super) mod cell;
pub(super) mod fk;
pub(super) mod fuzzy;
pub(super) mod grip;
pub(super) mod ik;
pub(super) mod journal;
pub(super) mod locate;
pub(super) mod pick;
pub(super) mod render;
pub(super) mod serve;
pub(super) mod tune;

/// The file's bytes, or 400-class `BAD_ARGUMENT` naming it.
fn read(path: &Path) -> Result<Vec<u8>, Error> {
    std::fs::read(path).map_err(|e| Error::new(ErrorCode::BadArgument, format!("{}: {e}", path.display())))
}

fn write(path: &Path, bytes: &[u8]) -> Result<(), Error> {
    std::fs::write(path, bytes)
        .map_err(|e| Error::new(ErrorCode::BadArgument, format!("{}: {e}", path.display())))
}

/// The joint state at capture (internal units) from `--current-deg`.
fn capture(cell: &Cell, current_deg: Option<String>) -> Result<Option<Vec<f64>>, Error> {
    let fields = api::PickFields {
        current_deg: current_deg.map(serde_json::Value::String),
        target: None,
        camera: None,
        overlay: None,
    };
    Ok(api::pick_request(cell, &fields)?.current)
}
