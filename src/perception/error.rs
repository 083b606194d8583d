//! The error of locating and analysing an image.

use crate::vision::VisionError;

/// Errors of analysis.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AnalyzeError {
    #[error(transparent)]
    Vision(#[from] VisionError),
    #[error(transparent)]
    Plane(#[from] crate::config::PlaneError),
    #[error("image is {got_w}×{got_h} but the camera is calibrated for {want_w}×{want_h}")]
    SizeMismatch {
        got_w: usize,
        got_h: usize,
        want_w: u32,
        want_h: u32,
    },
    #[error(transparent)]
    Budget(#[from] crate::deadline::Exceeded),
}

impl AnalyzeError {
    pub fn code(&self) -> crate::error::ErrorCode {
        match self {
            AnalyzeError::Vision(e) => e.code(),
            AnalyzeError::Plane(e) => e.code(),
            AnalyzeError::SizeMismatch { .. } => crate::error::ErrorCode::ImageSizeMismatch,
            AnalyzeError::Budget(e) => e.code(),
        }
    }
}
