//! The candidate targets of one image — recognised parts and tagged objects, each tag's pose by the
//! best method the cell allows — ranked and narrowed to the request; and the touching parts, which
//! are refusals, never candidates.

use super::context::Context;
use super::method::Method;
use super::plan::{Status, TargetOut};
use super::Target;
use crate::config::{Cell, TaggedObject};
use crate::geometry::frames::{Camera, Object, Transform};
use crate::perception::{self as analyze, fuse_with_silhouette, tag_on_plane, PlanePose, PART_PIXEL_SIGMA};

/// One candidate target.
pub(super) struct Candidate {
    /// How the pose was measured (and so whether it is a part or a tagged object).
    pub method: Method,
    pub name: String,
    pub tag_id: Option<usize>,
    pub confidence: f64,
    pub camera_from_object: Transform<Camera, Object>,
    /// The vision σ of the pose (√trace of position / rotation).
    pub position_sigma_m: f64,
    pub rotation_sigma_rad: f64,
    /// Its vision covariance when the method states one (a tag's own pose), else built from the σ.
    pub tag_covariance: Option<Vec<Vec<f64>>>,
    pub ambiguous: bool,
}

impl Candidate {
    /// The candidate as a listed target with its plan's status.
    pub fn listed(&self, status: Status, reason: Option<String>) -> TargetOut {
        TargetOut::new(
            self.method,
            self.name.clone(),
            self.tag_id,
            self.confidence,
            status,
            reason,
        )
    }
}

/// Every candidate in `located` (parts, then tags), a tag's plane warning added to `warnings`.
pub(super) fn candidates(
    ctx: &Context,
    located: &analyze::Located,
    warnings: &mut Vec<String>,
) -> Vec<Candidate> {
    let mut cands: Vec<Candidate> = located
        .parts
        .iter()
        .filter_map(|p| part_candidate(ctx.cell, p))
        .collect();
    for t in &located.tags {
        cands.extend(tag_candidate(ctx, located, t, warnings));
    }
    cands
}

/// A recognised library part with its pose on the plane and its σ from the pixel noise.
fn part_candidate(cell: &Cell, p: &analyze::FoundPart) -> Option<Candidate> {
    let (Some(name), Some(pose)) = (&p.recognition.part, &p.camera_from_object) else {
        return None;
    };
    let t = *pose;
    let z = t.translation().z;
    // `recognise` names library parts only.
    let part = cell.parts.get(name)?;
    let f = cell.camera.fx_px.min(cell.camera.fy_px);
    let pos_sigma = PART_PIXEL_SIGMA * z / f;
    let half_len = part.outer.iter().map(|q| q[0].abs()).fold(1e-6, f64::max);
    Some(Candidate {
        method: Method::PartMoments,
        name: name.clone(),
        tag_id: None,
        confidence: p.recognition.confidence,
        camera_from_object: t,
        position_sigma_m: pos_sigma,
        rotation_sigma_rad: if p.orientation_ambiguous && part.direction_defined {
            f64::INFINITY
        } else {
            pos_sigma / half_len
        },
        tag_covariance: None,
        ambiguous: false,
    })
}

/// A tagged object of the cell by its tag: on the plane (with its silhouette when recognised) when
/// the cell says tags lie flat and the corners agree, else by the tag's own pose.
fn tag_candidate(
    ctx: &Context,
    located: &analyze::Located,
    t: &analyze::LocatedTag,
    warnings: &mut Vec<String>,
) -> Option<Candidate> {
    let obj = ctx.rc.tagged_objects.iter().find(|o| o.tag == t.id);
    let (Some(pose), Some(obj)) = (&t.pose, obj) else {
        return None;
    };
    let ippe = Candidate {
        method: Method::TagIppe,
        name: obj.object.clone(),
        tag_id: Some(t.id),
        confidence: if pose.ambiguous { 0.5 } else { 1.0 },
        camera_from_object: pose.camera_from_tag * obj.object_from_tag.inverse(),
        position_sigma_m: pose.position_sigma_m,
        rotation_sigma_rad: pose.rotation_sigma_rad,
        tag_covariance: Some(pose.covariance.clone()),
        ambiguous: pose.ambiguous,
    };
    Some(match plane_pose(ctx, t, pose.tag_size_m, obj) {
        Some(Ok(fp)) => on_plane(ctx.cell, located, &fp, ippe),
        Some(Err(rms_m)) => {
            warnings.push(format!(
                "tag {}: its corners miss the work plane by {:.2} mm RMS (not lying flat?); using the tag's own pose",
                t.id,
                rms_m * 1e3
            ));
            ippe
        }
        None => ippe,
    })
}

