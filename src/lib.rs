//! # workcell
//!
//! A vision-guided robot workcell: camera model → vision → frames → inverse kinematics → gripper.
//!
//! # Conventions
//! - Geometry is `f64`, metres and radians inside; degrees only in fields named `_deg`.
//! - Transforms are [`frames::Transform<Dst, Src>`], named `dst_from_src`, composed right to left:
//!   `let base_from_object = base_from_camera * camera_from_object;` (Niku ^A T_B, Eq. 2.22).
//! - 4×4 matrices are row-major with columns n, o, a, p; last row [0 0 0 1].
//! - Book RPY = Rz(φa)·Ry(φo)·Rx(φn); book Euler = Rz(φ)·Ry(θ)·Rz(ψ); quaternions are `quat_xyzw`.
//! - Camera frame: OpenCV optical (x right, y down, z forward); pixel centres at integer coordinates.
//! - Tag and object frames: origin at the centre, x right, y up (toward the top of the printed tag),
//!   z out of the surface toward the camera.
//! - DH is the book's standard DH unless a robot file says `modified_dh`.

pub mod analyze;
pub mod calibrate;
pub mod camera;
pub mod cell;
pub mod frames;
pub mod fuzzy;
pub mod http;
pub mod kinematics;
pub mod localize;
pub mod pipeline;
pub mod recognition;
pub mod render;
pub mod vision;
