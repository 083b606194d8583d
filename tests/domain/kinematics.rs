//! Robot kinematics: the book's DH examples, Eq. 2.59, closed-form IK (DER-IK6-a, EX2.26), Jacobians
//! (Ch. 5), and FK → IK round trips over every shipped robot.

use nalgebra::{DMatrix, DVector, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::PI;
use std::path::PathBuf;
use workcell::geometry::frames::{wrap_pi, Base, Flange, Transform};
use workcell::kinematics::{self, fk, ik, jacobian_base, jacobian_hand, IkOptions, KinError, Robot, Solver};

/// Closed-form roots must reproduce the pose to this (m, rad).
const CLOSED_FORM_TOL: f64 = 1e-9;
/// Numeric roots: the acceptance contract (m, rad).
const NUMERIC_TOL: f64 = 1e-6;
/// "Contains the original configuration": every joint within this (rad), modulo 2π.
const SAME_Q_TOL: f64 = 1e-6;
const ROUND_TRIPS: usize = 2000;

fn robots_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("calibration/robots")
}

fn shipped(name: &str) -> Robot {
    Robot::resolve(name, &robots_dir()).expect("shipped robot loads")
}

/// A 6-axis robot from DH rows (θ offset deg, d, a, α deg), limits ±180°.
fn robot_from_rows(name: &str, rows: &[(f64, f64, f64, f64)]) -> Robot {
    let mut s = format!("name = \"{name}\"\nconvention = \"standard_dh\"\n");
    for (off, d, a, al) in rows {
        s += &format!(
            "[[joints]]\ntype = \"revolute\"\ntheta_offset_deg = {off:?}\nd_m = {d:?}\na_m = {a:?}\nalpha_deg = {al:?}\nmin_deg = -180.0\nmax_deg = 180.0\n"
        );
    }
    Robot::from_toml_str(&s, "test").unwrap()
}

/// Table 2.4 with a2 = a3 = 15, a4 = 5 (inches, as in the book).
fn niku_inches() -> Robot {
    robot_from_rows(
        "niku_in",
        &[
            (0.0, 0.0, 0.0, 90.0),
            (0.0, 0.0, 15.0, 0.0),
            (0.0, 0.0, 15.0, 0.0),
            (0.0, 0.0, 5.0, -90.0),
            (0.0, 0.0, 0.0, 90.0),
            (0.0, 0.0, 0.0, 0.0),
        ],
    )
}

fn deg(v: &[f64]) -> Vec<f64> {
    v.iter().map(|x| x.to_radians()).collect()
}

fn same_q(a: &[f64], b: &[f64]) -> bool {
    a.iter().zip(b).all(|(x, y)| wrap_pi(x - y).abs() < SAME_Q_TOL)
}

fn rows_close(a: &[[f64; 4]; 4], b: &[[f64; 4]; 4], tol: f64) -> bool {
    (0..4).all(|r| (0..4).all(|c| (a[r][c] - b[r][c]).abs() <= tol))
}

#[test]
fn ex2_24_two_link_planar_fk_and_numeric_ik() {
    let s = "name = \"planar2\"\nconvention = \"standard_dh\"\n\
        [[joints]]\ntype = \"revolute\"\ntheta_offset_deg = 0.0\nd_m = 0.0\na_m = 10.0\nalpha_deg = 0.0\nmin_deg = -180.0\nmax_deg = 180.0\n\
        [[joints]]\ntype = \"revolute\"\ntheta_offset_deg = 0.0\nd_m = 0.0\na_m = 7.0\nalpha_deg = 0.0\nmin_deg = -180.0\nmax_deg = 180.0\n";
    let r = Robot::from_toml_str(s, "planar2").unwrap();
    let t = fk(&r, &deg(&[30.0, 45.0])).unwrap();
    let want = [
        [0.258819, -0.965926, 0.0, 10.471986],
        [0.965926, 0.258819, 0.0, 11.761481],
        [0.0, 0.0, 1.0, 0.0],
        [0.0, 0.0, 0.0, 1.0],
    ];
    assert!(rows_close(&t.to_rows(), &want, 1e-5)); // printed to 6 decimals
                                                    // EX2.30 algebraic IK.
    let m = t.to_rows();
    let t12 = m[1][0].atan2(m[0][0]);
    let t1 = ((m[1][3] - 7.0 * m[1][0]) / 10.0).atan2((m[0][3] - 7.0 * m[0][0]) / 10.0);
    assert!((t12.to_degrees() - 75.0).abs() < 1e-9 && (t1.to_degrees() - 30.0).abs() < 1e-9);
    // The numeric solver finds the same configuration (and the elbow-mirrored one cannot keep
    // the orientation, so it is the only one).
    let res = ik(&r, &t, &IkOptions::default()).unwrap();
    assert_eq!(res.solver, Solver::Numeric);
    assert!(res
        .solutions
        .iter()
        .any(|s| same_q(&s.joints_rad, &deg(&[30.0, 45.0]))));
}

