//! The only module that names `opencv::` or `apriltag::` types.
//!
//! Image decoding goes through OpenCV (`imdecode`); tag detection through the AprilTag C library
//! (bundled, statically linked). Pixel convention of everything returned here: OpenCV's, the centre
//! of pixel (col, row) at (col, row). The AprilTag library reports centres at k + 0.5; detections are
//! shifted by −0.5 px on the way out (see [`APRILTAG_TO_OPENCV_PX`]).

use opencv::core::{Mat, MatTraitConst, MatTraitConstManual, Vector};
use opencv::imgcodecs;

pub use family::TagFamily;

pub mod blobs;
pub mod family;
pub mod image;
pub mod integrity;
pub mod overlay;
pub mod tags;
pub mod threshold;
pub mod video;

/// Added to AprilTag library coordinates to get OpenCV pixel coordinates.
pub const APRILTAG_TO_OPENCV_PX: f64 = -0.5;

/// Errors of image input and detection.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum VisionError {
    #[error("image data is empty")]
    EmptyImage,
    #[error("image could not be decoded (corrupt data)")]
    Undecodable,
    #[error("image data ends early (truncated file)")]
    Truncated,
    #[error("image data ends early: {0}")]
    TruncatedAt(String),
    #[error("image data is damaged: {0}")]
    Damaged(String),
    #[error("not a supported image format (PNG, JPEG, BMP, PGM/PPM, TIFF)")]
    Unsupported,
    #[error("image header says {width}×{height}: zero-sized")]
    ZeroSize { width: u64, height: u64 },
    #[error("image is {width}×{height} = {} pixels, more than the limit of {max_pixels}", width.saturating_mul(*height))]
    TooLarge {
        width: u64,
        height: u64,
        max_pixels: u64,
    },
    #[error("invalid image operation: {0}")]
    BadArgument(String),
    #[error("image backend error: {0}")]
    Backend(String),
    #[error("detector could not be built: {0}")]
    Detector(String),
    #[error("unknown tag family `{0}` (known: {known})", known = TagFamily::names().join(", "))]
    UnknownFamily(String),
    #[error("frame not analysable: {0}")]
    Unanalysable(String),
}

impl VisionError {
    pub fn code(&self) -> crate::error::ErrorCode {
        match self {
            VisionError::EmptyImage => crate::error::ErrorCode::EmptyImage,
            VisionError::Undecodable => crate::error::ErrorCode::CorruptImage,
            VisionError::Truncated | VisionError::TruncatedAt(_) => crate::error::ErrorCode::TruncatedImage,
            VisionError::Damaged(_) => crate::error::ErrorCode::CorruptImage,
            VisionError::Unsupported => crate::error::ErrorCode::UnsupportedImage,
            VisionError::ZeroSize { .. } => crate::error::ErrorCode::ZeroSizeImage,
            VisionError::TooLarge { .. } => crate::error::ErrorCode::ImageTooLarge,
            VisionError::BadArgument(_) => crate::error::ErrorCode::BadInput,
            VisionError::Backend(_) => crate::error::ErrorCode::Internal,
            VisionError::Detector(_) => crate::error::ErrorCode::BadConfig,
            VisionError::UnknownFamily(_) => crate::error::ErrorCode::UnknownTagFamily,
            VisionError::Unanalysable(_) => crate::error::ErrorCode::UnanalysableImage,
        }
    }
}

pub(crate) fn backend(e: opencv::Error) -> VisionError {
    VisionError::Backend(e.message)
}

/// An 8-bit single-channel image, row-major, tightly packed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct GreyImage {
    pub width: usize,
    pub height: usize,
    pub data: Vec<u8>,
}

