//! `[[cameras]]`: the cell's camera sources — where frames come from when a request does not post
//! an image. `push`: frames are `PUT` to the service; `folder`: a directory of images replayed in
//! name order (demos, dry runs, tests).

use super::raw::RawCameraSource;
use super::{CellError, KeyErr};
use std::path::{Path, PathBuf};

use std::time::Duration;

/// Frames a source keeps at most.
pub const MAX_KEEP: usize = 64;

/// Where a camera's frames come from.
#[derive(Debug, Clone, PartialEq)]
pub enum SourceKind {
    /// Frames `PUT /v1/cameras/{id}/frame`.
    Push,
    /// Image files of a directory, in name order, one per `interval`; from the start again when
    /// `looping`, else the last frame stays.
    Folder {
        path: PathBuf,
        interval: Duration,
        looping: bool,
    },
}

/// One camera source.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraSource {
    /// Lower-case letters, digits, `_` and `-` (it is a URL path segment).
    pub id: String,
    pub kind: SourceKind,
    /// Latest frames kept (1–64).
    pub keep: usize,
    /// A frame older than this is refused (`STALE_FRAME`) instead of answered; None: no limit.
    pub max_frame_age: Option<Duration>,
}

impl CameraSource {
    pub fn kind_name(&self) -> &'static str {
        match self.kind {
            SourceKind::Push => "push",
            SourceKind::Folder { .. } => "folder",
        }
    }
}

/// The validated `[[cameras]]` entries, in file order.
pub(super) fn camera_sources(
    raw: &[RawCameraSource],
    dir: &Path,
    at: &KeyErr,
) -> Result<Vec<CameraSource>, CellError> {
    let mut out: Vec<CameraSource> = Vec::new();
    for (i, c) in raw.iter().enumerate() {
        let key = |k: &str| format!("cameras[{i}].{k}");
        let id_ok = !c.id.is_empty()
            && c.id.len() <= 32
            && c.id
                .bytes()
                .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_' || b == b'-');
        if !id_ok {
            return Err(at.err(&key("id"), format!("`{}`: 1–32 of a–z, 0–9, `_`, `-`", c.id)));
        }
        if out.iter().any(|o| o.id == c.id) {
            return Err(at.err(&key("id"), format!("`{}` given twice", c.id)));
        }
        if !(1..=MAX_KEEP).contains(&c.keep) {
            return Err(at.err(&key("keep"), format!("must be 1–{MAX_KEEP}, got {}", c.keep)));
        }
        let max_frame_age = match c.max_frame_age_ms {
            0 => None,
            ms if ms <= 3_600_000 => Some(Duration::from_millis(ms)),
            ms => return Err(at.err(&key("max_frame_age_ms"), format!("at most one hour, got {ms}"))),
        };
        let kind = match (c.source.as_str(), &c.path) {
            ("push", None) => SourceKind::Push,
            ("push", Some(_)) => return Err(at.err(&key("path"), "a push camera has no path".into())),
            ("folder", Some(p)) => {
                // Not required to exist now: a folder that is missing (a share not mounted yet)
                // makes the camera down, retried, not the cell invalid. Checking a posted cell
                // never reads it.
                let path = dir.join(p);
                if !(1..=3_600_000).contains(&c.interval_ms) {
                    return Err(at.err(
                        &key("interval_ms"),
                        format!("must be 1 ms – 1 h, got {}", c.interval_ms),
                    ));
                }
                SourceKind::Folder {
                    path,
                    interval: Duration::from_millis(c.interval_ms),
                    looping: c.looping,
                }
            }
            ("folder", None) => return Err(at.err(&key("path"), "a folder camera needs `path`".into())),
            (other, _) => return Err(at.err(&key("source"), format!("`{other}`: one of push, folder"))),
        };
        out.push(CameraSource {
            id: c.id.clone(),
            kind,
            keep: c.keep,
            max_frame_age,
        });
    }
    Ok(out)
}
