//! Poses of flat tagged objects on the work plane: the tag-on-plane fit of a tag's corners, and its
//! fusion with the object's recognised silhouette.

use crate::config::Cell;
use crate::geometry::frames::{Camera, Object, Plane, Transform};

/// Per-pixel corner/contour noise assumed for parts' σ (px), from the rendered-scene measurements.
pub const PART_PIXEL_SIGMA: f64 = 0.1;

/// A tagged object's pose from its tag's corners and the work plane.
pub struct PlanePose {
    pub camera_from_object: Transform<Camera, Object>,
    pub position_sigma_m: f64,
    pub rotation_sigma_rad: f64,
    /// The object origin on the plane (m) and its angle (rad).
    pub plane_xy_m: [f64; 2],
    pub plane_angle_rad: f64,
}

/// A silhouette and a tag agree on one object when their origins are this close on the plane …
const FUSE_MAX_OFFSET_M: f64 = 3e-3;
/// … and their axes this close (mod 180° when the silhouette's direction is a convention).
const FUSE_MAX_ANGLE_RAD: f64 = 0.05;

/// The tagged object's silhouette, when the part analysis found it where the tag says: its pose is
/// then the silhouette's (contour moments: ~0.02 mm, ~0.03° on rendered scenes, far better than four
/// corners of a small tag), with the tag choosing between the silhouette's two directions when the
/// part is symmetric. None when no recognised blob of that part lies at the tag.
pub fn fuse_with_silhouette(
    cell: &Cell,
    located: &super::Located,
    object: &str,
    fp: &PlanePose,
) -> Option<(Transform<Camera, Object>, f64, f64)> {
    let part = cell.parts.get(object)?;
    let wrap = crate::geometry::frames::wrap_pi;
    located
        .parts
        .iter()
        .filter(|p| p.recognition.part.as_deref() == Some(object) && p.camera_from_object.is_some())
        .filter(|p| {
            (p.plane_xy_m[0] - fp.plane_xy_m[0]).hypot(p.plane_xy_m[1] - fp.plane_xy_m[1])
                <= FUSE_MAX_OFFSET_M
        })
        .find_map(|p| {
            let angle = if !part.axis_defined {
                // A disk: the silhouette has no axis; the tag's angle stands.
                fp.plane_angle_rad
            } else {
                // The silhouette's axis, turned by 180° when that is nearer the tag's direction.
                let a = p.plane_angle_rad;
                let b = wrap(a + std::f64::consts::PI);
                let pick = if wrap(a - fp.plane_angle_rad).abs() <= wrap(b - fp.plane_angle_rad).abs() {
                    a
                } else {
                    b
                };
                if !p.orientation_ambiguous && (pick - a).abs() > 1e-12 {
                    // The silhouette's own direction disagrees with the tag's: do not fuse.
                    return None;
                }
                pick
            };
            if wrap(angle - fp.plane_angle_rad).abs() > FUSE_MAX_ANGLE_RAD {
                return None;
            }
            let t = super::measure::camera_from_object(
                located.camera_from_plane.as_ref()?,
                p.plane_xy_m,
                angle,
                part.thickness_m,
            );
            let z = t.translation().z;
            let pos_sigma = PART_PIXEL_SIGMA * z / cell.camera.fx_px.min(cell.camera.fy_px);
            let half_len = part.outer.iter().map(|q| q[0].abs()).fold(1e-6, f64::max);
            Some((t, pos_sigma, pos_sigma / half_len))
        })
}

/// Corners farther than this from the fitted plane pose (RMS) mean the tag does not lie flat.
const FLAT_TAG_MAX_RMS_M: f64 = 0.5e-3;

/// The pose of a tagged object lying flat on the work plane, from its tag's corners alone: each corner
/// ray meets the plane at the tag's height (the object's top face plus `object_from_tag`'s z), and a
/// 2-D rigid fit of the tag's model corners to those points gives x, y and the angle. With the plane
/// known this has 3 unknowns for 8 measurements, so it is far better conditioned than the tag's own
/// 6-DOF pose (no depth-from-scale, no face-on ambiguity). None when the tag is not mounted flat
/// (`object_from_tag` tilts z); Err(rms) when the corners do not fit the plane.
pub fn tag_on_plane(
    cell: &Cell,
    camera_from_plane: &Transform<Camera, Plane>,
    corners_px: &[[f64; 2]; 4],
    size_m: f64,
    obj: &crate::config::TaggedObject,
    thickness_m: f64,
) -> Option<Result<PlanePose, f64>> {
    let oft = &obj.object_from_tag;
    if (oft.rotation()[(2, 2)] - 1.0).abs() > 1e-9 {
        return None;
    }
    let h = thickness_m + oft.translation().z;
    let meas = super::measure::back_project(&cell.camera, camera_from_plane, corners_px, h).ok()?;
    let model: Vec<[f64; 2]> = crate::vision::tags::tag_corners(size_m)
        .iter()
        .map(|c| {
            let p = oft.transform_point(c);
            [p.x, p.y]
        })
        .collect();
    let mean = |v: &[[f64; 2]]| {
        [
            v.iter().map(|p| p[0]).sum::<f64>() / 4.0,
            v.iter().map(|p| p[1]).sum::<f64>() / 4.0,
        ]
    };
    let (mm, pm) = (mean(&model), mean(&meas));
    let (mut sc, mut ss, mut r2) = (0.0, 0.0, 0.0);
    for (m, p) in model.iter().zip(&meas) {
        let (mx, my, px, py) = (m[0] - mm[0], m[1] - mm[1], p[0] - pm[0], p[1] - pm[1]);
        sc += mx * px + my * py;
        ss += mx * py - my * px;
        r2 += mx * mx + my * my;
    }
    let th = ss.atan2(sc);
    let (s, c) = th.sin_cos();
    // Plane position of the object origin: p = R m + t with m = 0.
    let t = [pm[0] - (c * mm[0] - s * mm[1]), pm[1] - (s * mm[0] + c * mm[1])];
    let rms = (model
        .iter()
        .zip(&meas)
        .map(|(m, p)| {
            let (qx, qy) = (c * m[0] - s * m[1] + t[0], s * m[0] + c * m[1] + t[1]);
            (qx - p[0]).powi(2) + (qy - p[1]).powi(2)
        })
        .sum::<f64>()
        / 4.0)
        .sqrt();
    if rms > FLAT_TAG_MAX_RMS_M {
        return Some(Err(rms));
    }
    let camera_from_object = super::measure::camera_from_object(camera_from_plane, t, th, thickness_m);
    // Per-corner plane noise from the corner σ at this depth; the centroid of 4 averages it down,
    // and the angle's least-squares σ is σ / √Σr².
    let z = camera_from_object.translation().z;
    let f = cell.camera.fx_px.min(cell.camera.fy_px);
    let sigma_px = cell.tags.corner_sigma_px.unwrap_or(0.1);
    let sp = sigma_px * z / f;
    Some(Ok(PlanePose {
        camera_from_object,
        position_sigma_m: sp * std::f64::consts::SQRT_2 / 2.0,
        rotation_sigma_rad: sp / r2.sqrt().max(1e-9),
        plane_xy_m: t,
        plane_angle_rad: th,
    }))
}
