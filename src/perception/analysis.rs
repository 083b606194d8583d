//! Image → blobs → recognised parts with `camera_from_object` (the vision half of the pipeline).

use super::error::AnalyzeError;
use super::input::{check_edges, check_size, decode};
use super::measure;
use crate::config::Cell;
use crate::geometry::frames::{Camera, Object, Plane, Transform};
use crate::parts::Recognition;
use crate::vision::blobs;
use crate::vision::blobs::{find_blobs_ignoring_holes, Blob};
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
    /// Part of a blob of touching parts: a piece split from it (recognised), or the whole blob
    /// (refused, `touching_likely` the parts whose areas add up to it, sorted).
    pub touching: bool,
    pub touching_likely: Vec<String>,
}

/// The analysis of one image.
#[derive(Debug, Clone)]
pub struct Analysis {
    pub width_px: usize,
    pub height_px: usize,
    pub threshold: Option<u8>,
    /// The segmentation method used (`auto` says which it chose: `otsu` or `flatten`).
    pub segmentation: &'static str,
    /// Every blob found, then the pieces split from touching ones.
    pub blobs: Vec<Blob>,
    /// What became of each blob (parallel to `blobs`).
    pub verdicts: Vec<BlobVerdict>,
    /// The segmentation's mask (255 = foreground, tag squares filled), for overlays.
    pub mask: Option<GreyImage>,
    pub parts: Vec<FoundPart>,
    pub warnings: Vec<String>,
}

/// Most points of an [`Outline`]'s contour: a longer outer contour is evenly strided down to it
/// (a drawing, not a measurement: 256 points follow a 1280×720 part's edge to under a pixel).
pub const MAX_OUTLINE_POINTS: usize = 256;

/// Below this eccentricity the second-moment ellipse is nearly a circle: no principal axis drawn.
const ROUND_ECCENTRICITY: f64 = 0.3;

/// A blob as an overlay draws it: its outer contour, centroid, principal axis and verdict, with the
/// part recognised in it.
#[derive(Debug, Clone, PartialEq)]
pub struct Outline {
    /// At most [`MAX_OUTLINE_POINTS`] points of the outer contour (x, y px), in contour order.
    pub contour_px: Vec<[f64; 2]>,
    pub centroid_px: [f64; 2],
    /// Major-axis direction in the image (rad, from +x toward +y) and half the blob's length (px);
    /// None for a nearly round blob (eccentricity below 0.3).
    pub axis: Option<(f64, f64)>,
    /// The axis' sign is a convention, not measured (the part is symmetric end to end).
    pub direction_ambiguous: bool,
    pub verdict: Verdict,
    pub reason: Option<String>,
    /// The part recognised in the blob and its confidence.
    pub part: Option<(String, f64)>,
}

