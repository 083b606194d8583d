//! AprilTag images and poses: both planar candidates (IPPE), ambiguity and covariance as outputs.
//!
//! Tag frame (ours): origin at the tag centre, x right, y up (toward the top of the printed tag), z out
//! of the tag toward the camera. The tag size is the side of the black square (AprilTag convention).
//! The library's corners p0..p3 are the printed tag's bottom-left, bottom-right, top-right, top-left,
//! i.e. (−s/2, −s/2), (s/2, −s/2), (s/2, s/2), (−s/2, s/2) in our tag frame.

use super::{backend, GreyImage, TagDetection, VisionError};
use crate::geometry::camera::CameraModel;
use crate::geometry::frames::{matrix_from_rotvec, rotation_angle, Camera, Tag, Transform};
use nalgebra::{SMatrix, SVector, Vector2, Vector3};
use opencv::core::{Mat, Point2d, Point3d, Vector};
use opencv::prelude::*;

/// Candidates whose reprojection-error ratio best/second is above this are ambiguous: the lower error
/// does not safely pick the right one.
pub const AMBIGUITY_RATIO: f64 = 0.3;
/// Candidates closer than this in rotation are the near-fronto-parallel flip pair: corner errors of a
/// fraction of a pixel move the lower-error choice between them (seen on rendered 20 mm tags at 0.6 m
/// with error ratios down to 0.08), so they are always reported as ambiguous unless a prior decides.
pub const AMBIGUITY_SEPARATION_DEG: f64 = 20.0;

/// A tag family's printed image: id's code with its white border, one pixel per bit cell, plus
/// (total width, black-square width) in cells.
pub fn tag_image(family: super::TagFamily, id: u32) -> Result<(GreyImage, u32, u32), VisionError> {
    use apriltag_sys as sys;
    let (create, destroy) = family.c_functions();
    // SAFETY: the family is created and destroyed here; the image is copied before it is freed.
    unsafe {
        let fam = create();
        if fam.is_null() {
            return Err(VisionError::Detector("family could not be created".into()));
        }
        let ncodes = (*fam).ncodes;
        if id >= ncodes {
            destroy(fam);
            return Err(VisionError::BadArgument(format!(
                "{family} has ids 0–{}, not {id}",
                ncodes - 1
            )));
        }
        let (tw, wb) = ((*fam).total_width as u32, (*fam).width_at_border as u32);
        let im = sys::apriltag_to_image(fam, id as i32);
        let out = if im.is_null() {
            Err(VisionError::Detector("apriltag_to_image failed".into()))
        } else {
            let (w, h, stride) = ((*im).width as usize, (*im).height as usize, (*im).stride as usize);
            let buf = std::slice::from_raw_parts((*im).buf, stride * h);
            let mut data = Vec::with_capacity(w * h);
            for r in 0..h {
                data.extend_from_slice(&buf[r * stride..r * stride + w]);
            }
            sys::image_u8_destroy(im);
            Ok((
                GreyImage {
                    width: w,
                    height: h,
                    data,
                },
                tw,
                wb,
            ))
        };
        destroy(fam);
        out
    }
}

/// Corners of a tag of side `s` in our tag frame, in the library's corner order.
pub fn tag_corners(s: f64) -> [Vector3<f64>; 4] {
    let h = s / 2.0;
    [
        Vector3::new(-h, -h, 0.0),
        Vector3::new(h, -h, 0.0),
        Vector3::new(h, h, 0.0),
        Vector3::new(-h, h, 0.0),
    ]
}

/// One pose candidate.
#[derive(Debug, Clone)]
pub struct Candidate {
    pub camera_from_tag: Transform<Camera, Tag>,
    /// RMS corner reprojection error (px) through the full camera model.
    pub reprojection_px: f64,
}

/// Which rule chose the reported pose.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ChosenBy {
    LowerError,
    PlanePrior,
    OnlyCandidate,
}

/// A tag's pose with its alternatives and uncertainty.
#[derive(Debug, Clone)]
pub struct TagPose {
    pub id: usize,
    pub tag_size_m: f64,
    pub camera_from_tag: Transform<Camera, Tag>,
    pub reprojection_px: f64,
    /// best / second reprojection error (0 … 1; 1 = indistinguishable).
    pub ambiguity_ratio: f64,
    /// Rotation between the two candidates (deg).
    pub candidate_separation_deg: f64,
    pub ambiguous: bool,
    pub chosen_by: ChosenBy,
    /// Both IPPE candidates, lower error first.
    pub candidates: Vec<Candidate>,
    /// Corner noise σ used (px).
    pub corner_sigma_px: f64,
    /// 6×6 covariance of [δθ (rad, left perturbation, camera axes), δt (m, camera axes)], row-major.
    pub covariance: Vec<Vec<f64>>,
    /// √trace of the translation and rotation blocks.
    pub position_sigma_m: f64,
    pub rotation_sigma_rad: f64,
}

