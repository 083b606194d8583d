//! Image → blobs → recognised parts with `camera_from_object` (the vision half of the pipeline).

use super::measure::{self, LocalizeError};
use crate::config::Cell;
use crate::geometry::frames::{Camera, Object, Plane, Transform};
use crate::parts::Recognition;
use crate::vision::blobs::{find_blobs, Blob};
use crate::vision::{threshold, GreyImage, VisionError};

/// A recognised part.
#[derive(Debug, Clone)]
pub struct FoundPart {
    /// Index into `blobs`.
    pub blob: usize,
    pub recognition: Recognition,
    /// Present when the blob was recognised.
    pub camera_from_object: Option<Transform<Camera, Object>>,
    /// Centroid and major-axis angle on the plane (m, rad, plane frame) at the part's top face.
    pub plane_xy_m: [f64; 2],
    pub plane_angle_rad: f64,
    /// The x direction of the object frame is a convention, not measured (symmetric part).
    pub orientation_ambiguous: bool,
    pub centroid_px: [f64; 2],
}

/// The analysis of one image.
#[derive(Debug, Clone)]
pub struct Analysis {
    pub width_px: usize,
    pub height_px: usize,
    pub threshold: Option<u8>,
    /// The segmentation method used (`auto` says which it chose: `otsu` or `flatten`).
    pub segmentation: &'static str,
    pub blobs: Vec<Blob>,
    pub parts: Vec<FoundPart>,
    pub warnings: Vec<String>,
}

