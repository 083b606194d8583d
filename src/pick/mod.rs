//! `plan_pick`: image → target → hand pose → joint targets → gripper command (no I/O, no clock except
//! the per-stage timings, which are reported and never change the plan).
//!
//! Hand pose (Niku Eq. 2.27): ^R T_H = (^U T_R)⁻¹ · ^U T_obj · ^obj T_grasp · (^H T_E)⁻¹, here
//! `base_from_flange = base_from_world · world_from_object · object_from_grasp · tcp_from_flange` with
//! the TCP put on the grasp frame.
//!
//! Target rule when none is requested: candidates (recognised parts and tagged objects) by confidence,
//! highest first, ties by base-frame (x, y); the first whose grasp is inside the workspace, within joint
//! limits and not too uncertain is chosen; the others are listed as alternatives with their status.

use crate::config::{Cell, RobotCell};
use crate::fuzzy::gripper::{GripCommand, GripInput};
use crate::geometry::frames::{Base, Camera, Flange, Grasp, Object, Tcp, Transform, World};
use crate::kinematics::{self, IkOptions, IkSolution};
mod target;
pub mod uncertainty;

pub use target::Target;

use crate::perception::{
    self as analyze, fuse_with_silhouette, tag_on_plane, AnalyzeError, PART_PIXEL_SIGMA,
};
use crate::vision::{GreyImage, TagDetector};
use nalgebra::Vector3;
use std::time::Instant;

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
    /// "part" or "tag".
    pub kind: &'static str,
    /// How its pose was measured: "part_moments" (silhouette on the plane), "tag_and_silhouette" (the
    /// tag names the object and its direction, its recognised silhouette gives the pose),
    /// "tag_on_plane" (tag corners back-projected onto the plane at the object's top face) or
    /// "tag_ippe" (the tag's own 6-DOF pose).
    pub method: &'static str,
    pub name: String,
    pub tag_id: Option<usize>,
    pub confidence: f64,
    pub status: Status,
    pub reason: Option<String>,
}

