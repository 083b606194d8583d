//! Wire types of `/v1/analyze` and `/v1/locate` (and `workcell analyze` / `locate`).

use super::pose::Pose;
use crate::geometry::frames::Transform;
use serde::Serialize;

/// Raw moments M_ab (a + b ≤ 3) and central moments μ_ab of a blob (px).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Moments {
    pub m00: f64,
    pub m10: f64,
    pub m01: f64,
    pub m20: f64,
    pub m11: f64,
    pub m02: f64,
    pub m30: f64,
    pub m21: f64,
    pub m12: f64,
    pub m03: f64,
    pub mu20: f64,
    pub mu11: f64,
    pub mu02: f64,
    pub mu30: f64,
    pub mu21: f64,
    pub mu12: f64,
    pub mu03: f64,
}

impl From<&crate::geometry::moments::Moments> for Moments {
    fn from(m: &crate::geometry::moments::Moments) -> Self {
        Moments {
            m00: m.m00,
            m10: m.m10,
            m01: m.m01,
            m20: m.m20,
            m11: m.m11,
            m02: m.m02,
            m30: m.m30,
            m21: m.m21,
            m12: m.m12,
            m03: m.m03,
            mu20: m.mu20,
            mu11: m.mu11,
            mu02: m.mu02,
            mu30: m.mu30,
            mu21: m.mu21,
            mu12: m.mu12,
            mu03: m.mu03,
        }
    }
}

/// Features of one blob (contours are not sent).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Blob {
    pub label: u32,
    pub area_px: f64,
    pub centroid_px: [f64; 2],
    /// [x, y, width, height] px.
    pub bbox_px: [u32; 4],
    pub moments: Moments,
    pub hu: [f64; 7],
    pub orientation_rad: f64,
    pub orientation_ambiguous: bool,
    pub eccentricity: f64,
    pub perimeter_px: f64,
    pub min_rect_width_px: f64,
    pub min_rect_length_px: f64,
    pub min_rect_angle_rad: f64,
    pub min_aspect_ratio: f64,
    pub thinness_p2_a: f64,
    pub thinness_d_a: f64,
    pub holes: u32,
    pub touches_border: bool,
    /// `part`, `split` (touching parts split into the blobs that follow), `touching` (refused),
    /// `unrecognised`, `border` or `not_measurable` (`unexamined` outside an analysis).
    pub verdict: &'static str,
    /// Why, unless the blob is a whole recognised part.
    pub reason: Option<String>,
}

impl From<&crate::vision::blobs::Blob> for Blob {
    /// A blob on its own, before any analysis (`verdict` "unexamined").
    fn from(b: &crate::vision::blobs::Blob) -> Self {
        Blob::new(b, None)
    }
}

impl Blob {
    pub fn new(b: &crate::vision::blobs::Blob, v: Option<&crate::perception::BlobVerdict>) -> Self {
        Blob {
            verdict: v.map_or("unexamined", |v| v.verdict.as_str()),
            reason: v.and_then(|v| v.reason.clone()),
            label: b.label,
            area_px: b.area_px,
            centroid_px: b.centroid_px,
            bbox_px: b.bbox_px,
            moments: Moments::from(&b.moments),
            hu: b.hu,
            orientation_rad: b.orientation_rad,
            orientation_ambiguous: b.orientation_ambiguous,
            eccentricity: b.eccentricity,
            perimeter_px: b.perimeter_px,
            min_rect_width_px: b.min_rect_width_px,
            min_rect_length_px: b.min_rect_length_px,
            min_rect_angle_rad: b.min_rect_angle_rad,
            min_aspect_ratio: b.min_aspect_ratio,
            thinness_p2_a: b.thinness_p2_a,
            thinness_d_a: b.thinness_d_a,
            holes: b.holes,
            touches_border: b.touches_border,
        }
    }
}

/// The outcome of matching one blob against the part library.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Recognition {
    pub part: Option<String>,
    pub nearest: String,
    pub distance: f64,
    pub confidence: f64,
    /// [name, distance] of the second-nearest part.
    pub runner_up: Option<(String, f64)>,
}

impl From<&crate::parts::Recognition> for Recognition {
    fn from(r: &crate::parts::Recognition) -> Self {
        Recognition {
            part: r.part.clone(),
            nearest: r.nearest.clone(),
            distance: r.distance,
            confidence: r.confidence,
            runner_up: r.runner_up.clone(),
        }
    }
}

/// A blob matched to the part library.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FoundPart {
    pub blob: usize,
    pub recognition: Recognition,
    pub camera_from_object: Option<Pose>,
    pub plane_xy_m: [f64; 2],
    pub plane_angle_rad: f64,
    pub orientation_ambiguous: bool,
    pub centroid_px: [f64; 2],
    /// One of touching parts (split from their blob), or a refused blob of touching parts.
    pub touching: bool,
}

impl From<&crate::perception::FoundPart> for FoundPart {
    fn from(p: &crate::perception::FoundPart) -> Self {
        FoundPart {
            blob: p.blob,
            recognition: Recognition::from(&p.recognition),
            camera_from_object: p.camera_from_object.as_ref().map(Pose::of),
            plane_xy_m: p.plane_xy_m,
            plane_angle_rad: p.plane_angle_rad,
            orientation_ambiguous: p.orientation_ambiguous,
            centroid_px: p.centroid_px,
            touching: p.touching,
        }
    }
}

/// The answer of `/v1/analyze`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AnalyzeAnswer {
    pub width_px: usize,
    pub height_px: usize,
    pub threshold: Option<u8>,
    /// The segmentation that made the mask (`vision.threshold = "auto"` says which it chose:
    /// `otsu` or `flatten`); `threshold` is its level (for `flatten`, on the flattened image).
    pub segmentation: &'static str,
    pub blobs: Vec<Blob>,
    pub parts: Vec<FoundPart>,
    pub warnings: Vec<String>,
}

