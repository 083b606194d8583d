//! Robot kinematics: DH forward kinematics, Jacobians, singularities and every IK solution.
//!
//! Joint values `q` are radians (revolute) or metres (prismatic). The DH joint angle is
//! θ = q + theta_offset, so "90+θ2" in a book table is `theta_offset_deg = 90`.
//!
//! # IK contract
//! - Closed form when the DH table has a known structure ([`analytic::detect`]), else numeric DLS.
//! - Every root is checked by FK; its residuals are reported. Closed-form roots reproduce the pose to
//!   ≤ 1e-9, numeric ones to ≤ 1e-9 (converged to 1e-12, accepted up to 1e-9).
//! - Roots are unique modulo 2π per revolute joint. Each is reported in the 2π variant that lies
//!   within the joint limits and is nearest to the reference state (current joints, else zero);
//!   when no variant is within the limits it is wrapped to (−π, π] and `within_limits` is false.
//! - Ranking: within limits first; then the weighted joint distance Σ wᵢ|qᵢ − refᵢ| to the reference
//!   (current joints, else the zero configuration); ties (within 1e-9) broken by the joint values
//!   compared lexicographically.

pub mod analytic;
pub mod dh;
pub mod numeric;
pub mod robot;

pub use dh::{fk, fk_to_last, jacobian_base, jacobian_hand, manipulability_and_condition};
pub use robot::{DhConvention, Joint, JointType, Robot, SHIPPED};

use crate::geometry::frames::{wrap_pi, Base, Flange, Transform};
use dh::Pose;
use std::f64::consts::PI;

/// Errors of the kinematics area.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum KinError {
    #[error("unknown robot `{name}` (shipped: {known:?}; or give a path to a .toml file)")]
    UnknownRobot { name: String, known: Vec<String> },
    #[error("{file}: key `{key}`: {reason}")]
    RobotFile {
        file: String,
        key: String,
        reason: String,
    },
    #[error("expected {expected} joint values, got {got}")]
    BadJoints { expected: usize, got: usize },
    #[error("{what} is not finite")]
    NotFinite { what: String },
    #[error("target unreachable: {reason}")]
    Unreachable {
        reason: String,
        wrist_distance_m: f64,
        reach_min_m: f64,
        reach_max_m: f64,
    },
}

impl KinError {
    /// Stable machine-readable code.
    pub fn code(&self) -> crate::error::ErrorCode {
        match self {
            KinError::UnknownRobot { .. } => crate::error::ErrorCode::UnknownRobot,
            KinError::RobotFile { .. } => crate::error::ErrorCode::BadConfig,
            KinError::BadJoints { .. } => crate::error::ErrorCode::BadJoints,
            KinError::NotFinite { .. } => crate::error::ErrorCode::NotFinite,
            KinError::Unreachable { .. } => crate::error::ErrorCode::Unreachable,
        }
    }
}

/// Residual above which a root is discarded (m and rad).
pub const ACCEPT_RESIDUAL: f64 = 1e-9;
/// Two roots closer than this in every joint (after wrapping) are the same solution.
const DEDUP_TOL: f64 = 1e-6;
/// sin θ5 (or the analogous wrist measure) below this is reported as the `wrist` singularity.
pub const SINGULAR_TOL: f64 = 1e-3;

/// Which solver produced the solutions.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Solver {
    ClosedForm,
    Numeric,
}

/// Branch labels (closed-form arms only).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Branch {
    /// `front` when the wrist centre is on the +x₁ side of the shoulder, else `back`.
    pub shoulder: &'static str,
    /// `up` when the elbow lies above the shoulder–wrist line (measured toward the base +z), else `down`.
    pub elbow: &'static str,
    /// `no_flip` when sin θ₅ ≥ 0 (DH angle), else `flip`.
    pub wrist: &'static str,
}

