//! Video input through OpenCV's `VideoCapture` (Debian's OpenCV 4.6 backends: V4L2 devices, FFmpeg and
//! GStreamer files and streams, its own MJPEG reader), and a writer for tests and recordings.
//! Frames come out as 8-bit grey.

use super::{backend, GreyImage, VisionError};
use opencv::core::{Mat, MatTraitConst, MatTraitConstManual, Size};
use opencv::prelude::{VideoCaptureTrait, VideoCaptureTraitConst, VideoWriterTrait, VideoWriterTraitConst};
use opencv::{imgproc, videoio};

/// Where a video source reads from.
#[derive(Debug, Clone, PartialEq)]
pub enum VideoInput {
    /// A camera device index (`/dev/videoN` on Linux).
    Device(u32),
    /// A file path, an RTSP/HTTP URL, or a GStreamer pipeline (ending in `appsink`).
    Url(String),
}

/// An open video source.
pub struct VideoReader {
    cap: videoio::VideoCapture,
    /// Frames per second the source declares (0 when unknown).
    pub fps: f64,
}

/// Largest frame accepted (pixels).
const MAX_PIXELS: i64 = 64 << 20;

impl VideoReader {
    pub fn open(input: &VideoInput) -> Result<VideoReader, VisionError> {
        let open = |api: i32| -> Result<Option<videoio::VideoCapture>, VisionError> {
            let cap = match input {
                VideoInput::Device(i) => videoio::VideoCapture::new(*i as i32, api),
                VideoInput::Url(u) => videoio::VideoCapture::from_file(u, api),
            }
            .map_err(backend)?;
            Ok(cap.is_opened().map_err(backend)?.then_some(cap))
        };
        // Any backend first; then OpenCV's own MJPEG reader, which Debian's build does not try by
        // itself for files its FFmpeg/GStreamer plugins refuse.
        let cap = match open(videoio::CAP_ANY)? {
            Some(c) => c,
            None => match input {
                VideoInput::Url(_) => open(videoio::CAP_OPENCV_MJPEG)?,
                VideoInput::Device(_) => None,
            }
            .ok_or_else(|| VisionError::Backend(format!("cannot open video source {input:?}")))?,
        };
        let fps = cap.get(videoio::CAP_PROP_FPS).unwrap_or(0.0);
        Ok(VideoReader {
            cap,
            fps: if fps.is_finite() && fps > 0.0 { fps } else { 0.0 },
        })
    }

    /// The next frame as grey; None at the end of a file (or when a stream stops delivering).
    pub fn read_grey(&mut self) -> Result<Option<GreyImage>, VisionError> {
        let mut frame = Mat::default();
        if !self.cap.read(&mut frame).map_err(backend)? || frame.empty() {
            return Ok(None);
        }
        let (w, h) = (frame.cols(), frame.rows());
        if w <= 0 || h <= 0 || (w as i64) * (h as i64) > MAX_PIXELS {
            return Err(VisionError::TooLarge {
                width: w.max(0) as u64,
                height: h.max(0) as u64,
                max_pixels: MAX_PIXELS as u64,
            });
        }
        let grey = match frame.channels() {
            1 => frame,
            3 => {
                let mut g = Mat::default();
                imgproc::cvt_color_def(&frame, &mut g, imgproc::COLOR_BGR2GRAY).map_err(backend)?;
                g
            }
            4 => {
                let mut g = Mat::default();
                imgproc::cvt_color_def(&frame, &mut g, imgproc::COLOR_BGRA2GRAY).map_err(backend)?;
                g
            }
            n => return Err(VisionError::Backend(format!("video frame with {n} channels"))),
        };
        let grey = if grey.is_continuous() {
            grey
        } else {
            grey.try_clone().map_err(backend)?
        };
        let data = grey.data_bytes().map_err(backend)?.to_vec();
        Ok(Some(GreyImage {
            width: w as usize,
            height: h as usize,
            data,
        }))
    }

    /// Back to the first frame of a file; false when the source cannot seek.
    pub fn rewind(&mut self) -> bool {
        self.cap.set(videoio::CAP_PROP_POS_FRAMES, 0.0).unwrap_or(false)
    }
}

/// Writes grey frames to an MJPEG AVI (OpenCV's own encoder: no codec library needed).
pub fn write_mjpeg_avi(path: &std::path::Path, frames: &[GreyImage], fps: f64) -> Result<(), VisionError> {
    let Some(first) = frames.first() else {
        return Err(VisionError::BadArgument("no frames".into()));
    };
    let fourcc = videoio::VideoWriter::fourcc('M', 'J', 'P', 'G').map_err(backend)?;
    let size = Size::new(first.width as i32, first.height as i32);
    let path = path
        .to_str()
        .ok_or_else(|| VisionError::BadArgument("path is not UTF-8".into()))?;
    let mut w =
        videoio::VideoWriter::new_with_backend(path, videoio::CAP_OPENCV_MJPEG, fourcc, fps, size, true)
            .map_err(backend)?;
    if !w.is_opened().map_err(backend)? {
        return Err(VisionError::Backend(format!("cannot write {path}")));
    }
    for f in frames {
        if (f.width, f.height) != (first.width, first.height) {
            return Err(VisionError::BadArgument("frames differ in size".into()));
        }
        // Colour frames: the reader side of every backend takes those.
        let mut bgr = Mat::default();
        imgproc::cvt_color_def(&f.as_mat()?, &mut bgr, imgproc::COLOR_GRAY2BGR).map_err(backend)?;
        w.write(&bgr).map_err(backend)?;
    }
    w.release().map_err(backend)?;
    Ok(())
}