impl From<&crate::perception::Analysis> for AnalyzeAnswer {
    fn from(a: &crate::perception::Analysis) -> Self {
        AnalyzeAnswer {
            width_px: a.width_px,
            height_px: a.height_px,
            threshold: a.threshold,
            segmentation: a.segmentation,
            blobs: a
                .blobs
                .iter()
                .enumerate()
                .map(|(i, b)| Blob::new(b, a.verdicts.get(i)))
                .collect(),
            parts: a.parts.iter().map(FoundPart::from).collect(),
            warnings: a.warnings.clone(),
        }
    }
}

/// One IPPE pose candidate of a tag.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TagCandidate {
    /// 4×4 row-major, metres.
    pub camera_from_tag: [[f64; 4]; 4],
    pub reprojection_px: f64,
}

/// A tag's pose with its alternatives and uncertainty.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TagPose {
    pub id: usize,
    pub tag_size_m: f64,
    pub camera_from_tag: [[f64; 4]; 4],
    pub reprojection_px: f64,
    pub ambiguity_ratio: f64,
    pub candidate_separation_deg: f64,
    pub ambiguous: bool,
    /// `lower_error`, `plane_prior` or `only_candidate`.
    pub chosen_by: &'static str,
    pub candidates: Vec<TagCandidate>,
    pub corner_sigma_px: f64,
    /// 6×6 covariance of [δθ (rad), δt (m)] in camera axes, row-major.
    pub covariance: Vec<Vec<f64>>,
    pub position_sigma_m: f64,
    pub rotation_sigma_rad: f64,
}

impl From<&crate::vision::tags::TagPose> for TagPose {
    fn from(p: &crate::vision::tags::TagPose) -> Self {
        use crate::vision::tags::ChosenBy;
        TagPose {
            id: p.id,
            tag_size_m: p.tag_size_m,
            camera_from_tag: p.camera_from_tag.to_rows(),
            reprojection_px: p.reprojection_px,
            ambiguity_ratio: p.ambiguity_ratio,
            candidate_separation_deg: p.candidate_separation_deg,
            ambiguous: p.ambiguous,
            chosen_by: match p.chosen_by {
                ChosenBy::LowerError => "lower_error",
                ChosenBy::PlanePrior => "plane_prior",
                ChosenBy::OnlyCandidate => "only_candidate",
            },
            candidates: p
                .candidates
                .iter()
                .map(|c| TagCandidate {
                    camera_from_tag: c.camera_from_tag.to_rows(),
                    reprojection_px: c.reprojection_px,
                })
                .collect(),
            corner_sigma_px: p.corner_sigma_px,
            covariance: p.covariance.clone(),
            position_sigma_m: p.position_sigma_m,
            rotation_sigma_rad: p.rotation_sigma_rad,
        }
    }
}

/// One detected tag and its pose.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LocatedTag {
    pub id: usize,
    pub family: &'static str,
    pub hamming: usize,
    pub decision_margin: f32,
    /// OpenCV pixel convention (add 0.5 for the AprilTag library's).
    pub corners_px: [[f64; 2]; 4],
    pub center_px: [f64; 2],
    /// None when the tag has no configured size.
    pub pose: Option<TagPose>,
}

/// The joint pose of a tag bundle.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BundlePose {
    pub name: String,
    pub tag_ids: Vec<usize>,
    pub camera_from_bundle: [[f64; 4]; 4],
    pub reprojection_px: f64,
    pub covariance: Vec<Vec<f64>>,
    pub position_sigma_m: f64,
    pub rotation_sigma_rad: f64,
}

/// Wall time of each stage (ms); the only fields of an answer that vary between equal requests.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StageTimings {
    pub decode: f64,
    pub tags: f64,
    pub parts: f64,
    pub tag_poses: f64,
    pub plan: f64,
    pub total: f64,
}

impl From<&crate::perception::StageTimings> for StageTimings {
    fn from(t: &crate::perception::StageTimings) -> Self {
        StageTimings {
            decode: t.decode,
            tags: t.tags,
            parts: t.parts,
            tag_poses: t.tag_poses,
            plan: t.plan,
            total: t.total,
        }
    }
}

/// The answer of `/v1/locate`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LocateAnswer {
    pub tags: Vec<LocatedTag>,
    pub bundles: Vec<BundlePose>,
    pub parts: Vec<FoundPart>,
    pub warnings: Vec<String>,
    pub timings_ms: StageTimings,
}

impl From<&crate::perception::Located> for LocateAnswer {
    fn from(l: &crate::perception::Located) -> Self {
        LocateAnswer {
            tags: l
                .tags
                .iter()
                .map(|t| LocatedTag {
                    id: t.id,
                    family: t.family.name(),
                    hamming: t.hamming,
                    decision_margin: t.decision_margin,
                    corners_px: t.corners_px,
                    center_px: t.center_px,
                    pose: t.pose.as_ref().map(TagPose::from),
                })
                .collect(),
            bundles: l
                .bundles
                .iter()
                .map(|b| BundlePose {
                    name: b.name.clone(),
                    tag_ids: b.tag_ids.clone(),
                    camera_from_bundle: Transform::to_rows(&b.camera_from_bundle),
                    reprojection_px: b.reprojection_px,
                    covariance: b.covariance.clone(),
                    position_sigma_m: b.position_sigma_m,
                    rotation_sigma_rad: b.rotation_sigma_rad,
                })
                .collect(),
            parts: l.parts.iter().map(FoundPart::from).collect(),
            warnings: l.warnings.clone(),
            timings_ms: StageTimings::from(&l.timings_ms),
        }
    }
}
