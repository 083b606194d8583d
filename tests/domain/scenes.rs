//! Rendered scenes with exact ground truth: part position and orientation accuracy on the work plane,
//! and recognition over many noisy images.

use std::path::PathBuf;
use workcell::config::Cell;
use workcell::geometry::frames::{wrap_pi, Camera, Object, Transform};
use workcell::perception::{analyze, Verdict};
use workcell::sim::render::{random_placements, render, Look, Rng, Shadow, Stage};

use crate::support::{demo_cell as cell, pct};

struct Stats {
    pos_mm: Vec<f64>,
    /// The same parts measured on the binary mask's boundary (no sub-pixel refinement).
    pos_binary_mm: Vec<f64>,
    rot_deg: Vec<f64>,
    correct: usize,
    total: usize,
    confident_wrong: usize,
}

fn run(images: usize, seed: u64, vary: bool) -> Stats {
    run_in(&mut cell(), images, seed, false, |look, rng, k| {
        if vary {
            look.blur_sigma_px = rng.range(0.5, 1.2);
            look.gradient = rng.range(-40.0, 40.0);
            look.plane_grey = rng.range(40.0, 90.0);
            look.jpeg_quality = if k % 3 == 0 { 85 } else { 0 };
        }
    })
}

/// Renders `images` random scenes of `c` (each look set by `vary`) and measures every true part.
/// With `reference`, each image gets a reference of its empty table first (the mean of four frames
/// of it under the same light, as `workcell calibrate background` makes one).
fn run_in(
    c: &mut Cell,
    images: usize,
    seed: u64,
    reference: bool,
    mut vary: impl FnMut(&mut Look, &mut Rng, usize),
) -> Stats {
    let mut rng = Rng::new(seed);
    let mut st = Stats {
        pos_mm: vec![],
        pos_binary_mm: vec![],
        rot_deg: vec![],
        correct: 0,
        total: 0,
        confident_wrong: 0,
    };
    for k in 0..images {
        let placements = random_placements(&c.parts, 4, [0.14, 0.08], 0.01, &mut rng);
        let mut look = Look::default();
        vary(&mut look, &mut rng, k);
        if reference {
            let frames: Vec<_> = (0..4)
                .map(|f| {
                    render(
                        &Stage::of(c).unwrap(),
                        &[],
                        &[],
                        &look,
                        7_000_000 + seed * 1000 + k as u64 * 10 + f,
                    )
                    .unwrap()
                    .0
                })
                .collect();
            let mean = workcell::vision::threshold::average_frames(&frames).unwrap();
            c.vision.background = Some(std::sync::Arc::new(mean));
        }
        let (img, truth) = render(
            &Stage::of(c).unwrap(),
            &placements,
            &[],
            &look,
            seed * 1000 + k as u64,
        )
        .unwrap();
        // A frame the threshold turns into noise is refused: its parts count as missed.
        let a = match analyze(c, &img, &c.camera_from_plane(None).unwrap()) {
            Ok(a) => a,
            Err(_) => {
                st.total += truth.parts.len();
                continue;
            }
        };
        for t in &truth.parts {
            st.total += 1;
            // The found part whose pixel centroid is nearest the truth.
            let Some(f) = a.parts.iter().min_by(|x, y| {
                let d = |p: &workcell::perception::FoundPart| {
                    (p.centroid_px[0] - t.centroid_px[0]).hypot(p.centroid_px[1] - t.centroid_px[1])
                };
                d(x).total_cmp(&d(y))
            }) else {
                continue;
            };
            let name = f.recognition.part.clone().unwrap_or_default();
            if name == t.part {
                st.correct += 1;
            } else if f.recognition.confidence >= 0.9 {
                st.confident_wrong += 1;
            }
            if name != t.part {
                if std::env::var("SCENES_DEBUG").is_ok() {
                    let v = &a.verdicts[f.blob];
                    eprintln!(
                        "image {k}: {} at {:?} → {:?} {:?} (seg {})",
                        t.part, t.centroid_px, v.verdict, v.reason, a.segmentation
                    );
                }
                continue;
            }
            let truth_t = Transform::<Camera, Object>::from_rows(&t.camera_from_object).unwrap();
            let got = f.camera_from_object.unwrap();
            st.pos_mm
                .push((got.translation() - truth_t.translation()).norm() * 1e3);
            let part = c.parts.get(&t.part).unwrap();
            let cfp = c.camera_from_plane(None).unwrap();
            let binary =
                workcell::perception::measure(&c.camera, &cfp, &a.blobs[f.blob], part.thickness_m).unwrap();
            let at = workcell::perception::camera_from_object(&cfp, binary.centroid_m, 0.0, part.thickness_m);
            st.pos_binary_mm
                .push((at.translation() - truth_t.translation()).norm() * 1e3);
            if part.direction_defined {
                st.rot_deg.push(
                    wrap_pi(f.plane_angle_rad - t.theta_deg.to_radians())
                        .abs()
                        .to_degrees(),
                );
            } else if part.axis_defined {
                // Symmetric part: the axis is measured, its sign is a convention.
                let d = wrap_pi(f.plane_angle_rad - t.theta_deg.to_radians()).abs();
                st.rot_deg.push(d.min(std::f64::consts::PI - d).to_degrees());
            }
        }
    }
    st
}