impl GreyImage {
    pub fn new(width: usize, height: usize, fill: u8) -> Self {
        GreyImage {
            width,
            height,
            data: vec![fill; width * height],
        }
    }
    pub fn get(&self, col: usize, row: usize) -> u8 {
        self.data[row * self.width + col]
    }
    pub fn set(&mut self, col: usize, row: usize, v: u8) {
        self.data[row * self.width + col] = v;
    }
    /// Borrows the pixels as an OpenCV matrix header (no copy).
    pub(crate) fn as_mat(&self) -> Result<opencv::boxed_ref::BoxedRef<'_, Mat>, VisionError> {
        Mat::new_rows_cols_with_data(self.height as i32, self.width as i32, &self.data).map_err(backend)
    }
}

pub(crate) fn mat_to_grey_pub(mat: &Mat) -> Result<GreyImage, VisionError> {
    mat_to_grey(mat)
}

/// Decodes PNG, JPEG, PNM, BMP or TIFF bytes to grey with the header checks of
/// [`image::decode_checked`] and the default 40 MP limit.
pub fn decode_grey(bytes: &[u8]) -> Result<GreyImage, VisionError> {
    image::decode_checked(bytes, image::DEFAULT_MAX_PIXELS)
}

/// OpenCV decode without header checks (callers check first).
pub(crate) fn decode_grey_unchecked(bytes: &[u8]) -> Result<GreyImage, VisionError> {
    if bytes.is_empty() {
        return Err(VisionError::EmptyImage);
    }
    let buf = Vector::<u8>::from_slice(bytes);
    let mat = imgcodecs::imdecode(&buf, imgcodecs::IMREAD_GRAYSCALE).map_err(backend)?;
    if mat.empty() {
        return Err(VisionError::Undecodable);
    }
    mat_to_grey(&mat)
}

fn mat_to_grey(mat: &Mat) -> Result<GreyImage, VisionError> {
    let width = mat.cols() as usize;
    let height = mat.rows() as usize;
    let data = if mat.is_continuous() {
        mat.data_bytes().map_err(backend)?.to_vec()
    } else {
        let mut v = Vec::with_capacity(width * height);
        for r in 0..height as i32 {
            let row = mat.row(r).map_err(backend)?;
            let row = row.try_clone().map_err(backend)?;
            v.extend_from_slice(row.data_bytes().map_err(backend)?);
        }
        v
    };
    Ok(GreyImage { width, height, data })
}

/// Turns OpenCV's own thread pool off for this process: a service's workers are its parallelism, and
/// OpenCV threads inside one request would compete with the other workers for the same cores.
pub fn single_threaded_backend() -> Result<(), VisionError> {
    opencv::core::set_num_threads(1).map_err(backend)
}

/// Encodes a grey image as PNG.
pub fn encode_png(img: &GreyImage) -> Result<Vec<u8>, VisionError> {
    let mat =
        Mat::new_rows_cols_with_data(img.height as i32, img.width as i32, &img.data).map_err(backend)?;
    let mut out = Vector::<u8>::new();
    imgcodecs::imencode(".png", &mat, &mut out, &Vector::new()).map_err(backend)?;
    Ok(out.as_slice().to_vec())
}

/// Encodes a grey image as JPEG at `quality` (1–100).
pub fn encode_jpeg(img: &GreyImage, quality: u8) -> Result<Vec<u8>, VisionError> {
    let mat = img.as_mat()?;
    let mut out = Vector::<u8>::new();
    let params = Vector::<i32>::from_slice(&[imgcodecs::IMWRITE_JPEG_QUALITY, quality.clamp(1, 100) as i32]);
    imgcodecs::imencode(".jpg", &mat, &mut out, &params).map_err(backend)?;
    Ok(out.as_slice().to_vec())
}

/// One AprilTag detection in OpenCV pixel coordinates.
#[derive(Debug, Clone, PartialEq)]
pub struct TagDetection {
    pub id: usize,
    pub family: TagFamily,
    pub hamming: usize,
    pub decision_margin: f32,
    /// Corners in the library's order (counter-clockwise in the image around the tag, starting at the
    /// tag's bottom-left corner as printed), OpenCV pixel convention.
    pub corners_px: [[f64; 2]; 4],
    pub center_px: [f64; 2],
    /// Homography from tag coordinates ([−1, 1]², y toward the printed tag's bottom) to pixels, in
    /// the library's pixel convention (centres at k + 0.5), row-major 3×3.
    pub homography: [[f64; 3]; 3],
}

