//! Closed-form inverse kinematics.
//!
//! Two structures are recognised from the DH table (standard DH, 6 revolute joints):
//! - [`Structure::Niku`]: the book's articulated arm (Table 2.4): α = (90, 0, 0, −90, 90, 0)°, all d = 0,
//!   a₁ = a₅ = a₆ = 0. Solved with Eqs. 2.64–2.78, up to 8 branches.
//! - [`Structure::SphericalWrist`]: a spherical wrist (a₄ = a₅ = a₆ = d₅ = 0, α₆ = 0, |sin α₄| =
//!   |sin α₅| = 1) on a shoulder with parallel joints 2 and 3 (α₂ = 0, a₂ ≠ 0) and any shoulder / elbow
//!   offsets (PUMA 560, ABB IRB 120, KUKA KR …). Wrist centre p_w = p − d₆·a; θ₁ from the lateral offset
//!   (A sinθ + B cosθ = C, two roots), θ₃ from the shoulder–wrist distance (two roots), θ₂ from the
//!   planar angle, θ₄ θ₅ θ₆ from R₃₆ = R₀₃ᵀ R₀₆ (two roots). Up to 8 branches.
//!
//! Degenerate inputs get a documented rule instead of atan2(0, 0): the undetermined joint (θ₁ when the
//! wrist centre is on the base axis, θ₆ resp. θ₄ when the wrist axes align) is held at the reference
//! value (current joint state, else 0) and the result is flagged degenerate.

use super::dh::{link_pose, standard_link, Pose};
use super::robot::{DhConvention, Joint, JointType, Robot};
use nalgebra::{Matrix3, Vector3};
use std::f64::consts::PI;

/// Below this, a quantity that decides a branch (hypot of an atan2's arguments) counts as zero.
const DEGENERATE_TOL: f64 = 1e-10;
/// |C| may exceed the amplitude D by this (relative) before a root is declared unreachable; absorbs
/// round-off at a stretched elbow.
const REACH_TOL: f64 = 1e-12;

/// Which closed form fits a robot.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Structure {
    Niku,
    SphericalWrist,
}

fn near(a: f64, b: f64) -> bool {
    (a - b).abs() < 1e-12
}

/// Detects a closed-form structure for `robot` (ignoring the flange transform, handled by the caller).
pub fn detect(robot: &Robot) -> Option<Structure> {
    if robot.dof() != 6
        || robot.convention != DhConvention::StandardDh
        || robot.joints.iter().any(|j| j.kind != JointType::Revolute)
    {
        return None;
    }
    let j = &robot.joints;
    let sa: [f64; 6] = std::array::from_fn(|i| j[i].sin_alpha);
    let ca: [f64; 6] = std::array::from_fn(|i| j[i].cos_alpha);
    let niku = near(sa[0], 1.0)
        && near(sa[1], 0.0)
        && near(ca[1], 1.0)
        && near(sa[2], 0.0)
        && near(ca[2], 1.0)
        && near(sa[3], -1.0)
        && near(sa[4], 1.0)
        && near(sa[5], 0.0)
        && near(ca[5], 1.0)
        && j.iter().all(|j| j.d_m == 0.0)
        && j[0].a_m == 0.0
        && j[4].a_m == 0.0
        && j[5].a_m == 0.0
        && j[1].a_m > 0.0
        && j[2].a_m > 0.0;
    if niku {
        return Some(Structure::Niku);
    }
    let spherical = j[3].a_m == 0.0
        && j[4].a_m == 0.0
        && j[5].a_m == 0.0
        && j[4].d_m == 0.0
        && near(sa[5], 0.0)
        && near(ca[5], 1.0)
        && near(sa[3].abs(), 1.0)
        && near(sa[4].abs(), 1.0)
        && near(sa[1], 0.0)
        && near(ca[1], 1.0)
        && j[1].a_m != 0.0
        && sa[0].abs() > 0.5;
    spherical.then_some(Structure::SphericalWrist)
}

/// One raw closed-form root in DH joint variables q (offsets removed), before limit handling.
#[derive(Debug, Clone)]
pub struct Root {
    pub q: [f64; 6],
    pub degenerate: bool,
}

