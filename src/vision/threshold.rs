//! Thresholding on camera images: fixed (the book's rule), Otsu, the histogram valley (§11.9) and
//! adaptive (local mean / Gaussian, OpenCV), each optionally inverted (dark parts on a light table).
//! Output is a binary mask with 255 = on.

use super::{backend, mat_to_grey_pub, GreyImage, VisionError};
use opencv::core::Mat;
use opencv::imgproc;

/// How the threshold is chosen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Method {
    /// Grey ≥ t → on (the book's rule, tie to "on").
    Fixed(u8),
    /// Otsu's between-class variance maximum (same value as OpenCV's THRESH_OTSU).
    Otsu,
    /// The lowest histogram bin between the two main peaks (smoothed histogram).
    Valley,
    /// Local mean of a `block`×`block` window minus `c`.
    AdaptiveMean { block: u32, c: f64 },
    /// Local Gaussian-weighted mean minus `c`.
    AdaptiveGaussian { block: u32, c: f64 },
    /// Background flattening, then Otsu: the illumination is estimated by a grey opening (bright
    /// parts on a dark table; a closing when inverted) with a square of side 2·`radius_px` + 1 —
    /// wider than any part, so parts vanish from it and the light's slow change stays — and
    /// subtracted (its mean added back). For uneven light: window light, vignetting, a gradient.
    Flatten { radius_px: u32 },
    /// Per image: `Difference` when the camera has a reference image of the empty table, else
    /// `Flatten` when the estimated illumination varies by more than `AUTO_FLATTEN_RANGE` grey levels
    /// over the image, else Otsu.
    Auto { radius_px: u32 },
    /// Difference against a reference image of the empty table (`workcell calibrate background`):
    /// the image minus the reference (its mean added back), then the edges' half level. Removes the
    /// light's pattern, the table's texture and fixed shadows at once; needs a fixed camera, fixed
    /// lights and a reference that is current.
    Difference,
    /// Edge-based: Canny edges (σ = 1 px blur; thresholds from the image's own gradient statistics),
    /// the regions they enclose, and of these the ones that differ from the local table level
    /// (the `Flatten` estimate with this radius) by more than the noise allows; holes stay holes.
    /// For scenes whose light changes too fast for a background model; boundaries are then refined
    /// locally (no global level).
    Edges { radius_px: u32 },
}

/// `Auto` flattens when the illumination estimate's 2nd–98th percentile range exceeds this.
pub const AUTO_FLATTEN_RANGE: u8 = 16;

/// The illumination under the parts: a grey opening (a closing when `invert`) with a square of side
/// 2·`radius_px` + 1, computed at ¼ scale (the light changes slowly) and smoothed back to full size.
pub fn background(img: &GreyImage, radius_px: u32, invert: bool) -> Result<GreyImage, VisionError> {
    use opencv::core::{Point, Size, BORDER_REPLICATE};
    let scale = 4;
    let (w, h) = (
        (img.width / scale).max(1) as i32,
        (img.height / scale).max(1) as i32,
    );
    let mut small = Mat::default();
    imgproc::resize(
        &img.as_mat()?,
        &mut small,
        Size::new(w, h),
        0.0,
        0.0,
        imgproc::INTER_AREA,
    )
    .map_err(backend)?;
    let r = (radius_px as i32 / scale as i32).max(1);
    let kernel = imgproc::get_structuring_element(
        imgproc::MORPH_RECT,
        Size::new(2 * r + 1, 2 * r + 1),
        Point::new(-1, -1),
    )
    .map_err(backend)?;
    let op = if invert {
        imgproc::MORPH_CLOSE
    } else {
        imgproc::MORPH_OPEN
    };
    let mut bg = Mat::default();
    imgproc::morphology_ex(
        &small,
        &mut bg,
        op,
        &kernel,
        Point::new(-1, -1),
        1,
        BORDER_REPLICATE,
        imgproc::morphology_default_border_value().map_err(backend)?,
    )
    .map_err(backend)?;
    // The opening's flat plateaus, smoothed so the subtraction leaves no steps.
    let mut smooth = Mat::default();
    imgproc::blur(
        &bg,
        &mut smooth,
        Size::new(2 * r + 1, 2 * r + 1),
        Point::new(-1, -1),
        BORDER_REPLICATE,
    )
    .map_err(backend)?;
    let mut full = Mat::default();
    imgproc::resize(
        &smooth,
        &mut full,
        Size::new(img.width as i32, img.height as i32),
        0.0,
        0.0,
        imgproc::INTER_LINEAR,
    )
    .map_err(backend)?;
    mat_to_grey_pub(&full)
}

