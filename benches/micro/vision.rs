//! Vision at 1280×720: threshold + components + features for 20 blobs, and the full analysis
//! (with plane back-projection and recognition).
use criterion::{black_box, criterion_group, Criterion};
use std::path::Path;
use workcell::config::Cell;
use workcell::sim::render::{random_placements, render, Look, Rng, Stage};
use workcell::vision::{blobs::find_blobs, threshold};

fn benches(c: &mut Criterion) {
    let cell =
        Cell::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("calibration/cells/demo.toml")).unwrap();
    let mut rng = Rng::new(5);
    let placements = random_placements(&cell.parts, 20, [0.2, 0.12], 0.004, &mut rng);
    let (img, _) = render(&Stage::of(&cell).unwrap(), &placements, &[], &Look::default(), 5).unwrap();
    let n = find_blobs(
        &threshold::apply(&img, cell.vision.threshold, false).unwrap().0,
        true,
        300,
    )
    .unwrap()
    .len();
    eprintln!("bench scene has {n} blobs ({} placed)", placements.len());
    c.bench_function("vision/threshold_components_features_1280x720", |b| {
        b.iter(|| {
            let (mask, _) = threshold::apply(black_box(&img), cell.vision.threshold, false).unwrap();
            find_blobs(&mask, true, 300).unwrap()
        })
    });
    let demo =
        std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("images/demo/scene_1_0000.png")).unwrap();
    c.bench_function("vision/decode_png_demo_1280x720", |b| {
        b.iter(|| workcell::vision::image::decode_checked(black_box(&demo), 40_000_000).unwrap())
    });
    c.bench_function("vision/analyze_1280x720", |b| {
        let plane = cell.camera_from_plane(None).unwrap();
        b.iter(|| workcell::perception::analyze(&cell, black_box(&img), &plane).unwrap())
    });
    // A light textured table with twelve dark parts (the kind of scene the vs-Python bench calls
    // `cluttered`): the demo cell with `invert`.
    let light = Look {
        plane_grey: 185.0,
        gradient: 15.0,
        texture: 14.0,
        part_contrast: Some(-120.0),
        ..Look::default()
    };
    let mut rng = Rng::new(21);
    let placements_light = random_placements(&cell.parts, 12, [0.15, 0.09], 0.006, &mut rng);
    let (light_img, _) = render(&Stage::of(&cell).unwrap(), &placements_light, &[], &light, 21).unwrap();
    let mut inv =
        Cell::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("calibration/cells/demo.toml")).unwrap();
    inv.vision.invert = true;
    let plane0 = inv.camera_from_plane(None).unwrap();
    c.bench_function("vision/analyze_light_table_12_dark_parts_1280x720", |b| {
        b.iter(|| workcell::perception::analyze(&inv, black_box(&light_img), &plane0).unwrap())
    });
    // Uneven light (±60 grey levels across the image, vignetting, parts 30 levels above the table),
    // 8 parts: the full analysis with each segmentation that handles it.
    let look = Look {
        gradient: 0.0,
        light_gradient: 120.0,
        vignetting: 20.0,
        plane_grey: 85.0,
        part_contrast: Some(30.0),
        ..Look::default()
    };
    let mut rng = Rng::new(9);
    let placements = random_placements(&cell.parts, 8, [0.14, 0.08], 0.01, &mut rng);
    let stage = Stage::of(&cell).unwrap();
    let (uneven, _) = render(&stage, &placements, &[], &look, 9).unwrap();
    let frames: Vec<_> = (0..4)
        .map(|k| render(&stage, &[], &[], &look, 100 + k).unwrap().0)
        .collect();
    let reference = std::sync::Arc::new(threshold::average_frames(&frames).unwrap());
    let plane = cell.camera_from_plane(None).unwrap();
    for (name, method, with_reference) in [
        ("otsu", threshold::Method::Otsu, false),
        ("flatten", threshold::Method::Flatten { radius_px: 64 }, false),
        ("edges", threshold::Method::Edges { radius_px: 64 }, false),
        ("difference", threshold::Method::Difference, true),
    ] {
        let mut c2 =
            Cell::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("calibration/cells/demo.toml")).unwrap();
        c2.vision.threshold = method;
        c2.vision.background = with_reference.then(|| reference.clone());
        let a = workcell::perception::analyze(&c2, &uneven, &plane).unwrap();
        let n = a.parts.iter().filter(|p| p.recognition.part.is_some()).count();
        eprintln!(
            "uneven scene, {name}: {n} of {} parts recognised",
            placements.len()
        );
        c.bench_function(&format!("vision/analyze_uneven_{name}_1280x720"), |b| {
            b.iter(|| workcell::perception::analyze(&c2, black_box(&uneven), &plane).unwrap())
        });
    }
}

criterion_group! {
    name = vision;
    config = Criterion::default().sample_size(20).measurement_time(std::time::Duration::from_secs(3)).warm_up_time(std::time::Duration::from_millis(500));
    targets = benches
}
