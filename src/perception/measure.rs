//! Blob → metric work-plane measurement → `camera_from_object` (pure geometry).
//!
//! Method (back-projection, chosen over rectifying the image): the blob's boundary contour is moved
//! half a pixel outward (OpenCV traces boundary-pixel centres; the edge lies between pixels), each
//! vertex is undistorted through the camera model and its ray intersected with the plane at the part's
//! top-face height, and the region's moments are integrated exactly over the resulting plane polygon
//! (Green's theorem). This is exact for perspective and distortion at the contour vertices, costs
//! O(contour length) per blob instead of a full-image warp, and needs no resampling.

use crate::geometry::camera::CameraModel;
use crate::geometry::frames::{rz, Camera, Object, Plane, Transform};
use crate::geometry::moments::{principal_frame, region_moments};
use crate::parts::{signature, Signature};
use crate::vision::blobs::{Blob, Moments};
use crate::vision::GreyImage;
use nalgebra::{Vector2, Vector3};

/// Errors of localisation.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LocalizeError {
    #[error("a contour ray does not meet the work plane in front of the camera")]
    RayMissesPlane,
    #[error("camera: {0}")]
    Camera(#[from] crate::geometry::camera::CameraError),
    #[error("blob has no contour")]
    NoContour,
}

/// Offsets a closed contour by `d` px away from the region's material. `outer` tells whether the
/// contour bounds the region (true) or a hole in it (false).
fn offset_contour(c: &[[f64; 2]], d: f64, outer: bool) -> Vec<[f64; 2]> {
    let n = c.len();
    if n < 3 {
        return c.to_vec();
    }
    let area: f64 = 0.5
        * (0..n)
            .map(|i| c[i][0] * c[(i + 1) % n][1] - c[(i + 1) % n][0] * c[i][1])
            .sum::<f64>();
    // For a positive (CCW in these axes) polygon the right-hand normal (dy, −dx) points outward.
    let sign = if (area > 0.0) == outer { 1.0 } else { -1.0 };
    (0..n)
        .map(|i| {
            let p = c[(i + n - 1) % n];
            let q = c[(i + 1) % n];
            let (dx, dy) = (q[0] - p[0], q[1] - p[1]);
            let len = dx.hypot(dy).max(1e-12);
            [c[i][0] + sign * d * dy / len, c[i][1] - sign * d * dx / len]
        })
        .collect()
}

/// The outer or a hole contour moved onto the sub-pixel edge. Each boundary-pixel centre p moves
/// along its outward normal n to where the grey level crosses the local mid-level between the part
/// and its surroundings: the levels are read 1.5 px inside and 2.5 px outside (beyond the blur), so
/// a background that varies across the image (light gradient, texture) does not shift the edge as a
/// global threshold would; the crossing is interpolated between samples half a pixel apart from
/// p − n to p + 2n. Where no crossing is found (a neighbouring part, the image border) the point
/// moves to where the image crosses the global threshold `threshold`, else by the half pixel of the
/// binary boundary.
///
/// Without a global threshold (`None`: an edge-based mask, whose boundary pixels may lie up to two
/// pixels inside the edge) the levels are read 1.5 px inside and 3.5 px outside, the crossing is
/// searched from p − n to p + 3n, it counts where the two levels differ by at least
/// [`MIN_LOCAL_STEP`], and the fallback is the half pixel.
fn subpixel_contour(c: &[[f64; 2]], outer: bool, img: &GreyImage, threshold: Option<f64>) -> Vec<[f64; 2]> {
    const NEAR: [f64; 7] = [-1.0, -0.5, 0.0, 0.5, 1.0, 1.5, 2.0];
    const WIDE: [f64; 9] = [-1.0, -0.5, 0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0];
    let unit = offset_contour(c, 1.0, outer);
    c.iter()
        .zip(&unit)
        .map(|(p, q)| {
            let n = [q[0] - p[0], q[1] - p[1]];
            let at = |k: f64| bilinear(img, [p[0] + k * n[0], p[1] + k * n[1]]);
            let crossing = |level: f64, ks: &[f64]| -> Option<f64> {
                let vals: Vec<f64> = ks.iter().map(|&k| at(k)).collect::<Option<_>>()?;
                (0..ks.len() - 1).find_map(|i| {
                    let (a, b) = (vals[i] - level, vals[i + 1] - level);
                    (a * b <= 0.0 && (a - b).abs() > 1e-9).then(|| ks[i] + (ks[i + 1] - ks[i]) * a / (a - b))
                })
            };
            let t = match threshold {
                Some(threshold) => {
                    let local = match (at(-1.5), at(2.5)) {
                        (Some(inside), Some(outside))
                            if (inside - threshold) * (outside - threshold) < 0.0 =>
                        {
                            crossing(0.5 * (inside + outside), &NEAR)
                        }
                        _ => None,
                    };
                    local.or_else(|| crossing(threshold, &[0.0, 1.0])).unwrap_or(0.5)
                }
                None => match (at(-1.5), at(3.5)) {
                    (Some(inside), Some(outside)) if (inside - outside).abs() >= MIN_LOCAL_STEP => {
                        crossing(0.5 * (inside + outside), &WIDE)
                    }
                    _ => None,
                }
                .unwrap_or(0.5),
            };
            [p[0] + t * n[0], p[1] + t * n[1]]
        })
        .collect()
}