/// The 2nd–98th percentile range of an image's grey levels.
fn spread(img: &GreyImage) -> u8 {
    let hist = histogram(img);
    let n: u64 = hist.iter().sum();
    let at = |q: f64| {
        let target = (q * n as f64) as u64;
        let mut acc = 0;
        for (v, c) in hist.iter().enumerate() {
            acc += c;
            if acc > target {
                return v as u8;
            }
        }
        255
    };
    at(0.98).saturating_sub(at(0.02))
}

/// The grey level halfway between parts and table, read off the edges: the median grey of the
/// strongest-gradient pixels (the top 0.5 % by Sobel magnitude after a σ = 1 px blur), which lie on
/// part boundaries, where the blurred edge passes through the half level. Unlike Otsu it does not
/// need the parts to be a sizeable share of the pixels. None when the image has no edges clearly
/// above its texture and noise (the strongest are under 4× the median gradient).
pub fn edge_half_level(img: &GreyImage) -> Result<Option<u8>, VisionError> {
    let (mag, blurred) = gradient(img)?;
    if mag.is_empty() {
        return Ok(None);
    }
    let (median, strong) = (quantile(&mag, 0.5), quantile(&mag, 0.995));
    if strong <= 4.0 * median.max(0.5) {
        return Ok(None);
    }
    let mut greys: Vec<u8> = mag
        .iter()
        .zip(&blurred.data)
        .filter(|(g, _)| **g >= strong)
        .map(|(_, v)| *v)
        .collect();
    greys.sort_unstable();
    Ok(greys.get(greys.len() / 2).copied())
}

/// Gradient magnitudes (3×3 Sobel, L2) of `img` after a σ = 1 px blur, and the blurred image.
fn gradient(img: &GreyImage) -> Result<(Vec<f32>, GreyImage), VisionError> {
    let blurred = gaussian_blur(img, 1.0)?;
    let m = blurred.as_mat()?;
    let (mut gx, mut gy) = (Mat::default(), Mat::default());
    imgproc::sobel_def(&m, &mut gx, opencv::core::CV_32F, 1, 0).map_err(backend)?;
    imgproc::sobel_def(&m, &mut gy, opencv::core::CV_32F, 0, 1).map_err(backend)?;
    use opencv::core::MatTraitConstManual;
    let (gx, gy) = (
        gx.data_typed::<f32>().map_err(backend)?,
        gy.data_typed::<f32>().map_err(backend)?,
    );
    Ok((
        gx.iter().zip(gy).map(|(a, b)| (a * a + b * b).sqrt()).collect(),
        blurred,
    ))
}

/// The value at quantile `q` of `v` (sorted copy; 0 when empty).
fn quantile(v: &[f32], q: f64) -> f32 {
    if v.is_empty() {
        return 0.0;
    }
    let k = ((v.len() - 1) as f64 * q) as usize;
    let mut c = v.to_vec();
    let (_, x, _) = c.select_nth_unstable_by(k, f32::total_cmp);
    *x
}

/// Canny's hysteresis thresholds for `img`, from its gradient statistics: the median gradient
/// magnitude m (on a camera image most pixels are table, so m measures noise and texture):
/// high = max(6 m, 8), low = high / 2, on the L2 Sobel magnitude after a σ = 1 px blur; and that
/// blurred image, which Canny runs on.
fn canny_thresholds(img: &GreyImage) -> Result<((f64, f64), GreyImage), VisionError> {
    let (mag, blurred) = gradient(img)?;
    let m = quantile(&mag, 0.5) as f64;
    let high = (6.0 * m).max(8.0);
    Ok(((0.5 * high, high), blurred))
}

