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

use crate::analyze::{self, AnalyzeError};
use crate::cell::{Cell, Mounting, RobotCell};
use crate::frames::{Base, Camera, Flange, Grasp, Object, PoseJson, Tcp, Transform, VendorPose, World};
use crate::fuzzy::gripper::{GripCommand, GripInput};
use crate::kinematics::{self, IkOptions, IkSolution};
use crate::vision::{GreyImage, TagDetector};
use nalgebra::Vector3;
use serde::Serialize;
use std::time::Instant;

/// What the caller asks for.
#[derive(Debug, Clone, Default)]
pub struct PickRequest {
    /// Current joint state (rad / m); required for eye-in-hand.
    pub current: Option<Vec<f64>>,
    /// `tag:ID`, a part name, or None for the best target.
    pub target: Option<String>,
}

/// Plan status: `ok` or why there is no usable joint target.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "SCREAMING_SNAKE_CASE")]
pub enum Status {
    Ok,
    NoTarget,
    UnknownTarget,
    OutsideWorkspace,
    Unreachable,
    OutsideJointLimits,
    TooUncertain,
    AmbiguousPose,
}

/// A frame in both notations.
#[derive(Debug, Clone, Serialize)]
pub struct FrameOut {
    pub matrix: [[f64; 4]; 4],
    pub position_m: [f64; 3],
    pub quat_xyzw: [f64; 4],
    pub vendor: VendorPose,
}

fn frame_out<D: crate::frames::Frame, S: crate::frames::Frame>(
    t: &Transform<D, S>,
    rc: &RobotCell,
) -> FrameOut {
    let p = PoseJson::new(t);
    FrameOut {
        matrix: p.matrix,
        position_m: p.position_m,
        quat_xyzw: p.quat_xyzw,
        vendor: VendorPose::from_transform(t, rc.vendor_format),
    }
}

/// One candidate target.
#[derive(Debug, Clone, Serialize)]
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
#[derive(Debug, Clone, Serialize)]
pub struct JointTarget {
    pub joints_rad: Vec<f64>,
    pub joints_deg: Vec<f64>,
    pub solutions: Vec<IkSolution>,
}

/// Every frame on the way to the hand pose.
#[derive(Debug, Clone, Serialize)]
pub struct Frames {
    pub camera_from_object: FrameOut,
    pub base_from_object: FrameOut,
    pub world_from_object: FrameOut,
    pub base_from_tcp_grasp: FrameOut,
    pub base_from_flange_grasp: FrameOut,
    pub base_from_flange_pregrasp: FrameOut,
}