#[test]
fn part_pose_accuracy_on_rendered_scenes() {
    // 1280×720, parts ≈ 0.5 m away, noise σ = 2 grey levels, blur 0.7 px.
    let mut st = run(40, 11, false);
    let (p50, p95) = (pct(&mut st.pos_mm, 0.5), pct(&mut st.pos_mm, 0.95));
    let (r50, r95) = (pct(&mut st.rot_deg, 0.5), pct(&mut st.rot_deg, 0.95));
    eprintln!(
        "position mm: median {p50:.3} p95 {p95:.3}; rotation deg: median {r50:.3} p95 {r95:.3}; n = {}",
        st.pos_mm.len()
    );
    assert!(p50 <= 0.5 && p95 <= 1.0, "position median {p50} p95 {p95} mm");
    assert!(r50 <= 0.5 && r95 <= 1.0, "rotation median {r50} p95 {r95} deg");
}

#[test]
fn recognition_over_varied_scenes() {
    // ≥ 200 images, 5 part types, noise, blur, lighting and JPEG variation.
    let st = run(200, 23, true);
    let rate = st.correct as f64 / st.total as f64;
    eprintln!(
        "recognition {}/{} = {:.4}, confidently wrong {}",
        st.correct, st.total, rate, st.confident_wrong
    );
    assert!(rate >= 0.99, "recognition rate {rate}");
    assert_eq!(st.confident_wrong, 0);
}

#[test]
fn decals_are_drawn_at_their_pose() {
    use workcell::sim::render::Decal;
    use workcell::vision::{blobs::find_blobs, threshold, GreyImage};
    let c = cell();
    let decal = Decal {
        image: GreyImage::new(8, 4, 250),
        x_m: 0.01,
        y_m: -0.02,
        theta_deg: 30.0,
        size_m: [0.04, 0.02],
        height_m: 0.0,
    };
    let look = Look {
        noise_sigma: 0.0,
        ..Look::default()
    };
    let (img, _) = render(&Stage::of(&c).unwrap(), &[], &[decal], &look, 1).unwrap();
    let (mask, _) = threshold::apply(&img, threshold::Method::Otsu, false).unwrap();
    let blobs = find_blobs(&mask, true, 50).unwrap();
    assert_eq!(blobs.len(), 1);
    let r = workcell::perception::measure(&c.camera, &c.camera_from_plane(None).unwrap(), &blobs[0], 0.0)
        .unwrap();
    assert!(
        (r.centroid_m[0] - 0.01).abs() < 3e-4 && (r.centroid_m[1] + 0.02).abs() < 3e-4,
        "{:?}",
        r.centroid_m
    );
    assert!(
        (r.moments.m00 - 0.04 * 0.02).abs() < 0.03 * 0.0008,
        "area {}",
        r.moments.m00
    );
    let d = wrap_pi(r.angle_rad - 30f64.to_radians()).abs();
    assert!(
        d.min(std::f64::consts::PI - d).to_degrees() < 0.3,
        "angle {}",
        r.angle_rad.to_degrees()
    );
}

