//! The uncertainty an eye-in-hand camera's pose adds: the camera pose comes from the joint readings at
//! capture, whose errors move where a pixel's ray meets the work plane.

use crate::config::RobotCell;
use crate::geometry::frames::{rotvec_from_matrix, Base, Camera, Flange, Object, Plane, Transform};
use nalgebra::Vector3;

/// Finite-difference step for the joint sensitivities (rad or m): far below any σ, far above
/// rounding.
const STEP: f64 = 1e-6;

/// (position σ m, rotation σ rad) of a base-frame object pose from the joint readings' σ
/// (`rc.joint_sigma`, independent per joint), to first order. `on_plane`: the pose was measured by
/// back-projecting pixels onto the work plane (parts, tag-on-plane), so a camera pose error moves the
/// ray's foot on the plane; otherwise (a tag's own 6-DOF pose) the object moves rigidly with the
/// camera.
pub(super) fn joint_sigma(
    rc: &RobotCell,
    flange_from_camera: &Transform<Flange, Camera>,
    q: &[f64],
    camera_from_object: &Transform<Camera, Object>,
    base_from_plane: &Transform<Base, Plane>,
    on_plane: bool,
) -> (f64, f64) {
    let camera_at = |q: &[f64]| -> Option<Transform<Base, Camera>> {
        Some(crate::kinematics::fk(&rc.robot, q).ok()? * *flange_from_camera)
    };
    let Some(c0) = camera_at(q) else {
        return (0.0, 0.0);
    };
    let p_c = *camera_from_object.translation();
    let plane_from_base = base_from_plane.inverse();
    // The object's height above the plane, as measured from the reading's camera pose.
    let height = (plane_from_base * c0).transform_point(&p_c).z;
    // The object's pose estimate if the camera were at `c`, for the same pixel ray.
    let estimate = |c: &Transform<Base, Camera>| -> Option<(Vector3<f64>, nalgebra::Matrix3<f64>)> {
        let plane_from_camera = plane_from_base * *c;
        let rot = *plane_from_camera.rotation() * camera_from_object.rotation();
        if !on_plane {
            return Some((plane_from_camera.transform_point(&p_c), rot));
        }
        let o = *plane_from_camera.translation();
        let d = plane_from_camera.rotation() * p_c;
        if d.z.abs() < 1e-12 {
            return None;
        }
        let t = (height - o.z) / d.z;
        Some((o + t * d, rot))
    };
    let Some((p0, r0)) = estimate(&c0) else {
        return (0.0, 0.0);
    };
    let (mut var_p, mut var_r) = (0.0, 0.0);
    for (i, sigma) in rc.joint_sigma.iter().enumerate().take(q.len()) {
        let mut qi = q.to_vec();
        qi[i] += STEP;
        let Some((p1, r1)) = camera_at(&qi).and_then(|c| estimate(&c)) else {
            continue;
        };
        let dp = (p1 - p0).norm() / STEP;
        // On the plane only the turn about its normal changes the object's in-plane angle.
        let w = rotvec_from_matrix(&(r1 * r0.transpose()));
        let dr = if on_plane {
            w[2].abs()
        } else {
            Vector3::from(w).norm()
        } / STEP;
        var_p += (sigma * dp).powi(2);
        var_r += (sigma * dr).powi(2);
    }
    (var_p.sqrt(), var_r.sqrt())
}
