//! Camera model: OpenCV YAML files, project ↔ undistort round trips, agreement with OpenCV.

use nalgebra::{Vector2, Vector3};
use opencv::core::{Mat, Point2d, Point3d, TermCriteria, TermCriteria_Type, Vector, CV_64F};
use opencv::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::PathBuf;
use workcell::geometry::camera::{CameraError, CameraModel};

/// Pixel agreement required by the contract.
const PX_TOL: f64 = 1e-6;

fn opencv_left() -> CameraModel {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("images/reference/opencv_chessboard/left_intrinsics.yml");
    CameraModel::load_yaml(&p).unwrap()
}

/// A rational-model camera (k4–k6) at 1280×720.
fn rational() -> CameraModel {
    CameraModel::new(
        910.0,
        905.0,
        641.3,
        359.2,
        &[0.12, -0.25, 8e-4, -5e-4, 0.09, 0.1, -0.2, 0.08],
        1280,
        720,
    )
    .unwrap()
}

#[test]
fn loads_opencv_calibration_file_as_is() {
    let c = opencv_left();
    assert_eq!((c.width_px, c.height_px), (640, 480));
    assert!((c.fx_px - 535.915_733_961_632).abs() < 1e-9 && (c.fy_px - c.fx_px).abs() < 1e-12);
    assert!((c.cx_px - 342.28315473308373).abs() < 1e-9 && (c.cy_px - 235.57082909788173).abs() < 1e-9);
    assert!(
        (c.distortion[0] - -0.266_372_609_096_606_8).abs() < 1e-15
            && (c.distortion[4] - 0.23839153080878486).abs() < 1e-15
    );
    // The shared copy, where present, is the same file.
    let shared = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data/opencv_chessboard/left_intrinsics.yml");
    if shared.is_file() {
        assert_eq!(CameraModel::load_yaml(&shared).unwrap(), c);
    }
}

#[test]
fn written_yaml_reloads_identically() {
    for c in [opencv_left(), rational()] {
        assert_eq!(CameraModel::from_yaml_str(&c.to_yaml(), "mem").unwrap(), c);
    }
}

#[test]
fn corrupt_files_name_file_and_key() {
    let good = opencv_left().to_yaml();
    let cases = [
        (good.replace("image_width", "image_widht"), "image_width"),
        (good.replace("rows: 3", "rows: three"), "camera_matrix"),
        (good[..good.len() / 2].to_string(), "camera_matrix"),
        (good[..good.len() - 10].to_string(), "distortion_coefficients"),
        (good.replace("%YAML:1.0", "hello"), "%YAML"),
        (good.replacen("5.35915", "nan", 1), "camera_matrix"),
    ];
    for (text, key) in cases {
        let e = CameraModel::from_yaml_str(&text, "cams/left.yml").unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains("cams/left.yml") && msg.contains(key),
            "expected {key} in `{msg}`"
        );
    }
    assert!(matches!(
        CameraModel::load_yaml(std::path::Path::new("/nonexistent/cam.yml")),
        Err(CameraError::Io { .. })
    ));
}

#[test]
fn project_undistort_round_trip_across_the_image() {
    for c in [opencv_left(), rational()] {
        let mut worst: f64 = 0.0;
        let step = 8;
        for v in (0..c.height_px).step_by(step) {
            for u in (0..c.width_px).step_by(step) {
                let px = Vector2::new(u as f64, v as f64);
                let ray = c.unproject(px).unwrap();
                let back = c.project(&(ray * 0.7)).unwrap();
                worst = worst.max((back - px).norm());
            }
        }
        assert!(worst < PX_TOL, "worst round-trip error {worst:e} px");
        // And the other way: 3-D point → pixel → ray through the point.
        let p = Vector3::new(0.05, -0.03, 0.5);
        let ray = c.unproject(c.project(&p).unwrap()).unwrap();
        assert!((ray - p.normalize()).norm() < 1e-9);
    }
}

#[test]
fn behind_camera_and_non_finite_are_errors() {
    let c = rational();
    assert!(matches!(
        c.project(&Vector3::new(0.0, 0.0, -1.0)),
        Err(CameraError::BehindCamera { .. })
    ));
    assert!(c.undistort_normalized(Vector2::new(f64::NAN, 1.0)).is_err());
    assert!(CameraModel::new(-1.0, 1.0, 0.0, 0.0, &[], 10, 10).is_err());
    assert!(CameraModel::new(1.0, 1.0, 0.0, 0.0, &[0.1, 0.2, 0.3], 10, 10).is_err());
}

