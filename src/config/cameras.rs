//! `[[cameras]]`: the cell's camera sources — where frames come from when a request does not post
//! an image. `push`: frames are `PUT` to the service; `folder`: a directory of images replayed in
//! name order (demos, dry runs, tests); `genicam`: a GigE Vision / USB3 Vision camera through Aravis.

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
    /// A GigE Vision / USB3 Vision camera through Aravis.
    Genicam(Genicam),
    /// OpenCV `VideoCapture`: a device index, a video file (replayed at its frame rate or one frame
    /// per `interval`, from the start again when `looping`), an RTSP/HTTP URL or a GStreamer pipeline.
    Video {
        input: VideoInput,
        interval: Option<Duration>,
        looping: bool,
    },
}

/// What a video camera opens.
#[derive(Debug, Clone, PartialEq)]
pub enum VideoInput {
    Device(u32),
    /// A video file (resolved against the cell file's folder).
    File(PathBuf),
    /// A URL (`rtsp://…`, `http://…`) or a GStreamer pipeline.
    Stream(String),
}

/// How a genicam camera's frames are triggered.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Trigger {
    /// Free-running at `frame_rate_hz` (or the camera's rate).
    Free,
    /// One frame per software trigger: a request that asks for a fresh frame triggers it.
    Software,
    /// One frame per pulse on the camera's `Line0`.
    Hardware,
}

/// The sensor's pixel format: 8-bit mono, or an 8-bit Bayer mosaic turned grey.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PixelFormat {
    Mono8,
    BayerRg8,
    BayerGr8,
    BayerGb8,
    BayerBg8,
}

impl PixelFormat {
    pub fn parse(s: &str) -> Option<PixelFormat> {
        Some(match s.to_ascii_lowercase().as_str() {
            "mono8" => PixelFormat::Mono8,
            "bayer_rg8" | "bayerrg8" => PixelFormat::BayerRg8,
            "bayer_gr8" | "bayergr8" => PixelFormat::BayerGr8,
            "bayer_gb8" | "bayergb8" => PixelFormat::BayerGb8,
            "bayer_bg8" | "bayerbg8" => PixelFormat::BayerBg8,
            _ => return None,
        })
    }
}

/// A genicam camera's settings.
#[derive(Debug, Clone, PartialEq)]
pub struct Genicam {
    /// Aravis device id (`Vendor-Serial`) or IP address; None: the first camera found.
    pub device: Option<String>,
    pub pixel_format: PixelFormat,
    pub exposure_us: Option<f64>,
    pub gain_db: Option<f64>,
    pub trigger: Trigger,
    pub frame_rate_hz: Option<f64>,
    /// Sensor region [x, y, width, height] in pixels (None: the camera's); it must match the
    /// calibrated camera.
    pub region_px: Option<[u32; 4]>,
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
            SourceKind::Genicam(_) => "genicam",
            SourceKind::Video { .. } => "video",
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
        let source = camera_source(c, &out, dir, &key, at)?;
        out.push(source);
    }
    Ok(out)
}

