//! `workcell batch` throughput over the shipped regression set (51 images, demo cell) with 1 and 2
//! jobs: images per second (criterion's throughput) and the 2-job speed-up.
use criterion::{criterion_group, Criterion, Throughput};
use std::sync::atomic::AtomicBool;
use workcell::api::batch;
use workcell::config::Cell;

fn benches(c: &mut Criterion) {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let set = batch::load_set(&root.join("images/regression"), None).unwrap();
    let cell = Cell::load(&set.cell_file).unwrap();
    let stop = AtomicBool::new(false);
    let mut g = c.benchmark_group("batch_regression_set");
    g.sample_size(10);
    g.throughput(Throughput::Elements(set.items.len() as u64));
    for jobs in [1usize, 2] {
        g.bench_function(format!("jobs_{jobs}"), |b| {
            b.iter(|| batch::run(&cell, &set.items, &set.tolerances, jobs, false, &stop, |_| {}).unwrap())
        });
    }
    g.finish();
}

criterion_group!(batch, benches);
