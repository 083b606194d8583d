//! Typed rigid transforms and orientation conventions.
//!
//! A [`Transform<Dst, Src>`] is the book's ^Dst T_Src: it maps coordinates of a point given in frame
//! `Src` into frame `Dst` (`p_dst = dst_from_src * p_src`, Niku Eq. 2.22). Composition only compiles
//! when the middle frames match: `Transform<A, B> * Transform<B, C> = Transform<A, C>`.
//!
//! Matrices are 4×4 row-major with columns n, o, a, p (Niku Eq. 2.8); positions in metres, angles in
//! radians unless a name says `_deg`.
//!
//! Orientation sets follow the book exactly:
//! - RPY (φa, φo, φn) = Rz(φa)·Ry(φo)·Rx(φn) (Eq. 2.38, "roll" about z). Two solution sets (Eq. 2.42–2.44).
//! - Euler (φ, θ, ψ) = Rz(φ)·Ry(θ)·Rz(ψ) (Eq. 2.45). Two solution sets (Eq. 2.48–2.50).
//!
//! Singularity rule (not in the book): at RPY φo = ±90° (n_x = n_y = 0) and at Euler θ = 0°/180°
//! (a_x = a_y = 0) only a sum/difference of two angles is defined; the first angle (φa resp. φ) is set
//! to 0, the remaining angles are solved exactly, one set is returned and `singular` is true.

use nalgebra::{Matrix3, Matrix4, Rotation3, UnitQuaternion, Vector3};
use serde::Deserialize;
use std::f64::consts::PI;
use std::fmt;
use std::marker::PhantomData;
use std::ops::Mul;

/// A named coordinate frame (a zero-sized marker type).
pub trait Frame: Copy + Clone + fmt::Debug + 'static {
    /// Short name used in messages and configuration keys (`base`, `camera`, …).
    const NAME: &'static str;
}

