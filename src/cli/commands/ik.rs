//! `workcell ik`: inverse kinematics, every solution ranked.

use crate::api::{self, Error};
use crate::cli::Output;
use crate::error::ErrorCode;
use crate::kinematics::Robot;
use serde_json::json;
use std::path::PathBuf;

/// `workcell ik`'s flags.
#[derive(clap::Args)]
pub(crate) struct IkArgs {
    #[arg(long)]
    robot: String,
    /// 4×4 row-major matrix in metres, as JSON: '[[...],[...],[...],[...]]'.
    #[arg(long, allow_hyphen_values = true)]
    matrix: String,
    /// Current joint state in degrees (prismatic in metres), for ranking.
    #[arg(long, allow_hyphen_values = true)]
    current_deg: Option<String>,
    /// Use the numeric solver even where a closed form exists.
    #[arg(long)]
    numeric: bool,
    #[arg(long, default_value = "calibration/robots")]
    robots_dir: PathBuf,
}

pub(crate) fn exec(a: IkArgs) -> Result<Output, Error> {
    let robot = Robot::resolve(&a.robot, &a.robots_dir)?;
    let rows: Vec<Vec<f64>> = serde_json::from_str(&a.matrix).map_err(|e| {
        Error::new(
            ErrorCode::BadMatrix,
            format!("--matrix is not a JSON array of 4 rows of 4 numbers: {e}"),
        )
    })?;
    let target = crate::geometry::frames::Transform::from_nested(&rows)
        .map_err(|e| Error::new(ErrorCode::BadMatrix, e.to_string()))?;
    let current = a
        .current_deg
        .as_deref()
        .map(|c| Ok::<_, Error>(robot.joints_from_user(&api::number_list(c, "--current-deg")?)))
        .transpose()?;
    match api::ik_of(&robot, &target, current.as_deref(), a.numeric) {
        Ok(answer) => Output::answered(&answer),
        // No solution for a valid pose: the reason on stdout, exit 1.
        Err(e) if e.code == ErrorCode::Unreachable => Output::unanswered(
            &json!({"error": {"code": e.code.as_str(), "message": e.message, "details": e.details}}),
        ),
        Err(e) => Err(e),
    }
}
