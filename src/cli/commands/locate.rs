//! `workcell locate`: tags, tag bundles and parts in an image, with the cell's camera and tag
//! settings overridden by flags.

use super::{capture, read};
use crate::api::{self, Error};
use crate::cli::Output;
use crate::config::Cell;
use crate::error::ErrorCode;
use std::path::PathBuf;

/// `workcell locate`'s flags.
#[derive(clap::Args)]
pub(crate) struct LocateArgs {
    image: PathBuf,
    #[arg(long, default_value = "calibration/cells/demo.toml")]
    cell: PathBuf,
    /// Override the cell's camera (OpenCV YAML).
    #[arg(long)]
    camera: Option<PathBuf>,
    /// Override the cell's tag family.
    #[arg(long)]
    family: Option<String>,
    /// Override the cell's tag sizes: this size for every id (m).
    #[arg(long)]
    tag_size_m: Option<f64>,
    /// Joint state at capture, degrees (prismatic in metres): places the plane of an eye-in-hand cell.
    #[arg(long, allow_hyphen_values = true)]
    current_deg: Option<String>,
}

/// The cell with the flags' overrides of its camera and tag settings.
fn overridden(a: &LocateArgs) -> Result<Cell, Error> {
    let mut cell = Cell::load(&a.cell)?;
    if let Some(c) = a.camera.as_deref() {
        cell.camera = crate::geometry::camera::CameraModel::load_yaml(c)
            .map_err(|e| Error::new(ErrorCode::BadConfig, e.to_string()))?;
    }
    if let Some(f) = a.family.as_deref() {
        cell.tags.detector.family = crate::vision::TagFamily::parse(f)?;
    }
    if let Some(s) = a.tag_size_m {
        if !(s.is_finite() && s > 0.0) {
            return Err(Error::new(
                ErrorCode::BadArgument,
                format!("--tag-size-m must be > 0, got {s}"),
            ));
        }
        cell.tags.sizes.clear();
        cell.tags.default_size_m = Some(s);
    }
    Ok(cell)
}

pub(crate) fn exec(a: LocateArgs) -> Result<Output, Error> {
    let cell = overridden(&a)?;
    let mut det = crate::vision::TagDetector::new(&cell.tags.detector)?;
    let capture = capture(&cell, a.current_deg)?;
    let located = crate::perception::locate_encoded(&cell, &mut det, &read(&a.image)?, capture.as_deref())?;
    Output::answered(&api::LocateAnswer::from(&located))
}
