//! The `genicam` source: a GigE Vision / USB3 Vision camera through Aravis (Debian's libaravis-0.8).
//!
//! One thread per camera owns the Aravis objects (they are not shared): it connects (device id, IP
//! address, or the first camera found), sets the region, pixel format, exposure, gain, frame rate and
//! trigger, streams, and stores each complete frame as PGM (8-bit grey; a Bayer mosaic is turned grey
//! with the [1 2 1]ᵀ[1 2 1]/16 kernel, which gives (R + 2G + B)/4 at every site of any Bayer phase
//! without shifting the image). A camera that stops delivering (no buffer for `LOST_AFTER`, or in
//! triggered mode a failed liveness read) is *down*: its objects are dropped and the thread reconnects
//! with back-off (0.1 s doubling to 5 s). GigE streams are received on a plain UDP socket (not the
//! packet socket, which misses loopback and virtual interfaces) with a socket buffer sized to the
//! frame.

use super::Source;
use crate::config::cameras::{Genicam, PixelFormat, Trigger};
use aravis::glib::prelude::ObjectExt;
use aravis::prelude::*;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// A free-running camera that delivers no complete frame for this long is down.
const LOST_AFTER: Duration = Duration::from_secs(3);
/// Buffers queued for the stream.
const BUFFERS: usize = 4;
/// Largest frame accepted (pixels), as for images posted to the service.
const MAX_PIXELS: u64 = 64 << 20;

/// The grey image of an 8-bit Bayer mosaic: (R + 2G + B)/4 at every pixel, from the 3×3 binomial
/// kernel over the raw values (edges replicated).
pub fn bayer_to_grey(raw: &[u8], w: usize, h: usize) -> Vec<u8> {
    let mut out = vec![0u8; w * h];
    if w == 0 || h == 0 || raw.len() < w * h {
        return out;
    }
    let at = |x: isize, y: isize| -> u32 {
        let x = x.clamp(0, w as isize - 1) as usize;
        let y = y.clamp(0, h as isize - 1) as usize;
        raw[y * w + x] as u32
    };
    for y in 0..h as isize {
        for x in 0..w as isize {
            let s = 4 * at(x, y)
                + 2 * (at(x - 1, y) + at(x + 1, y) + at(x, y - 1) + at(x, y + 1))
                + at(x - 1, y - 1)
                + at(x + 1, y - 1)
                + at(x - 1, y + 1)
                + at(x + 1, y + 1);
            out[y as usize * w + x as usize] = ((s + 8) / 16) as u8;
        }
    }
    out
}

/// Grey pixels as a binary PGM.
pub fn pgm(grey: &[u8], w: usize, h: usize) -> Vec<u8> {
    let mut b = format!("P5\n{w} {h}\n255\n").into_bytes();
    b.extend_from_slice(grey);
    b
}

fn aravis_format(p: PixelFormat) -> aravis::PixelFormat {
    match p {
        PixelFormat::Mono8 => aravis::PixelFormat::MONO_8,
        PixelFormat::BayerRg8 => aravis::PixelFormat::BAYER_RG_8,
        PixelFormat::BayerGr8 => aravis::PixelFormat::BAYER_GR_8,
        PixelFormat::BayerGb8 => aravis::PixelFormat::BAYER_GB_8,
        PixelFormat::BayerBg8 => aravis::PixelFormat::BAYER_BG_8,
    }
}

/// A connected, streaming camera.
struct Open {
    camera: aravis::Camera,
    stream: aravis::Stream,
}

fn err(what: &str, e: aravis::glib::Error) -> String {
    format!("{what}: {e}")
}

/// Connects and configures the camera, and starts acquisition.
fn open(cfg: &Genicam) -> Result<Open, String> {
    let camera = aravis::Camera::new(cfg.device.as_deref()).map_err(|e| err("connect", e))?;
    if camera.is_gv_device() {
        camera.gv_set_stream_options(aravis::GvStreamOption::PACKET_SOCKET_DISABLED);
    }
    if let Some([x, y, w, h]) = cfg.region_px {
        camera
            .set_region(x as i32, y as i32, w as i32, h as i32)
            .map_err(|e| err("region", e))?;
    }
    camera
        .set_pixel_format(aravis_format(cfg.pixel_format))
        .map_err(|e| err("pixel format", e))?;
    if let Some(us) = cfg.exposure_us {
        camera.set_exposure_time(us).map_err(|e| err("exposure", e))?;
    }
    if let Some(db) = cfg.gain_db {
        camera.set_gain(db).map_err(|e| err("gain", e))?;
    }
    match cfg.trigger {
        Trigger::Free => {
            // Free-running: no trigger source (some cameras keep one from a previous user).
            let _ = camera.clear_triggers();
            if let Some(hz) = cfg.frame_rate_hz {
                camera.set_frame_rate(hz).map_err(|e| err("frame rate", e))?;
            }
        }
        Trigger::Software => camera.set_trigger("Software").map_err(|e| err("trigger", e))?,
        Trigger::Hardware => camera.set_trigger("Line0").map_err(|e| err("trigger", e))?,
    }
    let payload = camera.payload().map_err(|e| err("payload", e))? as usize;
    let stream = camera.create_stream().map_err(|e| err("stream", e))?;
    if camera.is_gv_device() {
        stream.set_property("socket-buffer", aravis::GvStreamSocketBuffer::Auto);
    }
    for _ in 0..BUFFERS {
        stream.push_buffer(aravis::Buffer::new_allocate(payload));
    }
    camera.start_acquisition().map_err(|e| err("start", e))?;
    Ok(Open { camera, stream })
}

