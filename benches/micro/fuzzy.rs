//! The 4-input gripper controller (complete 36-rule table), evaluation and full command.
use criterion::{black_box, criterion_group, Criterion};
use std::path::Path;
use workcell::fuzzy::gripper::{GripInput, Gripper};

fn benches(c: &mut Criterion) {
    let g = Gripper::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("calibration/gripper.toml")).unwrap();
    let x = [0.03, 0.7, 0.3, 0.8];
    c.bench_function("fuzzy/gripper_evaluate", |b| {
        b.iter(|| g.system.evaluate(black_box(&x)).unwrap())
    });
    let input = GripInput {
        width_m: 0.03,
        mass_kg: 0.7,
        fragility: 0.3,
        confidence: 0.8,
    };
    c.bench_function("fuzzy/gripper_command_explained", |b| {
        b.iter(|| g.command(black_box(&input)).unwrap())
    });
}

criterion_group! {
    name = fuzzy;
    config = Criterion::default().sample_size(30).measurement_time(std::time::Duration::from_secs(2)).warm_up_time(std::time::Duration::from_millis(500));
    targets = benches
}
