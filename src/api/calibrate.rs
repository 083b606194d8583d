//! Calibration use cases and their wire types: camera intrinsics from board views, hand-eye from
//! samples, the work plane from one view (`/v1/calibrate/*` and `workcell calibrate *`).

use super::error::Error;
use crate::calibrate::board::BoardSpec;
use crate::calibrate::camera::{self as cc, Calibration, Unreadable};
use crate::calibrate::hand_eye::{self as he, Mode, SampleFile};
use crate::config::Cell;
use crate::error::ErrorCode;
use crate::kinematics::Robot;
use serde::{Deserialize, Serialize};
use serde_json::json;
use std::path::Path;

/// The `request` part of `POST /v1/calibrate/camera`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraCalRequest {
    /// `chessboard`, `apriltag_grid`, `circles_grid`, `asymmetric_circles_grid` or `charuco`.
    pub board: String,
    /// Inner corners (chessboard), tags (grid), circles (circle grids) or squares (ChArUco):
    /// [columns, rows].
    pub size: [u32; 2],
    pub square_m: Option<f64>,
    pub tag_size_m: Option<f64>,
    pub pitch_m: Option<f64>,
    pub family: Option<String>,
    pub spacing_m: Option<f64>,
    pub marker_m: Option<f64>,
    pub dictionary: Option<String>,
    #[serde(default)]
    pub fix_aspect_ratio: bool,
    #[serde(default)]
    pub zero_tangent: bool,
    #[serde(default)]
    pub fix_k3: bool,
    #[serde(default)]
    pub rational: bool,
    /// Write the result to the cell's camera file (atomic, the old file kept as a version; refused
    /// when the file holds a lower RMS unless `force`). Over HTTP the cell is then reloaded, so the
    /// new camera serves the next request.
    #[serde(default)]
    pub write: bool,
    #[serde(default)]
    pub force: bool,
}

impl CameraCalRequest {
    pub fn board_spec(&self) -> BoardSpec {
        BoardSpec {
            kind: self.board.clone(),
            cols: self.size[0],
            rows: self.size[1],
            square_m: self.square_m,
            tag_size_m: self.tag_size_m,
            pitch_m: self.pitch_m,
            family: self.family.clone(),
            spacing_m: self.spacing_m,
            marker_m: self.marker_m,
            dictionary: self.dictionary.clone(),
        }
    }

    pub fn options(&self) -> cc::Options {
        cc::Options {
            fix_aspect_ratio: self.fix_aspect_ratio,
            zero_tangent: self.zero_tangent,
            fix_k3: self.fix_k3,
            rational: self.rational,
            outlier_factor: None,
        }
    }
}

/// One used view.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ViewReport {
    pub name: String,
    pub points: usize,
    pub rms_px: f64,
}

/// A view left out, and why.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Refused {
    pub name: String,
    pub reason: String,
}

/// A camera calibration (fields in alphabetical order, as the answer has always had them).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CameraCalAnswer {
    pub camera_matrix: [[f64; 3]; 3],
    pub coverage: f64,
    /// Corners of the used views per cell of an 8×6 grid over the image (rows top to bottom).
    pub coverage_grid: Vec<Vec<u32>>,
    pub distortion: Vec<f64>,
    pub per_view: Vec<ViewReport>,
    /// Views whose board was not found or whose error was an outlier.
    pub rejected: Vec<Refused>,
    pub rms_px: f64,
    /// σ of fx, fy, cx, cy, then the distortion coefficients.
    pub std_dev: Vec<f64>,
    /// Views that did not decode.
    pub unreadable: Vec<Refused>,
    pub warnings: Vec<String>,
    /// The camera file written, when asked to write.
    pub written: Option<String>,
}

fn refused(u: &[Unreadable]) -> Vec<Refused> {
    u.iter()
        .map(|u| Refused {
            name: u.name.clone(),
            reason: u.reason.clone(),
        })
        .collect()
}

impl CameraCalAnswer {
    fn new(c: &Calibration, unreadable: &[Unreadable], written: Option<String>) -> Self {
        CameraCalAnswer {
            camera_matrix: c.camera_matrix,
            coverage: c.coverage,
            coverage_grid: c.coverage_grid.clone(),
            distortion: c.distortion.clone(),
            per_view: c
                .per_view
                .iter()
                .map(|v| ViewReport {
                    name: v.name.clone(),
                    points: v.points,
                    rms_px: v.rms_px,
                })
                .collect(),
            rejected: c
                .rejected
                .iter()
                .map(|r| Refused {
                    name: r.name.clone(),
                    reason: r.reason.clone(),
                })
                .collect(),
            rms_px: c.rms_px,
            std_dev: c.std_dev.clone(),
            unreadable: refused(unreadable),
            warnings: c.warnings.clone(),
            written,
        }
    }
}