/// Why no root exists, with numbers.
#[derive(Debug, Clone, PartialEq)]
pub struct NoRoot {
    pub reason: String,
    pub wrist_distance_m: f64,
    pub reach_min_m: f64,
    pub reach_max_m: f64,
}

/// Solves A·sinθ + B·cosθ = C (App. A.3, Method 1): both roots, or None when |C| > √(A²+B²).
fn sin_cos_eq(a: f64, b: f64, c: f64) -> Option<[f64; 2]> {
    let d = (a * a + b * b).sqrt(); // lengths in metres: no overflow for hypot to guard
    if d < DEGENERATE_TOL {
        return None;
    }
    let ratio = c / d;
    if ratio.abs() > 1.0 + REACH_TOL {
        return None;
    }
    let s = ratio.clamp(-1.0, 1.0).asin();
    let phi = b.atan2(a);
    Some([s - phi, PI - s - phi])
}

/// Closed-form IK for the last DH frame pose `target` (^0 T_n). `reference` holds DH q values used
/// for degenerate joints.
pub(crate) fn solve(
    robot: &Robot,
    structure: Structure,
    target: &Pose,
    reference: &[f64; 6],
) -> Result<Vec<Root>, NoRoot> {
    let offs: [f64; 6] = std::array::from_fn(|i| robot.joints[i].theta_offset_rad);
    // Reference in DH θ space.
    let theta_ref: [f64; 6] = std::array::from_fn(|i| reference[i] + offs[i]);
    let roots = match structure {
        Structure::Niku => niku(robot, target, &theta_ref),
        Structure::SphericalWrist => spherical(robot, target, &theta_ref),
    }?;
    Ok(roots
        .into_iter()
        .map(|(theta, degenerate)| Root {
            q: std::array::from_fn(|i| theta[i] - offs[i]),
            degenerate,
        })
        .collect())
}

/// The book's Eq. 2.64–2.78 for the Table 2.4 arm (θ here are DH angles).
fn niku(robot: &Robot, t: &Pose, theta_ref: &[f64; 6]) -> Result<Vec<([f64; 6], bool)>, NoRoot> {
    let a2 = robot.joints[1].a_m;
    let a3 = robot.joints[2].a_m;
    let (px, py) = (t.p.x, t.p.y);
    let mut out = Vec::with_capacity(8);
    let mut best_dist = f64::NAN;
    let shoulder_degenerate = px.hypot(py) < DEGENERATE_TOL;
    let t1s: Vec<f64> = if shoulder_degenerate {
        vec![theta_ref[0], theta_ref[0] + PI]
    } else {
        let t1 = py.atan2(px);
        vec![t1, t1 + PI]
    };
    for t1 in t1s {
        let branch = NikuBranch::new(robot, t, theta_ref, t1, shoulder_degenerate);
        for t234 in branch.t234s() {
            branch.push_roots(t234, &mut best_dist, &mut out);
        }
    }
    if !out.is_empty() {
        return Ok(out);
    }
    Err(NoRoot {
        reason: format!(
            "wrist point is {:.6} m from the shoulder; reachable range is [{:.6}, {:.6}] m",
            best_dist,
            (a2 - a3).abs(),
            a2 + a3
        ),
        wrist_distance_m: best_dist,
        reach_min_m: (a2 - a3).abs(),
        reach_max_m: a2 + a3,
    })
}

/// One θ1 branch of [`niku`]: what its θ234 branches share.
struct NikuBranch<'a> {
    robot: &'a Robot,
    t: &'a Pose,
    theta_ref: &'a [f64; 6],
    t1: f64,
    s1: f64,
    c1: f64,
    /// c1·ax + s1·ay.
    axy: f64,
    /// θ5 = 0 or π: θ234 and θ6 are not separable (θ6 is held at its reference).
    wrist_degenerate: bool,
    shoulder_degenerate: bool,
}

impl<'a> NikuBranch<'a> {
    /// The branch of `t1` for target `t`.
    fn new(
        robot: &'a Robot,
        t: &'a Pose,
        theta_ref: &'a [f64; 6],
        t1: f64,
        shoulder_degenerate: bool,
    ) -> Self {
        let r = &t.r;
        let (ax, ay, az) = (r[(0, 2)], r[(1, 2)], r[(2, 2)]);
        let (s1, c1) = t1.sin_cos();
        let axy = c1 * ax + s1 * ay;
        let wrist_degenerate = az.hypot(axy) < DEGENERATE_TOL;
        NikuBranch {
            robot,
            t,
            theta_ref,
            t1,
            s1,
            c1,
            axy,
            wrist_degenerate,
            shoulder_degenerate,
        }
    }