#[test]
fn uneven_light_and_low_contrast_parts_with_the_auto_threshold() {
    // Light over everything changing ±60 grey levels across the image, vignetting, parts only 25–40
    // grey levels above the table: the demo's global Otsu loses parts; `auto` flattens the light.
    // Every third image also has a soft shadow band (a robot arm) losing 25–30 % of the light, its
    // parts then 36–45 grey levels above the table outside it and still ≥ 25 inside it.
    let scene = |look: &mut Look, rng: &mut Rng, k: usize| {
        look.gradient = 0.0;
        look.light_gradient = if k.is_multiple_of(2) { 120.0 } else { -120.0 };
        look.vignetting = rng.range(0.0, 30.0);
        look.plane_grey = rng.range(70.0, 100.0);
        look.part_contrast = Some(rng.range(25.0, 40.0));
        if k % 3 == 1 {
            look.part_contrast = Some(rng.range(36.0, 45.0));
            look.shadow = Some(Shadow {
                depth: rng.range(0.25, 0.3),
                center_px: [rng.range(400.0, 880.0), rng.range(250.0, 470.0)],
                angle_deg: rng.range(0.0, 180.0),
                width_px: rng.range(150.0, 250.0),
                softness_px: rng.range(40.0, 80.0),
            });
        }
    };
    use workcell::vision::threshold::Method;
    let mut c = cell();
    let otsu = run_in(&mut c, 24, 41, false, scene);
    eprintln!("otsu: {}/{} recognised", otsu.correct, otsu.total);
    assert!(
        otsu.correct < otsu.total,
        "the scenes must defeat a global threshold"
    );
    // `auto` (which flattens here), `edges`, and `auto` with a reference of the empty table (which
    // then segments by difference).
    for (name, method, reference) in [
        ("auto", Method::Auto { radius_px: 64 }, false),
        ("edges", Method::Edges { radius_px: 64 }, false),
        ("auto + reference", Method::Auto { radius_px: 64 }, true),
    ] {
        c.vision.threshold = method;
        c.vision.background = None;
        let mut st = run_in(&mut c, 24, 41, reference, scene);
        let (p50, pmax) = (pct(&mut st.pos_mm, 0.5), pct(&mut st.pos_mm, 1.0));
        let (b50, bmax) = (pct(&mut st.pos_binary_mm, 0.5), pct(&mut st.pos_binary_mm, 1.0));
        let rmax = pct(&mut st.rot_deg, 1.0);
        eprintln!(
            "{name}: {}/{}, position median {p50:.3} max {pmax:.3} mm (binary boundary: median {b50:.3} max {bmax:.3} mm), rotation max {rmax:.3}°",
            st.correct, st.total
        );
        // The sub-pixel boundary is what makes the position independent of the level.
        assert!(p50 < b50, "{name}: refined median {p50} mm, binary {b50} mm");
        assert_eq!(st.correct, st.total, "{name}: every part found and recognised");
        assert_eq!(st.confident_wrong, 0, "{name}");
        assert!(
            p50 <= 0.1 && pmax <= 0.3,
            "{name}: position median {p50} max {pmax} mm"
        );
        assert!(rmax <= 0.3, "{name}: rotation max {rmax}°");
    }
}

