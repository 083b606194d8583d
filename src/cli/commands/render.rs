//! `workcell render`: ground-truth scenes, images plus one JSON sidecar each.

use crate::api::Error;
use crate::cli::Output;
use serde_json::json;
use std::path::PathBuf;

/// `workcell render`'s flags.
#[derive(clap::Args)]
pub(crate) struct RenderArgs {
    #[arg(long)]
    scene: PathBuf,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Number of images with random placements (default: one image of the scene's objects).
    #[arg(long)]
    count: Option<usize>,
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

pub(crate) fn exec(a: RenderArgs) -> Result<Output, Error> {
    let written = crate::sim::scene_set::render_set(&a.scene, &a.out, a.count, a.seed)?;
    let images: Vec<String> = written.iter().map(|p| p.display().to_string()).collect();
    Output::answered(&json!({"images": images}))
}
