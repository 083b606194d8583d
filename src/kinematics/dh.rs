//! Forward kinematics as the DH product (Niku Eq. 2.53–2.55) and the Jacobian (Ch. 5).

use super::robot::{exact_sin_cos, DhConvention, JointType, Robot};
use crate::geometry::frames::{Base, Flange, LastLink, Transform};
use nalgebra::{Matrix3, Vector3};

/// A frame as rotation + position (internal, untyped; the public API types it).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Pose {
    pub r: Matrix3<f64>,
    pub p: Vector3<f64>,
}

impl Pose {
    pub const IDENTITY: Pose = Pose {
        r: Matrix3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0),
        p: Vector3::new(0.0, 0.0, 0.0),
    };
    #[inline]
    pub fn mul(&self, o: &Pose) -> Pose {
        Pose {
            r: self.r * o.r,
            p: self.r * o.p + self.p,
        }
    }
}

/// A standard-DH link transform from the sine and cosine of its DH angle θ (offset included) and its
/// offset d along z.
#[inline]
pub(crate) fn standard_link(j: &super::robot::Joint, st: f64, ct: f64, d: f64) -> Pose {
    let (sa, ca) = (j.sin_alpha, j.cos_alpha);
    Pose {
        r: Matrix3::new(ct, -st * ca, st * sa, st, ct * ca, -ct * sa, 0.0, sa, ca),
        p: Vector3::new(j.a_m * ct, j.a_m * st, d),
    }
}

/// The link transform A_i for joint `i` at joint value `q`.
#[inline]
pub(crate) fn link_pose(robot: &Robot, i: usize, q: f64) -> Pose {
    let j = &robot.joints[i];
    let (theta, d) = match j.kind {
        JointType::Revolute => (q + j.theta_offset_rad, j.d_m),
        JointType::Prismatic => (j.theta_offset_rad, j.d_m + q),
    };
    let (st, ct) = if j.kind == JointType::Prismatic {
        exact_sin_cos(theta)
    } else {
        theta.sin_cos()
    };
    let (sa, ca) = (j.sin_alpha, j.cos_alpha);
    let a = j.a_m;
    match robot.convention {
        DhConvention::StandardDh => standard_link(j, st, ct, d),
        DhConvention::ModifiedDh => Pose {
            r: Matrix3::new(ct, -st, 0.0, st * ca, ct * ca, -sa, st * sa, ct * sa, ca),
            p: Vector3::new(a, -sa * d, ca * d),
        },
    }
}

/// ^0 T_n, the last DH frame, for joint values `q` (no checks; `q.len() == dof`).
#[inline]
pub(crate) fn fk_last(robot: &Robot, q: &[f64]) -> Pose {
    let mut t = Pose::IDENTITY;
    for (i, &qi) in q.iter().enumerate() {
        t = t.mul(&link_pose(robot, i, qi));
    }
    t
}

/// All frames ^0 T_0 … ^0 T_n.
pub(crate) fn fk_frames(robot: &Robot, q: &[f64]) -> Vec<Pose> {
    let mut out = Vec::with_capacity(q.len() + 1);
    let mut t = Pose::IDENTITY;
    out.push(t);
    for (i, &qi) in q.iter().enumerate() {
        t = t.mul(&link_pose(robot, i, qi));
        out.push(t);
    }
    out
}

pub(crate) fn flange_pose(robot: &Robot, last: &Pose) -> Pose {
    let lf = robot.flange_from_last.inverse();
    last.mul(&Pose {
        r: *lf.rotation(),
        p: *lf.translation(),
    })
}

/// Forward kinematics to the last DH frame.
pub fn fk_to_last(robot: &Robot, q: &[f64]) -> Transform<Base, LastLink> {
    let t = fk_last(robot, q);
    Transform::from_parts_unchecked(t.r, t.p)
}

/// Forward kinematics: ^base T_flange for joint values `q` (rad for revolute, m for prismatic).
pub fn fk(robot: &Robot, q: &[f64]) -> Result<Transform<Base, Flange>, super::KinError> {
    robot.check_joints(q)?;
    let t = flange_pose(robot, &fk_last(robot, q));
    Ok(Transform::from_parts_unchecked(t.r, t.p))
}

/// Frames ^0T_0..^0T_n on the stack (n ≤ 12).
pub(crate) fn frames_fixed(robot: &Robot, q: &[f64], out: &mut [Pose; 13]) {
    frames_fixed_from(robot, q, out, 0);
}

