//! The library on its own, one module per area: frames and orientations (`frames`), the camera model
//! against OpenCV (`camera`), kinematics, image analysis (`vision`), AprilTag poses (`tags`), rendered
//! scenes with exact ground truth (`scenes`), the calibrations (`calibration`), the fuzzy engine and
//! gripper (`fuzzy`), and the native libraries' smoke tests (`smoke`). No HTTP service and no
//! `workcell` process: nothing here makes an `AppState` (which turns OpenCV's own threads off for the
//! whole process), changes the environment or the current directory.

mod calibration;
mod camera;
mod frames;
mod fuzzy;
mod kinematics;
mod scenes;
mod smoke;
mod support;
mod tags;
mod vision;
