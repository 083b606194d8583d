//! Kinematics and gripper use cases and their wire types: `/v1/fk`, `/v1/ik`, `/v1/gripper`
//! (and `workcell fk`, `ik`, `grip`).

use super::error::Error;
use super::request::cell_robot;
use crate::config::Cell;
use crate::error::ErrorCode;
use crate::geometry::frames::{Base, Flange, Transform};
use crate::kinematics::{self, IkOptions, Robot};
use serde::{Deserialize, Serialize};
use serde_json::Value;

/// `POST /v1/fk`: exactly one of the two joint lists.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FkRequest {
    /// Revolute joints in degrees, prismatic in metres.
    pub joints_deg: Option<Vec<f64>>,
    pub joints_rad: Option<Vec<f64>>,
}

/// ^base T_flange with the arm's manipulability there.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FkAnswer {
    pub matrix: [[f64; 4]; 4],
    pub position_m: [f64; 3],
    pub rpy_deg: [f64; 3],
    pub quat_xyzw: [f64; 4],
    pub manipulability: f64,
    /// None at a singularity (infinite condition number).
    pub condition_number: Option<f64>,
}

/// FK of internal joint values (rad / m) on `robot`.
pub fn fk_of(robot: &Robot, q: &[f64]) -> Result<FkAnswer, Error> {
    let t = kinematics::fk(robot, q)?;
    let p = super::pose::Pose::of(&t);
    let (m, c) = kinematics::manipulability_and_condition(&kinematics::jacobian_base(robot, q));
    Ok(FkAnswer {
        matrix: p.matrix,
        position_m: p.position_m,
        rpy_deg: p.rpy_deg,
        quat_xyzw: p.quat_xyzw,
        manipulability: m,
        condition_number: c.is_finite().then_some(c),
    })
}

/// Largest |q| FK takes: ten turns for a revolute joint, 1 km for a prismatic one. FK may be asked
/// about poses outside the joint limits, but not about values no joint can have (a unit mistake).
pub const MAX_REVOLUTE_RAD: f64 = 20.0 * std::f64::consts::PI;
pub const MAX_PRISMATIC_M: f64 = 1000.0;

/// The internal joint values of an FK request (400 `BAD_JOINTS` for a physically absurd value).
pub fn fk_joints(robot: &Robot, deg: Option<&[f64]>, rad: Option<&[f64]>) -> Result<Vec<f64>, Error> {
    let q = match (deg, rad) {
        (Some(d), None) => robot.joints_from_user(d),
        (None, Some(q)) => q.to_vec(),
        _ => {
            return Err(Error::new(
                ErrorCode::BadArgument,
                "give exactly one of joints_deg or joints_rad",
            ))
        }
    };
    for (i, (v, j)) in q.iter().zip(&robot.joints).enumerate() {
        let (max, unit) = match j.kind {
            kinematics::JointType::Revolute => (MAX_REVOLUTE_RAD, "ten turns"),
            kinematics::JointType::Prismatic => (MAX_PRISMATIC_M, "1 km"),
        };
        if v.abs() > max {
            return Err(Error::new(
                ErrorCode::BadJoints,
                format!(
                    "joint {} is beyond {unit}: not a joint value (a unit mistake?)",
                    i + 1
                ),
            ));
        }
    }
    Ok(q)
}

/// `POST /v1/fk` on the cell's robot.
pub fn fk(cell: &Cell, r: &FkRequest) -> Result<FkAnswer, Error> {
    let robot = cell_robot(cell)?;
    let q = fk_joints(robot, r.joints_deg.as_deref(), r.joints_rad.as_deref())?;
    fk_of(robot, &q)
}

/// `POST /v1/ik`: a flange pose and, for ranking, the current joints (a list or `"a,b,…"`).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IkRequest {
    pub matrix: Vec<Vec<f64>>,
    pub current_deg: Option<Value>,
}

/// Branch labels of a closed-form solution.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Branch {
    pub shoulder: &'static str,
    pub elbow: &'static str,
    pub wrist: &'static str,
}

/// One IK solution.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct IkSolution {
    pub joints_rad: Vec<f64>,
    /// Revolute joints in degrees, prismatic joints in metres.
    pub joints_deg: Vec<f64>,
    pub within_limits: bool,
    pub limit_margin: f64,
    pub position_residual_m: f64,
    pub rotation_residual_rad: f64,
    pub manipulability: f64,
    pub branch: Option<Branch>,
    pub singularities: Vec<&'static str>,
    pub distance_to_reference: f64,
}

