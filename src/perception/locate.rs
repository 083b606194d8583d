//! Tags, tag bundles and parts located in one image: the detector, tag poses and the part analysis.

use super::analysis::{analyze_mask, FoundPart, FOREGROUND_MARGIN_PX};
use super::error::AnalyzeError;
use super::input::{check_edges, check_size, decode};
use crate::config::Cell;
use crate::geometry::frames::{Camera, Plane, Transform};
use crate::vision::{threshold, GreyImage};

/// One detected tag and its pose.
#[derive(Debug, Clone)]
pub struct LocatedTag {
    pub id: usize,
    pub family: crate::vision::TagFamily,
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
#[derive(Debug, Clone, Copy, Default, PartialEq)]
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
#[derive(Debug, Clone)]
pub struct Located {
    pub tags: Vec<LocatedTag>,
    pub bundles: Vec<crate::vision::tags::BundlePose>,
    pub parts: Vec<FoundPart>,
    /// Every blob of the part analysis as an overlay draws it (empty without part analysis).
    pub outlines: Vec<super::Outline>,
    pub warnings: Vec<String>,
    pub timings_ms: StageTimings,
    /// The work plane the parts were measured on; None for a cell without one (tags only).
    pub camera_from_plane: Option<Transform<Camera, Plane>>,
}

/// Detects tags (with `detector`, built once by the caller), estimates their poses, and analyses parts.
/// `camera_from_plane` is the work plane as seen in this image ([`Cell::camera_from_plane`]).
pub fn locate(
    cell: &Cell,
    detector: &mut crate::vision::TagDetector,
    img: &GreyImage,
    camera_from_plane: &Transform<Camera, Plane>,
) -> Result<Located, AnalyzeError> {
    if cell.parts.parts.is_empty() {
        return locate_tags(cell, detector, img, Some(camera_from_plane));
    }
    check_size(cell, img)?;
    let t0 = std::time::Instant::now();
    let mut timings = StageTimings::default();
    let v = &cell.vision;
    // With a second thread to spare (an idle pool lends it; [`TagDetector::threads`]) and a search
    // that does not wait for the mask, tags and parts run side by side (`super::parallel`), with
    // one thread's answer.
    let (dets, mut analysis) =
        if detector.threads() >= 2 && cell.tags.search != crate::config::TagSearch::Foreground {
            let found = super::parallel::tags_and_parts(cell, detector, img, camera_from_plane)?;
            timings.tags = found.tags_ms;
            timings.parts = found.parts_ms;
            (found.dets, found.analysis)
        } else {
            let seg = threshold::segment(img, v.threshold, v.invert, v.background.as_deref())?;
            check_edges(cell, &seg.mask)?;
            crate::deadline::check("thresholding")?;
            let t_threshold = ms_since(t0);
            let t = std::time::Instant::now();
            let dets = if cell.tags.search == crate::config::TagSearch::Foreground {
                match crate::vision::blobs::foreground_box(&seg.mask) {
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
            crate::deadline::check("tag detection")?;
            let t = std::time::Instant::now();
            let quads: Vec<[[f64; 2]; 4]> = dets.iter().map(|d| d.corners_px).collect();
            let refine = super::analysis::Refine::of(&seg);
            let level_img = seg.flattened.as_ref().unwrap_or(img);
            let mut analysis = analyze_mask(cell, camera_from_plane, level_img, seg.mask, refine, &quads)?;
            analysis.segmentation = seg.method;
            timings.parts = ms_since(t) + t_threshold;
            (dets, analysis)
        };
    let outlines = analysis.take_outlines();
    finish(
        cell,
        &dets,
        (analysis.parts, outlines),
        analysis.warnings,
        timings,
        t0,
        Some(camera_from_plane),
    )
}

/// Tags only, no part analysis (no threshold, no blobs): for a cell without parts, whether or not
/// it has a work plane. The whole image is searched (`tags.search = "foreground"` needs the
/// threshold's mask, so it searches the whole image here too).
pub fn locate_tags(
    cell: &Cell,
    detector: &mut crate::vision::TagDetector,
    img: &GreyImage,
    camera_from_plane: Option<&Transform<Camera, Plane>>,
) -> Result<Located, AnalyzeError> {
    check_size(cell, img)?;
    let t0 = std::time::Instant::now();
    let dets = detector.detect(img)?;
    let timings = StageTimings {
        tags: ms_since(t0),
        ..StageTimings::default()
    };
    crate::deadline::check("tag detection")?;
    finish(
        cell,
        &dets,
        (Vec::new(), Vec::new()),
        Vec::new(),
        timings,
        t0,
        camera_from_plane,
    )
}

/// Tag poses and bundles from detections, with the parts (and the blobs' outlines) found beside them.
fn finish(
    cell: &Cell,
    dets: &[crate::vision::TagDetection],
    (parts, outlines): (Vec<super::FoundPart>, Vec<super::Outline>),
    mut warnings: Vec<String>,
    mut timings: StageTimings,
    t0: std::time::Instant,
    camera_from_plane: Option<&Transform<Camera, Plane>>,
) -> Result<Located, AnalyzeError> {
    let t = std::time::Instant::now();
    let plane_normal = camera_from_plane
        .filter(|_| cell.tags.on_plane)
        .map(|c| c.rotation().column(2).into_owned());
    let cfg = crate::vision::tags::PoseConfig {
        corner_sigma_px: cell.tags.corner_sigma_px,
        plane_normal_camera: plane_normal,
    };
    warn_repeated_ids(dets, &mut warnings);
    let mut tags = Vec::with_capacity(dets.len());
    for d in dets {
        let pose = tag_pose(cell, d, &cfg, &mut warnings);
        tags.push(LocatedTag {
            id: d.id,
            family: d.family,
            hamming: d.hamming,
            decision_margin: d.decision_margin,
            corners_px: d.corners_px,
            center_px: d.center_px,
            pose,
        });
    }
    let mut bundles = Vec::new();
    for b in &cell.tags.bundles {
        if let Some(bp) = crate::vision::tags::estimate_bundle(&cell.camera, dets, b, &cfg)? {
            bundles.push(bp);
        }
    }
    timings.tag_poses = ms_since(t);
    timings.total = ms_since(t0);
    Ok(Located {
        tags,
        bundles,
        parts,
        outlines,
        warnings,
        timings_ms: timings,
        camera_from_plane: camera_from_plane.copied(),
    })
}

/// A warning for each tag id seen more than once: a tag id is meant to be unique in a cell, and
/// copies make any tag target ambiguous.
fn warn_repeated_ids(dets: &[crate::vision::TagDetection], warnings: &mut Vec<String>) {
    let mut seen = std::collections::BTreeMap::<usize, usize>::new();
    for d in dets {
        *seen.entry(d.id).or_default() += 1;
    }
    for (id, n) in seen.iter().filter(|(_, n)| **n > 1) {
        warnings.push(format!(
            "tag {id} seen {n} times in this image: tag ids are meant to be unique (copies, or a reflection?)"
        ));
    }
}

/// One detection's pose, with a warning when it has no configured size, is ambiguous or fails.
fn tag_pose(
    cell: &Cell,
    d: &crate::vision::TagDetection,
    cfg: &crate::vision::tags::PoseConfig,
    warnings: &mut Vec<String>,
) -> Option<crate::vision::tags::TagPose> {
    match cell.tags.size_of(d.id) {
        None => {
            warnings.push(format!(
                "tag {}: no size configured (tags.sizes or tags.default_size_m); no pose",
                d.id
            ));
            None
        }
        Some(s) => match crate::vision::tags::estimate(&cell.camera, d, s, cfg) {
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
    }
}

/// Decodes an encoded image (pixel limit, header checks) and locates tags and parts in it; the decode
/// time is part of the timings.
/// `capture` is the joint state the image was taken at (needed by eye-in-hand cells).
pub fn locate_encoded(
    cell: &Cell,
    detector: &mut crate::vision::TagDetector,
    image_bytes: &[u8],
    capture: Option<&[f64]>,
) -> Result<Located, AnalyzeError> {
    // A cell without a plane can only have been loaded without parts: it locates tags.
    let camera_from_plane = match cell.camera_from_plane(capture) {
        Err(crate::config::PlaneError::NoPlane) => None,
        other => Some(other?),
    };
    let t = std::time::Instant::now();
    let decoded = decode(cell, image_bytes)?;
    let decode_ms = ms_since(t);
    let mut out = match &camera_from_plane {
        Some(p) => locate(cell, detector, &decoded.image, p)?,
        None => locate_tags(cell, detector, &decoded.image, None)?,
    };
    out.warnings.splice(0..0, decoded.warnings);
    out.timings_ms.decode = decode_ms;
    out.timings_ms.total += decode_ms;
    Ok(out)
}
