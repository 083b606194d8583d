//! The JSON contract and the use cases behind it. The shells (`http`, `cli`) parse their input into
//! the request types here, call one function, and send the answer type back; domain types below this
//! floor are not serialisable, so reshaping a domain type cannot change the contract unnoticed
//! (`tests/golden/` pins the demo answers).

pub mod batch;
pub mod batch_report;
mod calibrate;
mod calibrations;
mod cameras;
mod cell;
mod error;
mod fuzzy;
mod journal;
mod motion;
mod overlay;
mod perception;
mod pick;
pub mod picking;
mod plc;
mod pose;
mod request;
mod tune;
pub use tune::{tune, TuneAnswer, TuneCandidate};

pub use calibrate::{
    background, calibrate_camera, calibrate_cell_camera, calibrate_cell_hand_eye, calibrate_plane, hand_eye,
    hand_eye_mode, BackgroundAnswer, CameraCalAnswer, CameraCalRequest, HandEyeAnswer, HandEyeRequest,
    PlaneAnswer,
};
pub use calibrations::{
    list_calibrations, restore_calibration, CalibrationFile, CalibrationsAnswer, RestoreRequest,
};
pub use cameras::{CameraState, CamerasAnswer, FrameStored};
pub use cell::{check_cell, reload_cell, resolved_cell, CellSummary, ReloadAnswer};
pub use error::Error;
pub use fuzzy::{evaluate as evaluate_fuzzy, FuzzyAnswer};
pub use journal::{export_journal, ExportAnswer};
pub use motion::{
    fk, fk_joints, fk_of, grip, grip_with, ik, ik_of, FkAnswer, FkRequest, GripAnswer, GripRequest, IkAnswer,
    IkRequest,
};
#[cfg(feature = "testing")]
pub(crate) use overlay::inside;
pub use overlay::{AxesPx, BlobMark, Overlay, TagMark, TargetMark};
pub use perception::{AnalyzeAnswer, Blob, LocateAnswer};
pub use pick::{refusal_code, status_name, PickAnswer};
pub use picking::Asked;
#[cfg(feature = "testing")]
pub(crate) use plc::fixed;
pub use plc::{
    longest_answer, plc_request, status_answer, Flat, Layout, PlcRequest, MS_SATURATE, PLC_STRING_BYTES,
    SEQ_MAX,
};
pub use pose::{FramePose, Pose, VendorPose};
pub use request::{
    cell_robot, current_joints, flag_text, joints_for, joints_value, number_list, pick_request, PickFields,
};