/// The board, then the calibration of the views that decode; a failure carries the unreadable views
/// in `details`.
fn calibrate_views(
    views: Vec<(String, Vec<u8>)>,
    spec: &BoardSpec,
    opts: &cc::Options,
    max_pixels: u64,
) -> Result<(Calibration, Vec<Unreadable>), Error> {
    let board = spec.board()?;
    cc::calibrate_encoded(views, &board, opts, max_pixels).map_err(|(e, u)| {
        let rejected: Vec<Refused> = match &e {
            cc::CalibError::TooFewViews { rejected, .. } => rejected
                .iter()
                .map(|r| Refused {
                    name: r.name.clone(),
                    reason: r.reason.clone(),
                })
                .collect(),
            _ => Vec::new(),
        };
        Error::new(e.code(), e.to_string()).with(json!({"unreadable": refused(&u), "rejected": rejected}))
    })
}

/// Calibrates from encoded views; with `out`, writes the camera file there (a better existing
/// calibration is kept unless `force`). Failures carry the unreadable views in `details`.
pub fn calibrate_camera(
    views: Vec<(String, Vec<u8>)>,
    spec: &BoardSpec,
    opts: &cc::Options,
    max_pixels: u64,
    out: Option<&Path>,
    force: bool,
) -> Result<CameraCalAnswer, Error> {
    let (cal, unreadable) = calibrate_views(views, spec, opts, max_pixels)?;
    let written = match out {
        Some(path) => {
            if !force {
                cc::write_gate(&cal).map_err(|why| {
                    Error::new(
                        ErrorCode::CalibrationNotWritten,
                        format!("{} not written: {why} (--force writes it anyway)", path.display()),
                    )
                })?;
            }
            crate::calibrate::file::write_camera_with_sigma(
                path,
                &cal.camera,
                cal.rms_px,
                &cal.std_dev,
                force,
            )?;
            Some(path.display().to_string())
        }
        None => None,
    };
    Ok(CameraCalAnswer::new(&cal, &unreadable, written))
}

/// `POST /v1/calibrate/camera`: the views of one request against the cell (its pixel limit, and its
/// camera file when `write`).
pub fn calibrate_cell_camera(
    cell: &Cell,
    req: &CameraCalRequest,
    views: Vec<(String, Vec<u8>)>,
) -> Result<CameraCalAnswer, Error> {
    if req.write {
        return calibrate_and_replace(cell, req, views);
    }
    calibrate_camera(
        views,
        &req.board_spec(),
        &req.options(),
        cell.vision.max_pixels,
        None,
        false,
    )
}

/// Calibrates and, when the result is for this cell's camera and passes the quality gates, replaces
/// the cell's camera file (a better existing one kept unless `force`). Every refusal is 409
/// `CALIBRATION_NOT_WRITTEN` with the reason, the file untouched.
fn calibrate_and_replace(
    cell: &Cell,
    req: &CameraCalRequest,
    views: Vec<(String, Vec<u8>)>,
) -> Result<CameraCalAnswer, Error> {
    let (cal, unreadable) =
        calibrate_views(views, &req.board_spec(), &req.options(), cell.vision.max_pixels)?;
    let refuse = |why: String| {
        Error::new(
            ErrorCode::CalibrationNotWritten,
            format!("{} not replaced: {why}", cell.camera_ref),
        )
    };
    let (w, h) = (cal.camera.width_px, cal.camera.height_px);
    let (cw, ch) = (cell.camera.width_px, cell.camera.height_px);
    if (w, h) != (cw, ch) {
        return Err(refuse(format!(
            "the views are {w}×{h}, the cell's camera is {cw}×{ch}"
        )));
    }
    cc::write_gate(&cal).map_err(refuse)?;
    crate::calibrate::file::write_camera_with_sigma(
        &cell.camera_file,
        &cal.camera,
        cal.rms_px,
        &cal.std_dev,
        req.force,
    )
    .map_err(|e| refuse(super::calibrations::named_as_cell(cell, &e.to_string())))?;
    Ok(CameraCalAnswer::new(
        &cal,
        &unreadable,
        Some(cell.camera_ref.clone()),
    ))
}

