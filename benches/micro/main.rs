//! The criterion benches in one binary (one link instead of five): kinematics, fuzzy inference,
//! vision, AprilTags and batch throughput. `cargo bench --bench micro -- vision/` runs one area
//! (criterion's name filter); `make bench` runs them all and the load generator (`benches/load/`).

mod batch;
mod fuzzy;
mod kinematics;
mod tags;
mod vision;

criterion::criterion_main!(
    kinematics::kin,
    fuzzy::fuzzy,
    vision::vision,
    tags::tagbench,
    batch::batch
);
