//! Chapter 2 worked examples (Niku 3e; ../shared/docs/worked-examples.md, Part A) and round trips
//! for every orientation representation.

use nalgebra::{Matrix3, Vector3};
use proptest::prelude::*;
use std::f64::consts::PI;
use workcell::geometry::frames::*;

/// Book answers are printed to 3–4 significant figures.
const BOOK_TOL: f64 = 1e-3;
/// Angles against book answers (degrees).
const BOOK_DEG_TOL: f64 = 0.05;
/// Tolerance for book input matrices printed with 3 decimals (0.707 for √½).
const BOOK_ROT_TOL: f64 = 2e-3;

fn d(deg: f64) -> f64 {
    deg.to_radians()
}

fn m(rows: [[f64; 4]; 4]) -> Mat {
    Mat::from_rows_with_tolerance(&rows, BOOK_ROT_TOL).expect("book matrix is rigid")
}

fn assert_rows_close(a: &[[f64; 4]; 4], b: &[[f64; 4]; 4], tol: f64) {
    for r in 0..4 {
        for c in 0..4 {
            assert!(
                (a[r][c] - b[r][c]).abs() <= tol,
                "element ({r},{c}): {} vs {}\n{a:?}\n{b:?}",
                a[r][c],
                b[r][c]
            );
        }
    }
}

fn assert_vec(a: Vector3<f64>, b: [f64; 3], tol: f64) {
    for i in 0..3 {
        assert!((a[i] - b[i]).abs() <= tol, "{a:?} vs {b:?}");
    }
}

fn deg3(s: [f64; 3]) -> [f64; 3] {
    [s[0].to_degrees(), s[1].to_degrees(), s[2].to_degrees()]
}

fn angle_close(a_deg: f64, b_deg: f64, tol: f64) -> bool {
    let diff = (a_deg - b_deg).rem_euclid(360.0);
    diff.min(360.0 - diff) <= tol
}

fn contains_set(sets: &AngleSets, expect_deg: [f64; 3]) -> bool {
    sets.sets_rad.iter().any(|s| {
        let g = deg3(*s);
        (0..3).all(|i| angle_close(g[i], expect_deg[i], BOOK_DEG_TOL))
    })
}

#[test]
fn ex2_1_homogeneous_vector_and_unit_direction() {
    let p: Vector3<f64> = Vector3::new(3.0, 5.0, 2.0);
    let w = 2.0;
    assert_eq!([p.x * w, p.y * w, p.z * w, w], [6.0, 10.0, 4.0, 2.0]);
    let lambda = p.norm();
    assert!((lambda - 6.1644).abs() < 1e-4);
    assert_vec(p / lambda, [0.48666, 0.81111, 0.32444], 1e-5);
    // A direction has w = 0: translation must not act on it.
    let t = trans(1.0, 2.0, 3.0);
    assert_eq!(t.transform_direction(&p), p);
    assert_eq!(t.transform_point(&p), Vector3::new(4.0, 7.0, 5.0));
}

#[test]
fn ex2_2_complete_a_unit_vector() {
    let (qx, qy) = (0.371f64, 0.557f64);
    let qz = (1.0 - qx * qx - qy * qy).sqrt();
    assert!((qz - 0.743041).abs() < 1e-6);
    assert_vec(Vector3::new(qx, qy, qz) * 5.0, [1.855, 2.785, 3.7152], 1e-4);
}

#[test]
fn ex2_3_frame_representation() {
    let f = trans(3.0, 5.0, 7.0) * rot_x(d(45.0));
    assert_rows_close(
        &f.to_rows(),
        &[
            [1.0, 0.0, 0.0, 3.0],
            [0.0, 0.707, -0.707, 5.0],
            [0.0, 0.707, 0.707, 7.0],
            [0.0, 0.0, 0.0, 1.0],
        ],
        BOOK_TOL,
    );
}