/// One IK solution.
#[derive(Debug, Clone)]
pub struct IkSolution {
    pub joints_rad: Vec<f64>,
    pub joints_deg: Vec<f64>,
    pub within_limits: bool,
    /// Smallest distance to a joint limit (rad or m; negative when outside).
    pub limit_margin: f64,
    pub position_residual_m: f64,
    pub rotation_residual_rad: f64,
    /// Yoshikawa manipulability √det(J Jᵀ) (|det J| for 6 joints) at the flange.
    pub manipulability: f64,
    pub branch: Option<Branch>,
    /// Named singularities near this configuration (`wrist`, `elbow`, `shoulder`), sorted.
    pub singularities: Vec<&'static str>,
    /// Weighted joint distance to the reference state used for ranking.
    pub distance_to_reference: f64,
}

/// All IK solutions, ranked.
#[derive(Debug, Clone)]
pub struct IkResult {
    pub solver: Solver,
    pub solutions: Vec<IkSolution>,
    /// True when the pose is degenerate (e.g. θ5 = 0 on a 6-axis arm): infinitely many solutions
    /// exist and the ones returned follow the documented rule.
    pub degenerate: bool,
}

/// Options for [`ik`].
#[derive(Debug, Clone, Default)]
pub struct IkOptions<'a> {
    /// Current joint state: used for ranking, the 2π variant choice and degenerate joints.
    pub current: Option<&'a [f64]>,
    /// Force the numeric solver even when a closed form exists.
    pub force_numeric: bool,
}

fn check_target(t: &Transform<Base, Flange>) -> Result<(), KinError> {
    let rows = t.to_rows();
    if rows.iter().flatten().any(|v| !v.is_finite()) {
        return Err(KinError::NotFinite {
            what: "target pose".into(),
        });
    }
    Ok(())
}

/// Inverse kinematics: every solution for ^base T_flange = `target`, ranked.
pub fn ik(robot: &Robot, target: &Transform<Base, Flange>, opts: &IkOptions) -> Result<IkResult, KinError> {
    check_target(target)?;
    let n = robot.dof();
    // On the stack: a robot has at most 12 joints (checked at load).
    let mut reference_buf = [0.0f64; 12];
    if let Some(c) = opts.current {
        robot.check_joints(c)?;
        reference_buf[..n].copy_from_slice(c);
    }
    let reference = &reference_buf[..n];
    let base_from_last = *target * robot.flange_from_last;
    let goal = Pose {
        r: *base_from_last.rotation(),
        p: *base_from_last.translation(),
    };

    let structure = if opts.force_numeric {
        None
    } else {
        analytic::detect(robot)
    };
    let (solver, raw, degenerate) = raw_roots(robot, structure, &goal, reference)?;
    let mut sols = verified(robot, raw, &goal, reference, structure);
    if sols.is_empty() {
        return Err(no_solution(robot, solver, &goal));
    }
    rank(&mut sols);
    Ok(IkResult {
        solver,
        solutions: sols,
        degenerate,
    })
}

/// The roots of `goal` before verification: closed form for a known `structure`, else numeric;
/// with the solver and whether a root is degenerate.
fn raw_roots(
    robot: &Robot,
    structure: Option<analytic::Structure>,
    goal: &Pose,
    reference: &[f64],
) -> Result<(Solver, Vec<Vec<f64>>, bool), KinError> {
    Ok(match structure {
        Some(s) => {
            let reference6: [f64; 6] = std::array::from_fn(|i| reference[i]);
            match analytic::solve(robot, s, goal, &reference6) {
                Ok(roots) => {
                    let deg = roots.iter().any(|r| r.degenerate);
                    (
                        Solver::ClosedForm,
                        roots.into_iter().map(|r| r.q.to_vec()).collect(),
                        deg,
                    )
                }
                Err(e) => {
                    return Err(KinError::Unreachable {
                        reason: e.reason,
                        wrist_distance_m: e.wrist_distance_m,
                        reach_min_m: e.reach_min_m,
                        reach_max_m: e.reach_max_m,
                    })
                }
            }
        }
        None => {
            let roots = numeric::solve_all(robot, goal, reference);
            (Solver::Numeric, roots, false)
        }
    })
}

