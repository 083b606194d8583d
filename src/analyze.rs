//! Image → blobs → recognised parts with `camera_from_object` (the vision half of the pipeline).

use crate::cell::Cell;
use crate::frames::PoseJson;
use crate::localize::{self, LocalizeError};
use crate::recognition::Recognition;
use crate::vision::blobs::{find_blobs, Blob};
use crate::vision::{threshold, GreyImage, VisionError};
use serde::Serialize;

/// A recognised part.
#[derive(Debug, Clone, Serialize)]
pub struct FoundPart {
    /// Index into `blobs`.
    pub blob: usize,
    pub recognition: Recognition,
    /// Present when the blob was recognised.
    pub camera_from_object: Option<PoseJson>,
    /// Centroid and major-axis angle on the plane (m, rad, plane frame) at the part's top face.
    pub plane_xy_m: [f64; 2],
    pub plane_angle_rad: f64,
    /// The x direction of the object frame is a convention, not measured (symmetric part).
    pub orientation_ambiguous: bool,
    pub centroid_px: [f64; 2],
}

/// The analysis of one image.
#[derive(Debug, Clone, Serialize)]
pub struct Analysis {
    pub width_px: usize,
    pub height_px: usize,
    pub threshold: Option<u8>,
    pub blobs: Vec<Blob>,
    pub parts: Vec<FoundPart>,
    pub warnings: Vec<String>,
}

/// Errors of analysis.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AnalyzeError {
    #[error(transparent)]
    Vision(#[from] VisionError),
    #[error("image is {got_w}×{got_h} but the camera is calibrated for {want_w}×{want_h}")]
    SizeMismatch {
        got_w: usize,
        got_h: usize,
        want_w: u32,
        want_h: u32,
    },
}

impl AnalyzeError {
    pub fn code(&self) -> &'static str {
        match self {
            AnalyzeError::Vision(e) => e.code(),
            AnalyzeError::SizeMismatch { .. } => "IMAGE_SIZE_MISMATCH",
        }
    }
}

/// Analyses a decoded image with the cell's camera, plane, parts and vision settings.
pub fn analyze(cell: &Cell, img: &GreyImage) -> Result<Analysis, AnalyzeError> {
    check_size(cell, img)?;
    let v = &cell.vision;
    let (mask, t) = threshold::apply(img, v.threshold, v.invert)?;
    analyze_mask(cell, img, mask, t, &[])
}