#[test]
fn ex2_4_right_handed_completion_and_reflection_rejected() {
    let f1 = [
        [0.707, 0.0, 0.707, 5.0],
        [0.707, 0.0, -0.707, 3.0],
        [0.0, 1.0, 0.0, 2.0],
        [0.0, 0.0, 0.0, 1.0],
    ];
    let f2 = [
        [-0.707, 0.0, -0.707, 5.0],
        [0.707, 0.0, -0.707, 3.0],
        [0.0, 1.0, 0.0, 2.0],
        [0.0, 0.0, 0.0, 1.0],
    ];
    let t1 = Mat::from_rows_with_tolerance(&f1, BOOK_ROT_TOL).unwrap();
    // n × o = a holds for F1.
    let r = t1.rotation();
    let a = r.column(0).cross(&r.column(1));
    assert!((a - r.column(2)).norm() < BOOK_TOL);
    assert!(matches!(
        Mat::from_rows_with_tolerance(&f2, BOOK_ROT_TOL),
        Err(FrameError::BadDeterminant { det }) if det < 0.0
    ));
}

#[test]
fn ex2_5_fill_in_a_frame() {
    let n = Vector3::new(0.866, 0.5, 0.0);
    let o = Vector3::new(0.0, 0.0, 1.0);
    assert_vec(n.cross(&o), [0.5, -0.866, 0.0], BOOK_TOL);
    let f = m([
        [0.866, 0.0, 0.5, 3.0],
        [0.5, 0.0, -0.866, 9.0],
        [0.0, 1.0, 0.0, 7.0],
        [0.0, 0.0, 0.0, 1.0],
    ]);
    assert!((f.rotation().determinant() - 1.0).abs() < BOOK_ROT_TOL);
}

#[test]
fn ex2_6_pure_translation() {
    let f = m([
        [0.527, -0.574, 0.628, 8.0],
        [0.369, 0.819, 0.439, 10.0],
        [-0.766, 0.0, 0.643, 6.0],
        [0.0, 0.0, 0.0, 1.0],
    ]);
    let g = trans(3.0, 0.0, 2.0) * f;
    let mut want = f.to_rows();
    want[0][3] = 11.0;
    want[2][3] = 8.0;
    assert_rows_close(&g.to_rows(), &want, 1e-12);
}

#[test]
fn ex2_7_rotate_point_about_x() {
    assert_vec(
        rot_x(d(90.0)).transform_point(&Vector3::new(2.0, 3.0, 4.0)),
        [2.0, -4.0, 3.0],
        1e-12,
    );
}

#[test]
fn ex2_8_to_2_10_pre_and_post_multiplication() {
    let p = Vector3::new(7.0, 3.0, 1.0);
    let fixed = trans(4.0, -3.0, 7.0) * rot_y(d(90.0)) * rot_z(d(90.0));
    assert_vec(fixed.transform_point(&p), [5.0, 4.0, 10.0], 1e-12);
    let other = rot_y(d(90.0)) * trans(4.0, -3.0, 7.0) * rot_z(d(90.0));
    assert_vec(other.transform_point(&p), [8.0, 4.0, -1.0], 1e-12);
    let current = rot_z(d(90.0)) * trans(4.0, -3.0, 7.0) * rot_y(d(90.0));
    assert_vec(current.transform_point(&p), [0.0, 5.0, 0.0], 1e-12);
}

#[test]
fn ex2_11_mixed_moves_single_translation_copy() {
    // Corrected chain: the book's product lists Tr(0,2,0) twice.
    let b = Mat::identity();
    let u_from_b = trans(0.0, 3.0, 0.0) * rot_x(d(90.0)) * b * trans(0.0, 2.0, 0.0) * rot_z(d(90.0));
    assert_vec(
        u_from_b.transform_point(&Vector3::new(1.0, 3.0, 2.0)),
        [-3.0, 1.0, 3.0],
        1e-12,
    );
}

