//! `workcell calibrate hand-eye`: hand-eye from a JSON sample file.

use crate::api::{self, Error};
use crate::cli::commands::read;
use crate::cli::Output;
use crate::error::ErrorCode;
use std::path::PathBuf;

/// `workcell calibrate hand-eye`'s flags.
#[derive(clap::Args)]
pub(crate) struct HandEyeArgs {
    #[arg(long)]
    samples: PathBuf,
    #[arg(long)]
    mode: String,
    #[arg(long)]
    out: Option<PathBuf>,
    #[arg(long, default_value = "calibration/robots")]
    robots_dir: PathBuf,
    /// The camera file (OpenCV YAML) for samples that carry image points: they are then refined
    /// on their reprojection error.
    #[arg(long)]
    camera: Option<PathBuf>,
}

pub(crate) fn exec(a: HandEyeArgs) -> Result<Output, Error> {
    let mode = api::hand_eye_mode(&a.mode)?;
    let camera = a
        .camera
        .as_deref()
        .map(crate::geometry::camera::CameraModel::load_yaml)
        .transpose()
        .map_err(|e| Error::new(ErrorCode::BadArgument, e.to_string()))?;
    let samples = &a.samples;
    let file: crate::calibrate::hand_eye::SampleFile = serde_json::from_slice(&read(samples)?)
        .map_err(|e| Error::new(ErrorCode::BadInput, format!("{}: {e}", samples.display())))?;
    let answer = api::hand_eye(mode, &file, &a.robots_dir, None, camera.as_ref())?;
    if let Some(path) = a.out.as_deref() {
        let text = serde_json::to_string_pretty(&answer)?;
        crate::calibrate::file::write_atomic(path, text.as_bytes())
            .map_err(|e| Error::new(ErrorCode::BadArgument, format!("{}: {e}", path.display())))?;
    }
    Output::answered(&answer)
}
