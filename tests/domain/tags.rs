//! AprilTag poses on rendered tags with exact truth: corner convention, accuracy, ambiguity and the
//! meaning of the covariance.

use nalgebra::Vector3;
use std::path::PathBuf;
use workcell::config::Cell;
use workcell::geometry::frames::{rx, ry, rz, Camera, Plane, Tag, Transform};
use workcell::sim::render::{render, render_in, Look, Rng, Stage, TagPlacement};
use workcell::vision::tags::{self, mahalanobis2, rotation_error, tag_corners, PoseConfig};
use workcell::vision::{DetectorConfig, TagDetector, TagFamily};

use crate::support::{demo_cell as cell, pct};

/// A random plane pose: tag centre at `dist` along a ray near the image centre, tilted by up to
/// `tilt_deg` about a random axis, random in-plane rotation.
fn random_plane(rng: &mut Rng, dist: f64, tilt_deg: f64) -> Transform<Camera, Plane> {
    let tilt = rng.range(0.0, tilt_deg).to_radians();
    let az = rng.range(-std::f64::consts::PI, std::f64::consts::PI);
    let r = rx(std::f64::consts::PI) * rz(az) * ry(tilt) * rz(-az) * rz(rng.range(-3.2, 3.2));
    let p = Vector3::new(rng.range(-0.05, 0.05) * dist, rng.range(-0.04, 0.04) * dist, dist);
    Transform::from_parts_unchecked(r, p)
}

/// Pixels searched around the projected tag (its quiet zone included), and formed beyond that.
const SEARCH_MARGIN_PX: f64 = 40.0;
const FORMED_MARGIN_PX: usize = 8;

/// A pixel window (x, y, width, height).
type Window = (usize, usize, usize, usize);

/// (search window, formed window) for a tag of side `size_m` at `truth`.
fn windows(c: &Cell, truth: &Transform<Camera, Tag>, size_m: f64) -> (Window, Window) {
    let (w, h) = (c.camera.width_px as f64, c.camera.height_px as f64);
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    // The black square is 8 of the tag's 10 cells: the printed tag spans 1.25 × size.
    for p in tag_corners(size_m * 1.25) {
        let q = c.camera.project(&truth.transform_point(&p)).unwrap();
        lo = [lo[0].min(q.x), lo[1].min(q.y)];
        hi = [hi[0].max(q.x), hi[1].max(q.y)];
    }
    let clamp = |v: f64, n: f64| v.clamp(0.0, n) as usize;
    let (x0, y0) = (
        clamp(lo[0] - SEARCH_MARGIN_PX, w),
        clamp(lo[1] - SEARCH_MARGIN_PX, h),
    );
    let (x1, y1) = (
        clamp(hi[0] + SEARCH_MARGIN_PX, w),
        clamp(hi[1] + SEARCH_MARGIN_PX, h),
    );
    let m = FORMED_MARGIN_PX;
    let (fx0, fy0) = (x0.saturating_sub(m), y0.saturating_sub(m));
    let (fx1, fy1) = ((x1 + m).min(w as usize), (y1 + m).min(h as usize));
    ((x0, y0, x1 - x0, y1 - y0), (fx0, fy0, fx1 - fx0, fy1 - fy0))
}

struct Sample {
    truth: Transform<Camera, Tag>,
    pose: Option<tags::TagPose>,
    corner_err_px: Vec<f64>,
}

