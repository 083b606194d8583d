//! `workcell grip`: the fuzzy gripper command for a part.

use crate::api::{self, Error};
use crate::cli::Output;
use crate::error::ErrorCode;
use serde_json::json;
use std::path::PathBuf;

/// `workcell grip`'s flags.
#[derive(clap::Args)]
pub(crate) struct GripArgs {
    #[arg(long, allow_hyphen_values = true)]
    width_m: f64,
    #[arg(long, allow_hyphen_values = true)]
    mass_kg: f64,
    #[arg(long, allow_hyphen_values = true)]
    fragility: f64,
    #[arg(long, allow_hyphen_values = true)]
    confidence: f64,
    #[arg(long, default_value = "calibration/gripper.toml")]
    gripper: PathBuf,
}

pub(crate) fn exec(a: GripArgs) -> Result<Output, Error> {
    let g = crate::fuzzy::gripper::Gripper::load(&a.gripper)?;
    let r = api::GripRequest {
        width_m: a.width_m,
        mass_kg: a.mass_kg,
        fragility: a.fragility,
        confidence: a.confidence,
    };
    match api::grip_with(&g, &r) {
        Ok(answer) => Output::answered(&answer),
        Err(e) if e.code == ErrorCode::PartTooWide => {
            Output::unanswered(&json!({"error": {"code": e.code.as_str(), "message": e.message}}))
        }
        Err(e) => Err(e),
    }
}
