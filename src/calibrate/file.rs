//! Writing calibration files safely: atomically (temporary file + rename), never replacing a better
//! calibration unless forced, and keeping every replaced file as a version beside it,
//! `STEM.YYYYmmddTHHMMSS.EXT` (UTC, the moment it was replaced; `-1`, `-2`… when several are replaced
//! within one second), the newest [`KEEP_VERSIONS`] kept. [`versions`] lists them, [`restore`] puts
//! one back (the current file becoming a version in turn).
//!
//! Writes are serialised within the process ([`lock_writes`]: one lock for every calibration
//! write, held from the checks a write makes to its rename), each through a temporary file of its
//! own in the target's folder (`.NAME.PID.N.tmp`), written, fsync'd, renamed over the target, then
//! the folder fsync'd: a reader always sees a complete file, the old or the new, and a write that
//! answers success has put its own bytes in place. (Two concurrent restores once shared one
//! `NAME.tmp`: one truncated what the other had just renamed into place.) Writers in other
//! processes (the CLI beside the service) are not serialised, but their temporary files differ, so
//! the file is still never partial.

use crate::geometry::camera::CameraModel;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Mutex, MutexGuard, PoisonError};

/// Replaced versions kept per file; older ones are deleted when a new one is made.
pub const KEEP_VERSIONS: usize = 10;

/// Errors of writing a calibration.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WriteError {
    #[error("{file}: {reason}")]
    Io { file: String, reason: String },
    #[error("{file} has no version `{version}` (see the list of versions)")]
    NoSuchVersion { file: String, version: String },
    #[error("{file} holds a better calibration (RMS {existing_rms_px:.4} px ≤ new {new_rms_px:.4} px); use --force to replace it")]
    WouldReplaceBetter {
        file: String,
        existing_rms_px: f64,
        new_rms_px: f64,
    },
}

/// The one lock of calibration writes in this process (see the module).
static WRITES: Mutex<()> = Mutex::new(());

/// Proof that [`lock_writes`] is held: the `_held` functions take it, so a caller can make its own
/// checks and the write under one lock.
pub struct WriteLock {
    _guard: MutexGuard<'static, ()>,
}

/// Takes the calibration write lock (waiting for a write in progress). A writer that panicked left
/// no partial file (see the module), so a poisoned lock is taken as it is.
pub fn lock_writes() -> WriteLock {
    WriteLock {
        _guard: WRITES.lock().unwrap_or_else(PoisonError::into_inner),
    }
}

/// The most bytes of a calibration file read here (a camera YAML, a hand-eye answer, a background
/// PNG): 64 MiB, as `config::file::MAX_IMAGE_BYTES`.
pub const MAX_FILE_BYTES: u64 = 64 << 20;

/// The bytes of `path` if it is a regular file of at most [`MAX_FILE_BYTES`]: a FIFO or a device
/// named like a calibration file is refused, not read. (The cell's files go through
/// `config::file`, which also opens non-blocking; this floor lies below `config` and reads only
/// files in the camera's folder, which the service itself writes.)
fn read_regular(path: &Path) -> std::io::Result<Vec<u8>> {
    let what = |why: String| std::io::Error::other(format!("{}: {why}", path.display()));
    if !std::fs::metadata(path)?.is_file() {
        return Err(what("not a regular file".into()));
    }
    let mut bytes = Vec::new();
    std::fs::File::open(path)?
        .take(MAX_FILE_BYTES + 1)
        .read_to_end(&mut bytes)?;
    if bytes.len() as u64 > MAX_FILE_BYTES {
        return Err(what(format!("larger than {MAX_FILE_BYTES} bytes")));
    }
    Ok(bytes)
}

/// Reads the `avg_reprojection_error` of an existing OpenCV calibration file, if any.
pub fn existing_rms(path: &Path) -> Option<f64> {
    rms_of(std::str::from_utf8(&read_regular(path).ok()?).ok()?)
}

/// The `avg_reprojection_error` of a calibration file's text, if it states one.
pub fn rms_of(text: &str) -> Option<f64> {
    text.lines().find_map(|l| {
        l.trim()
            .strip_prefix("avg_reprojection_error:")
            .and_then(|v| v.trim().parse().ok())
    })
}