fn render_tag(c: &Cell, plane: &Transform<Camera, Plane>, size_m: f64, look: &Look, seed: u64) -> Sample {
    let decal = TagPlacement {
        id: 7,
        x_m: 0.0,
        y_m: 0.0,
        theta_deg: 0.0,
        size_m,
        height_m: 0.0,
    }
    .decal(TagFamily::Tag36h11)
    .unwrap();
    let stage = Stage {
        camera: &c.camera,
        rays: c.rays().unwrap(),
        camera_from_plane: *plane,
        library: &c.parts,
    };
    let truth: Transform<Camera, Tag> = (*plane).identify_src();
    // Only the tag's neighbourhood is rendered and searched (the frame is full size): the projected
    // tag with its quiet zone, grown by SEARCH_MARGIN_PX, searched; FORMED_MARGIN_PX more formed, so
    // the search never sees the unformed edge (blur, the detector's 4-px tile alignment).
    let (search, formed) = windows(c, &truth, size_m);
    let (img, _) = render_in(&stage, &[], &[decal], look, seed, Some(formed)).unwrap();
    let mut det = TagDetector::new(&DetectorConfig::default()).unwrap();
    let found = det.detect_in(&img, search).unwrap();
    let Some(d) = found.iter().find(|d| d.id == 7) else {
        return Sample {
            truth,
            pose: None,
            corner_err_px: vec![],
        };
    };
    let corners = tag_corners(size_m);
    let corner_err_px = d
        .corners_px
        .iter()
        .zip(&corners)
        .map(|(p, o)| {
            let q = c.camera.project(&truth.transform_point(o)).unwrap();
            (q.x - p[0]).hypot(q.y - p[1])
        })
        .collect();
    let pose = tags::estimate(
        &c.camera,
        d,
        size_m,
        &PoseConfig {
            corner_sigma_px: Some(0.1),
            plane_normal_camera: None,
        },
    )
    .ok();
    Sample {
        truth,
        pose,
        corner_err_px,
    }
}

#[test]
fn tag_images_and_corner_convention() {
    let (img, total, border) = tags::tag_image(TagFamily::Tag36h11, 0).unwrap();
    assert_eq!((img.width, img.height, total, border), (10, 10, 10, 8));
    assert!(tags::tag_image(TagFamily::Tag36h11, 100_000).is_err());
    for fam in ["tag16h5", "tag25h9", "tagStandard41h12", "tagCircle21h7"] {
        assert!(
            tags::tag_image(TagFamily::parse(fam).unwrap(), 0).is_ok(),
            "{fam}"
        );
    }
    assert_eq!(
        TagFamily::parse("tag36h10").unwrap_err().code(),
        workcell::error::ErrorCode::UnknownTagFamily
    );
    let c = cell();
    let mut rng = Rng::new(3);
    let plane = random_plane(&mut rng, 0.4, 25.0);
    let s = render_tag(
        &c,
        &plane,
        0.05,
        &Look {
            noise_sigma: 0.0,
            ..Look::default()
        },
        1,
    );
    assert!(s.pose.is_some(), "tag not found");
    // Library corner k is our tag_corners(s)[k]: every corner within a fraction of a pixel.
    assert!(s.corner_err_px.iter().all(|e| *e < 0.3), "{:?}", s.corner_err_px);
}

#[test]
fn pose_accuracy_ambiguity_and_covariance_over_rendered_tags() {
    // 1280×720, 50 mm tag at 0.3–0.6 m, noise σ = 2, blur σ = 0.7 px.
    let c = cell();
    let look = Look::default();
    let mut rng = Rng::new(42);
    // Calibrate the corner noise σ on 100 renders (the configured value for this camera/detector).
    let mut errs = Vec::new();
    for k in 0..100 {
        let dist = rng.range(0.3, 0.6);
        let plane = random_plane(&mut rng, dist, 50.0);
        errs.extend(render_tag(&c, &plane, 0.05, &look, 10_000 + k).corner_err_px);
    }
    let sigma = (errs.iter().map(|e| e * e).sum::<f64>() / (2.0 * errs.len() as f64)).sqrt();
    let (mut pos_mm, mut rot_deg, mut m2) = (Vec::new(), Vec::new(), Vec::new());
    let mut confidently_wrong = 0;
    let n = 500;
    for k in 0..n {
        let dist = rng.range(0.3, 0.6);
        let plane = random_plane(&mut rng, dist, 50.0);
        let s = render_tag(&c, &plane, 0.05, &look, k);
        let Some(mut p) = s.pose else { continue };
        // Re-scale the covariance to the calibrated σ.
        let f = (sigma / p.corner_sigma_px).powi(2);
        p.covariance.iter_mut().flatten().for_each(|v| *v *= f);
        let est = p.camera_from_tag;
        pos_mm.push((est.translation() - s.truth.translation()).norm() * 1e3);
        let re = rotation_error(&est, &s.truth).to_degrees();
        rot_deg.push(re);
        if !p.ambiguous && re > 3.0 {
            confidently_wrong += 1;
        }
        m2.push(mahalanobis2(&p, &s.truth));
    }
    let found = pos_mm.len();
    let (p50, p95, r50, r95) = (
        pct(&mut pos_mm, 0.5),
        pct(&mut pos_mm, 0.95),
        pct(&mut rot_deg, 0.5),
        pct(&mut rot_deg, 0.95),
    );
    let mean_m2 = m2.iter().sum::<f64>() / m2.len() as f64;
    eprintln!(
        "tags: found {found}/{n}; corner σ {sigma:.4} px; position mm median {p50:.3} p95 {p95:.3}; rotation deg median {r50:.3} p95 {r95:.3}; mean Mahalanobis² {mean_m2:.2}; confidently wrong {confidently_wrong}"
    );
    assert!(found as u64 >= n * 98 / 100, "found {found}");
    assert!(
        p50 <= 1.0 && r50 <= 0.5,
        "median position {p50} mm, rotation {r50}°"
    );
    assert_eq!(confidently_wrong, 0);
    assert!(
        (4.2..=7.8).contains(&mean_m2),
        "mean squared Mahalanobis {mean_m2} (χ²₆ mean 6 ± 30 %)"
    );
}