    /// The θ234 = θ2 + θ3 + θ4 candidates of this branch.
    fn t234s(&self) -> Vec<f64> {
        let (robot, r, theta_ref) = (self.robot, &self.t.r, self.theta_ref);
        let (ax, ay, az) = (r[(0, 2)], r[(1, 2)], r[(2, 2)]);
        let (s1, c1, t1) = (self.s1, self.c1, self.t1);
        if self.wrist_degenerate {
            // θ5 = 0 or π: R = R1·Rz(θ234)·M(θ5, θ6). Hold θ6 at its reference, solve θ234.
            let c5 = s1 * ax - c1 * ay;
            let t5 = 0.0f64.atan2(c5);
            let r1 = link_pose(robot, 0, t1 - robot.joints[0].theta_offset_rad).r;
            let m = crate::geometry::frames::rx(-PI / 2.0)
                * crate::geometry::frames::rz(t5)
                * crate::geometry::frames::rx(PI / 2.0)
                * crate::geometry::frames::rz(theta_ref[5]);
            let nmat = r1.transpose() * r * m.transpose();
            let t234 = nmat[(1, 0)].atan2(nmat[(0, 0)]);
            vec![t234]
        } else {
            let t234 = az.atan2(self.axy);
            vec![t234, t234 + PI]
        }
    }

    /// The elbow-up and elbow-down roots of θ234 into `out` (none when the wrist point is out of
    /// reach); `best_dist` keeps the wrist distance nearest the full reach.
    fn push_roots(&self, t234: f64, best_dist: &mut f64, out: &mut Vec<([f64; 6], bool)>) {
        let robot = self.robot;
        let a2 = robot.joints[1].a_m;
        let a3 = robot.joints[2].a_m;
        let a4 = robot.joints[3].a_m;
        let (r, theta_ref) = (&self.t.r, self.theta_ref);
        let (nx, ny, nz) = (r[(0, 0)], r[(1, 0)], r[(2, 0)]);
        let (ox, oy, oz) = (r[(0, 1)], r[(1, 1)], r[(2, 1)]);
        let (ax, ay, az) = (r[(0, 2)], r[(1, 2)], r[(2, 2)]);
        let (px, py, pz) = (self.t.p.x, self.t.p.y, self.t.p.z);
        let (t1, s1, c1, axy) = (self.t1, self.s1, self.c1, self.axy);
        let (s234, c234) = t234.sin_cos();
        let u = px * c1 + py * s1 - c234 * a4;
        let v = pz - s234 * a4;
        let dist = u.hypot(v);
        if best_dist.is_nan() || (dist - (a2 + a3)).abs() < (*best_dist - (a2 + a3)).abs() {
            *best_dist = dist;
        }
        let c3 = (u * u + v * v - a2 * a2 - a3 * a3) / (2.0 * a2 * a3);
        if c3.abs() > 1.0 + REACH_TOL {
            return;
        }
        let c3 = c3.clamp(-1.0, 1.0);
        let s3abs = (1.0 - c3 * c3).sqrt();
        for s3 in [s3abs, -s3abs] {
            let t3 = s3.atan2(c3);
            let k = c3 * a3 + a2;
            let t2 = (k * v - s3 * a3 * u).atan2(k * u + s3 * a3 * v);
            let t4 = t234 - t2 - t3;
            let t5 = (c234 * axy + s234 * az).atan2(s1 * ax - c1 * ay);
            let t6 = if self.wrist_degenerate {
                theta_ref[5]
            } else {
                (-s234 * (c1 * nx + s1 * ny) + c234 * nz).atan2(-s234 * (c1 * ox + s1 * oy) + c234 * oz)
            };
            out.push((
                [t1, t2, t3, t4, t5, t6],
                self.wrist_degenerate || self.shoulder_degenerate,
            ));
            if s3abs == 0.0 {
                break;
            }
        }
    }
}

/// Two angles equal modulo 2π (a double root).
fn same_angle(a: f64, b: f64) -> bool {
    crate::geometry::frames::wrap_pi(a - b).abs() < 1e-12
}

