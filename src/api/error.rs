//! The one error of the application layer: a stable [`ErrorCode`], a message and structured
//! details. Every area's error converts into it (`?` in the use cases); the HTTP shell renders it as
//! `{"error": {"code", "numeric_code", "message", "details"}}` with the code's status, the CLI as one
//! line on stderr with exit code 2.

use crate::error::ErrorCode;
use serde_json::{json, Value};

/// An error answer.
#[derive(Debug)]
pub struct Error {
    pub code: ErrorCode,
    pub message: String,
    pub details: Value,
}

impl Error {
    pub fn new(code: ErrorCode, message: impl Into<String>) -> Self {
        Error {
            code,
            message: message.into(),
            details: Value::Null,
        }
    }

    pub fn with(mut self, details: Value) -> Self {
        self.details = details;
        self
    }
}

/// Area errors that carry nothing beyond their code and message.
macro_rules! plain_from {
    ($($t:ty),+) => {$(
        impl From<$t> for Error {
            fn from(e: $t) -> Self {
                Error::new(e.code(), e.to_string())
            }
        }
    )+};
}

plain_from!(
    crate::config::PlaneError,
    crate::fuzzy::FuzzyError,
    crate::sim::scene_set::SetError,
    crate::calibrate::camera::CalibError,
    crate::vision::VisionError,
    crate::perception::AnalyzeError,
    crate::pick::PipelineError,
    crate::calibrate::board::BoardError,
    crate::fuzzy::gripper::GripError,
    crate::cameras::SourceError
);

impl From<crate::kinematics::KinError> for Error {
    fn from(e: crate::kinematics::KinError) -> Self {
        let details = match &e {
            crate::kinematics::KinError::Unreachable {
                reason,
                wrist_distance_m,
                reach_min_m,
                reach_max_m,
            } => json!({"reason": reason, "wrist_distance_m": wrist_distance_m,
                        "reach_min_m": reach_min_m, "reach_max_m": reach_max_m}),
            _ => Value::Null,
        };
        Error::new(e.code(), e.to_string()).with(details)
    }
}

impl From<crate::calibrate::hand_eye::HandEyeError> for Error {
    /// Hand-eye refusals are one HTTP code, `DEGENERATE_SAMPLES`, with the precise reason in
    /// `details.reason`; non-finite input and solver faults keep their own codes.
    fn from(e: crate::calibrate::hand_eye::HandEyeError) -> Self {
        let code = match e.code() {
            c @ (ErrorCode::NotFinite | ErrorCode::Internal | ErrorCode::BadInput) => c,
            _ => ErrorCode::DegenerateSamples,
        };
        Error::new(code, format!("{e} ({})", e.code())).with(json!({"reason": e.code().as_str()}))
    }
}

impl From<crate::calibrate::file::WriteError> for Error {
    fn from(e: crate::calibrate::file::WriteError) -> Self {
        Error::new(ErrorCode::CalibrationNotWritten, e.to_string())
    }
}

impl From<serde_json::Error> for Error {
    /// Serialising an answer failed: a fault of the service.
    fn from(e: serde_json::Error) -> Self {
        Error::new(ErrorCode::Internal, format!("answer not serialisable: {e}"))
    }
}

impl From<crate::config::CellError> for Error {
    /// A bad cell: `BAD_CONFIG` with the key in `details`.
    fn from(e: crate::config::CellError) -> Self {
        let crate::config::CellError::Key { key, .. } = &e;
        let details = json!({"key": key});
        Error::new(e.code(), e.to_string()).with(details)
    }
}
