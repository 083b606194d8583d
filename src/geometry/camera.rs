//! Pinhole camera with Brown–Conrady distortion (OpenCV's model, pure Rust).
//!
//! Camera frame: OpenCV optical, x right, y down, z forward. Pixel coordinates follow OpenCV: the
//! centre of pixel (col, row) is at (col, row) — not the AprilTag library's (col + 0.5, row + 0.5).
//!
//! With normalised coordinates (x, y) = (X/Z, Y/Z), r² = x² + y²:
//! ```text
//! radial = (1 + k1 r² + k2 r⁴ + k3 r⁶) / (1 + k4 r² + k5 r⁴ + k6 r⁶)
//! x_d = x·radial + 2 p1 x y + p2 (r² + 2x²)
//! y_d = y·radial + p1 (r² + 2y²) + 2 p2 x y
//! u = fx·x_d + cx,  v = fy·y_d + cy
//! ```
//! This is exactly `cv::projectPoints` for 5 or 8 coefficients.

use nalgebra::{Matrix2, Vector2, Vector3};
use serde::Deserialize;
use std::path::Path;

/// Undistortion stops when the distortion residual is below this (normalised units; ≈1e-10 px
/// at f = 1000 px, far below the 1e-9 px contract).
const UNDISTORT_TOL: f64 = 1e-13;
const UNDISTORT_MAX_ITERS: usize = 50;

/// Errors of the camera model and its files.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CameraError {
    #[error("{file}: cannot read: {reason}")]
    Io { file: String, reason: String },
    #[error("{file}: key `{key}`: {reason}")]
    BadKey {
        file: String,
        key: String,
        reason: String,
    },
    #[error("{file}: missing key `{key}`")]
    MissingKey { file: String, key: String },
    #[error("invalid camera: {0}")]
    Invalid(String),
    #[error("point is behind or on the camera plane (z = {z_m})")]
    BehindCamera { z_m: f64 },
    #[error("undistortion did not converge for pixel ({u_px}, {v_px})")]
    NoConvergence { u_px: f64, v_px: f64 },
}

/// Calibrated intrinsics and distortion.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct CameraModel {
    pub fx_px: f64,
    pub fy_px: f64,
    pub cx_px: f64,
    pub cy_px: f64,
    /// OpenCV order: k1, k2, p1, p2, k3, k4, k5, k6 (missing ones are zero).
    pub distortion: [f64; 8],
    pub width_px: u32,
    pub height_px: u32,
}

impl CameraModel {
    /// Builds and validates a camera.
    pub fn new(
        fx_px: f64,
        fy_px: f64,
        cx_px: f64,
        cy_px: f64,
        distortion: &[f64],
        width_px: u32,
        height_px: u32,
    ) -> Result<Self, CameraError> {
        if !(fx_px.is_finite() && fy_px.is_finite() && fx_px > 0.0 && fy_px > 0.0) {
            return Err(CameraError::Invalid(format!(
                "focal lengths must be > 0, got fx={fx_px}, fy={fy_px}"
            )));
        }
        if !(cx_px.is_finite() && cy_px.is_finite()) {
            return Err(CameraError::Invalid("principal point is not finite".into()));
        }
        if ![4usize, 5, 8, 0].contains(&distortion.len()) {
            return Err(CameraError::Invalid(format!(
                "distortion must have 0, 4, 5 or 8 coefficients, got {}",
                distortion.len()
            )));
        }
        if distortion.iter().any(|d| !d.is_finite()) {
            return Err(CameraError::Invalid(
                "distortion coefficient is not finite".into(),
            ));
        }
        if width_px == 0 || height_px == 0 {
            return Err(CameraError::Invalid(format!(
                "image size {width_px}×{height_px} is empty"
            )));
        }
        let mut d = [0.0; 8];
        d[..distortion.len()].copy_from_slice(distortion);
        Ok(Self {
            fx_px,
            fy_px,
            cx_px,
            cy_px,
            distortion: d,
            width_px,
            height_px,
        })
    }

    /// Number of meaningful distortion coefficients (5, or 8 for the rational model).
    pub fn distortion_len(&self) -> usize {
        if self.distortion[5..].iter().any(|&d| d != 0.0) {
            8
        } else {
            5
        }
    }

    /// Applies distortion to normalised coordinates.
    pub fn distort_normalized(&self, xy: Vector2<f64>) -> Vector2<f64> {
        let [k1, k2, p1, p2, k3, k4, k5, k6] = self.distortion;
        let (x, y) = (xy.x, xy.y);
        let r2 = x * x + y * y;
        let r4 = r2 * r2;
        let r6 = r4 * r2;
        let radial = (1.0 + k1 * r2 + k2 * r4 + k3 * r6) / (1.0 + k4 * r2 + k5 * r4 + k6 * r6);
        Vector2::new(
            x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
        )
    }