/// Detector settings.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectorConfig {
    pub family: TagFamily,
    pub decimate: f32,
    pub sigma: f32,
    pub refine_edges: bool,
    pub max_hamming: usize,
    pub threads: u8,
    /// Quad candidates need at least this grey-level difference between their white and black sides
    /// (the library's `min_white_black_diff`, default 5). Raising it skips faint texture, which is
    /// most of the detector's time on a textured table.
    pub min_white_black_diff: u8,
}

impl Default for DetectorConfig {
    fn default() -> Self {
        DetectorConfig {
            family: TagFamily::Tag36h11,
            decimate: 1.0,
            sigma: 0.0,
            refine_edges: true,
            max_hamming: 1,
            threads: 1,
            min_white_black_diff: 5,
        }
    }
}

/// An AprilTag detector; build once, reuse for every image (not shared between threads).
pub struct TagDetector {
    inner: apriltag::Detector,
    family: TagFamily,
    /// The configured thread count (`tags.threads`) and the one in use now.
    base_threads: u8,
    threads: u8,
}

// SAFETY: the C detector keeps no thread-affine state (no thread-locals; with more than one thread
// its worker threads are its own, started on first use and joined when it is destroyed or its thread
// count changes, and they only run inside `detect`). A `TagDetector` is owned and only used through `&mut self`,
// so moving it to another thread (a worker pool) never lets two threads use it at once. It is not Sync.
unsafe impl Send for TagDetector {}

impl TagDetector {
    pub fn new(cfg: &DetectorConfig) -> Result<Self, VisionError> {
        let family = cfg.family.detector_family();
        if !((1.0..=8.0).contains(&cfg.decimate) && (0.0..=10.0).contains(&cfg.sigma)) {
            return Err(VisionError::Detector(format!(
                "decimate must be in [1, 8] and sigma in [0, 10], got {} and {}",
                cfg.decimate, cfg.sigma
            )));
        }
        let mut det = apriltag::Detector::builder()
            .add_family_bits(family, cfg.max_hamming.min(3))
            .build()
            .map_err(|e| VisionError::Detector(e.to_string()))?;
        det.set_decimation(cfg.decimate);
        det.set_sigma(cfg.sigma);
        det.set_refine_edges(cfg.refine_edges);
        det.set_thread_number(cfg.threads.max(1));
        // Only `min_white_black_diff` changes; the other quad thresholds keep the library's defaults
        // (the crate's `set_thresholds` would overwrite them all, and it stores an angle where the C
        // field wants its cosine).
        let raw = det.into_raw();
        // SAFETY: `raw` comes from `apriltag_detector_create` (through the builder) and is handed back
        // to `from_raw` at once, which owns it again; no other reference exists in between.
        let det = unsafe {
            (*raw.as_ptr()).qtp.min_white_black_diff = i32::from(cfg.min_white_black_diff);
            apriltag::Detector::from_raw(raw.as_ptr())
        };
        Ok(TagDetector {
            inner: det,
            family: cfg.family,
            base_threads: cfg.threads.max(1),
            threads: cfg.threads.max(1),
        })
    }

    /// Lets the next detections use `spare` more threads than configured (an idle machine: one
    /// request may use the cores nobody else is using), or none (`0`: under load). The C detector
    /// keeps its worker threads until the count changes.
    pub fn lend_threads(&mut self, spare: u8) {
        let n = self.base_threads.saturating_add(spare).max(1);
        if n != self.threads {
            self.inner.set_thread_number(n);
            self.threads = n;
        }
    }