#[test]
fn near_fronto_parallel_small_tags_never_flip_confidently() {
    let c = cell();
    let look = Look::default();
    let mut rng = Rng::new(77);
    let (mut ambiguous, mut wrong_confident, mut found) = (0, 0, 0);
    for k in 0..500 {
        let dist = rng.range(0.5, 0.6);
        let plane = random_plane(&mut rng, dist, 6.0);
        let s = render_tag(&c, &plane, 0.02, &look, 50_000 + k);
        let Some(p) = s.pose else { continue };
        found += 1;
        if p.ambiguous {
            ambiguous += 1;
            assert_eq!(p.candidates.len(), 2);
            continue;
        }
        // A flip: the reported candidate is clearly farther from the truth than the other one.
        let chosen = rotation_error(&p.camera_from_tag, &s.truth).to_degrees();
        let other = p
            .candidates
            .iter()
            .map(|cd| rotation_error(&cd.camera_from_tag, &s.truth).to_degrees())
            .fold(f64::INFINITY, f64::min);
        if chosen > 2.0 && chosen > 2.0 * other {
            wrong_confident += 1;
            eprintln!(
                "flip: ratio {:.3}, chosen {chosen:.2}°, other {other:.2}°",
                p.ambiguity_ratio
            );
        }
    }
    eprintln!("fronto-parallel: found {found}, ambiguous {ambiguous}, confidently wrong {wrong_confident}");
    assert!(found >= 450);
    assert_eq!(wrong_confident, 0);
}