    /// Jacobian of [`Self::distort_normalized`] with respect to (x, y).
    fn distort_jacobian(&self, xy: Vector2<f64>) -> Matrix2<f64> {
        let [k1, k2, p1, p2, k3, k4, k5, k6] = self.distortion;
        let (x, y) = (xy.x, xy.y);
        let r2 = x * x + y * y;
        let r4 = r2 * r2;
        let r6 = r4 * r2;
        let num = 1.0 + k1 * r2 + k2 * r4 + k3 * r6;
        let den = 1.0 + k4 * r2 + k5 * r4 + k6 * r6;
        let dnum = k1 + 2.0 * k2 * r2 + 3.0 * k3 * r4; // d num / d r²
        let dden = k4 + 2.0 * k5 * r2 + 3.0 * k6 * r4;
        let radial = num / den;
        let dradial = (dnum * den - num * dden) / (den * den); // d radial / d r²
                                                               // d r²/dx = 2x, d r²/dy = 2y
        let dxd_dx = radial + x * dradial * 2.0 * x + 2.0 * p1 * y + p2 * 6.0 * x;
        let dxd_dy = x * dradial * 2.0 * y + 2.0 * p1 * x + p2 * 2.0 * y;
        let dyd_dx = y * dradial * 2.0 * x + p1 * 2.0 * x + 2.0 * p2 * y;
        let dyd_dy = radial + y * dradial * 2.0 * y + p1 * 6.0 * y + 2.0 * p2 * x;
        Matrix2::new(dxd_dx, dxd_dy, dyd_dx, dyd_dy)
    }

    /// Projects a point in the camera frame (m) to pixels, distortion included.
    pub fn project(&self, p_camera_m: &Vector3<f64>) -> Result<Vector2<f64>, CameraError> {
        if p_camera_m.z.is_nan() || p_camera_m.z <= 0.0 {
            return Err(CameraError::BehindCamera { z_m: p_camera_m.z });
        }
        Ok(self.normalized_to_pixel(Vector2::new(
            p_camera_m.x / p_camera_m.z,
            p_camera_m.y / p_camera_m.z,
        )))
    }

    /// Distorts and scales normalised coordinates to pixels.
    pub fn normalized_to_pixel(&self, xy: Vector2<f64>) -> Vector2<f64> {
        let d = self.distort_normalized(xy);
        Vector2::new(self.fx_px * d.x + self.cx_px, self.fy_px * d.y + self.cy_px)
    }

    /// Undistorts a pixel to ideal normalised coordinates (x, y) with z = 1, by Newton iteration on
    /// the distortion model (converges to ≪ 1e-9 px where the model is invertible).
    pub fn undistort_normalized(&self, uv_px: Vector2<f64>) -> Result<Vector2<f64>, CameraError> {
        if !(uv_px.x.is_finite() && uv_px.y.is_finite()) {
            return Err(CameraError::NoConvergence {
                u_px: uv_px.x,
                v_px: uv_px.y,
            });
        }
        let target = Vector2::new(
            (uv_px.x - self.cx_px) / self.fx_px,
            (uv_px.y - self.cy_px) / self.fy_px,
        );
        if self.distortion.iter().all(|&d| d == 0.0) {
            return Ok(target);
        }
        let mut xy = target;
        for _ in 0..UNDISTORT_MAX_ITERS {
            let r = self.distort_normalized(xy) - target;
            if r.norm() < UNDISTORT_TOL {
                return Ok(xy);
            }
            let j = self.distort_jacobian(xy);
            match j.try_inverse() {
                Some(ji) => xy -= ji * r,
                None => break,
            }
            if !(xy.x.is_finite() && xy.y.is_finite()) {
                break;
            }
        }
        let r = self.distort_normalized(xy) - target;
        if r.norm() < 1e3 * UNDISTORT_TOL {
            Ok(xy)
        } else {
            Err(CameraError::NoConvergence {
                u_px: uv_px.x,
                v_px: uv_px.y,
            })
        }
    }

    /// Undistorts a pixel to an ideal (distortion-free) pixel with the same intrinsics.
    pub fn undistort_pixel(&self, uv_px: Vector2<f64>) -> Result<Vector2<f64>, CameraError> {
        let xy = self.undistort_normalized(uv_px)?;
        Ok(Vector2::new(
            self.fx_px * xy.x + self.cx_px,
            self.fy_px * xy.y + self.cy_px,
        ))
    }

