//! Joint maximum-likelihood refinement of a hand-eye calibration: both unknowns at once — X
//! (flange_from_camera, or base_from_camera) and Y (base_from_target, or flange_from_target) — from
//! the measurement model `camera_from_target_i = X⁻¹ · A_i · Y` with `A_i = base_from_flange_i⁻¹`
//! (eye-in-hand) or `A_i = base_from_flange_i` (eye-to-hand).
//!
//! Residual of sample i (6 values, camera frame): the rotation vector of `R_pred · R_measᵀ` and the
//! translation difference `t_pred − t_meas` — a target pose measured with independent rotation noise
//! about the target's origin and translation noise of that origin, which is how a PnP pose errs.
//! Weights: 1/σ per sample when the samples state their σ, else one σ for all rotations and one for
//! all translations estimated from the residuals (the ML estimate with n·3 − 6 degrees of freedom
//! each). Robust loss: Huber on each sample's normalised residual length (k = [`HUBER_K`]), by
//! iteratively reweighted Levenberg–Marquardt, so one bad sample cannot pull the result.
//!
//! Perturbation convention (also of the covariances): `X_true = (R · exp([ω]×), t + v)` — the
//! rotation error ω in X's own (child) frame, the translation error v in its parent frame; the 6×6
//! covariance is ordered (ωx, ωy, ωz, vx, vy, vz) in rad² and m². It is `(JᵀWJ)⁻¹` at the optimum
//! with the normalised residuals (so already scaled by the residual σ when that was estimated).

use crate::geometry::camera::CameraModel;
use crate::geometry::frames::{matrix_from_rotvec, rotvec_from_matrix, Any, Transform};
use nalgebra::{DMatrix, DVector, Matrix3, SMatrix, Vector3};

/// A 6×6 covariance (ω then v; rad², m²).
pub type Cov6 = SMatrix<f64, 6, 6>;

/// The refinement's name among the methods.
pub const METHOD: &str = "joint_ml";

/// Huber threshold on a sample's normalised residual length (in σ).
pub const HUBER_K: f64 = 3.0;
/// Levenberg–Marquardt iterations per reweighting, and reweightings.
const LM_ITERS: usize = 30;
const OUTER_ITERS: usize = 6;
/// Central-difference step for the Jacobian (rad or m).
const STEP: f64 = 1e-7;

/// A target's points as the camera saw them: where they are on the target (m) and where in the
/// image (px, OpenCV convention). With a camera model, such a sample is refined on its reprojection
/// error instead of on its pose.
#[derive(Debug, Clone, PartialEq)]
pub struct Points {
    pub target_m: Vec<Vector3<f64>>,
    pub image_px: Vec<nalgebra::Vector2<f64>>,
}

/// One measurement with its noise, when known.
#[derive(Debug, Clone)]
pub struct Measurement {
    /// A_i as above.
    pub a: Transform<Any, Any>,
    pub camera_from_target: Transform<Any, Any>,
    /// Per-axis σ of the target's rotation (rad) and of its position (m); None: estimated.
    pub sigma: Option<(f64, f64)>,
    /// The image points, when the sample carries them.
    pub points: Option<std::sync::Arc<Points>>,
}

/// The refined pair and its uncertainty.
#[derive(Debug, Clone)]
pub struct Refined {
    pub x: Transform<Any, Any>,
    pub y: Transform<Any, Any>,
    pub cov_x: Cov6,
    pub cov_y: Cov6,
    /// Per-axis σ of the measurements (rad, m): as stated, or as estimated from the residuals.
    pub sigma_rotation_rad: f64,
    pub sigma_position_m: f64,
    /// σ of an image point (px) estimated from the reprojection residuals; None when no sample was
    /// refined on its image points.
    pub sigma_px: Option<f64>,
    /// Samples refined on their image points (the rest on their poses).
    pub on_points: usize,
    /// Whether σ was estimated from the residuals (the samples did not all state theirs).
    pub sigma_estimated: bool,
    /// Σ of squared normalised residuals over its degrees of freedom (≈ 1 when the stated σ is right).
    pub reduced_chi2: f64,
    /// Samples the robust loss down-weighted (normalised residual beyond [`HUBER_K`]).
    pub downweighted: Vec<usize>,
}