/// The `Edges` mask: Canny edges (thresholds from [`canny_thresholds`]), closed by a 3×3 dilation;
/// the 4-connected regions they leave that do not touch the image border; of these, the ones whose
/// mean differs from the local table level ([`background`] with `radius_px`) by more than
/// max(6, 4 σ) grey levels toward the parts' side (σ: the noise, from the median absolute
/// deviation of image − table), each grown back by one pixel over the edge band. A part's hole is a
/// region at the table's level, so it stays a hole.
pub fn edge_regions(img: &GreyImage, radius_px: u32, invert: bool) -> Result<GreyImage, VisionError> {
    use opencv::core::{Point, Size};
    let ((low, high), blurred) = canny_thresholds(img)?;
    let mut edges = Mat::default();
    imgproc::canny(&blurred.as_mat()?, &mut edges, low, high, 3, true).map_err(backend)?;
    let k3 = imgproc::get_structuring_element(imgproc::MORPH_RECT, Size::new(3, 3), Point::new(-1, -1))
        .map_err(backend)?;
    let border = imgproc::morphology_default_border_value().map_err(backend)?;
    let closed = dilate_once(&edges, &k3, border)?;
    let mut free = Mat::default();
    opencv::core::bitwise_not_def(&closed, &mut free).map_err(backend)?;
    let (labels, stats, n) = regions_between(&free)?;
    use opencv::core::MatTraitConstManual;
    let lab: &[i32] = labels.data_typed().map_err(backend)?;
    let (diff, min_contrast) = contrast_to_table(img, radius_px, invert)?;
    let keep = kept_regions(lab, &stats, n, &diff, min_contrast, (img.width, img.height))?;
    let regions: Vec<u8> = lab
        .iter()
        .map(|&l| if keep[l as usize] { 255 } else { 0 })
        .collect();
    let regions = GreyImage {
        width: img.width,
        height: img.height,
        data: regions,
    };
    // Grown back over the dilated edge band.
    let grown = dilate_once(&regions.as_mat()?, &k3, border)?;
    mat_to_grey_pub(&grown)
}

/// One dilation of `src` by the structuring element `k3`, constant `border` outside.
fn dilate_once(
    src: &impl opencv::core::ToInputArray,
    k3: &Mat,
    border: opencv::core::Scalar,
) -> Result<Mat, VisionError> {
    use opencv::core::{Point, BORDER_CONSTANT};
    let mut out = Mat::default();
    imgproc::dilate(src, &mut out, k3, Point::new(-1, -1), 1, BORDER_CONSTANT, border).map_err(backend)?;
    Ok(out)
}

/// The 4-connected regions of `free` (the pixels off the edges): labels, stats and the count (the
/// edges' label 0 included); more than [`super::blobs::MAX_COMPONENTS`] are refused.
fn regions_between(free: &Mat) -> Result<(Mat, Mat, i32), VisionError> {
    let mut labels = Mat::default();
    let mut stats = Mat::default();
    let mut cents = Mat::default();
    let n = imgproc::connected_components_with_stats(
        free,
        &mut labels,
        &mut stats,
        &mut cents,
        4,
        opencv::core::CV_32S,
    )
    .map_err(backend)?;
    if n > super::blobs::MAX_COMPONENTS {
        return Err(VisionError::Unanalysable(format!(
            "{} regions between the edges (at most {})",
            n - 1,
            super::blobs::MAX_COMPONENTS
        )));
    }
    Ok((labels, stats, n))
}

/// Each pixel's signed contrast to the local table level toward the parts' side, and the contrast a
/// region needs: max(6, 4 σ) with σ the noise (the median absolute deviation of that contrast).
fn contrast_to_table(img: &GreyImage, radius_px: u32, invert: bool) -> Result<(Vec<f32>, f64), VisionError> {
    let table = background(img, radius_px, invert)?;
    // Signed contrast toward the parts' side, per pixel.
    let sign = if invert { -1.0 } else { 1.0 };
    let diff: Vec<f32> = img
        .data
        .iter()
        .zip(&table.data)
        .map(|(&v, &t)| sign * (v as f32 - t as f32))
        .collect();
    let med = quantile(&diff, 0.5);
    let dev: Vec<f32> = diff.iter().map(|d| (d - med).abs()).collect();
    let sigma = 1.4826 * quantile(&dev, 0.5) as f64;
    let min_contrast = (4.0 * sigma).max(6.0);
    Ok((diff, min_contrast))
}