/// Spherical-wrist arms with shoulder and elbow offsets (θ are DH angles).
fn spherical(robot: &Robot, t: &Pose, theta_ref: &[f64; 6]) -> Result<Vec<([f64; 6], bool)>, NoRoot> {
    let j = &robot.joints;
    let (d2, a2) = (j[1].d_m, j[1].a_m);
    let (d3, a3, sa3, ca3) = (j[2].d_m, j[2].a_m, j[2].sin_alpha, j[2].cos_alpha);
    let d4 = j[3].d_m;
    let d6 = j[5].d_m;
    let a_axis: Vector3<f64> = t.r.column(2).into();
    let pw = t.p - d6 * a_axis;
    let lateral = d2 + d3 + ca3 * d4; // wrist-centre z in frame 1
    let b = sa3 * d4;
    let forearm = (a3 * a3 + b * b).sqrt();
    let reach_min = (a2.abs() - forearm).abs();
    let reach_max = a2.abs() + forearm;
    let (t1s, shoulder_degenerate, shoulder_reason) = shoulder_roots(&j[0], pw, lateral, theta_ref);
    let arm = SphericalArm {
        j,
        t,
        theta_ref,
        pw,
        b,
        shoulder_degenerate,
    };
    let mut out = Vec::with_capacity(8);
    let mut dist_seen = f64::NAN;
    for (i1, &t1) in t1s.iter().enumerate() {
        if t1.is_nan() || (i1 == 1 && same_angle(t1s[0], t1)) {
            continue; // no root, or a double root (wrist centre exactly at the offset circle)
        }
        dist_seen = arm.push_elbow_roots(t1, &mut out);
    }
    if !out.is_empty() {
        return Ok(out);
    }
    let reason = shoulder_reason.unwrap_or_else(|| {
        format!(
            "wrist centre is {:.6} m from joint 2; reachable range is [{:.6}, {:.6}] m",
            dist_seen, reach_min, reach_max
        )
    });
    Err(NoRoot {
        reason,
        wrist_distance_m: dist_seen,
        reach_min_m: reach_min,
        reach_max_m: reach_max,
    })
}

/// θ1 of a spherical-wrist arm from the wrist centre `pw` and the shoulder's `lateral` offset: the
/// two roots (NaN when there are none), whether the wrist centre is on the base axis, and why
/// there is no root.
fn shoulder_roots(
    j0: &Joint,
    pw: Vector3<f64>,
    lateral: f64,
    theta_ref: &[f64; 6],
) -> ([f64; 2], bool, Option<String>) {
    let (d1, sa1, ca1) = (j0.d_m, j0.sin_alpha, j0.cos_alpha);
    let mut shoulder_reason: Option<String> = None;
    // θ1: sα1·px·s1 − sα1·py·c1 = lateral − cα1(pz − d1)
    let (aa, bb, cc) = (sa1 * pw.x, -sa1 * pw.y, lateral - ca1 * (pw.z - d1));
    let shoulder_degenerate = (aa * aa + bb * bb).sqrt() < DEGENERATE_TOL;
    let t1s = if shoulder_degenerate {
        if cc.abs() > 1e-9 {
            shoulder_reason = Some(format!(
                "wrist centre on the base axis but the shoulder offset is {:.6} m",
                lateral
            ));
            [f64::NAN; 2]
        } else {
            [theta_ref[0], theta_ref[0] + PI]
        }
    } else {
        match sin_cos_eq(aa, bb, cc) {
            Some(r) => r,
            None => {
                shoulder_reason = Some(format!(
                    "wrist centre is {:.6} m from the base axis, inside the shoulder offset {:.6} m",
                    pw.x.hypot(pw.y),
                    lateral.abs()
                ));
                [f64::NAN; 2]
            }
        }
    };
    (t1s, shoulder_degenerate, shoulder_reason)
}

/// A spherical-wrist arm and the target of [`spherical`]: what its branches share.
struct SphericalArm<'a> {
    j: &'a [Joint],
    t: &'a Pose,
    theta_ref: &'a [f64; 6],
    /// The wrist centre p − d₆·a.
    pw: Vector3<f64>,
    /// sα₃·d₄.
    b: f64,
    shoulder_degenerate: bool,
}