/// Writes `camera` (with its RMS) to `path`: refuses to replace a file with a lower RMS unless `force`;
/// the old file is kept as a version (see the module); the write goes to a temporary file first and
/// is renamed into place, so an interrupted write leaves the previous file intact.
pub fn write_camera(path: &Path, camera: &CameraModel, rms_px: f64, force: bool) -> Result<(), WriteError> {
    write_camera_with_sigma(path, camera, rms_px, &[], force)
}

/// As [`write_camera`], with the calibration's σ of fx, fy, cx, cy and the distortion coefficients
/// as `intrinsics_sigma` (a 1×N matrix OpenCV's readers ignore; see `config::uncertainty`); none
/// when `sigma` is empty or not finite.
pub fn write_camera_with_sigma(
    path: &Path,
    camera: &CameraModel,
    rms_px: f64,
    sigma: &[f64],
    force: bool,
) -> Result<(), WriteError> {
    let file = path.display().to_string();
    let io = |e: std::io::Error| WriteError::Io {
        file: file.clone(),
        reason: e.to_string(),
    };
    let lock = lock_writes();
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
    let mut text = format!("{}avg_reprojection_error: {rms_px:.17e}\n", camera.to_yaml());
    if (4..=18).contains(&sigma.len()) && sigma.iter().all(|v| v.is_finite() && *v >= 0.0) {
        let d: Vec<String> = sigma.iter().map(|v| format!("{v:.6e}")).collect();
        text.push_str(&format!(
            "intrinsics_sigma: !!opencv-matrix\n   rows: 1\n   cols: {}\n   dt: d\n   data: [ {} ]\n",
            sigma.len(),
            d.join(", ")
        ));
    }
    write_atomic_held(&lock, path, text.as_bytes()).map_err(io)
}

/// Atomic replace under the write lock; the previous content, if any, is kept as a version (see
/// the module).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    write_atomic_held(&lock_writes(), path, bytes)
}

/// [`write_atomic`] with the write lock already held.
pub fn write_atomic_held(_lock: &WriteLock, path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    if path.exists() {
        keep_version(path)?;
    }
    replace_with(path, bytes)
}

/// Temporary files made by this process so far (their names' `N`).
static TEMPS: AtomicU64 = AtomicU64::new(0);

/// The folder of `path` (`.` for a bare name).
fn folder(path: &Path) -> &Path {
    path.parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."))
}

/// Puts `bytes` at `path` atomically: a new temporary file of this write's own beside it (created
/// exclusively), written and fsync'd, renamed over `path`, then the folder fsync'd so the rename
/// survives a crash. The temporary file is removed when any step fails.
fn replace_with(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    use std::io::Write;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let n = TEMPS.fetch_add(1, Ordering::Relaxed);
    let tmp = folder(path).join(format!(".{name}.{}.{n}.tmp", std::process::id()));
    let written = (|| {
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if written.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    written?;
    std::fs::File::open(folder(path))?.sync_all()
}

/// One kept version of a file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Version {
    /// The file name (no directory): what [`restore`] takes.
    pub name: String,
    pub path: PathBuf,
    /// When it was replaced, `YYYY-mm-ddTHH:MM:SSZ`.
    pub replaced_utc: String,
}

fn stem_ext(path: &Path) -> (String, String) {
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let ext = path
        .extension()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    (stem, ext)
}

/// The `YYYYmmddTHHMMSS[-k]` part of a version name of `path`'s file, if `name` is one.
fn version_stamp<'a>(path: &Path, name: &'a str) -> Option<&'a str> {
    let (stem, ext) = stem_ext(path);
    let mid = name
        .strip_prefix(&format!("{stem}."))?
        .strip_suffix(&format!(".{ext}"))?;
    let (stamp, serial) = match mid.split_once('-') {
        Some((a, b)) => (a, Some(b)),
        None => (mid, None),
    };
    let b = stamp.as_bytes();
    let ok = b.len() == 15
        && b[8] == b'T'
        && b.iter().enumerate().all(|(i, c)| i == 8 || c.is_ascii_digit())
        && serial.is_none_or(|s| !s.is_empty() && s.bytes().all(|c| c.is_ascii_digit()));
    ok.then_some(mid)
}