#[test]
fn ex2_25_three_dof_arm_at_reset() {
    let s = "name = \"t23\"\nconvention = \"standard_dh\"\n\
        [[joints]]\ntype = \"revolute\"\ntheta_offset_deg = 0.0\nd_m = 0.0\na_m = 2.0\nalpha_deg = 0.0\nmin_deg = -180.0\nmax_deg = 180.0\n\
        [[joints]]\ntype = \"revolute\"\ntheta_offset_deg = 90.0\nd_m = 0.0\na_m = 0.0\nalpha_deg = 90.0\nmin_deg = -180.0\nmax_deg = 180.0\n\
        [[joints]]\ntype = \"revolute\"\ntheta_offset_deg = 0.0\nd_m = 3.0\na_m = 0.0\nalpha_deg = 0.0\nmin_deg = -180.0\nmax_deg = 180.0\n";
    let r = Robot::from_toml_str(s, "t23").unwrap();
    let t = fk(&r, &[0.0, 0.0, 0.0]).unwrap();
    assert!(rows_close(
        &t.to_rows(),
        &[
            [0.0, 0.0, 1.0, 5.0],
            [1.0, 0.0, 0.0, 0.0],
            [0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, 0.0, 1.0]
        ],
        1e-12
    ));
    let t = fk(&r, &deg(&[90.0, 0.0, 0.0])).unwrap();
    assert!(rows_close(
        &t.to_rows(),
        &[
            [-1.0, 0.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, 5.0],
            [0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, 0.0, 1.0]
        ],
        1e-12
    ));
}

#[test]
fn ex2_26_fk_numeric_book_pose() {
    let r = niku_inches();
    let t = fk(&r, &deg(&[0.0, 90.0, 0.0, 90.0, 0.0, 45.0])).unwrap();
    let want = [
        [-0.707, 0.707, 0.0, -5.0],
        [0.0, 0.0, -1.0, 0.0],
        [-0.707, -0.707, 0.0, 30.0],
        [0.0, 0.0, 0.0, 1.0],
    ];
    assert!(rows_close(&t.to_rows(), &want, 1e-3), "{:?}", t.to_rows());
}

/// Eq. 2.59, the book's closed-form FK of the Table 2.4 arm.
fn eq_2_59(q: &[f64], a2: f64, a3: f64, a4: f64) -> [[f64; 4]; 4] {
    let (s1, c1) = q[0].sin_cos();
    let (s2, c2) = q[1].sin_cos();
    let (s23, c23) = (q[1] + q[2]).sin_cos();
    let (s234, c234) = (q[1] + q[2] + q[3]).sin_cos();
    let (s5, c5) = q[4].sin_cos();
    let (s6, c6) = q[5].sin_cos();
    [
        [
            c1 * (c234 * c5 * c6 - s234 * s6) - s1 * s5 * c6,
            c1 * (-c234 * c5 * s6 - s234 * c6) + s1 * s5 * s6,
            c1 * c234 * s5 + s1 * c5,
            c1 * (c234 * a4 + c23 * a3 + c2 * a2),
        ],
        [
            s1 * (c234 * c5 * c6 - s234 * s6) + c1 * s5 * c6,
            s1 * (-c234 * c5 * s6 - s234 * c6) - c1 * s5 * s6,
            s1 * c234 * s5 - c1 * c5,
            s1 * (c234 * a4 + c23 * a3 + c2 * a2),
        ],
        [
            s234 * c5 * c6 + c234 * s6,
            -s234 * c5 * s6 + c234 * c6,
            s234 * s5,
            s234 * a4 + s23 * a3 + s2 * a2,
        ],
        [0.0, 0.0, 0.0, 1.0],
    ]
}

