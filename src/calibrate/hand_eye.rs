//! Hand-eye calibration (AX = XB): eye-in-hand (`flange_from_camera`) and eye-to-hand
//! (`base_from_camera`), by OpenCV's five hand-eye methods and the two robot-world/hand-eye methods,
//! with gating of degenerate sample sets and quality figures as output.

use super::hand_eye_ml as ml;
use crate::geometry::frames::{rotation_angle, rotvec_from_matrix, Any, Transform};
use crate::vision::backend;
use nalgebra::{Matrix3, Vector3};
use opencv::calib3d;
use opencv::core::{Mat, Vector};
use opencv::prelude::*;

/// Where the camera is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Mode {
    /// Camera on the flange; solves ^flange T_camera.
    EyeInHand,
    /// Camera fixed in the cell; solves ^base T_camera (the target rides on the flange).
    EyeToHand,
}

/// One sample: the robot's flange pose and the target's pose seen by the camera.
#[derive(Debug, Clone)]
pub struct Sample {
    pub base_from_flange: Transform<Any, Any>,
    pub camera_from_target: Transform<Any, Any>,
    /// Per-axis σ of the target pose's rotation (rad) and position (m), when the detector stated it
    /// (e.g. a tag pose's covariance); None: estimated from the residuals.
    pub sigma: Option<(f64, f64)>,
    /// The target's points and where the camera saw them, when the sample carries them: with a
    /// camera model the refinement uses their reprojection error instead of the pose.
    pub points: Option<std::sync::Arc<ml::Points>>,
}

/// Why a sample set is refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum HandEyeError {
    #[error("{n} sample(s); at least 3 are needed")]
    TooFewSamples { n: usize },
    #[error("the robot motions are (nearly) pure translations: largest relative rotation {max_deg:.2}° < {min_deg}°")]
    PureTranslation { max_deg: f64, min_deg: f64 },
    #[error("all robot rotations share one axis (largest angle between motion axes {max_axis_deg:.2}° < {min_axis_deg}°): X is unobservable along it")]
    SingleRotationAxis { max_axis_deg: f64, min_axis_deg: f64 },
    #[error("{n} samples; at most {max} are taken (the solvers use every pair of motions, so time grows with n²; more samples than this do not improve the result measurably)")]
    TooManySamples { n: usize, max: usize },
    #[error("sample {index}: a translation of {metres:.3e} m (more than {MAX_TRANSLATION_M} m is not a robot cell)")]
    Absurd { index: usize, metres: f64 },
    #[error("a sample is not finite")]
    NotFinite,
    #[error("solver failed: {0}")]
    Solver(String),
}

impl HandEyeError {
    pub fn code(&self) -> crate::error::ErrorCode {
        match self {
            HandEyeError::TooFewSamples { .. } => crate::error::ErrorCode::TooFewSamples,
            HandEyeError::PureTranslation { .. } => crate::error::ErrorCode::PureTranslation,
            HandEyeError::SingleRotationAxis { .. } => crate::error::ErrorCode::SingleRotationAxis,
            HandEyeError::NotFinite => crate::error::ErrorCode::NotFinite,
            HandEyeError::TooManySamples { .. } | HandEyeError::Absurd { .. } => {
                crate::error::ErrorCode::BadInput
            }
            HandEyeError::Solver(_) => crate::error::ErrorCode::Internal,
        }
    }
}

/// Relative rotations smaller than this do not count as rotation (deg).
pub const MIN_ROTATION_DEG: f64 = 5.0;
/// Motion axes must differ by at least this for X to be observable (deg).
pub const MIN_AXIS_SPREAD_DEG: f64 = 10.0;

/// Samples one calibration takes (the request is refused beyond, before any work).
pub const MAX_SAMPLES: usize = 64;
/// Translations longer than this are input errors, not robot cells (m).
pub const MAX_TRANSLATION_M: f64 = 1000.0;