fn rms_reprojection(
    cam: &CameraModel,
    t: &Transform<Camera, Tag>,
    obj: &[Vector3<f64>],
    img: &[[f64; 2]],
) -> f64 {
    let mut s = 0.0;
    for (o, p) in obj.iter().zip(img) {
        match cam.project(&t.transform_point(o)) {
            Ok(q) => s += (q.x - p[0]).powi(2) + (q.y - p[1]).powi(2),
            Err(_) => return f64::INFINITY,
        }
    }
    (s / obj.len() as f64).sqrt()
}

/// Pixel reprojection Jacobian (2n × 6) at `t` for [δθ, δt] (left perturbation in camera axes).
fn jacobian(cam: &CameraModel, t: &Transform<Camera, Tag>, obj: &[Vector3<f64>]) -> nalgebra::DMatrix<f64> {
    let n = obj.len();
    let mut j = nalgebra::DMatrix::zeros(2 * n, 6);
    let h = 1e-7;
    for k in 0..6 {
        let mut d = [0.0; 6];
        let f = |sign: f64, d: &mut [f64; 6]| {
            d[k] = sign * h;
            // cannot fire: a perturbation of ±1e-7 is finite.
            let r = matrix_from_rotvec([d[0], d[1], d[2]]).expect("finite") * t.rotation();
            let p = t.translation() + Vector3::new(d[3], d[4], d[5]);
            Transform::<Camera, Tag>::from_parts_unchecked(r, p)
        };
        let tp = f(1.0, &mut d);
        let tm = f(-1.0, &mut d);
        for (i, o) in obj.iter().enumerate() {
            let a = cam.project(&tp.transform_point(o)).unwrap_or(Vector2::zeros());
            let b = cam.project(&tm.transform_point(o)).unwrap_or(Vector2::zeros());
            j[(2 * i, k)] = (a.x - b.x) / (2.0 * h);
            j[(2 * i + 1, k)] = (a.y - b.y) / (2.0 * h);
        }
    }
    j
}

/// Σ = σ²(JᵀJ)⁻¹ as rows, and √trace of its rotation and translation blocks.
fn covariance(j: &nalgebra::DMatrix<f64>, sigma: f64) -> (Vec<Vec<f64>>, f64, f64) {
    let jtj: SMatrix<f64, 6, 6> = SMatrix::from_iterator((j.transpose() * j).iter().copied());
    let cov = jtj
        .try_inverse()
        .map(|m| m * sigma * sigma)
        .unwrap_or_else(|| SMatrix::from_element(f64::INFINITY));
    let tr = |o: usize| (cov[(o, o)] + cov[(o + 1, o + 1)] + cov[(o + 2, o + 2)]).sqrt();
    (
        (0..6).map(|r| (0..6).map(|c| cov[(r, c)]).collect()).collect(),
        tr(0),
        tr(3),
    )
}

/// Pose estimation settings.
#[derive(Debug, Clone, Copy)]
pub struct PoseConfig {
    /// Corner noise σ (px) for the covariance; None: estimated from the residuals (2 degrees of
    /// freedom per tag — noisy; configure it for trustworthy covariances).
    pub corner_sigma_px: Option<f64>,
    /// The plane normal in camera axes (unit), for tags known to lie on the work plane.
    pub plane_normal_camera: Option<Vector3<f64>>,
}

/// IPPE pose of one detection (corners in OpenCV pixels, distorted).
pub fn estimate(
    cam: &CameraModel,
    det: &TagDetection,
    tag_size_m: f64,
    cfg: &PoseConfig,
) -> Result<TagPose, VisionError> {
    if !(tag_size_m.is_finite() && tag_size_m > 0.0) {
        return Err(VisionError::BadArgument(format!(
            "tag size must be > 0, got {tag_size_m}"
        )));
    }
    let obj = tag_corners(tag_size_m);
    let norm = normalised_corners(cam, det)?;
    let cands = ippe_candidates(cam, det, &obj, &norm)?;
    let choice = choose(&cands, cfg);
    let (tf, err) = cands[choice.index];
    let j = jacobian(cam, &tf, &obj);
    let sigma = cfg.corner_sigma_px.unwrap_or_else(|| {
        // 8 residuals − 6 parameters = 2 degrees of freedom.
        (4.0 * err * err * 2.0 / 2.0).sqrt().max(0.01)
    });
    let (cov, rotation_sigma_rad, position_sigma_m) = covariance(&j, sigma);
    Ok(TagPose {
        id: det.id,
        tag_size_m,
        camera_from_tag: tf,
        reprojection_px: err,
        ambiguity_ratio: choice.ratio,
        candidate_separation_deg: choice.separation_deg,
        ambiguous: choice.ambiguous,
        chosen_by: choice.by,
        candidates: cands
            .iter()
            .map(|(t, e)| Candidate {
                camera_from_tag: *t,
                reprojection_px: *e,
            })
            .collect(),
        corner_sigma_px: sigma,
        covariance: cov,
        position_sigma_m,
        rotation_sigma_rad,
    })
}