/// The kept versions of `path`, newest first.
pub fn versions(path: &Path) -> std::io::Result<Vec<Version>> {
    let dir = folder(path);
    let mut out = Vec::new();
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(out),
        Err(e) => return Err(e),
    };
    for e in entries {
        let name = e?.file_name().to_string_lossy().into_owned();
        if let Some(mid) = version_stamp(path, &name) {
            let s = &mid[..15];
            let replaced_utc = format!(
                "{}-{}-{}T{}:{}:{}Z",
                &s[0..4],
                &s[4..6],
                &s[6..8],
                &s[9..11],
                &s[11..13],
                &s[13..15]
            );
            out.push(Version {
                path: dir.join(&name),
                name,
                replaced_utc,
            });
        }
    }
    // Newest first: by stamp, then by serial (`-10` after `-9`).
    let key = |v: &Version| {
        let mid = version_stamp(path, &v.name).unwrap_or_default();
        match mid.split_once('-') {
            Some((s, k)) => (s.to_string(), k.parse::<u64>().unwrap_or(0)),
            None => (mid.to_string(), 0),
        }
    };
    out.sort_by_key(|v| std::cmp::Reverse(key(v)));
    Ok(out)
}

/// `YYYYmmddTHHMMSS` of a Unix time, UTC (civil-from-days, H. Hinnant).
fn utc_stamp(unix_s: u64) -> String {
    let days = (unix_s / 86_400) as i64;
    let sod = unix_s % 86_400;
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}{m:02}{d:02}T{:02}{:02}{:02}",
        sod / 3600,
        sod / 60 % 60,
        sod % 60
    )
}

/// Copies the current `path` to a new version name and deletes versions beyond [`KEEP_VERSIONS`].
fn keep_version(path: &Path) -> std::io::Result<()> {
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let (stem, ext) = stem_ext(path);
    let stamp = utc_stamp(now);
    let dir = folder(path);
    // Within one second: one past the highest serial of that second (never a freed lower one, so
    // the names keep their order after pruning).
    let serials: Vec<u64> = versions(path)?
        .iter()
        .filter_map(|v| {
            let mid = version_stamp(path, &v.name)?;
            match mid.split_once('-') {
                Some((s, k)) if s == stamp => k.parse().ok(),
                None if mid == stamp => Some(0),
                _ => None,
            }
        })
        .collect();
    let target = match serials.iter().max() {
        None => dir.join(format!("{stem}.{stamp}.{ext}")),
        Some(k) => dir.join(format!("{stem}.{stamp}-{}.{ext}", k + 1)),
    };
    replace_with(&target, &read_regular(path)?)?;
    for old in versions(path)?.into_iter().skip(KEEP_VERSIONS) {
        std::fs::remove_file(old.path)?;
    }
    Ok(())
}

/// Puts version `name` (one [`versions`] lists) back in place of `path`, atomically; the current file
/// becomes a version in turn.
pub fn restore(path: &Path, name: &str) -> Result<(), WriteError> {
    restore_held(&lock_writes(), path, name)
}

/// [`restore`] with the write lock already held (so the caller's checks of the version and the
/// restore are one step to other writers).
pub fn restore_held(lock: &WriteLock, path: &Path, name: &str) -> Result<(), WriteError> {
    let file = path.display().to_string();
    let io = |e: std::io::Error| WriteError::Io {
        file: file.clone(),
        reason: e.to_string(),
    };
    let v = versions(path)
        .map_err(io)?
        .into_iter()
        .find(|v| v.name == name)
        .ok_or_else(|| WriteError::NoSuchVersion {
            file: file.clone(),
            version: name.to_string(),
        })?;
    let bytes = read_regular(&v.path).map_err(io)?;
    write_atomic_held(lock, path, &bytes).map_err(io)
}