/// The roots that FK shows reproduce `goal`, each in its 2π variant nearest `reference` and
/// described, duplicates left out.
fn verified(
    robot: &Robot,
    raw: Vec<Vec<f64>>,
    goal: &Pose,
    reference: &[f64],
    structure: Option<analytic::Structure>,
) -> Vec<IkSolution> {
    let mut sols: Vec<IkSolution> = Vec::with_capacity(raw.len());
    let mut frames = [Pose::IDENTITY; 13];
    // Closed-form roots come in pairs that differ only in the wrist: the frames of the joints
    // they share are kept from the previous root (FK is most of the verification's cost).
    let mut prev = [f64::NAN; 12];
    for q in raw {
        if q.iter().any(|v| !v.is_finite()) {
            continue;
        }
        let n = robot.dof();
        let shared = prev
            .iter()
            .zip(&q)
            .take_while(|(a, b)| a.to_bits() == b.to_bits())
            .count()
            .min(n.saturating_sub(1));
        dh::frames_fixed_from(robot, &q, &mut frames, shared);
        prev[..n].copy_from_slice(&q);
        let dp = (frames[n].p - goal.p).norm();
        let dr = crate::geometry::frames::rotation_angle(&(frames[n].r.transpose() * goal.r));
        if !(dp <= ACCEPT_RESIDUAL && dr <= ACCEPT_RESIDUAL) {
            continue;
        }
        let mut q = q;
        choose_variant(robot, &mut q, reference);
        if is_duplicate(robot, &sols, &q) {
            continue;
        }
        sols.push(describe(
            robot,
            q,
            &frames,
            (dp, dr),
            reference,
            structure.is_some(),
            structure == Some(analytic::Structure::SphericalWrist),
        ));
    }
    sols
}

/// Same root as one already kept: every joint equal modulo 2π (revolute) within DEDUP_TOL.
fn is_duplicate(robot: &Robot, sols: &[IkSolution], q: &[f64]) -> bool {
    sols.iter().any(|s| {
        s.joints_rad.iter().zip(q).zip(&robot.joints).all(|((a, b), j)| {
            let d = a - b;
            d.abs() < DEDUP_TOL
                || (j.kind == JointType::Revolute && d.abs() > PI && wrap_pi(d).abs() < DEDUP_TOL)
        })
    })
}

/// Why no root reproduced `goal`, with the reach bound.
fn no_solution(robot: &Robot, solver: Solver, goal: &Pose) -> KinError {
    let reach = robot.reach_bound_m();
    let dist = goal.p.norm();
    KinError::Unreachable {
        reason: match solver {
            Solver::Numeric => format!(
                "numeric solver found no root from {} seeds; target is {:.6} m from the base origin, reach bound {:.6} m",
                numeric::HALTON_SEEDS + 2,
                dist,
                reach
            ),
            Solver::ClosedForm => "no closed-form root reproduced the pose".into(),
        },
        wrist_distance_m: dist,
        reach_min_m: 0.0,
        reach_max_m: reach,
    }
}

/// Ranks solutions in place (see the module docs). The order is found on indices and applied once,
/// so the solutions themselves are moved at most once each.
pub fn rank(sols: &mut [IkSolution]) {
    let mut order: [usize; 64] = std::array::from_fn(|i| i);
    if sols.len() > order.len() {
        return rank_slow(sols);
    }
    let order = &mut order[..sols.len()];
    order.sort_by(|&i, &j| compare(&sols[i], &sols[j]));
    // Apply the permutation by cycles: position k takes the solution at order[k].
    let mut done = [false; 64];
    for start in 0..order.len() {
        if done[start] || order[start] == start {
            continue;
        }
        let mut k = start;
        loop {
            done[k] = true;
            let next = order[k];
            if next == start {
                break;
            }
            sols.swap(k, next);
            k = next;
        }
    }
}

fn rank_slow(sols: &mut [IkSolution]) {
    sols.sort_by(compare);
}

fn compare(a: &IkSolution, b: &IkSolution) -> std::cmp::Ordering {
    b.within_limits
        .cmp(&a.within_limits)
        .then_with(|| {
            if (a.distance_to_reference - b.distance_to_reference).abs() <= 1e-9 {
                std::cmp::Ordering::Equal
            } else {
                a.distance_to_reference.total_cmp(&b.distance_to_reference)
            }
        })
        .then_with(|| {
            a.joints_rad
                .iter()
                .zip(&b.joints_rad)
                .map(|(x, y)| x.total_cmp(y))
                .find(|o| o.is_ne())
                .unwrap_or(std::cmp::Ordering::Equal)
        })
}

