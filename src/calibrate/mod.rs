//! Calibrations: camera intrinsics, hand-eye, and safe calibration files.

pub mod board;
pub mod camera;
pub mod charuco;
mod corners;
pub mod file;
pub mod hand_eye;
pub mod hand_eye_ml;
pub mod plane_sigma;