/// Grey levels between a part and its surroundings below which an edge-based boundary point is
/// not refined (noise would place it).
pub const MIN_LOCAL_STEP: f64 = 8.0;

/// Bilinear grey level at (x, y) px (OpenCV convention: pixel centres at integers); None outside.
fn bilinear(img: &GreyImage, p: [f64; 2]) -> Option<f64> {
    let (x, y) = (p[0], p[1]);
    if !(x >= 0.0 && y >= 0.0 && x <= (img.width - 1) as f64 && y <= (img.height - 1) as f64) {
        return None;
    }
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(img.width - 1), (y0 + 1).min(img.height - 1));
    let (fx, fy) = (x - x0 as f64, y - y0 as f64);
    let g = |u: usize, v: usize| img.data[v * img.width + u] as f64;
    Some(
        (g(x0, y0) * (1.0 - fx) + g(x1, y0) * fx) * (1.0 - fy)
            + (g(x0, y1) * (1.0 - fx) + g(x1, y1) * fx) * fy,
    )
}

/// Back-projects pixel points onto the plane z = `height_m` of the plane frame; returns plane (x, y).
pub fn back_project(
    camera: &CameraModel,
    camera_from_plane: &Transform<Camera, Plane>,
    pts_px: &[[f64; 2]],
    height_m: f64,
) -> Result<Vec<[f64; 2]>, LocalizeError> {
    let plane_from_camera = camera_from_plane.inverse();
    let o = plane_from_camera.translation();
    pts_px
        .iter()
        .map(|p| {
            let xy = camera.undistort_normalized(Vector2::new(p[0], p[1]))?;
            let d = plane_from_camera.transform_direction(&Vector3::new(xy.x, xy.y, 1.0));
            cut_plane(o, &d, height_m)
        })
        .collect()
}

/// Where the ray from `o` along `d` (plane frame) meets the plane z = `height_m`: (x, y), or
/// `RayMissesPlane` when it runs parallel to it or meets it behind the camera.
fn cut_plane(o: &Vector3<f64>, d: &Vector3<f64>, height_m: f64) -> Result<[f64; 2], LocalizeError> {
    if d.z.abs() < 1e-12 {
        return Err(LocalizeError::RayMissesPlane);
    }
    let t = (height_m - o.z) / d.z;
    if t <= 0.0 {
        return Err(LocalizeError::RayMissesPlane);
    }
    Ok([o.x + t * d.x, o.y + t * d.y])
}

/// A blob measured on the work plane.
#[derive(Debug, Clone)]
pub struct PlaneRegion {
    pub moments: Moments,
    pub signature: Signature,
    /// Centroid (m) and major-axis angle (rad) in the plane frame.
    pub centroid_m: [f64; 2],
    pub angle_rad: f64,
    pub axis_defined: bool,
    pub direction_defined: bool,
}

/// Measures a blob on the plane at `height_m`, its boundary half a pixel outside the boundary pixels'
/// centres (the binary mask's edge).
pub fn measure(
    camera: &CameraModel,
    camera_from_plane: &Transform<Camera, Plane>,
    blob: &Blob,
    height_m: f64,
) -> Result<PlaneRegion, LocalizeError> {
    measure_with(camera, camera_from_plane, blob, height_m, None)
}

