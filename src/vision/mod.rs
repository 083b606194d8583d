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
    /// Search in two passes ([`TagDetector::detect`]): tags found on the image decimated by this
    /// factor (> `decimate`) give windows, and only those are searched at `decimate`. None: one
    /// pass over the whole image.
    pub coarse_decimate: Option<f32>,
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
            coarse_decimate: None,
        }
    }
}

/// An AprilTag detector; build once, reuse for every image (not shared between threads).
pub struct TagDetector {
    inner: apriltag::Detector,
    /// The coarse pass's detector and its decimation ([`DetectorConfig::coarse_decimate`]).
    coarse: Option<(apriltag::Detector, f32)>,
    family: TagFamily,
    decimate: f32,
    /// The configured thread count (`tags.threads`) and the one in use now.
    base_threads: u8,
    threads: u8,
}

// SAFETY: the C detector keeps no thread-affine state (no thread-locals; with more than one thread
// its worker threads are its own, started on first use and joined when it is destroyed or its thread
// count changes, and they only run inside `detect`). A `TagDetector` is owned and only used through `&mut self`,
// so moving it to another thread (a worker pool) never lets two threads use it at once. It is not Sync.
unsafe impl Send for TagDetector {}

/// One C detector at `decimate` with the rest of `cfg`.
fn build_detector(cfg: &DetectorConfig, decimate: f32) -> Result<apriltag::Detector, VisionError> {
    let mut det = apriltag::Detector::builder()
        .add_family_bits(cfg.family.detector_family(), cfg.max_hamming.min(3))
        .build()
        .map_err(|e| VisionError::Detector(e.to_string()))?;
    det.set_decimation(decimate);
    det.set_sigma(cfg.sigma);
    det.set_refine_edges(cfg.refine_edges);
    det.set_thread_number(cfg.threads.max(1));
    // Only `min_white_black_diff` changes; the other quad thresholds keep the library's defaults
    // (the crate's `set_thresholds` would overwrite them all, and it stores an angle where the C
    // field wants its cosine).
    let raw = det.into_raw();
    // SAFETY: `raw` comes from `apriltag_detector_create` (through the builder) and is handed back
    // to `from_raw` at once, which owns it again; no other reference exists in between.
    Ok(unsafe {
        (*raw.as_ptr()).qtp.min_white_black_diff = i32::from(cfg.min_white_black_diff);
        apriltag::Detector::from_raw(raw.as_ptr())
    })
}

/// The library's threshold grid in full-resolution pixels at `decimate`: it decimates (keeping
/// every n-th pixel, or 3×3 blocks to 2×2 at 1.5) and thresholds in 4×4 tiles counted from the
/// image origin, so a window starting on this grid sees the same decimated pixels and tiles.
fn tile_grid_px(decimate: f32) -> usize {
    if decimate == 1.5 {
        6
    } else {
        4 * (decimate as usize).max(1)
    }
}

/// A window of an image: x, y, width, height (px).
type Window = (usize, usize, usize, usize);

/// Runs one C detector on the window (x, y, width, height) of `img`, copied straight into the
/// library's image; results in the whole image's pixels (no sorting).
fn run_detector(
    det: &mut apriltag::Detector,
    family: TagFamily,
    img: &GreyImage,
    window: Window,
) -> Result<Vec<TagDetection>, VisionError> {
    let (x0, y0, w, h) = window;
    // The C library reads out of bounds on tiny images (a 1×1 PNG crashed it); no tag fits in
    // fewer than 8 pixels a side anyway.
    if w < 8 || h < 8 || img.data.len() != img.width * img.height {
        return Ok(Vec::new());
    }
    let mut at = apriltag::Image::zeros_with_alignment(w, h, apriltag::image_buf::DEFAULT_ALIGNMENT_U8)
        .map_err(|e| VisionError::Backend(e.to_string()))?;
    let stride = at.stride();
    {
        let buf = at.as_slice_mut();
        for r in 0..h {
            let src = (y0 + r) * img.width + x0;
            buf[r * stride..r * stride + w].copy_from_slice(&img.data[src..src + w]);
        }
    }
    let shift = |p: [f64; 2]| {
        [
            p[0] + APRILTAG_TO_OPENCV_PX + x0 as f64,
            p[1] + APRILTAG_TO_OPENCV_PX + y0 as f64,
        ]
    };
    let (dx, dy) = (x0 as f64, y0 as f64);
    Ok(det
        .detect(&at)
        .into_iter()
        .map(|d| {
            let c = d.corners();
            let hd = d.homography();
            let hv = hd.data();
            let mut homography = [
                [hv[0], hv[1], hv[2]],
                [hv[3], hv[4], hv[5]],
                [hv[6], hv[7], hv[8]],
            ];
            if x0 != 0 || y0 != 0 {
                // Pixels = T(dx, dy) · H: add dx (dy) times the last row to the first (second).
                let last = homography[2];
                for (k, l) in last.iter().enumerate() {
                    homography[0][k] += dx * l;
                    homography[1][k] += dy * l;
                }
            }
            TagDetection {
                homography,
                id: d.id(),
                family,
                hamming: d.hamming(),
                decision_margin: d.decision_margin(),
                corners_px: [shift(c[0]), shift(c[1]), shift(c[2]), shift(c[3])],
                center_px: shift(d.center()),
            }
        })
        .collect())
}

