//! `GET /v1/cell`: what the service loaded.

use crate::config::Cell;
use serde::Serialize;

/// The camera's size and focal lengths.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CameraSummary {
    pub fx_px: f64,
    pub fy_px: f64,
    pub height_px: u32,
    pub width_px: u32,
}

/// A configuration file and its FNV-1a 64 hash.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FileHash {
    pub file: String,
    pub fnv1a64: String,
}

/// The loaded cell (fields in alphabetical order, as the answer has always had them).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CellSummary {
    pub camera: CameraSummary,
    pub file: String,
    pub files: Vec<FileHash>,
    pub parts: Vec<String>,
    pub robot: Option<String>,
    pub tag_family: &'static str,
    /// Where tags are searched for: `image`, `foreground` or `candidates` (`tags.search = "auto"`
    /// resolved at load).
    pub tag_search: &'static str,
    /// The coarse pass's decimation of `candidates`; null otherwise.
    pub tag_coarse_decimate: Option<f32>,
    /// Why the search is what it is.
    pub tag_search_note: String,
}

impl From<&Cell> for CellSummary {
    fn from(c: &Cell) -> Self {
        CellSummary {
            camera: CameraSummary {
                fx_px: c.camera.fx_px,
                fy_px: c.camera.fy_px,
                height_px: c.camera.height_px,
                width_px: c.camera.width_px,
            },
            // The cell file's name: answers carry no absolute paths.
            file: c
                .file
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default(),
            files: c
                .hashes
                .iter()
                .map(|(f, h)| FileHash {
                    file: f.clone(),
                    fnv1a64: h.clone(),
                })
                .collect(),
            parts: c.parts.parts.iter().map(|p| p.name.clone()).collect(),
            robot: c.robot.as_ref().map(|r| r.robot.name.clone()),
            tag_family: c.tags.detector.family.name(),
            tag_search: c.tags.search.name(),
            tag_coarse_decimate: c.tags.detector.coarse_decimate,
            tag_search_note: c.tags.search_note.clone(),
        }
    }
}

/// Validates cell text as a sibling of the served cell (its references resolve from the served
/// cell's folder and must stay inside the calibration folder above it): the summary of the cell it
/// would load, or `BAD_CONFIG` with the file and key. Nothing is loaded into the service.
pub fn check_cell(served: &Cell, text: &str) -> Result<CellSummary, super::Error> {
    let dir = served.file.parent().unwrap_or(std::path::Path::new("."));
    let root = dir.parent().unwrap_or(dir);
    let checked = Cell::check_text(text, &dir.join("(posted cell).toml"), root)?;
    Ok(CellSummary::from(&checked))
}

/// `POST /v1/cell/reload`: the cell now in effect and which of its files changed (by hash).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReloadAnswer {
    pub cell: CellSummary,
    /// Files (as the cell names them) whose content differs from the cell that was in effect, or
    /// that the new cell names and the old one did not; sorted.
    pub changed: Vec<String>,
}

/// Loads the served cell's file again, with every file it names: the new cell and what changed,
/// or `BAD_CONFIG` with the file and key (paths relative to the cell's folder) — the caller keeps
/// the running cell then.
pub fn reload_cell(current: &Cell) -> Result<(Cell, ReloadAnswer), super::Error> {
    let new = Cell::load(&current.file).map_err(|e| {
        let mut err = super::Error::from(e);
        if let Some(dir) = current.file.parent() {
            err.message = err.message.replace(&format!("{}/", dir.display()), "");
        }
        err
    })?;
    let old: std::collections::BTreeMap<&str, &str> = current
        .hashes
        .iter()
        .map(|(f, h)| (f.as_str(), h.as_str()))
        .collect();
    let mut changed: Vec<String> = new
        .hashes
        .iter()
        .filter(|(f, h)| old.get(f.as_str()) != Some(&h.as_str()))
        .map(|(f, _)| f.clone())
        .collect();
    changed.sort();
    let answer = ReloadAnswer {
        cell: CellSummary::from(&new),
        changed,
    };
    Ok((new, answer))
}
