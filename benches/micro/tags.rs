//! AprilTag detection + pose against the bare C detector on the same image and settings, at
//! 640×480, 1280×720 and 1920×1080 with 1 and 10 tags.
use criterion::{black_box, criterion_group, Criterion};
use nalgebra::Vector3;
use workcell::geometry::camera::CameraModel;
use workcell::geometry::frames::{rx, Camera, Plane, Transform};
use workcell::geometry::rays::RayMap;
use workcell::parts::PartLibrary;
use workcell::sim::render::{render, Look, Stage, TagPlacement};
use workcell::vision::tags::{self, PoseConfig};
use workcell::vision::{DetectorConfig, TagDetector};

fn benches(c: &mut Criterion) {
    let lib =
        PartLibrary::load(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("calibration/parts.toml"))
            .unwrap();
    for (w, h) in [(640u32, 480u32), (1280, 720), (1920, 1080)] {
        let f = 0.78 * w as f64;
        let cam = CameraModel::new(
            f,
            f,
            w as f64 / 2.0,
            h as f64 / 2.0,
            &[-0.05, 0.01, 0.0, 0.0, 0.0],
            w,
            h,
        )
        .unwrap();
        let rays = RayMap::new(&cam).unwrap();
        let plane = Transform::<Camera, Plane>::from_parts_unchecked(
            rx(std::f64::consts::PI + 0.25),
            Vector3::new(0.0, 0.0, 0.5),
        );
        for n in [1usize, 10] {
            let mut decals = Vec::new();
            for k in 0..n {
                let (col, row) = ((k % 5) as f64, (k / 5) as f64);
                let (x, y) = if n == 1 {
                    (0.0, 0.0)
                } else {
                    (-0.2 + 0.1 * col, -0.05 + 0.1 * row)
                };
                let tag = TagPlacement {
                    id: k as u32,
                    x_m: x,
                    y_m: y,
                    theta_deg: 10.0 * k as f64,
                    size_m: 0.04,
                    height_m: 0.0,
                };
                decals.push(tag.decal(workcell::vision::TagFamily::Tag36h11).unwrap());
            }
            let stage = Stage {
                camera: &cam,
                rays: &rays,
                camera_from_plane: plane,
                library: &lib,
            };
            let (img, _) = render(&stage, &[], &decals, &Look::default(), 1).unwrap();
            let cfg = DetectorConfig::default();
            // Bare C detector, image already in its buffer.
            let mut bare = apriltag::Detector::builder()
                .add_family_bits(apriltag::Family::tag_36h11(), cfg.max_hamming)
                .build()
                .unwrap();
            bare.set_decimation(cfg.decimate);
            bare.set_sigma(cfg.sigma);
            bare.set_refine_edges(cfg.refine_edges);
            bare.set_thread_number(cfg.threads);
            let mut at = apriltag::Image::zeros_with_alignment(img.width, img.height, 96).unwrap();
            let stride = at.stride();
            for r in 0..img.height {
                at.as_slice_mut()[r * stride..r * stride + img.width]
                    .copy_from_slice(&img.data[r * img.width..(r + 1) * img.width]);
            }
            let found = bare.detect(&at).len();
            eprintln!("{w}x{h}, {n} tag(s): bare detector finds {found}");
            c.bench_function(&format!("tags/bare_c_detector/{w}x{h}/{n}"), |b| {
                b.iter(|| bare.detect(black_box(&at)).len())
            });
            let mut ours = TagDetector::new(&cfg).unwrap();
            let pc = PoseConfig {
                corner_sigma_px: Some(0.06),
                plane_normal_camera: None,
            };
            c.bench_function(&format!("tags/detect_and_pose/{w}x{h}/{n}"), |b| {
                b.iter(|| {
                    let dets = ours.detect(black_box(&img)).unwrap();
                    dets.iter()
                        .map(|d| tags::estimate(&cam, d, 0.04, &pc).unwrap().reprojection_px)
                        .sum::<f64>()
                })
            });
        }
    }
}

criterion_group! {
    name = tagbench;
    config = Criterion::default().sample_size(10).measurement_time(std::time::Duration::from_secs(2)).warm_up_time(std::time::Duration::from_millis(300));
    targets = benches
}
