//! Vision at 1280×720: threshold + components + features for 20 blobs, and the full analysis
//! (with plane back-projection and recognition).
use criterion::{black_box, criterion_group, criterion_main, Criterion};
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
    c.bench_function("vision/analyze_1280x720", |b| {
        let plane = cell.camera_from_plane(None).unwrap();
        b.iter(|| workcell::perception::analyze(&cell, black_box(&img), &plane).unwrap())
    });
}

criterion_group! {
    name = vision;
    config = Criterion::default().sample_size(20).measurement_time(std::time::Duration::from_secs(3)).warm_up_time(std::time::Duration::from_millis(500));
    targets = benches
}
criterion_main!(vision);