#[test]
fn touching_parts_never_give_a_confident_wrong_pose() {
    // Pairs that touch or nearly touch (their silhouettes merge into one blob): two washers, two plates
    // side by side and end to end, a washer against a plate, a bar against a bracket. Every part the
    // analysis recognises must be a true part of that class at its true place; a merged blob may be
    // refused, never recognised as something it is not.
    use workcell::sim::render::Placement;
    let p = |part: &str, x: f64, y: f64, th: f64| Placement {
        part: part.into(),
        x_m: x,
        y_m: y,
        theta_deg: th,
    };
    let scenes = [
        vec![p("washer", -0.015, 0.0, 0.0), p("washer", 0.015, 0.0, 0.0)],
        vec![p("plate", 0.0, -0.015, 0.0), p("plate", 0.0, 0.015, 0.0)],
        vec![p("plate", -0.03, 0.0, 0.0), p("plate", 0.03, 0.0, 0.0)],
        vec![p("washer", -0.045, 0.0, 0.0), p("plate", 0.0, 0.0, 0.0)],
        vec![p("slotted_bar", 0.0, 0.0, 0.0), p("bracket", -0.035, 0.0125, 0.0)],
        vec![p("wedge", -0.03, 0.0, 0.0), p("wedge", 0.03, 0.0, 180.0)],
    ];
    let c = cell();
    let (mut refused, mut split) = (0, 0);
    for (k, placements) in scenes.iter().enumerate() {
        let look = Look::default();
        let (img, truth) = render(&Stage::of(&c).unwrap(), placements, &[], &look, 900 + k as u64).unwrap();
        let a = analyze(&c, &img, &c.camera_from_plane(None).unwrap()).unwrap();
        let recognised: Vec<_> = a.parts.iter().filter(|f| f.recognition.part.is_some()).collect();
        refused += truth.parts.len().saturating_sub(recognised.len());
        split += recognised.iter().filter(|f| f.touching).count();
        for f in recognised {
            let name = f.recognition.part.as_deref().unwrap();
            let got = f.camera_from_object.unwrap();
            let near = truth.parts.iter().any(|t| {
                let want = Transform::<Camera, Object>::from_rows(&t.camera_from_object).unwrap();
                t.part == name && (got.translation() - want.translation()).norm() <= 1e-3
            });
            assert!(
                near,
                "scene {k}: recognised {name} (confidence {:.3}) at {:?}, which is no true {name}",
                f.recognition.confidence,
                got.translation()
            );
        }
        // Whatever was not recognised is reported as touching parts (the documented refusal), not
        // as an unknown shape.
        for (i, v) in a.verdicts.iter().enumerate() {
            assert!(
                matches!(v.verdict, Verdict::Part | Verdict::Split | Verdict::Touching),
                "scene {k}: blob {i} is {:?}: {:?}",
                v.verdict,
                v.reason
            );
        }
    }
    assert!(split >= 2, "two washers touching are split and recognised");
    eprintln!("touching pairs: {split} of 12 parts split and recognised, {refused} refused as touching, none at a wrong pose");
}

#[test]
fn a_pick_among_touching_parts_is_refused_with_its_status() {
    // Two plates side by side are one convex blob (no neck to split at): asking for a plate answers
    // TOUCHING_PARTS, with no joint target; a lone wedge beside them is still picked.
    use workcell::pick::{plan_pick, PickRequest, Status, Target};
    use workcell::sim::render::Placement;
    use workcell::vision::TagDetector;
    let p = |part: &str, x: f64, y: f64| Placement {
        part: part.into(),
        x_m: x,
        y_m: y,
        theta_deg: 0.0,
    };
    let c = cell();
    let mut det = TagDetector::new(&c.tags.detector).unwrap();
    let placements = [
        p("plate", 0.0, -0.015),
        p("plate", 0.0, 0.015),
        p("wedge", 0.09, 0.0),
    ];
    let (img, _) = render(&Stage::of(&c).unwrap(), &placements, &[], &Look::default(), 77).unwrap();
    let mut ask = |target: Option<Target>| {
        plan_pick(
            &c,
            &mut det,
            &img,
            &PickRequest {
                current: None,
                target,
            },
        )
        .unwrap()
    };
    let plate = ask(Some(Target::Part("plate".into())));
    assert_eq!(plate.status, Status::TouchingParts);
    assert!(plate.grasp.is_none());
    let t = plate.target.unwrap();
    assert_eq!((t.name.as_str(), t.status), ("plate", Status::TouchingParts));
    let any = ask(None);
    assert_eq!(any.status, Status::Ok);
    assert_eq!(any.target.unwrap().name, "wedge");
    assert!(any
        .alternatives
        .iter()
        .any(|a| a.name == "plate" && a.status == Status::TouchingParts));
    // Nothing but the touching plates: the status says why nothing was picked.
    let (img, _) = render(
        &Stage::of(&c).unwrap(),
        &placements[..2],
        &[],
        &Look::default(),
        78,
    )
    .unwrap();
    let plan = plan_pick(&c, &mut det, &img, &PickRequest::default()).unwrap();
    assert_eq!(plan.status, Status::TouchingParts);
}