#[test]
fn dh_product_equals_eq_2_59_for_niku6() {
    let r = shipped("niku6");
    let mut rng = ChaCha8Rng::seed_from_u64(259);
    for _ in 0..500 {
        let q: Vec<f64> = (0..6).map(|_| rng.gen_range(-PI..PI)).collect();
        let t = fk(&r, &q).unwrap();
        assert!(rows_close(&t.to_rows(), &eq_2_59(&q, 0.381, 0.381, 0.127), 1e-14));
    }
}

#[test]
fn der_ik6_a_four_closed_form_solutions() {
    let r = niku_inches();
    let q0 = deg(&[20.0, 35.0, -50.0, 40.0, 30.0, 60.0]);
    let t = fk(&r, &q0).unwrap();
    let printed = [
        [-0.060655, -0.689205, 0.722024, 29.419621],
        [0.243968, -0.711652, -0.658810, 10.707866],
        [0.967885, 0.136190, 0.211309, 6.834452],
        [0.0, 0.0, 0.0, 1.0],
    ];
    assert!(rows_close(&t.to_rows(), &printed, 1e-6));
    let res = ik(&r, &t, &IkOptions::default()).unwrap();
    assert_eq!(res.solver, Solver::ClosedForm);
    assert!(!res.degenerate);
    assert_eq!(res.solutions.len(), 4, "the other 4 branches have |C3| > 1");
    let expected = [
        [20.0, -15.0, 50.0, -10.0, 30.0, 60.0],
        [20.0, 35.0, -50.0, 40.0, 30.0, 60.0],
        [-160.0, 145.0, 50.0, -40.0, 150.0, -120.0],
        [-160.0, -165.0, -50.0, 10.0, 150.0, -120.0],
    ];
    for e in expected {
        let found = res.solutions.iter().find(|s| same_q(&s.joints_rad, &deg(&e)));
        let s = found.unwrap_or_else(|| panic!("missing {e:?}"));
        assert!(s.position_residual_m < 1e-12 && s.rotation_residual_rad < 1e-12);
        assert!(s.within_limits);
    }
}

#[test]
fn ex2_26_degenerate_pose_is_reported() {
    let r = niku_inches();
    let q = deg(&[0.0, 90.0, 0.0, 90.0, 0.0, 45.0]);
    let t = fk(&r, &q).unwrap();
    // With the current state the rule holds θ6 at its current value and recovers the configuration.
    let res = ik(
        &r,
        &t,
        &IkOptions {
            current: Some(&q),
            ..Default::default()
        },
    )
    .unwrap();
    assert!(res.degenerate, "θ5 = 0 must be reported as degenerate");
    let best = &res.solutions[0];
    assert!(same_q(&best.joints_rad, &q), "{:?}", best.joints_deg);
    assert!(best.singularities.contains(&"wrist"));
    assert!(best.position_residual_m < CLOSED_FORM_TOL);
    // Jacobian is singular there (EX5.16: the other rates are not computable).
    let (m, cond) = kinematics::manipulability_and_condition(&jacobian_base(&r, &q));
    assert!(m < 1e-9 && (cond > 1e9), "m = {m}, cond = {cond}");
    // Without a current state the result is still flagged, or it explains why nothing fits.
    match ik(&r, &t, &IkOptions::default()) {
        Ok(res) => assert!(res.degenerate),
        Err(KinError::Unreachable { reason, .. }) => assert!(reason.contains("wrist point")),
        Err(e) => panic!("{e}"),
    }
}

