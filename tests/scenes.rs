//! Rendered scenes with exact ground truth: part position and orientation accuracy on the work plane,
//! and recognition over many noisy images.

use std::path::PathBuf;
use workcell::config::Cell;
use workcell::geometry::frames::{wrap_pi, Camera, Object, Transform};
use workcell::perception::analyze;
use workcell::sim::render::{random_placements, render, Look, Rng, Stage};

fn cell() -> Cell {
    Cell::load(&PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("calibration/cells/demo.toml")).unwrap()
}

fn pct(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * p).round() as usize]
}

struct Stats {
    pos_mm: Vec<f64>,
    rot_deg: Vec<f64>,
    correct: usize,
    total: usize,
    confident_wrong: usize,
}

fn run(images: usize, seed: u64, vary: bool) -> Stats {
    run_in(&cell(), images, seed, |look, rng, k| {
        if vary {
            look.blur_sigma_px = rng.range(0.5, 1.2);
            look.gradient = rng.range(-40.0, 40.0);
            look.plane_grey = rng.range(40.0, 90.0);
            look.jpeg_quality = if k % 3 == 0 { 85 } else { 0 };
        }
    })
}

/// Renders `images` random scenes of `c` (each look set by `vary`) and measures every true part.
fn run_in(c: &Cell, images: usize, seed: u64, mut vary: impl FnMut(&mut Look, &mut Rng, usize)) -> Stats {
    let mut rng = Rng::new(seed);
    let mut st = Stats {
        pos_mm: vec![],
        rot_deg: vec![],
        correct: 0,
        total: 0,
        confident_wrong: 0,
    };
    for k in 0..images {
        let placements = random_placements(&c.parts, 4, [0.14, 0.08], 0.01, &mut rng);
        let mut look = Look::default();
        vary(&mut look, &mut rng, k);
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
                continue;
            }
            let truth_t = Transform::<Camera, Object>::from_rows(&t.camera_from_object).unwrap();
            let got = f.camera_from_object.unwrap();
            st.pos_mm
                .push((got.translation() - truth_t.translation()).norm() * 1e3);
            let part = c.parts.get(&t.part).unwrap();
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
    let scene = |look: &mut Look, rng: &mut Rng, k: usize| {
        look.gradient = 0.0;
        look.light_gradient = if k.is_multiple_of(2) { 120.0 } else { -120.0 };
        look.vignetting = rng.range(0.0, 30.0);
        look.plane_grey = rng.range(70.0, 100.0);
        look.part_contrast = Some(rng.range(25.0, 40.0));
    };
    let mut c = cell();
    let otsu = run_in(&c, 16, 41, scene);
    c.vision.threshold = workcell::vision::threshold::Method::Auto { radius_px: 64 };
    let mut auto = run_in(&c, 16, 41, scene);
    let (p50, pmax) = (pct(&mut auto.pos_mm, 0.5), pct(&mut auto.pos_mm, 1.0));
    let rmax = pct(&mut auto.rot_deg, 1.0);
    eprintln!(
        "otsu: {}/{} recognised; auto: {}/{}, position median {p50:.3} max {pmax:.3} mm, rotation max {rmax:.3}°",
        otsu.correct, otsu.total, auto.correct, auto.total
    );
    assert!(
        otsu.correct < otsu.total,
        "the scenes must defeat a global threshold"
    );
    assert_eq!(auto.correct, auto.total, "every part found and recognised");
    assert_eq!(auto.confident_wrong, 0);
    assert!(p50 <= 0.1 && pmax <= 0.3, "position median {p50} max {pmax} mm");
    assert!(rmax <= 0.3, "rotation max {rmax}°");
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
    let mut refused = 0;
    for (k, placements) in scenes.iter().enumerate() {
        let look = Look::default();
        let (img, truth) = render(&Stage::of(&c).unwrap(), placements, &[], &look, 900 + k as u64).unwrap();
        let a = analyze(&c, &img, &c.camera_from_plane(None).unwrap()).unwrap();
        let recognised: Vec<_> = a.parts.iter().filter(|f| f.recognition.part.is_some()).collect();
        refused += truth.parts.len().saturating_sub(recognised.len());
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
    }
    eprintln!("touching pairs: {refused} of 12 parts refused, none at a wrong pose");
}