macro_rules! frames {
    ($($(#[$m:meta])* $ty:ident => $name:literal),* $(,)?) => {
        $(
            $(#[$m])*
            #[derive(Copy, Clone, Debug, PartialEq, Eq)]
            pub struct $ty;
            impl Frame for $ty { const NAME: &'static str = $name; }
        )*
    };
}

frames! {
    /// The cell's universe frame U.
    World => "world",
    /// Robot base frame R (the DH 0-frame).
    Base => "base",
    /// Last DH frame of the arm (frame n).
    LastLink => "last_link",
    /// The hand / tool flange H (end-plate).
    Flange => "flange",
    /// The tool centre point E (e.g. gripper fingertip centre).
    Tcp => "tcp",
    /// Camera, OpenCV optical convention: x right, y down, z forward.
    Camera => "camera",
    /// A recognised object: origin at the top-face centre, x along the principal axis, z toward the camera.
    Object => "object",
    /// A grasp frame on an object, where the TCP must go.
    Grasp => "grasp",
    /// An AprilTag: origin at the centre, x right, y up (toward the top of the tag), z out of the tag.
    Tag => "tag",
    /// The work plane: z is the plane normal toward the camera.
    Plane => "plane",
    /// A rigid bundle of tags: the frame its `bundle_from_tag` transforms are given in.
    Bundle => "bundle",
    /// An anonymous frame for book exercises and intermediate results.
    Any => "any",
}

/// Tolerance for accepting a 3×3 block as a rotation: |RᵀR − I| and |det R − 1|.
/// 1e-6 admits matrices printed with ~7 significant digits but rejects real skew or scale.
pub const ROTATION_TOL: f64 = 1e-6;

/// Why a 4×4 matrix is not a rigid transform.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FrameError {
    #[error("matrix element ({row},{col}) is not finite ({value})")]
    NotFinite { row: usize, col: usize, value: f64 },
    #[error("last row must be [0 0 0 1], found {found:?}")]
    BadLastRow { found: [f64; 4] },
    #[error("rotation block is not orthonormal: max |RᵀR − I| = {error:.3e} > {tol:.1e}")]
    NotOrthonormal { error: f64, tol: f64 },
    #[error("rotation block has det = {det:.6} (a reflection or scale, expected +1)")]
    BadDeterminant { det: f64 },
    #[error("matrix must be 4 rows of 4 numbers, got {rows} row(s) with lengths {lengths:?}")]
    BadShape { rows: usize, lengths: Vec<usize> },
}

/// ^Dst T_Src: a rigid transform from frame `Src` to frame `Dst`.
#[derive(Debug)]
pub struct Transform<Dst: Frame, Src: Frame> {
    rot: Matrix3<f64>,
    p: Vector3<f64>,
    _f: PhantomData<fn() -> (Dst, Src)>,
}

impl<D: Frame, S: Frame> Clone for Transform<D, S> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<D: Frame, S: Frame> Copy for Transform<D, S> {}

impl<D: Frame, S: Frame> PartialEq for Transform<D, S> {
    fn eq(&self, other: &Self) -> bool {
        self.rot == other.rot && self.p == other.p
    }
}

impl<D: Frame, S: Frame> Transform<D, S> {
    /// The identity transform.
    pub fn identity() -> Self {
        Self::from_parts_unchecked(Matrix3::identity(), Vector3::zeros())
    }

    /// Builds from a rotation matrix and a translation without checking orthonormality.
    /// Internal constructors (DH products, exact rotations) use this; external input goes through
    /// [`Transform::from_rows`].
    pub fn from_parts_unchecked(rot: Matrix3<f64>, p: Vector3<f64>) -> Self {
        Self {
            rot,
            p,
            _f: PhantomData,
        }
    }

    /// Builds from a rotation and a translation (metres).
    pub fn from_rotation_translation(rot: &Rotation3<f64>, p: Vector3<f64>) -> Self {
        Self::from_parts_unchecked(*rot.matrix(), p)
    }

    /// Builds from a 4×4 row-major matrix (columns n, o, a, p), checking that it is rigid
    /// within [`ROTATION_TOL`].
    pub fn from_rows(m: &[[f64; 4]; 4]) -> Result<Self, FrameError> {
        Self::from_rows_with_tolerance(m, ROTATION_TOL)
    }

    /// As [`Transform::from_rows`] with an explicit tolerance (book matrices printed to 3 decimals
    /// need about 2e-3).
    pub fn from_rows_with_tolerance(m: &[[f64; 4]; 4], tol: f64) -> Result<Self, FrameError> {
        for (r, row) in m.iter().enumerate() {
            for (c, &v) in row.iter().enumerate() {
                if !v.is_finite() {
                    return Err(FrameError::NotFinite {
                        row: r,
                        col: c,
                        value: v,
                    });
                }
            }
        }
        if m[3] != [0.0, 0.0, 0.0, 1.0] {
            let close = m[3]
                .iter()
                .zip([0.0, 0.0, 0.0, 1.0])
                .all(|(a, b)| (a - b).abs() <= 1e-12);
            if !close {
                return Err(FrameError::BadLastRow { found: m[3] });
            }
        }
        let rot = Matrix3::new(
            m[0][0], m[0][1], m[0][2], m[1][0], m[1][1], m[1][2], m[2][0], m[2][1], m[2][2],
        );
        let det = rot.determinant();
        if det < 0.0 {
            return Err(FrameError::BadDeterminant { det });
        }
        let err = (rot.transpose() * rot - Matrix3::identity()).abs().max();
        if err > tol {
            return Err(FrameError::NotOrthonormal { error: err, tol });
        }
        if (det - 1.0).abs() > tol {
            return Err(FrameError::BadDeterminant { det });
        }
        Ok(Self::from_parts_unchecked(
            rot,
            Vector3::new(m[0][3], m[1][3], m[2][3]),
        ))
    }

    /// Parses a JSON-like nested vector (e.g. from the CLI or HTTP) as a 4×4 row-major matrix.
    pub fn from_nested(rows: &[Vec<f64>]) -> Result<Self, FrameError> {
        if rows.len() != 4 || rows.iter().any(|r| r.len() != 4) {
            return Err(FrameError::BadShape {
                rows: rows.len(),
                lengths: rows.iter().map(Vec::len).collect(),
            });
        }
        let mut m = [[0.0; 4]; 4];
        for (r, row) in rows.iter().enumerate() {
            m[r].copy_from_slice(row);
        }
        Self::from_rows(&m)
    }

    /// The 4×4 row-major matrix (columns n, o, a, p).
    pub fn to_rows(&self) -> [[f64; 4]; 4] {
        let r = &self.rot;
        [
            [r[(0, 0)], r[(0, 1)], r[(0, 2)], self.p.x],
            [r[(1, 0)], r[(1, 1)], r[(1, 2)], self.p.y],
            [r[(2, 0)], r[(2, 1)], r[(2, 2)], self.p.z],
            [0.0, 0.0, 0.0, 1.0],
        ]
    }

    /// The homogeneous 4×4 matrix.
    pub fn to_matrix4(&self) -> Matrix4<f64> {
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&self.rot);
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&self.p);
        m
    }

    /// The rotation block.
    pub fn rotation(&self) -> &Matrix3<f64> {
        &self.rot
    }

    /// The position column p (metres).
    pub fn translation(&self) -> &Vector3<f64> {
        &self.p
    }

    /// The inverse ^Src T_Dst in the book's closed form [Rᵀ | −Rᵀp] (Eq. 2.31).
    pub fn inverse(&self) -> Transform<S, D> {
        let rt = self.rot.transpose();
        Transform::from_parts_unchecked(rt, -(rt * self.p))
    }

    /// Maps a point (w = 1) from `Src` to `Dst` coordinates.
    pub fn transform_point(&self, p_src: &Vector3<f64>) -> Vector3<f64> {
        self.rot * p_src + self.p
    }

    /// Maps a direction (w = 0): rotation only.
    pub fn transform_direction(&self, v_src: &Vector3<f64>) -> Vector3<f64> {
        self.rot * v_src
    }

    /// Relabels the source frame. The one greppable way to say "these frames coincide"
    /// (e.g. put the TCP on the grasp frame).
    pub fn identify_src<S2: Frame>(self) -> Transform<D, S2> {
        Transform::from_parts_unchecked(self.rot, self.p)
    }

    /// Relabels the destination frame.
    pub fn identify_dst<D2: Frame>(self) -> Transform<D2, S> {
        Transform::from_parts_unchecked(self.rot, self.p)
    }

    /// Position distance (m) and rotation angle (rad) between two transforms with the same frames.
    pub fn distance_to(&self, other: &Self) -> (f64, f64) {
        let dp = (self.p - other.p).norm();
        (dp, rotation_angle(&(self.rot.transpose() * other.rot)))
    }

    /// Largest absolute element difference of the 4×4 matrices.
    pub fn max_abs_diff(&self, other: &Self) -> f64 {
        (self.rot - other.rot)
            .abs()
            .max()
            .max((self.p - other.p).abs().max())
    }

    /// Quaternion (x, y, z, w) with w ≥ 0.
    pub fn quat_xyzw(&self) -> [f64; 4] {
        quat_xyzw_from_matrix(&self.rot)
    }

    /// Builds a transform from a position (m) and a quaternion (x, y, z, w); the quaternion is
    /// normalised and must not be zero or non-finite.
    pub fn from_position_quat_xyzw(p_m: [f64; 3], q: [f64; 4]) -> Result<Self, OrientationError> {
        Ok(Self::from_parts_unchecked(
            matrix_from_quat_xyzw(q)?,
            checked_vec(p_m, "position")?,
        ))
    }
}

impl<A: Frame, B: Frame, C: Frame> Mul<Transform<B, C>> for Transform<A, B> {
    type Output = Transform<A, C>;
    fn mul(self, rhs: Transform<B, C>) -> Transform<A, C> {
        Transform::from_parts_unchecked(self.rot * rhs.rot, self.rot * rhs.p + self.p)
    }
}

impl<A: Frame, B: Frame, C: Frame> Mul<&Transform<B, C>> for &Transform<A, B> {
    type Output = Transform<A, C>;
    fn mul(self, rhs: &Transform<B, C>) -> Transform<A, C> {
        *self * *rhs
    }
}

/// A book-exercise transform between anonymous frames.
pub type Mat = Transform<Any, Any>;

/// Trans(dx, dy, dz) (Eq. 2.14).
pub fn trans(x: f64, y: f64, z: f64) -> Mat {
    Transform::from_parts_unchecked(Matrix3::identity(), Vector3::new(x, y, z))
}

/// Rot(x, θ) (Eq. 2.20).
pub fn rot_x(theta_rad: f64) -> Mat {
    Transform::from_parts_unchecked(rx(theta_rad), Vector3::zeros())
}

/// Rot(y, θ) (Eq. 2.20).
pub fn rot_y(theta_rad: f64) -> Mat {
    Transform::from_parts_unchecked(ry(theta_rad), Vector3::zeros())
}

/// Rot(z, θ) (Eq. 2.21).
pub fn rot_z(theta_rad: f64) -> Mat {
    Transform::from_parts_unchecked(rz(theta_rad), Vector3::zeros())
}

/// 3×3 Rot(x, θ).
pub fn rx(t: f64) -> Matrix3<f64> {
    let (s, c) = t.sin_cos();
    Matrix3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c)
}