#[test]
fn ex2_12_transformed_frame_mixed() {
    let f_old = m([
        [0.0, 0.0, 1.0, 3.0],
        [1.0, 0.0, 0.0, 2.0],
        [0.0, 1.0, 0.0, 6.0],
        [0.0, 0.0, 0.0, 1.0],
    ]);
    let f_new = rot_x(d(90.0)) * rot_y(d(30.0)) * f_old * rot_y(d(-90.0)) * trans(0.0, 0.0, 3.0);
    assert_rows_close(
        &f_new.to_rows(),
        &[
            [0.866, 0.5, 0.0, 5.5981],
            [0.5, -0.866, 0.0, -3.6962],
            [0.0, 0.0, -1.0, -1.0],
            [0.0, 0.0, 0.0, 1.0],
        ],
        BOOK_TOL,
    );
}

#[test]
fn ex2_13_inverse_of_rotation_is_transpose() {
    let r = rot_x(d(40.0));
    let inv = r.inverse();
    assert_rows_close(
        &inv.to_rows(),
        &[
            [1.0, 0.0, 0.0, 0.0],
            [0.0, 0.766, 0.643, 0.0],
            [0.0, -0.643, 0.766, 0.0],
            [0.0, 0.0, 0.0, 1.0],
        ],
        BOOK_TOL,
    );
    assert_eq!(*inv.rotation(), r.rotation().transpose());
}

#[test]
fn ex2_14_homogeneous_inverse() {
    let t = m([
        [0.5, 0.0, 0.866, 3.0],
        [0.866, 0.0, -0.5, 2.0],
        [0.0, 1.0, 0.0, 5.0],
        [0.0, 0.0, 0.0, 1.0],
    ]);
    let inv = t.inverse();
    assert_rows_close(
        &inv.to_rows(),
        &[
            [0.5, 0.866, 0.0, -3.2321],
            [0.0, 0.0, 1.0, -5.0],
            [0.866, -0.5, 0.0, -1.5981],
            [0.0, 0.0, 0.0, 1.0],
        ],
        BOOK_TOL,
    );
    assert_rows_close(&(t * inv).to_rows(), &Mat::identity().to_rows(), BOOK_TOL);
}

/// Frames of EX2.15: a camera on link 5 of a 6-DOF arm.
#[derive(Copy, Clone, Debug)]
struct Link5;
impl Frame for Link5 {
    const NAME: &'static str = "link5";
}

#[test]
fn ex2_15_camera_chain_exact() {
    let l5_from_camera = Transform::<Link5, Camera>::from_rows(&[
        [0.0, 0.0, -1.0, 3.0],
        [0.0, -1.0, 0.0, 0.0],
        [-1.0, 0.0, 0.0, 5.0],
        [0.0, 0.0, 0.0, 1.0],
    ])
    .unwrap();
    let l5_from_flange = Transform::<Link5, Flange>::from_rows(&[
        [0.0, -1.0, 0.0, 0.0],
        [1.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, 4.0],
        [0.0, 0.0, 0.0, 1.0],
    ])
    .unwrap();
    let camera_from_object = Transform::<Camera, Object>::from_rows(&[
        [0.0, 0.0, 1.0, 2.0],
        [1.0, 0.0, 0.0, 2.0],
        [0.0, 1.0, 0.0, 4.0],
        [0.0, 0.0, 0.0, 1.0],
    ])
    .unwrap();
    let flange_from_tcp = Transform::<Flange, Tcp>::from_rows(&[
        [1.0, 0.0, 0.0, 0.0],
        [0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, 3.0],
        [0.0, 0.0, 0.0, 1.0],
    ])
    .unwrap();
    assert_eq!(flange_from_tcp.inverse().to_rows()[2][3], -3.0);
    assert_eq!(
        l5_from_flange.inverse().to_rows(),
        [
            [0.0, 1.0, 0.0, 0.0],
            [-1.0, 0.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, -4.0],
            [0.0, 0.0, 0.0, 1.0]
        ]
    );
    // ^E T_obj = (^H T_E)⁻¹ (^5 T_H)⁻¹ ^5 T_cam ^cam T_obj — compiles only because the frames chain.
    let tcp_from_object: Transform<Tcp, Object> =
        flange_from_tcp.inverse() * l5_from_flange.inverse() * l5_from_camera * camera_from_object;
    assert_eq!(
        tcp_from_object.to_rows(),
        [
            [-1.0, 0.0, 0.0, -2.0],
            [0.0, 1.0, 0.0, 1.0],
            [0.0, 0.0, -1.0, -4.0],
            [0.0, 0.0, 0.0, 1.0]
        ]
    );
}

