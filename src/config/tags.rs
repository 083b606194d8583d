//! `[tags]`: detector settings, sizes, corner noise, plane prior, search window, bundles.

use super::raw::{RawBundle, RawTags};
use super::{CellError, KeyErr, TagSearch, TagsConfig};
use crate::geometry::frames::Transform;

/// The validated tag settings (the library's defaults without a `[tags]` table), and whether the
/// search is `auto` (decided by [`resolve_auto_search`] once the camera and plane are known).
pub(super) fn tags_config(raw: Option<RawTags>, at: &KeyErr) -> Result<(TagsConfig, bool), CellError> {
    let key_err = |key: &str, reason: String| at.err(key, reason);
    let Some(t) = raw else {
        return Ok((TagsConfig::default(), true));
    };
    if let Some(d) = t.default_size_m {
        if !size_ok(d) {
            return Err(key_err(
                "tags.default_size_m",
                format!("must be in (0, 10) m, got {d}"),
            ));
        }
    }
    let sizes = tag_sizes(&t.sizes, at)?;
    if let Some(s) = t.corner_sigma_px {
        if !(s.is_finite() && s > 0.0) {
            return Err(key_err("tags.corner_sigma_px", format!("must be > 0, got {s}")));
        }
    }
    let detector = crate::vision::DetectorConfig {
        family: crate::vision::TagFamily::parse(&t.family)
            .map_err(|e| key_err("tags.family", e.to_string()))?,
        decimate: t.decimate,
        sigma: t.sigma,
        refine_edges: t.refine_edges,
        max_hamming: t.max_hamming,
        threads: t.threads,
        min_white_black_diff: t.min_white_black_diff,
        coarse_decimate: t.coarse_decimate,
    };
    crate::vision::TagDetector::new(&detector).map_err(|e| key_err("tags", e.to_string()))?;
    let bundles = bundles(t.bundles, at)?;
    let (search, auto) = search_mode(&t.search, at)?;
    let (detector, search_note) = coarse_pass(detector, search, &t.search, at)?;
    Ok((
        TagsConfig {
            detector,
            default_size_m: t.default_size_m,
            sizes,
            corner_sigma_px: t.corner_sigma_px,
            on_plane: t.on_plane,
            search,
            search_note,
            bundles,
        },
        auto,
    ))
}

/// A tag size the cell may give (m).
fn size_ok(v: f64) -> bool {
    v.is_finite() && v > 0.0 && v < 10.0
}

/// `tags.sizes`: tag id → size.
fn tag_sizes(
    raw: &std::collections::BTreeMap<String, f64>,
    at: &KeyErr,
) -> Result<std::collections::BTreeMap<usize, f64>, CellError> {
    let mut sizes = std::collections::BTreeMap::new();
    for (k, v) in raw {
        let id: usize = k
            .parse()
            .map_err(|_| at.err(&format!("tags.sizes.{k}"), "keys are tag ids".into()))?;
        if !size_ok(*v) {
            return Err(at.err(
                &format!("tags.sizes.{k}"),
                format!("must be in (0, 10) m, got {v}"),
            ));
        }
        sizes.insert(id, *v);
    }
    Ok(sizes)
}

/// `tags.bundles`: each tag's size and pose in its bundle.
fn bundles(raw: Vec<RawBundle>, at: &KeyErr) -> Result<Vec<crate::vision::tags::Bundle>, CellError> {
    let mut bundles = Vec::new();
    for b in raw {
        let mut tags_v = Vec::new();
        for bt in b.tags {
            if !size_ok(bt.size_m) {
                return Err(at.err(
                    &format!("tags.bundles.{}.size_m", b.name),
                    format!("got {}", bt.size_m),
                ));
            }
            let tf = Transform::from_nested(&bt.bundle_from_tag)
                .map_err(|e| at.err(&format!("tags.bundles.{}.bundle_from_tag", b.name), e.to_string()))?;
            tags_v.push((bt.id, bt.size_m, tf));
        }
        bundles.push(crate::vision::tags::Bundle {
            name: b.name,
            tags: tags_v,
        });
    }
    Ok(bundles)
}