fn perturb(t: &Transform<Any, Any>, d: &[f64]) -> Transform<Any, Any> {
    // cannot fail: the rotation vector is finite (a solver step).
    let r = matrix_from_rotvec([d[0], d[1], d[2]]).unwrap_or_else(|_| Matrix3::identity());
    Transform::from_parts_unchecked(t.rotation() * r, t.translation() + Vector3::new(d[3], d[4], d[5]))
}

fn residual(x: &Transform<Any, Any>, y: &Transform<Any, Any>, m: &Measurement) -> [f64; 6] {
    let p = x.inverse() * m.a * *y;
    let w = rotvec_from_matrix(&(p.rotation() * m.camera_from_target.rotation().transpose()));
    let d = p.translation() - m.camera_from_target.translation();
    [w[0], w[1], w[2], d.x, d.y, d.z]
}

/// The rotation-averaged Y implied by X over the samples (the start for the refinement).
fn mean_y(x: &Transform<Any, Any>, ms: &[Measurement]) -> Transform<Any, Any> {
    let mut rs = Matrix3::zeros();
    let mut ts = Vector3::zeros();
    for m in ms {
        let y = m.a.inverse() * *x * m.camera_from_target;
        rs += y.rotation();
        ts += y.translation();
    }
    let svd = rs.svd(true, true);
    let (u, vt) = (
        svd.u.unwrap_or_else(Matrix3::identity),
        svd.v_t.unwrap_or_else(Matrix3::identity),
    );
    let mut r = u * vt;
    if r.determinant() < 0.0 {
        let mut u2 = u;
        u2.column_mut(2).neg_mut();
        r = u2 * vt;
    }
    Transform::from_parts_unchecked(r, ts / ms.len() as f64)
}

struct Problem<'a> {
    ms: &'a [Measurement],
    camera: Option<&'a CameraModel>,
    /// Per pose sample (σ_rot, σ_pos); one σ for every image point; the robust weights.
    sig: Vec<(f64, f64)>,
    sig_px: f64,
    w: Vec<f64>,
}

/// A reprojection that fails (a point behind the camera) counts as this far off (px).
const BEHIND_PX: f64 = 1e3;

