//! Wire types of `/v1/pick` (and `workcell pick`): the plan with every frame in matrix, quaternion
//! and the cell's vendor format, the ranked joint solutions, the gripper command and the timings.

use super::motion::{GripAnswer, IkSolution};
use super::perception::StageTimings;
use super::pose::FramePose;
use crate::error::ErrorCode;
use crate::geometry::frames::VendorFormat;
use crate::pick::{PickPlan, Status};
use serde::Serialize;

/// The wire string of a plan status.
pub fn status_name(s: Status) -> &'static str {
    match s {
        Status::Ok => "OK",
        other => refusal_code(other).map(ErrorCode::as_str).unwrap_or("OK"),
    }
}

/// The error code of a plan that has no usable joint target; None for `OK`.
pub fn refusal_code(s: Status) -> Option<ErrorCode> {
    Some(match s {
        Status::Ok => return None,
        Status::NoTarget => ErrorCode::NoTarget,
        Status::UnknownTarget => ErrorCode::UnknownTarget,
        Status::OutsideWorkspace => ErrorCode::OutsideWorkspace,
        Status::Unreachable => ErrorCode::Unreachable,
        Status::OutsideJointLimits => ErrorCode::OutsideJointLimits,
        Status::TooUncertain => ErrorCode::TooUncertain,
        Status::AmbiguousPose => ErrorCode::AmbiguousPose,
        Status::DamagedImage => ErrorCode::DamagedImage,
        Status::TouchingParts => ErrorCode::TouchingParts,
    })
}

/// One candidate target.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Target {
    /// `part` or `tag`.
    pub kind: &'static str,
    /// `part_moments`, `tag_and_silhouette`, `tag_on_plane` or `tag_ippe`.
    pub method: &'static str,
    pub name: String,
    pub tag_id: Option<usize>,
    pub confidence: f64,
    pub status: &'static str,
    pub reason: Option<String>,
}

impl From<&crate::pick::TargetOut> for Target {
    fn from(t: &crate::pick::TargetOut) -> Self {
        Target {
            kind: t.kind().as_str(),
            method: t.method().as_str(),
            name: t.name.clone(),
            tag_id: t.tag_id,
            confidence: t.confidence,
            status: status_name(t.status),
            reason: t.reason.clone(),
        }
    }
}

/// Joint targets of one hand pose: the chosen solution and every ranked solution.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct JointTarget {
    pub joints_rad: Vec<f64>,
    /// Revolute joints in degrees, prismatic joints in metres.
    pub joints_deg: Vec<f64>,
    pub solutions: Vec<IkSolution>,
}

impl From<&crate::pick::JointTarget> for JointTarget {
    fn from(j: &crate::pick::JointTarget) -> Self {
        JointTarget {
            joints_rad: j.joints_rad.clone(),
            joints_deg: j.joints_deg.clone(),
            solutions: j.solutions.iter().map(IkSolution::from).collect(),
        }
    }
}

/// Every frame on the way to the hand pose.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Frames {
    pub camera_from_object: FramePose,
    pub base_from_object: FramePose,
    pub world_from_object: FramePose,
    pub base_from_tcp_grasp: FramePose,
    pub base_from_flange_grasp: FramePose,
    pub base_from_flange_pregrasp: FramePose,
}

impl Frames {
    fn new(f: &crate::pick::Frames, v: VendorFormat) -> Self {
        Frames {
            camera_from_object: FramePose::of(&f.camera_from_object, v),
            base_from_object: FramePose::of(&f.base_from_object, v),
            world_from_object: FramePose::of(&f.world_from_object, v),
            base_from_tcp_grasp: FramePose::of(&f.base_from_tcp_grasp, v),
            base_from_flange_grasp: FramePose::of(&f.base_from_flange_grasp, v),
            base_from_flange_pregrasp: FramePose::of(&f.base_from_flange_pregrasp, v),
        }
    }
}

/// One term of the σ budget.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SigmaTerm {
    pub position_sigma_m: f64,
    pub rotation_sigma_rad: f64,
    /// Whether the cell's files state this term (false: not stated, counted as zero).
    pub stated: bool,
}

impl From<&crate::pick::uncertainty::Term> for SigmaTerm {
    fn from(t: &crate::pick::uncertainty::Term) -> Self {
        SigmaTerm {
            position_sigma_m: t.position_sigma_m(),
            rotation_sigma_rad: t.rotation_sigma_rad(),
            stated: t.stated,
        }
    }
}