/// The answer.
#[derive(Debug, Clone, Serialize)]
pub struct PickPlan {
    pub status: Status,
    pub target: Option<TargetOut>,
    pub alternatives: Vec<TargetOut>,
    pub frames: Option<Frames>,
    pub grasp: Option<JointTarget>,
    pub pregrasp: Option<JointTarget>,
    pub gripper: Option<GripCommand>,
    pub position_sigma_m: Option<f64>,
    pub rotation_sigma_rad: Option<f64>,
    pub warnings: Vec<String>,
    /// Per-stage wall time (ms); the only non-deterministic field.
    pub timings_ms: crate::analyze::StageTimings,
    pub config_hash: String,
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
    pub fn code(&self) -> &'static str {
        match self {
            PipelineError::Analyze(e) => e.code(),
            PipelineError::NotConfigured => "NOT_CONFIGURED",
            PipelineError::CurrentRequired => "CURRENT_REQUIRED",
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
    position_sigma_m: f64,
    rotation_sigma_rad: f64,
    ambiguous: bool,
}

/// Per-pixel corner/contour noise assumed for parts' σ (px), from the rendered-scene measurements.
const PART_PIXEL_SIGMA: f64 = 0.1;

/// A tagged object's pose from its tag's corners and the work plane.
struct FlatPose {
    camera_from_object: Transform<Camera, Object>,
    position_sigma_m: f64,
    rotation_sigma_rad: f64,
    /// The object origin on the plane (m) and its angle (rad).
    plane_xy_m: [f64; 2],
    plane_angle_rad: f64,
}

/// A silhouette and a tag agree on one object when their origins are this close on the plane …
const FUSE_MAX_OFFSET_M: f64 = 3e-3;
/// … and their axes this close (mod 180° when the silhouette's direction is a convention).
const FUSE_MAX_ANGLE_RAD: f64 = 0.05;

/// The tagged object's silhouette, when the part analysis found it where the tag says: its pose is
/// then the silhouette's (contour moments: ~0.02 mm, ~0.03° on rendered scenes, far better than four
/// corners of a small tag), with the tag choosing between the silhouette's two directions when the
/// part is symmetric. None when no recognised blob of that part lies at the tag.
fn fuse_with_silhouette(
    cell: &Cell,
    located: &analyze::Located,
    object: &str,
    fp: &FlatPose,
) -> Option<(Transform<Camera, Object>, f64, f64)> {
    let part = cell.parts.get(object)?;
    let wrap = crate::frames::wrap_pi;
    located
        .parts
        .iter()
        .filter(|p| p.recognition.part.as_deref() == Some(object) && p.camera_from_object.is_some())
        .filter(|p| {
            (p.plane_xy_m[0] - fp.plane_xy_m[0]).hypot(p.plane_xy_m[1] - fp.plane_xy_m[1])
                <= FUSE_MAX_OFFSET_M
        })
        .find_map(|p| {
            let angle = if !part.axis_defined {
                // A disk: the silhouette has no axis; the tag's angle stands.
                fp.plane_angle_rad
            } else {
                // The silhouette's axis, turned by 180° when that is nearer the tag's direction.
                let a = p.plane_angle_rad;
                let b = wrap(a + std::f64::consts::PI);
                let pick = if wrap(a - fp.plane_angle_rad).abs() <= wrap(b - fp.plane_angle_rad).abs() {
                    a
                } else {
                    b
                };
                if !p.orientation_ambiguous && (pick - a).abs() > 1e-12 {
                    // The silhouette's own direction disagrees with the tag's: do not fuse.
                    return None;
                }
                pick
            };
            if wrap(angle - fp.plane_angle_rad).abs() > FUSE_MAX_ANGLE_RAD {
                return None;
            }
            let t = crate::localize::camera_from_object(
                &cell.camera_from_plane,
                p.plane_xy_m,
                angle,
                part.thickness_m,
            );
            let z = t.translation().z;
            let pos_sigma = PART_PIXEL_SIGMA * z / cell.camera.fx_px.min(cell.camera.fy_px);
            let half_len = part.outer.iter().map(|q| q[0].abs()).fold(1e-6, f64::max);
            Some((t, pos_sigma, pos_sigma / half_len))
        })
}

/// Corners farther than this from the fitted plane pose (RMS) mean the tag does not lie flat.
const FLAT_TAG_MAX_RMS_M: f64 = 0.5e-3;

/// The pose of a tagged object lying flat on the work plane, from its tag's corners alone: each corner
/// ray meets the plane at the tag's height (the object's top face plus `object_from_tag`'s z), and a
/// 2-D rigid fit of the tag's model corners to those points gives x, y and the angle. With the plane
/// known this has 3 unknowns for 8 measurements, so it is far better conditioned than the tag's own
/// 6-DOF pose (no depth-from-scale, no face-on ambiguity). None when the tag is not mounted flat
/// (`object_from_tag` tilts z); Err(rms) when the corners do not fit the plane.
fn tag_on_plane(
    cell: &Cell,
    corners_px: &[[f64; 2]; 4],
    size_m: f64,
    obj: &crate::cell::TaggedObject,
    thickness_m: f64,
) -> Option<Result<FlatPose, f64>> {
    let oft = &obj.object_from_tag;
    if (oft.rotation()[(2, 2)] - 1.0).abs() > 1e-9 {
        return None;
    }
    let h = thickness_m + oft.translation().z;
    let meas = crate::localize::back_project(&cell.camera, &cell.camera_from_plane, corners_px, h).ok()?;
    let model: Vec<[f64; 2]> = crate::vision::tags::tag_corners(size_m)
        .iter()
        .map(|c| {
            let p = oft.transform_point(c);
            [p.x, p.y]
        })
        .collect();
    let mean = |v: &[[f64; 2]]| {
        [
            v.iter().map(|p| p[0]).sum::<f64>() / 4.0,
            v.iter().map(|p| p[1]).sum::<f64>() / 4.0,
        ]
    };
    let (mm, pm) = (mean(&model), mean(&meas));
    let (mut sc, mut ss, mut r2) = (0.0, 0.0, 0.0);
    for (m, p) in model.iter().zip(&meas) {
        let (mx, my, px, py) = (m[0] - mm[0], m[1] - mm[1], p[0] - pm[0], p[1] - pm[1]);
        sc += mx * px + my * py;
        ss += mx * py - my * px;
        r2 += mx * mx + my * my;
    }
    let th = ss.atan2(sc);
    let (s, c) = th.sin_cos();
    // Plane position of the object origin: p = R m + t with m = 0.
    let t = [pm[0] - (c * mm[0] - s * mm[1]), pm[1] - (s * mm[0] + c * mm[1])];
    let rms = (model
        .iter()
        .zip(&meas)
        .map(|(m, p)| {
            let (qx, qy) = (c * m[0] - s * m[1] + t[0], s * m[0] + c * m[1] + t[1]);
            (qx - p[0]).powi(2) + (qy - p[1]).powi(2)
        })
        .sum::<f64>()
        / 4.0)
        .sqrt();
    if rms > FLAT_TAG_MAX_RMS_M {
        return Some(Err(rms));
    }
    let camera_from_object = crate::localize::camera_from_object(&cell.camera_from_plane, t, th, thickness_m);
    // Per-corner plane noise from the corner σ at this depth; the centroid of 4 averages it down,
    // and the angle's least-squares σ is σ / √Σr².
    let z = camera_from_object.translation().z;
    let f = cell.camera.fx_px.min(cell.camera.fy_px);
    let sigma_px = cell.tags.corner_sigma_px.unwrap_or(0.1);
    let sp = sigma_px * z / f;
    Some(Ok(FlatPose {
        camera_from_object,
        position_sigma_m: sp * std::f64::consts::SQRT_2 / 2.0,
        rotation_sigma_rad: sp / r2.sqrt().max(1e-9),
        plane_xy_m: t,
        plane_angle_rad: th,
    }))
}

/// Plans a pick on a decoded image. `detector` is the caller's (one per worker).
pub fn plan_pick(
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
    let base_from_camera: Transform<Base, Camera> = match rc.mounting {
        Mounting::EyeToHand { base_from_camera } => base_from_camera,
        Mounting::EyeInHand { flange_from_camera } => {
            let q = req.current.as_ref().ok_or(PipelineError::CurrentRequired)?;
            kinematics::fk(&rc.robot, q)? * flange_from_camera
        }
    };
    let located = analyze::locate(cell, detector, img)?;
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
        let t =
            Transform::<Camera, Object>::from_rows(&pose.matrix).expect("pipeline builds rigid transforms");
        let z = t.translation().z;
        let part = cell.parts.get(name).expect("recognised part is in the library");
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
            camera_from_object: pose.transform() * obj.object_from_tag.inverse(),
            position_sigma_m: pose.position_sigma_m,
            rotation_sigma_rad: pose.rotation_sigma_rad,
            ambiguous: pose.ambiguous,
        };
        let flat = if cell.tags.on_plane {
            cell.parts
                .get(&obj.object)
                .and_then(|part| tag_on_plane(cell, &t.corners_px, pose.tag_size_m, obj, part.thickness_m))
        } else {
            None
        };
        match flat {
            Some(Ok(fp)) => match fuse_with_silhouette(cell, &located, &obj.object, &fp) {
                Some((camera_from_object, position_sigma_m, rotation_sigma_rad)) => cands.push(Candidate {
                    method: "tag_and_silhouette",
                    confidence: 1.0,
                    camera_from_object,
                    position_sigma_m,
                    rotation_sigma_rad,
                    ambiguous: false,
                    ..ippe
                }),
                None => cands.push(Candidate {
                    method: "tag_on_plane",
                    confidence: 1.0,
                    camera_from_object: fp.camera_from_object,
                    position_sigma_m: fp.position_sigma_m,
                    rotation_sigma_rad: fp.rotation_sigma_rad,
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
            .filter(|c| match sel.strip_prefix("tag:") {
                Some(id) => id.parse::<usize>().ok() == c.tag_id,
                None => &c.name == sel,
            })
            .collect();
        cands = keep;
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
    for (i, c) in cands.iter().enumerate() {
        let plan = plan_one(
            cell,
            rc,
            &base_from_camera,
            &base_from_world,
            c,
            req,
            &mut warnings,
        );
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
            plan.alternatives = alternatives;
            Ok(plan)
        }
    }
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
        warnings,
        timings_ms,
        config_hash: config_hash(cell),
    }
}

fn config_hash(cell: &Cell) -> String {
    let all: String = cell.hashes.iter().map(|(_, h)| h.as_str()).collect();
    crate::cell::fnv(all.as_bytes())
}

fn joint_target(res: &kinematics::IkResult) -> JointTarget {
    let best = &res.solutions[0];
    JointTarget {
        joints_rad: best.joints_rad.clone(),
        joints_deg: best.joints_deg.clone(),
        solutions: res.solutions.clone(),
    }
}

#[allow(clippy::too_many_arguments)]
fn plan_one(
    cell: &Cell,
    rc: &RobotCell,
    base_from_camera: &Transform<Base, Camera>,
    base_from_world: &Transform<Base, World>,
    c: &Candidate,
    req: &PickRequest,
    _warnings: &mut [String],
) -> PickPlan {
    let mut notes = Vec::new();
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
    let mut plan = PickPlan {
        status: Status::Ok,
        target: None,
        alternatives: vec![],
        frames: Some(Frames {
            camera_from_object: frame_out(&c.camera_from_object, rc),
            base_from_object: frame_out(&base_from_object, rc),
            world_from_object: frame_out(&world_from_object, rc),
            base_from_tcp_grasp: frame_out(&base_from_tcp, rc),
            base_from_flange_grasp: frame_out(&base_from_flange, rc),
            base_from_flange_pregrasp: frame_out(&base_from_flange_pre, rc),
        }),
        grasp: None,
        pregrasp: None,
        gripper: None,
        position_sigma_m: Some(c.position_sigma_m),
        rotation_sigma_rad: Some(c.rotation_sigma_rad),
        warnings: vec![],
        timings_ms: Default::default(),
        config_hash: config_hash(cell),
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
    if c.position_sigma_m > rc.safety.max_position_sigma_m
        || c.rotation_sigma_rad > rc.safety.max_rotation_sigma_rad
    {
        return fail(
            plan,
            Status::TooUncertain,
            format!(
                "σ {:.4} m / {:.4} rad exceeds the limits",
                c.position_sigma_m, c.rotation_sigma_rad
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
