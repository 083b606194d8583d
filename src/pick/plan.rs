//! The pick pipeline's request and answer types, its errors, and the plans without a motion.

use super::method::{Kind, Method};
use super::{uncertainty, Target};
use crate::config::Cell;
use crate::fuzzy::gripper::GripCommand;
use crate::geometry::frames::{Base, Camera, Flange, Object, Tcp, Transform, World};
use crate::kinematics::{self, IkSolution};
use crate::perception::{self as analyze, AnalyzeError};

/// What the caller asks for.
#[derive(Debug, Clone, Default)]
pub struct PickRequest {
    /// Current joint state (rad / m); required for eye-in-hand.
    pub current: Option<Vec<f64>>,
    /// The target asked for, or None for the best one.
    pub target: Option<Target>,
}

/// Plan status: `ok` or why there is no usable joint target.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    Ok,
    NoTarget,
    UnknownTarget,
    OutsideWorkspace,
    Unreachable,
    OutsideJointLimits,
    TooUncertain,
    AmbiguousPose,
    /// The image data is damaged (`vision.damaged_images = "warn"`): analysed, nothing planned.
    DamagedImage,
    /// The target is among touching or overlapping parts that could not be split (see
    /// `perception::Verdict::Touching`).
    TouchingParts,
}

/// One candidate target.
#[derive(Debug, Clone)]
pub struct TargetOut {
    pub name: String,
    pub tag_id: Option<usize>,
    pub confidence: f64,
    pub status: Status,
    pub reason: Option<String>,
    /// How its pose was measured (and so its kind).
    measured_by: Method,
}

impl TargetOut {
    /// A listed target measured by `method`.
    pub fn new(
        method: Method,
        name: String,
        tag_id: Option<usize>,
        confidence: f64,
        status: Status,
        reason: Option<String>,
    ) -> TargetOut {
        TargetOut {
            name,
            tag_id,
            confidence,
            status,
            reason,
            measured_by: method,
        }
    }

    /// A recognised part or a tagged object.
    pub fn kind(&self) -> Kind {
        self.measured_by.kind()
    }

    /// How its pose was measured.
    pub fn method(&self) -> Method {
        self.measured_by
    }
}

/// Joint targets for one hand pose.
#[derive(Debug, Clone)]
pub struct JointTarget {
    pub joints_rad: Vec<f64>,
    pub joints_deg: Vec<f64>,
    pub solutions: Vec<IkSolution>,
}

impl JointTarget {
    /// The best (first-ranked) solution of an IK result, with every solution.
    pub(super) fn of(res: &kinematics::IkResult) -> JointTarget {
        let best = &res.solutions[0];
        JointTarget {
            joints_rad: best.joints_rad.clone(),
            joints_deg: best.joints_deg.clone(),
            solutions: res.solutions.clone(),
        }
    }
}

/// Every frame on the way to the hand pose.
#[derive(Debug, Clone)]
pub struct Frames {
    pub camera_from_object: Transform<Camera, Object>,
    pub base_from_object: Transform<Base, Object>,
    pub world_from_object: Transform<World, Object>,
    pub base_from_tcp_grasp: Transform<Base, Tcp>,
    pub base_from_flange_grasp: Transform<Base, Flange>,
    pub base_from_flange_pregrasp: Transform<Base, Flange>,
}

/// The answer.
#[derive(Debug, Clone)]
pub struct PickPlan {
    pub status: Status,
    pub target: Option<TargetOut>,
    pub alternatives: Vec<TargetOut>,
    pub frames: Option<Frames>,
    pub grasp: Option<JointTarget>,
    pub pregrasp: Option<JointTarget>,
    pub gripper: Option<GripCommand>,
    /// The grasp's total σ (√trace of the position / rotation block of the budget's total).
    pub position_sigma_m: Option<f64>,
    pub rotation_sigma_rad: Option<f64>,
    /// Where that σ comes from (None when there is no grasp pose, or its vision σ is unbounded).
    pub budget: Option<uncertainty::Budget>,
    pub warnings: Vec<String>,
    /// Per-stage wall time (ms); the only non-deterministic field.
    pub timings_ms: crate::perception::StageTimings,
    pub config_hash: String,
    /// The joint state (rad / m) the camera pose and the work plane were computed for: the capture
    /// pose of an eye-in-hand camera; None for a fixed camera.
    pub capture_joints: Option<Vec<f64>>,
    /// What the camera saw (tags, blob outlines) and where it was, for overlays; None when the
    /// image was not analysed.
    pub seen: Option<Seen>,
}

/// What a plan was made from, as an overlay draws it.
#[derive(Debug, Clone)]
pub struct Seen {
    pub tags: Vec<analyze::LocatedTag>,
    pub outlines: Vec<analyze::Outline>,
    /// The camera at capture (fixed, or through the capture joints for eye-in-hand).
    pub camera_from_base: Transform<Camera, Base>,
}

/// Errors that are not a plan status (bad input, missing configuration).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PipelineError {
    #[error(transparent)]
    Analyze(#[from] AnalyzeError),
    #[error("the cell has no robot section (robot, mounting, flange_from_tcp, gripper, safety)")]
    NotConfigured,
    #[error("eye-in-hand cells need the current joint state")]
    CurrentRequired,
    #[error(transparent)]
    Kinematics(#[from] kinematics::KinError),
}

impl PipelineError {
    pub fn code(&self) -> crate::error::ErrorCode {
        match self {
            PipelineError::Analyze(e) => e.code(),
            PipelineError::NotConfigured => crate::error::ErrorCode::NotConfigured,
            PipelineError::CurrentRequired => crate::error::ErrorCode::CurrentRequired,
            PipelineError::Kinematics(e) => e.code(),
        }
    }
}

/// The hash of every cell file together, as plans carry it.
pub fn config_hash(cell: &Cell) -> String {
    let all: String = cell.hashes.iter().map(|(_, h)| h.as_str()).collect();
    crate::config::fnv(all.as_bytes())
}

impl PickPlan {
    /// A plan without a target or a motion: `status`, the warnings and then `extra`.
    pub(super) fn empty(
        status: Status,
        cell: &Cell,
        mut warnings: Vec<String>,
        extra: Vec<String>,
        timings_ms: analyze::StageTimings,
    ) -> PickPlan {
        warnings.extend(extra);
        PickPlan {
            status,
            target: None,
            alternatives: vec![],
            frames: None,
            grasp: None,
            pregrasp: None,
            gripper: None,
            position_sigma_m: None,
            rotation_sigma_rad: None,
            budget: None,
            warnings,
            timings_ms,
            config_hash: config_hash(cell),
            capture_joints: None,
            seen: None,
        }
    }

    /// A plan without a motion whose target is the first of `listed` (the best refused candidate, or
    /// the first touching part) with its status, the others its alternatives.
    pub(super) fn refused(
        cell: &Cell,
        warnings: Vec<String>,
        mut listed: Vec<TargetOut>,
        timings_ms: analyze::StageTimings,
    ) -> PickPlan {
        let first = listed.remove(0);
        let mut plan = PickPlan::empty(first.status, cell, warnings, vec![], timings_ms);
        plan.target = Some(first);
        plan.alternatives = listed;
        plan
    }
}