impl Analysis {
    /// Every blob's [`Outline`], in `blobs` order (moves the contours out of the analysis).
    pub fn take_outlines(&mut self) -> Vec<Outline> {
        let parts = &self.parts;
        self.blobs
            .iter_mut()
            .enumerate()
            .map(|(i, b)| {
                let contour = std::mem::take(&mut b.outer_contour_px);
                let step = contour.len().div_ceil(MAX_OUTLINE_POINTS).max(1);
                let v = self.verdicts.get(i);
                Outline {
                    contour_px: contour.into_iter().step_by(step).collect(),
                    centroid_px: b.centroid_px,
                    axis: (b.eccentricity >= ROUND_ECCENTRICITY)
                        .then_some((b.orientation_rad, 0.5 * b.min_rect_length_px)),
                    direction_ambiguous: b.orientation_ambiguous,
                    verdict: v.map_or(Verdict::Unrecognised, |v| v.verdict),
                    reason: v.and_then(|v| v.reason.clone()),
                    part: parts
                        .iter()
                        .find(|p| p.blob == i)
                        .and_then(|p| Some((p.recognition.part.clone()?, p.recognition.confidence))),
                }
            })
            .collect()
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
    let seg = threshold::segment(img, v.threshold, v.invert, v.background.as_deref())?;
    check_edges(cell, &seg.mask)?;
    // Sub-pixel edges at the level, on the image the level was found on (flattened or not).
    let level_img = seg.flattened.as_ref().unwrap_or(img);
    let refine = Refine::of(&seg);
    let mut a = analyze_mask(cell, camera_from_plane, level_img, seg.mask, refine, &[])?;
    a.segmentation = seg.method;
    Ok(a)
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

/// Whether the blob's bounding box lies inside the bounding box of a detected tag's printed outline
/// (the quad grown about its centre by the family's [`TagFamily::printed_scale`], plus
/// [`TAG_BLOB_SLACK_PX`]): the filled square of a tag on a light table, or its white paper on a
/// dark one — not a part (a part carrying a tag is larger than the tag's paper).
///
/// [`TagFamily::printed_scale`]: crate::vision::TagFamily::printed_scale
pub(super) fn within_tag(cell: &Cell, b: &Blob, tag_quads: &[[[f64; 2]; 4]]) -> bool {
    let printed_scale = cell.tags.detector.family.printed_scale();
    let [x, y, w, h] = b.bbox_px.map(f64::from);
    tag_quads.iter().any(|q| {
        let c = [
            q.iter().map(|p| p[0]).sum::<f64>() / 4.0,
            q.iter().map(|p| p[1]).sum::<f64>() / 4.0,
        ];
        let out = q.map(|p| {
            [
                c[0] + (p[0] - c[0]) * printed_scale,
                c[1] + (p[1] - c[1]) * printed_scale,
            ]
        });
        let lo = |k: usize| out.iter().map(|p| p[k]).fold(f64::INFINITY, f64::min) - TAG_BLOB_SLACK_PX;
        let hi = |k: usize| out.iter().map(|p| p[k]).fold(f64::NEG_INFINITY, f64::max) + TAG_BLOB_SLACK_PX;
        x >= lo(0) && y >= lo(1) && x + w <= hi(0) && y + h <= hi(1)
    })
}

/// How far (px) beyond a tag's printed outline a blob may reach and still be that tag: the 1.5 px
/// fill and a blurred edge.
pub const TAG_BLOB_SLACK_PX: f64 = 3.0;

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
    refine: Refine,
    tag_quads: &[[[f64; 2]; 4]],
) -> Result<Analysis, AnalyzeError> {
    fill_tags(&mut mask, tag_quads);
    let blobs = mask_blobs(cell, &mask)?;
    let mut outcomes = Vec::with_capacity(blobs.len());
    for (i, b) in blobs.iter().enumerate() {
        if i % 32 == 0 {
            crate::deadline::check("part analysis")?;
        }
        outcomes.push(if within_tag(cell, b, tag_quads) {
            None
        } else {
            Some(outcome(cell, camera_from_plane, img, refine, b)?)
        });
    }
    Ok(assemble(img, refine, blobs, outcomes, mask))
}

/// Fills each tag's quad (grown 1.5 px, which covers its blurred edge) into the mask as
/// foreground: a tag printed on a part then leaves no hole in it.
pub(super) fn fill_tags(mask: &mut GreyImage, tag_quads: &[[[f64; 2]; 4]]) {
    for q in tag_quads {
        fill_quad(mask, &grow(q, 1.5));
    }
}

/// The mask's blobs with the cell's connectivity, minimum area and hole policy.
pub(super) fn mask_blobs(cell: &Cell, mask: &GreyImage) -> Result<Vec<Blob>, AnalyzeError> {
    let v = &cell.vision;
    Ok(find_blobs_ignoring_holes(
        mask,
        v.eight_connected,
        v.min_area_px,
        v.min_hole_area_px,
    )?)
}

/// What one blob became: a pure function of the blob (its pixels, through its contours) and the
/// cell, plane, image and refinement — so an outcome found before the tags were known holds for a
/// blob that filling the tags' squares left as it was (`super::parallel`).
pub(super) enum Outcome {
    Part(FoundPart),
    Skipped(Verdict, String),
    /// Touching parts split into recognised pieces.
    Split(Vec<(Blob, FoundPart)>),
    /// Refused as touching parts: the whole blob, `touching_likely` set.
    Touching(FoundPart),
    /// No part near enough: the warning and the verdict's reason.
    Unrecognised(FoundPart, String, String),
}

/// Examines one blob (and, when the library rejects it, the touching-parts rule).
pub(super) fn outcome(
    cell: &Cell,
    camera_from_plane: &Transform<Camera, Plane>,
    img: &GreyImage,
    refine: Refine,
    b: &Blob,
) -> Result<Outcome, AnalyzeError> {
    Ok(match examine(cell, camera_from_plane, img, refine, b)? {
        Examined::Recognised(p) => Outcome::Part(p),
        Examined::Skipped(verdict, reason) => Outcome::Skipped(verdict, reason),
        Examined::Unrecognised(p, sig) => {
            let rec = &p.recognition;
            match touching(cell, camera_from_plane, img, refine, b, sig.area_m2)? {
                Some(Touching::Split(pieces)) => Outcome::Split(pieces),
                Some(Touching::Refused { likely }) => Outcome::Touching(FoundPart {
                    touching: true,
                    touching_likely: likely,
                    ..p
                }),
                None => {
                    let warning = format!(
                        "no part within the reject distance (nearest `{}` at {:.2})",
                        rec.nearest, rec.distance
                    );
                    let why = unrecognised_reason(cell, rec, &sig);
                    Outcome::Unrecognised(p, warning, why)
                }
            }
        }
    })
}

/// The same blob, whatever its label: the same contours (outer and holes) are the same pixels.
pub(super) fn same_blob(a: &Blob, b: &Blob) -> bool {
    a.area_px == b.area_px
        && a.bbox_px == b.bbox_px
        && a.touches_border == b.touches_border
        && a.outer_contour_px == b.outer_contour_px
        && a.hole_contours_px == b.hole_contours_px
}

/// The analysis from each blob's outcome (None: a tag's blob, verdict `tag`), in blob order; pieces
/// split from touching parts follow as blobs of their own.
pub(super) fn assemble(
    img: &GreyImage,
    refine: Refine,
    mut blobs: Vec<Blob>,
    outcomes: Vec<Option<Outcome>>,
    mask: GreyImage,
) -> Analysis {
    let mut parts = Vec::new();
    let mut warnings = Vec::new();
    let mut verdicts = Vec::with_capacity(blobs.len());
    for (i, o) in outcomes.into_iter().enumerate() {
        let Some(o) = o else {
            verdicts.push(BlobVerdict::new(
                Verdict::Tag,
                Some("a detected tag (its square or its white paper), not a part".into()),
            ));
            continue;
        };
        match o {
            Outcome::Part(p) => {
                parts.push(FoundPart { blob: i, ..p });
                verdicts.push(BlobVerdict::new(Verdict::Part, None));
            }
            Outcome::Skipped(verdict, reason) => {
                warnings.push(format!("blob {i}: {reason}"));
                verdicts.push(BlobVerdict::new(verdict, Some(reason)));
            }
            Outcome::Split(pieces) => {
                let first = blobs.len();
                let k = pieces.len();
                let reason = format!("{k} touching parts: split into blobs {first}–{}", first + k - 1);
                warnings.push(format!("blob {i}: {reason}"));
                verdicts.push(BlobVerdict::new(Verdict::Split, Some(reason)));
                for (piece, found) in pieces {
                    parts.push(FoundPart {
                        blob: blobs.len(),
                        touching: true,
                        ..found
                    });
                    blobs.push(piece);
                    verdicts.push(BlobVerdict::new(
                        Verdict::Part,
                        Some(format!("split from blob {i}")),
                    ));
                }
            }
            Outcome::Touching(p) => {
                let reason = format!(
                    "larger than any part: touching or overlapping parts (area as of {}) or a foreign object; not split into recognisable parts, not picked",
                    p.touching_likely.join(" + ")
                );
                warnings.push(format!("blob {i}: {reason}"));
                verdicts.push(BlobVerdict::new(Verdict::Touching, Some(reason)));
                parts.push(FoundPart { blob: i, ..p });
            }
            Outcome::Unrecognised(p, warning, why) => {
                warnings.push(format!("blob {i}: {warning}"));
                verdicts.push(BlobVerdict::new(Verdict::Unrecognised, Some(why)));
                parts.push(FoundPart { blob: i, ..p });
            }
        }
    }
    Analysis {
        width_px: img.width,
        height_px: img.height,
        threshold: match refine {
            Refine::Level(t) => Some(t),
            Refine::Local | Refine::Binary => None,
        },
        segmentation: "",
        blobs,
        verdicts,
        parts,
        warnings,
        mask: Some(mask),
    }
}

/// How blob boundaries are moved onto the image's edge before measuring; `Level` carries the
/// segmentation's global level (the analysis's `threshold`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Refine {
    /// To the local half level, checked against the global level the mask was made with.
    Level(u8),
    /// To the local half level alone (an edge-based mask).
    Local,
    /// Half a pixel outside the boundary pixels (adaptive masks).
    Binary,
}