#[test]
fn touching_washers_at_any_angle_are_split_at_their_true_poses() {
    // Two washers (30 mm) 30–31 mm apart, the pair turned 0–157.5° in 22.5° steps: the closer ones'
    // silhouettes merge at a neck, which the distance-transform watershed splits; the farther ones
    // stay apart. Every washer is recognised, at its true place.
    use workcell::sim::render::Placement;
    let c = cell();
    let (mut split, mut found, mut total) = (0, 0, 0);
    for k in 0..8 {
        let a = (22.5 * k as f64).to_radians();
        let half = 0.5 * (0.030 + 0.00015 * k as f64);
        let placements = [
            Placement {
                part: "washer".into(),
                x_m: -half * a.cos(),
                y_m: -half * a.sin(),
                theta_deg: 0.0,
            },
            Placement {
                part: "washer".into(),
                x_m: half * a.cos(),
                y_m: half * a.sin(),
                theta_deg: 0.0,
            },
        ];
        let (img, truth) = render(
            &Stage::of(&c).unwrap(),
            &placements,
            &[],
            &Look::default(),
            950 + k,
        )
        .unwrap();
        let a = analyze(&c, &img, &c.camera_from_plane(None).unwrap()).unwrap();
        total += 2;
        for f in a.parts.iter().filter(|f| f.recognition.part.is_some()) {
            let got = f.camera_from_object.unwrap();
            let err_mm = truth
                .parts
                .iter()
                .map(|t| {
                    let want = Transform::<Camera, Object>::from_rows(&t.camera_from_object).unwrap();
                    (got.translation() - want.translation()).norm() * 1e3
                })
                .fold(f64::INFINITY, f64::min);
            assert!(
                err_mm <= 0.5,
                "pair {k}: a washer {err_mm:.3} mm from the nearest true one"
            );
            found += 1;
            if f.touching {
                split += 1;
            }
        }
    }
    eprintln!("touching washers: {found} of {total} recognised, {split} of them split from a merged blob");
    assert_eq!(found, total);
    assert!(split >= 8, "{split} split");
}

#[test]
fn tags_and_parts_in_parallel_give_the_one_thread_answer() {
    // A request with a thread to spare detects tags on one and analyses parts on the other, then
    // re-examines only the blobs the tags' squares change: the answer must be the one-thread answer.
    // Light textured table, dark parts (`invert`), four 40 mm tags on white paper (their black
    // squares are foreground blobs: verdict `tag`, never parts); and the demo's dark table with the
    // tags' paper as foreground. Whole-image search and the two-pass search both; one image per
    // kind has two touching washers (split).
    use workcell::config::TagSearch;
    use workcell::sim::render::TagPlacement;
    let mut rng = Rng::new(61);
    let mut compared = 0;
    for (light, search) in [
        (true, TagSearch::Image),
        (true, TagSearch::Candidates),
        (false, TagSearch::Image),
    ] {
        let mut c = cell();
        c.vision.invert = light;
        c.tags.search = search;
        c.tags.detector.decimate = 2.0;
        c.tags.detector.min_white_black_diff = 5;
        c.tags.detector.coarse_decimate = (search == TagSearch::Candidates).then_some(4.0);
        c.tags.default_size_m = Some(0.04);
        c.tags.sizes.clear();
        let mut one = workcell::vision::TagDetector::new(&c.tags.detector).unwrap();
        let mut two = workcell::vision::TagDetector::new(&c.tags.detector).unwrap();
        two.lend_threads(1);
        assert_eq!((one.threads(), two.threads()), (1, 2));
        let plane = c.camera_from_plane(None).unwrap();
        for k in 0..3 {
            // The third image has two washers touching (split into two parts) beside a plate.
            let placements = if k == 2 {
                let p = |part: &str, x: f64, y: f64| workcell::sim::render::Placement {
                    part: part.into(),
                    x_m: x,
                    y_m: y,
                    theta_deg: 0.0,
                };
                vec![
                    p("washer", -0.02, 0.0),
                    p("washer", 0.0105, 0.0),
                    p("plate", 0.06, 0.03),
                ]
            } else {
                random_placements(&c.parts, 4, [0.09, 0.05], 0.01, &mut rng)
            };
            let decals: Vec<_> = [(-0.15, 0.085), (0.15, 0.085), (-0.15, -0.095), (0.15, -0.095)]
                .iter()
                .enumerate()
                .map(|(i, &(x, y))| {
                    TagPlacement {
                        id: i as u32,
                        x_m: x,
                        y_m: y,
                        theta_deg: 20.0 * i as f64 + 7.0 * k as f64,
                        size_m: 0.04,
                        height_m: 0.0,
                    }
                    .decal(workcell::vision::TagFamily::Tag36h11)
                    .unwrap()
                })
                .collect();
            let look = if light {
                Look {
                    plane_grey: 185.0,
                    gradient: 15.0,
                    texture: 8.0,
                    part_contrast: Some(-120.0),
                    supersample: 2,
                    ..Look::default()
                }
            } else {
                Look {
                    supersample: 2,
                    ..Look::default()
                }
            };
            let (img, _) = render(&Stage::of(&c).unwrap(), &placements, &decals, &look, 900 + k).unwrap();
            let a = workcell::perception::locate(&c, &mut one, &img, &plane).unwrap();
            let b = workcell::perception::locate(&c, &mut two, &img, &plane).unwrap();
            let answer = |l: &workcell::perception::Located| {
                format!("{:?} {:?} {:?} {:?}", l.tags, l.bundles, l.parts, l.warnings)
            };
            assert_eq!(answer(&a), answer(&b), "light {light}, {search:?}, image {k}");
            assert_eq!(a.tags.len(), 4, "light {light}, {search:?}, image {k}");
            // The tags' squares are not parts: every part found is a placed one, recognised.
            assert_eq!(
                a.parts.len(),
                placements.len(),
                "light {light}, image {k}: {:?}",
                a.warnings
            );
            assert!(
                a.parts.iter().all(|p| p.recognition.part.is_some()),
                "{:?}",
                a.warnings
            );
            compared += 1;
        }
    }
    assert_eq!(compared, 9);
}