/// The detection's corners undistorted and normalised (the library's order).
fn normalised_corners(cam: &CameraModel, det: &TagDetection) -> Result<[[f64; 2]; 4], VisionError> {
    let mut norm = [[0.0; 2]; 4];
    for (k, c) in det.corners_px.iter().enumerate() {
        let n = cam
            .undistort_normalized(Vector2::new(c[0], c[1]))
            .map_err(|e| VisionError::BadArgument(format!("corner {k}: {e}")))?;
        norm[k] = [n.x, n.y];
    }
    Ok(norm)
}

/// Pose candidates with their reprojection RMS (px), best first.
type Candidates = Vec<(Transform<Camera, Tag>, f64)>;

/// IPPE's candidate poses in front of the camera, from the tag's corners `obj` and the detection's
/// normalised corners `norm`; none in front is an error.
fn ippe_candidates(
    cam: &CameraModel,
    det: &TagDetection,
    obj: &[Vector3<f64>; 4],
    norm: &[[f64; 2]; 4],
) -> Result<Candidates, VisionError> {
    // IPPE_SQUARE order (top-left, top-right, bottom-right, bottom-left).
    let order = [3usize, 2, 1, 0];
    let op: Vector<Point3d> = order
        .iter()
        .map(|&k| Point3d::new(obj[k].x, obj[k].y, 0.0))
        .collect();
    let ip: Vector<Point2d> = order
        .iter()
        .map(|&k| Point2d::new(norm[k][0], norm[k][1]))
        .collect();
    let k_id =
        Mat::from_slice_2d(&[[1.0f64, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]).map_err(backend)?;
    let mut rvecs: Vector<Mat> = Vector::new();
    let mut tvecs: Vector<Mat> = Vector::new();
    let mut errs = Mat::default();
    opencv::calib3d::solve_pnp_generic(
        &op,
        &ip,
        &k_id,
        &Mat::default(),
        &mut rvecs,
        &mut tvecs,
        false,
        opencv::calib3d::SolvePnPMethod::SOLVEPNP_IPPE_SQUARE,
        &Mat::default(),
        &Mat::default(),
        &mut errs,
    )
    .map_err(backend)?;
    let px: Vec<[f64; 2]> = det.corners_px.to_vec();
    let mut cands: Candidates = Vec::new();
    for (rv, tv) in rvecs.iter().zip(tvecs.iter()) {
        let r: Vec<f64> = (0..3)
            .map(|i| rv.at::<f64>(i).copied())
            .collect::<Result<_, _>>()
            .map_err(backend)?;
        let t: Vec<f64> = (0..3)
            .map(|i| tv.at::<f64>(i).copied())
            .collect::<Result<_, _>>()
            .map_err(backend)?;
        let rot =
            matrix_from_rotvec([r[0], r[1], r[2]]).map_err(|e| VisionError::BadArgument(e.to_string()))?;
        let tf = Transform::<Camera, Tag>::from_parts_unchecked(rot, Vector3::new(t[0], t[1], t[2]));
        if tf.translation().z <= 0.0 {
            continue;
        }
        let e = rms_reprojection(cam, &tf, obj, &px);
        cands.push((tf, e));
    }
    if cands.is_empty() {
        return Err(VisionError::BadArgument(format!(
            "tag {}: no pose in front of the camera",
            det.id
        )));
    }
    cands.sort_by(|a, b| a.1.total_cmp(&b.1));
    Ok(cands)
}

/// Which candidate is reported, by which rule, and how ambiguous the choice is.
struct Choice {
    index: usize,
    by: ChosenBy,
    /// Best error over second best (0 with one candidate).
    ratio: f64,
    /// Rotation between the two best (degrees; infinite with one candidate).
    separation_deg: f64,
    ambiguous: bool,
}

/// The candidate to report (`cands` best first): the lower error, unless the two are ambiguous and
/// the plane prior decides (one within 10° of the plane normal, the other not).
fn choose(cands: &[(Transform<Camera, Tag>, f64)], cfg: &PoseConfig) -> Choice {
    let ratio = if cands.len() > 1 {
        cands[0].1 / cands[1].1.max(1e-300)
    } else {
        0.0
    };
    let separation_deg = if cands.len() > 1 {
        rotation_error(&cands[0].0, &cands[1].0).to_degrees()
    } else {
        f64::INFINITY
    };
    let mut ambiguous =
        cands.len() > 1 && (ratio > AMBIGUITY_RATIO || separation_deg < AMBIGUITY_SEPARATION_DEG);
    let mut chosen = 0;
    let mut chosen_by = if cands.len() > 1 {
        ChosenBy::LowerError
    } else {
        ChosenBy::OnlyCandidate
    };
    if ambiguous {
        if let Some(nrm) = cfg.plane_normal_camera {
            let ang = |t: &Transform<Camera, Tag>| t.rotation().column(2).dot(&nrm).clamp(-1.0, 1.0).acos();
            let (a0, a1) = (ang(&cands[0].0), ang(&cands[1].0));
            // Decisive when one candidate is within 10° of the plane normal and the other is not.
            if (a0 < 10f64.to_radians()) != (a1 < 10f64.to_radians()) {
                chosen = if a0 < a1 { 0 } else { 1 };
                chosen_by = ChosenBy::PlanePrior;
                ambiguous = false;
            }
        }
    }
    Choice {
        index: chosen,
        by: chosen_by,
        ratio,
        separation_deg,
        ambiguous,
    }
}

/// Squared Mahalanobis distance of `truth` from the estimate under its covariance.
pub fn mahalanobis2(pose: &TagPose, truth: &Transform<Camera, Tag>) -> f64 {
    let est = pose.camera_from_tag;
    let dr = truth.rotation() * est.rotation().transpose();
    let w = crate::geometry::frames::rotvec_from_matrix(&dr);
    let dt = truth.translation() - est.translation();
    let e = SVector::<f64, 6>::from_column_slice(&[w[0], w[1], w[2], dt.x, dt.y, dt.z]);
    let cov = SMatrix::<f64, 6, 6>::from_fn(|r, c| pose.covariance[r][c]);
    match cov.try_inverse() {
        Some(inv) => (e.transpose() * inv * e)[0],
        None => f64::INFINITY,
    }
}

/// Rotation angle between two tag poses (rad).
pub fn rotation_error(a: &Transform<Camera, Tag>, b: &Transform<Camera, Tag>) -> f64 {
    rotation_angle(&(a.rotation().transpose() * b.rotation()))
}

/// A rigid set of tags with a known layout (a fixture, the work plane, a part).
#[derive(Debug, Clone)]
pub struct Bundle {
    pub name: String,
    /// (tag id, tag size, ^bundle T_tag).
    pub tags: Vec<(usize, f64, Transform<crate::geometry::frames::Any, Tag>)>,
}

/// One pose from every corner of the bundle's detected tags: PnP (Levenberg–Marquardt) on undistorted
/// corners, started from the best single-tag pose; covariance from the joint reprojection Jacobian.
/// Returns None when no tag of the bundle was detected.
pub fn estimate_bundle(
    cam: &CameraModel,
    dets: &[TagDetection],
    bundle: &Bundle,
    cfg: &PoseConfig,
) -> Result<Option<BundlePose>, VisionError> {
    let BundleCorners {
        obj,
        img,
        norm,
        best,
        mut used,
    } = bundle_corners(cam, dets, bundle, cfg)?;
    let Some((_, init)) = best else { return Ok(None) };
    let tf = bundle_pnp(&init, &obj, &norm)?;
    let err = rms_reprojection(cam, &tf, &obj, &img);
    let j = jacobian(cam, &tf, &obj);
    let dof = (2 * obj.len()).saturating_sub(6).max(1) as f64;
    let sigma = cfg
        .corner_sigma_px
        .unwrap_or_else(|| (obj.len() as f64 * err * err / dof).sqrt().max(0.01));
    let (cov, rotation_sigma_rad, position_sigma_m) = covariance(&j, sigma);
    used.sort_unstable();
    Ok(Some(BundlePose {
        name: bundle.name.clone(),
        tag_ids: used,
        camera_from_bundle: tf.identify_src(),
        reprojection_px: err,
        covariance: cov,
        position_sigma_m,
        rotation_sigma_rad,
    }))
}

/// The corners of a bundle's detected tags: in the bundle frame (`obj`), in the image (`img`, px)
/// and undistorted-normalised (`norm`); the best single-tag pose of the bundle (reprojection px,
/// `camera_from_bundle`) and the tags used, in the bundle's order.
struct BundleCorners {
    obj: Vec<Vector3<f64>>,
    img: Vec<[f64; 2]>,
    norm: Vec<[f64; 2]>,
    best: Option<(f64, Transform<Camera, crate::geometry::frames::Any>)>,
    used: Vec<usize>,
}

/// Collects the corners of the bundle's tags among `dets`, and its pose from each tag alone.
fn bundle_corners(
    cam: &CameraModel,
    dets: &[TagDetection],
    bundle: &Bundle,
    cfg: &PoseConfig,
) -> Result<BundleCorners, VisionError> {
    let mut c = BundleCorners {
        obj: Vec::new(),
        img: Vec::new(),
        norm: Vec::new(),
        best: None,
        used: Vec::new(),
    };
    for (id, size, bundle_from_tag) in &bundle.tags {
        let Some(d) = dets.iter().find(|d| d.id == *id) else {
            continue;
        };
        c.used.push(*id);
        for (k, o) in tag_corners(*size).iter().enumerate() {
            c.obj.push(bundle_from_tag.transform_point(o));
            c.img.push(d.corners_px[k]);
            let n = cam
                .undistort_normalized(Vector2::new(d.corners_px[k][0], d.corners_px[k][1]))
                .map_err(|e| VisionError::BadArgument(e.to_string()))?;
            c.norm.push([n.x, n.y]);
        }
        if let Ok(p) = estimate(cam, d, *size, cfg) {
            let camera_from_bundle: Transform<Camera, crate::geometry::frames::Any> =
                p.camera_from_tag * bundle_from_tag.inverse();
            if c.best.as_ref().is_none_or(|b| p.reprojection_px < b.0) {
                c.best = Some((p.reprojection_px, camera_from_bundle));
            }
        }
    }
    Ok(c)
}

/// The bundle's pose from all its corners (`obj` in the bundle frame, `norm` undistorted and
/// normalised): iterative PnP started from `init`.
fn bundle_pnp(
    init: &Transform<Camera, crate::geometry::frames::Any>,
    obj: &[Vector3<f64>],
    norm: &[[f64; 2]],
) -> Result<Transform<Camera, Tag>, VisionError> {
    let op: Vector<Point3d> = obj.iter().map(|o| Point3d::new(o.x, o.y, o.z)).collect();
    let ip: Vector<Point2d> = norm.iter().map(|n| Point2d::new(n[0], n[1])).collect();
    let k_id =
        Mat::from_slice_2d(&[[1.0f64, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]).map_err(backend)?;
    let rv0 = crate::geometry::frames::rotvec_from_matrix(init.rotation());
    let mut rvec = Mat::from_slice(&rv0)
        .map_err(backend)?
        .try_clone()
        .map_err(backend)?;
    let t0 = init.translation();
    let mut tvec = Mat::from_slice(&[t0.x, t0.y, t0.z])
        .map_err(backend)?
        .try_clone()
        .map_err(backend)?;
    opencv::calib3d::solve_pnp(
        &op,
        &ip,
        &k_id,
        &Mat::default(),
        &mut rvec,
        &mut tvec,
        true,
        opencv::calib3d::SOLVEPNP_ITERATIVE,
    )
    .map_err(backend)?;
    let g = |m: &Mat, i: i32| m.at::<f64>(i).copied().map_err(backend);
    let rot = matrix_from_rotvec([g(&rvec, 0)?, g(&rvec, 1)?, g(&rvec, 2)?])
        .map_err(|e| VisionError::BadArgument(e.to_string()))?;
    Ok(Transform::<Camera, Tag>::from_parts_unchecked(
        rot,
        Vector3::new(g(&tvec, 0)?, g(&tvec, 1)?, g(&tvec, 2)?),
    ))
}

/// The joint pose of a bundle.
#[derive(Debug, Clone)]
pub struct BundlePose {
    pub name: String,
    /// Ids that contributed corners, sorted.
    pub tag_ids: Vec<usize>,
    pub camera_from_bundle: Transform<Camera, crate::geometry::frames::Bundle>,
    pub reprojection_px: f64,
    pub covariance: Vec<Vec<f64>>,
    pub position_sigma_m: f64,
    pub rotation_sigma_rad: f64,
}