impl Refine {
    pub(super) fn of(seg: &threshold::Segmented) -> Refine {
        match (seg.level, seg.method) {
            (Some(t), _) => Refine::Level(t),
            (None, "edges") => Refine::Local,
            _ => Refine::Binary,
        }
    }
}

/// What became of one blob.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Recognised as a library part.
    Part,
    /// Touching parts, split into pieces that were each recognised (the pieces follow as blobs of
    /// their own).
    Split,
    /// Larger than one part and not splittable into recognisable parts: touching or overlapping parts
    /// (or a foreign object). Refused: a pick of the part it most likely holds answers `TOUCHING_PARTS`.
    Touching,
    /// No library part within the reject distance (the reason names the feature that is furthest off).
    Unrecognised,
    /// Touches the image border: its shape is partial.
    Border,
    /// Its contour is degenerate or does not meet the work plane.
    NotMeasurable,
    /// A detected tag (the blob lies within its printed outline): its black square on a light
    /// table, or its white paper on a dark one; not a part, never measured.
    Tag,
}

impl Verdict {
    pub fn as_str(self) -> &'static str {
        match self {
            Verdict::Part => "part",
            Verdict::Split => "split",
            Verdict::Touching => "touching",
            Verdict::Unrecognised => "unrecognised",
            Verdict::Border => "border",
            Verdict::NotMeasurable => "not_measurable",
            Verdict::Tag => "tag",
        }
    }
}