fn check_size(cell: &Cell, img: &GreyImage) -> Result<(), AnalyzeError> {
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
fn analyze_mask(
    cell: &Cell,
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
        if b.touches_border {
            warnings.push(format!("blob {i} touches the image border; skipped"));
            continue;
        }
        // Pass 1 on the plane itself for the class, pass 2 at the part's top-face height for the pose.
        let first = match localize::measure(cam, &cell.camera_from_plane, b, 0.0) {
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
        let part = cell.parts.get(&name).expect("recognised part is in the library");
        let region = match localize::measure(cam, &cell.camera_from_plane, b, part.thickness_m) {
            Ok(r) => r,
            Err(e) => {
                warnings.push(format!("blob {i}: {e}"));
                continue;
            }
        };
        // Symmetric parts: the measured axis sign (or the axis) is a convention.
        let ambiguous = !part.direction_defined || !region.direction_defined;
        let angle = if part.axis_defined { region.angle_rad } else { 0.0 };
        let t = localize::camera_from_object(
            &cell.camera_from_plane,
            region.centroid_m,
            angle,
            part.thickness_m,
        );
        parts.push(FoundPart {
            blob: i,
            recognition: rec,
            camera_from_object: Some(PoseJson::new(&t)),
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
        blobs,
        parts,
        warnings,
    })
}

/// One detected tag and its pose.
#[derive(Debug, Clone, Serialize)]
pub struct LocatedTag {
    pub id: usize,
    pub family: String,
    pub hamming: usize,
    pub decision_margin: f32,
    /// OpenCV pixel convention (add 0.5 for the AprilTag library's).
    pub corners_px: [[f64; 2]; 4],
    pub center_px: [f64; 2],
    /// None when the tag has no configured size.
    pub pose: Option<crate::vision::tags::TagPose>,
}

/// Wall time of each stage of one request (ms). `decode` is filled by the caller that decoded the
/// image (0 when it was given decoded); `total` covers every stage including `decode`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct StageTimings {
    pub decode: f64,
    /// AprilTag detection.
    pub tags: f64,
    /// Threshold, components, moments, recognition and part poses.
    pub parts: f64,
    /// Tag and bundle pose estimation.
    pub tag_poses: f64,
    /// Target choice, frames, IK and the gripper command.
    pub plan: f64,
    pub total: f64,
}

impl StageTimings {
    /// (stage name, ms) for metrics.
    pub fn stages(&self) -> [(&'static str, f64); 5] {
        [
            ("decode", self.decode),
            ("tags", self.tags),
            ("parts", self.parts),
            ("tag_poses", self.tag_poses),
            ("plan", self.plan),
        ]
    }
}

fn ms_since(t: std::time::Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// Tags, bundles and parts in one image.
#[derive(Debug, Clone, Serialize)]
pub struct Located {
    pub tags: Vec<LocatedTag>,
    pub bundles: Vec<crate::vision::tags::BundlePose>,
    pub parts: Vec<FoundPart>,
    pub warnings: Vec<String>,
    pub timings_ms: StageTimings,
}

/// Detects tags (with `detector`, built once by the caller), estimates their poses, and analyses parts.
pub fn locate(
    cell: &Cell,
    detector: &mut crate::vision::TagDetector,
    img: &GreyImage,
) -> Result<Located, AnalyzeError> {
    check_size(cell, img)?;
    let t0 = std::time::Instant::now();
    let mut timings = StageTimings::default();
    let v = &cell.vision;
    let (mask, thr) = threshold::apply(img, v.threshold, v.invert)?;
    let t_threshold = ms_since(t0);
    let t = std::time::Instant::now();
    let dets = if cell.tags.search_foreground {
        match crate::vision::blobs::foreground_box(&mask) {
            // Nothing bright enough to carry a tag.
            None => Vec::new(),
            Some((x, y, w, h)) => {
                let m = FOREGROUND_MARGIN_PX;
                let (x0, y0) = (x.saturating_sub(m), y.saturating_sub(m));
                let (x1, y1) = ((x + w + m).min(img.width), (y + h + m).min(img.height));
                detector.detect_in(img, (x0, y0, x1 - x0, y1 - y0))?
            }
        }
    } else {
        detector.detect(img)?
    };
    timings.tags = ms_since(t);
    let t = std::time::Instant::now();
    let quads: Vec<[[f64; 2]; 4]> = dets.iter().map(|d| d.corners_px).collect();
    let analysis = analyze_mask(cell, img, mask, thr, &quads)?;
    timings.parts = ms_since(t) + t_threshold;
    let t = std::time::Instant::now();
    let mut warnings = analysis.warnings;
    let plane_normal = cell
        .tags
        .on_plane
        .then(|| cell.camera_from_plane.rotation().column(2).into_owned());
    let cfg = crate::vision::tags::PoseConfig {
        corner_sigma_px: cell.tags.corner_sigma_px,
        plane_normal_camera: plane_normal,
    };
    let mut tags = Vec::with_capacity(dets.len());
    for d in &dets {
        let pose = match cell.tags.size_of(d.id) {
            None => {
                warnings.push(format!(
                    "tag {}: no size configured (tags.sizes or tags.default_size_m); no pose",
                    d.id
                ));
                None
            }
            Some(s) => match crate::vision::tags::estimate(&cell.camera, d, s, &cfg) {
                Ok(p) => {
                    if p.ambiguous {
                        warnings.push(format!(
                            "tag {}: pose ambiguous (error ratio {:.2}, candidates {:.1}° apart)",
                            d.id, p.ambiguity_ratio, p.candidate_separation_deg
                        ));
                    }
                    Some(p)
                }
                Err(e) => {
                    warnings.push(format!("tag {}: {e}", d.id));
                    None
                }
            },
        };
        tags.push(LocatedTag {
            id: d.id,
            family: d.family.clone(),
            hamming: d.hamming,
            decision_margin: d.decision_margin,
            corners_px: d.corners_px,
            center_px: d.center_px,
            pose,
        });
    }
    let mut bundles = Vec::new();
    for b in &cell.tags.bundles {
        if let Some(bp) = crate::vision::tags::estimate_bundle(&cell.camera, &dets, b, &cfg)? {
            bundles.push(bp);
        }
    }
    timings.tag_poses = ms_since(t);
    timings.total = ms_since(t0);
    Ok(Located {
        tags,
        bundles,
        parts: analysis.parts,
        warnings,
        timings_ms: timings,
    })
}