    /// Unit ray in the camera frame through a pixel.
    pub fn unproject(&self, uv_px: Vector2<f64>) -> Result<Vector3<f64>, CameraError> {
        let xy = self.undistort_normalized(uv_px)?;
        Ok(Vector3::new(xy.x, xy.y, 1.0).normalize())
    }

    /// The 3×3 camera matrix K, row-major.
    pub fn camera_matrix(&self) -> [[f64; 3]; 3] {
        [
            [self.fx_px, 0.0, self.cx_px],
            [0.0, self.fy_px, self.cy_px],
            [0.0, 0.0, 1.0],
        ]
    }

    /// Loads an OpenCV FileStorage YAML file (`camera_matrix`, `distortion_coefficients`,
    /// `image_width`, `image_height`), as written by OpenCV's calibration tools.
    pub fn load_yaml(path: &Path) -> Result<Self, CameraError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| CameraError::Io {
            file: file.clone(),
            reason: e.to_string(),
        })?;
        Self::from_yaml_str(&text, &file)
    }

    /// Parses OpenCV FileStorage YAML text; `file` names the source in errors.
    pub fn from_yaml_str(text: &str, file: &str) -> Result<Self, CameraError> {
        let doc = opencv_yaml::parse(text, file)?;
        let bad = |key: &str, reason: String| CameraError::BadKey {
            file: file.into(),
            key: key.into(),
            reason,
        };
        let k = doc.matrix("camera_matrix")?;
        if k.rows != 3 || k.cols != 3 {
            return Err(bad(
                "camera_matrix",
                format!("expected 3×3, found {}×{}", k.rows, k.cols),
            ));
        }
        let d = doc.matrix("distortion_coefficients")?;
        let w = doc.integer("image_width")?;
        let h = doc.integer("image_height")?;
        if w <= 0 || h <= 0 || w > 100_000 || h > 100_000 {
            return Err(bad("image_width", format!("image size {w}×{h} is not plausible")));
        }
        if k.data[1].abs() > 1e-12
            || k.data[3] != 0.0
            || k.data[6] != 0.0
            || k.data[7] != 0.0
            || k.data[8] != 1.0
        {
            return Err(bad(
                "camera_matrix",
                "expected [[fx,0,cx],[0,fy,cy],[0,0,1]] (skew is not supported)".into(),
            ));
        }
        CameraModel::new(
            k.data[0], k.data[4], k.data[2], k.data[5], &d.data, w as u32, h as u32,
        )
        .map_err(|e| bad("camera_matrix", e.to_string()))
    }

    /// Serialises to OpenCV FileStorage YAML (loads in `cv::FileStorage`).
    pub fn to_yaml(&self) -> String {
        let n = self.distortion_len();
        let d: Vec<String> = self.distortion[..n].iter().map(|v| format!("{v:.17e}")).collect();
        format!(
            "%YAML:1.0\n---\nimage_width: {}\nimage_height: {}\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ {:.17e}, 0., {:.17e}, 0., {:.17e}, {:.17e}, 0., 0., 1. ]\ndistortion_coefficients: !!opencv-matrix\n   rows: {}\n   cols: 1\n   dt: d\n   data: [ {} ]\n",
            self.width_px,
            self.height_px,
            self.fx_px,
            self.cx_px,
            self.fy_px,
            self.cy_px,
            n,
            d.join(", ")
        )
    }
}

/// A minimal reader for the subset of OpenCV FileStorage YAML that calibration files use:
/// top-level scalars and `!!opencv-matrix` maps with `rows`, `cols`, `dt`, `data: [ ... ]`
/// (data may span lines). Nested sequences and other maps are skipped.
pub mod opencv_yaml {
    use super::CameraError;
    use std::collections::BTreeMap;

    #[derive(Debug, Clone, PartialEq)]
    pub struct CvMatrix {
        pub rows: usize,
        pub cols: usize,
        pub data: Vec<f64>,
    }

    #[derive(Debug, Default)]
    pub struct Doc {
        file: String,
        scalars: BTreeMap<String, String>,
        matrices: BTreeMap<String, CvMatrix>,
    }

    impl Doc {
        pub fn matrix(&self, key: &str) -> Result<&CvMatrix, CameraError> {
            self.matrices.get(key).ok_or_else(|| CameraError::MissingKey {
                file: self.file.clone(),
                key: key.into(),
            })
        }
        pub fn integer(&self, key: &str) -> Result<i64, CameraError> {
            let s = self.scalars.get(key).ok_or_else(|| CameraError::MissingKey {
                file: self.file.clone(),
                key: key.into(),
            })?;
            s.trim().parse::<i64>().map_err(|_| CameraError::BadKey {
                file: self.file.clone(),
                key: key.into(),
                reason: format!("expected an integer, found `{s}`"),
            })
        }
    }