#[test]
fn bundle_pose_from_two_tags_and_locate() {
    use workcell::vision::tags::estimate_bundle;
    let c = cell();
    let mut rng = Rng::new(9);
    let plane = random_plane(&mut rng, 0.5, 30.0);
    let mut decals = Vec::new();
    for (id, x) in [(20u32, -0.06), (21, 0.06)] {
        let tag = TagPlacement {
            id,
            x_m: x,
            y_m: 0.0,
            theta_deg: 0.0,
            size_m: 0.03,
            height_m: 0.0,
        };
        decals.push(tag.decal(TagFamily::Tag36h11).unwrap());
    }
    let stage = Stage {
        camera: &c.camera,
        rays: c.rays().unwrap(),
        camera_from_plane: plane,
        library: &c.parts,
    };
    let (img, _) = render(&stage, &[], &decals, &Look::default(), 4).unwrap();
    let mut det = TagDetector::new(&c.tags.detector).unwrap();
    let dets = det.detect(&img).unwrap();
    let cfg = PoseConfig {
        corner_sigma_px: c.tags.corner_sigma_px,
        plane_normal_camera: None,
    };
    let b = estimate_bundle(&c.camera, &dets, &c.tags.bundles[0], &cfg)
        .unwrap()
        .unwrap();
    assert_eq!(b.tag_ids, vec![20, 21]);
    let got: Transform<Camera, Tag> = b.camera_from_bundle.identify_src();
    let truth: Transform<Camera, Tag> = plane.identify_src();
    let dp = (got.translation() - truth.translation()).norm();
    let dr = rotation_error(&got, &truth).to_degrees();
    assert!(dp < 1e-3 && dr < 0.3, "bundle error {dp} m, {dr}°");
    // The joint pose is at least as certain as either tag alone.
    for d in &dets {
        let single = tags::estimate(&c.camera, d, 0.03, &cfg).unwrap();
        assert!(b.rotation_sigma_rad <= single.rotation_sigma_rad);
    }
    // locate() reports both tags with poses at the bundle's 30 mm size, and the bundle.
    let located =
        workcell::perception::locate(&c, &mut det, &img, &c.camera_from_plane(None).unwrap()).unwrap();
    assert_eq!(located.tags.len(), 2);
    assert!(located
        .tags
        .iter()
        .all(|t| t.pose.as_ref().is_some_and(|p| p.tag_size_m == 0.03)));
    assert_eq!(located.bundles.len(), 1);
    // No size anywhere: a warning, no pose.
    let mut bare = cell();
    bare.tags.default_size_m = None;
    bare.tags.bundles.clear();
    let located =
        workcell::perception::locate(&bare, &mut det, &img, &bare.camera_from_plane(None).unwrap()).unwrap();
    assert!(located.tags.iter().all(|t| t.pose.is_none()));
    assert!(located.warnings.iter().any(|w| w.contains("no size configured")));
}

/// `n` tags of side `size_m` at random places and rotations on the demo plane (apart, clear of the
/// image border), on a dark table (the demo's) or a light textured one: the two polarities a tag's
/// white paper meets.
fn tag_scene(c: &Cell, light: bool, size_m: f64, n: usize, seed: u64) -> workcell::vision::GreyImage {
    let mut rng = Rng::new(seed);
    let mut placed: Vec<(f64, f64)> = Vec::new();
    let mut decals = Vec::new();
    while placed.len() < n {
        let (x, y) = (rng.range(-0.17, 0.17), rng.range(-0.1, 0.1));
        if placed
            .iter()
            .any(|p| (p.0 - x).hypot(p.1 - y) < 1.6 * size_m + 0.01)
        {
            continue;
        }
        placed.push((x, y));
        let t = TagPlacement {
            id: placed.len() as u32,
            x_m: x,
            y_m: y,
            theta_deg: rng.range(-180.0, 180.0),
            size_m,
            height_m: 0.0,
        };
        decals.push(t.decal(TagFamily::Tag36h11).unwrap());
    }
    let look = if light {
        Look {
            plane_grey: 185.0,
            gradient: 15.0,
            texture: 10.0,
            supersample: 2,
            ..Look::default()
        }
    } else {
        Look {
            supersample: 2,
            ..Look::default()
        }
    };
    let stage = Stage {
        camera: &c.camera,
        rays: c.rays().unwrap(),
        camera_from_plane: c.camera_from_plane(None).unwrap(),
        library: &c.parts,
    };
    render(&stage, &[], &decals, &look, seed).unwrap().0
}

/// The largest corner distance (px) between two detections of a tag.
fn corner_diff(a: &workcell::vision::TagDetection, b: &workcell::vision::TagDetection) -> f64 {
    (0..4)
        .map(|k| (a.corners_px[k][0] - b.corners_px[k][0]).hypot(a.corners_px[k][1] - b.corners_px[k][1]))
        .fold(0.0, f64::max)
}

