//! Analysis overlays: contours, centroids, principal axes and labels drawn on a colour copy.

use super::{backend, GreyImage, VisionError};
use opencv::core::{Mat, Point, Scalar, Vector};
use opencv::imgproc;
use opencv::prelude::*;

/// One thing to draw.
pub struct Mark<'a> {
    pub contour_px: &'a [[f64; 2]],
    pub centroid_px: [f64; 2],
    /// Image-space axis direction (rad) and length (px); None when ambiguous/undefined.
    pub axis: Option<(f64, f64)>,
    pub label: String,
    /// true = recognised (green), false = rejected (red).
    pub ok: bool,
}

/// Draws the marks and encodes a PNG.
pub fn draw_png(img: &GreyImage, marks: &[Mark]) -> Result<Vec<u8>, VisionError> {
    draw_png_at_most(img, marks, usize::MAX)
}

/// As [`draw_png`], scaled down (area interpolation) to at most `max_width_px` wide: thumbnails.
pub fn draw_png_at_most(
    img: &GreyImage,
    marks: &[Mark],
    max_width_px: usize,
) -> Result<Vec<u8>, VisionError> {
    draw_png_with(img, marks, None, None, max_width_px)
}

/// As [`draw_png_at_most`], the segmentation `mask` (255 = foreground) tinted orange under the marks
/// and a `header` line (the method and level) in the top-left corner.
pub fn draw_png_with(
    img: &GreyImage,
    marks: &[Mark],
    mask: Option<&GreyImage>,
    header: Option<&str>,
    max_width_px: usize,
) -> Result<Vec<u8>, VisionError> {
    let grey = img.as_mat()?;
    let mut bgr = Mat::default();
    imgproc::cvt_color_def(&grey, &mut bgr, imgproc::COLOR_GRAY2BGR).map_err(backend)?;
    if let Some(mask) = mask.filter(|m| m.width == img.width && m.height == img.height) {
        tint(&mut bgr, mask)?;
    }
    if let Some(text) = header {
        for (colour, thickness) in [(Scalar::all(0.0), 3), (Scalar::all(255.0), 1)] {
            imgproc::put_text(
                &mut bgr,
                text,
                Point::new(8, 20),
                imgproc::FONT_HERSHEY_SIMPLEX,
                0.55,
                colour,
                thickness,
                imgproc::LINE_AA,
                false,
            )
            .map_err(backend)?;
        }
    }
    for m in marks {
        draw_mark(&mut bgr, m)?;
    }
    if img.width > max_width_px.max(1) {
        let f = max_width_px.max(1) as f64 / img.width as f64;
        let mut small = Mat::default();
        imgproc::resize(
            &bgr,
            &mut small,
            opencv::core::Size::new(0, 0),
            f,
            f,
            imgproc::INTER_AREA,
        )
        .map_err(backend)?;
        bgr = small;
    }
    let mut out = Vector::<u8>::new();
    opencv::imgcodecs::imencode(".png", &bgr, &mut out, &Vector::new()).map_err(backend)?;
    Ok(out.as_slice().to_vec())
}

/// Tints the foreground of `mask` (the image's size) 35 % orange.
fn tint(bgr: &mut Mat, mask: &GreyImage) -> Result<(), VisionError> {
    let mut tinted = Mat::default();
    let orange = Mat::new_rows_cols_with_default(
        mask.height as i32,
        mask.width as i32,
        opencv::core::CV_8UC3,
        Scalar::new(0.0, 140.0, 255.0, 0.0),
    )
    .map_err(backend)?;
    opencv::core::add_weighted_def(&*bgr, 0.65, &orange, 0.35, 0.0, &mut tinted).map_err(backend)?;
    tinted.copy_to_masked(bgr, &mask.as_mat()?).map_err(backend)?;
    Ok(())
}

/// One mark: its contour (green when recognised, red when not), centroid, axis arrow and label.
fn draw_mark(bgr: &mut Mat, m: &Mark) -> Result<(), VisionError> {
    let color = if m.ok {
        Scalar::new(0.0, 220.0, 0.0, 0.0)
    } else {
        Scalar::new(0.0, 0.0, 255.0, 0.0)
    };
    let pts: Vector<Point> = m
        .contour_px
        .iter()
        .map(|p| Point::new(p[0].round() as i32, p[1].round() as i32))
        .collect();
    let mut cs: Vector<Vector<Point>> = Vector::new();
    cs.push(pts);
    imgproc::polylines(bgr, &cs, true, color, 1, imgproc::LINE_8, 0).map_err(backend)?;
    let c = Point::new(m.centroid_px[0].round() as i32, m.centroid_px[1].round() as i32);
    imgproc::circle(
        bgr,
        c,
        3,
        Scalar::new(255.0, 0.0, 0.0, 0.0),
        -1,
        imgproc::LINE_8,
        0,
    )
    .map_err(backend)?;
    if let Some((a, len)) = m.axis {
        let e = Point::new(
            (m.centroid_px[0] + len * a.cos()).round() as i32,
            (m.centroid_px[1] + len * a.sin()).round() as i32,
        );
        imgproc::arrowed_line(
            bgr,
            c,
            e,
            Scalar::new(0.0, 200.0, 255.0, 0.0),
            2,
            imgproc::LINE_8,
            0,
            0.2,
        )
        .map_err(backend)?;
    }
    imgproc::put_text(
        bgr,
        &m.label,
        Point::new(c.x + 6, c.y - 6),
        imgproc::FONT_HERSHEY_SIMPLEX,
        0.45,
        color,
        1,
        imgproc::LINE_8,
        false,
    )
    .map_err(backend)?;
    Ok(())
}