#[test]
fn ex2_16_order_of_two_rotations() {
    let (t, a) = (d(37.0), d(-58.0));
    let want = Matrix3::new(
        t.cos(),
        -t.sin() * a.cos(),
        t.sin() * a.sin(),
        t.sin(),
        t.cos() * a.cos(),
        -t.cos() * a.sin(),
        0.0,
        a.sin(),
        a.cos(),
    );
    assert!((rz(t) * rx(a) - want).abs().max() < 1e-15);
    assert!((rx(a) * rz(t) - want).abs().max() > 0.1);
}

#[test]
fn ex2_17_to_2_20_position_coordinate_systems() {
    // Cartesian.
    assert_eq!(*trans(5.0, 4.0, 6.0).translation(), Vector3::new(5.0, 4.0, 6.0));
    // Cylindrical (corrected: for p = [4,5,6], α = ATAN2(5,4)); the book's numbers fit p = [5,4,6].
    for (p, alpha_deg) in [([4.0, 5.0, 6.0], 51.34), ([5.0f64, 4.0f64, 6.0], 38.66)] {
        let alpha = p[1].atan2(p[0]);
        let r = p[0].hypot(p[1]);
        assert!(angle_close(alpha.to_degrees(), alpha_deg, 0.01));
        assert!((r - 6.403).abs() < 1e-3);
        let t = trans(0.0, 0.0, p[2]) * rot_z(alpha) * trans(r, 0.0, 0.0);
        assert_vec(*t.translation(), p, 1e-12);
    }
    // EX2.19: recover α and r from the restored matrix.
    let (px, py) = (-2.394f64, 6.578f64);
    assert!((py.atan2(px).to_degrees() - 110.0).abs() < 0.01);
    assert!((px.hypot(py) - 7.0).abs() < 1e-3);
    // EX2.20 spherical: both sets reproduce p.
    let p: Vector3<f64> = Vector3::new(4.0, 5.0, 6.0);
    let gamma = p.y.atan2(p.x);
    let r_sb = p.x.hypot(p.y);
    let beta = r_sb.atan2(p.z);
    let r = p.norm();
    assert!((gamma.to_degrees() - 51.34).abs() < 0.01);
    assert!((beta.to_degrees() - 46.86).abs() < 0.01);
    assert!((r - 8.775).abs() < 1e-3);
    for (g, b) in [(gamma, beta), (gamma + PI, -beta)] {
        let t = rot_z(g) * rot_y(b) * trans(0.0, 0.0, r);
        assert_vec(*t.translation(), [4.0, 5.0, 6.0], 1e-12);
    }
}

#[test]
fn ex2_21_rpy_inverse_two_sets() {
    let t = m([
        [0.233, 0.255, 0.939, 4.24],
        [0.113, 0.951, -0.287, 2.65],
        [-0.966, 0.173, 0.192, 6.0],
        [0.0, 0.0, 0.0, 1.0],
    ]);
    let sets = rpy_sets(t.rotation());
    assert!(!sets.singular);
    assert_eq!(sets.sets_rad.len(), 2);
    assert!(contains_set(&sets, [25.87, 74.99, 41.90]), "{:?}", sets);
    // Corrected second set: φo = 105°, not the book's 255°.
    assert!(contains_set(&sets, [205.87, 105.01, 221.90]), "{:?}", sets);
    let r = rpy_matrix(d(26.0), d(75.0), d(42.0));
    assert!((r - t.rotation()).abs().max() < 1e-2);
    for s in &sets.sets_rad {
        assert!((rpy_matrix(s[0], s[1], s[2]) - t.rotation()).abs().max() < BOOK_TOL);
    }
}