#[test]
fn ex5_1_differential_motion() {
    let j: DMatrix<f64> = DMatrix::from_row_slice(
        6,
        6,
        &[
            20.0, 0.0, 0.0, 0.0, 0.0, 0.0, -7.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 15.0, 0.0, 0.0, 0.0, 0.0, 0.0,
            1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0,
        ],
    );
    let dq = DVector::from_vec(vec![0.0, 0.1, 0.0, -0.1, 0.05, 0.03]);
    let d = j * dq;
    let want: [f64; 6] = [0.0, 0.0, 1.5, 0.15, -0.1, 0.03];
    for i in 0..6 {
        assert!((d[i] - want[i]).abs() < 1e-12);
    }
}

#[test]
fn ex5_9_ex5_10_jacobian_entries() {
    let r = niku_inches();
    let q = deg(&[20.0, 35.0, -50.0, 40.0, 30.0, 60.0]);
    let jh = jacobian_hand(&r, &q);
    assert!((jh[(0, 0)] - 7.826927).abs() < 1e-6, "^T6 J11 = {}", jh[(0, 0)]);
    assert!((jh[(3, 0)] - 0.967885).abs() < 1e-6, "^T6 J41 = {}", jh[(3, 0)]);
    // Reference-frame rows 1 and 2 (Eq. 5.24, Ex. 5.9).
    let jb = jacobian_base(&r, &q);
    let (s1, c1) = q[0].sin_cos();
    let (s2, c2) = q[1].sin_cos();
    let (s23, c23) = (q[1] + q[2]).sin_cos();
    let (s234, c234) = (q[1] + q[2] + q[3]).sin_cos();
    let (a2, a3, a4) = (15.0, 15.0, 5.0);
    let reach = c234 * a4 + c23 * a3 + c2 * a2;
    let want_row1 = [
        -s1 * reach,
        c1 * (-s234 * a4 - s23 * a3 - s2 * a2),
        c1 * (-s234 * a4 - s23 * a3),
        c1 * (-s234 * a4),
        0.0,
        0.0,
    ];
    let want_row2 = [
        c1 * reach,
        s1 * (-s234 * a4 - s23 * a3 - s2 * a2),
        s1 * (-s234 * a4 - s23 * a3),
        s1 * (-s234 * a4),
        0.0,
        0.0,
    ];
    for c in 0..6 {
        assert!((jb[(0, c)] - want_row1[c]).abs() < 1e-12);
        assert!((jb[(1, c)] - want_row2[c]).abs() < 1e-12);
    }
}

#[test]
fn jacobian_matches_finite_differences_for_every_robot() {
    for name in ["niku6", "puma560", "irb120", "ur5e"] {
        let r = shipped(name);
        let q = deg(&[15.0, -40.0, 70.0, 20.0, -35.0, 50.0]);
        let j = jacobian_base(&r, &q);
        let t0 = fk(&r, &q).unwrap();
        let h = 1e-7;
        for i in 0..6 {
            let mut qp = q.clone();
            qp[i] += h;
            let t1 = fk(&r, &qp).unwrap();
            let dp = (t1.translation() - t0.translation()) / h;
            let dr = t1.rotation() * t0.rotation().transpose();
            let w = Vector3::new(
                dr[(2, 1)] - dr[(1, 2)],
                dr[(0, 2)] - dr[(2, 0)],
                dr[(1, 0)] - dr[(0, 1)],
            ) / (2.0 * h);
            for k in 0..3 {
                assert!((j[(k, i)] - dp[k]).abs() < 1e-5, "{name} J[{k},{i}]");
                assert!((j[(k + 3, i)] - w[k]).abs() < 1e-5, "{name} J[{},{i}]", k + 3);
            }
        }
    }
}

#[test]
fn ex5_16_joint_one_rate() {
    let r = niku_inches();
    let q = deg(&[0.0, 90.0, 0.0, 90.0, 0.0, 45.0]);
    let t = fk(&r, &q).unwrap().to_rows();
    let (px, py) = (t[0][3], t[1][3]);
    let (s1, c1) = q[0].sin_cos();
    // dT from Δ·T with dx = 1, dy = −2, δx = 0.1: dp = d + δ × p.
    let delta = Vector3::new(0.1, 0.0, 0.0);
    let p = Vector3::new(px, py, t[2][3]);
    let dp = Vector3::new(1.0, -2.0, 0.0) + delta.cross(&p);
    assert!((dp.x - 1.0).abs() < 1e-9 && (dp.y - (-5.0)).abs() < 1e-9);
    let dtheta1 = (-dp.x * s1 + dp.y * c1) / (px * c1 + py * s1);
    assert!((dtheta1 - 1.0).abs() < 1e-9);
}

