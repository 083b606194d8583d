//! `workcell calibrate plane`: the work plane from one image of a board on the work surface.

use super::{board_spec, BoardArgs};
use crate::api::{self, Error};
use crate::cli::commands::{capture, read};
use crate::cli::Output;
use crate::config::Cell;
use std::path::PathBuf;

/// `workcell calibrate plane`'s flags.
#[derive(clap::Args)]
pub(crate) struct PlaneArgs {
    image: PathBuf,
    #[arg(long, default_value = "calibration/cells/demo.toml")]
    cell: PathBuf,
    /// Joint state at capture, degrees (prismatic in metres); required for eye-in-hand cells.
    #[arg(long, allow_hyphen_values = true)]
    current_deg: Option<String>,
    #[command(flatten)]
    board: BoardArgs,
}

pub(crate) fn exec(a: PlaneArgs) -> Result<Output, Error> {
    let spec = board_spec(&a.board)?;
    let cell = Cell::load(&a.cell)?;
    let capture = capture(&cell, a.current_deg)?;
    Output::answered(&api::calibrate_plane(
        &cell,
        &spec,
        &read(&a.image)?,
        capture.as_deref(),
    )?)
}