/// Which of the `n` regions (labels `lab`, stats) are kept: clear of the image border (`w`×`h`) and
/// with a mean contrast above `min_contrast`.
fn kept_regions(
    lab: &[i32],
    stats: &Mat,
    n: i32,
    diff: &[f32],
    min_contrast: f64,
    (w, h): (usize, usize),
) -> Result<Vec<bool>, VisionError> {
    use opencv::core::MatTraitConst;
    let mut sum = vec![0.0f64; n as usize];
    let mut count = vec![0u64; n as usize];
    for (l, d) in lab.iter().zip(diff) {
        sum[*l as usize] += *d as f64;
        count[*l as usize] += 1;
    }
    let mut keep = vec![false; n as usize];
    for l in 1..n {
        let g = |k: i32| -> Result<i32, VisionError> { stats.at_2d::<i32>(l, k).copied().map_err(backend) };
        let (bx, by, bw, bh) = (g(0)?, g(1)?, g(2)?, g(3)?);
        let on_border = bx == 0 || by == 0 || (bx + bw) as usize >= w || (by + bh) as usize >= h;
        let c = count[l as usize].max(1) as f64;
        keep[l as usize] = !on_border && sum[l as usize] / c > min_contrast;
    }
    Ok(keep)
}

/// `img` minus its illumination estimate, the estimate's mean added back (clamped to 0–255).
pub fn flatten(img: &GreyImage, bg: &GreyImage) -> GreyImage {
    let mean = bg.data.iter().map(|&v| v as u64).sum::<u64>() as f64 / bg.data.len().max(1) as f64;
    let data = img
        .data
        .iter()
        .zip(&bg.data)
        .map(|(&v, &b)| (v as f64 - b as f64 + mean).round().clamp(0.0, 255.0) as u8)
        .collect();
    GreyImage {
        width: img.width,
        height: img.height,
        data,
    }
}

/// Histogram of an image.
pub fn histogram(img: &GreyImage) -> [u64; 256] {
    let mut h = [0u64; 256];
    for &v in &img.data {
        h[v as usize] += 1;
    }
    h
}

/// Otsu's threshold t (grey > t is the upper class, OpenCV's convention): maximises the
/// between-class variance; ties take the first maximum.
pub fn otsu(hist: &[u64; 256]) -> u8 {
    let total: u64 = hist.iter().sum();
    if total == 0 {
        return 0;
    }
    let sum_all: f64 = hist.iter().enumerate().map(|(i, &c)| i as f64 * c as f64).sum();
    let (mut w0, mut sum0) = (0.0f64, 0.0f64);
    let mut best = (0u8, -1.0f64);
    for (t, &count) in hist.iter().enumerate() {
        w0 += count as f64;
        sum0 += t as f64 * count as f64;
        let w1 = total as f64 - w0;
        if w0 == 0.0 || w1 == 0.0 {
            continue;
        }
        let m0 = sum0 / w0;
        let m1 = (sum_all - sum0) / w1;
        let var = w0 * w1 * (m0 - m1) * (m0 - m1);
        if var > best.1 * (1.0 + 1e-12) {
            best = (t as u8, var);
        }
    }
    best.0
}

/// The valley between the two main peaks (§11.9), by the intermodes method: smooth the histogram with
/// a 3-bin mean until it has exactly two local maxima (at most 10 000 passes), then take the lowest bin
/// between them (ties: the middle one). None when the histogram never becomes bimodal.
pub fn valley(hist: &[u64; 256]) -> Option<u8> {
    let mut h: Vec<f64> = hist.iter().map(|&v| v as f64).collect();
    for _ in 0..10_000 {
        let peaks: Vec<usize> = (0..256)
            .filter(|&i| {
                let left = if i == 0 { f64::NEG_INFINITY } else { h[i - 1] };
                let right = if i == 255 { f64::NEG_INFINITY } else { h[i + 1] };
                h[i] > 0.0 && h[i] >= left && h[i] > right
            })
            .collect();
        if peaks.len() == 2 {
            let (a, b) = (peaks[0], peaks[1]);
            let min = (a..=b).map(|i| h[i]).fold(f64::INFINITY, f64::min);
            let idx: Vec<usize> = (a..=b).filter(|&i| h[i] == min).collect();
            return Some(idx[idx.len() / 2] as u8);
        }
        if peaks.len() < 2 {
            return None;
        }
        let prev = h.clone();
        for (i, v) in h.iter_mut().enumerate() {
            let lo = i.saturating_sub(1);
            let hi = (i + 1).min(255);
            *v = prev[lo..=hi].iter().sum::<f64>() / (hi - lo + 1) as f64;
        }
    }
    None
}

