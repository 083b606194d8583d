//! Wire types of the camera routes: `GET /v1/cameras`, `PUT /v1/cameras/{id}/frame`.

use crate::cameras::{Frame, SourceStatus};
use serde::Serialize;

/// One camera's state.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CameraState {
    pub id: String,
    /// `push`, `folder` or `genicam`.
    pub source: &'static str,
    pub connected: bool,
    pub frames_total: u64,
    pub errors_total: u64,
    pub last_error: Option<String>,
    pub last_seq: Option<u64>,
    /// Age of the latest frame now (null before the first).
    pub last_frame_age_ms: Option<f64>,
    pub keep: usize,
    /// Older frames are refused with `STALE_FRAME` (null: no limit).
    pub max_frame_age_ms: Option<u64>,
    /// Frames and bytes held now (at most `keep` frames and 64 MiB).
    pub frames_kept: usize,
    pub bytes_kept: usize,
}

impl From<&SourceStatus> for CameraState {
    fn from(s: &SourceStatus) -> Self {
        CameraState {
            id: s.id.clone(),
            source: s.source,
            connected: s.connected,
            frames_total: s.frames_total,
            errors_total: s.errors_total,
            last_error: s.last_error.clone(),
            last_seq: s.last_seq,
            last_frame_age_ms: s.last_frame_age_ms,
            keep: s.keep,
            max_frame_age_ms: s.max_frame_age_ms,
            frames_kept: s.frames_kept,
            bytes_kept: s.bytes_kept,
        }
    }
}

/// `GET /v1/cameras`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CamerasAnswer {
    pub cameras: Vec<CameraState>,
}

impl CamerasAnswer {
    pub fn of(statuses: &[SourceStatus]) -> Self {
        CamerasAnswer {
            cameras: statuses.iter().map(CameraState::from).collect(),
        }
    }
}

/// `PUT /v1/cameras/{id}/frame`: the stored frame.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FrameStored {
    pub camera: String,
    pub seq: u64,
    pub width_px: u64,
    pub height_px: u64,
    pub bytes: usize,
    pub received_unix_ms: u64,
}

impl FrameStored {
    pub fn of(camera: &str, f: &Frame) -> Self {
        FrameStored {
            camera: camera.to_string(),
            seq: f.seq,
            width_px: f.width_px,
            height_px: f.height_px,
            bytes: f.bytes.len(),
            received_unix_ms: f.received_unix_ms,
        }
    }
}