/// `POST /v1/calibrate/hand-eye`: the mode and a sample file's content.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HandEyeRequest {
    pub mode: Mode,
    /// A shipped robot name for samples given as joints (default: the cell's robot).
    pub robot: Option<String>,
    pub samples: Vec<he::RawSample>,
}

/// One method's result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HandEyeMethod {
    pub method: &'static str,
    pub matrix: [[f64; 4]; 4],
    pub residual_mm: f64,
    pub residual_deg: f64,
}

/// A sample's residual under the chosen result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SampleResidual {
    pub index: usize,
    pub translation_mm: f64,
    pub rotation_deg: f64,
}

/// A hand-eye calibration and its quality.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HandEyeAnswer {
    /// `eye-in-hand` or `eye-to-hand`.
    pub mode: &'static str,
    /// flange_from_camera (eye-in-hand) or base_from_camera (eye-to-hand), 4×4 row-major, m.
    pub matrix: [[f64; 4]; 4],
    pub method: &'static str,
    pub methods: Vec<HandEyeMethod>,
    pub per_sample: Vec<SampleResidual>,
    /// The best closed-form method (the refinement's start; `method` is `joint_ml` when refined).
    pub closed_form_method: &'static str,
    /// Largest distance between two closed-form methods' results.
    pub disagreement_mm: f64,
    pub disagreement_deg: f64,
    /// RMS length of the result's error: √trace of its covariance's translation / rotation block.
    pub expected_error_mm: f64,
    pub expected_error_deg: f64,
    /// The joint refinement's uncertainty; null when the refinement was degenerate.
    pub uncertainty: Option<HandEyeUncertainty>,
}

/// The covariance of a hand-eye result (joint maximum-likelihood refinement), in the convention of
/// the cell's `*_covariance` keys: `true = (R·exp([ω]×), t + v)`, ordered (ωx, ωy, ωz, vx, vy, vz),
/// rad² and m².
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HandEyeUncertainty {
    /// 6×6, for `mounting.base_from_camera_covariance` / `mounting.flange_from_camera_covariance`.
    pub covariance: [[f64; 6]; 6],
    /// Per-axis σ of the rotation (deg) and of the translation (mm, in the parent frame).
    pub sigma_rotation_deg: [f64; 3],
    pub sigma_translation_mm: [f64; 3],
    /// The other unknown: base_from_target (eye-in-hand) or flange_from_target (eye-to-hand).
    pub target_matrix: [[f64; 4]; 4],
    pub target_sigma_rotation_deg: [f64; 3],
    pub target_sigma_translation_mm: [f64; 3],
    /// σ of an image point (px) from the reprojection residuals; null when no sample carried points.
    pub image_point_sigma_px: Option<f64>,
    /// Samples refined on their image points (the others on their poses).
    pub samples_on_points: usize,
    /// Per-axis σ of the target poses: stated by the samples, or estimated from the residuals.
    pub measurement_sigma_mm: f64,
    pub measurement_sigma_deg: f64,
    pub measurement_sigma_estimated: bool,
    /// Σ r²/σ² over the degrees of freedom: ≈ 1 when the stated σ fits the data (1 by construction
    /// when σ was estimated).
    pub reduced_chi2: f64,
    /// Samples the robust loss down-weighted (normalised residual beyond 3σ).
    pub downweighted_samples: Vec<usize>,
}

fn uncertainty_of(r: &crate::calibrate::hand_eye_ml::Refined) -> HandEyeUncertainty {
    use crate::calibrate::hand_eye_ml::axis_sigmas;
    let deg = |a: [f64; 3]| a.map(f64::to_degrees);
    let mm = |a: [f64; 3]| a.map(|v| v * 1e3);
    let (xr, xt) = axis_sigmas(&r.cov_x);
    let (yr, yt) = axis_sigmas(&r.cov_y);
    HandEyeUncertainty {
        covariance: std::array::from_fn(|i| std::array::from_fn(|j| r.cov_x[(i, j)])),
        sigma_rotation_deg: deg(xr),
        sigma_translation_mm: mm(xt),
        target_matrix: r.y.to_rows(),
        target_sigma_rotation_deg: deg(yr),
        target_sigma_translation_mm: mm(yt),
        image_point_sigma_px: r.sigma_px,
        samples_on_points: r.on_points,
        measurement_sigma_mm: r.sigma_position_m * 1e3,
        measurement_sigma_deg: r.sigma_rotation_rad.to_degrees(),
        measurement_sigma_estimated: r.sigma_estimated,
        reduced_chi2: r.reduced_chi2,
        downweighted_samples: r.downweighted.clone(),
    }
}