/// A segmentation: the mask, the global level (None for adaptive and edges), the image the level
/// applies to when it is not the input (the flattened image), and the method that made it.
pub struct Segmented {
    pub mask: GreyImage,
    pub level: Option<u8>,
    /// `flatten` (or `auto` that flattened): the input minus its illumination — sub-pixel edges are
    /// found on it at `level`.
    pub flattened: Option<GreyImage>,
    /// `fixed`, `otsu`, `valley`, `adaptive_mean`, `adaptive_gaussian`, `flatten`, `difference` or
    /// `edges`.
    pub method: &'static str,
}

/// Segments `img`: [`apply`] and what the level refers to. `reference` is the camera's image of the
/// empty table, when it has one (`Difference` needs it; `Auto` uses it when present).
pub fn segment(
    img: &GreyImage,
    method: Method,
    invert: bool,
    reference: Option<&GreyImage>,
) -> Result<Segmented, VisionError> {
    let name = match method {
        Method::Fixed(_) => "fixed",
        Method::Otsu => "otsu",
        Method::Valley => "valley",
        Method::AdaptiveMean { .. } => "adaptive_mean",
        Method::AdaptiveGaussian { .. } => "adaptive_gaussian",
        Method::Flatten { .. } | Method::Auto { .. } => "flatten",
        Method::Difference => "difference",
        Method::Edges { .. } => "edges",
    };
    if let Method::Edges { radius_px } = method {
        return Ok(Segmented {
            mask: edge_regions(img, radius_px, invert)?,
            level: None,
            flattened: None,
            method: name,
        });
    }
    if matches!(method, Method::Difference) || (matches!(method, Method::Auto { .. }) && reference.is_some())
    {
        let bg = reference.ok_or_else(|| {
            VisionError::BadArgument(
                "the `difference` threshold needs a reference image (vision.background)".into(),
            )
        })?;
        if bg.width != img.width || bg.height != img.height {
            return Err(VisionError::BadArgument(format!(
                "the reference image is {}×{}, the image {}×{}",
                bg.width, bg.height, img.width, img.height
            )));
        }
        return level_of_flattened(flatten(img, bg), invert, "difference");
    }
    if let Method::Flatten { radius_px } | Method::Auto { radius_px } = method {
        let bg = background(img, radius_px, invert)?;
        if !(matches!(method, Method::Auto { .. }) && spread(&bg) <= AUTO_FLATTEN_RANGE) {
            return level_of_flattened(flatten(img, &bg), invert, name);
        }
        let (mask, level) = apply(img, Method::Otsu, invert)?;
        return Ok(Segmented {
            mask,
            level,
            flattened: None,
            method: "otsu",
        });
    }
    let (mask, level) = apply(img, method, invert)?;
    Ok(Segmented {
        mask,
        level,
        flattened: None,
        method: name,
    })
}

/// A flattened image (illumination or reference removed) thresholded at its edges' half level, or
/// by Otsu when it has no clear edges.
fn level_of_flattened(flat: GreyImage, invert: bool, method: &'static str) -> Result<Segmented, VisionError> {
    let (mask, level) = match edge_half_level(&flat)? {
        Some(t) => apply(&flat, Method::Fixed(t), invert)?,
        None => apply(&flat, Method::Otsu, invert)?,
    };
    Ok(Segmented {
        mask,
        level,
        flattened: Some(flat),
        method,
    })
}