#[test]
fn ex2_22_cylindrical_plus_rpy() {
    let (px, py, pz) = (4.24f64, 2.65f64, 6.0);
    let alpha = py.atan2(px);
    assert!((alpha.to_degrees() - 32.005).abs() < 0.01);
    assert!((px.hypot(py) - 5.0).abs() < 1e-3);
    assert_eq!(pz, 6.0);
    let t = m([
        [0.233, 0.255, 0.939, 4.24],
        [0.113, 0.951, -0.287, 2.65],
        [-0.966, 0.173, 0.192, 6.0],
        [0.0, 0.0, 0.0, 1.0],
    ]);
    let phi_a = rpy_sets(t.rotation()).sets_rad[0][0];
    assert!(((phi_a - alpha).to_degrees() - (-6.13)).abs() < 0.05);
}

#[test]
fn ex2_23_euler_inverse_two_sets() {
    let t = m([
        [-0.167, -0.773, -0.612, 7.0],
        [0.932, 0.078, -0.354, 2.0],
        [0.321, -0.630, 0.707, 6.0],
        [0.0, 0.0, 0.0, 1.0],
    ]);
    let sets = euler_sets(t.rotation());
    assert_eq!(sets.sets_rad.len(), 2);
    assert!(contains_set(&sets, [30.05, -45.0, 62.95]), "{:?}", sets);
    // Corrected: θ = +45°, not the book's 135°.
    assert!(contains_set(&sets, [210.05, 45.0, 242.95]), "{:?}", sets);
    // ATAN2(a_y, a_x) itself is 210°: that set comes first.
    assert!(angle_close(
        sets.sets_rad[0][0].to_degrees(),
        210.05,
        BOOK_DEG_TOL
    ));
    for s in &sets.sets_rad {
        assert!((euler_matrix(s[0], s[1], s[2]) - t.rotation()).abs().max() < BOOK_TOL);
    }
}