    /// The thread count the next detection uses.
    pub fn threads(&self) -> u8 {
        self.threads
    }

    /// Detects tags inside the window (x, y, width, height) of `img` only; coordinates and
    /// homographies are in the whole image's pixels. Same order as [`TagDetector::detect`].
    pub fn detect_in(
        &mut self,
        img: &GreyImage,
        window: (usize, usize, usize, usize),
    ) -> Result<Vec<TagDetection>, VisionError> {
        let (x0, y0, w, h) = window;
        if x0 + w > img.width || y0 + h > img.height {
            return Err(VisionError::BadArgument(
                "tag search window outside the image".into(),
            ));
        }
        // The library thresholds in 4×4 tiles counted from the image origin: a window that starts
        // on the same tile grid sees the same tiles, so tags well inside it come out as in the whole
        // image (to float rounding).
        let (x0, y0, w, h) = (x0 - x0 % 4, y0 - y0 % 4, w + x0 % 4, h + y0 % 4);
        let mut crop = GreyImage::new(w, h, 0);
        for r in 0..h {
            let src = (y0 + r) * img.width + x0;
            crop.data[r * w..(r + 1) * w].copy_from_slice(&img.data[src..src + w]);
        }
        let (dx, dy) = (x0 as f64, y0 as f64);
        let mut out = self.detect(&crop)?;
        for d in &mut out {
            for c in d.corners_px.iter_mut().chain(std::iter::once(&mut d.center_px)) {
                c[0] += dx;
                c[1] += dy;
            }
            // Pixels = T(dx, dy) · H: add dx (dy) times the last row to the first (second).
            let last = d.homography[2];
            for (k, l) in last.iter().enumerate() {
                d.homography[0][k] += dx * l;
                d.homography[1][k] += dy * l;
            }
        }
        Ok(out)
    }

    /// Detects tags; sorted by id, then by centre (x, then y).
    pub fn detect(&mut self, img: &GreyImage) -> Result<Vec<TagDetection>, VisionError> {
        // The C library reads out of bounds on tiny images (a 1×1 PNG crashed it); no tag fits in
        // fewer than 8 pixels a side anyway.
        if img.width < 8 || img.height < 8 || img.data.len() != img.width * img.height {
            return Ok(Vec::new());
        }
        let mut at = apriltag::Image::zeros_with_alignment(
            img.width,
            img.height,
            apriltag::image_buf::DEFAULT_ALIGNMENT_U8,
        )
        .map_err(|e| VisionError::Backend(e.to_string()))?;
        let stride = at.stride();
        {
            let buf = at.as_slice_mut();
            for r in 0..img.height {
                buf[r * stride..r * stride + img.width]
                    .copy_from_slice(&img.data[r * img.width..(r + 1) * img.width]);
            }
        }
        let shift = |p: [f64; 2]| [p[0] + APRILTAG_TO_OPENCV_PX, p[1] + APRILTAG_TO_OPENCV_PX];
        let mut out: Vec<TagDetection> = self
            .inner
            .detect(&at)
            .into_iter()
            .map(|d| {
                let c = d.corners();
                let hd = d.homography();
                let hv = hd.data();
                let homography = [
                    [hv[0], hv[1], hv[2]],
                    [hv[3], hv[4], hv[5]],
                    [hv[6], hv[7], hv[8]],
                ];
                TagDetection {
                    homography,
                    id: d.id(),
                    family: self.family,
                    hamming: d.hamming(),
                    decision_margin: d.decision_margin(),
                    corners_px: [shift(c[0]), shift(c[1]), shift(c[2]), shift(c[3])],
                    center_px: shift(d.center()),
                }
            })
            .collect();
        out.sort_by(|a, b| {
            a.id.cmp(&b.id)
                .then(a.center_px[0].total_cmp(&b.center_px[0]))
                .then(a.center_px[1].total_cmp(&b.center_px[1]))
        });
        Ok(out)
    }
}
