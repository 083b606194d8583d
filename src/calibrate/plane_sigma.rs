//! The covariance of a work plane measured from one board view: the pose's 6×6 covariance
//! σ²(JᵀJ)⁻¹ from the pixel Jacobian of the board's points (σ: the view's reprojection RMS with its
//! 2N − 6 degrees of freedom), marginalised to the three parameters that move a plane — tilt about
//! the plane's x and y, offset along its z — in the convention of the cell's
//! `*_plane_covariance` keys: `true = plane · (exp([a, b, 0]×), (0, 0, c))`.

use crate::geometry::camera::CameraModel;
use crate::geometry::frames::{matrix_from_rotvec, Camera, Plane, Transform};
use nalgebra::{DMatrix, Matrix3, Vector3};

/// Central-difference step (rad or m).
const STEP: f64 = 1e-7;

/// None when the points do not constrain the pose (fewer than 4, or degenerate).
pub fn plane_covariance(
    camera: &CameraModel,
    camera_from_plane: &Transform<Camera, Plane>,
    points_in_plane: &[Vector3<f64>],
    rms_px: f64,
) -> Option<Matrix3<f64>> {
    let n = points_in_plane.len();
    if n < 4 || !rms_px.is_finite() {
        return None;
    }
    let moved = |k: usize, h: f64| -> Transform<Camera, Plane> {
        let mut d = [0.0; 6];
        d[k] = h;
        let r = matrix_from_rotvec([d[0], d[1], d[2]]).unwrap_or_else(|_| Matrix3::identity());
        *camera_from_plane
            * Transform::<Plane, Plane>::from_parts_unchecked(r, Vector3::new(d[3], d[4], d[5]))
    };
    let mut j = DMatrix::zeros(2 * n, 6);
    for k in 0..6 {
        let (a, b) = (moved(k, STEP), moved(k, -STEP));
        for (i, p) in points_in_plane.iter().enumerate() {
            let pa = camera.project(&a.transform_point(p)).ok()?;
            let pb = camera.project(&b.transform_point(p)).ok()?;
            j[(2 * i, k)] = (pa.x - pb.x) / (2.0 * STEP);
            j[(2 * i + 1, k)] = (pa.y - pb.y) / (2.0 * STEP);
        }
    }
    let dof = (2 * n) as f64 - 6.0;
    let sigma2 = rms_px * rms_px * (2 * n) as f64 / dof.max(1.0);
    let cov = (j.transpose() * &j).try_inverse()? * sigma2;
    let idx = [0usize, 1, 5];
    let m = Matrix3::from_fn(|r, c| cov[(idx[r], idx[c])]);
    m.iter().all(|v| v.is_finite()).then_some(m)
}