/// 3×3 Rot(y, θ).
pub fn ry(t: f64) -> Matrix3<f64> {
    let (s, c) = t.sin_cos();
    Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c)
}

/// 3×3 Rot(z, θ).
pub fn rz(t: f64) -> Matrix3<f64> {
    let (s, c) = t.sin_cos();
    Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
}

/// Rotation angle (rad, in [0, π]) of a rotation matrix, robust near 0 and π.
pub fn rotation_angle(r: &Matrix3<f64>) -> f64 {
    let skew = Vector3::new(
        r[(2, 1)] - r[(1, 2)],
        r[(0, 2)] - r[(2, 0)],
        r[(1, 0)] - r[(0, 1)],
    );
    let s = 0.5 * skew.norm();
    let c = 0.5 * (r.trace() - 1.0);
    if c > 0.0 && s < 1e-6 {
        // atan(s/c) = s/c − (s/c)³/3 + …: below 1e-6 the cubic term is under 4e-19 (residual checks).
        return s / c;
    }
    s.atan2(c)
}

/// Wraps an angle to (−π, π].
pub fn wrap_pi(a: f64) -> f64 {
    // Fast paths (no fmod) for the values IK produces.
    if a > -PI && a <= PI {
        return a;
    }
    if a > PI && a <= 3.0 * PI {
        return a - 2.0 * PI;
    }
    if a > -3.0 * PI && a <= -PI {
        return a + 2.0 * PI;
    }
    let mut x = (a + PI).rem_euclid(2.0 * PI) - PI;
    if x <= -PI {
        x += 2.0 * PI;
    }
    x
}