/// As [`frames_fixed`], `out[0..=keep]` already holding the frames of a `q` whose first `keep` joint
/// values are these.
pub(crate) fn frames_fixed_from(robot: &Robot, q: &[f64], out: &mut [Pose; 13], keep: usize) {
    if keep == 0 {
        out[0] = Pose::IDENTITY;
    }
    for (i, &qi) in q.iter().enumerate().skip(keep) {
        let j = &robot.joints[i];
        out[i + 1] = if robot.convention == DhConvention::StandardDh && j.kind == JointType::Revolute {
            // R·A_i with A_i's structure: x' = c·x + s·y, y' = cα·(−s·x + c·y) + sα·z,
            // z' = sα·(s·x − c·y) + cα·z, p' = p + a·x' + d·z (x, y, z the columns of R).
            let (st, ct) = (qi + j.theta_offset_rad).sin_cos();
            let f = &out[i];
            let (x, y, z) = (f.r.column(0), f.r.column(1), f.r.column(2));
            let x1 = x * ct + y * st;
            let w = y * ct - x * st;
            let y1 = w * j.cos_alpha + z * j.sin_alpha;
            let z1 = z * j.cos_alpha - w * j.sin_alpha;
            Pose {
                p: f.p + x1 * j.a_m + z * j.d_m,
                r: Matrix3::from_columns(&[x1, y1, z1]),
            }
        } else {
            out[i].mul(&link_pose(robot, i, qi))
        };
    }
}

pub(crate) fn jacobian_fixed<const N: usize>(
    robot: &Robot,
    frames: &[Pose; 13],
) -> nalgebra::SMatrix<f64, 6, N> {
    let tip = frames[N].p;
    let mut j = nalgebra::SMatrix::<f64, 6, N>::zeros();
    for i in 0..N {
        let f = match robot.convention {
            DhConvention::StandardDh => &frames[i],
            DhConvention::ModifiedDh => &frames[i + 1],
        };
        let z: Vector3<f64> = f.r.column(2).into_owned();
        match robot.joints[i].kind {
            JointType::Revolute => {
                let v = z.cross(&(tip - f.p));
                j.fixed_view_mut::<3, 1>(0, i).copy_from(&v);
                j.fixed_view_mut::<3, 1>(3, i).copy_from(&z);
            }
            JointType::Prismatic => j.fixed_view_mut::<3, 1>(0, i).copy_from(&z),
        }
    }
    j
}

/// Geometric Jacobian in the base frame, rows [vx vy vz ωx ωy ωz] (the book's D = J·Dθ order),
/// for the origin of the flange frame. Dynamic width: one column per joint.
pub fn jacobian_base(robot: &Robot, q: &[f64]) -> nalgebra::DMatrix<f64> {
    let frames = fk_frames(robot, q);
    // cannot fire: `fk_frames` always returns the base frame first.
    let tip = flange_pose(robot, frames.last().expect("at least one frame")).p;
    jacobian_from_frames(robot, &frames, &tip)
}

pub(crate) fn jacobian_from_frames(
    robot: &Robot,
    frames: &[Pose],
    tip: &Vector3<f64>,
) -> nalgebra::DMatrix<f64> {
    let n = robot.dof();
    let mut j = nalgebra::DMatrix::zeros(6, n);
    for i in 0..n {
        // The joint axis: z of frame i−1 (standard) or of frame i (modified).
        let f = match robot.convention {
            DhConvention::StandardDh => &frames[i],
            DhConvention::ModifiedDh => &frames[i + 1],
        };
        let z = f.r.column(2).into_owned();
        match robot.joints[i].kind {
            JointType::Revolute => {
                let v = z.cross(&(tip - f.p));
                j.fixed_view_mut::<3, 1>(0, i).copy_from(&v);
                j.fixed_view_mut::<3, 1>(3, i).copy_from(&z);
            }
            JointType::Prismatic => {
                j.fixed_view_mut::<3, 1>(0, i).copy_from(&z);
            }
        }
    }
    j
}

/// The book's hand-frame Jacobian ^T J (Paul, Eq. 5.25–5.28): the base Jacobian with both
/// blocks expressed in the flange frame's axes.
pub fn jacobian_hand(robot: &Robot, q: &[f64]) -> nalgebra::DMatrix<f64> {
    let frames = fk_frames(robot, q);
    // cannot fire: `fk_frames` always returns the base frame first.
    let fl = flange_pose(robot, frames.last().expect("frames"));
    let mut j = jacobian_from_frames(robot, &frames, &fl.p);
    let rt = fl.r.transpose();
    for c in 0..j.ncols() {
        let v = rt * j.fixed_view::<3, 1>(0, c);
        let w = rt * j.fixed_view::<3, 1>(3, c);
        j.fixed_view_mut::<3, 1>(0, c).copy_from(&v);
        j.fixed_view_mut::<3, 1>(3, c).copy_from(&w);
    }
    j
}

/// Yoshikawa manipulability √det(J Jᵀ) and the 2-norm condition number σmax/σmin of J
/// (∞ at a singularity).
pub fn manipulability_and_condition(j: &nalgebra::DMatrix<f64>) -> (f64, f64) {
    let svd = j.clone().svd(false, false);
    let s = svd.singular_values;
    let m = if j.ncols() >= j.nrows() {
        s.iter().product::<f64>()
    } else {
        0.0
    };
    let smax = s.iter().cloned().fold(0.0, f64::max);
    let smin = s.iter().cloned().fold(f64::INFINITY, f64::min);
    let cond = if smin > 1e-300 { smax / smin } else { f64::INFINITY };
    (m.abs(), cond)
}