fn random_q(r: &Robot, rng: &mut ChaCha8Rng) -> Vec<f64> {
    r.joints
        .iter()
        .map(|j| rng.gen_range(j.min.max(-PI)..j.max.min(PI)))
        .collect()
}

/// FK → IK over random configurations: every returned root reproduces the pose, and the original
/// configuration (mod 2π) is among them. Returns the solution-count histogram.
fn round_trip(name: &str, tol: f64, seed: u64) -> Vec<usize> {
    let r = shipped(name);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut hist = vec![0usize; 17];
    let mut misses = Vec::new();
    for _ in 0..ROUND_TRIPS {
        let q = random_q(&r, &mut rng);
        let t = fk(&r, &q).unwrap();
        let res = match ik(&r, &t, &IkOptions::default()) {
            Ok(res) => res,
            Err(e) => {
                misses.push(q.clone());
                eprintln!("{name} {q:?}: {e}");
                continue;
            }
        };
        assert!(!res.solutions.is_empty());
        for s in &res.solutions {
            let back = fk(&r, &s.joints_rad).unwrap();
            let (dp, dr) = back.distance_to(&t);
            assert!(
                dp <= tol && dr <= tol,
                "{name}: root {:?} residual {dp:e} m {dr:e} rad",
                s.joints_deg
            );
        }
        if !res.solutions.iter().any(|s| same_q(&s.joints_rad, &q)) {
            misses.push(q.clone());
        }
        hist[res.solutions.len().min(16)] += 1;
    }
    for m in &misses {
        eprintln!(
            "MISS {:?}",
            m.iter()
                .map(|x| (x.to_degrees() * 10.0).round() / 10.0)
                .collect::<Vec<_>>()
        );
    }
    assert!(
        misses.is_empty(),
        "{name}: original not found for {} of {ROUND_TRIPS}, e.g. {:?}",
        misses.len(),
        misses[0]
    );
    hist
}

#[test]
fn round_trip_niku6_closed_form() {
    let hist = round_trip("niku6", CLOSED_FORM_TOL, 1);
    // DER-IK6-c: 8 solutions in ~74 %, 4 in ~26 % of random poses.
    let eight = hist[8] as f64 / ROUND_TRIPS as f64;
    assert!(
        (0.65..0.83).contains(&eight),
        "8-solution share {eight}, histogram {hist:?}"
    );
}

#[test]
fn round_trip_puma560_closed_form() {
    round_trip("puma560", CLOSED_FORM_TOL, 2);
}

#[test]
fn round_trip_irb120_closed_form() {
    round_trip("irb120", CLOSED_FORM_TOL, 3);
}

#[test]
fn round_trip_ur5e_numeric() {
    round_trip("ur5e", NUMERIC_TOL, 4);
}