/// Singularity threshold for orientation sets: |cos| below this counts as singular.
/// At 1e-9 the two-angle coupling error is below 1e-9 rad.
pub const ORIENTATION_SINGULAR_TOL: f64 = 1e-9;

/// Errors in orientation input.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OrientationError {
    #[error("{what} has a non-finite component")]
    NotFinite { what: &'static str },
    #[error("quaternion has zero length")]
    ZeroQuaternion,
}

fn checked_vec(v: [f64; 3], what: &'static str) -> Result<Vector3<f64>, OrientationError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(Vector3::new(v[0], v[1], v[2]))
    } else {
        Err(OrientationError::NotFinite { what })
    }
}

/// Solutions of an orientation inverse: one or two angle triples (rad) and whether the rotation was
/// singular for this convention (then one set, first angle 0).
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct AngleSets {
    pub sets_rad: Vec<[f64; 3]>,
    pub singular: bool,
}

/// Book RPY: Rz(φa)·Ry(φo)·Rx(φn) (Eq. 2.38).
pub fn rpy_matrix(phi_a: f64, phi_o: f64, phi_n: f64) -> Matrix3<f64> {
    rz(phi_a) * ry(phi_o) * rx(phi_n)
}

/// Inverse RPY (Eq. 2.42–2.44): both sets, the one with φa = ATAN2(n_y, n_x) first.
/// Angles wrapped to (−π, π].
pub fn rpy_sets(r: &Matrix3<f64>) -> AngleSets {
    let (nx, ny, nz) = (r[(0, 0)], r[(1, 0)], r[(2, 0)]);
    let (ox, oy) = (r[(0, 1)], r[(1, 1)]);
    let (ax, ay) = (r[(0, 2)], r[(1, 2)]);
    let solve = |phi_a: f64| {
        let (s, c) = phi_a.sin_cos();
        let phi_o = (-nz).atan2(nx * c + ny * s);
        let phi_n = (-ay * c + ax * s).atan2(oy * c - ox * s);
        [wrap_pi(phi_a), wrap_pi(phi_o), wrap_pi(phi_n)]
    };
    if nx.hypot(ny) < ORIENTATION_SINGULAR_TOL {
        return AngleSets {
            sets_rad: vec![solve(0.0)],
            singular: true,
        };
    }
    let a1 = ny.atan2(nx);
    AngleSets {
        sets_rad: vec![solve(a1), solve(a1 + PI)],
        singular: false,
    }
}

