//! The camera file's kept versions as the cell sees them: `GET /v1/calibrations` (the current file,
//! the loaded camera, each version) and `POST /v1/calibrations/restore`. The versions themselves
//! (kept on each write, restored under the write lock) are `calibrate::file`'s.

use super::error::Error;
use crate::config::Cell;
use crate::error::ErrorCode;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// One camera calibration file: the current one or a kept version.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CalibrationFile {
    /// As the cell names it (relative to the cell's folder).
    pub file: String,
    /// The version's name (what restore takes); null for the current file.
    pub version: Option<String>,
    /// When the version was replaced (UTC); null for the current file.
    pub replaced_utc: Option<String>,
    pub width_px: Option<u32>,
    pub height_px: Option<u32>,
    pub fx_px: Option<f64>,
    pub fy_px: Option<f64>,
    pub cx_px: Option<f64>,
    pub cy_px: Option<f64>,
    /// `avg_reprojection_error` as written by the calibration.
    pub rms_px: Option<f64>,
    /// Its image size equals the cell's camera (only such a version can be restored).
    pub fits_cell: bool,
    /// Why the file cannot be read as a camera, when it cannot.
    pub unreadable: Option<String>,
}

/// `GET /v1/calibrations`: the cell's camera file and its kept versions, newest first.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CalibrationsAnswer {
    pub current: CalibrationFile,
    pub versions: Vec<CalibrationFile>,
    /// How many versions are kept (older ones are deleted).
    pub keep_versions: usize,
    /// The camera the running service uses (loaded at start, or at the last reload or write).
    pub loaded: CalibrationFile,
    pub warnings: Vec<String>,
}

/// `POST /v1/calibrations/restore`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RestoreRequest {
    /// A version name from `GET /v1/calibrations`.
    pub version: String,
}

/// A camera file as listed: read once (a regular file under the size cap only, so a FIFO or a
/// device named like a version neither blocks nor floods the listing), then parsed.
fn describe(cell: &Cell, file: String, path: &Path, version: Option<(String, String)>) -> CalibrationFile {
    use crate::config::file::{read_config_text, MAX_TEXT_BYTES};
    let text = read_config_text(path, MAX_TEXT_BYTES);
    let cam = text.as_ref().map_err(ToString::to_string).and_then(|t| {
        crate::geometry::camera::CameraModel::from_yaml_str(t, &path.display().to_string())
            .map_err(|e| e.to_string())
    });
    let rms_px = text.as_deref().ok().and_then(crate::calibrate::file::rms_of);
    let fits_cell = cam
        .as_ref()
        .is_ok_and(|c| (c.width_px, c.height_px) == (cell.camera.width_px, cell.camera.height_px));
    let (version, replaced_utc) = version.map_or((None, None), |(v, t)| (Some(v), Some(t)));
    let c = cam.as_ref().ok();
    CalibrationFile {
        version,
        replaced_utc,
        width_px: c.map(|c| c.width_px),
        height_px: c.map(|c| c.height_px),
        fx_px: c.map(|c| c.fx_px),
        fy_px: c.map(|c| c.fy_px),
        cx_px: c.map(|c| c.cx_px),
        cy_px: c.map(|c| c.cy_px),
        rms_px,
        fits_cell,
        // The message names the file by absolute path: answers name it as the cell does.
        unreadable: cam.err().map(|e| e.replace(&path.display().to_string(), &file)),
        file,
    }
}

/// The version's name as the cell would name it: beside the camera file.
fn version_ref(cell: &Cell, name: &str) -> String {
    match cell.camera_ref.rsplit_once('/') {
        Some((dir, _)) => format!("{dir}/{name}"),
        None => name.to_string(),
    }
}

/// `GET /v1/calibrations`.
pub fn list_calibrations(cell: &Cell) -> Result<CalibrationsAnswer, Error> {
    let path = &cell.camera_file;
    let versions = crate::calibrate::file::versions(path)
        .map_err(|e| Error::new(ErrorCode::Internal, format!("listing versions: {e}")))?;
    let c = &cell.camera;
    Ok(CalibrationsAnswer {
        current: describe(cell, cell.camera_ref.clone(), path, None),
        versions: versions
            .into_iter()
            .map(|v| {
                let file = version_ref(cell, &v.name);
                describe(cell, file, &v.path, Some((v.name, v.replaced_utc)))
            })
            .collect(),
        keep_versions: crate::calibrate::file::KEEP_VERSIONS,
        loaded: CalibrationFile {
            file: cell.camera_ref.clone(),
            version: None,
            replaced_utc: None,
            width_px: Some(c.width_px),
            height_px: Some(c.height_px),
            fx_px: Some(c.fx_px),
            fy_px: Some(c.fy_px),
            cx_px: Some(c.cx_px),
            cy_px: Some(c.cy_px),
            rms_px: None,
            fits_cell: true,
            unreadable: None,
        },
        warnings: Vec::new(),
    })
}

/// `POST /v1/calibrations/restore`: puts a kept version back as the cell's camera file (the current
/// file kept as a version). Refused (409) for a version of another image size or one that does not
/// read as a camera; 404 for an unknown version. The checks and the write are one step under the
/// calibration write lock, so concurrent restores (and calibration writes) run one after another,
/// each answering what it did.
pub fn restore_calibration(cell: &Cell, req: &RestoreRequest) -> Result<CalibrationsAnswer, Error> {
    let lock = crate::calibrate::file::lock_writes();
    restore_checked(&lock, cell, req)?;
    drop(lock);
    list_calibrations(cell)
}

/// Checks the version (listed, a camera file, the cell's image size) and puts it back.
fn restore_checked(
    lock: &crate::calibrate::file::WriteLock,
    cell: &Cell,
    req: &RestoreRequest,
) -> Result<(), Error> {
    let listing = list_calibrations(cell)?;
    let Some(v) = listing
        .versions
        .iter()
        .find(|v| v.version.as_deref() == Some(req.version.as_str()))
    else {
        return Err(Error::new(
            ErrorCode::NotFound,
            format!(
                "{} has no version `{}` (GET /v1/calibrations lists them)",
                cell.camera_ref, req.version
            ),
        ));
    };
    let refuse = |why: String| {
        Error::new(
            ErrorCode::CalibrationNotWritten,
            format!("{} not restored: {why}", cell.camera_ref),
        )
    };
    if let Some(why) = &v.unreadable {
        return Err(refuse(format!("{} is not a camera file: {why}", v.file)));
    }
    if !v.fits_cell {
        return Err(refuse(format!(
            "{} is for {}×{} images, the cell's camera is {}×{}",
            v.file,
            v.width_px.unwrap_or(0),
            v.height_px.unwrap_or(0),
            cell.camera.width_px,
            cell.camera.height_px
        )));
    }
    crate::calibrate::file::restore_held(lock, &cell.camera_file, &req.version)
        .map_err(|e| refuse(named_as_cell(cell, &e.to_string())))
}

/// A write error's message with the camera file, and files beside it (its versions), named as the
/// cell names them: answers carry no absolute paths.
pub(super) fn named_as_cell(cell: &Cell, message: &str) -> String {
    let absolute = cell.camera_file.display().to_string();
    let message = message.replace(&absolute, &cell.camera_ref);
    match cell.camera_file.parent() {
        Some(dir) => message.replace(&format!("{}/", dir.display()), &version_ref(cell, "")),
        None => message,
    }
}
