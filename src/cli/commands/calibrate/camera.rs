//! `workcell calibrate camera`: intrinsics from a folder of images of a board.

use super::{board_spec, BoardArgs};
use crate::api::{self, Error};
use crate::cli::commands::read;
use crate::cli::Output;
use crate::error::ErrorCode;
use std::path::{Path, PathBuf};

/// `workcell calibrate camera`'s flags.
#[derive(clap::Args)]
pub(crate) struct CameraArgs {
    #[arg(long)]
    images: PathBuf,
    #[command(flatten)]
    board: BoardArgs,
    #[arg(long)]
    fix_aspect_ratio: bool,
    #[arg(long)]
    zero_tangent: bool,
    #[arg(long)]
    fix_k3: bool,
    #[arg(long)]
    rational: bool,
    /// Output OpenCV YAML (written atomically; a better existing calibration is kept unless --force).
    #[arg(long)]
    out: Option<PathBuf>,
    #[arg(long)]
    force: bool,
}

/// The folder's image files ([`crate::vision::image::IMAGE_EXTENSIONS`]), each (file name, bytes), in
/// name order.
fn views(images: &Path) -> Result<Vec<(String, Vec<u8>)>, Error> {
    let mut names: Vec<PathBuf> = std::fs::read_dir(images)
        .map_err(|e| Error::new(ErrorCode::BadArgument, format!("{}: {e}", images.display())))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| crate::vision::image::is_image_path(p))
        .collect();
    names.sort();
    let mut views = Vec::with_capacity(names.len());
    for p in names {
        let name = p
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        views.push((name, read(&p)?));
    }
    Ok(views)
}

pub(crate) fn exec(a: CameraArgs) -> Result<Output, Error> {
    let opts = crate::calibrate::camera::Options {
        fix_aspect_ratio: a.fix_aspect_ratio,
        zero_tangent: a.zero_tangent,
        fix_k3: a.fix_k3,
        rational: a.rational,
        outlier_factor: None,
    };
    let spec = board_spec(&a.board)?;
    spec.board()?;
    let views = views(&a.images)?;
    let max = crate::vision::image::DEFAULT_MAX_PIXELS;
    Output::answered(&api::calibrate_camera(
        views,
        &spec,
        &opts,
        max,
        a.out.as_deref(),
        a.force,
    )?)
}