impl From<&kinematics::IkSolution> for IkSolution {
    fn from(s: &kinematics::IkSolution) -> Self {
        IkSolution {
            joints_rad: s.joints_rad.clone(),
            joints_deg: s.joints_deg.clone(),
            within_limits: s.within_limits,
            limit_margin: s.limit_margin,
            position_residual_m: s.position_residual_m,
            rotation_residual_rad: s.rotation_residual_rad,
            manipulability: s.manipulability,
            branch: s.branch.as_ref().map(|b| Branch {
                shoulder: b.shoulder,
                elbow: b.elbow,
                wrist: b.wrist,
            }),
            singularities: s.singularities.clone(),
            distance_to_reference: s.distance_to_reference,
        }
    }
}

/// Every IK solution, ranked.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct IkAnswer {
    /// `closed_form` or `numeric`.
    pub solver: &'static str,
    pub solutions: Vec<IkSolution>,
    pub degenerate: bool,
}

impl From<&kinematics::IkResult> for IkAnswer {
    fn from(r: &kinematics::IkResult) -> Self {
        IkAnswer {
            solver: match r.solver {
                kinematics::Solver::ClosedForm => "closed_form",
                kinematics::Solver::Numeric => "numeric",
            },
            solutions: r.solutions.iter().map(IkSolution::from).collect(),
            degenerate: r.degenerate,
        }
    }
}

/// IK of a flange pose on `robot`; `current` (internal units) ranks the solutions.
pub fn ik_of(
    robot: &Robot,
    target: &Transform<Base, Flange>,
    current: Option<&[f64]>,
    force_numeric: bool,
) -> Result<IkAnswer, Error> {
    if let Some(c) = current {
        robot.check_joints(c)?;
    }
    let res = kinematics::ik(
        robot,
        target,
        &IkOptions {
            current,
            force_numeric,
        },
    )?;
    Ok(IkAnswer::from(&res))
}

/// `POST /v1/ik` on the cell's robot.
pub fn ik(cell: &Cell, r: &IkRequest) -> Result<IkAnswer, Error> {
    let robot = cell_robot(cell)?;
    let t = Transform::<Base, Flange>::from_nested(&r.matrix)
        .map_err(|e| Error::new(ErrorCode::BadMatrix, e.to_string()))?;
    let current = match &r.current_deg {
        Some(v) => Some(super::request::current_joints(robot, v)?),
        None => None,
    };
    ik_of(robot, &t, current.as_deref(), false)
}

/// `POST /v1/gripper`: the part's width, mass, fragility (0–1) and recognition confidence (0–1).
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GripRequest {
    pub width_m: f64,
    pub mass_kg: f64,
    pub fragility: f64,
    pub confidence: f64,
}

/// A rule that fired.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FiredRule {
    pub index: usize,
    pub rule: String,
    pub strength: f64,
}

/// The gripper command and why.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GripAnswer {
    pub opening_m: f64,
    pub force_n: f64,
    pub speed_m_s: f64,
    pub clearance_m: f64,
    /// [input, [[term, μ], …]] per input.
    pub memberships: Vec<(String, Vec<(String, f64)>)>,
    pub fired_rules: Vec<FiredRule>,
    pub warnings: Vec<String>,
}

impl From<&crate::fuzzy::gripper::GripCommand> for GripAnswer {
    fn from(c: &crate::fuzzy::gripper::GripCommand) -> Self {
        GripAnswer {
            opening_m: c.opening_m,
            force_n: c.force_n,
            speed_m_s: c.speed_m_s,
            clearance_m: c.clearance_m,
            memberships: c.memberships.clone(),
            fired_rules: c
                .fired_rules
                .iter()
                .map(|r| FiredRule {
                    index: r.index,
                    rule: r.rule.clone(),
                    strength: r.strength,
                })
                .collect(),
            warnings: c.warnings.clone(),
        }
    }
}

/// The command of `gripper` for a request.
pub fn grip_with(gripper: &crate::fuzzy::gripper::Gripper, r: &GripRequest) -> Result<GripAnswer, Error> {
    if [r.width_m, r.mass_kg, r.fragility, r.confidence]
        .iter()
        .any(|v| !v.is_finite())
    {
        return Err(Error::new(ErrorCode::NotFinite, "gripper inputs must be finite"));
    }
    let input = crate::fuzzy::gripper::GripInput {
        width_m: r.width_m,
        mass_kg: r.mass_kg,
        fragility: r.fragility,
        confidence: r.confidence,
    };
    Ok(GripAnswer::from(&gripper.command(&input)?))
}

/// `POST /v1/gripper` with the cell's gripper.
pub fn grip(cell: &Cell, r: &GripRequest) -> Result<GripAnswer, Error> {
    let rc = cell
        .robot
        .as_ref()
        .ok_or_else(|| Error::new(ErrorCode::NotConfigured, "the cell has no gripper"))?;
    grip_with(&rc.gripper, r)
}