impl Problem<'_> {
    fn points(&self, i: usize) -> Option<&Points> {
        self.camera.and(self.ms[i].points.as_deref())
    }

    /// Sample i's residual, divided by its σ, not weighted.
    fn sample(&self, x: &Transform<Any, Any>, y: &Transform<Any, Any>, i: usize) -> Vec<f64> {
        let m = &self.ms[i];
        match (self.camera, self.points(i)) {
            (Some(cam), Some(pts)) => {
                let p = x.inverse() * m.a * *y;
                let mut r = Vec::with_capacity(2 * pts.target_m.len());
                for (t, u) in pts.target_m.iter().zip(&pts.image_px) {
                    match cam.project(&p.transform_point(t)) {
                        Ok(q) => r.extend([(q.x - u.x) / self.sig_px, (q.y - u.y) / self.sig_px]),
                        Err(_) => r.extend([BEHIND_PX / self.sig_px; 2]),
                    }
                }
                r
            }
            _ => {
                let e = residual(x, y, m);
                let (sr, st) = self.sig[i];
                vec![e[0] / sr, e[1] / sr, e[2] / sr, e[3] / st, e[4] / st, e[5] / st]
            }
        }
    }

    fn normalised(&self, x: &Transform<Any, Any>, y: &Transform<Any, Any>) -> DVector<f64> {
        let mut r = Vec::new();
        for i in 0..self.ms.len() {
            let sw = self.w[i].sqrt();
            r.extend(self.sample(x, y, i).into_iter().map(|v| v * sw));
        }
        DVector::from_vec(r)
    }

    fn at(&self, x: &Transform<Any, Any>, y: &Transform<Any, Any>, d: &DVector<f64>) -> DVector<f64> {
        let d: Vec<f64> = d.iter().copied().collect();
        self.normalised(&perturb(x, &d[0..6]), &perturb(y, &d[6..12]))
    }

    fn jacobian(&self, x: &Transform<Any, Any>, y: &Transform<Any, Any>) -> DMatrix<f64> {
        let n = self.normalised(x, y).len();
        let mut j = DMatrix::zeros(n, 12);
        for k in 0..12 {
            let mut d = DVector::zeros(12);
            d[k] = STEP;
            let a = self.at(x, y, &d);
            d[k] = -STEP;
            let b = self.at(x, y, &d);
            j.set_column(k, &((a - b) / (2.0 * STEP)));
        }
        j
    }

    /// Levenberg–Marquardt from (x, y) with the current σ and weights.
    fn solve(
        &self,
        mut x: Transform<Any, Any>,
        mut y: Transform<Any, Any>,
    ) -> (Transform<Any, Any>, Transform<Any, Any>) {
        let mut lambda = 1e-3;
        let mut cost = self.normalised(&x, &y).norm_squared();
        for _ in 0..LM_ITERS {
            let j = self.jacobian(&x, &y);
            let r = self.normalised(&x, &y);
            let jtj = j.transpose() * &j;
            let g = j.transpose() * r;
            let mut improved = false;
            for _ in 0..10 {
                let mut a = jtj.clone();
                for k in 0..12 {
                    a[(k, k)] += lambda * jtj[(k, k)].max(1e-12);
                }
                let Some(step) = a.lu().solve(&(-&g)) else {
                    lambda *= 10.0;
                    continue;
                };
                let s: Vec<f64> = step.iter().copied().collect();
                let (x2, y2) = (perturb(&x, &s[0..6]), perturb(&y, &s[6..12]));
                let c2 = self.normalised(&x2, &y2).norm_squared();
                if c2.is_finite() && c2 < cost {
                    let gain = (cost - c2) / cost.max(1e-300);
                    x = x2;
                    y = y2;
                    cost = c2;
                    lambda = (lambda / 10.0).max(1e-12);
                    improved = true;
                    if gain < 1e-12 || step.norm() < 1e-13 {
                        return (x, y);
                    }
                    break;
                }
                lambda *= 10.0;
            }
            if !improved {
                break;
            }
        }
        (x, y)
    }

    /// Re-estimates the σ of each residual kind from the weighted residuals (ML, each kind's share
    /// of the 12 parameters taken off its degrees of freedom); `pose_known`: the pose samples
    /// stated theirs. Returns whether a σ changed.
    fn reestimate(&mut self, x: &Transform<Any, Any>, y: &Transform<Any, Any>, pose_known: bool) -> bool {
        let n = self.ms.len();
        let (mut sr, mut st, mut npose, mut spx, mut npx) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for i in 0..n {
            let w = self.w[i];
            if self.points(i).is_some() {
                let r = self.sample(x, y, i);
                spx += w * r.iter().map(|v| (v * self.sig_px).powi(2)).sum::<f64>();
                npx += w * r.len() as f64;
            } else {
                let e = residual(x, y, &self.ms[i]);
                sr += w * (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]);
                st += w * (e[3] * e[3] + e[4] * e[4] + e[5] * e[5]);
                npose += w * 6.0;
            }
        }
        let total = (npose + npx).max(1.0);
        let mut changed = false;
        if npx > 0.0 {
            let dof = (npx - 12.0 * npx / total).max(1.0);
            let s = (spx / dof).sqrt().max(1e-6);
            changed |= (s / self.sig_px - 1.0).abs() > 1e-3;
            self.sig_px = s;
        }
        if npose > 0.0 && !pose_known {
            let dof = (npose / 2.0 - 6.0 * npose / total).max(1.0);
            let s = ((sr / dof).sqrt().max(1e-12), (st / dof).sqrt().max(1e-12));
            let old = self.sig.first().copied().unwrap_or(s);
            changed |= (s.0 / old.0 - 1.0).abs() > 1e-3 || (s.1 / old.1 - 1.0).abs() > 1e-3;
            self.sig = vec![s; n];
        }
        changed
    }

    /// Robust weights from the normalised residual lengths (Huber); returns whether a weight changed.
    fn reweight(&mut self, x: &Transform<Any, Any>, y: &Transform<Any, Any>) -> bool {
        let mut changed = false;
        for i in 0..self.ms.len() {
            let r = self.sample(x, y, i);
            let len = (r.iter().map(|v| v * v).sum::<f64>() / r.len().max(1) as f64).sqrt();
            let w = if len <= HUBER_K { 1.0 } else { HUBER_K / len };
            changed |= (w - self.w[i]).abs() > 1e-3;
            self.w[i] = w;
        }
        changed
    }

    /// The refinement's result at the converged (X, Y): their covariance from the normal equations
    /// (None when singular or not positive), the σ found and the samples weighted down.
    fn refined(&self, x: Transform<Any, Any>, y: Transform<Any, Any>, known: bool) -> Option<Refined> {
        let n = self.ms.len();
        let j = self.jacobian(&x, &y);
        let info = j.transpose() * &j;
        let cov = info.try_inverse()?;
        if cov.iter().any(|v| !v.is_finite()) || (0..12).any(|k| cov[(k, k)] <= 0.0) {
            return None;
        }
        let block = |o: usize| Cov6::from_fn(|r, c| cov[(o + r, o + c)]);
        let r = self.normalised(&x, &y);
        let reduced_chi2 = r.norm_squared() / (r.len() as f64 - 12.0).max(1.0);
        let downweighted = (0..n).filter(|&i| self.w[i] < 1.0).collect();
        let on_points = (0..n).filter(|&i| self.points(i).is_some()).count();
        let pose: Vec<(f64, f64)> = (0..n)
            .filter(|&i| self.points(i).is_none())
            .map(|i| self.sig[i])
            .collect();
        let rms = |f: fn(&(f64, f64)) -> f64| {
            if pose.is_empty() {
                0.0
            } else {
                (pose.iter().map(|s| f(s).powi(2)).sum::<f64>() / pose.len() as f64).sqrt()
            }
        };
        Some(Refined {
            x,
            y,
            cov_x: block(0),
            cov_y: block(6),
            sigma_rotation_rad: rms(|s| s.0),
            sigma_position_m: rms(|s| s.1),
            sigma_px: (on_points > 0).then_some(self.sig_px),
            on_points,
            sigma_estimated: !known,
            reduced_chi2,
            downweighted,
        })
    }
}

