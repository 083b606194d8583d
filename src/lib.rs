//! # workcell
//!
//! A vision-guided robot workcell: camera model → vision → frames → inverse kinematics → gripper.
//!
//! # Floors
//! Each module uses only the modules on the floors below it (checked by `tests/architecture.rs`):
//! `error`, `deadline`, `geometry` → `vision` → `parts` → `kinematics`, `fuzzy`, `calibrate` → `config` →
//! `perception` → `pick` → `sim`, `cameras` (camera sources), `journal` → `api` (the JSON contract and
//! the use cases without a running service) → `service` (the running service: state, pool, PLC flow,
//! the pick use case) → the protocol leaves `http` and `modbus` → the shell `cli`.
//!
//! # Conventions
//! - Geometry is `f64`, metres and radians inside; degrees only in fields named `_deg`.
//! - Transforms are [`geometry::frames::Transform<Dst, Src>`], named `dst_from_src`, composed right
//!   to left: `let base_from_object = base_from_camera * camera_from_object;` (Niku ^A T_B, Eq. 2.22).
//! - 4×4 matrices are row-major with columns n, o, a, p; last row [0 0 0 1].
//! - Book RPY = Rz(φa)·Ry(φo)·Rx(φn); book Euler = Rz(φ)·Ry(θ)·Rz(ψ); quaternions are `quat_xyzw`.
//! - Camera frame: OpenCV optical (x right, y down, z forward); pixel centres at integer coordinates.
//! - Tag and object frames: origin at the centre, x right, y up (toward the top of the printed tag),
//!   z out of the surface toward the camera.
//! - DH is the book's standard DH unless a robot file says `modified_dh`.

pub mod api;
pub mod calibrate;
pub mod cameras;
pub mod cli;
pub mod config;
pub mod deadline;
pub mod error;
pub mod fuzzy;
pub mod geometry;
pub mod http;
pub mod journal;
pub mod kinematics;
pub mod modbus;
pub mod parts;
pub mod perception;
pub mod pick;
pub mod service;
pub mod sim;
#[cfg(feature = "testing")]
pub mod testing;
pub mod vision;