/// A blob's verdict and, unless it is a whole recognised part, the reason.
#[derive(Debug, Clone, PartialEq)]
pub struct BlobVerdict {
    pub verdict: Verdict,
    pub reason: Option<String>,
}

impl BlobVerdict {
    fn new(verdict: Verdict, reason: Option<String>) -> Self {
        BlobVerdict { verdict, reason }
    }
}

enum Examined {
    Recognised(FoundPart),
    /// Rejected by the library; its signature on the plane.
    Unrecognised(FoundPart, crate::parts::Signature),
    Skipped(Verdict, String),
}

/// Measures and recognises one blob (`blob` index left 0 for the caller).
fn examine(
    cell: &Cell,
    camera_from_plane: &Transform<Camera, Plane>,
    img: &GreyImage,
    refine: Refine,
    b: &Blob,
) -> Result<Examined, AnalyzeError> {
    let cam = &cell.camera;
    if b.touches_border {
        return Ok(Examined::Skipped(
            Verdict::Border,
            "touches the image border; skipped".into(),
        ));
    }
    // Pass 1 on the plane itself for the class, pass 2 at the part's top-face height for the pose,
    // both from one set of boundary rays: on the sub-pixel edge when the mask came from one global
    // threshold (or from edges), refined and undistorted once.
    let edge = match refine {
        Refine::Level(level) => Some((img, Some(level))),
        Refine::Local => Some((img, None)),
        Refine::Binary => None,
    };
    let rays = match measure::boundary_rays(cam, camera_from_plane, b, edge) {
        Ok(r) => r,
        Err(e) => return Ok(Examined::Skipped(Verdict::NotMeasurable, e.to_string())),
    };
    let measure_at = |h: f64| rays.measure_at(h);
    let first = match measure_at(0.0) {
        Ok(r) => r,
        Err(e) => return Ok(Examined::Skipped(Verdict::NotMeasurable, e.to_string())),
    };
    let rec = cell.parts.recognise(&first.signature);
    let Some(name) = rec.part.clone() else {
        return Ok(Examined::Unrecognised(
            FoundPart {
                blob: 0,
                recognition: rec,
                camera_from_object: None,
                plane_xy_m: first.centroid_m,
                plane_angle_rad: first.angle_rad,
                orientation_ambiguous: !first.direction_defined,
                centroid_px: b.centroid_px,
                touching: false,
                touching_likely: Vec::new(),
            },
            first.signature,
        ));
    };
    let Some(part) = cell.parts.get(&name) else {
        // `recognise` names library parts only; kept as a verdict rather than a panic.
        return Ok(Examined::Skipped(
            Verdict::NotMeasurable,
            format!("`{name}` is not in the part library"),
        ));
    };
    let region = match measure_at(part.thickness_m) {
        Ok(r) => r,
        Err(e) => return Ok(Examined::Skipped(Verdict::NotMeasurable, e.to_string())),
    };
    // Symmetric parts: the measured axis sign (or the axis) is a convention.
    let ambiguous = !part.direction_defined || !region.direction_defined;
    let angle = if part.axis_defined { region.angle_rad } else { 0.0 };
    let pose = measure::camera_from_object(camera_from_plane, region.centroid_m, angle, part.thickness_m);
    Ok(Examined::Recognised(FoundPart {
        blob: 0,
        recognition: rec,
        camera_from_object: Some(pose),
        plane_xy_m: region.centroid_m,
        plane_angle_rad: angle,
        orientation_ambiguous: ambiguous,
        centroid_px: b.centroid_px,
        touching: false,
        touching_likely: Vec::new(),
    }))
}