/// Compares a two-pass detector against the whole-image one on `img`: (tags the rule guarantees,
/// of those missed, tags found by both, the worst corner difference, the worst over guaranteed
/// tags). Every tag the two-pass search reports must be one the whole-image search found.
fn two_pass_against_whole(
    img: &workcell::vision::GreyImage,
    whole: &mut TagDetector,
    two_pass: &mut TagDetector,
    coarse: f32,
) -> (usize, usize, usize, f64, f64) {
    let all = whole.detect(img).unwrap();
    let found = two_pass.detect(img).unwrap();
    let near = |a: &workcell::vision::TagDetection, b: &workcell::vision::TagDetection| {
        a.id == b.id && (a.center_px[0] - b.center_px[0]).hypot(a.center_px[1] - b.center_px[1]) < 2.0
    };
    for f in &found {
        assert!(
            all.iter().any(|a| near(a, f)),
            "tag {} at {:?}: not in the whole image's",
            f.id,
            f.center_px
        );
    }
    let need_px = 8.0 * f64::from(coarse) * workcell::config::COARSE_MIN_CELL_PX;
    let (mut guaranteed, mut missed, mut matched, mut worst, mut worst_guaranteed) =
        (0, 0, 0, 0.0f64, 0.0f64);
    for a in &all {
        let side = (0..4)
            .map(|k| {
                let (p, q) = (a.corners_px[k], a.corners_px[(k + 1) % 4]);
                (p[0] - q[0]).hypot(p[1] - q[1])
            })
            .fold(f64::INFINITY, f64::min);
        let got = found.iter().find(|f| near(a, f));
        if side >= need_px {
            guaranteed += 1;
            missed += usize::from(got.is_none());
        }
        if let Some(f) = got {
            matched += 1;
            let d = corner_diff(a, f);
            if d > 1e-3 {
                println!("tag {} ({side:.1} px) at {:?}: {d:.2e} px", a.id, a.center_px);
            }
            worst = worst.max(d);
            if side >= need_px {
                worst_guaranteed = worst_guaranteed.max(d);
            }
        }
    }
    (guaranteed, missed, matched, worst, worst_guaranteed)
}

#[test]
fn the_two_pass_search_finds_the_whole_images_tags_at_the_same_corners() {
    // Rendered sets of both polarities (white paper on a dark table, and on a light textured one),
    // tag sizes 20–45 mm (34–95 px), eight tags an image, the demo camera; fine pass at decimate 2
    // with the library's default quad contrast (the settings), coarse passes at 4 and 6.
    // Every tag large enough for the coarse pass by the rule `auto` uses (cells ≥ 1.5 coarse px)
    // is found, at the whole image's corners to float rounding (full-height columns on the tile
    // grid); every other tag found (a smaller one inside a column) within 0.05 px — the worst, a
    // 36 px tag on the noisy dark table, is 0.049 px off: near the detector's limit a column's edge
    // can change how the tag's broken white border connects.
    let c = cell();
    let fine = DetectorConfig {
        decimate: 2.0,
        ..DetectorConfig::default()
    };
    let mut whole = TagDetector::new(&fine).unwrap();
    let mut report = Vec::new();
    let (mut guaranteed, mut matched, mut worst, mut worst_g) = (0, 0, 0.0f64, 0.0f64);
    for coarse in [4.0f32, 6.0] {
        let mut two_pass = TagDetector::new(&DetectorConfig {
            coarse_decimate: Some(coarse),
            ..fine.clone()
        })
        .unwrap();
        for light in [false, true] {
            for (k, size) in [0.02, 0.03, 0.045].into_iter().enumerate() {
                let img = tag_scene(&c, light, size, 8, 100 + k as u64 + 10 * u64::from(light));
                let (g, missed, m, w, wg) = two_pass_against_whole(&img, &mut whole, &mut two_pass, coarse);
                assert_eq!(
                    missed, 0,
                    "coarse {coarse}, light {light}, {size} m: {missed} of {g} guaranteed tags missed"
                );
                guaranteed += g;
                matched += m;
                worst = worst.max(w);
                worst_g = worst_g.max(wg);
                report.push(format!(
                    "D{coarse} light={light} {size}: {g} guaranteed, {m} found"
                ));
            }
        }
    }
    println!(
        "{}\nguaranteed {guaranteed}, found {matched}, worst corner difference {worst:.2e} px (guaranteed tags {worst_g:.2e})",
        report.join("\n")
    );
    // 45 mm tags pass the rule at both decimations, 30 mm at 4 (48 tags): the test is not vacuous.
    assert!(guaranteed >= 40, "only {guaranteed} guaranteed tags");
    assert!(
        worst_g <= 1e-3,
        "guaranteed tags' corners {worst_g} px from the whole image's"
    );
    assert!(worst <= 0.05, "corners {worst} px from the whole image's");
}