/// Runs one C detector inside `window` (x, y, width, height) of `img`, the window first widened to
/// start and end on the tile grid `grid` (px); results in the whole image's pixels, and the window
/// used.
fn run_detector_in(
    det: &mut apriltag::Detector,
    family: TagFamily,
    img: &GreyImage,
    window: Window,
    grid: usize,
) -> Result<(Vec<TagDetection>, Window), VisionError> {
    let (x0, y0, w, h) = window;
    if x0 + w > img.width || y0 + h > img.height {
        return Err(VisionError::BadArgument(
            "tag search window outside the image".into(),
        ));
    }
    // A window on the whole image's tile grid sees the same tiles, so tags well inside it come out
    // as in the whole image (to float rounding). Both ends on the grid (or at the image's edge):
    // the library thresholds pixels past the last whole tile with that tile's levels, which the
    // whole image would not do mid-image.
    let end = |v: usize, n: usize| v.div_ceil(grid).saturating_mul(grid).min(n);
    let (x1, y1) = (end(x0 + w, img.width), end(y0 + h, img.height));
    let (x0, y0) = (x0 - x0 % grid, y0 - y0 % grid);
    let used = (x0, y0, x1 - x0, y1 - y0);
    Ok((run_detector(det, family, img, used)?, used))
}

/// Sorted by id, then by centre (x, then y): the order every detection list is reported in.
fn sort_detections(v: &mut [TagDetection]) {
    v.sort_by(|a, b| {
        a.id.cmp(&b.id)
            .then(a.center_px[0].total_cmp(&b.center_px[0]))
            .then(a.center_px[1].total_cmp(&b.center_px[1]))
    });
}

/// Columns [x0, x1) of the image grown around each coarse detection by `margin_px(side)` and
/// merged while any two overlap (so no tag is searched twice); sorted. Columns, not boxes: the
/// library's union-find runs in row chunks counted from the image's top, and a window of other rows
/// ties components in another order, which moved corners by up to 0.05 px on renders; a window of
/// full-height columns gives the whole image's corners to float rounding.
fn candidate_columns(
    coarse: &[TagDetection],
    margin_px: impl Fn(f64) -> f64,
    width: usize,
) -> Vec<[usize; 2]> {
    let mut cols: Vec<[usize; 2]> = coarse
        .iter()
        .map(|d| {
            let side = (0..4)
                .map(|k| {
                    let (a, b) = (d.corners_px[k], d.corners_px[(k + 1) % 4]);
                    (a[0] - b[0]).hypot(a[1] - b[1])
                })
                .fold(0.0, f64::max);
            let m = margin_px(side);
            let xs = d.corners_px.map(|c| c[0]);
            let lo = xs.iter().copied().fold(f64::INFINITY, f64::min) - m;
            let hi = xs.iter().copied().fold(f64::NEG_INFINITY, f64::max) + m;
            [lo.max(0.0) as usize, (hi.ceil().max(0.0) as usize).min(width)]
        })
        .filter(|c| c[1] > c[0])
        .collect();
    cols.sort_unstable();
    let mut merged: Vec<[usize; 2]> = Vec::with_capacity(cols.len());
    for c in cols {
        match merged.last_mut() {
            Some(last) if c[0] < last[1] => last[1] = last[1].max(c[1]),
            _ => merged.push(c),
        }
    }
    merged
}

