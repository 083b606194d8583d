//! Damped-least-squares (Levenberg–Marquardt) IK for any serial chain.
//!
//! Error: e = [p* − p ; log(R* Rᵀ)] in the base frame; step Δq = (JᵀJ + λ²I)⁻¹Jᵀe with λ adapted
//! per iteration (accept → λ/3, reject → λ·4). Seeds are deterministic: the reference state, the
//! zero configuration, then a Halton sequence over each joint's range (clipped to ±π for revolute
//! joints) so that every branch has a chance to be found.

use super::dh::{frames_fixed, jacobian_fixed, Pose};
use super::robot::{JointType, Robot};
use nalgebra::Vector3;

/// Converged when both the position (m) and rotation (rad) errors are below this.
pub const NUMERIC_TOL: f64 = 1e-12;
/// Iteration cap per seed.
const MAX_ITERS: usize = 200;
/// Number of Halton seeds (plus the reference and zero).
pub const HALTON_SEEDS: usize = 24;
/// A seed is abandoned early when its error after this many iterations is still above
/// `EARLY_ABORT_ERR`: it is heading for a local minimum far from any root.
const EARLY_ABORT_ITER: usize = 40;
const EARLY_ABORT_ERR: f64 = 1e-2;

/// Rotation vector of `r`, accurate near the identity (where acos-based formulas lose ~1e-8 rad).
fn rot_log(r: &nalgebra::Matrix3<f64>) -> Vector3<f64> {
    let v = 0.5
        * Vector3::new(
            r[(2, 1)] - r[(1, 2)],
            r[(0, 2)] - r[(2, 0)],
            r[(1, 0)] - r[(0, 1)],
        );
    let s = v.norm();
    let c = 0.5 * (r.trace() - 1.0);
    if c > 0.0 {
        let theta = s.atan2(c);
        if s < 1e-300 {
            v
        } else {
            v * (theta / s)
        }
    } else {
        // Beyond 90°: the axis from the symmetric part is well conditioned.
        nalgebra::Rotation3::from_matrix_unchecked(*r).scaled_axis()
    }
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
                        JointType::Revolute => {
                            (j.min.max(-std::f64::consts::PI), j.max.min(std::f64::consts::PI))
                        }
                        JointType::Prismatic => (j.min, j.max),
                    };
                    lo + (hi - lo) * halton(k, PRIMES[i % PRIMES.len()])
                })
                .collect(),
        );
    }
    out
}

/// Seeds derived from a found root by the branch flips of a 6R arm: elbow (q3 → −q3), wrist
/// (q4 + π, q5 → −q5, q6 + π), shoulder (q1 + π) and their combinations. Exact branch partners for
/// spherical wrists, good starting points for the rest (e.g. UR-type wrists).
fn flip_seeds(root: &[f64]) -> Vec<Vec<f64>> {
    if root.len() != 6 {
        return Vec::new();
    }
    let mut out = Vec::with_capacity(7);
    for mask in 1u8..8 {
        let mut q = root.to_vec();
        if mask & 1 != 0 {
            q[2] = -q[2];
        }
        if mask & 2 != 0 {
            q[3] += std::f64::consts::PI;
            q[4] = -q[4];
            q[5] += std::f64::consts::PI;
        }
        if mask & 4 != 0 {
            q[0] += std::f64::consts::PI;
        }
        out.push(q);
    }
    out
}

/// Two roots are the same when every joint agrees within this, modulo 2π for revolute joints.
const SAME_ROOT_TOL: f64 = 1e-6;

fn same_root(robot: &Robot, a: &[f64], b: &[f64]) -> bool {
    robot.joints.iter().zip(a.iter().zip(b)).all(|(j, (x, y))| {
        let d = x - y;
        match j.kind {
            JointType::Revolute => crate::geometry::frames::wrap_pi(d).abs() < SAME_ROOT_TOL,
            JointType::Prismatic => d.abs() < SAME_ROOT_TOL,
        }
    })
}

/// An upper bound on the number of IK roots from the chain's structure: a 6R arm with three
/// consecutive parallel joint axes (α = 0 twice in a row, e.g. UR arms) reduces to a planar 3R
/// problem and has at most 8; any other 6R chain at most 16. Other chains: no bound.
fn max_roots(robot: &Robot) -> usize {
    let j = &robot.joints;
    if robot.dof() != 6 || j.iter().any(|j| j.kind != JointType::Revolute) {
        return usize::MAX;
    }
    let parallel = |i: usize| j[i].sin_alpha.abs() < 1e-12;
    let three_parallel = match robot.convention {
        super::robot::DhConvention::StandardDh => (0..4).any(|i| parallel(i) && parallel(i + 1)),
        super::robot::DhConvention::ModifiedDh => (1..5).any(|i| parallel(i) && parallel(i + 1)),
    };
    if three_parallel {
        8
    } else {
        16
    }
}