/// Refuses degenerate sets before solving.
pub fn gate(samples: &[Sample]) -> Result<(), HandEyeError> {
    if samples.len() < 3 {
        return Err(HandEyeError::TooFewSamples { n: samples.len() });
    }
    if samples.len() > MAX_SAMPLES {
        return Err(HandEyeError::TooManySamples {
            n: samples.len(),
            max: MAX_SAMPLES,
        });
    }
    for (index, s) in samples.iter().enumerate() {
        let metres = s
            .base_from_flange
            .translation()
            .norm()
            .max(s.camera_from_target.translation().norm());
        if metres > MAX_TRANSLATION_M {
            return Err(HandEyeError::Absurd { index, metres });
        }
    }
    if samples.iter().any(|s| {
        s.base_from_flange
            .to_rows()
            .iter()
            .flatten()
            .chain(s.camera_from_target.to_rows().iter().flatten())
            .any(|v| !v.is_finite())
    }) {
        return Err(HandEyeError::NotFinite);
    }
    let mut axes: Vec<Vector3<f64>> = Vec::new();
    let mut max_deg: f64 = 0.0;
    for i in 0..samples.len() {
        for j in i + 1..samples.len() {
            let a = samples[i].base_from_flange.inverse() * samples[j].base_from_flange;
            let ang = rotation_angle(a.rotation()).to_degrees();
            max_deg = max_deg.max(ang);
            if ang >= MIN_ROTATION_DEG {
                let v = rotvec_from_matrix(a.rotation());
                axes.push(Vector3::new(v[0], v[1], v[2]).normalize());
            }
        }
    }
    if axes.is_empty() {
        return Err(HandEyeError::PureTranslation {
            max_deg,
            min_deg: MIN_ROTATION_DEG,
        });
    }
    let mut spread: f64 = 0.0;
    for a in &axes {
        for b in &axes {
            spread = spread.max(a.dot(b).abs().clamp(0.0, 1.0).acos().to_degrees());
        }
    }
    if spread < MIN_AXIS_SPREAD_DEG {
        return Err(HandEyeError::SingleRotationAxis {
            max_axis_deg: spread,
            min_axis_deg: MIN_AXIS_SPREAD_DEG,
        });
    }
    Ok(())
}

