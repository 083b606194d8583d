//! The σ budget of a pick's hand pose (issue 20): first-order propagation of every stated
//! uncertainty through the frame chain to the grasp TCP pose in the robot base, split into
//! - **vision**: the image measurement (pixel and corner noise, as each pose method reports it);
//! - **intrinsics**: the camera file's `intrinsics_sigma` (fx, fy, cx, cy, distortion);
//! - **extrinsics**: the mounting's covariance (hand-eye), the work plane's covariance and, for an
//!   eye-in-hand camera, the joint readings at capture (`mounting.joint_sigma_deg`).
//!
//! Calibration terms: the image measurement is held fixed — the pixels where the object's origin
//! and a point on its x axis were seen — and the pose is re-derived from those pixels with each
//! calibration parameter moved by ±0.1 of each principal σ direction (central differences; the
//! covariance `J Σ Jᵀ` from the σ-scaled columns). On-plane methods re-intersect the two rays with
//! the (moved) plane at the object's height; a tag's own 6-DOF pose moves its origin along the
//! moved ray with depth ∝ the focal length (the tag's size in pixels is what was measured). The
//! terms are independent and add. Output convention: (ω, p) in base axes, `R_true = exp([ω]×)·R`,
//! `p_true = p + δp`, rad² and m².

use crate::config::uncertainty::{Cov6, INTRINSICS};
use crate::config::{Cell, Mounting, RobotCell, WorkPlane};
use crate::geometry::camera::CameraModel;
use crate::geometry::frames::{
    matrix_from_rotvec, rotvec_from_matrix, Base, Camera, Grasp, Object, Plane, Transform,
};
use nalgebra::{Matrix3, Vector2, Vector3};

/// One contribution: its covariance and the summary the answer carries.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Term {
    pub covariance: Cov6,
    /// Whether the cell states this term (false: not stated, counted as zero).
    pub stated: bool,
}

impl Term {
    /// √trace of the position block (m): the RMS length of the position error.
    pub fn position_sigma_m(&self) -> f64 {
        (self.covariance[(3, 3)] + self.covariance[(4, 4)] + self.covariance[(5, 5)]).sqrt()
    }
    /// √trace of the rotation block (rad).
    pub fn rotation_sigma_rad(&self) -> f64 {
        (self.covariance[(0, 0)] + self.covariance[(1, 1)] + self.covariance[(2, 2)]).sqrt()
    }
}

/// The budget of one hand pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Budget {
    pub vision: Term,
    pub intrinsics: Term,
    pub extrinsics: Term,
}

impl Budget {
    pub fn total(&self) -> Cov6 {
        self.vision.covariance + self.intrinsics.covariance + self.extrinsics.covariance
    }
    pub fn total_term(&self) -> Term {
        Term {
            covariance: self.total(),
            stated: true,
        }
    }
    /// The term with the largest position σ (ties: vision, intrinsics, extrinsics).
    pub fn dominant(&self) -> &'static str {
        let v = [
            ("vision", self.vision.position_sigma_m()),
            ("intrinsics", self.intrinsics.position_sigma_m()),
            ("extrinsics", self.extrinsics.position_sigma_m()),
        ];
        v.iter().fold(v[0], |a, b| if b.1 > a.1 { *b } else { a }).0
    }
}

/// How a pose was measured, for the calibration terms.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Measured {
    /// Pixels back-projected onto the work plane (parts, tag-on-plane, tag-and-silhouette).
    OnPlane,
    /// A tag's own 6-DOF pose.
    Rigid,
}

/// The fixed context of one image.
pub struct Chain<'a> {
    pub cell: &'a Cell,
    pub rc: &'a RobotCell,
    /// The joint state at capture (eye-in-hand).
    pub capture: Option<&'a [f64]>,
    pub base_from_camera: Transform<Base, Camera>,
    pub camera_from_plane: Transform<Camera, Plane>,
}

/// One σ-scaled direction in which a calibration may be wrong.
#[derive(Debug, Clone, Copy)]
enum Direction {
    Intrinsic(usize, f64),
    Mounting([f64; 6]),
    Plane([f64; 3]),
    Joint(usize, f64),
}

impl Direction {
    fn apply(self, d: &mut Delta, e: f64) {
        match self {
            Direction::Intrinsic(k, s) => d.intrinsics[k] = s * e,
            Direction::Mounting(v) => d.mounting = v.map(|x| x * e),
            Direction::Plane(v) => d.plane = v.map(|x| x * e),
            Direction::Joint(k, s) => {
                if let Some(j) = d.joints.get_mut(k) {
                    *j = s * e;
                }
            }
        }
    }
}

