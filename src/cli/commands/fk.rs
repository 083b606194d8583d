//! `workcell fk`: forward kinematics.

use crate::api::{self, Error};
use crate::cli::Output;
use crate::kinematics::Robot;
use std::path::PathBuf;

/// `workcell fk`'s flags.
#[derive(clap::Args)]
pub(crate) struct FkArgs {
    /// Shipped robot name (calibration/robots/NAME.toml) or a path to a robot file.
    #[arg(long)]
    robot: String,
    /// Joint values in degrees (prismatic joints in metres), comma-separated.
    #[arg(long, allow_hyphen_values = true, conflicts_with = "joints_rad")]
    joints_deg: Option<String>,
    /// Joint values in radians (prismatic joints in metres), comma-separated.
    #[arg(long, allow_hyphen_values = true)]
    joints_rad: Option<String>,
    /// Folder of shipped robot files.
    #[arg(long, default_value = "calibration/robots")]
    robots_dir: PathBuf,
}

pub(crate) fn exec(a: FkArgs) -> Result<Output, Error> {
    let robot = Robot::resolve(&a.robot, &a.robots_dir)?;
    let deg = a
        .joints_deg
        .as_deref()
        .map(|d| api::number_list(d, "--joints-deg"))
        .transpose()?;
    let rad = a
        .joints_rad
        .as_deref()
        .map(|r| api::number_list(r, "--joints-rad"))
        .transpose()?;
    let q = api::fk_joints(&robot, deg.as_deref(), rad.as_deref())?;
    Output::answered(&api::fk_of(&robot, &q)?)
}