impl Drop for Open {
    fn drop(&mut self) {
        let _ = self.camera.stop_acquisition();
    }
}

/// A complete buffer as the PGM bytes of a grey frame.
fn frame_bytes(b: &aravis::Buffer, format: PixelFormat) -> Result<Vec<u8>, String> {
    let (w, h) = (b.image_width().max(0) as usize, b.image_height().max(0) as usize);
    if w == 0 || h == 0 || (w as u64) * (h as u64) > MAX_PIXELS {
        return Err(format!("frame of {w}×{h} pixels"));
    }
    let data = b.image_data();
    if data.len() < w * h {
        return Err(format!("frame of {} bytes for {w}×{h} pixels", data.len()));
    }
    let grey = match format {
        PixelFormat::Mono8 => data[..w * h].to_vec(),
        _ => bayer_to_grey(&data, w, h),
    };
    Ok(pgm(&grey, w, h))
}

/// The camera thread: connect, stream, store; down and reconnect on loss; stops with the source.
pub(super) fn run(src: Arc<Source>, cfg: Genicam) {
    let mut backoff = super::Backoff::new();
    loop {
        let open = match open(&cfg) {
            Ok(o) => o,
            Err(e) => {
                if backoff.fail(&src, format!("genicam: {e}")) {
                    return;
                }
                continue;
            }
        };
        backoff.reset();
        src.set_connected();
        let reason = stream_frames(&src, &open, &cfg);
        // Down first: closing a camera that went away waits for its control timeouts.
        if let Some(r) = &reason {
            src.down(format!("genicam: {r}"));
        }
        drop(open);
        if reason.is_none() || backoff.wait(&src) {
            return;
        }
    }
}

/// Incomplete software-triggered frames triggered again per request.
const RETRIGGERS: u32 = 3;

/// Stores frames until the source stops (None) or the camera is lost (Some(reason)).
fn stream_frames(src: &Source, o: &Open, cfg: &Genicam) -> Option<String> {
    let mut last_ok = Instant::now();
    let mut last_probe = Instant::now();
    // Software trigger: an incomplete frame (packets lost, e.g. a receive buffer smaller than a
    // frame) is triggered again, up to `RETRIGGERS` times per request, so the waiting pick gets a
    // whole frame instead of NO_FRAME.
    let mut retriggers_left = 0;
    loop {
        if src.stopping() {
            return None;
        }
        if cfg.trigger == Trigger::Software && src.take_trigger() {
            retriggers_left = RETRIGGERS;
            if let Err(e) = o.camera.software_trigger() {
                return Some(err("software trigger", e));
            }
        }
        // Free-running: frames (complete ones) must keep coming; a stream that returns only
        // failed buffers is as lost as one that returns none.
        if cfg.trigger == Trigger::Free && last_ok.elapsed() > LOST_AFTER {
            return Some(format!("no complete frame for {} s", LOST_AFTER.as_secs()));
        }
        // Short waits, so a trigger request or a stop is seen within 50 ms.
        match o.stream.timeout_pop_buffer(50_000) {
            Some(b) => {
                let ok = b.status() == aravis::BufferStatus::Success;
                let stored = if ok {
                    Some(frame_bytes(&b, cfg.pixel_format))
                } else {
                    None
                };
                o.stream.push_buffer(b);
                match stored {
                    Some(Ok(bytes)) => {
                        last_ok = Instant::now();
                        retriggers_left = 0;
                        let _ = src.store(bytes, None);
                    }
                    Some(Err(e)) => {
                        let _ = src.failed(e);
                    }
                    None => {
                        let _ = src.failed("incomplete frame (missing packets)".into());
                        if cfg.trigger == Trigger::Software && retriggers_left > 0 {
                            retriggers_left -= 1;
                            if let Err(e) = o.camera.software_trigger() {
                                return Some(err("software trigger", e));
                            }
                        }
                    }
                }
            }
            None if cfg.trigger == Trigger::Free => {}
            None => {
                // Triggered: no frames are expected between triggers; read a register once a
                // second to notice a camera that went away.
                if last_probe.elapsed() > Duration::from_secs(1) {
                    last_probe = Instant::now();
                    if let Err(e) = o.camera.payload() {
                        return Some(err("camera lost", e));
                    }
                }
            }
        }
    }
}