/// Calibration parameters moved from their values.
#[derive(Default)]
struct Delta {
    intrinsics: [f64; INTRINSICS],
    mounting: [f64; 6],
    plane: [f64; 3],
    joints: Vec<f64>,
}

fn exp_right(rot: &Matrix3<f64>, w: [f64; 3]) -> Matrix3<f64> {
    // cannot fail: finite steps of finite σ.
    rot * matrix_from_rotvec(w).unwrap_or_else(|_| Matrix3::identity())
}

fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// Principal σ directions of a covariance: the columns of V·√Λ.
fn directions<const N: usize>(c: &nalgebra::SMatrix<f64, N, N>) -> Vec<[f64; N]> {
    let e = nalgebra::DMatrix::from_fn(N, N, |i, j| c[(i, j)]).symmetric_eigen();
    (0..N)
        .filter(|&k| e.eigenvalues[k] > 0.0)
        .map(|k| {
            let s = e.eigenvalues[k].sqrt();
            std::array::from_fn(|i| e.eigenvectors[(i, k)] * s)
        })
        .collect()
}

/// What was measured of one object, held fixed while the calibration moves.
struct Seen {
    measured: Measured,
    u_origin: Vector2<f64>,
    u_axis: Vector2<f64>,
    /// Heights of those two points above the plane (m), and the object's rotation in the plane.
    h_origin: f64,
    h_axis: f64,
    plane_from_object_rot: Matrix3<f64>,
    psi0: f64,
    camera_from_object: Transform<Camera, Object>,
    object_from_grasp: Transform<Object, Grasp>,
}