/// `tags.search`, and whether it is `auto` (the whole image until resolved).
fn search_mode(search: &str, at: &KeyErr) -> Result<(TagSearch, bool), CellError> {
    Ok(match search {
        "auto" => (TagSearch::Image, true),
        "image" => (TagSearch::Image, false),
        "foreground" => (TagSearch::Foreground, false),
        "candidates" => (TagSearch::Candidates, false),
        other => {
            return Err(at.err(
                "tags.search",
                format!("`{other}`: use \"auto\", \"image\", \"foreground\" or \"candidates\""),
            ))
        }
    })
}

/// The detector's coarse pass: only with the `candidates` search, which gets one by default;
/// with the note that says what the search is (`search_text`: as the cell gives it).
fn coarse_pass(
    detector: crate::vision::DetectorConfig,
    search: TagSearch,
    search_text: &str,
    at: &KeyErr,
) -> Result<(crate::vision::DetectorConfig, String), CellError> {
    if detector.coarse_decimate.is_some() && search != TagSearch::Candidates {
        return Err(at.err(
            "tags.coarse_decimate",
            "only with search = \"candidates\" (\"auto\" chooses its own)".into(),
        ));
    }
    let mut detector = detector;
    let mut search_note = format!("tags.search = \"{}\"", search_text);
    if search == TagSearch::Candidates && detector.coarse_decimate.is_none() {
        detector.coarse_decimate = Some((2.0 * detector.decimate).ceil().max(2.0));
    }
    if let Some(c) = detector.coarse_decimate {
        search_note += &format!(" (coarse pass at decimate {c})");
    }
    crate::vision::TagDetector::new(&detector).map_err(|e| at.err("tags", e.to_string()))?;
    Ok((detector, search_note))
}

/// The coarse pass finds a tag when each of its cells (the black square's side over the family's
/// cells across it) spans this many pixels of the coarse image: on rendered tag36h11 sets of both
/// table polarities, 12–40 mm tags, it found every tag with cells ≥ 1.1 coarse pixels (its largest
/// miss 1.08 at decimations 3–8); twice that is the rule.
pub const COARSE_MIN_CELL_PX: f64 = 1.5;
/// The coarsest decimation `auto` uses (beyond it the columns, not the pass, are the cost).
pub const COARSE_MAX_DECIMATE: f64 = 8.0;