/// Picks, per revolute joint, the 2π variant within limits nearest to the reference.
fn choose_variant(robot: &Robot, q: &mut [f64], reference: &[f64]) {
    for ((v, j), &r) in q.iter_mut().zip(&robot.joints).zip(reference) {
        *v = {
            let v = *v;
            if j.kind != JointType::Revolute {
                continue;
            }
            let base = wrap_pi(v);
            if j.max - j.min < 2.0 * PI && base >= j.min - 1e-12 && base <= j.max + 1e-12 {
                // The range holds at most one turn's variant, and this is it.
                base
            } else {
                let mut best: Option<f64> = None;
                let kmin = ((j.min - base) / (2.0 * PI)).floor() as i64 - 1;
                let kmax = ((j.max - base) / (2.0 * PI)).ceil() as i64 + 1;
                for k in kmin..=kmax {
                    let c = base + 2.0 * PI * k as f64;
                    if c >= j.min - 1e-12
                        && c <= j.max + 1e-12
                        && best.is_none_or(|b| (c - r).abs() < (b - r).abs())
                    {
                        best = Some(c);
                    }
                }
                best.unwrap_or(base)
            }
        };
    }
}

fn weighted_distance(robot: &Robot, q: &[f64], reference: &[f64]) -> f64 {
    robot
        .joints
        .iter()
        .zip(q)
        .zip(reference)
        .map(|((j, a), b)| j.weight * (a - b).abs())
        .sum()
}

/// Builds the reported solution; `frames` are ^0T_0..^0T_n of `q` (any 2π variant) and
/// `(dp, dr)` its residuals.
fn describe(
    robot: &Robot,
    q: Vec<f64>,
    frames: &[Pose; 13],
    (dp, dr): (f64, f64),
    reference: &[f64],
    closed_form: bool,
    spherical_wrist: bool,
) -> IkSolution {
    let n = robot.dof();
    let m = if spherical_wrist {
        spherical_det(frames).abs()
    } else if n == 6 && robot.flange_from_last == Transform::identity() {
        // Fast path: stack-allocated 6×6 Jacobian at the last frame (= the flange).
        det6(&dh::jacobian_fixed::<6>(robot, frames)).abs()
    } else {
        let tip = dh::flange_pose(robot, &frames[n]).p;
        manipulability(&dh::jacobian_from_frames(robot, &frames[..=n], &tip))
    };
    let frames = &frames[..=n];
    let margin = robot.limit_margin(&q);
    let (branch, singularities) = if closed_form {
        branch_and_singularities(robot, &q, frames)
    } else {
        (None, vec![])
    };
    IkSolution {
        // Revolute joints in degrees, prismatic in metres (the field name says deg for the rotary axes).
        joints_deg: robot.joints_to_user(&q),
        within_limits: margin >= -1e-12,
        limit_margin: margin,
        position_residual_m: dp,
        rotation_residual_rad: dr,
        manipulability: m,
        branch,
        singularities,
        distance_to_reference: weighted_distance(robot, &q, reference),
        joints_rad: q,
    }
}

/// det J of a 6R arm whose last three axes meet at the wrist centre (the origin of frame 5): taken
/// about the wrist centre — det J does not depend on the reference point — J is block triangular,
/// so det J = det[z_i × (w − o_i)]_{i=0..2} · z₃·(z₄ × z₅). Equal to the 6×6 elimination to round-off,
/// at a fraction of its cost.
fn spherical_det(frames: &[Pose; 13]) -> f64 {
    let w = frames[5].p;
    let z = |i: usize| -> nalgebra::Vector3<f64> { frames[i].r.column(2).into_owned() };
    let c = |i: usize| z(i).cross(&(w - frames[i].p));
    let upper = nalgebra::Matrix3::from_columns(&[c(0), c(1), c(2)]).determinant();
    upper * z(3).dot(&z(4).cross(&z(5)))
}