/// Refines (X, Y) from the closed-form X; None when the problem is degenerate (singular normal
/// equations), in which case the closed-form result stands. With `camera`, samples that carry image
/// points are refined on their reprojection error (pixels through the camera model); the others on
/// their poses.
pub fn refine(x0: &Transform<Any, Any>, ms: &[Measurement], camera: Option<&CameraModel>) -> Option<Refined> {
    let n = ms.len();
    if n < 3 {
        return None;
    }
    let with_points = |m: &Measurement| camera.is_some() && m.points.is_some();
    let known = ms.iter().filter(|m| !with_points(m)).all(|m| {
        m.sigma
            .is_some_and(|(r, t)| r > 0.0 && t > 0.0 && r.is_finite() && t.is_finite())
    });
    let y0 = mean_y(x0, ms);
    let mut p = Problem {
        ms,
        camera,
        sig: ms
            .iter()
            .map(|m| {
                if known {
                    m.sigma.unwrap_or((1.0, 1.0))
                } else {
                    (1.0, 1.0)
                }
            })
            .collect(),
        sig_px: 1.0,
        w: vec![1.0; n],
    };
    // Start σ: the scatter of the closed-form residuals.
    p.reestimate(x0, &y0, known);
    let (mut x, mut y) = (*x0, y0);
    for _ in 0..OUTER_ITERS {
        (x, y) = p.solve(x, y);
        let mut changed = p.reweight(&x, &y);
        changed |= p.reestimate(&x, &y, known);
        if !changed {
            break;
        }
    }
    p.refined(x, y, known)
}

/// The per-axis σ of a covariance's rotation (rad) and translation (m) parts.
pub fn axis_sigmas(c: &Cov6) -> ([f64; 3], [f64; 3]) {
    (
        [c[(0, 0)].sqrt(), c[(1, 1)].sqrt(), c[(2, 2)].sqrt()],
        [c[(3, 3)].sqrt(), c[(4, 4)].sqrt(), c[(5, 5)].sqrt()],
    )
}

/// √trace of a covariance's rotation (rad) and translation (m) blocks: the RMS length of the error.
pub fn rms_lengths(c: &Cov6) -> (f64, f64) {
    (
        (c[(0, 0)] + c[(1, 1)] + c[(2, 2)]).sqrt(),
        (c[(3, 3)] + c[(4, 4)] + c[(5, 5)]).sqrt(),
    )
}

/// The error of an estimate against the truth in the covariance's convention: (ω, v) with
/// `truth = (R · exp([ω]×), t + v)`.
pub fn error_of(estimate: &Transform<Any, Any>, truth: &Transform<Any, Any>) -> [f64; 6] {
    let w = rotvec_from_matrix(&(estimate.rotation().transpose() * truth.rotation()));
    let v = truth.translation() - estimate.translation();
    [w[0], w[1], w[2], v.x, v.y, v.z]
}