impl Chain<'_> {
    fn camera(&self, d: &Delta) -> CameraModel {
        let mut c = self.cell.camera.clone();
        c.fx_px += d.intrinsics[0];
        c.fy_px += d.intrinsics[1];
        c.cx_px += d.intrinsics[2];
        c.cy_px += d.intrinsics[3];
        for (k, v) in c.distortion.iter_mut().enumerate() {
            *v += d.intrinsics[4 + k];
        }
        c
    }

    /// The camera in the base and the plane in the camera with moved extrinsics.
    fn frames(&self, d: &Delta) -> Option<(Transform<Base, Camera>, Transform<Camera, Plane>)> {
        let m = d.mounting;
        let base_from_camera = match (self.rc.mounting, self.capture) {
            (Mounting::EyeToHand { base_from_camera }, _) => Transform::from_parts_unchecked(
                exp_right(base_from_camera.rotation(), [m[0], m[1], m[2]]),
                base_from_camera.translation() + Vector3::new(m[3], m[4], m[5]),
            ),
            (Mounting::EyeInHand { flange_from_camera }, Some(q)) => {
                let fc: Transform<crate::geometry::frames::Flange, Camera> = Transform::from_parts_unchecked(
                    exp_right(flange_from_camera.rotation(), [m[0], m[1], m[2]]),
                    flange_from_camera.translation() + Vector3::new(m[3], m[4], m[5]),
                );
                let q: Vec<f64> = q
                    .iter()
                    .enumerate()
                    .map(|(i, v)| v + d.joints.get(i).copied().unwrap_or(0.0))
                    .collect();
                crate::kinematics::fk(&self.rc.robot, &q).ok()? * fc
            }
            (Mounting::EyeInHand { .. }, None) => return None,
        };
        let p = d.plane;
        let dp: Transform<Plane, Plane> = Transform::from_parts_unchecked(
            exp_right(&Matrix3::identity(), [p[0], p[1], 0.0]),
            Vector3::new(0.0, 0.0, p[2]),
        );
        let camera_from_plane = match self.cell.plane {
            WorkPlane::InBase(base_from_plane) => base_from_camera.inverse() * (base_from_plane * dp),
            _ => self.camera_from_plane * dp,
        };
        Some((base_from_camera, camera_from_plane))
    }

    fn seen(
        &self,
        measured: Measured,
        camera_from_object: &Transform<Camera, Object>,
        object_from_grasp: &Transform<Object, Grasp>,
        axis_len_m: f64,
    ) -> Option<Seen> {
        let cam = &self.cell.camera;
        let p0 = *camera_from_object.translation();
        let pa = p0 + camera_from_object.rotation().column(0) * axis_len_m;
        let plane_from_camera = self.camera_from_plane.inverse();
        let (h_origin, h_axis) = (
            plane_from_camera.transform_point(&p0).z,
            plane_from_camera.transform_point(&pa).z,
        );
        let plane_from_object_rot = plane_from_camera.rotation() * camera_from_object.rotation();
        let mut s = Seen {
            measured,
            u_origin: cam.project(&p0).ok()?,
            u_axis: cam.project(&pa).ok()?,
            h_origin,
            h_axis,
            plane_from_object_rot,
            psi0: 0.0,
            camera_from_object: *camera_from_object,
            object_from_grasp: *object_from_grasp,
        };
        if measured == Measured::OnPlane {
            let (o, a) = self.on_plane_points(&s, cam, &self.camera_from_plane)?;
            s.psi0 = (a.y - o.y).atan2(a.x - o.x);
        }
        Some(s)
    }

    /// The two seen points re-intersected with the plane (plane coordinates).
    fn on_plane_points(
        &self,
        s: &Seen,
        cam: &CameraModel,
        camera_from_plane: &Transform<Camera, Plane>,
    ) -> Option<(Vector3<f64>, Vector3<f64>)> {
        let pfc = camera_from_plane.inverse();
        let hit = |u: Vector2<f64>, h: f64| -> Option<Vector3<f64>> {
            let ray = cam.unproject(u).ok()?;
            let o = *pfc.translation();
            let d = pfc.rotation() * ray;
            if d.z.abs() < 1e-12 {
                return None;
            }
            let t = (h - o.z) / d.z;
            (t > 0.0).then(|| o + d * t)
        };
        Some((hit(s.u_origin, s.h_origin)?, hit(s.u_axis, s.h_axis)?))
    }

    /// The grasp TCP pose in the base from the fixed pixels under moved calibrations.
    fn estimate(&self, s: &Seen, d: &Delta) -> Option<Transform<Base, Grasp>> {
        let cam = self.camera(d);
        let (base_from_camera, camera_from_plane) = self.frames(d)?;
        let camera_from_object: Transform<Camera, Object> = match s.measured {
            Measured::OnPlane => {
                let (o, a) = self.on_plane_points(s, &cam, &camera_from_plane)?;
                let psi = (a.y - o.y).atan2(a.x - o.x);
                let turn = crate::geometry::frames::rz(psi - s.psi0);
                let plane_from_object: Transform<Plane, Object> =
                    Transform::from_parts_unchecked(turn * s.plane_from_object_rot, o);
                camera_from_plane * plane_from_object
            }
            Measured::Rigid => {
                let ray = cam.unproject(s.u_origin).ok()?;
                let z0 = s.camera_from_object.translation().z;
                let f0 = (self.cell.camera.fx_px * self.cell.camera.fy_px).sqrt();
                let f1 = (cam.fx_px * cam.fy_px).sqrt();
                let p = ray / ray.z * (z0 * f1 / f0);
                Transform::from_parts_unchecked(*s.camera_from_object.rotation(), p)
            }
        };
        Some(base_from_camera * camera_from_object * s.object_from_grasp)
    }

    fn error(nominal: &Transform<Base, Grasp>, moved: &Transform<Base, Grasp>) -> [f64; 6] {
        let w = rotvec_from_matrix(&(moved.rotation() * nominal.rotation().transpose()));
        let p = moved.translation() - nominal.translation();
        [w[0], w[1], w[2], p.x, p.y, p.z]
    }

    /// Σ over σ-scaled directions of the central-difference sensitivities.
    fn term(&self, s: &Seen, nominal: &Transform<Base, Grasp>, dirs: &[Direction]) -> Cov6 {
        const EPS: f64 = 0.1;
        let mut c = Cov6::zeros();
        for dir in dirs {
            let at = |k: f64| {
                let mut d = Delta {
                    joints: vec![0.0; self.capture.map_or(0, |q| q.len())],
                    ..Default::default()
                };
                dir.apply(&mut d, k);
                self.estimate(s, &d).map(|t| Self::error(nominal, &t))
            };
            let (Some(a), Some(b)) = (at(EPS), at(-EPS)) else {
                continue;
            };
            let g = nalgebra::Vector6::from_fn(|i, _| (a[i] - b[i]) / (2.0 * EPS));
            c += g * g.transpose();
        }
        c
    }

    /// The budget of one candidate's grasp: `vision_camera` is the vision covariance of the object
    /// pose in camera axes, (ω, p) of its origin; `axis_len_m` a length along the object's x axis
    /// (the second seen point).
    pub fn budget(
        &self,
        measured: Measured,
        camera_from_object: &Transform<Camera, Object>,
        object_from_grasp: &Transform<Object, Grasp>,
        vision_camera: &Cov6,
        axis_len_m: f64,
    ) -> Option<Budget> {
        let nominal = self.base_from_camera * *camera_from_object * *object_from_grasp;
        // Vision: rotate into base axes, then carry the origin's covariance to the TCP (lever arm).
        let r = *self.base_from_camera.rotation();
        let mut rot6 = Cov6::zeros();
        rot6.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
        rot6.fixed_view_mut::<3, 3>(3, 3).copy_from(&r);
        let lever = nominal.translation() - (self.base_from_camera * *camera_from_object).translation();
        let mut arm = Cov6::identity();
        arm.fixed_view_mut::<3, 3>(3, 0).copy_from(&(-skew(&lever)));
        let m = arm * rot6;
        let vision = m * vision_camera * m.transpose();
        let s = self.seen(
            measured,
            camera_from_object,
            object_from_grasp,
            axis_len_m.max(0.01),
        )?;
        let u = &self.cell.uncertainty;
        let intr: Vec<Direction> = u
            .intrinsics_sigma
            .iter()
            .flat_map(|sig| {
                (0..INTRINSICS)
                    .filter(|&k| sig[k] > 0.0)
                    .map(|k| Direction::Intrinsic(k, sig[k]))
            })
            .collect();
        let mut ext: Vec<Direction> = Vec::new();
        ext.extend(
            u.mounting
                .as_ref()
                .map(directions)
                .unwrap_or_default()
                .into_iter()
                .map(Direction::Mounting),
        );
        ext.extend(
            u.plane
                .as_ref()
                .map(directions)
                .unwrap_or_default()
                .into_iter()
                .map(Direction::Plane),
        );
        let eye_in_hand = matches!(self.rc.mounting, Mounting::EyeInHand { .. });
        if eye_in_hand {
            for (k, &sig) in self.rc.joint_sigma.iter().enumerate() {
                if sig > 0.0 && self.capture.is_some_and(|q| k < q.len()) {
                    ext.push(Direction::Joint(k, sig));
                }
            }
        }
        let joints_stated = eye_in_hand && self.rc.joint_sigma.iter().any(|&s| s > 0.0);
        Some(Budget {
            vision: Term {
                covariance: vision,
                stated: true,
            },
            intrinsics: Term {
                covariance: self.term(&s, &nominal, &intr),
                stated: u.intrinsics_sigma.is_some(),
            },
            extrinsics: Term {
                covariance: self.term(&s, &nominal, &ext),
                stated: u.mounting.is_some() || u.plane.is_some() || joints_stated,
            },
        })
    }
}

