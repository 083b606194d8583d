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
//!
//! The steps: [`plan_pick`] locates with the camera and plane at capture; `candidates` lists, ranks and
//! narrows the candidates (and the touching parts it refuses); `choose` here applies the target rule;
//! `reach` plans one candidate (hand poses, σ budget, the refusing checks, IK, gripper). The types
//! are in `plan` and `method`.

mod candidates;
mod context;
mod method;
mod plan;
mod reach;
mod target;
pub mod uncertainty;

pub use method::{Kind, Method};
pub use plan::{
    config_hash, Frames, JointTarget, PickPlan, PickRequest, PipelineError, Seen, Status, TargetOut,
};
pub use target::Target;

use crate::config::{Cell, PlaneError};
use crate::perception::{self as analyze, AnalyzeError};
use crate::vision::image::Decoded;
use crate::vision::{GreyImage, TagDetector};
use candidates::Candidate;
use context::Context;
use std::time::Instant;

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

/// Locates tags and parts with the camera and work plane at capture, then plans on what it found.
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
    let base_from_camera = cell.base_from_camera(capture).map_err(plane_error)?;
    let camera_from_plane = cell.camera_from_plane(capture).map_err(plane_error)?;
    let mut located = analyze::locate(cell, detector, img, &camera_from_plane)?;
    crate::deadline::check("locating").map_err(AnalyzeError::from)?;
    let chain = uncertainty::Chain {
        cell,
        rc,
        capture,
        base_from_camera,
        camera_from_plane,
    };
    let ctx = Context {
        cell,
        rc,
        req,
        chain,
        base_from_world: rc.world_from_base.inverse(),
    };
    let mut plan = plan_located(&ctx, &located, t0);
    plan.seen = Some(Seen {
        tags: std::mem::take(&mut located.tags),
        outlines: std::mem::take(&mut located.outlines),
        camera_from_base: base_from_camera.inverse(),
    });
    Ok(plan)
}

/// The pipeline's error for a camera or work plane the cell cannot give at capture.
fn plane_error(e: PlaneError) -> PipelineError {
    match e {
        PlaneError::CaptureRequired => PipelineError::CurrentRequired,
        PlaneError::NoRobot | PlaneError::NoPlane => PipelineError::NotConfigured,
        PlaneError::Kinematics(k) => PipelineError::Kinematics(k),
    }
}

/// The plan from what was located: candidates, narrowed to the request and ranked, then the target
/// rule; timed as the `plan` stage.
fn plan_located(ctx: &Context, located: &analyze::Located, t0: Instant) -> PickPlan {
    let t_plan = Instant::now();
    let mut warnings = located.warnings.clone();
    let mut cands = candidates::candidates(ctx, located, &mut warnings);
    let touching = candidates::touching(located, ctx.req.target.as_ref());
    candidates::rank(ctx, &mut cands);
    if let Some(sel) = &ctx.req.target {
        cands = candidates::requested(cands, sel);
    }
    let mut plan = if cands.is_empty() {
        no_candidate(ctx, warnings, touching)
    } else {
        choose(ctx, &cands, warnings, touching)
    };
    let mut timings = located.timings_ms;
    timings.plan = t_plan.elapsed().as_secs_f64() * 1e3;
    timings.total = t0.elapsed().as_secs_f64() * 1e3;
    plan.timings_ms = timings;
    plan
}

/// No candidate: the touching parts' refusal if there are any, else `UNKNOWN_TARGET` for a
/// requested target or `NO_TARGET`.
fn no_candidate(ctx: &Context, warnings: Vec<String>, touching: Vec<TargetOut>) -> PickPlan {
    let none = Default::default();
    if !touching.is_empty() {
        return PickPlan::refused(ctx.cell, warnings, touching, none);
    }
    match &ctx.req.target {
        Some(sel) => {
            let why = vec![format!("no `{sel}` in the image")];
            PickPlan::empty(Status::UnknownTarget, ctx.cell, warnings, why, none)
        }
        None => PickPlan::empty(Status::NoTarget, ctx.cell, warnings, vec![], none),
    }
}

/// The target rule on ranked candidates: the first whose plan is `OK` is the target, the others its
/// alternatives with their status (then the touching parts); with none `OK`, the best one's refusal.
fn choose(ctx: &Context, cands: &[Candidate], warnings: Vec<String>, touching: Vec<TargetOut>) -> PickPlan {
    let mut alternatives = Vec::new();
    let mut chosen: Option<(&Candidate, PickPlan)> = None;
    for c in cands {
        let plan = reach::plan_one(ctx, c);
        if chosen.is_none() && plan.status == Status::Ok {
            chosen = Some((c, plan));
        } else {
            alternatives.push(c.listed(plan.status, plan.warnings.first().cloned()));
        }
    }
    alternatives.extend(touching);
    match chosen {
        Some((c, mut plan)) => {
            plan.target = Some(c.listed(Status::Ok, None));
            plan.alternatives = alternatives;
            plan.warnings = warnings;
            plan
        }
        None => PickPlan::refused(ctx.cell, warnings, alternatives, Default::default()),
    }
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
    let (decoded, decode_ms) = decode_timed(cell, image_bytes)?;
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

/// The decode step: the image from its bytes (the cell's pixel limit and header checks) and the
/// time it took (ms), which the plan reports as its `decode` stage.
fn decode_timed(cell: &Cell, image_bytes: &[u8]) -> Result<(Decoded, f64), AnalyzeError> {
    let t = Instant::now();
    let decoded = crate::perception::decode(cell, image_bytes)?;
    Ok((decoded, t.elapsed().as_secs_f64() * 1e3))
}
