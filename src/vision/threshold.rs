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
