//! The calibrations' own uncertainty, as the cell's files state it (issue 20):
//! - the camera file's `intrinsics_sigma` (an extra `!!opencv-matrix` that OpenCV's readers ignore):
//!   σ of fx, fy, cx, cy (px) and the distortion coefficients in OpenCV's order (k1, k2, p1, p2, k3,
//!   k4, k5, k6), as `cv::calibrateCameraExtended`'s `stdDeviationsIntrinsics` gives them (4 to 18
//!   values; the first 12 are used, correlations are not stored);
//! - `mounting.base_from_camera_covariance` / `mounting.flange_from_camera_covariance`: 6×6 over
//!   (ωx, ωy, ωz, vx, vy, vz) with `true = (R·exp([ω]×), t + v)` — ω in the camera frame, v in the
//!   parent's — rad² and m², as `calibrate hand-eye` reports it;
//! - `camera_from_plane_covariance` / `base_from_plane_covariance`: 3×3 over (tilt about the plane's
//!   x, tilt about its y, offset along its z) with `true = plane · (exp([a, b, 0]×), (0, 0, c))`, rad²
//!   and m² (the in-plane motions of a plane frame do not move a plane).
//!
//! A key left out means "not stated": that term contributes nothing to a pick's σ (the answer says
//! which terms were stated).

use super::{CellError, KeyErr};
use crate::geometry::camera::opencv_yaml;
use nalgebra::{Matrix3, SMatrix};

/// A 6×6 covariance (ω then v).
pub type Cov6 = SMatrix<f64, 6, 6>;

/// Intrinsic parameters that carry a σ: fx, fy, cx, cy, then 8 distortion coefficients.
pub const INTRINSICS: usize = 12;

/// What the cell's calibration files state about their own uncertainty.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CalibrationUncertainty {
    pub intrinsics_sigma: Option<[f64; INTRINSICS]>,
    pub mounting: Option<Cov6>,
    pub plane: Option<Matrix3<f64>>,
}

/// The largest σ a calibration file may state before it is a mistake, not a calibration: 0.1 rad
/// and 50 mm.
const MAX_SIGMA_RAD: f64 = 0.1;
const MAX_SIGMA_M: f64 = 0.05;

/// `intrinsics_sigma` from a camera file's text (None when the key is absent).
pub fn intrinsics_sigma(text: &str, file: &str) -> Result<Option<[f64; INTRINSICS]>, String> {
    let doc = opencv_yaml::parse(text, file).map_err(|e| e.to_string())?;
    let Ok(m) = doc.matrix("intrinsics_sigma") else {
        return Ok(None);
    };
    if !(4..=18).contains(&m.data.len()) || m.data.len() != m.rows * m.cols {
        return Err(format!(
            "intrinsics_sigma: expected 4 to 18 values (fx, fy, cx, cy, distortion…), found {}",
            m.data.len()
        ));
    }
    if m.data.iter().any(|v| !(v.is_finite() && *v >= 0.0)) {
        return Err("intrinsics_sigma: every σ must be finite and ≥ 0".into());
    }
    let mut out = [0.0; INTRINSICS];
    for (o, v) in out.iter_mut().zip(&m.data) {
        *o = *v;
    }
    Ok(Some(out))
}

fn square<const N: usize>(rows: &[Vec<f64>]) -> Result<SMatrix<f64, N, N>, String> {
    if rows.len() != N || rows.iter().any(|r| r.len() != N) {
        return Err(format!("expected a {N}×{N} matrix"));
    }
    let m = SMatrix::<f64, N, N>::from_fn(|i, j| rows[i][j]);
    if m.iter().any(|v| !v.is_finite()) {
        return Err("has a value that is not finite".into());
    }
    let scale = m
        .diagonal()
        .iter()
        .fold(0.0f64, |a, v| a.max(v.abs()))
        .max(1e-300);
    if (m - m.transpose()).abs().max() > 1e-9 * scale {
        return Err("is not symmetric".into());
    }
    let eig = nalgebra::DMatrix::from_fn(N, N, |i, j| m[(i, j)]).symmetric_eigen();
    if eig.eigenvalues.iter().any(|&l| l < -1e-12 * scale) {
        return Err("is not positive semi-definite (a negative variance along some direction)".into());
    }
    Ok(m)
}

/// A covariance key: `N`×`N`, symmetric, positive semi-definite, its first `angles` axes in rad²
/// and the rest in m², each σ within its plausible limit.
fn covariance<const N: usize>(
    rows: &[Vec<f64>],
    angles: usize,
    key: &str,
    at: &KeyErr,
) -> Result<SMatrix<f64, N, N>, CellError> {
    let m: SMatrix<f64, N, N> = square(rows).map_err(|e| at.err(key, e))?;
    for k in 0..N {
        let (s, lim) = (
            m[(k, k)].sqrt(),
            if k < angles { MAX_SIGMA_RAD } else { MAX_SIGMA_M },
        );
        if s > lim {
            return Err(at.err(
                key,
                format!("σ {s:.3e} on axis {k} exceeds {lim} (rad², m²: is this in mm?)"),
            ));
        }
    }
    Ok(m)
}

/// A 6×6 mounting covariance key (ω in rad², v in m²).
pub(super) fn mounting(rows: &[Vec<f64>], key: &str, at: &KeyErr) -> Result<Cov6, CellError> {
    covariance(rows, 3, key, at)
}

/// A 3×3 plane covariance key (two tilts in rad², the offset in m²).
pub(super) fn plane(rows: &[Vec<f64>], key: &str, at: &KeyErr) -> Result<Matrix3<f64>, CellError> {
    covariance(rows, 2, key, at)
}

/// A covariance as rows, for answers and files.
pub fn rows<const N: usize>(m: &SMatrix<f64, N, N>) -> Vec<Vec<f64>> {
    (0..N).map(|i| (0..N).map(|j| m[(i, j)]).collect()).collect()
}