/// Why the library rejected a blob: the feature furthest from the nearest part, in tolerances.
fn unrecognised_reason(cell: &Cell, rec: &Recognition, sig: &crate::parts::Signature) -> String {
    let Some(part) = cell.parts.get(&rec.nearest) else {
        return format!("nearest `{}` at distance {:.2}", rec.nearest, rec.distance);
    };
    let (feature, sd) = crate::parts::worst_feature(sig, &part.signature, &part.tolerances);
    format!(
        "nearest `{}` at distance {:.2} (reject above {:.2}); furthest off: {feature} ({sd:+.1} tolerances)",
        rec.nearest, rec.distance, cell.parts.reject_distance
    )
}
/// Decodes an encoded image (pixel limit, header checks) and analyses it.
/// `capture` is the joint state the image was taken at (needed by eye-in-hand cells).
pub fn analyze_encoded(
    cell: &Cell,
    image_bytes: &[u8],
    capture: Option<&[f64]>,
) -> Result<Analysis, AnalyzeError> {
    let camera_from_plane = cell.camera_from_plane(capture)?;
    let decoded = decode(cell, image_bytes)?;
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
            let verdict = a.verdicts.get(p.blob).map_or("?", |v| v.verdict.as_str());
            Some(crate::vision::overlay::Mark {
                contour_px: &b.outer_contour_px,
                centroid_px: b.centroid_px,
                axis: (!b.orientation_ambiguous).then_some((b.orientation_rad, 0.5 * b.min_rect_length_px)),
                label: match &p.recognition.part {
                    Some(name) if p.touching => format!("{name} {:.2} (split)", p.recognition.confidence),
                    Some(name) => format!("{name} {:.2}", p.recognition.confidence),
                    None => format!("{verdict} (nearest {})", p.recognition.nearest),
                },
                ok: p.recognition.part.is_some(),
            })
        })
        .collect();
    let level = a.threshold.map(|t| format!(" level {t}")).unwrap_or_default();
    let recognised = a.parts.iter().filter(|p| p.recognition.part.is_some()).count();
    let header = format!(
        "{}{level}: {} blobs, {recognised} parts",
        a.segmentation,
        a.blobs.len()
    );
    crate::vision::overlay::draw_png_with(img, &marks, a.mask.as_ref(), Some(&header), max_width_px)
}

/// A rejected blob that is larger than one part.
enum Touching {
    /// Split into recognised pieces (each piece's blob and part).
    Split(Vec<(Blob, FoundPart)>),
    /// Not splittable into recognisable parts; `likely` are the parts it most likely holds.
    Refused { likely: Vec<String> },
}

/// The `count` library parts (repeats allowed) whose areas add up nearest to `area_m2`: the relative
/// misfit |area / sum − 1| and the parts' indices (ties: library order).
fn nearest_sum(cell: &Cell, area_m2: f64, count: usize) -> Option<(f64, Vec<usize>)> {
    let lib = &cell.parts.parts;
    if lib.is_empty() || count == 0 {
        return None;
    }
    let mut idx = vec![0usize; count];
    let mut best: Option<(f64, Vec<usize>)> = None;
    // Non-decreasing index tuples: every multiset of `count` parts once.
    loop {
        let sum: f64 = idx.iter().map(|&i| lib[i].signature.area_m2).sum();
        let misfit = (area_m2 / sum - 1.0).abs();
        if best.as_ref().is_none_or(|(m, _)| misfit < *m) {
            best = Some((misfit, idx.clone()));
        }
        let Some(pos) = (0..count).rev().find(|&p| idx[p] + 1 < lib.len()) else {
            break;
        };
        let v = idx[pos] + 1;
        idx[pos..].iter_mut().for_each(|x| *x = v);
    }
    best
}

