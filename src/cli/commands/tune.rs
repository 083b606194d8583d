//! `workcell tune`: the fastest tag-detector settings that still find every tag.

use super::read;
use crate::api::{self, Error};
use crate::cli::Output;
use crate::config::Cell;
use std::path::PathBuf;

/// `workcell tune`'s flags.
#[derive(clap::Args)]
pub(crate) struct TuneArgs {
    #[arg(required = true)]
    images: Vec<PathBuf>,
    #[arg(long, default_value = "calibration/cells/demo.toml")]
    cell: PathBuf,
    /// Largest corner difference (px) that still counts as the same corners.
    #[arg(long, default_value_t = 0.1)]
    corner_tolerance_px: f64,
}

pub(crate) fn exec(a: TuneArgs) -> Result<Output, Error> {
    let c = Cell::load(&a.cell)?;
    let mut decoded = Vec::with_capacity(a.images.len());
    for p in &a.images {
        let img = crate::vision::image::decode_checked(&read(p)?, c.vision.max_pixels)
            .map_err(|e| Error::new(e.code(), format!("{}: {e}", p.display())))?;
        decoded.push(img);
    }
    Output::answered(&api::tune(c, &decoded, a.corner_tolerance_px)?)
}