fn to_mats(ts: &[Transform<Any, Any>]) -> Result<(Vector<Mat>, Vector<Mat>), HandEyeError> {
    let e = |x: opencv::Error| HandEyeError::Solver(x.message);
    let mut r = Vector::new();
    let mut t = Vector::new();
    for tr in ts {
        let m = tr.rotation();
        let rows = [
            [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
            [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
            [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
        ];
        r.push(Mat::from_slice_2d(&rows).map_err(e)?);
        let p = tr.translation();
        // A 3×1 column, as OpenCV expects for translation vectors.
        t.push(Mat::from_slice_2d(&[[p.x], [p.y], [p.z]]).map_err(e)?);
    }
    Ok((r, t))
}

fn from_mats(r: &Mat, t: &Mat) -> Result<Transform<Any, Any>, HandEyeError> {
    let g = |m: &Mat, a: i32, b: i32| {
        m.at_2d::<f64>(a, b)
            .copied()
            .map_err(|e| HandEyeError::Solver(backend(e).to_string()))
    };
    let rot = Matrix3::new(
        g(r, 0, 0)?,
        g(r, 0, 1)?,
        g(r, 0, 2)?,
        g(r, 1, 0)?,
        g(r, 1, 1)?,
        g(r, 1, 2)?,
        g(r, 2, 0)?,
        g(r, 2, 1)?,
        g(r, 2, 2)?,
    );
    let p = Vector3::new(g(t, 0, 0)?, g(t, 1, 0)?, g(t, 2, 0)?);
    if rot.iter().chain(p.iter()).any(|v| !v.is_finite()) {
        return Err(HandEyeError::Solver("non-finite result".into()));
    }
    Ok(Transform::from_parts_unchecked(rot, p))
}

/// One method's answer.
#[derive(Debug, Clone)]
pub struct MethodResult {
    pub method: &'static str,
    pub transform: Transform<Any, Any>,
    /// RMS scatter of the implied fixed transform (target in base, or target on flange) over samples.
    pub residual_mm: f64,
    pub residual_deg: f64,
}

/// A sample's residual under the chosen result.
#[derive(Debug, Clone)]
pub struct SampleResidual {
    pub index: usize,
    pub translation_mm: f64,
    pub rotation_deg: f64,
}

/// The calibration result and its quality.
#[derive(Debug, Clone)]
pub struct HandEye {
    pub mode: Mode,
    /// flange_from_camera (eye-in-hand) or base_from_camera (eye-to-hand).
    pub transform: Transform<Any, Any>,
    pub method: &'static str,
    pub methods: Vec<MethodResult>,
    pub per_sample: Vec<SampleResidual>,
    /// The best closed-form method (smallest scatter), which the refinement started from.
    pub closed_form_method: &'static str,
    /// Largest distance between any two closed-form methods' results.
    pub disagreement_mm: f64,
    pub disagreement_deg: f64,
    /// Expected error of the result: the RMS length of its error, √trace of the covariance's
    /// translation and rotation blocks (the closed-form fallback: residual RMS over √n).
    pub expected_error_mm: f64,
    pub expected_error_deg: f64,
    /// The joint refinement (None when it was degenerate: the closed-form result stands).
    pub refined: Option<super::hand_eye_ml::Refined>,
}

/// The transform that should be constant across samples if X is right: base_from_target (eye-in-hand)
/// or flange_from_target (eye-to-hand).
fn implied(mode: Mode, x: &Transform<Any, Any>, s: &Sample) -> Transform<Any, Any> {
    match mode {
        Mode::EyeInHand => s.base_from_flange * *x * s.camera_from_target,
        Mode::EyeToHand => s.base_from_flange.inverse() * *x * s.camera_from_target,
    }
}

fn scatter(mode: Mode, x: &Transform<Any, Any>, samples: &[Sample]) -> (Vec<SampleResidual>, f64, f64) {
    let imp: Vec<Transform<Any, Any>> = samples.iter().map(|s| implied(mode, x, s)).collect();
    // Reference: the sample whose implied pose is nearest all others (a robust centre).
    let cost = |a: &Transform<Any, Any>| imp.iter().map(|b| a.distance_to(b).0).sum::<f64>();
    // cannot fire: `gate` refused sets of fewer than 3 samples before any scatter is computed.
    let centre = imp
        .iter()
        .min_by(|a, b| cost(a).total_cmp(&cost(b)))
        .expect("≥ 3 samples");
    let res: Vec<SampleResidual> = imp
        .iter()
        .enumerate()
        .map(|(i, t)| {
            let (dp, dr) = t.distance_to(centre);
            SampleResidual {
                index: i,
                translation_mm: dp * 1e3,
                rotation_deg: dr.to_degrees(),
            }
        })
        .collect();
    let n = res.len() as f64;
    let rms_t = (res.iter().map(|r| r.translation_mm.powi(2)).sum::<f64>() / n).sqrt();
    let rms_r = (res.iter().map(|r| r.rotation_deg.powi(2)).sum::<f64>() / n).sqrt();
    (res, rms_t, rms_r)
}

/// Solves with every method and reports the one with the smallest residual scatter.
pub fn calibrate(mode: Mode, samples: &[Sample]) -> Result<HandEye, HandEyeError> {
    calibrate_with(mode, samples, None)
}

/// As [`calibrate`]; with `camera`, samples that carry image points are refined on their
/// reprojection error.
pub fn calibrate_with(
    mode: Mode,
    samples: &[Sample],
    camera: Option<&crate::geometry::camera::CameraModel>,
) -> Result<HandEye, HandEyeError> {
    gate(samples)?;
    let robot: Vec<Transform<Any, Any>> = samples
        .iter()
        .map(|s| match mode {
            Mode::EyeInHand => s.base_from_flange,
            Mode::EyeToHand => s.base_from_flange.inverse(),
        })
        .collect();
    let results = closed_forms(&robot, samples)?;
    let mut methods: Vec<MethodResult> = results
        .iter()
        .map(|(name, x)| method_result(mode, name, x, samples))
        .collect();
    // cannot fire: `methods` holds one entry per result, and `closed_forms` returns at least one.
    let best = methods
        .iter()
        .enumerate()
        .min_by(|a, b| (a.1.residual_mm + a.1.residual_deg).total_cmp(&(b.1.residual_mm + b.1.residual_deg)))
        .map(|(i, _)| i)
        .expect("non-empty");
    let closed = results[best].1;
    let refined = refine_jointly(&closed, samples, &robot, camera);
    let (x, method) = match &refined {
        Some(r) => {
            methods.push(method_result(mode, ml::METHOD, &r.x, samples));
            (r.x, ml::METHOD)
        }
        None => (closed, results[best].0),
    };
    let (per_sample, rms_t, rms_r) = scatter(mode, &x, samples);
    let (dis_t, dis_r) = disagreement(&results);
    let sq = (samples.len() as f64).sqrt();
    let (expected_error_mm, expected_error_deg) = match &refined {
        Some(r) => {
            let (rot, pos) = ml::rms_lengths(&r.cov_x);
            (pos * 1e3, rot.to_degrees())
        }
        None => (rms_t / sq, rms_r / sq),
    };
    Ok(HandEye {
        mode,
        transform: x,
        method,
        methods,
        per_sample,
        closed_form_method: results[best].0,
        disagreement_mm: dis_t,
        disagreement_deg: dis_r,
        expected_error_mm,
        expected_error_deg,
        refined,
    })
}

/// A closed-form method's name and its X.
type Solution = (&'static str, Transform<Any, Any>);

/// Every closed-form X that OpenCV's methods find for the `robot` poses (as the solvers take them)
/// and the samples' targets: the five hand-eye methods, then the two robot-world/hand-eye methods; a
/// method that fails on the data is skipped, and none at all is an error.
fn closed_forms(robot: &[Transform<Any, Any>], samples: &[Sample]) -> Result<Vec<Solution>, HandEyeError> {
    let targets: Vec<Transform<Any, Any>> = samples.iter().map(|s| s.camera_from_target).collect();
    let (rg, tg) = to_mats(robot)?;
    let (rt, tt) = to_mats(&targets)?;
    let mut results: Vec<Solution> = Vec::new();
    use calib3d::HandEyeCalibrationMethod as H;
    for (name, m) in [
        ("tsai", H::CALIB_HAND_EYE_TSAI),
        ("park", H::CALIB_HAND_EYE_PARK),
        ("horaud", H::CALIB_HAND_EYE_HORAUD),
        ("andreff", H::CALIB_HAND_EYE_ANDREFF),
        ("daniilidis", H::CALIB_HAND_EYE_DANIILIDIS),
    ] {
        let (mut r, mut t) = (Mat::default(), Mat::default());
        // A method that fails on this data (e.g. a singular normalisation) is skipped, not fatal.
        if calib3d::calibrate_hand_eye(&rg, &tg, &rt, &tt, &mut r, &mut t, m).is_ok() {
            if let Ok(x) = from_mats(&r, &t) {
                results.push((name, x));
            }
        }
    }
    // Robot-world/hand-eye: ^cam T_target = ^cam T_g · ^g T_b · ^b T_target with the roles of
    // (g, b) = (flange, base) for eye-in-hand and (base, flange) for eye-to-hand.
    let inv_robot: Vec<Transform<Any, Any>> = robot.iter().map(|t| t.inverse()).collect();
    let (rb, tb) = to_mats(&inv_robot)?;
    use calib3d::RobotWorldHandEyeCalibrationMethod as W;
    for (name, m) in [
        ("shah", W::CALIB_ROBOT_WORLD_HAND_EYE_SHAH),
        ("li", W::CALIB_ROBOT_WORLD_HAND_EYE_LI),
    ] {
        let (mut rbw, mut tbw, mut rgc, mut tgc) =
            (Mat::default(), Mat::default(), Mat::default(), Mat::default());
        if calib3d::calibrate_robot_world_hand_eye(
            &rt, &tt, &rb, &tb, &mut rbw, &mut tbw, &mut rgc, &mut tgc, m,
        )
        .is_ok()
        {
            if let Ok(g_from_cam) = from_mats(&rgc, &tgc) {
                // rgc is ^cam T_g: X = its inverse.
                results.push((name, g_from_cam.inverse()));
            }
        }
    }
    if results.is_empty() {
        return Err(HandEyeError::Solver("no method produced a result".into()));
    }
    Ok(results)
}

/// A method's X with the scatter it leaves over the samples.
fn method_result(
    mode: Mode,
    method: &'static str,
    x: &Transform<Any, Any>,
    samples: &[Sample],
) -> MethodResult {
    let (_, t, r) = scatter(mode, x, samples);
    MethodResult {
        method,
        transform: *x,
        residual_mm: t,
        residual_deg: r,
    }
}

/// The joint refinement from the best closed-form X (`hand_eye_ml::refine`; None when degenerate).
fn refine_jointly(
    closed: &Transform<Any, Any>,
    samples: &[Sample],
    robot: &[Transform<Any, Any>],
    camera: Option<&crate::geometry::camera::CameraModel>,
) -> Option<ml::Refined> {
    let measurements: Vec<ml::Measurement> = samples
        .iter()
        .zip(robot)
        .map(|(s, r)| ml::Measurement {
            a: r.inverse(),
            camera_from_target: s.camera_from_target,
            sigma: s.sigma,
            points: s.points.clone(),
        })
        .collect();
    ml::refine(closed, &measurements, camera)
}

/// The largest distance between any two closed-form results (mm, degrees).
fn disagreement(results: &[Solution]) -> (f64, f64) {
    let (mut dis_t, mut dis_r): (f64, f64) = (0.0, 0.0);
    for a in results {
        for b in results {
            let (dp, dr) = a.1.distance_to(&b.1);
            dis_t = dis_t.max(dp * 1e3);
            dis_r = dis_r.max(dr.to_degrees());
        }
    }
    (dis_t, dis_r)
}

/// One sample as written in a sample file: the flange pose as a matrix or as joint angles (degrees,
/// through FK), and the target in the camera.
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSample {
    pub base_from_flange: Option<Vec<Vec<f64>>>,
    pub joints_deg: Option<Vec<f64>>,
    pub camera_from_target: Vec<Vec<f64>>,
    /// The target pose's σ in this sample, when known, as a tag detection reports it: the RMS length
    /// of its position error (m) and of its rotation error (rad), i.e. √trace of the covariance
    /// blocks (per axis: / √3). Both or neither.
    pub position_sigma_m: Option<f64>,
    pub rotation_sigma_rad: Option<f64>,
    /// The target's points (m, in the target frame) and where the image shows them (px, OpenCV
    /// convention), pairwise, 4 to [`MAX_POINTS`]: the refinement then uses their reprojection
    /// error through the camera model (`--camera`, or the cell's camera over HTTP). Both or neither.
    pub target_points_m: Option<Vec<[f64; 3]>>,
    pub image_points_px: Option<Vec<[f64; 2]>>,
}

/// Image points one sample may carry.
pub const MAX_POINTS: usize = 1000;

/// A sample file (and the body of `POST /v1/calibrate/hand-eye`): an optional robot name for samples
/// given as joints, and the samples.
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SampleFile {
    /// A shipped robot name or a robot file; without it, joints go through the cell's robot.
    pub robot: Option<String>,
    pub samples: Vec<RawSample>,
}

/// Validates raw samples into [`Sample`]s; `robot` is needed for samples given as joints.
pub fn parse_samples(
    raw: &[RawSample],
    robot: Option<&crate::kinematics::Robot>,
) -> Result<Vec<Sample>, String> {
    let mut out = Vec::with_capacity(raw.len());
    for (i, s) in raw.iter().enumerate() {
        let bad = |m: String| format!("sample {i}: {m}");
        let base_from_flange: Transform<Any, Any> = match (&s.base_from_flange, &s.joints_deg) {
            (Some(m), None) => Transform::from_nested(m).map_err(|e| bad(e.to_string()))?,
            (None, Some(q)) => {
                let r = robot.ok_or_else(|| bad("joints_deg needs a robot".into()))?;
                if q.len() != r.dof() || q.iter().any(|v| !v.is_finite()) {
                    return Err(bad(format!("joints_deg needs {} finite values", r.dof())));
                }
                let q = r.joints_from_user(q);
                crate::kinematics::fk(r, &q)
                    .map_err(|e| bad(e.to_string()))?
                    .identify_dst()
                    .identify_src()
            }
            _ => return Err(bad("give exactly one of base_from_flange or joints_deg".into())),
        };
        let camera_from_target =
            Transform::from_nested(&s.camera_from_target).map_err(|e| bad(e.to_string()))?;
        let sigma = match (s.rotation_sigma_rad, s.position_sigma_m) {
            (None, None) => None,
            (Some(r), Some(t))
                if r.is_finite() && t.is_finite() && r > 0.0 && t > 0.0 && r < 1.0 && t < 1.0 =>
            {
                Some((r / 3f64.sqrt(), t / 3f64.sqrt()))
            }
            (Some(_), Some(_)) => {
                return Err(bad(
                    "position_sigma_m and rotation_sigma_rad must be in (0, 1)".into()
                ))
            }
            _ => {
                return Err(bad(
                    "give both position_sigma_m and rotation_sigma_rad, or neither".into(),
                ))
            }
        };
        let points = match (&s.target_points_m, &s.image_points_px) {
            (None, None) => None,
            (Some(t), Some(u)) => {
                if t.len() != u.len() || !(4..=MAX_POINTS).contains(&t.len()) {
                    return Err(bad(format!(
                        "target_points_m and image_points_px need the same number of points, 4 to {MAX_POINTS} (got {} and {})",
                        t.len(),
                        u.len()
                    )));
                }
                if t.iter()
                    .flatten()
                    .chain(u.iter().flatten())
                    .any(|v| !v.is_finite())
                {
                    return Err(bad("a point is not finite".into()));
                }
                Some(std::sync::Arc::new(ml::Points {
                    target_m: t.iter().map(|p| Vector3::new(p[0], p[1], p[2])).collect(),
                    image_px: u.iter().map(|p| nalgebra::Vector2::new(p[0], p[1])).collect(),
                }))
            }
            _ => {
                return Err(bad(
                    "give both target_points_m and image_points_px, or neither".into()
                ))
            }
        };
        out.push(Sample {
            base_from_flange,
            camera_from_target,
            sigma,
            points,
        });
    }
    Ok(out)
}