/// Renders `SCENES` one-part scenes with `file`'s calibration (the truth) and plans each with
/// `DRAWS` cells whose intrinsics, mounting, plane (and, with a capture pose, joint readings) are
/// drawn from the σ the files state. Returns the fraction of picks whose TCP error lies within ±2σ
/// on base x, y, z, the RMS of error / σ, and the number of picks.
fn sigma_coverage(file: &str, capture_deg: Option<[f64; 6]>, seed: u64) -> ([f64; 3], f64, usize) {
    use workcell::config::{Mounting, WorkPlane};
    use workcell::geometry::frames::{matrix_from_rotvec, Base, Grasp};
    use workcell::pick::{plan_pick, PickRequest, Status};
    use workcell::sim::render::Placement;
    use workcell::vision::TagDetector;
    const SCENES: u64 = 40;
    const DRAWS: u64 = 6;
    let load = || Cell::load(&PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(file)).unwrap();
    let truth_cell = load();
    let q_true: Option<Vec<f64>> = capture_deg.map(|q| q.iter().map(|d| d.to_radians()).collect());
    let u = truth_cell.uncertainty.clone();
    let (sig_k, mount, plane) = (
        u.intrinsics_sigma.expect("the demo camera states its σ"),
        u.mounting.expect("the demo mounting states its covariance"),
        u.plane.expect("the demo plane states its covariance"),
    );
    let joint_sigma = truth_cell.robot.as_ref().unwrap().joint_sigma.clone();
    let right = |rot: &nalgebra::Matrix3<f64>, w: [f64; 3]| rot * matrix_from_rotvec(w).unwrap();
    let base_from_camera = truth_cell.base_from_camera(q_true.as_deref()).unwrap();
    let mut det = TagDetector::new(&truth_cell.tags.detector).unwrap();
    let mut rng = Rng::new(seed);
    let (mut within, mut n) = ([0usize; 3], 0usize);
    let mut ratios = vec![];
    for k in 0..SCENES {
        let name = ["washer", "bracket", "plate", "wedge", "slotted_bar"][k as usize % 5];
        let placement = Placement {
            part: name.into(),
            x_m: rng.range(-0.1, 0.1),
            y_m: rng.range(-0.06, 0.06),
            theta_deg: rng.range(-170.0, 170.0),
        };
        let stage = Stage::at(&truth_cell, q_true.as_deref()).unwrap();
        let (img, truth) = render(&stage, &[placement], &[], &Look::default(), seed * 1000 + k).unwrap();
        let camera_from_object =
            Transform::<Camera, Object>::from_rows(&truth.parts[0].camera_from_object).unwrap();
        let grasp = truth_cell.parts.get(name).unwrap().grasps[0].object_from_grasp;
        let truth_tcp: Transform<Base, Grasp> = base_from_camera * camera_from_object * grasp;
        for _ in 0..DRAWS {
            let mut c = load();
            let cam = &mut c.camera;
            cam.fx_px += sig_k[0] * rng.normal();
            cam.fy_px += sig_k[1] * rng.normal();
            cam.cx_px += sig_k[2] * rng.normal();
            cam.cy_px += sig_k[3] * rng.normal();
            for (i, d) in cam.distortion.iter_mut().enumerate() {
                *d += sig_k[4 + i] * rng.normal();
            }
            let m = mount.cholesky().expect("positive definite").l()
                * nalgebra::Vector6::from_fn(|_, _| rng.normal());
            let (w, v) = ([m[0], m[1], m[2]], nalgebra::Vector3::new(m[3], m[4], m[5]));
            let rc = c.robot.as_mut().unwrap();
            rc.mounting = match rc.mounting {
                Mounting::EyeToHand { base_from_camera: t } => Mounting::EyeToHand {
                    base_from_camera: Transform::from_parts_unchecked(
                        right(t.rotation(), w),
                        t.translation() + v,
                    ),
                },
                Mounting::EyeInHand {
                    flange_from_camera: t,
                } => Mounting::EyeInHand {
                    flange_from_camera: Transform::from_parts_unchecked(
                        right(t.rotation(), w),
                        t.translation() + v,
                    ),
                },
            };
            let p = plane.cholesky().unwrap().l()
                * nalgebra::Vector3::new(rng.normal(), rng.normal(), rng.normal());
            let moved: Transform<workcell::geometry::frames::Plane, workcell::geometry::frames::Plane> =
                Transform::from_parts_unchecked(
                    matrix_from_rotvec([p[0], p[1], 0.0]).unwrap(),
                    nalgebra::Vector3::new(0.0, 0.0, p[2]),
                );
            c.plane = match c.plane {
                WorkPlane::InCamera(t) => WorkPlane::InCamera(t * moved),
                WorkPlane::InBase(t) => WorkPlane::InBase(t * moved),
                WorkPlane::Unset => panic!("the demo cells have a plane"),
            };
            // The joint readings at capture are off by their σ.
            let current = q_true.as_ref().map(|q| {
                q.iter()
                    .zip(&joint_sigma)
                    .map(|(v, s)| v + s * rng.normal())
                    .collect()
            });
            let plan = plan_pick(
                &c,
                &mut det,
                &img,
                &PickRequest {
                    current,
                    target: None,
                },
            )
            .unwrap();
            let (Status::Ok, Some(f), Some(b)) = (plan.status, &plan.frames, &plan.budget) else {
                continue;
            };
            let e = truth_tcp.translation() - f.base_from_tcp_grasp.translation();
            let cov = b.total();
            for a in 0..3 {
                if e[a].abs() <= 2.0 * cov[(a + 3, a + 3)].sqrt() {
                    within[a] += 1;
                }
            }
            ratios.push(e.norm() / b.total_term().position_sigma_m());
            n += 1;
        }
    }
    assert!(
        n as u64 >= SCENES * DRAWS * 9 / 10,
        "{file}: only {n} picks planned"
    );
    let rms = (ratios.iter().map(|r| r * r).sum::<f64>() / ratios.len() as f64).sqrt();
    (within.map(|w| w as f64 / n as f64), rms, n)
}

/// Issue 20: a pick's σ covers its real error when the calibrations are wrong by what they state.
/// Over 240 picks per mounting (40 scenes × 6 drawn calibrations, fixed seeds) the TCP's error along
/// each base axis lies within ±2σ of the answer's total covariance in 90–98 % of picks (95.4 % for an
/// exact σ): eye-to-hand (mounting and plane in the camera) and eye-in-hand (flange mounting, plane
/// in the base, joint readings at capture).
#[test]
fn pick_sigma_covers_the_hand_position_under_perturbed_calibrations() {
    for (file, capture, seed) in [
        ("calibration/cells/demo.toml", None, 2020),
        (
            "calibration/cells/demo_eye_in_hand.toml",
            Some([0.0, 10.0, -20.0, 0.0, 60.0, 0.0]),
            2021,
        ),
    ] {
        let (frac, rms, n) = sigma_coverage(file, capture, seed);
        eprintln!("{file}: pick σ coverage at 2σ over {n} picks (x y z): {frac:.3?}; RMS error / σ {rms:.3}");
        for (a, f) in frac.iter().enumerate() {
            assert!(
                (0.90..=0.98).contains(f),
                "{file}: axis {a}: {f:.3} of picks within 2σ"
            );
        }
    }
}