/// One `[[cameras]]` entry, checked (its id not among the `earlier` entries'); `key` names its keys.
fn camera_source(
    c: &RawCameraSource,
    earlier: &[CameraSource],
    dir: &Path,
    key: &dyn Fn(&str) -> String,
    at: &KeyErr,
) -> Result<CameraSource, CellError> {
    let id_ok = !c.id.is_empty()
        && c.id.len() <= 32
        && c.id
            .bytes()
            .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_' || b == b'-');
    if !id_ok {
        return Err(at.err(&key("id"), format!("`{}`: 1–32 of a–z, 0–9, `_`, `-`", c.id)));
    }
    if earlier.iter().any(|o| o.id == c.id) {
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
    let kind = source_kind(c, dir, key, at)?;
    check_kind_keys(c, &kind, key, at)?;
    Ok(CameraSource {
        id: c.id.clone(),
        kind,
        keep: c.keep,
        max_frame_age,
    })
}

/// Where an entry's frames come from (`source`, with its `path` when a folder camera).
fn source_kind(
    c: &RawCameraSource,
    dir: &Path,
    key: &dyn Fn(&str) -> String,
    at: &KeyErr,
) -> Result<SourceKind, CellError> {
    Ok(match (c.source.as_str(), &c.path) {
        ("push", None) => SourceKind::Push,
        ("push", Some(_)) => return Err(at.err(&key("path"), "a push camera has no path".into())),
        ("folder", Some(p)) => {
            // Not required to exist now: a folder that is missing (a share not mounted yet)
            // makes the camera down, retried, not the cell invalid. Checking a posted cell
            // never reads it. What exists must be a directory.
            let path = dir.join(p);
            existing_is(&path, true).map_err(|why| at.err(&key("path"), why))?;
            SourceKind::Folder {
                path,
                interval: interval(c, key, at)?.unwrap_or(Duration::from_millis(100)),
                looping: c.looping,
            }
        }
        ("folder", None) => return Err(at.err(&key("path"), "a folder camera needs `path`".into())),
        ("genicam", None) => SourceKind::Genicam(genicam(c, key, at)?),
        ("video", None) => SourceKind::Video {
            input: video_input(c, dir, key, at)?,
            interval: interval(c, key, at)?,
            looping: c.looping,
        },
        ("video", Some(_)) => return Err(at.err(&key("path"), "a video camera has `url`, not `path`".into())),
        ("genicam", Some(_)) => {
            return Err(at.err(&key("path"), "a genicam camera has `device`, not `path`".into()))
        }
        (other, _) => {
            return Err(at.err(
                &key("source"),
                format!("`{other}`: one of push, folder, video, genicam"),
            ))
        }
    })
}

/// What a video camera opens: its `url` (a stream, or a file relative to `dir`) or `device_index`.
fn video_input(
    c: &RawCameraSource,
    dir: &Path,
    key: &dyn Fn(&str) -> String,
    at: &KeyErr,
) -> Result<VideoInput, CellError> {
    Ok(match (&c.url, c.device_index) {
        (Some(u), None) if is_stream(u) => VideoInput::Stream(u.clone()),
        (Some(u), None) if !u.trim().is_empty() => {
            let path = dir.join(u);
            existing_is(&path, false).map_err(|why| at.err(&key("url"), why))?;
            VideoInput::File(path)
        }
        (None, Some(i)) if i < 1024 => VideoInput::Device(i),
        (None, Some(i)) => return Err(at.err(&key("device_index"), format!("must be 0–1023, got {i}"))),
        _ => {
            return Err(at.err(
                &key("url"),
                "a video camera needs one of `url` (file, URL or GStreamer pipeline) and `device_index`"
                    .into(),
            ))
        }
    })
}

/// The keys of one kind of camera are refused on the others.
fn check_kind_keys(
    c: &RawCameraSource,
    kind: &SourceKind,
    key: &dyn Fn(&str) -> String,
    at: &KeyErr,
) -> Result<(), CellError> {
    let genicam_keys = [
        ("device", c.device.is_some()),
        ("pixel_format", c.pixel_format.is_some()),
        ("exposure_us", c.exposure_us.is_some()),
        ("gain_db", c.gain_db.is_some()),
        ("trigger", c.trigger.is_some()),
        ("frame_rate_hz", c.frame_rate_hz.is_some()),
        ("region_px", c.region_px.is_some()),
    ];
    let video_keys = [
        ("url", c.url.is_some()),
        ("device_index", c.device_index.is_some()),
    ];
    if !matches!(kind, SourceKind::Video { .. }) {
        if let Some((k, _)) = video_keys.iter().find(|(_, set)| *set) {
            return Err(at.err(&key(k), format!("only a video camera has `{k}`")));
        }
    }
    if c.interval_ms.is_some() && !matches!(kind, SourceKind::Folder { .. } | SourceKind::Video { .. }) {
        return Err(at.err(
            &key("interval_ms"),
            "only folder and video cameras have `interval_ms`".into(),
        ));
    }
    if !matches!(kind, SourceKind::Genicam(_)) {
        if let Some((k, _)) = genicam_keys.iter().find(|(_, set)| *set) {
            return Err(at.err(&key(k), format!("only a genicam camera has `{k}`")));
        }
    }
    Ok(())
}

/// A genicam entry's settings, checked.
fn genicam(c: &RawCameraSource, key: &dyn Fn(&str) -> String, at: &KeyErr) -> Result<Genicam, CellError> {
    let pixel_format = match c.pixel_format.as_deref() {
        None => PixelFormat::Mono8,
        Some(p) => PixelFormat::parse(p).ok_or_else(|| {
            at.err(
                &key("pixel_format"),
                format!("`{p}`: one of mono8, bayer_rg8, bayer_gr8, bayer_gb8, bayer_bg8"),
            )
        })?,
    };
    let trigger = match c.trigger.as_deref() {
        None | Some("free") => Trigger::Free,
        Some("software") => Trigger::Software,
        Some("hardware") => Trigger::Hardware,
        Some(t) => return Err(at.err(&key("trigger"), format!("`{t}`: one of free, software, hardware"))),
    };
    let positive = |k: &str, v: Option<f64>, max: f64| match v {
        Some(x) if !(x.is_finite() && x > 0.0 && x <= max) => {
            Err(at.err(&key(k), format!("must be in (0, {max}], got {x}")))
        }
        _ => Ok(v),
    };
    let gain_db = match c.gain_db {
        Some(g) if !(g.is_finite() && (0.0..=48.0).contains(&g)) => {
            return Err(at.err(&key("gain_db"), format!("must be 0–48 dB, got {g}")))
        }
        g => g,
    };
    let device = match c.device.as_deref().map(str::trim) {
        None | Some("") => None,
        Some(d) if d.len() > 128 || d.chars().any(|ch| ch.is_control()) => {
            return Err(at.err(&key("device"), "at most 128 printable characters".into()))
        }
        Some(d) => Some(d.to_string()),
    };
    Ok(Genicam {
        device,
        pixel_format,
        exposure_us: positive("exposure_us", c.exposure_us, 10_000_000.0)?,
        gain_db,
        trigger,
        frame_rate_hz: positive("frame_rate_hz", c.frame_rate_hz, 1000.0)?,
        region_px: match c.region_px {
            Some([x, y, w, h]) if w == 0 || h == 0 || x.max(y).max(w).max(h) > 65_535 => {
                return Err(at.err(
                    &key("region_px"),
                    "[x, y, width, height]: width and height > 0, all ≤ 65535".into(),
                ))
            }
            r => r,
        },
    })
}

/// `interval_ms`, checked (1 ms – 1 h).
fn interval(
    c: &RawCameraSource,
    key: &dyn Fn(&str) -> String,
    at: &KeyErr,
) -> Result<Option<Duration>, CellError> {
    match c.interval_ms {
        None => Ok(None),
        Some(ms) if (1..=3_600_000).contains(&ms) => Ok(Some(Duration::from_millis(ms))),
        Some(ms) => Err(at.err(&key("interval_ms"), format!("must be 1 ms – 1 h, got {ms}"))),
    }
}

/// A source path that exists must be a directory (`dir`: a folder camera) or a regular file (a video
/// file: `/dev/zero` or a FIFO is refused); a missing one is left to the source, which is down and
/// retried until it appears. Only the path's metadata is read (following links), never its content.
fn existing_is(path: &Path, dir: bool) -> Result<(), String> {
    let Ok(meta) = std::fs::metadata(path) else {
        return Ok(());
    };
    let t = meta.file_type();
    match (dir, t.is_dir(), t.is_file()) {
        (true, true, _) | (false, _, true) => Ok(()),
        (true, ..) => Err(format!(
            "{}: not a directory (a {})",
            path.display(),
            super::file::kind_name(t)
        )),
        (false, ..) => Err(format!(
            "{}: not a regular file (a {})",
            path.display(),
            super::file::kind_name(t)
        )),
    }
}

/// A URL or a GStreamer pipeline rather than a file path.
fn is_stream(u: &str) -> bool {
    u.contains("://") || u.contains('!')
}