impl TagDetector {
    pub fn new(cfg: &DetectorConfig) -> Result<Self, VisionError> {
        if !((1.0..=8.0).contains(&cfg.decimate) && (0.0..=10.0).contains(&cfg.sigma)) {
            return Err(VisionError::Detector(format!(
                "decimate must be in [1, 8] and sigma in [0, 10], got {} and {}",
                cfg.decimate, cfg.sigma
            )));
        }
        let coarse = match cfg.coarse_decimate {
            None => None,
            Some(c) if c > cfg.decimate && c <= 16.0 => Some((build_detector(cfg, c)?, c)),
            Some(c) => {
                return Err(VisionError::Detector(format!(
                    "the coarse pass's decimation must be in ({}, 16], got {c}",
                    cfg.decimate
                )))
            }
        };
        Ok(TagDetector {
            inner: build_detector(cfg, cfg.decimate)?,
            coarse,
            family: cfg.family,
            decimate: cfg.decimate,
            base_threads: cfg.threads.max(1),
            threads: cfg.threads.max(1),
        })
    }

    /// Lets the next detections use `spare` more threads than configured (an idle machine: one
    /// request may use the cores nobody else is using), or none (`0`: under load). The C detector
    /// keeps its worker threads until the count changes.
    pub fn lend_threads(&mut self, spare: u8) {
        self.use_threads(self.base_threads.saturating_add(spare));
    }

    /// Sets the thread count of the next detections to `n` (≥ 1) until changed again: a request
    /// that runs other work beside the detector gives it one thread fewer.
    pub fn use_threads(&mut self, n: u8) {
        let n = n.max(1);
        if n != self.threads {
            self.inner.set_thread_number(n);
            if let Some((c, _)) = &mut self.coarse {
                c.set_thread_number(n);
            }
            self.threads = n;
        }
    }

    /// The thread count the next detection uses.
    pub fn threads(&self) -> u8 {
        self.threads
    }

    /// Detects tags inside the window (x, y, width, height) of `img` only (one pass at the
    /// configured decimation); coordinates and homographies are in the whole image's pixels. Same
    /// order as [`TagDetector::detect`].
    pub fn detect_in(
        &mut self,
        img: &GreyImage,
        window: (usize, usize, usize, usize),
    ) -> Result<Vec<TagDetection>, VisionError> {
        let grid = tile_grid_px(self.decimate);
        let (mut out, _) = run_detector_in(&mut self.inner, self.family, img, window, grid)?;
        sort_detections(&mut out);
        Ok(out)
    }

    /// Detects tags; sorted by id, then by centre (x, then y). With a coarse pass configured, the
    /// tags the coarse pass finds give full-height columns (each tag's x range grown by a quarter of
    /// its side, three threshold tiles and two coarse pixels, merged where they overlap), and only
    /// the columns are searched at the configured decimation: the same corners as the whole image
    /// (the columns start and end on the library's tile grid; see [`candidate_columns`]), at a
    /// fraction of the pixels. A tag too small
    /// for the coarse pass is not found; [`crate::config`] only enables the pass where the cell's
    /// geometry guarantees every tag is large enough.
    pub fn detect(&mut self, img: &GreyImage) -> Result<Vec<TagDetection>, VisionError> {
        let mut out = match &mut self.coarse {
            None => run_detector(&mut self.inner, self.family, img, (0, 0, img.width, img.height))?,
            Some((coarse, factor)) => {
                let found = run_detector(coarse, self.family, img, (0, 0, img.width, img.height))?;
                let grid = tile_grid_px(self.decimate);
                let factor = f64::from(*factor);
                let margin = |side: f64| 0.25 * side + 3.0 * grid as f64 + 2.0 * factor;
                let mut out = Vec::new();
                for [x0, x1] in candidate_columns(&found, margin, img.width) {
                    let (dets, (x0, _, w, _)) = run_detector_in(
                        &mut self.inner,
                        self.family,
                        img,
                        (x0, 0, x1 - x0, img.height),
                        grid,
                    )?;
                    // A tag cut by the column's edge (not the image's) is not the whole image's
                    // detection: keep only tags clear of inner edges by two tiles.
                    let guard = 2.0 * grid as f64;
                    let clear = |d: &TagDetection| {
                        d.corners_px.iter().all(|c| {
                            (x0 == 0 || c[0] >= x0 as f64 + guard)
                                && (x0 + w == img.width || c[0] <= (x0 + w) as f64 - guard)
                        })
                    };
                    out.extend(dets.into_iter().filter(clear));
                }
                out
            }
        };
        sort_detections(&mut out);
        Ok(out)
    }
}
