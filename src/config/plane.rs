//! The work plane, stored where it is fixed: in the camera frame when the camera does not move
//! relative to the table (eye-to-hand, vision-only cells), in the robot base when the camera rides on
//! the flange (eye-in-hand). Seen from an eye-in-hand camera the plane depends on the joint state at
//! capture: `camera_from_plane = (base_from_flange(q) · flange_from_camera)⁻¹ · base_from_plane`.

use super::raw::RawCell;
use super::{CellError, KeyErr, Mounting, RobotCell};
use crate::error::ErrorCode;
use crate::geometry::frames::{Base, Camera, Plane, Transform};

/// Where the work plane is fixed.
#[derive(Debug, Clone, Copy)]
pub enum WorkPlane {
    /// Fixed in the camera frame (the camera does not move relative to the table).
    InCamera(Transform<Camera, Plane>),
    /// Fixed in the robot base (the camera moves with the flange).
    InBase(Transform<Base, Plane>),
    /// None given: a vision-only cell that only locates tags (parts cannot be measured).
    Unset,
}

/// Why the plane could not be placed for an image.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlaneError {
    #[error("an eye-in-hand cell needs the joint state at capture (current_deg) to place the work plane")]
    CaptureRequired,
    #[error("the cell has no robot side, so the camera has no pose in a robot base")]
    NoRobot,
    #[error("the cell has no work plane (camera_from_plane), so parts cannot be measured on it")]
    NoPlane,
    #[error(transparent)]
    Kinematics(#[from] crate::kinematics::KinError),
}

impl PlaneError {
    pub fn code(&self) -> ErrorCode {
        match self {
            PlaneError::CaptureRequired => ErrorCode::CurrentRequired,
            PlaneError::NoRobot | PlaneError::NoPlane => ErrorCode::NotConfigured,
            PlaneError::Kinematics(e) => e.code(),
        }
    }
}

/// `camera_from_plane` and `base_from_plane` of an eye-to-hand cell agree when they place the plane
/// origin this close (m) …
pub const PLANE_AGREE_M: f64 = 1e-4;
/// … and its axes this close (rad).
pub const PLANE_AGREE_RAD: f64 = 2e-4;

fn parse<D: crate::geometry::frames::Frame>(
    rows: &Option<Vec<Vec<f64>>>,
    key: &str,
    at: &KeyErr,
) -> Result<Option<Transform<D, Plane>>, CellError> {
    rows.as_ref()
        .map(|r| Transform::from_nested(r).map_err(|e| at.err(key, e.to_string())))
        .transpose()
}

/// The cell's work plane from `camera_from_plane` and/or `base_from_plane`, by the mounting.
pub(super) fn work_plane(
    raw: &RawCell,
    robot: Option<&RobotCell>,
    at: &KeyErr,
) -> Result<WorkPlane, CellError> {
    let in_camera: Option<Transform<Camera, Plane>> = parse(&raw.camera_from_plane, "camera_from_plane", at)?;
    let in_base: Option<Transform<Base, Plane>> = parse(&raw.base_from_plane, "base_from_plane", at)?;
    if let Some(t) = &in_camera {
        if t.translation().z <= 0.0 {
            return Err(at.err(
                "camera_from_plane",
                "the plane origin must be in front of the camera (z > 0); is this plane_from_camera?".into(),
            ));
        }
    }
    let mounting = robot.map(|r| r.mounting);
    match (mounting, in_camera, in_base) {
        (None, Some(c), None) => Ok(WorkPlane::InCamera(c)),
        // A vision-only cell without parts may leave the plane out (it only locates tags).
        (None, None, None) if raw.parts.is_none() => Ok(WorkPlane::Unset),
        (None, _, Some(_)) => Err(at.err(
            "base_from_plane",
            "a plane in the robot base needs the robot side (robot, mounting)".into(),
        )),
        (Some(Mounting::EyeToHand { .. }), Some(c), None) => Ok(WorkPlane::InCamera(c)),
        (Some(Mounting::EyeToHand { base_from_camera }), c, Some(b)) => {
            let derived = base_from_camera.inverse() * b;
            if let Some(c) = c {
                let (dp, dr) = c.distance_to(&derived);
                if dp > PLANE_AGREE_M || dr > PLANE_AGREE_RAD {
                    return Err(at.err(
                        "base_from_plane",
                        format!(
                            "disagrees with camera_from_plane through mounting.base_from_camera by {:.3} mm, {:.4}°",
                            dp * 1e3,
                            dr.to_degrees()
                        ),
                    ));
                }
                return Ok(WorkPlane::InCamera(c));
            }
            if derived.translation().z <= 0.0 {
                return Err(at.err("base_from_plane", "puts the plane behind the camera".into()));
            }
            Ok(WorkPlane::InCamera(derived))
        }
        (Some(Mounting::EyeInHand { .. }), None, Some(b)) => Ok(WorkPlane::InBase(b)),
        (Some(Mounting::EyeInHand { .. }), Some(_), _) => Err(at.err(
            "camera_from_plane",
            "an eye-in-hand camera moves with the robot, so the plane is not fixed in the camera frame: \
             give base_from_plane (`workcell calibrate plane --current-deg …` prints it)"
                .into(),
        )),
        (_, None, None) => Err(at.err(
            "camera_from_plane",
            "required (or base_from_plane for a cell with a robot)".into(),
        )),
    }
}

/// The plane's covariance key that matches where the plane is fixed (the other one is refused).
pub(super) fn plane_covariance(
    raw: &RawCell,
    plane: &WorkPlane,
    at: &KeyErr,
) -> Result<Option<nalgebra::Matrix3<f64>>, CellError> {
    let (used, other) = match plane {
        WorkPlane::InCamera(_) => ("camera_from_plane_covariance", "base_from_plane_covariance"),
        WorkPlane::InBase(_) => ("base_from_plane_covariance", "camera_from_plane_covariance"),
        WorkPlane::Unset => ("", "camera_from_plane_covariance"),
    };
    let (mine, theirs) = match plane {
        WorkPlane::InBase(_) => (&raw.base_from_plane_covariance, &raw.camera_from_plane_covariance),
        _ => (&raw.camera_from_plane_covariance, &raw.base_from_plane_covariance),
    };
    if theirs.is_some() || (matches!(plane, WorkPlane::Unset) && mine.is_some()) {
        return Err(at.err(
            other,
            format!(
                "this cell's plane is not fixed there; use `{}`",
                if used.is_empty() { "(no plane)" } else { used }
            ),
        ));
    }
    mine.as_ref()
        .map(|rows| super::uncertainty::plane(rows, used, at))
        .transpose()
}