/// Errors of analysis.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AnalyzeError {
    #[error(transparent)]
    Vision(#[from] VisionError),
    #[error(transparent)]
    Plane(#[from] crate::config::PlaneError),
    #[error("image is {got_w}×{got_h} but the camera is calibrated for {want_w}×{want_h}")]
    SizeMismatch {
        got_w: usize,
        got_h: usize,
        want_w: u32,
        want_h: u32,
    },
    #[error(transparent)]
    Budget(#[from] crate::budget::Exceeded),
}

impl AnalyzeError {
    pub fn code(&self) -> crate::error::ErrorCode {
        match self {
            AnalyzeError::Vision(e) => e.code(),
            AnalyzeError::Plane(e) => e.code(),
            AnalyzeError::SizeMismatch { .. } => crate::error::ErrorCode::ImageSizeMismatch,
            AnalyzeError::Budget(e) => e.code(),
        }
    }
}

/// Analyses a decoded image with the cell's camera, plane, parts and vision settings.
/// `camera_from_plane` is the work plane as seen in this image ([`Cell::camera_from_plane`]).
pub fn analyze(
    cell: &Cell,
    img: &GreyImage,
    camera_from_plane: &Transform<Camera, Plane>,
) -> Result<Analysis, AnalyzeError> {
    check_size(cell, img)?;
    let v = &cell.vision;
    let seg = threshold::segment(img, v.threshold, v.invert)?;
    check_edges(cell, &seg.mask)?;
    // Sub-pixel edges at the level, on the image the level was found on (flattened or not).
    let level_img = seg.flattened.as_ref().unwrap_or(img);
    let mut a = analyze_mask(cell, camera_from_plane, level_img, seg.mask, seg.level, &[])?;
    a.segmentation = seg.method;
    Ok(a)
}

pub(super) fn check_size(cell: &Cell, img: &GreyImage) -> Result<(), AnalyzeError> {
    let cam = &cell.camera;
    if img.width != cam.width_px as usize || img.height != cam.height_px as usize {
        return Err(AnalyzeError::SizeMismatch {
            got_w: img.width,
            got_h: img.height,
            want_w: cam.width_px,
            want_h: cam.height_px,
        });
    }
    Ok(())
}

/// Refuses a mask that is texture or noise (`vision.max_edge_density`) before blob or tag work.
pub(super) fn check_edges(cell: &Cell, mask: &GreyImage) -> Result<(), AnalyzeError> {
    let d = crate::vision::blobs::edge_density(mask);
    let max = cell.vision.max_edge_density;
    if d > max {
        return Err(VisionError::Unanalysable(format!(
            "{:.1} % of neighbouring pixels differ in the threshold mask (at most {:.1} %): texture or noise, not parts",
            d * 100.0,
            max * 100.0
        ))
        .into());
    }
    Ok(())
}

/// Grows a quad about its centre by `px` pixels along each half-diagonal.
fn grow(q: &[[f64; 2]; 4], px: f64) -> [[f64; 2]; 4] {
    let c = [
        q.iter().map(|p| p[0]).sum::<f64>() / 4.0,
        q.iter().map(|p| p[1]).sum::<f64>() / 4.0,
    ];
    q.map(|p| {
        let (dx, dy) = (p[0] - c[0], p[1] - c[1]);
        let r = dx.hypot(dy).max(1e-9);
        [p[0] + dx * px / r, p[1] + dy * px / r]
    })
}

/// Sets every mask pixel whose centre lies inside the convex quad to foreground (255).
fn fill_quad(mask: &mut GreyImage, q: &[[f64; 2]; 4]) {
    let (w, h) = (mask.width as f64, mask.height as f64);
    let lo = |i: usize| q.iter().map(|p| p[i]).fold(f64::INFINITY, f64::min);
    let hi = |i: usize| q.iter().map(|p| p[i]).fold(f64::NEG_INFINITY, f64::max);
    if !(lo(0).is_finite() && hi(0).is_finite() && lo(1).is_finite() && hi(1).is_finite()) {
        return;
    }
    let (u0, u1) = (lo(0).floor().max(0.0), hi(0).ceil().min(w - 1.0));
    let (v0, v1) = (lo(1).floor().max(0.0), hi(1).ceil().min(h - 1.0));
    if u0 > u1 || v0 > v1 {
        return;
    }
    // Inside when every edge's cross product has the same sign (either winding).
    let side =
        |a: [f64; 2], b: [f64; 2], x: f64, y: f64| (b[0] - a[0]) * (y - a[1]) - (b[1] - a[1]) * (x - a[0]);
    for v in v0 as usize..=v1 as usize {
        for u in u0 as usize..=u1 as usize {
            let (x, y) = (u as f64, v as f64);
            let s: Vec<f64> = (0..4).map(|i| side(q[i], q[(i + 1) % 4], x, y)).collect();
            if s.iter().all(|&t| t >= 0.0) || s.iter().all(|&t| t <= 0.0) {
                mask.data[v * mask.width + u] = 255;
            }
        }
    }
}

/// Tags are searched this far around the foreground's bounding box (`tags.search = "foreground"`):
/// a tag's blurred outer edge and a few pixels of its quiet zone.
pub const FOREGROUND_MARGIN_PX: usize = 8;

/// The analysis from a thresholded mask (threshold `t`), with the black squares of detected tags
/// (`tag_quads`, corners in pixels) filled as foreground first: a tag printed on a part then leaves
/// the part's silhouette whole instead of cutting it into the tag's cells.
pub(super) fn analyze_mask(
    cell: &Cell,
    camera_from_plane: &Transform<Camera, Plane>,
    img: &GreyImage,
    mut mask: GreyImage,
    t: Option<u8>,
    tag_quads: &[[[f64; 2]; 4]],
) -> Result<Analysis, AnalyzeError> {
    let cam = &cell.camera;
    let v = &cell.vision;
    for q in tag_quads {
        // 1.5 px more than the black square covers its blurred edge.
        fill_quad(&mut mask, &grow(q, 1.5));
    }
    let blobs = find_blobs(&mask, v.eight_connected, v.min_area_px)?;
    let mut parts = Vec::new();
    let mut warnings = Vec::new();
    for (i, b) in blobs.iter().enumerate() {
        if i % 32 == 0 {
            crate::budget::check("part analysis")?;
        }
        if b.touches_border {
            warnings.push(format!("blob {i} touches the image border; skipped"));
            continue;
        }
        // Pass 1 on the plane itself for the class, pass 2 at the part's top-face height for the pose.
        // On the sub-pixel edge when the mask came from one global threshold.
        let measure_at = |h: f64| match t {
            Some(level) => measure::measure_subpixel(cam, camera_from_plane, b, h, img, level),
            None => measure::measure(cam, camera_from_plane, b, h),
        };
        let first = match measure_at(0.0) {
            Ok(r) => r,
            Err(e @ LocalizeError::NoContour)
            | Err(e @ LocalizeError::RayMissesPlane)
            | Err(e @ LocalizeError::Camera(_)) => {
                warnings.push(format!("blob {i}: {e}"));
                continue;
            }
        };
        let rec = cell.parts.recognise(&first.signature);
        let Some(name) = rec.part.clone() else {
            warnings.push(format!(
                "blob {i}: no part within the reject distance (nearest `{}` at {:.2})",
                rec.nearest, rec.distance
            ));
            parts.push(FoundPart {
                blob: i,
                recognition: rec,
                camera_from_object: None,
                plane_xy_m: first.centroid_m,
                plane_angle_rad: first.angle_rad,
                orientation_ambiguous: !first.direction_defined,
                centroid_px: b.centroid_px,
            });
            continue;
        };
        let Some(part) = cell.parts.get(&name) else {
            // `recognise` names library parts only; kept as a warning rather than a panic.
            warnings.push(format!("blob {i}: `{name}` is not in the part library"));
            continue;
        };
        let region = match measure_at(part.thickness_m) {
            Ok(r) => r,
            Err(e) => {
                warnings.push(format!("blob {i}: {e}"));
                continue;
            }
        };
        // Symmetric parts: the measured axis sign (or the axis) is a convention.
        let ambiguous = !part.direction_defined || !region.direction_defined;
        let angle = if part.axis_defined { region.angle_rad } else { 0.0 };
        let t = measure::camera_from_object(camera_from_plane, region.centroid_m, angle, part.thickness_m);
        parts.push(FoundPart {
            blob: i,
            recognition: rec,
            camera_from_object: Some(t),
            plane_xy_m: region.centroid_m,
            plane_angle_rad: angle,
            orientation_ambiguous: ambiguous,
            centroid_px: b.centroid_px,
        });
    }
    Ok(Analysis {
        width_px: img.width,
        height_px: img.height,
        threshold: t,
        segmentation: "",
        blobs,
        parts,
        warnings,
    })
}

/// Decodes an encoded image (pixel limit, header checks) and analyses it.
/// `capture` is the joint state the image was taken at (needed by eye-in-hand cells).
pub fn analyze_encoded(
    cell: &Cell,
    image_bytes: &[u8],
    capture: Option<&[f64]>,
) -> Result<Analysis, AnalyzeError> {
    let camera_from_plane = cell.camera_from_plane(capture)?;
    let decoded = super::locate::decode(cell, image_bytes)?;
    let mut a = analyze(cell, &decoded.image, &camera_from_plane)?;
    a.warnings.splice(0..0, decoded.warnings);
    Ok(a)
}

/// The analysis drawn on the image as a PNG: every recognised or rejected part's contour, centroid,
/// principal axis (when defined) and label (`workcell analyze --overlay`).
pub fn overlay_png(img: &GreyImage, a: &Analysis) -> Result<Vec<u8>, VisionError> {
    overlay_png_at_most(img, a, usize::MAX)
}

/// As [`overlay_png`], at most `max_width_px` wide (report thumbnails).
pub fn overlay_png_at_most(
    img: &GreyImage,
    a: &Analysis,
    max_width_px: usize,
) -> Result<Vec<u8>, VisionError> {
    let marks: Vec<crate::vision::overlay::Mark> = a
        .parts
        .iter()
        .filter_map(|p| {
            let b = a.blobs.get(p.blob)?;
            Some(crate::vision::overlay::Mark {
                contour_px: &b.outer_contour_px,
                centroid_px: b.centroid_px,
                axis: (!b.orientation_ambiguous).then_some((b.orientation_rad, 0.5 * b.min_rect_length_px)),
                label: format!(
                    "{} {:.2}",
                    p.recognition.part.as_deref().unwrap_or("?"),
                    p.recognition.confidence
                ),
                ok: p.recognition.part.is_some(),
            })
        })
        .collect();
    crate::vision::overlay::draw_png_at_most(img, &marks, max_width_px)
}