/// The 2–[`MAX_PARTS_IN_BLOB`] library parts (repeats allowed) whose areas add up to `area_m2`: the
/// fewest parts whose sum is within 10 % of it, else the nearest sum of any count; ties: library
/// order. Names sorted.
fn likely_parts(cell: &Cell, area_m2: f64) -> Vec<String> {
    let lib = &cell.parts.parts;
    let mut best: Option<(f64, Vec<usize>)> = None;
    for count in 2..=MAX_PARTS_IN_BLOB {
        let Some(here) = nearest_sum(cell, area_m2, count) else {
            continue;
        };
        if here.0 <= 0.1 {
            best = Some(here);
            break;
        }
        if best.as_ref().is_none_or(|(m, _)| here.0 < *m) {
            best = Some(here);
        }
    }
    let mut names: Vec<String> = best
        .map(|(_, idx)| idx.iter().map(|&i| lib[i].name.clone()).collect())
        .unwrap_or_default();
    names.sort();
    names
}

/// A rejected blob at least this multiple of the smallest library part's area is tried for a split.
pub const SPLIT_AREA_RATIO: f64 = 1.5;
/// …and split into k pieces only when its area is within this (relative) of the sum of some k
/// library parts' areas.
pub const SPLIT_AREA_SLACK: f64 = 0.15;
/// A rejected blob that cannot be split and is at least this multiple of the largest library part's
/// area is refused as touching parts (smaller ones stay `unrecognised`).
pub const TOUCHING_AREA_RATIO: f64 = 1.15;
/// At most this many parts are looked for in one blob; a blob above this many times the largest
/// part's area (with [`AREA_SLACK`] three times over) is a foreign object: `unrecognised`.
pub const MAX_PARTS_IN_BLOB: usize = 4;
const AREA_SLACK: f64 = 0.05;

/// The touching-parts rule for a rejected blob of plane area `area_m2`: when it is at least
/// [`SPLIT_AREA_RATIO`] times the smallest part's area, it is split into k = 2, 3, … pieces (up to its
/// area over the smallest part's, at most [`MAX_PARTS_IN_BLOB`], each k only when the area is within
/// [`SPLIT_AREA_SLACK`] of some k parts' areas; [`blobs::Splitter`]) and the first k whose pieces are
/// all recognised wins; else, when it is at least [`TOUCHING_AREA_RATIO`] times the largest part's area,
/// it is refused as touching. None otherwise: an unknown shape the size of one part, or one larger
/// than [`MAX_PARTS_IN_BLOB`] parts (a foreign object; never split, so its cost stays bounded).
fn touching(
    cell: &Cell,
    camera_from_plane: &Transform<Camera, Plane>,
    img: &GreyImage,
    refine: Refine,
    b: &Blob,
    area_m2: f64,
) -> Result<Option<Touching>, AnalyzeError> {
    let lib = &cell.parts.parts;
    let areas = lib.iter().map(|p| p.signature.area_m2);
    let smallest = areas.clone().fold(f64::INFINITY, f64::min);
    let largest = areas.fold(0.0, f64::max);
    if !(area_m2.is_finite() && smallest.is_finite() && area_m2 >= SPLIT_AREA_RATIO * smallest) {
        return Ok(None);
    }
    if area_m2 > MAX_PARTS_IN_BLOB as f64 * (1.0 + 3.0 * AREA_SLACK) * largest {
        // More than four parts' worth: a foreign object (or a heap), neither split nor "touching".
        return Ok(None);
    }
    let k_max = ((area_m2 / smallest + 0.25).floor() as usize).clamp(2, MAX_PARTS_IN_BLOB);
    // Only a blob whose area is that of some k parts (within 15 %: blur, noise, a little overlap)
    // is worth splitting into k; this keeps unknown shapes from costing a watershed each.
    let ks: Vec<usize> = (2..=k_max)
        .filter(|&k| nearest_sum(cell, area_m2, k).is_some_and(|(misfit, _)| misfit <= SPLIT_AREA_SLACK))
        .collect();
    let splitter = if ks.is_empty() {
        None
    } else {
        blobs::Splitter::new(b, cell.vision.eight_connected)?
    };
    if let Some(splitter) = &splitter {
        'k: for &k in &ks {
            crate::deadline::check("splitting touching parts")?;
            let Some(pieces) = splitter.pieces(k)? else {
                continue;
            };
            let mut found = Vec::with_capacity(k);
            for piece in pieces {
                match examine(cell, camera_from_plane, img, refine, &piece)? {
                    Examined::Recognised(p) => found.push((piece, p)),
                    _ => continue 'k,
                }
            }
            return Ok(Some(Touching::Split(found)));
        }
    }
    if area_m2 < TOUCHING_AREA_RATIO * largest {
        return Ok(None);
    }
    Ok(Some(Touching::Refused {
        likely: likely_parts(cell, area_m2),
    }))
}