#[test]
fn ex2_28_ex2_29_fixed_universe_transforms() {
    let (l1, l2) = (0.4, 0.7);
    let u_from_r = trans(0.0, l2, -l1) * rot_x(d(-90.0));
    let r = u_from_r.to_rows();
    assert_rows_close(
        &r,
        &[
            [1.0, 0.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, l2],
            [0.0, -1.0, 0.0, -l1],
            [0.0, 0.0, 0.0, 1.0],
        ],
        1e-12,
    );
    let u_from_r = rot_z(PI) * rot_y(PI) * trans(0.0, -l2, 0.0);
    assert_rows_close(
        &u_from_r.to_rows(),
        &[
            [1.0, 0.0, 0.0, 0.0],
            [0.0, -1.0, 0.0, l2],
            [0.0, 0.0, -1.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
        ],
        1e-12,
    );
}

#[test]
fn app_a_atan2_quadrants_and_sin_cos_equation() {
    assert!((0.966f64.atan2(0.259).to_degrees() - 74.99).abs() < 0.02);
    assert!((0.966f64.atan2(-0.259).to_degrees() - 105.01).abs() < 0.02);
    let a: Matrix3<f64> = nalgebra::Matrix3::new(1.0, 0.0, 1.0, 0.0, 1.0, 4.0, 5.0, -2.0, -1.0);
    assert!((a.determinant() - 2.0).abs() < 1e-12);
    let inv = a.try_inverse().unwrap();
    let want = nalgebra::Matrix3::new(3.5, -1.0, -0.5, 10.0, -3.0, -2.0, -2.5, 1.0, 0.5);
    assert!((inv - want).abs().max() < 1e-12);
}

#[test]
fn rpy_and_euler_singular_rule() {
    let r = rpy_matrix(d(40.0), d(90.0), d(10.0));
    let s = rpy_sets(&r);
    assert!(s.singular && s.sets_rad.len() == 1);
    assert_eq!(s.sets_rad[0][0], 0.0);
    let [a, o, n] = s.sets_rad[0];
    assert!((rpy_matrix(a, o, n) - r).abs().max() < 1e-9);
    let r = euler_matrix(d(40.0), 0.0, d(10.0));
    let s = euler_sets(&r);
    assert!(s.singular && s.sets_rad.len() == 1);
    let [p, t, q] = s.sets_rad[0];
    assert!((euler_matrix(p, t, q) - r).abs().max() < 1e-9);
    assert!((q.to_degrees() - 50.0).abs() < 1e-9);
}

#[test]
fn vendor_formats_known_values() {
    // 90° about z at (100, 200, 300) mm.
    let t = Transform::<Base, Flange>::from_parts_unchecked(rz(d(90.0)), Vector3::new(0.1, 0.2, 0.3));
    let abb = VendorPose::from_transform(&t, VendorFormat::Abb);
    let h = (0.5f64).sqrt();
    assert!((abb.orientation[0] - h).abs() < 1e-12 && (abb.orientation[3] - h).abs() < 1e-12);
    assert!((abb.position[0] - 100.0).abs() < 1e-9);
    let kuka = VendorPose::from_transform(&t, VendorFormat::Kuka);
    assert!((kuka.orientation[0] - 90.0).abs() < 1e-9 && kuka.orientation[1].abs() < 1e-9);
    let fanuc = VendorPose::from_transform(&t, VendorFormat::Fanuc);
    assert!((fanuc.orientation[2] - 90.0).abs() < 1e-9 && fanuc.orientation[0].abs() < 1e-9);
    // FANUC W about fixed X: 30° about x only.
    let t = Transform::<Base, Flange>::from_parts_unchecked(rx(d(30.0)), Vector3::zeros());
    let fanuc = VendorPose::from_transform(&t, VendorFormat::Fanuc);
    assert!((fanuc.orientation[0] - 30.0).abs() < 1e-9);
    let ur = VendorPose::from_transform(&t, VendorFormat::Ur);
    assert!((ur.orientation[0] - d(30.0)).abs() < 1e-12);
}

fn arb_rotation() -> impl Strategy<Value = Matrix3<f64>> {
    (-PI..PI, -PI / 2.0..PI / 2.0, -PI..PI).prop_map(|(a, b, c)| rpy_matrix(a, b, c))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn rpy_both_sets_round_trip(r in arb_rotation()) {
        let s = rpy_sets(&r);
        for set in &s.sets_rad {
            prop_assert!((rpy_matrix(set[0], set[1], set[2]) - r).abs().max() < 1e-9);
        }
        if !s.singular { prop_assert_eq!(s.sets_rad.len(), 2); }
    }

    #[test]
    fn euler_both_sets_round_trip(a in -PI..PI, b in 0.0..PI, c in -PI..PI) {
        let r = euler_matrix(a, b, c);
        let s = euler_sets(&r);
        for set in &s.sets_rad {
            prop_assert!((euler_matrix(set[0], set[1], set[2]) - r).abs().max() < 1e-9);
        }
    }

    #[test]
    fn quaternion_and_rotvec_round_trip(r in arb_rotation()) {
        let q = quat_xyzw_from_matrix(&r);
        prop_assert!(q[3] >= 0.0);
        prop_assert!((matrix_from_quat_xyzw(q).unwrap() - r).abs().max() < 1e-12);
        let v = rotvec_from_matrix(&r);
        prop_assert!((matrix_from_rotvec(v).unwrap() - r).abs().max() < 1e-12);
    }

    #[test]
    fn vendor_formats_round_trip(r in arb_rotation(), x in -2.0..2.0f64, y in -2.0..2.0f64, z in -2.0..2.0f64) {
        let t = Transform::<Base, Flange>::from_parts_unchecked(r, Vector3::new(x, y, z));
        for f in VendorFormat::ALL {
            let v = VendorPose::from_transform(&t, f);
            let back: Transform<Base, Flange> = v.to_transform().unwrap();
            prop_assert!(back.max_abs_diff(&t) < 1e-9, "{:?}", f);
            if f == VendorFormat::Kuka { prop_assert!(v.orientation[1].abs() <= 90.0 + 1e-9); }
        }
    }

    #[test]
    fn inverse_and_matrix_round_trip(r in arb_rotation(), x in -5.0..5.0f64, y in -5.0..5.0f64, z in -5.0..5.0f64) {
        let t = Transform::<Base, Camera>::from_parts_unchecked(r, Vector3::new(x, y, z));
        let back = Transform::<Base, Camera>::from_rows(&t.to_rows()).unwrap();
        prop_assert_eq!(back, t);
        let id = t * t.inverse();
        prop_assert!(id.max_abs_diff(&Transform::identity()) < 1e-12);
        let p = Vector3::new(0.3, -0.2, 1.1);
        prop_assert!((t.inverse().transform_point(&t.transform_point(&p)) - p).norm() < 1e-12);
    }
}

// Tests of the library's internal helpers (moved from its `#[cfg(test)]` modules, so the library is
// built once for the suite, not a second time as its own unit-test binary).

mod frames_units {
    use std::f64::consts::PI;
    use workcell::geometry::frames::*;

    #[test]
    fn rejects_non_rigid_matrices_naming_the_defect() {
        let mut m = Mat::identity().to_rows();
        m[0][0] = f64::NAN;
        assert!(matches!(
            Mat::from_rows(&m),
            Err(FrameError::NotFinite { row: 0, col: 0, .. })
        ));
        let mut m = Mat::identity().to_rows();
        m[3][0] = 1.0;
        assert!(matches!(Mat::from_rows(&m), Err(FrameError::BadLastRow { .. })));
        let mut m = Mat::identity().to_rows();
        m[0][0] = -1.0;
        assert!(matches!(
            Mat::from_rows(&m),
            Err(FrameError::BadDeterminant { .. })
        ));
        let mut m = Mat::identity().to_rows();
        m[0][1] = 0.1;
        assert!(matches!(
            Mat::from_rows(&m),
            Err(FrameError::NotOrthonormal { .. })
        ));
        let mut m = Mat::identity().to_rows();
        m[0][0] = 2.0;
        assert!(Mat::from_rows(&m).is_err());
    }

    #[test]
    fn wrap_pi_range() {
        assert_eq!(wrap_pi(PI), PI);
        assert_eq!(wrap_pi(-PI), PI);
        assert!((wrap_pi(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-15);
    }
}

mod camera_yaml_units {
    use workcell::geometry::camera::CameraModel;

    #[test]
    fn refuses_truncated_yaml_naming_file_and_key() {
        let text = "%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 5.0e2, 0., 3.2e2, 0.,\n";
        let e = CameraModel::from_yaml_str(text, "cam.yml").unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains("cam.yml") && msg.contains("camera_matrix"), "{msg}");
    }

    #[test]
    fn yaml_round_trip() {
        let c = CameraModel::new(
            800.0,
            801.0,
            640.5,
            360.25,
            &[-0.1, 0.01, 1e-4, -2e-4, 0.001],
            1280,
            720,
        )
        .unwrap();
        let back = CameraModel::from_yaml_str(&c.to_yaml(), "mem").unwrap();
        assert_eq!(c, back);
    }
}