/// Determinant of a 6×6 matrix by Gaussian elimination with partial pivoting on the stack
/// (about twice as fast as a general LU for this one use).
pub(crate) fn det6(m: &nalgebra::Matrix6<f64>) -> f64 {
    let mut a = [[0.0f64; 6]; 6];
    for (r, row) in a.iter_mut().enumerate() {
        for (c, v) in row.iter_mut().enumerate() {
            *v = m[(r, c)];
        }
    }
    let mut det = 1.0;
    for col in 0..6 {
        let mut p = col;
        for r in col + 1..6 {
            if a[r][col].abs() > a[p][col].abs() {
                p = r;
            }
        }
        if a[p][col] == 0.0 {
            return 0.0;
        }
        if p != col {
            a.swap(p, col);
            det = -det;
        }
        let pivot = a[col][col];
        det *= pivot;
        let pivot_row = a[col];
        for row in a.iter_mut().skip(col + 1) {
            let f = row[col] / pivot;
            if f != 0.0 {
                for (x, p) in row.iter_mut().zip(pivot_row.iter()).skip(col + 1) {
                    *x -= f * p;
                }
            }
        }
    }
    det
}

/// √det(J Jᵀ): |det J| for square Jacobians (cheap LU), else through the 6×6 Gram matrix.
pub fn manipulability(j: &nalgebra::DMatrix<f64>) -> f64 {
    if j.nrows() == j.ncols() {
        j.clone().lu().determinant().abs()
    } else {
        (j * j.transpose()).determinant().max(0.0).sqrt()
    }
}

/// Branch labels and named singularities for 6R arms with a closed form.
fn branch_and_singularities(
    robot: &Robot,
    q: &[f64],
    frames: &[Pose],
) -> (Option<Branch>, Vec<&'static str>) {
    // Wrist centre: origin of frame 5 (where axes 5 and 6 meet; for the spherical wrist also axis 4).
    let wc = frames[5].p;
    let shoulder = frames[1].p;
    let x1 = frames[1].r.column(0).into_owned();
    let z1 = frames[1].r.column(2).into_owned(); // joint-2 axis
    let elbow_pt = frames[2].p;
    let sw = wc - shoulder;
    let mut m = z1.cross(&sw);
    if m.z < 0.0 || (m.z == 0.0 && m.x < 0.0) {
        m = -m;
    }
    let theta5 = q[4] + robot.joints[4].theta_offset_rad;
    let s5 = theta5.sin();
    let branch = Branch {
        shoulder: if sw.dot(&x1) >= 0.0 { "front" } else { "back" },
        elbow: if (elbow_pt - shoulder).dot(&m) >= 0.0 {
            "up"
        } else {
            "down"
        },
        wrist: if s5 >= 0.0 { "no_flip" } else { "flip" },
    };
    let mut sing = Vec::new();
    // Elbow: the wrist centre's distance from the shoulder is extremal in θ3 (stretched / folded):
    // the link-2 and forearm vectors are parallel.
    let flat = |v: nalgebra::Vector3<f64>| v - z1 * z1.dot(&v); // projection onto the arm plane
    let upper = flat(elbow_pt - shoulder);
    let fore = flat(wc - elbow_pt);
    let sin_elbow = upper.cross(&fore).norm() / (upper.norm() * fore.norm()).max(1e-300);
    let base_axis_dist = (wc.x * wc.x + wc.y * wc.y).sqrt();
    // Shoulder: the wrist centre on the base axis (offset arms: on the offset cylinder).
    let offset = robot.joints[1].d_m + robot.joints[2].d_m + robot.joints[2].cos_alpha * robot.joints[3].d_m;
    if (base_axis_dist - offset.abs()).abs() < SINGULAR_TOL * robot.reach_bound_m().max(1e-3) {
        sing.push("shoulder");
    }
    if sin_elbow < SINGULAR_TOL {
        sing.push("elbow");
    }
    if s5.abs() < SINGULAR_TOL {
        sing.push("wrist");
    }
    sing.sort_unstable();
    (Some(branch), sing)
}
