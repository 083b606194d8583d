//! Camera sources at run time: one thread per `folder` camera reading its directory and per
//! `genicam` camera streaming from it (`genicam.rs`), a store of the
//! latest frames per camera (pushed frames land there too), and each camera's state for `/readyz`,
//! `/metrics` and `GET /v1/cameras`. A slow or dead camera never blocks a request: requests only
//! read the store, and a missing, stale or down camera is an error with its own code.
//!
//! Frames are kept encoded (as the camera or client sent them) and decoded by the request that uses
//! them, with the same checks as a posted image.

mod genicam;
#[cfg(feature = "testing")]
pub(crate) use genicam::{bayer_to_grey, pgm};

use crate::config::cameras::{CameraSource, SourceKind, Trigger};
use crate::error::ErrorCode;
use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant, SystemTime};

/// Bytes of frames one camera keeps at most (oldest dropped first; the latest frame always stays):
/// `keep` × the body limit could otherwise hold gigabytes.
pub const KEPT_BYTES: usize = 64 << 20;

/// One frame as it arrived.
#[derive(Debug, Clone)]
pub struct Frame {
    /// Per camera, from 1, in arrival order.
    pub seq: u64,
    pub received: Instant,
    /// Milliseconds since the Unix epoch when it arrived.
    pub received_unix_ms: u64,
    pub bytes: Arc<Vec<u8>>,
    /// The file it came from (folder cameras).
    pub name: Option<String>,
    pub width_px: u64,
    pub height_px: u64,
}

impl Frame {
    pub fn age(&self) -> Duration {
        self.received.elapsed()
    }
}

/// Why no frame can be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SourceError {
    #[error("no camera `{0}` in the cell")]
    Unknown(String),
    #[error("camera `{0}` has delivered no frame yet")]
    NoFrame(String),
    #[error("camera `{id}`: the latest frame is {age_ms} ms old, more than max_frame_age_ms {max_ms}")]
    Stale { id: String, age_ms: u64, max_ms: u64 },
    #[error("camera `{id}` is down: {reason}")]
    Down { id: String, reason: String },
    #[error("camera `{id}` delivered no new frame within {waited_ms} ms")]
    NoNewFrame { id: String, waited_ms: u64 },
    #[error("camera `{0}` is not a push camera; frames cannot be sent to it")]
    NotPush(String),
    #[error("frame refused: {0}")]
    BadFrame(String),
}

impl SourceError {
    pub fn code(&self) -> ErrorCode {
        match self {
            SourceError::Unknown(_) => ErrorCode::UnknownCamera,
            SourceError::NoFrame(_) | SourceError::NoNewFrame { .. } => ErrorCode::NoFrame,
            SourceError::Stale { .. } => ErrorCode::StaleFrame,
            SourceError::Down { .. } => ErrorCode::CameraDown,
            SourceError::NotPush(_) => ErrorCode::BadArgument,
            SourceError::BadFrame(_) => ErrorCode::BadArgument,
        }
    }
}

/// A camera's state, as `GET /v1/cameras` shows it.
#[derive(Debug, Clone, PartialEq)]
pub struct SourceStatus {
    pub id: String,
    pub source: &'static str,
    pub connected: bool,
    pub frames_total: u64,
    pub errors_total: u64,
    pub last_error: Option<String>,
    pub last_seq: Option<u64>,
    pub last_frame_age_ms: Option<f64>,
    pub keep: usize,
    pub max_frame_age_ms: Option<u64>,
    /// Frames and bytes held now.
    pub frames_kept: usize,
    pub bytes_kept: usize,
}

#[derive(Default)]
struct State {
    frames: VecDeque<Frame>,
    next_seq: u64,
    connected: bool,
    frames_total: u64,
    errors_total: u64,
    last_error: Option<String>,
}

/// One camera: its settings, its latest frames and its state.
pub struct Source {
    pub config: CameraSource,
    state: Mutex<State>,
    /// Set when the source is being shut down; the reader thread waits on `wake`.
    stop: AtomicBool,
    stop_lock: Mutex<()>,
    wake: Condvar,
    /// Notified (with `state`) whenever a frame is stored or the camera goes down.
    arrived: Condvar,
    /// A software trigger asked for and not yet sent (software-triggered genicam cameras).
    trigger: AtomicBool,
}