#[test]
fn the_two_pass_search_on_the_reference_photos() {
    // The published photos (tags of 10–40 px, decimate 1 as the library's own tests): a coarse pass
    // at 2 finds every tag the rule guarantees (≥ 24 px), and every tag found is within 0.05 px of
    // the whole image's corners. Measured worst 0.049 px (a 16 px tag), 0.044 px for a 26 px one:
    // in these dense mosaics of tags at the detector's limit, how a tag's thin white border
    // connects to its neighbours depends on the column's edges (and changes chaotically with the
    // margin), so the photos are not exact to float rounding as the renders are.
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("images/reference/apriltag_photos");
    let mut photos: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "jpg"))
        .collect();
    photos.sort();
    assert_eq!(photos.len(), 3);
    let fine = DetectorConfig::default();
    let mut whole = TagDetector::new(&fine).unwrap();
    let mut two_pass = TagDetector::new(&DetectorConfig {
        coarse_decimate: Some(2.0),
        ..fine.clone()
    })
    .unwrap();
    let (mut guaranteed, mut worst, mut worst_g) = (0, 0.0f64, 0.0f64);
    for p in &photos {
        let img = workcell::vision::decode_grey(&std::fs::read(p).unwrap()).unwrap();
        let (g, missed, m, w, wg) = two_pass_against_whole(&img, &mut whole, &mut two_pass, 2.0);
        println!("{}: {g} guaranteed, {m} found, worst {w:.2e} px", p.display());
        assert_eq!(
            missed,
            0,
            "{}: {missed} of {g} guaranteed tags missed",
            p.display()
        );
        guaranteed += g;
        worst = worst.max(w);
        worst_g = worst_g.max(wg);
    }
    println!("worst {worst:.2e} px, over tags the rule guarantees {worst_g:.2e} px");
    assert!(guaranteed >= 10, "only {guaranteed} guaranteed tags");
    assert!(worst <= 0.05, "corners {worst} px from the whole image's");
}

#[test]
fn auto_search_follows_the_cells_geometry() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("calibration/cells");
    let demo = std::fs::read_to_string(root.join("demo.toml")).unwrap();
    // Checked as a sibling of the demo cell (its references resolve from there); nothing written.
    let load = |edit: &dyn Fn(String) -> String| {
        Cell::check_text(
            &edit(demo.clone()),
            &root.join("(test).toml"),
            root.parent().unwrap(),
        )
    };
    let tags_40mm = |t: String| {
        let t = t
            .replace("decimate = 1.0", "decimate = 2.0")
            .replace("default_size_m = 0.05", "default_size_m = 0.04")
            .replace("sizes = { \"3\" = 0.03, \"5\" = 0.02 }", "sizes = {}")
            .replace("search = \"foreground\"", "search = \"auto\"");
        // No 30 mm bundle.
        let a = t.find("[[tags.bundles]]").unwrap();
        let b = a + t[a..].find("\n]\n").unwrap() + 3;
        format!("{}{}", &t[..a], &t[b..])
    };
    let c = load(&tags_40mm).unwrap();
    // The coarse decimation is the smallest projected tag's side over 8 cells × 1.5 px.
    let side =
        workcell::config::smallest_tag_px(&c.camera, &c.camera_from_plane(None).unwrap(), 0.04).unwrap();
    let want = (side / 8.0 / workcell::config::COARSE_MIN_CELL_PX).floor() as f32;
    assert!(want >= 4.0, "{side} px");
    assert_eq!(
        c.tags.search,
        workcell::config::TagSearch::Candidates,
        "{}",
        c.tags.search_note
    );
    assert_eq!(c.tags.detector.coarse_decimate, Some(want));
    // The demo's 20 mm tag is too small for a coarse pass twice as coarse as decimate 2.
    let c = load(&|t: String| tags_40mm(t).replace("sizes = {}", "sizes = { \"5\" = 0.02 }")).unwrap();
    assert_eq!(
        c.tags.search,
        workcell::config::TagSearch::Image,
        "{}",
        c.tags.search_note
    );
    assert!(c.tags.search_note.contains("20 mm"), "{}", c.tags.search_note);
    // Unknown sizes, or tags not on the plane: the whole image.
    let c = load(&|t: String| tags_40mm(t).replace("default_size_m = 0.04", "")).unwrap();
    assert_eq!(c.tags.search, workcell::config::TagSearch::Image);
    let c = load(&|t: String| tags_40mm(t).replace("on_plane = true", "on_plane = false")).unwrap();
    assert_eq!(c.tags.search, workcell::config::TagSearch::Image);
    // A coarse decimation only with `candidates`.
    let Err(e) =
        load(&|t: String| tags_40mm(t).replace("decimate = 2.0", "decimate = 2.0\ncoarse_decimate = 4.0"))
    else {
        panic!("a coarse decimation with search = \"auto\" loaded");
    };
    assert!(e.to_string().contains("tags.coarse_decimate"), "{e}");
}