/// Joint targets for one hand pose.
#[derive(Debug, Clone)]
pub struct JointTarget {
    pub joints_rad: Vec<f64>,
    pub joints_deg: Vec<f64>,
    pub solutions: Vec<IkSolution>,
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

struct Candidate {
    kind: &'static str,
    /// How the pose was measured: "part_moments", "tag_ippe", "tag_on_plane" or "tag_and_silhouette".
    method: &'static str,
    name: String,
    tag_id: Option<usize>,
    confidence: f64,
    camera_from_object: Transform<Camera, Object>,
    /// The vision σ of the pose (√trace of position / rotation).
    position_sigma_m: f64,
    rotation_sigma_rad: f64,
    /// Its vision covariance when the method states one (a tag's own pose), else built from the σ.
    tag_covariance: Option<Vec<Vec<f64>>>,
    ambiguous: bool,
}

impl Candidate {
    fn measured(&self) -> uncertainty::Measured {
        if self.method == "tag_ippe" {
            uncertainty::Measured::Rigid
        } else {
            uncertainty::Measured::OnPlane
        }
    }
}

/// Plans a pick on a decoded image. `detector` is the caller's (one per worker). For an eye-in-hand
/// cell `req.current` is the joint state the image was taken at.
pub fn plan_pick(
    cell: &Cell,
    detector: &mut TagDetector,
    img: &GreyImage,
    req: &PickRequest,
) -> Result<PickPlan, PipelineError> {
    let mut plan = plan_at_capture(cell, detector, img, req)?;
    if cell.needs_capture_joints() {
        plan.capture_joints = req.current.clone();
    }
    Ok(plan)
}

fn plan_at_capture(
    cell: &Cell,
    detector: &mut TagDetector,
    img: &GreyImage,
    req: &PickRequest,
) -> Result<PickPlan, PipelineError> {
    let t0 = Instant::now();
    let rc = cell.robot.as_ref().ok_or(PipelineError::NotConfigured)?;
    if let Some(q) = &req.current {
        rc.robot.check_joints(q)?;
    }
    // The camera and the work plane at capture: fixed for eye-to-hand; for eye-in-hand through the
    // joint state the image was taken at (the request's current joints).
    let capture = req.current.as_deref();
    let plane_err = |e: crate::config::PlaneError| match e {
        crate::config::PlaneError::CaptureRequired => PipelineError::CurrentRequired,
        crate::config::PlaneError::NoRobot | crate::config::PlaneError::NoPlane => {
            PipelineError::NotConfigured
        }
        crate::config::PlaneError::Kinematics(k) => PipelineError::Kinematics(k),
    };
    let base_from_camera = cell.base_from_camera(capture).map_err(plane_err)?;
    let camera_from_plane = cell.camera_from_plane(capture).map_err(plane_err)?;
    let mut located = analyze::locate(cell, detector, img, &camera_from_plane)?;
    crate::budget::check("locating").map_err(AnalyzeError::from)?;
    let mut plan = plan_located(cell, rc, req, &located, (base_from_camera, camera_from_plane), t0)?;
    plan.seen = Some(Seen {
        tags: std::mem::take(&mut located.tags),
        outlines: std::mem::take(&mut located.outlines),
        camera_from_base: base_from_camera.inverse(),
    });
    Ok(plan)
}

/// The plan from what was located: candidates, the target rule, frames, IK and the gripper.
fn plan_located(
    cell: &Cell,
    rc: &RobotCell,
    req: &PickRequest,
    located: &analyze::Located,
    (base_from_camera, camera_from_plane): (
        Transform<Base, Camera>,
        Transform<Camera, crate::geometry::frames::Plane>,
    ),
    t0: Instant,
) -> Result<PickPlan, PipelineError> {
    let capture = req.current.as_deref();
    let t_plan = Instant::now();
    let timings = located.timings_ms;
    let finish = |mut tm: analyze::StageTimings| {
        tm.plan = t_plan.elapsed().as_secs_f64() * 1e3;
        tm.total = t0.elapsed().as_secs_f64() * 1e3;
        tm
    };
    let mut warnings = located.warnings.clone();
    let f = cell.camera.fx_px.min(cell.camera.fy_px);
    let mut cands: Vec<Candidate> = Vec::new();
    for p in &located.parts {
        let (Some(name), Some(pose)) = (&p.recognition.part, &p.camera_from_object) else {
            continue;
        };
        let t = *pose;
        let z = t.translation().z;
        let Some(part) = cell.parts.get(name) else {
            // `recognise` names library parts only.
            continue;
        };
        let pos_sigma = PART_PIXEL_SIGMA * z / f;
        let half_len = part.outer.iter().map(|q| q[0].abs()).fold(1e-6, f64::max);
        cands.push(Candidate {
            kind: "part",
            method: "part_moments",
            name: name.clone(),
            tag_id: None,
            confidence: p.recognition.confidence,
            camera_from_object: t,
            position_sigma_m: pos_sigma,
            rotation_sigma_rad: if p.orientation_ambiguous && part.direction_defined {
                f64::INFINITY
            } else {
                pos_sigma / half_len
            },
            tag_covariance: None,
            ambiguous: false,
        });
    }
    for t in &located.tags {
        let (Some(pose), Some(obj)) = (&t.pose, rc.tagged_objects.iter().find(|o| o.tag == t.id)) else {
            continue;
        };
        let ippe = Candidate {
            kind: "tag",
            method: "tag_ippe",
            name: obj.object.clone(),
            tag_id: Some(t.id),
            confidence: if pose.ambiguous { 0.5 } else { 1.0 },
            camera_from_object: pose.camera_from_tag * obj.object_from_tag.inverse(),
            position_sigma_m: pose.position_sigma_m,
            rotation_sigma_rad: pose.rotation_sigma_rad,
            tag_covariance: Some(pose.covariance.clone()),
            ambiguous: pose.ambiguous,
        };
        let flat = if cell.tags.on_plane {
            cell.parts.get(&obj.object).and_then(|part| {
                tag_on_plane(
                    cell,
                    &camera_from_plane,
                    &t.corners_px,
                    pose.tag_size_m,
                    obj,
                    part.thickness_m,
                )
            })
        } else {
            None
        };
        match flat {
            Some(Ok(fp)) => match fuse_with_silhouette(cell, located, &obj.object, &fp) {
                Some((camera_from_object, position_sigma_m, rotation_sigma_rad)) => cands.push(Candidate {
                    method: "tag_and_silhouette",
                    confidence: 1.0,
                    camera_from_object,
                    position_sigma_m,
                    rotation_sigma_rad,
                    tag_covariance: None,
                    ambiguous: false,
                    ..ippe
                }),
                None => cands.push(Candidate {
                    method: "tag_on_plane",
                    confidence: 1.0,
                    camera_from_object: fp.camera_from_object,
                    position_sigma_m: fp.position_sigma_m,
                    rotation_sigma_rad: fp.rotation_sigma_rad,
                    tag_covariance: None,
                    ambiguous: false,
                    ..ippe
                }),
            },
            Some(Err(rms_m)) => {
                warnings.push(format!(
                    "tag {}: its corners miss the work plane by {:.2} mm RMS (not lying flat?); using the tag's own pose",
                    t.id,
                    rms_m * 1e3
                ));
                cands.push(ippe);
            }
            None => cands.push(ippe),
        }
    }
    // Blobs of touching parts that could not be split: refusals, never candidates.
    let mut likely: Vec<&String> = located
        .parts
        .iter()
        .filter(|p| p.recognition.part.is_none())
        .flat_map(|p| &p.touching_likely)
        .collect();
    likely.sort();
    likely.dedup();
    let touching: Vec<TargetOut> = likely
        .into_iter()
        .map(|name| TargetOut {
            kind: "part",
            method: "part_moments",
            name: name.clone(),
            tag_id: None,
            confidence: 0.0,
            status: Status::TouchingParts,
            reason: Some(format!(
                "touching or overlapping `{name}` parts that could not be split: not picked"
            )),
        })
        .filter(|t| match &req.target {
            Some(Target::Part(n)) => &t.name == n,
            Some(Target::Tag(_)) => false,
            None => true,
        })
        .collect();
    let base_from_world = rc.world_from_base.inverse();
    let pos_of = |c: &Candidate| (base_from_camera * c.camera_from_object).translation().xy();
    cands.sort_by(|a, b| {
        b.confidence.total_cmp(&a.confidence).then_with(|| {
            let (pa, pb) = (pos_of(a), pos_of(b));
            pa.x.total_cmp(&pb.x).then(pa.y.total_cmp(&pb.y))
        })
    });
    if let Some(sel) = &req.target {
        let keep: Vec<Candidate> = cands
            .into_iter()
            .filter(|c| match sel {
                Target::Tag(id) => c.tag_id == Some(*id),
                Target::Part(name) => &c.name == name,
            })
            .collect();
        cands = keep;
        if cands.is_empty() && !touching.is_empty() {
            return Ok(touching_plan(cell, warnings, touching, finish(timings)));
        }
        if cands.is_empty() {
            return Ok(empty_plan(
                Status::UnknownTarget,
                cell,
                warnings,
                vec![format!("no `{sel}` in the image")],
                finish(timings),
            ));
        }
    }
    if cands.is_empty() && !touching.is_empty() {
        return Ok(touching_plan(cell, warnings, touching, finish(timings)));
    }
    if cands.is_empty() {
        return Ok(empty_plan(
            Status::NoTarget,
            cell,
            warnings,
            vec![],
            finish(timings),
        ));
    }
    let mut alternatives = Vec::new();
    let mut chosen: Option<(usize, PickPlan)> = None;
    let chain = uncertainty::Chain {
        cell,
        rc,
        capture,
        base_from_camera,
        camera_from_plane,
    };
    for (i, c) in cands.iter().enumerate() {
        let plan = plan_one(cell, rc, &chain, &base_from_world, c, req);
        let t_out = TargetOut {
            kind: c.kind,
            method: c.method,
            name: c.name.clone(),
            tag_id: c.tag_id,
            confidence: c.confidence,
            status: plan.status,
            reason: plan.warnings.first().cloned(),
        };
        if chosen.is_none() && plan.status == Status::Ok {
            chosen = Some((i, plan));
        } else {
            alternatives.push(t_out);
        }
    }
    match chosen {
        Some((i, mut plan)) => {
            let c = &cands[i];
            plan.target = Some(TargetOut {
                kind: c.kind,
                method: c.method,
                name: c.name.clone(),
                tag_id: c.tag_id,
                confidence: c.confidence,
                status: Status::Ok,
                reason: None,
            });
            alternatives.extend(touching);
            plan.alternatives = alternatives;
            plan.warnings = warnings;
            plan.timings_ms = finish(timings);
            Ok(plan)
        }
        None => {
            // Nothing usable: report the best candidate's status.
            let first = alternatives.remove(0);
            let status = first.status;
            let mut plan = empty_plan(status, cell, warnings, vec![], finish(timings));
            plan.target = Some(first);
            alternatives.extend(touching);
            plan.alternatives = alternatives;
            Ok(plan)
        }
    }
}

/// Only touching parts hold the target: `TOUCHING_PARTS`, the first refusal as the target.
fn touching_plan(
    cell: &Cell,
    warnings: Vec<String>,
    mut touching: Vec<TargetOut>,
    timings: analyze::StageTimings,
) -> PickPlan {
    let first = touching.remove(0);
    let mut plan = empty_plan(Status::TouchingParts, cell, warnings, vec![], timings);
    plan.target = Some(first);
    plan.alternatives = touching;
    plan
}

fn empty_plan(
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

/// The hash of every cell file together, as plans carry it.
pub fn config_hash(cell: &Cell) -> String {
    let all: String = cell.hashes.iter().map(|(_, h)| h.as_str()).collect();
    crate::config::fnv(all.as_bytes())
}

fn joint_target(res: &kinematics::IkResult) -> JointTarget {
    let best = &res.solutions[0];
    JointTarget {
        joints_rad: best.joints_rad.clone(),
        joints_deg: best.joints_deg.clone(),
        solutions: res.solutions.clone(),
    }
}

fn plan_one(
    cell: &Cell,
    rc: &RobotCell,
    chain: &uncertainty::Chain,
    base_from_world: &Transform<Base, World>,
    c: &Candidate,
    req: &PickRequest,
) -> PickPlan {
    let base_from_camera = &chain.base_from_camera;
    let mut notes = Vec::new();
    // cannot fire: candidates are recognised library parts or tagged objects, whose parts the cell
    // checked against the library at load.
    let part = cell
        .parts
        .get(&c.name)
        .expect("candidate names are library parts");
    let base_from_object = *base_from_camera * c.camera_from_object;
    let world_from_object = rc.world_from_base * base_from_object;
    let object_from_grasp: Transform<Object, Grasp> = part.grasps[0].object_from_grasp;
    let base_from_tcp: Transform<Base, Tcp> =
        (*base_from_world * world_from_object * object_from_grasp).identify_src();
    let tcp_from_flange: Transform<Tcp, Flange> = rc.flange_from_tcp.inverse();
    let base_from_flange = base_from_tcp * tcp_from_flange;
    let pre_tcp: Transform<Base, Tcp> = base_from_tcp
        * Transform::<Tcp, Tcp>::from_parts_unchecked(
            nalgebra::Matrix3::identity(),
            Vector3::new(0.0, 0.0, -rc.safety.approach_m),
        );
    let base_from_flange_pre = pre_tcp * tcp_from_flange;
    let budget = budget_of(chain, c, part, &object_from_grasp);
    let (position_sigma_m, rotation_sigma_rad) = match &budget {
        Some(b) => (
            b.total_term().position_sigma_m(),
            b.total_term().rotation_sigma_rad(),
        ),
        None => (c.position_sigma_m, c.rotation_sigma_rad),
    };
    let mut plan = PickPlan {
        status: Status::Ok,
        target: None,
        alternatives: vec![],
        frames: Some(Frames {
            camera_from_object: c.camera_from_object,
            base_from_object,
            world_from_object,
            base_from_tcp_grasp: base_from_tcp,
            base_from_flange_grasp: base_from_flange,
            base_from_flange_pregrasp: base_from_flange_pre,
        }),
        grasp: None,
        pregrasp: None,
        gripper: None,
        position_sigma_m: Some(position_sigma_m),
        rotation_sigma_rad: Some(rotation_sigma_rad),
        budget,
        warnings: vec![],
        timings_ms: Default::default(),
        config_hash: config_hash(cell),
        capture_joints: None,
        seen: None,
    };
    let fail = |mut plan: PickPlan, s: Status, why: String| {
        plan.status = s;
        plan.warnings.push(why);
        plan.grasp = None;
        plan.pregrasp = None;
        plan
    };
    if c.ambiguous {
        return fail(
            plan,
            Status::AmbiguousPose,
            format!("{} pose is ambiguous", c.name),
        );
    }
    if !(position_sigma_m <= rc.safety.max_position_sigma_m
        && rotation_sigma_rad <= rc.safety.max_rotation_sigma_rad)
    {
        let dominant = plan.budget.as_ref().map_or("vision", |b| b.dominant());
        return fail(
            plan,
            Status::TooUncertain,
            format!(
                "σ {position_sigma_m:.4} m / {rotation_sigma_rad:.4} rad exceeds the limits ({:.4} m / {:.4} rad; mostly {dominant})",
                rc.safety.max_position_sigma_m, rc.safety.max_rotation_sigma_rad
            ),
        );
    }
    for (name, t) in [("grasp", &base_from_tcp), ("pre-grasp", &pre_tcp)] {
        let p = t.translation();
        let s = &rc.safety;
        if (0..3).any(|i| p[i] < s.workspace_min_m[i] || p[i] > s.workspace_max_m[i]) {
            return fail(
                plan,
                Status::OutsideWorkspace,
                format!(
                    "{name} TCP at ({:.3}, {:.3}, {:.3}) m is outside the workspace box",
                    p.x, p.y, p.z
                ),
            );
        }
    }
    let opts = IkOptions {
        current: req.current.as_deref(),
        force_numeric: false,
    };
    let grasp = match kinematics::ik(&rc.robot, &base_from_flange, &opts) {
        Ok(r) => r,
        Err(e) => return fail(plan, Status::Unreachable, e.to_string()),
    };
    if !grasp.solutions[0].within_limits {
        return fail(
            plan,
            Status::OutsideJointLimits,
            "no grasp solution within the joint limits".into(),
        );
    }
    let pre_opts = IkOptions {
        current: Some(&grasp.solutions[0].joints_rad),
        force_numeric: false,
    };
    let pre = match kinematics::ik(&rc.robot, &base_from_flange_pre, &pre_opts) {
        Ok(r) => r,
        Err(e) => return fail(plan, Status::Unreachable, format!("pre-grasp: {e}")),
    };
    if !pre.solutions[0].within_limits {
        return fail(
            plan,
            Status::OutsideJointLimits,
            "no pre-grasp solution within the joint limits".into(),
        );
    }
    plan.grasp = Some(joint_target(&grasp));
    plan.pregrasp = Some(joint_target(&pre));
    let conf = c.confidence.clamp(0.0, 1.0);
    match rc.gripper.command(&GripInput {
        width_m: part.width_m,
        mass_kg: part.mass_kg,
        fragility: part.fragility,
        confidence: conf,
    }) {
        Ok(g) => plan.gripper = Some(g),
        Err(e) => notes.push(format!("gripper: {e}")),
    }
    plan.warnings.extend(notes);
    plan
}

/// The σ budget of a candidate's grasp; None when its vision σ is unbounded (an orientation the
/// image cannot decide), which stays the σ and refuses the pick.
fn budget_of(
    chain: &uncertainty::Chain,
    c: &Candidate,
    part: &crate::parts::Part,
    object_from_grasp: &Transform<Object, Grasp>,
) -> Option<uncertainty::Budget> {
    if !(c.position_sigma_m.is_finite() && c.rotation_sigma_rad.is_finite()) {
        return None;
    }
    let measured = c.measured();
    let vision = match (&c.tag_covariance, measured) {
        (Some(rows), uncertainty::Measured::Rigid) => {
            uncertainty::rigid_vision(rows, c.position_sigma_m, c.rotation_sigma_rad)
        }
        _ => uncertainty::on_plane_vision(&chain.camera_from_plane, c.position_sigma_m, c.rotation_sigma_rad),
    };
    let half_len = part.outer.iter().map(|q| q[0].abs()).fold(0.0, f64::max);
    chain.budget(
        measured,
        &c.camera_from_object,
        object_from_grasp,
        &vision,
        half_len,
    )
}

/// Decodes an encoded image (with the cell's pixel limit and header checks) and plans a pick on it;
/// the decode time is part of the plan's timings. The one call behind `POST /v1/pick` and
/// `workcell pick`.
pub fn plan_encoded(
    cell: &Cell,
    detector: &mut TagDetector,
    image_bytes: &[u8],
    req: &PickRequest,
) -> Result<PickPlan, PipelineError> {
    let t = Instant::now();
    let decoded = crate::perception::decode(cell, image_bytes)?;
    let decode_ms = t.elapsed().as_secs_f64() * 1e3;
    let mut plan = plan_pick(cell, detector, &decoded.image, req)?;
    plan.warnings.splice(0..0, decoded.warnings);
    if decoded.damage.is_some() {
        // Analysed for diagnosis, but no motion on pixels the decoder had to invent.
        plan.status = Status::DamagedImage;
        plan.grasp = None;
        plan.pregrasp = None;
    }
    plan.timings_ms.decode = decode_ms;
    plan.timings_ms.total += decode_ms;
    Ok(plan)
}