/// Every root the solver finds for the last-frame pose `target`: LM from the deterministic seeds,
/// then from the branch flips of each new root until no new root appears. Order is deterministic.
pub(crate) fn solve_all(robot: &Robot, target: &Pose, reference: &[f64]) -> Vec<Vec<f64>> {
    let mut roots: Vec<Vec<f64>> = Vec::new();
    // (seed, parent index for flip seeds).
    let mut initial = seeds(robot, reference);
    initial.dedup();
    let mut queue: std::collections::VecDeque<(Vec<f64>, Option<usize>)> =
        initial.into_iter().map(|s| (s, None)).collect();
    let mut budget = 4 * (HALTON_SEEDS + 2);
    let max_roots = max_roots(robot);
    while let Some((seed, parent)) = queue.pop_front() {
        if budget == 0 || roots.len() >= max_roots {
            break;
        }
        budget -= 1;
        // Flip seeds run to convergence: their partner may be closer than KNOWN_ROOT_ABORT to
        // any known root (near-singular poses), and they converge in a few iterations.
        let known: &[Vec<f64>] = if parent.is_some() { &[] } else { &roots };
        let Some(c) = solve_from(robot, target, &seed, known, None) else {
            continue;
        };
        if roots.iter().any(|r| same_root(robot, r, &c.q)) {
            continue;
        }
        // Flip seeds go to the front: they converge in a few iterations to the partner branches.
        // Every new root is flipped, flips of flips included: restricting flips to roots from
        // plain seeds halves the time but missed ~0.15 % of UR5e branches in the round-trip test.
        for f in flip_seeds(&c.q).into_iter().rev() {
            if !roots.iter().any(|r| same_root(robot, r, &f)) {
                queue.push_front((f, Some(roots.len())));
            }
        }
        roots.push(c.q);
    }
    roots
}

/// Result of one solve from one seed.
pub struct Converged {
    pub q: Vec<f64>,
    pub iterations: usize,
}

/// A run is abandoned when every joint is within this of a root already found: it is converging
/// to a known branch (saves most of the cost of redundant seeds).
const KNOWN_ROOT_ABORT: f64 = 0.05;

/// Runs LM from one seed toward the last-frame pose `target`, abandoning it when it heads for
/// one of `known`.
/// `skip` names the root in `known` the run may approach (the parent of a flip seed).
pub(crate) fn solve_from(
    robot: &Robot,
    target: &Pose,
    seed: &[f64],
    known: &[Vec<f64>],
    skip: Option<usize>,
) -> Option<Converged> {
    let k = Known { roots: known, skip };
    match robot.dof() {
        1 => lm::<1>(robot, target, seed, &k),
        2 => lm::<2>(robot, target, seed, &k),
        3 => lm::<3>(robot, target, seed, &k),
        4 => lm::<4>(robot, target, seed, &k),
        5 => lm::<5>(robot, target, seed, &k),
        6 => lm::<6>(robot, target, seed, &k),
        7 => lm::<7>(robot, target, seed, &k),
        8 => lm::<8>(robot, target, seed, &k),
        9 => lm::<9>(robot, target, seed, &k),
        10 => lm::<10>(robot, target, seed, &k),
        11 => lm::<11>(robot, target, seed, &k),
        // Robot files are limited to 12 joints.
        _ => lm::<12>(robot, target, seed, &k),
    }
}

struct Known<'a> {
    roots: &'a [Vec<f64>],
    skip: Option<usize>,
}

fn near_known(robot: &Robot, q: &[f64], known: &Known) -> bool {
    let others = known
        .roots
        .iter()
        .enumerate()
        .filter(|(i, _)| Some(*i) != known.skip);
    others.map(|(_, r)| r).any(|r| {
        robot.joints.iter().zip(q.iter().zip(r)).all(|(j, (x, y))| {
            let d = x - y;
            let d = if j.kind == JointType::Revolute {
                crate::geometry::frames::wrap_pi(d)
            } else {
                d
            };
            d.abs() < KNOWN_ROOT_ABORT
        })
    })
}

type V6 = nalgebra::SVector<f64, 6>;

fn pose_error6(target: &Pose, cur: &Pose) -> V6 {
    let dp = target.p - cur.p;
    let w = rot_log(&(target.r * cur.r.transpose()));
    V6::new(dp.x, dp.y, dp.z, w.x, w.y, w.z)
}

fn converged(e: &V6) -> bool {
    e.fixed_rows::<3>(0).norm() < NUMERIC_TOL && e.fixed_rows::<3>(3).norm() < NUMERIC_TOL
}

fn lm<const N: usize>(robot: &Robot, target: &Pose, seed: &[f64], known: &Known) -> Option<Converged> {
    let mut q = nalgebra::SVector::<f64, N>::from_column_slice(seed);
    let mut frames = [Pose::IDENTITY; 13];
    let mut frames_new = [Pose::IDENTITY; 13];
    frames_fixed(robot, q.as_slice(), &mut frames);
    let mut e = pose_error6(target, &frames[N]);
    let mut err = e.norm();
    let mut lambda = 1e-3;
    for it in 0..MAX_ITERS {
        if converged(&e) {
            return Some(Converged {
                q: q.as_slice().to_vec(),
                iterations: it,
            });
        }
        if it == EARLY_ABORT_ITER && err > EARLY_ABORT_ERR {
            return None;
        }
        if it > 0 && it % 2 == 0 && near_known(robot, q.as_slice(), known) {
            return None;
        }
        let j = jacobian_fixed::<N>(robot, &frames);
        let jt = j.transpose();
        let jtj = jt * j;
        let jte = jt * e;
        let mut improved = false;
        for _ in 0..8 {
            let mut a = jtj;
            for d in 0..N {
                a[(d, d)] += lambda * lambda;
            }
            let Some(chol) = a.cholesky() else {
                lambda *= 4.0;
                continue;
            };
            let q_new = q + chol.solve(&jte);
            frames_fixed(robot, q_new.as_slice(), &mut frames_new);
            let e_new = pose_error6(target, &frames_new[N]);
            let err_new = e_new.norm();
            if err_new.is_finite() && err_new < err {
                q = q_new;
                std::mem::swap(&mut frames, &mut frames_new);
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
    let ok =
        e.fixed_rows::<3>(0).norm() < 1e3 * NUMERIC_TOL && e.fixed_rows::<3>(3).norm() < 1e3 * NUMERIC_TOL;
    ok.then(|| Converged {
        q: q.as_slice().to_vec(),
        iterations: MAX_ITERS,
    })
}
