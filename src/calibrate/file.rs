//! Writing calibration files safely: atomically (temporary file + rename), never replacing a better
//! calibration unless forced, and keeping the previous file as `NAME.bak`.

use crate::geometry::camera::CameraModel;
use std::path::Path;

/// Errors of writing a calibration.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WriteError {
    #[error("{file}: {reason}")]
    Io { file: String, reason: String },
    #[error("{file} holds a better calibration (RMS {existing_rms_px:.4} px ≤ new {new_rms_px:.4} px); use --force to replace it")]
    WouldReplaceBetter {
        file: String,
        existing_rms_px: f64,
        new_rms_px: f64,
    },
}

/// Reads the `avg_reprojection_error` of an existing OpenCV calibration file, if any.
fn existing_rms(path: &Path) -> Option<f64> {
    let text = std::fs::read_to_string(path).ok()?;
    text.lines().find_map(|l| {
        l.trim()
            .strip_prefix("avg_reprojection_error:")
            .and_then(|v| v.trim().parse().ok())
    })
}

/// Writes `camera` (with its RMS) to `path`: refuses to replace a file with a lower RMS unless `force`;
/// the old file is kept as `path.bak`; the write goes to `path.tmp` first and is renamed into place, so
/// an interrupted write leaves the previous file intact.
pub fn write_camera(path: &Path, camera: &CameraModel, rms_px: f64, force: bool) -> Result<(), WriteError> {
    let file = path.display().to_string();
    let io = |e: std::io::Error| WriteError::Io {
        file: file.clone(),
        reason: e.to_string(),
    };
    if path.exists() && !force {
        if let Some(old) = existing_rms(path) {
            if old <= rms_px {
                return Err(WriteError::WouldReplaceBetter {
                    file,
                    existing_rms_px: old,
                    new_rms_px: rms_px,
                });
            }
        }
    }
    let text = format!("{}avg_reprojection_error: {rms_px:.17e}\n", camera.to_yaml());
    write_atomic(path, text.as_bytes()).map_err(io)
}

/// Atomic replace with a backup of the previous content.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    use std::io::Write;
    let tmp = path.with_extension(format!(
        "{}.tmp",
        path.extension().and_then(|e| e.to_str()).unwrap_or("")
    ));
    {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
    }
    if path.exists() {
        let bak = path.with_extension(format!(
            "{}.bak",
            path.extension().and_then(|e| e.to_str()).unwrap_or("")
        ));
        std::fs::copy(path, bak)?;
    }
    std::fs::rename(&tmp, path)
}
