//! Damped-least-squares (Levenberg–Marquardt) IK for any serial chain.
//!
//! Error: e = [p* − p ; log(R* Rᵀ)] in the base frame; step Δq = Jᵀ(JJᵀ + λ²I)⁻¹e with λ adapted
//! per iteration (accept → λ/3, reject → λ·4). Seeds are deterministic: the reference state, the
//! zero configuration, then a Halton sequence over each joint's range (clipped to ±π for revolute
//! joints) so that every branch has a chance to be found.

use super::dh::{fk_frames, jacobian_from_frames, Pose};
use super::robot::{JointType, Robot};
use nalgebra::{DMatrix, DVector, Vector3};

/// Converged when both the position (m) and rotation (rad) errors are below this.
pub const NUMERIC_TOL: f64 = 1e-12;
/// Iteration cap per seed.
const MAX_ITERS: usize = 60;
/// Number of Halton seeds (plus the reference and zero).
pub const HALTON_SEEDS: usize = 40;
/// A seed is abandoned early when its error after this many iterations is still above
/// `EARLY_ABORT_ERR`: it is heading for a local minimum far from any root.
const EARLY_ABORT_ITER: usize = 25;
const EARLY_ABORT_ERR: f64 = 1e-3;

fn rot_log(r: &nalgebra::Matrix3<f64>) -> Vector3<f64> {
    let rot = nalgebra::Rotation3::from_matrix_unchecked(*r);
    rot.scaled_axis()
}

fn pose_error(target: &Pose, cur: &Pose) -> DVector<f64> {
    let dp = target.p - cur.p;
    let w = rot_log(&(target.r * cur.r.transpose()));
    DVector::from_vec(vec![dp.x, dp.y, dp.z, w.x, w.y, w.z])
}

fn halton(index: usize, base: usize) -> f64 {
    let mut f = 1.0;
    let mut r = 0.0;
    let mut i = index;
    while i > 0 {
        f /= base as f64;
        r += f * (i % base) as f64;
        i /= base;
    }
    r
}

const PRIMES: [usize; 12] = [2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37];

/// Deterministic seed list.
pub fn seeds(robot: &Robot, reference: &[f64]) -> Vec<Vec<f64>> {
    let n = robot.dof();
    let mut out = vec![reference.to_vec(), vec![0.0; n]];
    for k in 1..=HALTON_SEEDS {
        out.push(
            (0..n)
                .map(|i| {
                    let j = &robot.joints[i];
                    let (lo, hi) = match j.kind {
                        JointType::Revolute => (j.min.max(-std::f64::consts::PI), j.max.min(std::f64::consts::PI)),
                        JointType::Prismatic => (j.min, j.max),
                    };
                    lo + (hi - lo) * halton(k, PRIMES[i % PRIMES.len()])
                })
                .collect(),
        );
    }
    out
}

/// Result of one solve from one seed.
pub struct Converged {
    pub q: Vec<f64>,
    pub iterations: usize,
}

/// Runs LM from one seed toward the last-frame pose `target`.
pub(crate) fn solve_from(robot: &Robot, target: &Pose, seed: &[f64]) -> Option<Converged> {
    let n = robot.dof();
    let mut q = DVector::from_column_slice(seed);
    let mut frames = fk_frames(robot, q.as_slice());
    let mut e = pose_error(target, frames.last().expect("frames"));
    let mut err = e.norm();
    let mut lambda = 1e-3;
    for it in 0..MAX_ITERS {
        if e.rows(0, 3).norm() < NUMERIC_TOL && e.rows(3, 3).norm() < NUMERIC_TOL {
            return Some(Converged { q: q.as_slice().to_vec(), iterations: it });
        }
        if it == EARLY_ABORT_ITER && err > EARLY_ABORT_ERR {
            return None;
        }
        let tip = frames.last().expect("frames").p;
        let j: DMatrix<f64> = jacobian_from_frames(robot, &frames, &tip);
        let jjt = &j * j.transpose();
        let mut improved = false;
        for _ in 0..8 {
            let mut a = jjt.clone();
            for d in 0..6 {
                a[(d, d)] += lambda * lambda;
            }
            let Some(chol) = a.cholesky() else {
                lambda *= 4.0;
                continue;
            };
            let dq = j.transpose() * chol.solve(&e);
            let q_new = &q + dq;
            let frames_new = fk_frames(robot, q_new.as_slice());
            let e_new = pose_error(target, frames_new.last().expect("frames"));
            let err_new = e_new.norm();
            if err_new.is_finite() && err_new < err {
                q = q_new;
                frames = frames_new;
                e = e_new;
                err = err_new;
                lambda = (lambda / 3.0).max(1e-9);
                improved = true;
                break;
            }
            lambda *= 4.0;
        }
        if !improved {
            break;
        }
    }
    let ok = e.rows(0, 3).norm() < 1e3 * NUMERIC_TOL && e.rows(3, 3).norm() < 1e3 * NUMERIC_TOL;
    let _ = n;
    ok.then(|| Converged { q: q.as_slice().to_vec(), iterations: MAX_ITERS })
}
