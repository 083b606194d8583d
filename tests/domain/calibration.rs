//! Calibration: OpenCV's own chessboard samples, rendered boards with known intrinsics, hand-eye on
//! synthetic samples in both modes, degenerate sets refused, and safe calibration files.

use nalgebra::Vector3;
use workcell::calibrate::camera::{calibrate, Board, Options};
use workcell::calibrate::file::write_camera;
use workcell::calibrate::hand_eye::{self, HandEyeError, Mode, Sample};
use workcell::geometry::camera::CameraModel;
use workcell::geometry::frames::{matrix_from_rotvec, rz, Any, Transform};
use workcell::sim::render::Rng;
use workcell::vision::{decode_grey, GreyImage};

use crate::support::root;
use workcell_test_support::views::render_views;

/// Calibrates rendered views (k3 fixed) and checks the intrinsics against the camera that rendered
/// them: focal lengths within 0.5 %, principal point within 1 px.
fn calibrate_against_truth(
    views: &[(String, workcell::vision::GreyImage)],
    board: &Board,
    truth: &workcell::geometry::camera::CameraModel,
    label: &str,
) -> workcell::calibrate::camera::Calibration {
    let c = calibrate(
        views,
        board,
        &Options {
            fix_k3: true,
            ..Default::default()
        },
    )
    .unwrap();
    let k = c.camera_matrix;
    eprintln!(
        "{label}: fx {} fy {} cx {} cy {} rms {} used {} rejected {:?}",
        k[0][0],
        k[1][1],
        k[0][2],
        k[1][2],
        c.rms_px,
        c.per_view.len(),
        c.rejected
    );
    let (ef, ec) = (
        (k[0][0] / truth.fx_px - 1.0)
            .abs()
            .max((k[1][1] / truth.fy_px - 1.0).abs()),
        (k[0][2] - truth.cx_px).abs().max((k[1][2] - truth.cy_px).abs()),
    );
    eprintln!(
        "{label}: focal length off by {:.4} %, principal point by {ec:.3} px",
        ef * 100.0
    );
    assert!(
        ef <= 0.001,
        "{label}: f off by {:.4} % (at most 0.1 %)",
        ef * 100.0
    );
    assert!(
        ec <= 0.3,
        "{label}: principal point off by {ec:.3} px (at most 0.3 px)"
    );
    c
}