/// `tags.search = "auto"`: two passes ([`TagSearch::Candidates`]) where the cell's geometry
/// guarantees every tag is large enough for a coarse pass at least twice as coarse as
/// `tags.decimate`, else the whole image. The guarantee: every tag lies on the work plane
/// (`tags.on_plane`; a tag raised toward the camera only grows), the plane is fixed in the camera
/// (not eye-in-hand), and every size is known (`default_size_m`, or no tag outside `sizes` gets
/// a pose anyway — but it would still be found, so a default is required). The smallest tag's
/// black square is then projected at 9 × 9 points over the image and four in-plane rotations,
/// through the full camera model; its shortest side in pixels, over the family's cells and
/// [`COARSE_MIN_CELL_PX`], gives the coarse decimation (whole numbers, at most
/// [`COARSE_MAX_DECIMATE`]).
pub(super) fn resolve_auto_search(
    tags: &mut TagsConfig,
    camera: &crate::geometry::camera::CameraModel,
    plane: &super::WorkPlane,
) -> Result<(), String> {
    let image = |tags: &mut TagsConfig, why: String| {
        tags.search = TagSearch::Image;
        tags.detector.coarse_decimate = None;
        tags.search_note = format!("auto: the whole image ({why})");
    };
    let super::WorkPlane::InCamera(camera_from_plane) = plane else {
        let why = match plane {
            super::WorkPlane::Unset => "the cell has no work plane to size tags on",
            _ => "the camera moves with the robot: no fixed plane to size tags on",
        };
        image(tags, why.into());
        return Ok(());
    };
    if !tags.on_plane {
        image(tags, "tags.on_plane is off: tags may lie anywhere".into());
        return Ok(());
    }
    let Some(default) = tags.default_size_m else {
        image(
            tags,
            "no tags.default_size_m: an unlisted tag could be any size".into(),
        );
        return Ok(());
    };
    let smallest = tags
        .sizes
        .values()
        .chain(tags.bundles.iter().flat_map(|b| b.tags.iter().map(|t| &t.1)))
        .fold(default, |a, &b| a.min(b));
    let cells = tags.detector.family.cells_across().map_err(|e| e.to_string())? as f64;
    let Some(side_px) = smallest_tag_px(camera, camera_from_plane, smallest) else {
        image(tags, "the work plane is not in view".into());
        return Ok(());
    };
    let coarse = (side_px / cells / COARSE_MIN_CELL_PX)
        .floor()
        .min(COARSE_MAX_DECIMATE);
    let fine = f64::from(tags.detector.decimate);
    if coarse < 2.0 * fine {
        image(
            tags,
            format!(
                "the smallest tag, {:.0} mm, is {side_px:.0} px at its smallest: a coarse pass of at least decimate {} would need {:.0} px",
                smallest * 1e3,
                2.0 * fine,
                2.0 * fine * cells * COARSE_MIN_CELL_PX
            ),
        );
        return Ok(());
    }
    tags.search = TagSearch::Candidates;
    tags.detector.coarse_decimate = Some(coarse as f32);
    crate::vision::TagDetector::new(&tags.detector).map_err(|e| e.to_string())?;
    tags.search_note = format!(
        "auto: two passes, coarse at decimate {coarse} (the smallest tag, {:.0} mm, is at least {side_px:.0} px on the plane)",
        smallest * 1e3
    );
    Ok(())
}

/// The shortest projected side (px) of a square of side `size_m` lying on the plane anywhere the
/// plane is in view (9 × 9 image points back-projected onto it), at in-plane rotations 0, 22.5,
/// 45 and 67.5°; None when the plane is nowhere in front of the camera.
pub fn smallest_tag_px(
    camera: &crate::geometry::camera::CameraModel,
    camera_from_plane: &Transform<crate::geometry::frames::Camera, crate::geometry::frames::Plane>,
    size_m: f64,
) -> Option<f64> {
    use nalgebra::{Vector2, Vector3};
    let r = camera_from_plane.rotation();
    let (u, v, n) = (
        r.column(0).into_owned(),
        r.column(1).into_owned(),
        r.column(2).into_owned(),
    );
    let origin = camera_from_plane.translation();
    let (w, h) = (f64::from(camera.width_px), f64::from(camera.height_px));
    let mut best: Option<f64> = None;
    for i in 0..9 {
        for j in 0..9 {
            let px = Vector2::new(w * i as f64 / 8.0, h * j as f64 / 8.0);
            let Ok(xy) = camera.undistort_normalized(px) else {
                continue;
            };
            let ray = Vector3::new(xy.x, xy.y, 1.0);
            let denom = n.dot(&ray);
            if denom.abs() < 1e-9 {
                continue;
            }
            let t = n.dot(origin) / denom;
            if !(t.is_finite() && t > 0.0) {
                continue;
            }
            let centre = ray * t;
            for k in 0..4 {
                let a = std::f64::consts::FRAC_PI_8 * k as f64;
                let (du, dv) = (
                    (u * a.cos() + v * a.sin()) * (size_m / 2.0),
                    (v * a.cos() - u * a.sin()) * (size_m / 2.0),
                );
                let corners = [
                    centre - du - dv,
                    centre + du - dv,
                    centre + du + dv,
                    centre - du + dv,
                ];
                let Ok(p) = corners
                    .iter()
                    .map(|c| camera.project(c))
                    .collect::<Result<Vec<_>, _>>()
                else {
                    continue;
                };
                for e in 0..4 {
                    let side = (p[e] - p[(e + 1) % 4]).norm();
                    best = Some(best.map_or(side, |b: f64| b.min(side)));
                }
            }
        }
    }
    best
}
