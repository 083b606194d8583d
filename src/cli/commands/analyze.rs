//! `workcell analyze`: blobs, recognised parts and warnings of one image.

use super::{capture, read, write};
use crate::api::{self, Error};
use crate::cli::Output;
use crate::config::Cell;
use std::path::PathBuf;

/// `workcell analyze`'s flags.
#[derive(clap::Args)]
pub(crate) struct AnalyzeArgs {
    image: PathBuf,
    #[arg(long, default_value = "calibration/cells/demo.toml")]
    cell: PathBuf,
    /// Write an overlay PNG (contours, centroids, principal axes, labels).
    #[arg(long)]
    overlay: Option<PathBuf>,
    /// Joint state at capture, degrees (prismatic in metres): places the plane of an eye-in-hand cell.
    #[arg(long, allow_hyphen_values = true)]
    current_deg: Option<String>,
}

pub(crate) fn exec(a: AnalyzeArgs) -> Result<Output, Error> {
    let cell = Cell::load(&a.cell)?;
    let capture = capture(&cell, a.current_deg)?;
    let camera_from_plane = cell.camera_from_plane(capture.as_deref())?;
    let decoded = crate::perception::decode(&cell, &read(&a.image)?)?;
    let mut found = crate::perception::analyze(&cell, &decoded.image, &camera_from_plane)?;
    found.warnings.splice(0..0, decoded.warnings);
    if let Some(path) = a.overlay.as_deref() {
        write(path, &crate::perception::overlay_png(&decoded.image, &found)?)?;
    }
    Output::answered(&api::AnalyzeAnswer::from(&found))
}