#[test]
fn opencv_chessboard_samples_match_the_published_intrinsics() {
    let dir = root().join("images/reference/opencv_chessboard");
    let mut views = Vec::new();
    for k in [1, 2, 3, 4, 5, 6, 7, 8, 9, 11, 12, 13, 14] {
        let name = format!("left{k:02}.jpg");
        views.push((
            name.clone(),
            decode_grey(&std::fs::read(dir.join(&name)).unwrap()).unwrap(),
        ));
    }
    let board = Board::Chessboard {
        cols: 9,
        rows: 6,
        square_m: 0.025,
    };
    let c = calibrate(
        &views,
        &board,
        &Options {
            fix_aspect_ratio: true,
            ..Default::default()
        },
    )
    .unwrap();
    let k = c.camera_matrix;
    eprintln!(
        "fx {} fy {} cx {} cy {} rms {} rejected {:?}",
        k[0][0], k[1][1], k[0][2], k[1][2], c.rms_px, c.rejected
    );
    assert!((k[0][0] - 535.916).abs() <= 1.0 && (k[1][1] - 535.916).abs() <= 1.0);
    assert!((k[0][2] - 342.283).abs() <= 1.0 && (k[1][2] - 235.571).abs() <= 1.0);
    assert!(c.rms_px < 0.5);
    assert_eq!(c.std_dev.len(), 9);
    assert!(c.coverage > 0.3);
    // Odd views among them are rejected with their reasons, not fatal, and change nothing: a 5×5
    // image (OpenCV's detector asserted on it), a view of another size, a blank view.
    let mut odd = views.clone();
    odd.insert(0, ("tiny.png".into(), GreyImage::new(5, 5, 128)));
    odd.push(("small.png".into(), GreyImage::new(320, 240, 90)));
    odd.push(("blank.png".into(), GreyImage::new(640, 480, 200)));
    let d = calibrate(
        &odd,
        &board,
        &Options {
            fix_aspect_ratio: true,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(d.camera_matrix, c.camera_matrix);
    let why = |n: &str| {
        d.rejected
            .iter()
            .find(|r| r.name == n)
            .map(|r| r.reason.clone())
            .unwrap()
    };
    assert_eq!(why("tiny.png"), "5×5, the other views are 640×480");
    assert_eq!(why("small.png"), "320×240, the other views are 640×480");
    assert_eq!(why("blank.png"), "chessboard 9×6 not found");
    // More views than one solve takes (the solve is cubic in their number): the 40 most diverse
    // are solved — here every distinct one — and the rest are listed as not needed.
    let many: Vec<(String, GreyImage)> = (0..45)
        .map(|k| (format!("{k:02}_{}", views[k % 13].0), views[k % 13].1.clone()))
        .collect();
    let m = calibrate(
        &many,
        &board,
        &Options {
            fix_aspect_ratio: true,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(m.per_view.len(), workcell::calibrate::camera::MAX_SOLVED_VIEWS);
    assert_eq!(m.distinct_views, 13, "every distinct pose kept");
    assert_eq!(
        m.rejected
            .iter()
            .filter(|r| r.reason.starts_with("not needed"))
            .count(),
        5
    );
    assert!(
        (m.camera_matrix[0][0] - 535.916).abs() <= 1.0,
        "{:?}",
        m.camera_matrix
    );
    // Views all too small: rejected each with the reason, and TOO_FEW_VIEWS carries them.
    let tiny: Vec<(String, GreyImage)> = (0..4)
        .map(|k| (format!("t{k}"), GreyImage::new(12, 9, 0)))
        .collect();
    match calibrate(&tiny, &board, &Options::default()) {
        Err(workcell::calibrate::camera::CalibError::TooFewViews {
            found: 0, rejected, ..
        }) => {
            assert_eq!(rejected.len(), 4);
            assert!(rejected[0].reason.contains("too small"), "{rejected:?}");
        }
        other => panic!("{other:?}"),
    }
}

fn chessboard_image(cols: usize, rows: usize, px: usize) -> GreyImage {
    // (cols + 1) × (rows + 1) squares with a one-square white margin.
    let (w, h) = ((cols + 3) * px, (rows + 3) * px);
    let mut img = GreyImage::new(w, h, 235);
    for y in 0..h {
        for x in 0..w {
            let (sx, sy) = (x / px, y / px);
            if (1..=cols + 1).contains(&sx) && (1..=rows + 1).contains(&sy) && (sx + sy) % 2 == 0 {
                img.set(x, y, 20);
            }
        }
    }
    img
}

#[test]
fn rendered_chessboard_views_recover_known_intrinsics() {
    let (cols, rows, sq) = (9usize, 6usize, 0.03);
    let board_img = chessboard_image(cols, rows, 40);
    let side = [(cols + 3) as f64 * sq, (rows + 3) as f64 * sq];
    let (views, planes, truth) = render_views(&board_img, side, 16, 12);
    let board = Board::Chessboard {
        cols: cols as u32,
        rows: rows as u32,
        square_m: sq,
    };
    let c = calibrate_against_truth(&views, &board, &truth, "rendered chessboard");
    eprintln!(
        "rendered chessboard: σ of fx fy cx cy k1 k2 p1 p2 k3 = {:?}",
        c.std_dev.iter().map(|v| format!("{v:.2e}")).collect::<Vec<_>>()
    );
    assert!(
        (c.distortion[0] - truth.distortion[0]).abs() < 0.02,
        "k1 {}",
        c.distortion[0]
    );
    // Calibration RMS against the corner noise in the images: each detected corner against the nearest
    // exact projection of an inner corner (order-free, since a chessboard's corner order can start at
    // either end).
    let (mut sum, mut cnt) = (0.0, 0usize);
    for ((_, img), plane) in views.iter().zip(&planes) {
        let Ok((_, px)) = workcell::calibrate::camera::find_points(img, &board).unwrap() else {
            continue;
        };
        let truth_px: Vec<[f64; 2]> = (0..rows)
            .flat_map(|r| (0..cols).map(move |c| (r, c)))
            .map(|(r, c)| {
                let x = -side[0] / 2.0 + (2 + c) as f64 * sq;
                let y = side[1] / 2.0 - (2 + r) as f64 * sq;
                let q = truth
                    .project(&plane.transform_point(&Vector3::new(x, y, 0.0)))
                    .unwrap();
                [q.x, q.y]
            })
            .collect();
        for p in &px {
            let d2 = truth_px
                .iter()
                .map(|q| (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2))
                .fold(f64::INFINITY, f64::min);
            sum += d2;
            cnt += 1;
        }
    }
    let corner_rms = (sum / cnt as f64).sqrt();
    eprintln!(
        "chessboard corner noise RMS {corner_rms:.4} px vs calibration RMS {:.4} px",
        c.rms_px
    );
    assert!(
        (c.rms_px / corner_rms - 1.0).abs() <= 0.2,
        "calibration RMS {} vs corner noise {}",
        c.rms_px,
        corner_rms
    );
}

fn pose(rng: &mut Rng, trans: f64, rot: f64) -> Transform<Any, Any> {
    let r = matrix_from_rotvec([rng.range(-rot, rot), rng.range(-rot, rot), rng.range(-rot, rot)]).unwrap();
    Transform::from_parts_unchecked(
        r,
        Vector3::new(
            rng.range(-trans, trans),
            rng.range(-trans, trans),
            rng.range(-trans, trans),
        ),
    )
}

fn noisy(rng: &mut Rng, t: &Transform<Any, Any>, mm: f64, deg: f64) -> Transform<Any, Any> {
    let s = deg.to_radians();
    let d = matrix_from_rotvec([rng.normal() * s, rng.normal() * s, rng.normal() * s]).unwrap();
    let dp = Vector3::new(rng.normal(), rng.normal(), rng.normal()) * (mm * 1e-3);
    Transform::from_parts_unchecked(d * t.rotation(), t.translation() + dp)
}

const NOISE_MM: f64 = 0.5;
const NOISE_DEG: f64 = 0.05;

fn synthetic(mode: Mode, n: usize, seed: u64) -> (Vec<Sample>, Transform<Any, Any>) {
    let mut rng = Rng::new(seed);
    let x = pose(&mut rng, 0.1, 0.8); // the unknown
    let fixed = pose(&mut rng, 0.3, 0.8); // base_from_target (in hand) or flange_from_target (to hand)
    let mut out = Vec::new();
    for _ in 0..n {
        let mut robot = pose(&mut rng, 0.3, 0.7);
        robot = Transform::from_parts_unchecked(
            *robot.rotation(),
            robot.translation() + Vector3::new(0.4, 0.0, 0.4),
        );
        let cam_from_target = match mode {
            Mode::EyeInHand => x.inverse() * robot.inverse() * fixed,
            Mode::EyeToHand => x.inverse() * robot * fixed,
        };
        out.push(Sample {
            base_from_flange: noisy(&mut rng, &robot, NOISE_MM, NOISE_DEG),
            camera_from_target: noisy(&mut rng, &cam_from_target, NOISE_MM, NOISE_DEG),
            sigma: None,
            points: None,
        });
    }
    (out, x)
}

#[test]
fn hand_eye_both_modes_within_tolerance() {
    for mode in [Mode::EyeInHand, Mode::EyeToHand] {
        let (samples, x) = synthetic(mode, 25, if mode == Mode::EyeInHand { 1 } else { 2 });
        let he = hand_eye::calibrate(mode, &samples).unwrap();
        let got = he.transform;
        let (dp, dr) = got.distance_to(&x);
        eprintln!(
            "{mode:?}: {} error {:.3} mm {:.4}°, methods disagree {:.3} mm {:.4}°, expected {:.3} mm",
            he.method,
            dp * 1e3,
            dr.to_degrees(),
            he.disagreement_mm,
            he.disagreement_deg,
            he.expected_error_mm
        );
        assert!(
            dp * 1e3 <= 1.0 && dr.to_degrees() <= 0.1,
            "{mode:?}: {dp} m {dr} rad"
        );
        assert!(he.methods.len() >= 5, "{} methods", he.methods.len());
        assert_eq!(he.per_sample.len(), 25);
    }
}

/// A set as the issue describes it: an exact robot, 0.5 mm / 0.05° per-axis noise on the target
/// poses only.
fn synthetic_exact_robot(mode: Mode, n: usize, seed: u64) -> (Vec<Sample>, Transform<Any, Any>) {
    let mut rng = Rng::new(seed);
    let x = pose(&mut rng, 0.1, 0.8);
    let fixed = pose(&mut rng, 0.3, 0.8);
    let samples = (0..n)
        .map(|_| {
            let p = pose(&mut rng, 0.3, 0.7);
            let robot =
                Transform::from_parts_unchecked(*p.rotation(), p.translation() + Vector3::new(0.4, 0.0, 0.4));
            let cam_from_target = match mode {
                Mode::EyeInHand => x.inverse() * robot.inverse() * fixed,
                Mode::EyeToHand => x.inverse() * robot * fixed,
            };
            Sample {
                base_from_flange: robot,
                camera_from_target: noisy(&mut rng, &cam_from_target, NOISE_MM, NOISE_DEG),
                sigma: None,
                points: None,
            }
        })
        .collect();
    (samples, x)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Issue 20: the reported hand-eye σ is honest. Over 300 fixed-seed trials (both modes), each of the
/// six error components of X lies within ±2σ of its reported covariance in 90–98 % of trials (95.4 %
/// for a right σ), and the joint refinement's median error is no worse than the best closed-form
/// method's.
#[test]
fn hand_eye_sigma_covers_the_true_error_and_the_refinement_is_no_worse() {
    use workcell::calibrate::hand_eye_ml::error_of;
    const TRIALS: u64 = 300;
    let mut within = [0usize; 6];
    let (mut refined_mm, mut closed_mm, mut expected_mm, mut real_mm) = (vec![], vec![], vec![], vec![]);
    let mut closed_deg = vec![];
    let mut refined_deg = vec![];
    for seed in 0..TRIALS {
        let mode = if seed % 2 == 0 {
            Mode::EyeInHand
        } else {
            Mode::EyeToHand
        };
        let (samples, truth) = synthetic_exact_robot(mode, 25, 1000 + seed);
        let he = hand_eye::calibrate(mode, &samples).unwrap();
        assert_eq!(he.method, "joint_ml", "seed {seed}: the refinement did not run");
        let r = he.refined.as_ref().unwrap();
        let e = error_of(&he.transform, &truth);
        for k in 0..6 {
            if e[k].abs() <= 2.0 * r.cov_x[(k, k)].sqrt() {
                within[k] += 1;
            }
        }
        let closed = he
            .methods
            .iter()
            .find(|m| m.method == he.closed_form_method)
            .unwrap();
        let (dp, dr) = he.transform.distance_to(&truth);
        let (cp, cr) = closed.transform.distance_to(&truth);
        refined_mm.push(dp * 1e3);
        refined_deg.push(dr.to_degrees());
        closed_mm.push(cp * 1e3);
        closed_deg.push(cr.to_degrees());
        expected_mm.push(he.expected_error_mm);
        real_mm.push(dp * 1e3);
        assert!(he.methods.iter().any(|m| m.method == "joint_ml") && he.methods.len() >= 6);
    }
    let frac: Vec<f64> = within.iter().map(|&w| w as f64 / TRIALS as f64).collect();
    let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
    eprintln!(
        "hand-eye coverage at 2σ (ωx ωy ωz vx vy vz): {frac:.3?}; median error refined {:.3} mm {:.4}° vs closed-form {:.3} mm {:.4}°; \
         RMS error {:.3} mm vs RMS expected {:.3} mm",
        median(refined_mm.clone()),
        median(refined_deg.clone()),
        median(closed_mm.clone()),
        median(closed_deg.clone()),
        rms(&real_mm),
        rms(&expected_mm)
    );
    for (k, f) in frac.iter().enumerate() {
        assert!(
            (0.90..=0.98).contains(f),
            "component {k}: {f:.3} of trials within 2σ"
        );
    }
    assert!(median(refined_mm.clone()) <= median(closed_mm) * 1.0001);
    assert!(median(refined_deg) <= median(closed_deg) * 1.0001);
    let ratio = rms(&real_mm) / rms(&expected_mm);
    assert!((0.8..=1.25).contains(&ratio), "real / expected error {ratio:.3}");
}

/// Issue 20, image points: samples that carry the target's points are refined on their
/// reprojection error through the camera model. 150 fixed-seed eye-in-hand sets (25 views of a 5×4
/// grid of points 30 mm apart, 0.3 px pixel noise; the poses given to the closed-form methods are
/// the true ones with 0.5 mm / 0.05° noise): the estimated pixel σ is the true one within 10 %, and
/// each of X's six error components lies within ±2σ in 90–98 % of the sets.
#[test]
fn hand_eye_on_image_points_covers_the_true_error() {
    use workcell::calibrate::hand_eye_ml::{error_of, Points};
    use workcell::geometry::frames::rx;
    const TRIALS: u64 = 150;
    const PX: f64 = 0.3;
    let camera = CameraModel::new(1000.0, 1000.0, 640.0, 360.0, &[], 1280, 720).unwrap();
    let grid: Vec<Vector3<f64>> = (0..5)
        .flat_map(|i| {
            (0..4).map(move |j| Vector3::new((i as f64 - 2.0) * 0.03, (j as f64 - 1.5) * 0.03, 0.0))
        })
        .collect();
    let mut within = [0usize; 6];
    let mut px_ratio = vec![];
    for seed in 0..TRIALS {
        let mut rng = Rng::new(5000 + seed);
        let x = pose(&mut rng, 0.1, 0.8);
        let y = pose(&mut rng, 0.3, 0.8);
        let samples: Vec<Sample> = (0..25)
            .map(|_| {
                let r = rx(std::f64::consts::PI)
                    * matrix_from_rotvec([rng.range(-0.4, 0.4), rng.range(-0.4, 0.4), rng.range(-1.0, 1.0)])
                        .unwrap();
                let ctt = Transform::<Any, Any>::from_parts_unchecked(
                    r,
                    Vector3::new(
                        rng.range(-0.05, 0.05),
                        rng.range(-0.04, 0.04),
                        rng.range(0.35, 0.5),
                    ),
                );
                let base_from_flange = y * ctt.inverse() * x.inverse();
                let image_px = grid
                    .iter()
                    .map(|p| {
                        let q = camera.project(&ctt.transform_point(p)).unwrap();
                        nalgebra::Vector2::new(q.x + PX * rng.normal(), q.y + PX * rng.normal())
                    })
                    .collect();
                Sample {
                    base_from_flange,
                    camera_from_target: noisy(&mut rng, &ctt, NOISE_MM, NOISE_DEG),
                    sigma: None,
                    points: Some(std::sync::Arc::new(Points {
                        target_m: grid.clone(),
                        image_px,
                    })),
                }
            })
            .collect();
        let he = hand_eye::calibrate_with(Mode::EyeInHand, &samples, Some(&camera)).unwrap();
        let r = he.refined.as_ref().unwrap();
        assert_eq!(r.on_points, 25);
        px_ratio.push(r.sigma_px.unwrap() / PX);
        let e = error_of(&he.transform, &x);
        for k in 0..6 {
            if e[k].abs() <= 2.0 * r.cov_x[(k, k)].sqrt() {
                within[k] += 1;
            }
        }
    }
    let frac: Vec<f64> = within.iter().map(|&w| w as f64 / TRIALS as f64).collect();
    let (lo, hi) = px_ratio
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), &v| (a.min(v), b.max(v)));
    eprintln!(
        "hand-eye on image points: coverage at 2σ {frac:.3?}; estimated / true pixel σ {lo:.3}–{hi:.3}"
    );
    assert!(lo > 0.9 && hi < 1.1, "pixel σ ratio {lo}–{hi}");
    for (k, f) in frac.iter().enumerate() {
        assert!(
            (0.90..=0.98).contains(f),
            "component {k}: {f:.3} of sets within 2σ"
        );
    }
}

/// Samples that state their σ are weighted by it and the covariance is not rescaled: a stated σ
/// twice the real noise doubles the reported σ and shows as a reduced χ² of ≈ 1/4.
#[test]
fn hand_eye_with_stated_sigma_uses_it() {
    let (mut samples, _) = synthetic_exact_robot(Mode::EyeInHand, 25, 77);
    let free = hand_eye::calibrate(Mode::EyeInHand, &samples).unwrap();
    for s in &mut samples {
        s.sigma = Some((2.0 * NOISE_DEG.to_radians(), 2.0 * NOISE_MM * 1e-3));
    }
    let stated = hand_eye::calibrate(Mode::EyeInHand, &samples).unwrap();
    let (f, s) = (free.refined.unwrap(), stated.refined.unwrap());
    assert!(!s.sigma_estimated && f.sigma_estimated);
    assert!(
        (0.15..=0.4).contains(&s.reduced_chi2),
        "reduced χ² {}",
        s.reduced_chi2
    );
    let ratio = s.cov_x[(3, 3)].sqrt() / f.cov_x[(3, 3)].sqrt();
    assert!((1.6..=2.5).contains(&ratio), "σ ratio {ratio}");
}

#[test]
fn degenerate_hand_eye_sets_are_refused_with_codes() {
    let (samples, _) = synthetic(Mode::EyeInHand, 10, 3);
    assert_eq!(
        hand_eye::calibrate(Mode::EyeInHand, &samples[..2])
            .unwrap_err()
            .code(),
        "TOO_FEW_SAMPLES"
    );
    // Pure translations.
    let mut rng = Rng::new(4);
    let fixed_r = *samples[0].base_from_flange.rotation();
    let pure: Vec<Sample> = (0..6)
        .map(|_| Sample {
            base_from_flange: Transform::from_parts_unchecked(
                fixed_r,
                Vector3::new(rng.range(0.2, 0.5), rng.range(-0.2, 0.2), rng.range(0.2, 0.5)),
            ),
            camera_from_target: samples[0].camera_from_target,
            sigma: None,
            points: None,
        })
        .collect();
    assert!(matches!(
        hand_eye::calibrate(Mode::EyeInHand, &pure),
        Err(HandEyeError::PureTranslation { .. })
    ));
    // One rotation axis (the flange only turns about its z).
    let single: Vec<Sample> = (0..6)
        .map(|k| Sample {
            base_from_flange: Transform::from_parts_unchecked(
                rz(0.3 * k as f64),
                Vector3::new(0.3 + 0.01 * k as f64, 0.0, 0.4),
            ),
            camera_from_target: samples[0].camera_from_target,
            sigma: None,
            points: None,
        })
        .collect();
    assert_eq!(
        hand_eye::calibrate(Mode::EyeInHand, &single).unwrap_err().code(),
        "SINGLE_ROTATION_AXIS"
    );
}

#[test]
fn calibration_files_are_written_safely() {
    let dir = std::env::temp_dir().join(format!("workcell_calib_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("cam.yml");
    let a = CameraModel::new(900.0, 900.0, 640.0, 360.0, &[0.1, 0.0, 0.0, 0.0, 0.0], 1280, 720).unwrap();
    let b = CameraModel::new(901.0, 901.0, 641.0, 361.0, &[0.1, 0.0, 0.0, 0.0, 0.0], 1280, 720).unwrap();
    write_camera(&path, &a, 0.30, false).unwrap();
    // A worse calibration does not replace a better one unless forced.
    let e = write_camera(&path, &b, 0.40, false).unwrap_err();
    assert!(e.to_string().contains("better calibration"));
    assert_eq!(CameraModel::load_yaml(&path).unwrap(), a);
    write_camera(&path, &b, 0.40, true).unwrap();
    assert_eq!(CameraModel::load_yaml(&path).unwrap(), b);
    // With σ: the file still loads as the same camera, and the σ reads back for the picks' budget.
    let sigma = [0.3, 0.3, 0.4, 0.3, 1e-3, 3e-3, 1e-4, 1e-4, 0.0];
    let with_sigma = dir.join("cam_sigma.yml");
    workcell::calibrate::file::write_camera_with_sigma(&with_sigma, &b, 0.40, &sigma, true).unwrap();
    assert_eq!(CameraModel::load_yaml(&with_sigma).unwrap(), b);
    let text = std::fs::read_to_string(&with_sigma).unwrap();
    let back = workcell::config::uncertainty::intrinsics_sigma(&text, "cam_sigma.yml")
        .unwrap()
        .unwrap();
    assert_eq!(&back[..9], &sigma[..]);
    assert_eq!(&back[9..], &[0.0; 3]);
    let kept = workcell::calibrate::file::versions(&path).unwrap();
    assert_eq!(kept.len(), 1);
    assert!(
        kept[0].name.starts_with("cam.") && kept[0].name.ends_with(".yml"),
        "{kept:?}"
    );
    assert_eq!(
        CameraModel::load_yaml(&kept[0].path).unwrap(),
        a,
        "previous file kept as a version"
    );
    // A write interrupted by a crash leaves its own half-written temporary file (`.NAME.PID.N.tmp`)
    // and the current file intact; the next write uses a name of its own, and the leftover is no
    // version.
    let text = std::fs::read_to_string(&path).unwrap();
    let stale = dir.join(".cam.yml.999999.0.tmp");
    std::fs::write(&stale, &text[..text.len() / 2]).unwrap();
    assert_eq!(CameraModel::load_yaml(&path).unwrap(), b);
    write_camera(&path, &a, 0.10, true).unwrap();
    assert_eq!(CameraModel::load_yaml(&path).unwrap(), a);
    assert_eq!(std::fs::read_to_string(&stale).unwrap(), text[..text.len() / 2]);
    let kept = workcell::calibrate::file::versions(&path).unwrap();
    assert_eq!(kept.len(), 2, "{kept:?}");
    assert_eq!(CameraModel::load_yaml(&kept[0].path).unwrap(), b);
    std::fs::remove_file(&stale).unwrap();
    // A current file that is not a regular file (a FIFO) is refused, not read: the write fails at
    // once and leaves nothing behind.
    let fifo = dir.join("fifo.yml");
    assert!(std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap()
        .success());
    let e = write_camera(&fifo, &a, 0.10, true).unwrap_err().to_string();
    assert!(e.contains("fifo.yml: not a regular file"), "{e}");
    std::fs::remove_file(&fifo).unwrap();
    let temps = std::fs::read_dir(&dir)
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .unwrap()
                .file_name()
                .to_string_lossy()
                .ends_with(".tmp")
        })
        .count();
    assert_eq!(temps, 0);
    // A half-written file is refused on load with the file and key named.
    let text = std::fs::read_to_string(&path).unwrap();
    std::fs::write(dir.join("half.yml"), &text[..text.len() / 2]).unwrap();
    let e = CameraModel::load_yaml(&dir.join("half.yml"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("half.yml") && e.contains("key"), "{e}");
    // Versions: the newest KEEP_VERSIONS, newest first (serials within one second), other files'
    // versions and look-alike names not listed; restore puts one back and keeps the current file.
    std::fs::write(dir.join("cam.x20261215T120000.yml"), "not a version").unwrap();
    std::fs::write(dir.join("other.20261215T120000.yml"), "another file's version").unwrap();
    for k in 0..12 {
        let c = CameraModel::new(900.0 + k as f64, 900.0, 640.0, 360.0, &[0.0; 5], 1280, 720).unwrap();
        write_camera(&path, &c, 0.5, true).unwrap();
    }
    let kept = workcell::calibrate::file::versions(&path).unwrap();
    assert_eq!(kept.len(), workcell::calibrate::file::KEEP_VERSIONS);
    // The newest version holds the camera written just before the last one (fx 910).
    assert_eq!(
        CameraModel::load_yaml(&kept[0].path).unwrap().fx_px,
        910.0,
        "{kept:?}"
    );
    assert_eq!(
        CameraModel::load_yaml(&kept[9].path).unwrap().fx_px,
        901.0,
        "{kept:?}"
    );
    assert!(kept
        .iter()
        .all(|v| v.name.starts_with("cam.2") && v.replaced_utc.ends_with('Z')));
    let oldest = kept[9].name.clone();
    workcell::calibrate::file::restore(&path, &oldest).unwrap();
    assert_eq!(CameraModel::load_yaml(&path).unwrap().fx_px, 901.0);
    let kept = workcell::calibrate::file::versions(&path).unwrap();
    assert_eq!(CameraModel::load_yaml(&kept[0].path).unwrap().fx_px, 911.0);
    assert!(workcell::calibrate::file::restore(&path, "other.20261215T120000.yml").is_err());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn rendered_apriltag_grid_recovers_intrinsics_and_rms_matches_corner_noise() {
    // A 6×4 grid of tag36h11 ids 0–23: 40 mm tags (10 cells of 5 mm incl. white border), 50 mm pitch.
    let (cols, rows, cell_px) = (6usize, 4usize, 6usize);
    let (tag_cells, pitch_cells) = (10usize, 10usize); // total width 10 cells = 50 mm: pitch = total width
    let (w, h) = (
        (cols * pitch_cells + 2) * cell_px,
        (rows * pitch_cells + 2) * cell_px,
    );
    let mut board = GreyImage::new(w, h, 255);
    for id in 0..cols * rows {
        let (tag, _, _) =
            workcell::vision::tags::tag_image(workcell::vision::TagFamily::Tag36h11, id as u32).unwrap();
        let (r, c) = (id / cols, id % cols);
        for y in 0..tag_cells * cell_px {
            for x in 0..tag_cells * cell_px {
                let v = tag.get(x / cell_px, y / cell_px);
                board.set(
                    (1 + c * pitch_cells) * cell_px + x,
                    (1 + r * pitch_cells) * cell_px + y,
                    v,
                );
            }
        }
    }
    let cell_m = 0.005;
    let side = [
        w as f64 / cell_px as f64 * cell_m,
        h as f64 / cell_px as f64 * cell_m,
    ];
    let (views, planes, truth) = render_views(&board, side, 14, 31);
    let grid = Board::AprilGrid {
        cols: cols as u32,
        rows: rows as u32,
        tag_size_m: 8.0 * cell_m,
        pitch_m: pitch_cells as f64 * cell_m,
        family: workcell::vision::TagFamily::Tag36h11,
    };
    let c = calibrate_against_truth(&views, &grid, &truth, "tag grid");
    // The calibration RMS should match the corner noise the images carry: measured against the
    // exact projection of the board points (board frame → plane frame is a flip about x).
    let (mut sum, mut n) = (0.0, 0usize);
    let flip = workcell::geometry::frames::rot_x(std::f64::consts::PI);
    for ((_, img), plane) in views.iter().zip(&planes) {
        let Ok((obj, px)) = workcell::calibrate::camera::find_points(img, &grid).unwrap() else {
            continue;
        };
        // Board origin is the top-left tag centre; in the decal frame it sits at (−W/2 + offset, +H/2 − offset).
        let ox = -side[0] / 2.0 + (1.0 + tag_cells as f64 / 2.0) * cell_m;
        let oy = side[1] / 2.0 - (1.0 + tag_cells as f64 / 2.0) * cell_m;
        for (o, p) in obj.iter().zip(&px) {
            let b = flip.transform_point(&Vector3::new(o[0], o[1], o[2]));
            let pc = plane.transform_point(&Vector3::new(b.x + ox, b.y + oy, b.z));
            let q = truth.project(&pc).unwrap();
            sum += (q.x - p[0]).powi(2) + (q.y - p[1]).powi(2);
            n += 1;
        }
    }
    let corner_rms = (sum / n as f64).sqrt();
    eprintln!(
        "corner noise RMS {corner_rms:.4} px vs calibration RMS {:.4} px",
        c.rms_px
    );
    assert!(
        (c.rms_px / corner_rms - 1.0).abs() <= 0.2,
        "calibration RMS {} vs corner noise {}",
        c.rms_px,
        corner_rms
    );
}

/// Renders `n` views of a printed board (its image from `calibrate::charuco::board_image`), and
/// checks what the chessboard test checks: intrinsics against the truth, and the calibration RMS
/// against the noise of the detected points (each against the exact projection of its board point).
/// `offset` is where the board frame's origin sits on the printed sheet (m, from its top-left corner).
fn board_recovers_intrinsics(board: &Board, n: u64, seed: u64, offset: [f64; 2], label: &str) {
    let (img, side) = workcell::calibrate::charuco::board_image(board, 4000.0, 0.012).unwrap();
    let (views, planes, truth) = render_views(&img, side, n, seed);
    let (mut sum, mut cnt) = (0.0, 0usize);
    for ((_, img), plane) in views.iter().zip(&planes) {
        let Ok((obj, px)) = workcell::calibrate::camera::find_points(img, board).unwrap() else {
            continue;
        };
        for (o, p) in obj.iter().zip(&px) {
            // Sheet (x right, y down from its top-left) → decal/plane frame (x right, y up, centred).
            let x = -side[0] / 2.0 + offset[0] + o[0];
            let y = side[1] / 2.0 - offset[1] - o[1];
            let q = truth
                .project(&plane.transform_point(&Vector3::new(x, y, 0.0)))
                .unwrap();
            sum += (q.x - p[0]).powi(2) + (q.y - p[1]).powi(2);
            cnt += 1;
        }
    }
    let point_rms = (sum / cnt as f64).sqrt();
    eprintln!("{label}: point error RMS {point_rms:.4} px");
    let c = calibrate_against_truth(&views, board, &truth, label);
    if matches!(board, Board::CircleGrid { .. }) {
        // A circle's image centroid is not its centre's image under perspective (a bias of a few
        // hundredths of a pixel here, the same in every calibration), which the fit partly absorbs:
        // the calibration RMS can only be below the points' error, never above it.
        eprintln!("{label}: calibration RMS {:.4} px", c.rms_px);
        assert!(
            c.rms_px <= 1.2 * point_rms,
            "{label}: calibration RMS {} above the point error {point_rms}",
            c.rms_px
        );
        return;
    }
    assert!(
        (c.rms_px / point_rms - 1.0).abs() <= 0.2,
        "{label}: calibration RMS {} vs point noise {point_rms}",
        c.rms_px
    );
}

#[test]
fn rendered_circle_grids_recover_known_intrinsics() {
    // Boards about the chessboard test's size (0.3 × 0.24 m), 16 views each.
    let s = 0.03;
    let sym = Board::CircleGrid {
        cols: 10,
        rows: 7,
        spacing_m: s,
        asymmetric: false,
    };
    board_recovers_intrinsics(
        &sym,
        16,
        41,
        [0.012 + 0.5 * s, 0.012 + 0.5 * s],
        "symmetric circles 10×7",
    );
    let s = 0.016;
    let asym = Board::CircleGrid {
        cols: 7,
        rows: 15,
        spacing_m: s,
        asymmetric: true,
    };
    board_recovers_intrinsics(
        &asym,
        16,
        43,
        [0.012 + 0.5 * s, 0.012 + 0.5 * s],
        "asymmetric circles 7×15",
    );
}

#[test]
fn rendered_charuco_views_recover_known_intrinsics() {
    let board = Board::Charuco {
        squares_x: 11,
        squares_y: 8,
        square_m: 0.03,
        marker_m: 0.022,
        dictionary: workcell::calibrate::camera::ArucoDictionary::parse("DICT_5X5_100").unwrap(),
    };
    // ChArUco saddles are refined in windows the markers bound, so its points are noisier than a
    // chessboard's (0.07–0.09 px against 0.05 here): 16 views left the principal point 0.2–0.6 px
    // out on three seeds (noise, not bias — every view's mean error is under 0.015 px), 40 views
    // 0.08–0.13 px. Calibrate ChArUco with more views.
    board_recovers_intrinsics(&board, 40, 48, [0.012, 0.012], "charuco 11×8, 40 views");
}

// Tests of the library's internal helpers (moved from its `#[cfg(test)]` modules, so the library is
// built once for the suite, not a second time as its own unit-test binary).

mod charuco_units {
    use workcell::calibrate::camera::ArucoDictionary;
    use workcell::calibrate::camera::Board;
    use workcell::calibrate::charuco::{board_image, find_points};

    #[test]
    fn a_straight_on_charuco_image_gives_every_inner_corner_where_the_board_puts_it() {
        let board = Board::Charuco {
            squares_x: 7,
            squares_y: 5,
            square_m: 0.03,
            marker_m: 0.022,
            dictionary: ArucoDictionary::parse("DICT_5X5_100").unwrap(),
        };
        let px_per_m = 4000.0;
        let margin = 0.01;
        let (img, _) = board_image(&board, px_per_m, margin).unwrap();
        let (obj, pts) = find_points(&img, &board).unwrap().unwrap();
        assert_eq!(obj.len(), 6 * 4);
        for (o, p) in obj.iter().zip(&pts) {
            // Pixel centres: a board point at b metres sits at b·px_per_m − 0.5 px (OpenCV's own
            // interpolation alone put every corner half a pixel further: 160.003 for 159.5).
            let ex = (o[0] + margin) * px_per_m - 0.5;
            let ey = (o[1] + margin) * px_per_m - 0.5;
            assert!(
                (p[0] - ex).abs() < 0.05 && (p[1] - ey).abs() < 0.05,
                "{o:?} at {p:?}, expected ({ex}, {ey})"
            );
        }
    }
}

mod board_units {
    use workcell::calibrate::board::{parse_size, BoardSpec};
    use workcell::calibrate::camera::Board;
    use workcell::error::ErrorCode;

    fn spec(kind: &str) -> BoardSpec {
        BoardSpec {
            kind: kind.into(),
            cols: 9,
            rows: 6,
            square_m: Some(0.025),
            tag_size_m: Some(0.04),
            pitch_m: Some(0.05),
            family: None,
            spacing_m: Some(0.02),
            marker_m: Some(0.018),
            dictionary: None,
        }
    }

    #[test]
    fn both_spellings_of_the_grid_and_every_refusal_code() {
        assert!(matches!(
            spec("chessboard").board(),
            Ok(Board::Chessboard { cols: 9, rows: 6, .. })
        ));
        assert_eq!(spec("apriltag-grid").board(), spec("apriltag_grid").board());
        assert_eq!(
            spec("aruco_grid").board().unwrap_err().code(),
            ErrorCode::UnknownBoard
        );
        assert!(matches!(
            spec("asymmetric-circles-grid").board(),
            Ok(Board::CircleGrid { asymmetric: true, .. })
        ));
        assert!(matches!(
            spec("charuco").board(),
            Ok(Board::Charuco { squares_x: 9, .. })
        ));
        let mut c = spec("charuco");
        c.marker_m = Some(0.03);
        assert!(c
            .board()
            .unwrap_err()
            .to_string()
            .contains("smaller than square_m"));
        c.marker_m = Some(0.018);
        c.dictionary = Some("DICT_9X9_1".into());
        assert!(c
            .board()
            .unwrap_err()
            .to_string()
            .contains("is not one of OpenCV's"));
        c.dictionary = Some("4x4_50".into());
        (c.cols, c.rows) = (12, 10);
        assert!(c
            .board()
            .unwrap_err()
            .to_string()
            .contains("needs 60 markers; DICT_4X4_50 holds 50"));
        let mut s = spec("apriltag_grid");
        s.family = Some("tag99h99".into());
        assert_eq!(s.board().unwrap_err().code(), ErrorCode::UnknownTagFamily);
        let mut s = spec("chessboard");
        s.square_m = Some(f64::NAN);
        assert_eq!(s.board().unwrap_err().code(), ErrorCode::NotFinite);
        s.square_m = None;
        assert_eq!(s.board().unwrap_err().code(), ErrorCode::BadInput);
        for tiny in [1e-300, 1e-12, 5e-5] {
            s.square_m = Some(tiny);
            assert_eq!(s.board().unwrap_err().code(), ErrorCode::BadInput, "{tiny}");
        }
        s = spec("chessboard");
        s.cols = 1;
        assert_eq!(s.board().unwrap_err().code(), ErrorCode::BadInput);
        assert_eq!(parse_size("9x6"), Ok((9, 6)));
        assert!(parse_size("9by6").is_err());
    }
}