#[test]
fn closed_form_and_numeric_agree_on_puma() {
    let r = shipped("puma560");
    let q = deg(&[10.0, 40.0, -60.0, 30.0, 45.0, -20.0]);
    let t = fk(&r, &q).unwrap();
    let cf = ik(&r, &t, &IkOptions::default()).unwrap();
    let nu = ik(
        &r,
        &t,
        &IkOptions {
            force_numeric: true,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(nu.solver, Solver::Numeric);
    for s in &nu.solutions {
        assert!(
            cf.solutions.iter().any(|c| same_q(&c.joints_rad, &s.joints_rad)),
            "numeric root {:?} not closed-form",
            s.joints_deg
        );
    }
}

#[test]
fn ranking_prefers_limits_then_nearest_to_current() {
    let r = shipped("puma560");
    let q = deg(&[10.0, 40.0, -60.0, 30.0, 45.0, -20.0]);
    let t = fk(&r, &q).unwrap();
    let res = ik(
        &r,
        &t,
        &IkOptions {
            current: Some(&q),
            ..Default::default()
        },
    )
    .unwrap();
    assert!(same_q(&res.solutions[0].joints_rad, &q));
    assert!(res.solutions[0].distance_to_reference < 1e-9);
    let mut seen_outside = false;
    for w in res.solutions.windows(2) {
        if w[0].within_limits == w[1].within_limits {
            assert!(w[0].distance_to_reference <= w[1].distance_to_reference + 1e-9);
        }
        seen_outside |= !w[0].within_limits;
        assert!(
            !(seen_outside && w[1].within_limits),
            "a within-limits solution ranked after one outside"
        );
    }
    // Deterministic: the same input gives the same answer.
    let again = ik(
        &r,
        &t,
        &IkOptions {
            current: Some(&q),
            ..Default::default()
        },
    )
    .unwrap();
    let a: Vec<_> = res.solutions.iter().map(|s| s.joints_rad.clone()).collect();
    let b: Vec<_> = again.solutions.iter().map(|s| s.joints_rad.clone()).collect();
    assert_eq!(a, b);
}

#[test]
fn two_pi_variants_follow_the_current_state() {
    // UR5e joints span ±360°: a root at q1 = 20° is also reachable as −340°.
    let r = shipped("ur5e");
    let q = deg(&[-340.0, -60.0, 80.0, -100.0, -90.0, 200.0]);
    let t = fk(&r, &q).unwrap();
    let res = ik(
        &r,
        &t,
        &IkOptions {
            current: Some(&q),
            ..Default::default()
        },
    )
    .unwrap();
    let best = &res.solutions[0];
    for (a, b) in best.joints_rad.iter().zip(&q) {
        assert!((a - b).abs() < 1e-6, "{:?}", best.joints_deg);
    }
}

#[test]
fn unreachable_target_says_why_with_numbers() {
    for name in ["niku6", "puma560", "irb120"] {
        let r = shipped(name);
        let far = Transform::<Base, Flange>::from_parts_unchecked(
            nalgebra::Matrix3::identity(),
            Vector3::new(3.0, 0.5, 0.2),
        );
        match ik(&r, &far, &IkOptions::default()) {
            Err(KinError::Unreachable {
                wrist_distance_m,
                reach_max_m,
                reason,
                ..
            }) => {
                assert!(wrist_distance_m > reach_max_m, "{name}: {reason}");
                assert!(reason.contains("m"));
            }
            other => panic!("{name}: expected Unreachable, got {other:?}"),
        }
    }
    let r = shipped("ur5e");
    let far = Transform::<Base, Flange>::from_parts_unchecked(
        nalgebra::Matrix3::identity(),
        Vector3::new(3.0, 0.5, 0.2),
    );
    assert!(matches!(
        ik(&r, &far, &IkOptions::default()),
        Err(KinError::Unreachable { .. })
    ));
}

#[test]
fn bad_input_is_an_error_not_a_panic() {
    let r = shipped("puma560");
    assert!(matches!(
        fk(&r, &[0.0; 5]),
        Err(KinError::BadJoints { expected: 6, got: 5 })
    ));
    assert!(matches!(
        fk(&r, &[0.0, f64::NAN, 0.0, 0.0, 0.0, 0.0]),
        Err(KinError::NotFinite { .. })
    ));
    let t = fk(&r, &[0.0; 6]).unwrap();
    let bad_current = [0.0; 3];
    assert!(matches!(
        ik(
            &r,
            &t,
            &IkOptions {
                current: Some(&bad_current),
                ..Default::default()
            }
        ),
        Err(KinError::BadJoints { .. })
    ));
    assert!(matches!(
        Robot::resolve("no_such_robot", &robots_dir()),
        Err(KinError::UnknownRobot { .. })
    ));
    assert!(matches!(
        Robot::resolve("../etc/passwd", &robots_dir()),
        Err(KinError::RobotFile { .. })
    ));
    let e = Robot::from_toml_str(
        "name = \"x\"\nconvention = \"standard_dh\"\njoints = []\n",
        "x.toml",
    )
    .unwrap_err();
    assert!(e.to_string().contains("x.toml") && e.to_string().contains("joints"));
    let e = Robot::from_toml_str(
        "name = \"x\"\nconvention = \"standard_dh\"\n[[joints]]\ntype = \"revolute\"\ntheta_offset_deg = 0.0\nd_m = 0.0\na_m = 0.0\nalpha_deg = 0.0\nmin_deg = 10.0\nmax_deg = -10.0\n",
        "x.toml",
    )
    .unwrap_err();
    assert!(e.to_string().contains("joints[0]"), "{e}");
}

#[test]
fn flange_from_last_is_applied() {
    let base = std::fs::read_to_string(robots_dir().join("puma560.toml")).unwrap();
    let with_tool = base.replace(
        "convention = \"standard_dh\"",
        "convention = \"standard_dh\"\nflange_from_last = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, -0.05], [0.0, 0.0, 0.0, 1.0]]",
    );
    let r0 = Robot::from_toml_str(&base, "p").unwrap();
    let r1 = Robot::from_toml_str(&with_tool, "p").unwrap();
    let q = deg(&[10.0, 40.0, -60.0, 30.0, 45.0, -20.0]);
    let t0 = fk(&r0, &q).unwrap();
    let t1 = fk(&r1, &q).unwrap();
    // flange = last · Trans(0, 0, 0.05): 5 cm further along the approach axis.
    let a = t0.rotation().column(2).into_owned();
    assert!((t1.translation() - (t0.translation() + 0.05 * a)).norm() < 1e-12);
    let res = ik(&r1, &t1, &IkOptions::default()).unwrap();
    assert!(res.solutions.iter().any(|s| same_q(&s.joints_rad, &q)));
}

#[test]
fn prismatic_and_modified_dh_chains_solve_numerically() {
    // A Cartesian-like PRR... chain in Craig's modified DH with a prismatic joint.
    let s = "name = \"mixed\"\nconvention = \"modified_dh\"\n\
        [[joints]]\ntype = \"prismatic\"\ntheta_offset_deg = 0.0\nd_m = 0.1\na_m = 0.0\nalpha_deg = 0.0\nmin_m = 0.0\nmax_m = 0.5\n\
        [[joints]]\ntype = \"revolute\"\ntheta_offset_deg = 0.0\nd_m = 0.0\na_m = 0.3\nalpha_deg = 0.0\nmin_deg = -170.0\nmax_deg = 170.0\n\
        [[joints]]\ntype = \"revolute\"\ntheta_offset_deg = 0.0\nd_m = 0.0\na_m = 0.25\nalpha_deg = 0.0\nmin_deg = -170.0\nmax_deg = 170.0\n";
    let r = Robot::from_toml_str(s, "mixed").unwrap();
    let q = [0.2, 0.4, -0.7];
    let t = fk(&r, &q).unwrap();
    let res = ik(&r, &t, &IkOptions::default()).unwrap();
    assert!(
        res.solutions.iter().any(|s| same_q(&s.joints_rad, &q)),
        "{:?}",
        res.solutions.iter().map(|s| &s.joints_rad).collect::<Vec<_>>()
    );
    for s in &res.solutions {
        assert!(s.position_residual_m < NUMERIC_TOL);
    }
    // `joints_deg` is degrees for the revolute joints and metres for the prismatic one (it once
    // reported the metre value × 57.3).
    let s = res.solutions.iter().find(|s| same_q(&s.joints_rad, &q)).unwrap();
    assert!(
        (s.joints_deg[0] - s.joints_rad[0]).abs() < 1e-12,
        "{:?}",
        s.joints_deg
    );
    assert!((s.joints_deg[1] - s.joints_rad[1].to_degrees()).abs() < 1e-9);
    assert_eq!(r.joints_to_user(&q)[0], 0.2);
    assert_eq!(
        r.joints_from_user(&[0.2, 90.0, 0.0])[1],
        std::f64::consts::FRAC_PI_2
    );
}

#[test]
fn closed_form_manipulability_equals_the_full_jacobian_determinant() {
    // The closed form's |det J| (factored at the wrist centre for spherical wrists) against the 6×6
    // Jacobian at the flange, for every solution of many poses.
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("calibration/robots");
    let mut checked = 0;
    for name in ["puma560", "irb120", "niku6"] {
        let r = workcell::kinematics::Robot::resolve(name, &dir).unwrap();
        for k in 0..40 {
            let q: Vec<f64> = (0..6)
                .map(|i| ((k * 7 + i * 13) % 17) as f64 * 0.37 - 2.9)
                .map(|v: f64| v.clamp(-2.5, 2.5))
                .collect();
            let t = workcell::kinematics::fk(&r, &q).unwrap();
            let Ok(res) = workcell::kinematics::ik(&r, &t, &workcell::kinematics::IkOptions::default())
            else {
                continue;
            };
            for s in &res.solutions {
                let j = workcell::kinematics::jacobian_base(&r, &s.joints_rad);
                let full = j.determinant().abs();
                assert!(
                    (s.manipulability - full).abs() <= 1e-9 * full.max(1e-6),
                    "{name} {:?}: {} vs {full}",
                    s.joints_rad,
                    s.manipulability
                );
                checked += 1;
            }
        }
    }
    assert!(checked > 500, "{checked} solutions checked");
}

#[test]
fn shipped_robots_are_compiled_in_and_resolve_from_anywhere() {
    // Every file in calibration/robots is compiled in, byte for byte.
    let mut files: Vec<String> = std::fs::read_dir(robots_dir())
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .map(|p| p.file_stem().unwrap().to_string_lossy().into_owned())
        .collect();
    files.sort();
    let compiled: Vec<&str> = workcell::kinematics::SHIPPED.iter().map(|(n, _)| *n).collect();
    assert_eq!(files, compiled);
    for (name, text) in workcell::kinematics::SHIPPED {
        assert_eq!(
            std::fs::read_to_string(robots_dir().join(format!("{name}.toml"))).unwrap(),
            text
        );
    }
    // A folder with no robots: the names still resolve, to the same chains.
    let nowhere = std::env::temp_dir().join("workcell_no_robots_here");
    for name in compiled {
        let a = Robot::resolve(name, &nowhere).unwrap();
        let b = shipped(name);
        assert_eq!(format!("{a:?}"), format!("{b:?}"), "{name}");
    }
    match Robot::resolve("no_such_robot", &nowhere) {
        Err(KinError::UnknownRobot { known, .. }) => {
            assert_eq!(known, ["irb120", "niku6", "puma560", "ur5e"])
        }
        other => panic!("{other:?}"),
    }
    // A cell stored outside calibration/ names a shipped robot.
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("calibration");
    let dir = std::env::temp_dir().join(format!("workcell_cell_elsewhere_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let demo = std::fs::read_to_string(root.join("cells/demo.toml"))
        .unwrap()
        .replace("\"../", &format!("\"{}/", root.display()));
    let demo = regex_free_robot(&demo, "puma560");
    std::fs::write(dir.join("cell.toml"), demo).unwrap();
    let c = workcell::config::Cell::load(&dir.join("cell.toml"));
    let _ = std::fs::remove_dir_all(&dir);
    let c = c.unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(c.robot.unwrap().robot.name, shipped("puma560").name);
}

/// The cell text with its `robot = "…"` line naming `name`.
fn regex_free_robot(text: &str, name: &str) -> String {
    text.lines()
        .map(|l| {
            if l.starts_with("robot = ") {
                format!("robot = \"{name}\"")
            } else {
                l.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("\n")
        + "\n"
}

// Tests of the library's internal helpers (moved from its `#[cfg(test)]` modules, so the library is
// built once for the suite, not a second time as its own unit-test binary).

mod det6_units {
    #[test]
    fn det6_matches_lu() {
        let m = nalgebra::Matrix6::<f64>::from_fn(|r, c| {
            ((r * 7 + c * 3) % 11) as f64 - 5.0 + if r == c { 9.0 } else { 0.0 }
        });
        assert!((workcell::testing::det6(&m) - m.determinant()).abs() < 1e-9 * m.determinant().abs());
    }
}