fn k_mat(c: &CameraModel) -> Mat {
    Mat::from_slice_2d(&c.camera_matrix()).unwrap()
}

fn d_mat(c: &CameraModel) -> Mat {
    let n = c.distortion_len();
    Mat::from_slice(&c.distortion[..n]).unwrap().try_clone().unwrap()
}

fn random_points(c: &CameraModel, rng: &mut ChaCha8Rng, n: usize) -> Vec<Vector3<f64>> {
    // Points whose ideal projection falls inside the central 90 % of the image.
    (0..n)
        .map(|_| {
            let x = rng.gen_range(0.05..0.95) * c.width_px as f64;
            let y = rng.gen_range(0.05..0.95) * c.height_px as f64;
            let z = rng.gen_range(0.3..2.0);
            Vector3::new((x - c.cx_px) / c.fx_px * z, (y - c.cy_px) / c.fy_px * z, z)
        })
        .collect()
}

#[test]
fn agrees_with_opencv_project_points() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for c in [opencv_left(), rational()] {
        let pts = random_points(&c, &mut rng, 500);
        let obj: Vector<Point3d> = pts.iter().map(|p| Point3d::new(p.x, p.y, p.z)).collect();
        let zero = Mat::zeros(3, 1, CV_64F).unwrap().to_mat().unwrap();
        let mut img: Vector<Point2d> = Vector::new();
        opencv::calib3d::project_points_def(&obj, &zero, &zero, &k_mat(&c), &d_mat(&c), &mut img).unwrap();
        for (p, q) in pts.iter().zip(img.iter()) {
            let ours = c.project(p).unwrap();
            assert!(
                (ours.x - q.x).abs() < PX_TOL && (ours.y - q.y).abs() < PX_TOL,
                "{ours:?} vs {q:?}"
            );
        }
    }
}

#[test]
fn agrees_with_opencv_undistort_points() {
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    for c in [opencv_left(), rational()] {
        let pts = random_points(&c, &mut rng, 500);
        let distorted: Vec<Vector2<f64>> = pts.iter().map(|p| c.project(p).unwrap()).collect();
        let src: Vector<Point2d> = distorted.iter().map(|d| Point2d::new(d.x, d.y)).collect();
        let mut dst: Vector<Point2d> = Vector::new();
        // OpenCV iterates a fixed point; give it enough iterations to converge fully.
        let crit = TermCriteria::new(
            TermCriteria_Type::COUNT as i32 + TermCriteria_Type::EPS as i32,
            500,
            1e-15,
        )
        .unwrap();
        opencv::calib3d::undistort_points_iter(
            &src,
            &mut dst,
            &k_mat(&c),
            &d_mat(&c),
            &Mat::default(),
            &k_mat(&c),
            crit,
        )
        .unwrap();
        for (d, q) in distorted.iter().zip(dst.iter()) {
            let ours = c.undistort_pixel(*d).unwrap();
            assert!(
                (ours.x - q.x).abs() < PX_TOL && (ours.y - q.y).abs() < PX_TOL,
                "{ours:?} vs {q:?}"
            );
        }
    }
}

// Tests of the library's internal helpers (moved from its `#[cfg(test)]` modules, so the library is
// built once for the suite, not a second time as its own unit-test binary).

mod genicam_units {
    use workcell::testing::{bayer_to_grey, pgm};

    #[test]
    fn a_bayer_mosaic_of_a_flat_colour_is_flat_grey() {
        // RGGB of R = 200, G = 100, B = 40: (R + 2G + B)/4 = 110 everywhere, edges included.
        let (w, h) = (6, 4);
        let raw: Vec<u8> = (0..h)
            .flat_map(|y| {
                (0..w).map(move |x| match (y % 2, x % 2) {
                    (0, 0) => 200,
                    (1, 1) => 40,
                    _ => 100,
                })
            })
            .collect();
        let grey = bayer_to_grey(&raw, w, h);
        // Interior exactly; edges replicate, which mixes phases, so only the interior is exact.
        for y in 1..h - 1 {
            for x in 1..w - 1 {
                assert_eq!(grey[y * w + x], 110, "({x},{y})");
            }
        }
        let p = pgm(&grey, w, h);
        assert!(p.starts_with(b"P5\n6 4\n255\n") && p.len() == 11 + 24);
    }
}