/// The tag's corners on the work plane at its object's top face (`tags.on_plane`): None when the
/// cell does not ask for it or it does not apply, the corners' RMS miss (m) when they do not fit.
fn plane_pose(
    ctx: &Context,
    t: &analyze::LocatedTag,
    tag_size_m: f64,
    obj: &TaggedObject,
) -> Option<Result<PlanePose, f64>> {
    if !ctx.cell.tags.on_plane {
        return None;
    }
    let part = ctx.cell.parts.get(&obj.object)?;
    let plane = &ctx.chain.camera_from_plane;
    tag_on_plane(ctx.cell, plane, &t.corners_px, tag_size_m, obj, part.thickness_m)
}

/// A tag candidate measured on the plane: with its recognised silhouette's pose when one matches.
fn on_plane(cell: &Cell, located: &analyze::Located, fp: &PlanePose, ippe: Candidate) -> Candidate {
    let (method, camera_from_object, position_sigma_m, rotation_sigma_rad) =
        match fuse_with_silhouette(cell, located, &ippe.name, fp) {
            Some((pose, pos, rot)) => (Method::TagAndSilhouette, pose, pos, rot),
            None => (
                Method::TagOnPlane,
                fp.camera_from_object,
                fp.position_sigma_m,
                fp.rotation_sigma_rad,
            ),
        };
    Candidate {
        method,
        confidence: 1.0,
        camera_from_object,
        position_sigma_m,
        rotation_sigma_rad,
        tag_covariance: None,
        ambiguous: false,
        ..ippe
    }
}

/// The blobs of touching parts that could not be split, as refusals (`TOUCHING_PARTS`), one per
/// part name in name order, those the request names (all when it names none; none for a tag).
pub(super) fn touching(located: &analyze::Located, request: Option<&Target>) -> Vec<TargetOut> {
    let mut likely: Vec<&String> = located
        .parts
        .iter()
        .filter(|p| p.recognition.part.is_none())
        .flat_map(|p| &p.touching_likely)
        .collect();
    likely.sort();
    likely.dedup();
    likely
        .into_iter()
        .filter(|name| match request {
            Some(Target::Part(n)) => *name == n,
            Some(Target::Tag(_)) => false,
            None => true,
        })
        .map(|name| {
            let why = format!("touching or overlapping `{name}` parts that could not be split: not picked");
            TargetOut::new(
                Method::PartMoments,
                name.clone(),
                None,
                0.0,
                Status::TouchingParts,
                Some(why),
            )
        })
        .collect()
}

/// Ranks candidates: by confidence, highest first, ties by base-frame (x, y).
pub(super) fn rank(ctx: &Context, cands: &mut [Candidate]) {
    let base_from_camera = ctx.chain.base_from_camera;
    let pos_of = |c: &Candidate| (base_from_camera * c.camera_from_object).translation().xy();
    cands.sort_by(|a, b| {
        b.confidence.total_cmp(&a.confidence).then_with(|| {
            let (pa, pb) = (pos_of(a), pos_of(b));
            pa.x.total_cmp(&pb.x).then(pa.y.total_cmp(&pb.y))
        })
    });
}

/// The candidates that are the requested target (a tag id or a part name).
pub(super) fn requested(cands: Vec<Candidate>, sel: &Target) -> Vec<Candidate> {
    cands
        .into_iter()
        .filter(|c| match sel {
            Target::Tag(id) => c.tag_id == Some(*id),
            Target::Part(name) => &c.name == name,
        })
        .collect()
}
