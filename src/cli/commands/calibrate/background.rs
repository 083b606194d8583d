//! `workcell calibrate background`: the empty table's reference image, the mean of several frames.

use crate::api::{self, Error};
use crate::cli::commands::read;
use crate::cli::Output;
use crate::error::ErrorCode;
use std::path::PathBuf;

/// `workcell calibrate background`'s flags.
#[derive(clap::Args)]
pub(crate) struct BackgroundArgs {
    /// Frames of the empty table (same camera, same light).
    #[arg(required = true)]
    images: Vec<PathBuf>,
    /// The PNG to write (atomically); without it the report only.
    #[arg(long)]
    out: Option<PathBuf>,
}

pub(crate) fn exec(a: BackgroundArgs) -> Result<Output, Error> {
    let mut frames = Vec::with_capacity(a.images.len());
    for p in &a.images {
        frames.push((p.display().to_string(), read(p)?));
    }
    let (png, mut answer) = api::background(&frames, crate::vision::image::DEFAULT_MAX_PIXELS)?;
    if let Some(out) = a.out.as_deref() {
        crate::calibrate::file::write_atomic(out, &png)
            .map_err(|e| Error::new(ErrorCode::BadArgument, format!("{}: {e}", out.display())))?;
        answer.written = Some(out.display().to_string());
    }
    Output::answered(&answer)
}
