//! The pick's overlay (`POST /v1/pick?overlay=1`): what a viewer draws over the posted image, in
//! pixels (OpenCV convention: (0, 0) is the centre of the first pixel), every 3-D point projected
//! through the cell's camera model, distortion included, so the marks lie on the image as posted.

use crate::config::Cell;
use crate::geometry::frames::{Camera, Transform};
use crate::pick::PickPlan;
use nalgebra::Vector3;
use serde::Serialize;

/// Axis length of the drawn target frame when its part has no size (m).
const DEFAULT_AXIS_M: f64 = 0.02;

/// A projected frame: its origin and the ends of its x, y and z axes.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AxesPx {
    pub origin_px: [f64; 2],
    pub x_px: [f64; 2],
    pub y_px: [f64; 2],
    pub z_px: [f64; 2],
    /// Length of each drawn axis in space (m).
    pub length_m: f64,
}

/// One blob of the part analysis.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BlobMark {
    /// The outer contour, at most 256 points.
    pub contour_px: Vec<[f64; 2]>,
    pub centroid_px: [f64; 2],
    /// Ends of the principal axis through the centroid (from the tail to the head when the
    /// direction is measured); null for a nearly round blob.
    pub axis_px: Option<[[f64; 2]; 2]>,
    pub direction_ambiguous: bool,
    /// `part`, `split`, `touching`, `unrecognised`, `border`, `not_measurable` or `tag`.
    pub verdict: &'static str,
    pub reason: Option<String>,
    pub part: Option<String>,
    pub confidence: Option<f64>,
}

/// One detected tag.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TagMark {
    pub id: usize,
    /// The four corners in the library's order (bottom-left, bottom-right, top-right, top-left of
    /// the printed tag).
    pub corners_px: [[f64; 2]; 4],
    pub center_px: [f64; 2],
    /// The tag frame, axes half the tag's side long; null without a pose (no size configured).
    pub axes: Option<AxesPx>,
    pub ambiguous: bool,
}

/// The chosen target.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TargetMark {
    /// Index into `blobs` of the blob holding the target, if it has one.
    pub blob: Option<usize>,
    pub tag_id: Option<usize>,
    /// The object frame.
    pub axes: Option<AxesPx>,
    /// Where the TCP goes (grasp) and where it comes from (pre-grasp): the approach is the segment
    /// from `pregrasp_px` to `grasp_px`.
    pub grasp_px: Option<[f64; 2]>,
    pub pregrasp_px: Option<[f64; 2]>,
}

/// What to draw over the image.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Overlay {
    pub width_px: u32,
    pub height_px: u32,
    pub blobs: Vec<BlobMark>,
    pub tags: Vec<TagMark>,
    /// Null when the plan has no target frame (refused before the hand pose).
    pub target: Option<TargetMark>,
}

/// Hundredths of a pixel: a drawing needs no more, and the answer stays small.
fn px(v: [f64; 2]) -> [f64; 2] {
    [(v[0] * 100.0).round() / 100.0, (v[1] * 100.0).round() / 100.0]
}

/// A camera-frame point in the image; None behind the camera or far outside the model's range.
fn project(cell: &Cell, p_camera_m: &Vector3<f64>) -> Option<[f64; 2]> {
    let uv = cell.camera.project(p_camera_m).ok()?;
    uv.iter().all(|c| c.is_finite()).then(|| px([uv.x, uv.y]))
}

fn axes<F: crate::geometry::frames::Frame>(
    cell: &Cell,
    camera_from_frame: &Transform<Camera, F>,
    length_m: f64,
) -> Option<AxesPx> {
    let o = *camera_from_frame.translation();
    let r = camera_from_frame.rotation();
    let end = |i: usize| project(cell, &(o + r.column(i) * length_m));
    Some(AxesPx {
        origin_px: project(cell, &o)?,
        x_px: end(0)?,
        y_px: end(1)?,
        z_px: end(2)?,
        length_m,
    })
}

/// Whether `p` lies inside the closed polygon (even-odd rule).
pub fn inside(poly: &[[f64; 2]], p: [f64; 2]) -> bool {
    let mut odd = false;
    let mut j = poly.len().wrapping_sub(1);
    for (i, a) in poly.iter().enumerate() {
        let b = poly[j];
        if (a[1] > p[1]) != (b[1] > p[1]) && p[0] < (b[0] - a[0]) * (p[1] - a[1]) / (b[1] - a[1]) + a[0] {
            odd = !odd;
        }
        j = i;
    }
    odd
}

impl Overlay {
    /// The overlay of a plan made on an image of `cell`; None when the plan holds no analysis.
    pub fn of(plan: &PickPlan, cell: &Cell) -> Option<Overlay> {
        let seen = plan.seen.as_ref()?;
        let blobs: Vec<BlobMark> = seen
            .outlines
            .iter()
            .map(|o| BlobMark {
                contour_px: o.contour_px.iter().map(|p| px(*p)).collect(),
                centroid_px: px(o.centroid_px),
                axis_px: o.axis.map(|(a, half)| {
                    let (dx, dy) = (a.cos() * half, a.sin() * half);
                    let c = o.centroid_px;
                    [px([c[0] - dx, c[1] - dy]), px([c[0] + dx, c[1] + dy])]
                }),
                direction_ambiguous: o.direction_ambiguous,
                verdict: o.verdict.as_str(),
                reason: o.reason.clone(),
                part: o.part.as_ref().map(|p| p.0.clone()),
                confidence: o.part.as_ref().map(|p| p.1),
            })
            .collect();
        let tags = seen
            .tags
            .iter()
            .map(|t| TagMark {
                id: t.id,
                corners_px: t.corners_px.map(px),
                center_px: px(t.center_px),
                axes: t
                    .pose
                    .as_ref()
                    .and_then(|p| axes(cell, &p.camera_from_tag, 0.5 * p.tag_size_m)),
                ambiguous: t.pose.as_ref().is_some_and(|p| p.ambiguous),
            })
            .collect();
        let target = plan.frames.as_ref().zip(plan.target.as_ref()).map(|(f, t)| {
            let length_m = cell
                .parts
                .get(&t.name)
                .map(|p| {
                    p.outer
                        .iter()
                        .map(|q| q[0].abs().max(q[1].abs()))
                        .fold(0.0, f64::max)
                })
                .filter(|l| *l > 0.0)
                .unwrap_or(DEFAULT_AXIS_M);
            let object = axes(cell, &f.camera_from_object, length_m);
            let tcp =
                |base_from_tcp: &Transform<crate::geometry::frames::Base, crate::geometry::frames::Tcp>| {
                    project(cell, (seen.camera_from_base * *base_from_tcp).translation())
                };
            let pre_tcp = cell
                .robot
                .as_ref()
                .map(|rc| f.base_from_flange_pregrasp * rc.flange_from_tcp);
            TargetMark {
                blob: object.as_ref().and_then(|a| {
                    blobs.iter().position(|b| {
                        b.part.as_deref() == Some(t.name.as_str()) && inside(&b.contour_px, a.origin_px)
                    })
                }),
                tag_id: t.tag_id,
                axes: object,
                grasp_px: tcp(&f.base_from_tcp_grasp),
                pregrasp_px: pre_tcp.as_ref().and_then(tcp),
            }
        });
        Some(Overlay {
            width_px: cell.camera.width_px,
            height_px: cell.camera.height_px,
            blobs,
            tags,
            target,
        })
    }
}