/// Book Euler: Rz(φ)·Ry(θ)·Rz(ψ) (Eq. 2.45).
pub fn euler_matrix(phi: f64, theta: f64, psi: f64) -> Matrix3<f64> {
    rz(phi) * ry(theta) * rz(psi)
}

/// Inverse Euler (Eq. 2.48–2.50): both sets (φ, θ, ψ), the one with φ = ATAN2(a_y, a_x) first.
pub fn euler_sets(r: &Matrix3<f64>) -> AngleSets {
    let (nx, ny) = (r[(0, 0)], r[(1, 0)]);
    let (ox, oy) = (r[(0, 1)], r[(1, 1)]);
    let (ax, ay, az) = (r[(0, 2)], r[(1, 2)], r[(2, 2)]);
    let solve = |phi: f64| {
        let (s, c) = phi.sin_cos();
        let psi = (-nx * s + ny * c).atan2(-ox * s + oy * c);
        let theta = (ax * c + ay * s).atan2(az);
        [wrap_pi(phi), wrap_pi(theta), wrap_pi(psi)]
    };
    if ax.hypot(ay) < ORIENTATION_SINGULAR_TOL {
        return AngleSets {
            sets_rad: vec![solve(0.0)],
            singular: true,
        };
    }
    let p1 = ay.atan2(ax);
    AngleSets {
        sets_rad: vec![solve(p1), solve(p1 + PI)],
        singular: false,
    }
}

/// Quaternion (x, y, z, w), canonical sign w ≥ 0 (for w = 0 the first non-zero of x, y, z is > 0).
pub fn quat_xyzw_from_matrix(r: &Matrix3<f64>) -> [f64; 4] {
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*r));
    let mut v = [q.i, q.j, q.k, q.w];
    let first = [v[3], v[0], v[1], v[2]]
        .into_iter()
        .find(|x| x.abs() > 1e-15)
        .unwrap_or(1.0);
    if first < 0.0 {
        v.iter_mut().for_each(|x| *x = -*x);
    }
    v
}

/// Rotation matrix from a quaternion (x, y, z, w); normalised first.
pub fn matrix_from_quat_xyzw(q: [f64; 4]) -> Result<Matrix3<f64>, OrientationError> {
    if q.iter().any(|x| !x.is_finite()) {
        return Err(OrientationError::NotFinite { what: "quaternion" });
    }
    let n = q.iter().map(|x| x * x).sum::<f64>().sqrt();
    if n < 1e-12 {
        return Err(OrientationError::ZeroQuaternion);
    }
    let uq = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[3], q[0], q[1], q[2]));
    Ok(*uq.to_rotation_matrix().matrix())
}

/// Rotation vector (axis · angle, rad; Universal Robots' Rx, Ry, Rz), angle in [0, π].
pub fn rotvec_from_matrix(r: &Matrix3<f64>) -> [f64; 3] {
    let [x, y, z, w] = quat_xyzw_from_matrix(r);
    let s = (x * x + y * y + z * z).sqrt();
    if s < 1e-300 {
        return [0.0; 3];
    }
    let angle = 2.0 * s.atan2(w);
    [x / s * angle, y / s * angle, z / s * angle]
}

/// Rotation matrix from a rotation vector (rad).
pub fn matrix_from_rotvec(v: [f64; 3]) -> Result<Matrix3<f64>, OrientationError> {
    let v = checked_vec(v, "rotation vector")?;
    Ok(*Rotation3::new(v).matrix())
}