impl From<&he::HandEye> for HandEyeAnswer {
    fn from(h: &he::HandEye) -> Self {
        HandEyeAnswer {
            mode: match h.mode {
                Mode::EyeInHand => "eye-in-hand",
                Mode::EyeToHand => "eye-to-hand",
            },
            matrix: h.transform.to_rows(),
            method: h.method,
            methods: h
                .methods
                .iter()
                .map(|m| HandEyeMethod {
                    method: m.method,
                    matrix: m.transform.to_rows(),
                    residual_mm: m.residual_mm,
                    residual_deg: m.residual_deg,
                })
                .collect(),
            per_sample: h
                .per_sample
                .iter()
                .map(|s| SampleResidual {
                    index: s.index,
                    translation_mm: s.translation_mm,
                    rotation_deg: s.rotation_deg,
                })
                .collect(),
            closed_form_method: h.closed_form_method,
            disagreement_mm: h.disagreement_mm,
            disagreement_deg: h.disagreement_deg,
            expected_error_mm: h.expected_error_mm,
            expected_error_deg: h.expected_error_deg,
            uncertainty: h.refined.as_ref().map(uncertainty_of),
        }
    }
}

/// Parses the mode as the CLI spells it.
pub fn hand_eye_mode(s: &str) -> Result<Mode, Error> {
    match s {
        "eye-in-hand" => Ok(Mode::EyeInHand),
        "eye-to-hand" => Ok(Mode::EyeToHand),
        m => Err(Error::new(
            ErrorCode::BadArgument,
            format!("mode `{m}` is not eye-in-hand or eye-to-hand"),
        )),
    }
}

/// Hand-eye from a sample file: a robot named in the file is resolved in `robots_dir` (else
/// `default_robot` carries the samples given as joints).
pub fn hand_eye(
    mode: Mode,
    file: &SampleFile,
    robots_dir: &Path,
    default_robot: Option<&Robot>,
    camera: Option<&crate::geometry::camera::CameraModel>,
) -> Result<HandEyeAnswer, Error> {
    if file.samples.len() > he::MAX_SAMPLES {
        return Err(he::HandEyeError::TooManySamples {
            n: file.samples.len(),
            max: he::MAX_SAMPLES,
        }
        .into());
    }
    let named = match &file.robot {
        Some(r) => Some(Robot::resolve(r, robots_dir)?),
        None => None,
    };
    let robot = named.as_ref().or(default_robot);
    let samples = he::parse_samples(&file.samples, robot).map_err(|e| Error::new(ErrorCode::BadInput, e))?;
    if camera.is_none() && samples.iter().any(|s| s.points.is_some()) {
        return Err(Error::new(
            ErrorCode::BadInput,
            "samples with image points need the camera model (`--camera FILE.yaml`)",
        ));
    }
    Ok(HandEyeAnswer::from(&he::calibrate_with(mode, &samples, camera)?))
}

/// `POST /v1/calibrate/hand-eye` against the cell (its robot and the shipped robots beside it). The
/// request names a robot, never a path: a client cannot make the service read a file of its choice
/// (`/dev/zero` once could).
pub fn calibrate_cell_hand_eye(cell: &Cell, req: HandEyeRequest) -> Result<HandEyeAnswer, Error> {
    if let Some(r) = req.robot.as_deref() {
        let name = !r.is_empty()
            && r.chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
        if !name {
            return Err(Error::new(
                ErrorCode::UnknownRobot,
                format!("`{r}`: a robot name (letters, digits, `_` and `-`), not a path"),
            ));
        }
    }
    let file = SampleFile {
        robot: req.robot,
        samples: req.samples,
    };
    hand_eye(
        req.mode,
        &file,
        &cell.robots_dir(),
        cell.robot.as_ref().map(|r| &r.robot),
        Some(&cell.camera),
    )
}