fn measure_with(
    camera: &CameraModel,
    camera_from_plane: &Transform<Camera, Plane>,
    blob: &Blob,
    height_m: f64,
    edge: Option<(&GreyImage, Option<u8>)>,
) -> Result<PlaneRegion, LocalizeError> {
    boundary_rays(camera, camera_from_plane, blob, edge)?.measure_at(height_m)
}

/// A blob's boundary (outer, then holes) as viewing rays in the plane frame: refined in the image
/// and undistorted once, then intersected with the plane at any height ([`BoundaryRays::measure_at`]);
/// recognition on the plane and the pose at the part's top face share it.
pub struct BoundaryRays {
    /// The camera centre in the plane frame.
    origin: Vector3<f64>,
    outer: Vec<Vector3<f64>>,
    holes: Vec<Vec<Vector3<f64>>>,
}

/// The boundary of `blob` as rays: on the sub-pixel edge where `edge` gives the image (and the
/// global level, or None for the local half level), else half a pixel outside the boundary pixels.
pub fn boundary_rays(
    camera: &CameraModel,
    camera_from_plane: &Transform<Camera, Plane>,
    blob: &Blob,
    edge: Option<(&GreyImage, Option<u8>)>,
) -> Result<BoundaryRays, LocalizeError> {
    if blob.outer_contour_px.len() < 3 {
        return Err(LocalizeError::NoContour);
    }
    // The mask is v ≥ t (or v < t, inverted): either way the edge is where the grey level crosses
    // t − ½, between the last level out of the mask and the first in it.
    let boundary = |c: &[[f64; 2]], outer: bool| match edge {
        Some((img, t)) => subpixel_contour(c, outer, img, t.map(|t| t as f64 - 0.5)),
        None => offset_contour(c, 0.5, outer),
    };
    let plane_from_camera = camera_from_plane.inverse();
    let rays = |pts: &[[f64; 2]]| -> Result<Vec<Vector3<f64>>, LocalizeError> {
        pts.iter()
            .map(|p| {
                let xy = camera.undistort_normalized(Vector2::new(p[0], p[1]))?;
                Ok(plane_from_camera.transform_direction(&Vector3::new(xy.x, xy.y, 1.0)))
            })
            .collect()
    };
    let outer = rays(&boundary(&blob.outer_contour_px, true))?;
    let holes = blob
        .hole_contours_px
        .iter()
        .map(|h| rays(&boundary(h, false)))
        .collect::<Result<_, _>>()?;
    Ok(BoundaryRays {
        origin: *plane_from_camera.translation(),
        outer,
        holes,
    })
}

impl BoundaryRays {
    /// The region the rays cut out of the plane lifted by `height_m` (as [`back_project`] point by
    /// point): moments, signature, centroid and axes.
    pub fn measure_at(&self, height_m: f64) -> Result<PlaneRegion, LocalizeError> {
        let cut = |rays: &[Vector3<f64>]| -> Result<Vec<[f64; 2]>, LocalizeError> {
            rays.iter()
                .map(|d| cut_plane(&self.origin, d, height_m))
                .collect()
        };
        let outer = cut(&self.outer)?;
        let holes = self.holes.iter().map(|h| cut(h)).collect::<Result<Vec<_>, _>>()?;
        let m = region_moments(&outer, &holes);
        let (c, angle, axis, dir) = principal_frame(&m);
        Ok(PlaneRegion {
            signature: signature(&m, holes.len() as u32),
            moments: m,
            centroid_m: c,
            angle_rad: angle,
            axis_defined: axis,
            direction_defined: dir,
        })
    }
}

/// ^camera T_object for a region on the plane: origin at the top-face centroid (height above the
/// plane), z along the plane normal toward the camera, x along the measured major axis.
pub fn camera_from_object(
    camera_from_plane: &Transform<Camera, Plane>,
    centroid_m: [f64; 2],
    angle_rad: f64,
    height_m: f64,
) -> Transform<Camera, Object> {
    let plane_from_object = Transform::<Plane, Object>::from_parts_unchecked(
        rz(angle_rad),
        Vector3::new(centroid_m[0], centroid_m[1], height_m),
    );
    *camera_from_plane * plane_from_object
}
