//! Ray maps: the undistorted normalised ray at every pixel centre of a camera, built once.

use super::camera::{CameraError, CameraModel};
use nalgebra::Vector2;

/// Undistorted normalised ray (x, y) at every pixel centre; built once per camera.
pub struct RayMap {
    pub width: usize,
    pub height: usize,
    xy: Vec<[f64; 2]>,
}

impl RayMap {
    pub fn new(camera: &CameraModel) -> Result<Self, CameraError> {
        let (w, h) = (camera.width_px as usize, camera.height_px as usize);
        let mut xy = Vec::with_capacity(w * h);
        for v in 0..h {
            for u in 0..w {
                let n = camera.undistort_normalized(Vector2::new(u as f64, v as f64))?;
                xy.push([n.x, n.y]);
            }
        }
        Ok(RayMap {
            width: w,
            height: h,
            xy,
        })
    }

    /// Bilinear ray at sub-pixel (u, v).
    pub fn at(&self, u: f64, v: f64) -> [f64; 2] {
        let u = u.clamp(0.0, (self.width - 1) as f64);
        let v = v.clamp(0.0, (self.height - 1) as f64);
        let (u0, v0) = (u.floor() as usize, v.floor() as usize);
        let (u1, v1) = ((u0 + 1).min(self.width - 1), (v0 + 1).min(self.height - 1));
        let (fu, fv) = (u - u0 as f64, v - v0 as f64);
        let g = |uu: usize, vv: usize| self.xy[vv * self.width + uu];
        let (a, b, c, d) = (g(u0, v0), g(u1, v0), g(u0, v1), g(u1, v1));
        let mut out = [0.0; 2];
        for k in 0..2 {
            out[k] = (a[k] * (1.0 - fu) + b[k] * fu) * (1.0 - fv) + (c[k] * (1.0 - fu) + d[k] * fu) * fv;
        }
        out
    }
}