/// Applies a threshold; returns the mask (255 on) and the global threshold used (None for adaptive).
pub fn apply(img: &GreyImage, method: Method, invert: bool) -> Result<(GreyImage, Option<u8>), VisionError> {
    let fixed = |t: u8| {
        // on = v ≥ t (or v < t when inverted)
        let data = img
            .data
            .iter()
            .map(|&v| if (v >= t) != invert { 255 } else { 0 })
            .collect();
        (
            GreyImage {
                width: img.width,
                height: img.height,
                data,
            },
            Some(t),
        )
    };
    match method {
        Method::Flatten { .. } | Method::Auto { .. } | Method::Edges { .. } | Method::Difference => {
            // The level is the flattened image's (see `segment`); no reference here.
            let s = segment(img, method, invert, None)?;
            Ok((s.mask, s.level))
        }
        Method::Fixed(t) => Ok(fixed(t)),
        Method::Otsu => {
            // OpenCV's Otsu puts grey > t in the upper class: that is ≥ t + 1 here.
            let t = otsu(&histogram(img));
            Ok(fixed(t.saturating_add(1)))
        }
        Method::Valley => {
            let t = valley(&histogram(img)).ok_or_else(|| {
                VisionError::BadArgument("histogram has no two peaks for a valley threshold".into())
            })?;
            Ok(fixed(t))
        }
        Method::AdaptiveMean { block, c } | Method::AdaptiveGaussian { block, c } => {
            if block < 3 || block % 2 == 0 {
                return Err(VisionError::BadArgument(format!(
                    "adaptive block must be odd and ≥ 3, got {block}"
                )));
            }
            let kind = if matches!(method, Method::AdaptiveMean { .. }) {
                imgproc::ADAPTIVE_THRESH_MEAN_C
            } else {
                imgproc::ADAPTIVE_THRESH_GAUSSIAN_C
            };
            let ty = if invert {
                imgproc::THRESH_BINARY_INV
            } else {
                imgproc::THRESH_BINARY
            };
            let mut out = Mat::default();
            imgproc::adaptive_threshold(&img.as_mat()?, &mut out, 255.0, kind, ty, block as i32, c)
                .map_err(backend)?;
            Ok((mat_to_grey_pub(&out)?, None))
        }
    }
}

/// OpenCV's Otsu value, for cross-checks.
pub fn otsu_opencv(img: &GreyImage) -> Result<u8, VisionError> {
    let mut out = Mat::default();
    let t = imgproc::threshold(
        &img.as_mat()?,
        &mut out,
        0.0,
        255.0,
        imgproc::THRESH_BINARY | imgproc::THRESH_OTSU,
    )
    .map_err(backend)?;
    Ok(t as u8)
}

/// Gaussian blur (σ in px) through OpenCV.
pub fn gaussian_blur(img: &GreyImage, sigma_px: f64) -> Result<GreyImage, VisionError> {
    let mut out = Mat::default();
    imgproc::gaussian_blur_def(&img.as_mat()?, &mut out, opencv::core::Size::new(0, 0), sigma_px)
        .map_err(backend)?;
    mat_to_grey_pub(&out)
}

/// Median filter (odd `k`) through OpenCV.
pub fn median_blur(img: &GreyImage, k: i32) -> Result<GreyImage, VisionError> {
    let mut out = Mat::default();
    imgproc::median_blur(&img.as_mat()?, &mut out, k).map_err(backend)?;
    mat_to_grey_pub(&out)
}

/// Canny edges through OpenCV (255 = edge).
pub fn canny(img: &GreyImage, low: f64, high: f64) -> Result<GreyImage, VisionError> {
    let mut out = Mat::default();
    imgproc::canny_def(&img.as_mat()?, &mut out, low, high).map_err(backend)?;
    mat_to_grey_pub(&out)
}

/// Average of several frames of a static scene (§11.12), rounded.
pub fn average_frames(frames: &[GreyImage]) -> Result<GreyImage, VisionError> {
    let first = frames
        .first()
        .ok_or_else(|| VisionError::BadArgument("no frames".into()))?;
    if frames
        .iter()
        .any(|f| f.width != first.width || f.height != first.height)
    {
        return Err(VisionError::BadArgument("frames differ in size".into()));
    }
    let n = frames.len() as f64;
    let data = (0..first.data.len())
        .map(|i| (frames.iter().map(|f| f.data[i] as f64).sum::<f64>() / n).round() as u8)
        .collect();
    Ok(GreyImage {
        width: first.width,
        height: first.height,
        data,
    })
}
