//! `workcell pick`: plan a pick from one image.

use super::read;
use crate::api::{self, Error};
use crate::cli::Output;
use crate::config::Cell;
use std::path::PathBuf;

/// `workcell pick`'s flags.
#[derive(clap::Args)]
pub(crate) struct PickArgs {
    image: PathBuf,
    #[arg(long, default_value = "calibration/cells/demo.toml")]
    cell: PathBuf,
    #[arg(long, allow_hyphen_values = true)]
    current_deg: Option<String>,
    /// `tag:ID` or a part name; default: the most confident reachable target.
    #[arg(long)]
    target: Option<String>,
}

pub(crate) fn exec(a: PickArgs) -> Result<Output, Error> {
    let cell = Cell::load(&a.cell)?;
    let fields = api::PickFields {
        current_deg: a.current_deg.map(serde_json::Value::String),
        target: a.target,
        camera: None,
        overlay: None,
    };
    let mut det = crate::vision::TagDetector::new(&cell.tags.detector)?;
    let plan = api::picking::plan(&cell, &mut det, &read(&a.image)?, &fields)?;
    let answer = api::PickAnswer::new(&plan, &cell);
    if plan.status == crate::pick::Status::Ok {
        Output::answered(&answer)
    } else {
        Output::unanswered(&answer)
    }
}