/// The pendant formats integrators type into robot controllers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VendorFormat {
    /// ABB RAPID robtarget: [x, y, z] mm and quaternion [q1, q2, q3, q4] = (w, x, y, z).
    Abb,
    /// KUKA KRL frame: X, Y, Z mm and A, B, C deg, intrinsic Z-Y′-X″ (A about Z, B about Y′, C about X″).
    Kuka,
    /// FANUC: X, Y, Z mm and W, P, R deg, fixed-axis X then Y then Z: R = Rz(R)·Ry(P)·Rx(W).
    Fanuc,
    /// Universal Robots: X, Y, Z m and rotation vector Rx, Ry, Rz rad.
    Ur,
}

impl VendorFormat {
    pub const ALL: [VendorFormat; 4] = [
        VendorFormat::Abb,
        VendorFormat::Kuka,
        VendorFormat::Fanuc,
        VendorFormat::Ur,
    ];

    pub fn parse(s: &str) -> Option<Self> {
        match s.to_ascii_lowercase().as_str() {
            "abb" => Some(Self::Abb),
            "kuka" => Some(Self::Kuka),
            "fanuc" => Some(Self::Fanuc),
            "ur" => Some(Self::Ur),
            _ => None,
        }
    }
}

/// A pose in a vendor's pendant format. Field meaning depends on `format` (see [`VendorFormat`]);
/// `position` is in mm for ABB, KUKA, FANUC and m for UR; `orientation` holds the vendor's numbers in
/// the vendor's order and unit.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct VendorPose {
    pub format: VendorFormat,
    pub position: [f64; 3],
    pub orientation: Vec<f64>,
}

impl VendorPose {
    /// Converts a transform to the vendor's format. KUKA and FANUC pick the RPY set with
    /// |B| ≤ 90° resp. |P| ≤ 90° (their controllers' convention); at the singularity A resp. R = 0.
    pub fn from_transform<D: Frame, S: Frame>(t: &Transform<D, S>, format: VendorFormat) -> Self {
        let p = t.translation();
        let mm = [p.x * 1e3, p.y * 1e3, p.z * 1e3];
        match format {
            VendorFormat::Abb => {
                let [x, y, z, w] = t.quat_xyzw();
                VendorPose {
                    format,
                    position: mm,
                    orientation: vec![w, x, y, z],
                }
            }
            VendorFormat::Kuka | VendorFormat::Fanuc => {
                let sets = rpy_sets(t.rotation());
                let s = sets
                    .sets_rad
                    .iter()
                    .find(|s| s[1].abs() <= PI / 2.0 + 1e-12)
                    .copied()
                    .unwrap_or(sets.sets_rad[0]);
                let deg = [s[0].to_degrees(), s[1].to_degrees(), s[2].to_degrees()];
                let orientation = if format == VendorFormat::Kuka {
                    deg.to_vec() // A, B, C
                } else {
                    vec![deg[2], deg[1], deg[0]] // W, P, R
                };
                VendorPose {
                    format,
                    position: mm,
                    orientation,
                }
            }
            VendorFormat::Ur => VendorPose {
                format,
                position: [p.x, p.y, p.z],
                orientation: rotvec_from_matrix(t.rotation()).to_vec(),
            },
        }
    }

    /// Converts back to a transform.
    pub fn to_transform<D: Frame, S: Frame>(&self) -> Result<Transform<D, S>, OrientationError> {
        let o = &self.orientation;
        let need = if self.format == VendorFormat::Abb { 4 } else { 3 };
        if o.len() != need || o.iter().any(|x| !x.is_finite()) {
            return Err(OrientationError::NotFinite {
                what: "vendor orientation",
            });
        }
        let pos = checked_vec(self.position, "vendor position")?;
        let (rot, p_m) = match self.format {
            VendorFormat::Abb => (matrix_from_quat_xyzw([o[1], o[2], o[3], o[0]])?, pos * 1e-3),
            VendorFormat::Kuka => (
                rpy_matrix(o[0].to_radians(), o[1].to_radians(), o[2].to_radians()),
                pos * 1e-3,
            ),
            VendorFormat::Fanuc => (
                rpy_matrix(o[2].to_radians(), o[1].to_radians(), o[0].to_radians()),
                pos * 1e-3,
            ),
            VendorFormat::Ur => (matrix_from_rotvec([o[0], o[1], o[2]])?, pos),
        };
        Ok(Transform::from_parts_unchecked(rot, p_m))
    }
}
