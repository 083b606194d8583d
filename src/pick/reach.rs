//! One candidate's plan: its hand poses (Niku Eq. 2.27), their σ budget, the checks that refuse a
//! pick (ambiguity, σ limits, workspace), the joint targets (IK) and the gripper command.

use super::candidates::Candidate;
use super::context::Context;
use super::plan::{config_hash, Frames, JointTarget, PickPlan, Status};
use super::uncertainty;
use crate::fuzzy::gripper::GripInput;
use crate::geometry::frames::{Base, Flange, Grasp, Object, Tcp, Transform};
use crate::kinematics::{self, IkOptions};
use nalgebra::Vector3;

/// Why a candidate cannot be picked: the plan's status and the warning that says why.
struct Refusal(Status, String);

/// The hand poses of one candidate: every frame to the grasp, and the TCP at grasp and pre-grasp.
struct Hand {
    frames: Frames,
    pre_tcp: Transform<Base, Tcp>,
}

/// Plans one candidate: its frames and σ always; joint targets and the gripper when nothing refuses.
pub(super) fn plan_one(ctx: &Context, c: &Candidate) -> PickPlan {
    // cannot fire: candidates are recognised library parts or tagged objects, whose parts the cell
    // checked against the library at load.
    let part = ctx
        .cell
        .parts
        .get(&c.name)
        .expect("candidate names are library parts");
    let object_from_grasp: Transform<Object, Grasp> = part.grasps[0].object_from_grasp;
    let hand = hand_poses(ctx, c, &object_from_grasp);
    let budget = budget_of(&ctx.chain, c, part, &object_from_grasp);
    let sigma = sigma_of(c, budget.as_ref());
    let joints = check_pose(ctx, c, sigma, budget.as_ref())
        .and_then(|()| check_workspace(ctx, &hand))
        .and_then(|()| joint_targets(ctx, &hand));
    let mut plan = located_plan(ctx, hand.frames, sigma, budget);
    let (grasp, pre) = match joints {
        Ok(j) => j,
        Err(Refusal(status, why)) => {
            plan.status = status;
            plan.warnings.push(why);
            return plan;
        }
    };
    plan.grasp = Some(grasp);
    plan.pregrasp = Some(pre);
    match ctx.rc.gripper.command(&GripInput {
        width_m: part.width_m,
        mass_kg: part.mass_kg,
        fragility: part.fragility,
        confidence: c.confidence.clamp(0.0, 1.0),
    }) {
        Ok(g) => plan.gripper = Some(g),
        Err(e) => plan.warnings.push(format!("gripper: {e}")),
    }
    plan
}

/// The hand poses: `base_from_flange = base_from_world · world_from_object · object_from_grasp ·
/// tcp_from_flange`, and the pre-grasp backed off along the TCP's −z by the approach distance.
fn hand_poses(ctx: &Context, c: &Candidate, object_from_grasp: &Transform<Object, Grasp>) -> Hand {
    let rc = ctx.rc;
    let base_from_object = ctx.chain.base_from_camera * c.camera_from_object;
    let world_from_object = rc.world_from_base * base_from_object;
    let base_from_tcp: Transform<Base, Tcp> =
        (ctx.base_from_world * world_from_object * *object_from_grasp).identify_src();
    let tcp_from_flange: Transform<Tcp, Flange> = rc.flange_from_tcp.inverse();
    let pre_tcp: Transform<Base, Tcp> = base_from_tcp
        * Transform::<Tcp, Tcp>::from_parts_unchecked(
            nalgebra::Matrix3::identity(),
            Vector3::new(0.0, 0.0, -rc.safety.approach_m),
        );
    let frames = Frames {
        camera_from_object: c.camera_from_object,
        base_from_object,
        world_from_object,
        base_from_tcp_grasp: base_from_tcp,
        base_from_flange_grasp: base_from_tcp * tcp_from_flange,
        base_from_flange_pregrasp: pre_tcp * tcp_from_flange,
    };
    Hand { frames, pre_tcp }
}

/// The grasp's σ (m, rad): the budget's total, or the vision σ when there is no budget.
fn sigma_of(c: &Candidate, budget: Option<&uncertainty::Budget>) -> (f64, f64) {
    match budget {
        Some(b) => (
            b.total_term().position_sigma_m(),
            b.total_term().rotation_sigma_rad(),
        ),
        None => (c.position_sigma_m, c.rotation_sigma_rad),
    }
}

