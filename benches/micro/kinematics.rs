//! FK, closed-form IK (all branches) and numeric IK per pose.
use criterion::{black_box, criterion_group, Criterion};
use std::path::Path;
use workcell::kinematics::{fk, ik, IkOptions, Robot};

fn robot(name: &str) -> Robot {
    Robot::resolve(
        name,
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("calibration/robots"),
    )
    .unwrap()
}

fn q() -> Vec<f64> {
    [20.0f64, -35.0, 50.0, 40.0, 30.0, 60.0]
        .iter()
        .map(|d| d.to_radians())
        .collect()
}

fn benches(c: &mut Criterion) {
    for name in ["niku6", "puma560", "irb120", "ur5e"] {
        let r = robot(name);
        let q = q();
        c.bench_function(&format!("fk/{name}"), |b| {
            b.iter(|| fk(&r, black_box(&q)).unwrap())
        });
        let t = fk(&r, &q).unwrap();
        let label = if name == "ur5e" {
            "ik_numeric"
        } else {
            "ik_closed_form"
        };
        c.bench_function(&format!("{label}/{name}"), |b| {
            b.iter(|| ik(&r, black_box(&t), &IkOptions::default()).unwrap())
        });
        if name == "puma560" {
            c.bench_function("ik_numeric/puma560", |b| {
                b.iter(|| {
                    ik(
                        &r,
                        black_box(&t),
                        &IkOptions {
                            force_numeric: true,
                            ..Default::default()
                        },
                    )
                    .unwrap()
                })
            });
        }
    }
}

criterion_group! {
    name = kin;
    config = Criterion::default().sample_size(30).measurement_time(std::time::Duration::from_secs(2)).warm_up_time(std::time::Duration::from_millis(500));
    targets = benches
}