// Tests of the library's internal helpers (moved from its `#[cfg(test)]` modules, so the library is
// built once for the suite, not a second time as its own unit-test binary).

mod family_units {
    use workcell::vision::TagFamily;

    #[test]
    fn printed_scale_and_cells_match_the_c_families() {
        for f in TagFamily::ALL {
            let (_, total, border) = workcell::vision::tags::tag_image(f, 0).unwrap();
            assert_eq!(f.printed_scale(), f64::from(total) / f64::from(border), "{f}");
            assert_eq!(f.cells_across().unwrap(), border, "{f}");
        }
    }
}

/// The C library makes a new thread pool whenever a detector's thread count changes, and the
/// service changes it per request (idle cores are lent). With the library's original pool, four
/// detectors swinging between 1 and 4 threads on a small image crashed the process (a worker called
/// a task from freed memory) within about a second; see `vendor/apriltag/VENDORED.md`. Every
/// detection must also be the one its thread count gives on a quiet machine.
#[test]
fn thread_count_swings_under_load_give_the_same_tags() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let full =
        workcell::vision::decode_grey(&std::fs::read(root.join("images/demo/scene_1_0000.png")).unwrap())
            .unwrap();
    let mut det = TagDetector::new(&DetectorConfig::default()).unwrap();
    let first = det.detect(&full).unwrap()[0].clone();
    let centre = first
        .corners_px
        .iter()
        .fold([0.0, 0.0], |a, c| [a[0] + c[0] / 4.0, a[1] + c[1] / 4.0]);
    let side = 120usize;
    let (x0, y0) = (centre[0] as usize - side / 2, centre[1] as usize - side / 2);
    let mut img = workcell::vision::GreyImage::new(side, side, 0);
    for y in 0..side {
        img.data[y * side..(y + 1) * side].copy_from_slice(&full.data[(y0 + y) * full.width + x0..][..side]);
    }
    let key = |d: &[workcell::vision::TagDetection]| -> Vec<(usize, Vec<[f64; 2]>)> {
        d.iter().map(|t| (t.id, t.corners_px.to_vec())).collect()
    };
    let reference: Vec<_> = (1..=4u8)
        .map(|n| {
            det.use_threads(n);
            key(&det.detect(&img).unwrap())
        })
        .collect();
    assert_eq!(reference[0].len(), 1, "the crop holds one tag");
    assert_eq!(reference[0][0].0, first.id);
    let workers: Vec<_> = (0..4usize)
        .map(|w| {
            let (img, reference) = (img.clone(), reference.clone());
            std::thread::spawn(move || {
                let mut det = TagDetector::new(&DetectorConfig::default()).unwrap();
                for i in 0..1000 {
                    let n = (i + w) % 4;
                    det.use_threads(n as u8 + 1);
                    assert_eq!(
                        key(&det.detect(&img).unwrap()),
                        reference[n],
                        "worker {w}, detection {i}, {} threads",
                        n + 1
                    );
                }
            })
        })
        .collect();
    for w in workers {
        w.join().unwrap();
    }
}