    fn parse_number(s: &str) -> Option<f64> {
        let s = s.trim();
        match s {
            ".Inf" | ".inf" => Some(f64::INFINITY),
            "-.Inf" | "-.inf" => Some(f64::NEG_INFINITY),
            ".NaN" | ".nan" => Some(f64::NAN),
            _ => s.parse::<f64>().ok(),
        }
    }

    pub fn parse(text: &str, file: &str) -> Result<Doc, CameraError> {
        let bad = |key: &str, reason: String| CameraError::BadKey {
            file: file.into(),
            key: key.into(),
            reason,
        };
        let mut doc = Doc {
            file: file.into(),
            ..Default::default()
        };
        let lines: Vec<&str> = text.lines().collect();
        if !lines.first().is_some_and(|l| l.trim_start().starts_with("%YAML")) {
            return Err(CameraError::BadKey {
                file: file.into(),
                key: "%YAML".into(),
                reason: "not an OpenCV FileStorage YAML file (first line must be %YAML:1.0)".into(),
            });
        }
        let mut i = 1;
        while i < lines.len() {
            let line = lines[i];
            i += 1;
            if line.trim().is_empty() || line.trim_start().starts_with('#') || line.trim() == "---" {
                continue;
            }
            if line.starts_with(' ') || line.starts_with('\t') {
                continue; // belongs to a structure we skip
            }
            let Some((key, rest)) = line.split_once(':') else {
                return Err(bad(line.trim(), "expected `key: value`".into()));
            };
            let key = key.trim().to_string();
            let rest = rest.trim();
            if rest.starts_with("!!opencv-matrix") {
                let (fields, next) = matrix_fields(&lines, i, &key, file)?;
                i = next;
                let m = matrix(&fields, &key, file)?;
                doc.matrices.insert(key, m);
            } else {
                doc.scalars.insert(key, rest.to_string());
            }
        }
        Ok(doc)
    }

    /// The indented `k: v` lines of matrix `key` from line `i` on (its `data` list may span
    /// lines), and the index of the line after them.
    fn matrix_fields(
        lines: &[&str],
        mut i: usize,
        key: &str,
        file: &str,
    ) -> Result<(BTreeMap<String, String>, usize), CameraError> {
        let mut fields: BTreeMap<String, String> = BTreeMap::new();
        while i < lines.len() && (lines[i].starts_with(' ') || lines[i].starts_with('\t')) {
            let l = lines[i].trim();
            i += 1;
            if let Some((k, v)) = l.split_once(':') {
                let k = k.trim().to_string();
                let mut v = v.trim().to_string();
                if k == "data" {
                    while !v.contains(']') && i < lines.len() {
                        v.push(' ');
                        v.push_str(lines[i].trim());
                        i += 1;
                    }
                    if !v.contains(']') {
                        return Err(CameraError::BadKey {
                            file: file.into(),
                            key: key.into(),
                            reason: "`data` list is not closed (truncated file?)".into(),
                        });
                    }
                }
                fields.insert(k, v);
            }
        }
        Ok((fields, i))
    }

    /// Matrix `key` from its `rows`, `cols` and `data` fields: finite values, as many as it has cells.
    fn matrix(fields: &BTreeMap<String, String>, key: &str, file: &str) -> Result<CvMatrix, CameraError> {
        let bad = |reason: String| CameraError::BadKey {
            file: file.into(),
            key: key.into(),
            reason,
        };
        let get = |k: &str| fields.get(k).ok_or_else(|| bad(format!("matrix lacks `{k}`")));
        let rows: usize = get("rows")?
            .parse()
            .map_err(|_| bad("`rows` is not an integer".into()))?;
        let cols: usize = get("cols")?
            .parse()
            .map_err(|_| bad("`cols` is not an integer".into()))?;
        let data_s = get("data")?;
        let inner = data_s.trim().trim_start_matches('[').trim_end_matches(']');
        let mut data = Vec::new();
        for tok in inner.split(',').map(str::trim).filter(|t| !t.is_empty()) {
            let v = parse_number(tok).ok_or_else(|| bad(format!("`{tok}` is not a number")))?;
            if !v.is_finite() {
                return Err(bad(format!("value `{tok}` is not finite")));
            }
            data.push(v);
        }
        if data.len() != rows * cols {
            return Err(bad(format!(
                "{rows}×{cols} matrix needs {} values, found {}",
                rows * cols,
                data.len()
            )));
        }
        Ok(CvMatrix { rows, cols, data })
    }
}