/// The vision covariance (camera axes, (ω, p) of the object origin) of an on-plane measurement:
/// `position_sigma_m` (RMS length) spread evenly over the plane's two in-plane axes, the rotation σ
/// about its normal.
pub fn on_plane_vision(
    camera_from_plane: &Transform<Camera, Plane>,
    position_sigma_m: f64,
    rotation_sigma_rad: f64,
) -> Cov6 {
    let r = camera_from_plane.rotation();
    let (x, y, n) = (
        r.column(0).into_owned(),
        r.column(1).into_owned(),
        r.column(2).into_owned(),
    );
    let half = position_sigma_m * position_sigma_m / 2.0;
    let mut c = Cov6::zeros();
    c.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&(n * n.transpose() * rotation_sigma_rad.powi(2)));
    c.fixed_view_mut::<3, 3>(3, 3)
        .copy_from(&((x * x.transpose() + y * y.transpose()) * half));
    c
}

/// The vision covariance of a tag's own pose from its 6×6 rows (rotation then translation, camera
/// axes), or isotropic from its σ when the rows are malformed.
pub fn rigid_vision(rows: &[Vec<f64>], position_sigma_m: f64, rotation_sigma_rad: f64) -> Cov6 {
    if rows.len() == 6
        && rows
            .iter()
            .all(|r| r.len() == 6 && r.iter().all(|v| v.is_finite()))
    {
        return Cov6::from_fn(|i, j| rows[i][j]);
    }
    let mut c = Cov6::zeros();
    for k in 0..3 {
        c[(k, k)] = rotation_sigma_rad.powi(2) / 3.0;
        c[(k + 3, k + 3)] = position_sigma_m.powi(2) / 3.0;
    }
    c
}