/// The work plane from one board view: in the camera at capture, and in the robot base when the
/// cell has a robot side (eye-in-hand cells store `base_from_plane`, which needs the capture joints).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlaneAnswer {
    pub camera_from_plane: [[f64; 4]; 4],
    /// `base_from_camera(capture) · camera_from_plane`; null for a vision-only cell.
    pub base_from_plane: Option<[[f64; 4]; 4]>,
    pub reprojection_px: f64,
    /// 3×3 covariance of the plane (tilt about its x, tilt about its y, offset along its z; rad², m²)
    /// from this view's reprojection, for the cell's `camera_from_plane_covariance` (eye-in-hand:
    /// `base_from_plane_covariance`, where the camera pose at capture adds an uncertainty this does
    /// not include). Null when the points do not constrain it.
    pub covariance: Option<[[f64; 3]; 3]>,
}

/// The work plane from one encoded image of a board lying on the work surface, taken at joint state
/// `capture` (rad / m; required for eye-in-hand cells, whose camera pose comes from it).
pub fn calibrate_plane(
    cell: &Cell,
    spec: &BoardSpec,
    image_bytes: &[u8],
    capture: Option<&[f64]>,
) -> Result<PlaneAnswer, Error> {
    let board = spec.board()?;
    let base_from_camera = match cell.base_from_camera(capture) {
        Ok(t) => Some(t),
        Err(crate::config::PlaneError::NoRobot) => None,
        Err(e) => return Err(Error::new(e.code(), e.to_string())),
    };
    let img = crate::vision::image::decode_checked(image_bytes, cell.vision.max_pixels)?;
    let (t, rms, cov) = cc::plane_from_board_view(&cell.camera, &img, &board)
        .map_err(|e| Error::new(e.code(), e.to_string()))?;
    Ok(PlaneAnswer {
        camera_from_plane: t.to_rows(),
        base_from_plane: base_from_camera.map(|b| (b * t).to_rows()),
        reprojection_px: rms,
        covariance: cov.map(|m| std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)]))),
    })
}

/// A reference image of the empty table, averaged from several frames.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BackgroundAnswer {
    pub frames: usize,
    pub width_px: usize,
    pub height_px: usize,
    /// Mean grey of the reference.
    pub mean_grey: f64,
    /// The frames' noise: the median over pixels of their standard deviation across frames (grey
    /// levels; null for one frame). The reference's own noise is this / √frames.
    pub frame_noise_sigma: Option<f64>,
    /// Where it was written (null when not written).
    pub written: Option<String>,
}

/// Averages encoded frames of the empty table (same size, same light) into the reference image of
/// `vision.background` (`threshold = "difference"`); the PNG and its report. At most `max_pixels`
/// per frame.
pub fn background(
    frames: &[(String, Vec<u8>)],
    max_pixels: u64,
) -> Result<(Vec<u8>, BackgroundAnswer), Error> {
    // One frame will do; more frames, less noise in the reference (σ / √n).
    if frames.is_empty() {
        return Err(Error::new(
            ErrorCode::BadArgument,
            "no frames of the empty table given",
        ));
    }
    let mut imgs = Vec::with_capacity(frames.len());
    for (name, bytes) in frames {
        let img = crate::vision::image::decode_checked(bytes, max_pixels)
            .map_err(|e| Error::new(e.code(), format!("{name}: {e}")))?;
        if let Some(first) = imgs.first() {
            let first: &crate::vision::GreyImage = first;
            if (img.width, img.height) != (first.width, first.height) {
                return Err(Error::new(
                    ErrorCode::BadArgument,
                    format!(
                        "{name} is {}×{}, the first frame {}×{}: every frame must come from the same camera",
                        img.width, img.height, first.width, first.height
                    ),
                ));
            }
        }
        imgs.push(img);
    }
    let mean = crate::vision::threshold::average_frames(&imgs)?;
    let n = imgs.len();
    let frame_noise_sigma = (n >= 2).then(|| {
        let mut sd: Vec<f64> = (0..mean.data.len())
            .map(|i| {
                let m = imgs.iter().map(|f| f.data[i] as f64).sum::<f64>() / n as f64;
                (imgs.iter().map(|f| (f.data[i] as f64 - m).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt()
            })
            .collect();
        let k = sd.len() / 2;
        *sd.select_nth_unstable_by(k, f64::total_cmp).1
    });
    let answer = BackgroundAnswer {
        frames: n,
        width_px: mean.width,
        height_px: mean.height,
        mean_grey: mean.data.iter().map(|&v| v as f64).sum::<f64>() / mean.data.len().max(1) as f64,
        frame_noise_sigma,
        written: None,
    };
    Ok((crate::vision::encode_png(&mean)?, answer))
}