impl Source {
    fn new(config: CameraSource) -> Source {
        let connected = matches!(config.kind, SourceKind::Push);
        Source {
            config,
            state: Mutex::new(State {
                connected,
                ..State::default()
            }),
            stop: AtomicBool::new(false),
            stop_lock: Mutex::new(()),
            wake: Condvar::new(),
            arrived: Condvar::new(),
            trigger: AtomicBool::new(false),
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, State> {
        // A poisoned lock means a panic while updating counters: the state is still usable.
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Stores a frame after checking its header (format and size; the pixels are checked when used).
    fn store(&self, bytes: Vec<u8>, name: Option<String>) -> Result<Frame, SourceError> {
        let h = match crate::vision::image::read_header(&bytes) {
            Ok(h) if h.width > 0 && h.height > 0 => h,
            Ok(_) => return Err(self.failed("zero-sized image".into())),
            Err(e) => return Err(self.failed(format!("{}: {e}", e.code()))),
        };
        let mut s = self.lock();
        s.next_seq += 1;
        let frame = Frame {
            seq: s.next_seq,
            received: Instant::now(),
            received_unix_ms: SystemTime::now()
                .duration_since(SystemTime::UNIX_EPOCH)
                .map(|d| d.as_millis() as u64)
                .unwrap_or(0),
            bytes: Arc::new(bytes),
            name,
            width_px: h.width,
            height_px: h.height,
        };
        s.frames.push_back(frame.clone());
        // `keep` frames at most, and never more than KEPT_BYTES of them (the latest always stays).
        while s.frames.len() > self.config.keep
            || (s.frames.len() > 1 && s.frames.iter().map(|f| f.bytes.len()).sum::<usize>() > KEPT_BYTES)
        {
            s.frames.pop_front();
        }
        s.frames_total += 1;
        s.connected = true;
        drop(s);
        self.arrived.notify_all();
        Ok(frame)
    }

    fn failed(&self, reason: String) -> SourceError {
        let mut s = self.lock();
        s.errors_total += 1;
        s.last_error = Some(reason.clone());
        SourceError::BadFrame(reason)
    }

    fn down(&self, reason: String) {
        let mut s = self.lock();
        s.connected = false;
        s.errors_total += 1;
        s.last_error = Some(reason);
        drop(s);
        self.arrived.notify_all();
    }

    /// Connected (a camera that answers), before its first frame.
    fn set_connected(&self) {
        self.lock().connected = true;
    }

    fn stopping(&self) -> bool {
        self.stop.load(Ordering::Acquire)
    }

    /// Takes a pending software trigger request.
    fn take_trigger(&self) -> bool {
        self.trigger.swap(false, Ordering::AcqRel)
    }

    /// Whether frames come only when triggered by software (then a fresh-frame request triggers).
    pub fn software_triggered(&self) -> bool {
        matches!(&self.config.kind, SourceKind::Genicam(g) if g.trigger == Trigger::Software)
    }

    /// The sequence number of the latest frame (0 before the first).
    pub fn last_seq(&self) -> u64 {
        self.lock().frames.back().map(|f| f.seq).unwrap_or(0)
    }

    /// Triggered capture: waits (blocking, up to `timeout`) for a frame newer than `after` and
    /// returns it; `NO_FRAME` when none arrives in time, `CAMERA_DOWN` when the camera is down.
    /// Software-triggered sources are triggered first.
    pub fn wait_newer(&self, after: u64, timeout: Duration) -> Result<Frame, SourceError> {
        let id = self.config.id.clone();
        let deadline = Instant::now() + timeout;
        if self.software_triggered() {
            self.trigger.store(true, Ordering::Release);
        }
        let mut s = self.lock();
        loop {
            if let Some(f) = s.frames.back().filter(|f| f.seq > after) {
                return Ok(f.clone());
            }
            if !s.connected {
                let reason = s.last_error.clone().unwrap_or_else(|| "not connected".into());
                return Err(SourceError::Down { id, reason });
            }
            let now = Instant::now();
            if now >= deadline {
                return Err(SourceError::NoNewFrame {
                    id,
                    waited_ms: timeout.as_millis() as u64,
                });
            }
            s = match self.arrived.wait_timeout(s, deadline - now) {
                Ok((g, _)) => g,
                Err(p) => p.into_inner().0,
            };
        }
    }

    /// A frame sent to a push camera.
    pub fn push(&self, bytes: Vec<u8>) -> Result<Frame, SourceError> {
        if !matches!(self.config.kind, SourceKind::Push) {
            return Err(SourceError::NotPush(self.config.id.clone()));
        }
        self.store(bytes, None)
    }

    /// The latest frame, whatever its age.
    pub fn latest(&self) -> Option<Frame> {
        self.lock().frames.back().cloned()
    }

    /// The latest frame if it may be used now: the camera is up, has a frame, and the frame is not
    /// older than `max_frame_age_ms`.
    pub fn fresh(&self) -> Result<Frame, SourceError> {
        let s = self.lock();
        let id = self.config.id.clone();
        if !s.connected {
            let reason = s.last_error.clone().unwrap_or_else(|| "not connected".into());
            return Err(SourceError::Down { id, reason });
        }
        let f = s.frames.back().cloned().ok_or(SourceError::NoFrame(id.clone()))?;
        if let Some(max) = self.config.max_frame_age {
            let age = f.age();
            if age > max {
                return Err(SourceError::Stale {
                    id,
                    age_ms: age.as_millis() as u64,
                    max_ms: max.as_millis() as u64,
                });
            }
        }
        Ok(f)
    }

    pub fn status(&self) -> SourceStatus {
        let s = self.lock();
        SourceStatus {
            id: self.config.id.clone(),
            source: self.config.kind_name(),
            connected: s.connected,
            frames_total: s.frames_total,
            errors_total: s.errors_total,
            last_error: s.last_error.clone(),
            last_seq: s.frames.back().map(|f| f.seq),
            last_frame_age_ms: s.frames.back().map(|f| f.age().as_secs_f64() * 1e3),
            keep: self.config.keep,
            max_frame_age_ms: self.config.max_frame_age.map(|d| d.as_millis() as u64),
            frames_kept: s.frames.len(),
            bytes_kept: s.frames.iter().map(|f| f.bytes.len()).sum(),
        }
    }

    /// Sleeps up to `d`; true when the source is being stopped.
    fn sleep(&self, d: Duration) -> bool {
        let guard = self.stop_lock.lock().unwrap_or_else(|p| p.into_inner());
        if self.stop.load(Ordering::Acquire) {
            return true;
        }
        let _ = self.wake.wait_timeout(guard, d);
        self.stop.load(Ordering::Acquire)
    }

    fn shut(&self) {
        let _g = self.stop_lock.lock().unwrap_or_else(|p| p.into_inner());
        self.stop.store(true, Ordering::Release);
        self.wake.notify_all();
    }
}

/// The reader threads' retry delay: 0.1 s, doubling after each failure to 5 s, back to 0.1 s after a
/// success.
struct Backoff(Duration);

impl Backoff {
    const FIRST: Duration = Duration::from_millis(100);
    const MAX: Duration = Duration::from_secs(5);

    fn new() -> Backoff {
        Backoff(Backoff::FIRST)
    }

    fn reset(&mut self) {
        self.0 = Backoff::FIRST;
    }

    /// Marks `src` down for `reason`, waits the current delay and doubles it; true when the source is
    /// being stopped.
    fn fail(&mut self, src: &Source, reason: String) -> bool {
        src.down(reason);
        let stopped = src.sleep(self.0);
        self.0 = (self.0 * 2).min(Backoff::MAX);
        stopped
    }

    /// Waits the current delay (after a connection was lost); true when the source is being stopped.
    fn wait(&self, src: &Source) -> bool {
        src.sleep(self.0)
    }
}

/// The image files of a folder ([`crate::vision::image::IMAGE_EXTENSIONS`]), sorted by name.
fn folder_images(dir: &std::path::Path) -> std::io::Result<Vec<std::path::PathBuf>> {
    let mut v: Vec<_> = std::fs::read_dir(dir)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file() && crate::vision::image::is_image_path(p))
        .collect();
    v.sort();
    Ok(v)
}

/// A folder camera's thread: replays the images, re-reading the folder each pass; an empty or
/// unreadable folder is "down" and retried with back-off (0.1 s doubling to 5 s).
fn run_folder(src: Arc<Source>, dir: std::path::PathBuf, interval: Duration, looping: bool) {
    let mut backoff = Backoff::new();
    loop {
        let failure = match folder_images(&dir) {
            Ok(f) if !f.is_empty() => Ok(f),
            Ok(_) => Err("the folder holds no images".to_string()),
            Err(e) => Err(format!("the folder cannot be read: {e}")),
        };
        let files = match failure {
            Ok(f) => f,
            Err(reason) => {
                if backoff.fail(&src, reason) {
                    return;
                }
                continue;
            }
        };
        backoff.reset();
        for f in files {
            let name = f.file_name().map(|n| n.to_string_lossy().into_owned());
            // A regular file under the image cap only: a FIFO or a huge file swapped in after the
            // listing neither blocks nor exhausts this thread.
            match crate::config::file::read_config_file(&f, crate::config::file::MAX_IMAGE_BYTES) {
                Ok(bytes) => {
                    let _ = src.store(bytes, name);
                }
                Err(e) => {
                    let shown = name.unwrap_or_default();
                    let _ = src.failed(e.to_string().replace(&f.display().to_string(), &shown));
                }
            }
            if src.sleep(interval) {
                return;
            }
        }
        if !looping {
            // The last frame stays (and ages); the thread's work is done.
            return;
        }
    }
}

/// A video camera's thread: opens the input (retried with back-off, 0.1 s doubling to 5 s, while it
/// cannot be opened) and stores its frames as grey PGM. A file is replayed at its frame rate (or one
/// frame per `interval`), from the start again when `looping`, else its last frame stays; a device or
/// stream that stops delivering is down and reopened.
fn run_video(
    src: Arc<Source>,
    input: crate::config::cameras::VideoInput,
    interval: Option<Duration>,
    looping: bool,
) {
    use crate::config::cameras::VideoInput as In;
    use crate::vision::video::{VideoInput, VideoReader};
    let (open_as, is_file) = match &input {
        In::Device(i) => (VideoInput::Device(*i), false),
        In::File(p) => (VideoInput::Url(p.to_string_lossy().into_owned()), true),
        In::Stream(u) => (VideoInput::Url(u.clone()), false),
    };
    let mut backoff = Backoff::new();
    loop {
        let mut reader = match VideoReader::open(&open_as) {
            Ok(r) => r,
            Err(e) => {
                if backoff.fail(&src, format!("video: {e}")) {
                    return;
                }
                continue;
            }
        };
        backoff.reset();
        // Files are paced (their frames would otherwise come as fast as they decode).
        let pace = interval.or_else(|| {
            (is_file && reader.fps > 0.0).then(|| Duration::from_secs_f64(1.0 / reader.fps.min(1000.0)))
        });
        let (mut delivered, mut failures) = (0u64, 0u32);
        loop {
            match reader.read_grey() {
                Ok(Some(g)) => {
                    (delivered, failures) = (delivered + 1, 0);
                    let _ = src.store(genicam::pgm(&g.data, g.width, g.height), None);
                }
                Ok(None) if is_file && looping && delivered > 0 => {
                    if !reader.rewind() {
                        break; // reopened below
                    }
                    delivered = 0;
                    continue;
                }
                // The end of a file played once: its last frame stays.
                Ok(None) if is_file && !looping && delivered > 0 => return,
                Ok(None) => {
                    src.down("video: the source delivers no frames".into());
                    break;
                }
                Err(e) => {
                    let _ = src.failed(format!("video: {e}"));
                    failures += 1;
                    if failures >= 10 {
                        src.down(format!("video: 10 frames in a row refused ({e})"));
                        break;
                    }
                }
            }
            if let Some(p) = pace {
                if src.sleep(p) {
                    return;
                }
            } else if src.stopping() {
                return;
            }
        }
        if backoff.wait(&src) {
            return;
        }
    }
}

/// Every camera of a cell, started.
pub struct Sources {
    list: Vec<Arc<Source>>,
}

impl Sources {
    /// Starts a reader thread per folder camera; push cameras wait for frames.
    pub fn start(cameras: &[CameraSource]) -> Sources {
        let mut list = Vec::new();
        for c in cameras {
            let src = Arc::new(Source::new(c.clone()));
            let s = src.clone();
            let reader: Option<Box<dyn FnOnce() + Send>> = match &c.kind {
                SourceKind::Push => None,
                SourceKind::Folder {
                    path,
                    interval,
                    looping,
                } => {
                    let (p, i, l) = (path.clone(), *interval, *looping);
                    Some(Box::new(move || run_folder(s, p, i, l)))
                }
                SourceKind::Genicam(g) => {
                    let g = g.clone();
                    Some(Box::new(move || genicam::run(s, g)))
                }
                SourceKind::Video {
                    input,
                    interval,
                    looping,
                } => {
                    let (i, d, l) = (input.clone(), *interval, *looping);
                    Some(Box::new(move || run_video(s, i, d, l)))
                }
            };
            if let Some(reader) = reader {
                let spawned = std::thread::Builder::new()
                    .name(format!("workcell-camera-{}", c.id))
                    .spawn(reader);
                if let Err(e) = spawned {
                    src.down(format!("reader thread: {e}"));
                }
            }
            list.push(src);
        }
        Sources { list }
    }

    pub fn get(&self, id: &str) -> Result<&Arc<Source>, SourceError> {
        self.list
            .iter()
            .find(|s| s.config.id == id)
            .ok_or_else(|| SourceError::Unknown(id.to_string()))
    }

    /// Every camera's state, in the cell's order.
    pub fn statuses(&self) -> Vec<SourceStatus> {
        self.list.iter().map(|s| s.status()).collect()
    }

    pub fn configs(&self) -> Vec<CameraSource> {
        self.list.iter().map(|s| s.config.clone()).collect()
    }
}

impl Drop for Sources {
    /// Stops the reader threads (each wakes from its sleep at once).
    fn drop(&mut self) {
        for s in &self.list {
            s.shut();
        }
    }
}