/// The grasp TCP pose's σ budget in the robot base: the total and its three independent terms
/// (their variances add). README "How σ is built".
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Uncertainty {
    /// Per-axis σ of the TCP position along the base's x, y, z (m): |error| ≤ 2σ on each axis in
    /// 95 % of picks when the stated calibration σ are right.
    pub position_sigma_xyz_m: [f64; 3],
    /// Per-axis σ of the rotation error about the base's x, y, z (rad).
    pub rotation_sigma_xyz_rad: [f64; 3],
    /// The total position covariance in base axes (m²), row-major 3×3.
    pub position_covariance_m2: [[f64; 3]; 3],
    pub vision: SigmaTerm,
    pub intrinsics: SigmaTerm,
    pub extrinsics: SigmaTerm,
    /// The term with the largest position σ: `vision`, `intrinsics` or `extrinsics`.
    pub dominant: &'static str,
}

impl From<&crate::pick::uncertainty::Budget> for Uncertainty {
    fn from(b: &crate::pick::uncertainty::Budget) -> Self {
        let t = b.total();
        Uncertainty {
            position_sigma_xyz_m: std::array::from_fn(|k| t[(k + 3, k + 3)].sqrt()),
            rotation_sigma_xyz_rad: std::array::from_fn(|k| t[(k, k)].sqrt()),
            position_covariance_m2: std::array::from_fn(|i| std::array::from_fn(|j| t[(i + 3, j + 3)])),
            vision: SigmaTerm::from(&b.vision),
            intrinsics: SigmaTerm::from(&b.intrinsics),
            extrinsics: SigmaTerm::from(&b.extrinsics),
            dominant: b.dominant(),
        }
    }
}

/// The answer of `/v1/pick`; also the `details` of its refusals.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PickAnswer {
    pub status: &'static str,
    pub target: Option<Target>,
    pub alternatives: Vec<Target>,
    pub frames: Option<Frames>,
    pub grasp: Option<JointTarget>,
    pub pregrasp: Option<JointTarget>,
    pub gripper: Option<GripAnswer>,
    /// The grasp TCP's total σ: √trace of the position (m) / rotation (rad) block of `uncertainty`'s
    /// total covariance — the RMS length of the error. `TOO_UNCERTAIN` gates on these.
    pub position_sigma_m: Option<f64>,
    pub rotation_sigma_rad: Option<f64>,
    /// Where that σ comes from; null without a grasp pose or when the vision σ is unbounded.
    pub uncertainty: Option<Uncertainty>,
    /// The joint state the camera pose and work plane were computed for (eye-in-hand: the capture
    /// pose; null for a fixed camera); revolute in degrees, prismatic in metres.
    pub capture_joints_deg: Option<Vec<f64>>,
    pub warnings: Vec<String>,
    pub timings_ms: StageTimings,
    pub config_hash: String,
    /// What to draw over the image (`overlay=1`); absent otherwise.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub overlay: Option<super::overlay::Overlay>,
}

impl PickAnswer {
    /// The answer for a plan of `cell` (whose vendor format the frames are given in).
    pub fn new(plan: &PickPlan, cell: &crate::config::Cell) -> Self {
        let vendor = cell
            .robot
            .as_ref()
            .map(|r| r.vendor_format)
            .unwrap_or(VendorFormat::Abb);
        PickAnswer {
            status: status_name(plan.status),
            target: plan.target.as_ref().map(Target::from),
            alternatives: plan.alternatives.iter().map(Target::from).collect(),
            frames: plan.frames.as_ref().map(|f| Frames::new(f, vendor)),
            grasp: plan.grasp.as_ref().map(JointTarget::from),
            pregrasp: plan.pregrasp.as_ref().map(JointTarget::from),
            gripper: plan.gripper.as_ref().map(GripAnswer::from),
            position_sigma_m: plan.position_sigma_m,
            rotation_sigma_rad: plan.rotation_sigma_rad,
            uncertainty: plan.budget.as_ref().map(Uncertainty::from),
            capture_joints_deg: match (&plan.capture_joints, &cell.robot) {
                (Some(q), Some(rc)) => Some(rc.robot.joints_to_user(q)),
                _ => None,
            },
            warnings: plan.warnings.clone(),
            timings_ms: StageTimings::from(&plan.timings_ms),
            config_hash: plan.config_hash.clone(),
            overlay: None,
        }
    }

    /// As [`PickAnswer::new`], with the overlay when `overlay` is set.
    pub fn with_overlay(plan: &PickPlan, cell: &crate::config::Cell, overlay: bool) -> Self {
        let mut a = PickAnswer::new(plan, cell);
        if overlay {
            a.overlay = super::overlay::Overlay::of(plan, cell);
        }
        a
    }
}