/// The plan of a located candidate before its joints: status `Ok`, its frames and σ.
fn located_plan(
    ctx: &Context,
    frames: Frames,
    (position_sigma_m, rotation_sigma_rad): (f64, f64),
    budget: Option<uncertainty::Budget>,
) -> PickPlan {
    PickPlan {
        status: Status::Ok,
        target: None,
        alternatives: vec![],
        frames: Some(frames),
        grasp: None,
        pregrasp: None,
        gripper: None,
        position_sigma_m: Some(position_sigma_m),
        rotation_sigma_rad: Some(rotation_sigma_rad),
        budget,
        warnings: vec![],
        timings_ms: Default::default(),
        config_hash: config_hash(ctx.cell),
        capture_joints: None,
        seen: None,
    }
}

/// Refuses an ambiguous pose, and a grasp σ beyond the cell's limits.
fn check_pose(
    ctx: &Context,
    c: &Candidate,
    (position_sigma_m, rotation_sigma_rad): (f64, f64),
    budget: Option<&uncertainty::Budget>,
) -> Result<(), Refusal> {
    if c.ambiguous {
        let why = format!("{} pose is ambiguous", c.name);
        return Err(Refusal(Status::AmbiguousPose, why));
    }
    let s = &ctx.rc.safety;
    if !(position_sigma_m <= s.max_position_sigma_m && rotation_sigma_rad <= s.max_rotation_sigma_rad) {
        let dominant = budget.map_or("vision", |b| b.dominant());
        let why = format!(
            "σ {position_sigma_m:.4} m / {rotation_sigma_rad:.4} rad exceeds the limits ({:.4} m / {:.4} rad; mostly {dominant})",
            s.max_position_sigma_m, s.max_rotation_sigma_rad
        );
        return Err(Refusal(Status::TooUncertain, why));
    }
    Ok(())
}

/// Refuses a grasp or pre-grasp TCP outside the workspace box.
fn check_workspace(ctx: &Context, hand: &Hand) -> Result<(), Refusal> {
    let grasp = &hand.frames.base_from_tcp_grasp;
    for (name, t) in [("grasp", grasp), ("pre-grasp", &hand.pre_tcp)] {
        let p = t.translation();
        let s = &ctx.rc.safety;
        if (0..3).any(|i| p[i] < s.workspace_min_m[i] || p[i] > s.workspace_max_m[i]) {
            let why = format!(
                "{name} TCP at ({:.3}, {:.3}, {:.3}) m is outside the workspace box",
                p.x, p.y, p.z
            );
            return Err(Refusal(Status::OutsideWorkspace, why));
        }
    }
    Ok(())
}

/// The grasp's joints (nearest the current state) and the pre-grasp's (nearest the grasp's), each
/// refused when unreachable or outside the joint limits.
fn joint_targets(ctx: &Context, hand: &Hand) -> Result<(JointTarget, JointTarget), Refusal> {
    let robot = &ctx.rc.robot;
    let opts = IkOptions {
        current: ctx.req.current.as_deref(),
        force_numeric: false,
    };
    let grasp = kinematics::ik(robot, &hand.frames.base_from_flange_grasp, &opts)
        .map_err(|e| Refusal(Status::Unreachable, e.to_string()))?;
    if !grasp.solutions[0].within_limits {
        let why = "no grasp solution within the joint limits".into();
        return Err(Refusal(Status::OutsideJointLimits, why));
    }
    let pre_opts = IkOptions {
        current: Some(&grasp.solutions[0].joints_rad),
        force_numeric: false,
    };
    let pre = kinematics::ik(robot, &hand.frames.base_from_flange_pregrasp, &pre_opts)
        .map_err(|e| Refusal(Status::Unreachable, format!("pre-grasp: {e}")))?;
    if !pre.solutions[0].within_limits {
        let why = "no pre-grasp solution within the joint limits".into();
        return Err(Refusal(Status::OutsideJointLimits, why));
    }
    Ok((JointTarget::of(&grasp), JointTarget::of(&pre)))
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
    let measured = c.method.measured();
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