impl SphericalArm<'_> {
    /// The roots of shoulder angle `t1` into `out` (θ3 from the shoulder–wrist distance, θ2 from
    /// the planar angle); returns that distance.
    fn push_elbow_roots(&self, t1: f64, out: &mut Vec<([f64; 6], bool)>) -> f64 {
        let j = self.j;
        let (d1, a1, sa1, ca1) = (j[0].d_m, j[0].a_m, j[0].sin_alpha, j[0].cos_alpha);
        let a2 = j[1].a_m;
        let a3 = j[2].a_m;
        let (pw, b) = (self.pw, self.b);
        let (s1, c1) = t1.sin_cos();
        let y0 = -s1 * pw.x + c1 * pw.y;
        let x1 = c1 * pw.x + s1 * pw.y - a1;
        let y1 = ca1 * y0 + sa1 * (pw.z - d1);
        let r2 = x1 * x1 + y1 * y1;
        let dist = r2.sqrt();
        let u = (r2 - a2 * a2 - a3 * a3 - b * b) / (2.0 * a2);
        let Some(t3s) = sin_cos_eq(b, a3, u) else {
            return dist;
        };
        let a01 = standard_link(&j[0], s1, c1, j[0].d_m);
        for (i3, &t3) in t3s.iter().enumerate() {
            if i3 == 1 && same_angle(t3s[0], t3) {
                continue;
            }
            let (s3, c3) = t3.sin_cos();
            let uu = c3 * a3 + s3 * b;
            let vv = s3 * a3 - c3 * b;
            let t2 = y1.atan2(x1) - vv.atan2(a2 + uu);
            let (s2, c2) = t2.sin_cos();
            let r03 = a01
                .mul(&standard_link(&j[1], s2, c2, j[1].d_m))
                .mul(&standard_link(&j[2], s3, c3, j[2].d_m));
            let m: Matrix3<f64> = r03.r.transpose() * self.t.r;
            self.push_wrist_roots([t1, t2, t3], m, out);
        }
        dist
    }

    /// The wrist roots (θ4 θ5 θ6 from `m` = R₀₃ᵀ R₀₆, flipped and not) of the arm angles `arm`
    /// into `out`.
    fn push_wrist_roots(&self, arm: [f64; 3], m: Matrix3<f64>, out: &mut Vec<([f64; 6], bool)>) {
        let j = self.j;
        let [t1, t2, t3] = arm;
        let (sa4, sa5) = (j[3].sin_alpha, j[4].sin_alpha);
        let c5 = (-m[(2, 2)] * sa4 * sa5).clamp(-1.0, 1.0);
        let s5abs = (1.0 - c5 * c5).sqrt();
        let wrist_degenerate = s5abs < DEGENERATE_TOL;
        let s5s: &[f64] = if wrist_degenerate {
            &[0.0]
        } else {
            &[s5abs, -s5abs]
        };
        // atan2 is odd in y: the flipped wrist's θ5 is exactly −θ5.
        let t5_up = s5abs.atan2(c5);
        for &s5 in s5s {
            let t5 = if s5 >= 0.0 { t5_up } else { -t5_up };
            let t4 = if wrist_degenerate {
                self.theta_ref[3]
            } else {
                let k = sa5 * s5.signum();
                (k * m[(1, 2)]).atan2(k * m[(0, 2)])
            };
            let t6 = if wrist_degenerate {
                // θ6 from the remaining rotation: Rz(θ6) = (Rz(θ4)Rx(α4)Rz(θ5)Rx(α5))ᵀ·M.
                let w = crate::geometry::frames::rz(t4)
                    * crate::geometry::frames::rx(j[3].alpha_rad)
                    * crate::geometry::frames::rz(t5)
                    * crate::geometry::frames::rx(j[4].alpha_rad);
                let nmat = w.transpose() * m;
                nmat[(1, 0)].atan2(nmat[(0, 0)])
            } else {
                // Third row of M: (sα4·s5·c6, −sα4·s5·s6, ·).
                let k = sa4 * s5.signum();
                (-k * m[(2, 1)]).atan2(k * m[(2, 0)])
            };
            out.push((
                [t1, t2, t3, t4, t5, t6],
                wrist_degenerate || self.shoulder_degenerate,
            ));
        }
    }
}
