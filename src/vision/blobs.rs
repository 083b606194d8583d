//! Connected components and per-blob features on binary masks (255 = on).
//!
//! Pixel coordinates: x = column, y = row, pixel centres at integers (OpenCV). Moments are binary sums
//! Σ xᵃ yᵇ over on-pixels (Niku Eq. 11.24) in these coordinates; angles are measured in the image from
//! +x toward +y (clockwise on screen, since y points down).

use super::{backend, GreyImage, VisionError};
use opencv::core::{Mat, Point, Vector};
use opencv::imgproc;
use opencv::prelude::*;

pub use crate::geometry::moments::Moments;

/// Features of one blob.
#[derive(Debug, Clone, PartialEq)]
pub struct Blob {
    /// Component label (1-based, in OpenCV's raster order).
    pub label: u32,
    pub area_px: f64,
    pub centroid_px: [f64; 2],
    /// [x, y, width, height] in pixels.
    pub bbox_px: [u32; 4],
    pub moments: Moments,
    pub hu: [f64; 7],
    /// Major-axis direction in the image (rad, from +x toward +y), with the 180° ambiguity resolved
    /// by the third moment (+x′ toward the heavier tail) unless `orientation_ambiguous`.
    pub orientation_rad: f64,
    pub orientation_ambiguous: bool,
    /// √(1 − λ₂/λ₁) of the second-moment ellipse.
    pub eccentricity: f64,
    /// Contour length of the outer boundary (px).
    pub perimeter_px: f64,
    /// Minimum-area rectangle: width ≤ length (px) and its angle (rad).
    pub min_rect_width_px: f64,
    pub min_rect_length_px: f64,
    pub min_rect_angle_rad: f64,
    /// width / length of the minimum-area rectangle (the book's minimum aspect ratio).
    pub min_aspect_ratio: f64,
    /// Thinness P²/A (Eq. 11.21) and diameter/A (Eq. 11.22, diameter = longest rectangle diagonal).
    pub thinness_p2_a: f64,
    pub thinness_d_a: f64,
    pub holes: u32,
    /// Outer boundary through boundary-pixel centres (x, y px), counter-clockwise on screen, and the
    /// hole boundaries; not serialised.
    pub outer_contour_px: Vec<[f64; 2]>,
    pub hole_contours_px: Vec<Vec<[f64; 2]>>,
    /// Whether the blob touches the image border (its features are then partial).
    pub touches_border: bool,
}

/// Labels a mask (255 on) with 4- or 8-connectivity and measures every blob with at least
/// `min_area_px` pixels. Sorted by area (largest first), then centroid x, then y.
/// The bounding box (x0, y0, width, height) of a mask's non-zero pixels; None when there are none.
pub fn foreground_box(mask: &GreyImage) -> Option<(usize, usize, usize, usize)> {
    let w = mask.width;
    let (mut y0, mut y1, mut x0, mut x1) = (usize::MAX, 0, usize::MAX, 0);
    for (y, row) in mask.data.chunks_exact(w.max(1)).enumerate() {
        // An OR over the row vectorises; only rows with something in them are searched.
        if row.iter().fold(0u8, |a, &b| a | b) == 0 {
            continue;
        }
        let first = row.iter().position(|&v| v != 0).unwrap_or(0);
        let last = row.iter().rposition(|&v| v != 0).unwrap_or(0);
        y0 = y0.min(y);
        y1 = y;
        x0 = x0.min(first);
        x1 = x1.max(last);
    }
    (y0 != usize::MAX).then(|| (x0, y0, x1 - x0 + 1, y1 - y0 + 1))
}

/// Connected components of one mask beyond which the frame is texture or noise, not parts: labelling
/// stays linear, but every component is a loop iteration and a real scene has tens.
pub const MAX_COMPONENTS: i32 = 20_000;
/// Holes of one blob beyond which it is texture (a one-pixel checkerboard is one blob with a hole per
/// dark pixel): beyond, its holes are counted but not kept, so no work downstream scales with them.
pub const MAX_HOLES: usize = 256;

/// The fraction of horizontally or vertically adjacent pixel pairs that differ in the mask: about
/// perimeter / area of the foreground, 0.001–0.02 for parts on a table, 0.5 for noise, 1 for a
/// one-pixel checkerboard. Linear in the image, no allocation.
pub fn edge_density(mask: &GreyImage) -> f64 {
    let (w, h) = (mask.width, mask.height);
    if w < 2 || h < 2 || mask.data.len() != w * h {
        return 0.0;
    }
    let d = &mask.data;
    // Pairs that differ, counted as a sum of 0/1 bytes (which the compiler vectorises; a
    // `filter().count()` over the same pairs took 0.8 ms a 1280×720 mask).
    let differ =
        |a: &[u8], b: &[u8]| -> u64 { a.iter().zip(b).map(|(x, y)| u32::from(x != y)).sum::<u32>() as u64 };
    let mut changes = 0u64;
    for y in 0..h {
        let row = &d[y * w..(y + 1) * w];
        changes += differ(&row[..w - 1], &row[1..]);
        if y + 1 < h {
            changes += differ(row, &d[(y + 1) * w..(y + 2) * w]);
        }
    }
    changes as f64 / ((w - 1) * h + w * (h - 1)) as f64
}

pub fn find_blobs(mask: &GreyImage, eight: bool, min_area_px: u32) -> Result<Vec<Blob>, VisionError> {
    find_blobs_ignoring_holes(mask, eight, min_area_px, 0.0)
}

/// As [`find_blobs`], with holes enclosing less than `min_hole_area_px` (the area inside the hole's
/// contour, px²) taken for noise: neither traced nor counted, so the plane measurement fills them.
pub fn find_blobs_ignoring_holes(
    mask: &GreyImage,
    eight: bool,
    min_area_px: u32,
    min_hole_area_px: f64,
) -> Result<Vec<Blob>, VisionError> {
    if mask.width == 0 || mask.height == 0 || mask.data.len() != mask.width * mask.height {
        return Err(VisionError::BadArgument(
            "mask size does not match its data".into(),
        ));
    }
    // Label only the foreground's bounding box: parts cover a small part of a camera image, and the
    // labelling is then several times cheaper. Labels keep their raster order, and every coordinate
    // is shifted back, so the blobs are the same as over the whole mask.
    let Some(window) = foreground_box(mask) else {
        return Ok(Vec::new());
    };
    let labelled = label_window(mask, window, eight)?;
    let lab: &[i32] = labelled.labels.data_typed().map_err(backend)?;
    let (ox, oy) = (labelled.ox, labelled.oy);
    let mut out = Vec::new();
    for l in 1..labelled.n {
        let g = |k: i32| -> Result<i32, VisionError> {
            labelled.stats.at_2d::<i32>(l, k).copied().map_err(backend)
        };
        let (bx, by, bw, bh, area) = (g(0)? + ox, g(1)? + oy, g(2)?, g(3)?, g(4)?);
        if (area as u32) < min_area_px {
            continue;
        }
        let bbox = [bx, by, bw, bh];
        let (raw, blob_mask) = component_pixels(lab, &labelled, l, bbox);
        out.push(blob_of(mask, l, bbox, raw, &blob_mask, min_hole_area_px)?);
    }
    out.sort_by(|a, b| {
        b.area_px
            .total_cmp(&a.area_px)
            .then(a.centroid_px[0].total_cmp(&b.centroid_px[0]))
            .then(a.centroid_px[1].total_cmp(&b.centroid_px[1]))
    });
    Ok(out)
}

/// A window of a mask labelled by OpenCV: the labels, each component's stats (x, y, width, height,
/// area; in the window), the component count (the background included), the window's origin in the
/// image and its width.
struct Labelled {
    labels: Mat,
    stats: Mat,
    n: i32,
    ox: i32,
    oy: i32,
    rw: usize,
}

/// Labels the window (x, y, width, height) of `mask` with 4- or 8-connectivity; more than
/// [`MAX_COMPONENTS`] components are texture or noise, refused.
fn label_window(
    mask: &GreyImage,
    (ox, oy, rw, rh): (usize, usize, usize, usize),
    eight: bool,
) -> Result<Labelled, VisionError> {
    let full = mask.as_mat()?;
    let src = Mat::roi(
        &full,
        opencv::core::Rect::new(ox as i32, oy as i32, rw as i32, rh as i32),
    )
    .map_err(backend)?;
    let mut labels = Mat::default();
    let mut stats = Mat::default();
    let mut cents = Mat::default();
    let n = imgproc::connected_components_with_stats(
        &src,
        &mut labels,
        &mut stats,
        &mut cents,
        if eight { 8 } else { 4 },
        opencv::core::CV_32S,
    )
    .map_err(backend)?;
    if n > MAX_COMPONENTS {
        return Err(VisionError::Unanalysable(format!(
            "{} connected components in the mask (at most {MAX_COMPONENTS})",
            n - 1
        )));
    }
    Ok(Labelled {
        labels,
        stats,
        n,
        ox: ox as i32,
        oy: oy as i32,
        rw,
    })
}

/// Component `l`'s raw moments Σ xᵃ yᵇ (a + b ≤ 3, image coordinates) and its own mask over its box
/// [x, y, width, height] (image px), from the window's labels `lab`.
fn component_pixels(lab: &[i32], w: &Labelled, l: i32, [bx, by, bw, bh]: [i32; 4]) -> ([f64; 10], Vec<u8>) {
    let (ox, oy, rw) = (w.ox, w.oy, w.rw);
    let mut raw = [0.0f64; 10];
    let mut blob_mask = vec![0u8; (bw * bh) as usize];
    for y in by..by + bh {
        let ry = (y - oy) as usize;
        let row = &lab[ry * rw..(ry + 1) * rw];
        for x in bx..bx + bw {
            if row[(x - ox) as usize] == l {
                let (xf, yf) = (x as f64, y as f64);
                let (x2, y2) = (xf * xf, yf * yf);
                raw[0] += 1.0;
                raw[1] += xf;
                raw[2] += yf;
                raw[3] += x2;
                raw[4] += xf * yf;
                raw[5] += y2;
                raw[6] += x2 * xf;
                raw[7] += x2 * yf;
                raw[8] += xf * y2;
                raw[9] += y2 * yf;
                blob_mask[((y - by) * bw + (x - bx)) as usize] = 255;
            }
        }
    }
    (raw, blob_mask)
}

/// The blob of component `l` (box [x, y, width, height] in `mask`) from its raw moments and its own
/// mask: principal axes, contours, minimum-area rectangle and the shape ratios.
fn blob_of(
    mask: &GreyImage,
    l: i32,
    [bx, by, bw, bh]: [i32; 4],
    raw: [f64; 10],
    blob_mask: &[u8],
    min_hole_area_px: f64,
) -> Result<Blob, VisionError> {
    let m = Moments::from_raw(raw);
    let (_, l1, l2) = m.principal();
    let (_, orientation, _, defined) = crate::geometry::moments::principal_frame(&m);
    let ambiguous = !defined;
    let cf = contour_features(blob_mask, bw, bh, bx, by, min_hole_area_px)?;
    let (perimeter, rect_w, rect_l, rect_a, holes) = (
        cf.perimeter,
        cf.rect_w,
        cf.rect_l,
        cf.rect_angle,
        cf.hole_count as u32,
    );
    let diameter = rect_w.hypot(rect_l);
    Ok(Blob {
        label: l as u32,
        area_px: m.m00,
        centroid_px: [m.m10 / m.m00, m.m01 / m.m00],
        bbox_px: [bx as u32, by as u32, bw as u32, bh as u32],
        hu: m.hu(),
        orientation_rad: orientation,
        orientation_ambiguous: ambiguous,
        eccentricity: if l1 > 0.0 {
            (1.0 - l2 / l1).max(0.0).sqrt()
        } else {
            0.0
        },
        perimeter_px: perimeter,
        min_rect_width_px: rect_w,
        min_rect_length_px: rect_l,
        min_rect_angle_rad: rect_a,
        min_aspect_ratio: if rect_l > 0.0 { rect_w / rect_l } else { 1.0 },
        thinness_p2_a: perimeter * perimeter / m.m00,
        thinness_d_a: diameter / m.m00,
        holes,
        outer_contour_px: cf.outer,
        hole_contours_px: cf.holes,
        touches_border: bx == 0 || by == 0 || bx + bw >= mask.width as i32 || by + bh >= mask.height as i32,
        moments: m,
    })
}

struct ContourFeatures {
    perimeter: f64,
    rect_w: f64,
    rect_l: f64,
    rect_angle: f64,
    outer: Vec<[f64; 2]>,
    holes: Vec<Vec<[f64; 2]>>,
    /// Every hole, traced or not.
    hole_count: usize,
}

fn to_points(c: &Vector<Point>) -> Vec<[f64; 2]> {
    c.iter().map(|p| [p.x as f64, p.y as f64]).collect()
}

/// Perimeter, minimum-area rectangle (width ≤ length, angle) and the contours, from the blob's own mask.
fn contour_features(
    blob: &[u8],
    w: i32,
    h: i32,
    ox: i32,
    oy: i32,
    min_hole_area_px: f64,
) -> Result<ContourFeatures, VisionError> {
    let (contours, hierarchy) = trace_contours(blob, w, h, ox, oy)?;
    let Boundaries {
        outer,
        holes,
        hole_count,
    } = outer_and_holes(&contours, &hierarchy, min_hole_area_px)?;
    let Some(o) = outer else {
        return Ok(ContourFeatures {
            perimeter: 0.0,
            rect_w: 0.0,
            rect_l: 0.0,
            rect_angle: 0.0,
            outer: vec![],
            holes,
            hole_count,
        });
    };
    let c = contours.get(o).map_err(backend)?;
    let perimeter = imgproc::arc_length(&c, true).map_err(backend)?;
    let rr = imgproc::min_area_rect(&c).map_err(backend)?;
    // The contour runs through pixel centres: the rectangle of the pixel areas is one pixel larger.
    let (a, b) = (rr.size.width as f64 + 1.0, rr.size.height as f64 + 1.0);
    let mut angle = (rr.angle as f64).to_radians();
    let (wd, ln) = if a <= b {
        angle += std::f64::consts::FRAC_PI_2;
        (a, b)
    } else {
        (b, a)
    };
    Ok(ContourFeatures {
        perimeter,
        rect_w: wd,
        rect_l: ln,
        rect_angle: crate::geometry::frames::wrap_pi(angle),
        outer: to_points(&c),
        holes,
        hole_count,
    })
}

/// Contours of a `w`×`h` blob mask (OpenCV's two-level hierarchy, every point), in image coordinates
/// (the mask's origin at (`ox`, `oy`)).
fn trace_contours(
    blob: &[u8],
    w: i32,
    h: i32,
    ox: i32,
    oy: i32,
) -> Result<(Vector<Vector<Point>>, Vector<opencv::core::Vec4i>), VisionError> {
    // Pad by one pixel so contours never touch the ROI edge.
    let (pw, ph) = (w + 2, h + 2);
    let mut padded = vec![0u8; (pw * ph) as usize];
    for y in 0..h {
        let src = &blob[(y * w) as usize..((y + 1) * w) as usize];
        padded[((y + 1) * pw + 1) as usize..((y + 1) * pw + 1 + w) as usize].copy_from_slice(src);
    }
    let m = Mat::new_rows_cols_with_data(ph, pw, &padded).map_err(backend)?;
    let mut contours: Vector<Vector<Point>> = Vector::new();
    let mut hierarchy: Vector<opencv::core::Vec4i> = Vector::new();
    imgproc::find_contours_with_hierarchy(
        &m,
        &mut contours,
        &mut hierarchy,
        imgproc::RETR_CCOMP,
        imgproc::CHAIN_APPROX_NONE,
        Point::new(ox - 1, oy - 1),
    )
    .map_err(backend)?;
    Ok((contours, hierarchy))
}

/// A blob's boundaries among its traced contours: the outer one's index, the holes kept (traced) and
/// how many holes there are (traced or not).
struct Boundaries {
    outer: Option<usize>,
    holes: Vec<Vec<[f64; 2]>>,
    hole_count: usize,
}

/// The outer contour (its index: the longest top-level one) and the holes at least
/// `min_hole_area_px` in area: traced unless there are more than [`MAX_HOLES`], counted always.
fn outer_and_holes(
    contours: &Vector<Vector<Point>>,
    hierarchy: &Vector<opencv::core::Vec4i>,
    min_hole_area_px: f64,
) -> Result<Boundaries, VisionError> {
    // A blob with more holes than any part (texture, a sieve): its holes are counted, not traced into
    // the blob, so it costs no more than its outline (and is then recognised as nothing).
    let trace_holes = hierarchy.len() <= MAX_HOLES + 1;
    let mut hole_count = 0usize;
    let mut outer: Option<usize> = None;
    let mut holes = Vec::new();
    for (i, hrow) in hierarchy.iter().enumerate() {
        if hrow[3] < 0 {
            // Top level: the outer boundary (the largest if several, which 8-connected labels avoid).
            let better = match outer {
                None => true,
                Some(o) => contours.get(i).map_err(backend)?.len() > contours.get(o).map_err(backend)?.len(),
            };
            if better {
                outer = Some(i);
            }
        } else {
            if min_hole_area_px > 0.0 {
                let c = contours.get(i).map_err(backend)?;
                if imgproc::contour_area(&c, false).map_err(backend)? < min_hole_area_px {
                    continue;
                }
            }
            hole_count += 1;
            if trace_holes {
                holes.push(to_points(&contours.get(i).map_err(backend)?));
            }
        }
    }
    Ok(Boundaries {
        outer,
        holes,
        hole_count,
    })
}

/// Splits a blob that is touching parts into `k` pieces (distance transform + watershed): the seeds
/// are the `k` most persistent maxima of the blob's distance transform (see [`Splitter::new`]);
/// every blob pixel then goes to the seed a flood running down the distance transform reaches it
/// from first. None when the blob has fewer than `k` persistent maxima (a convex union, such as two
/// rectangles side by side, has one core and never splits). The pieces are measured as blobs of their
/// own (labels 0), largest first; `eight` is the connectivity the mask was labelled with.
/// Cost: one distance transform and one sort of the blob's pixels, then one linear flood per k.
pub struct Splitter {
    w: usize,
    h: usize,
    /// Window origin in the image (px).
    ox: i32,
    oy: i32,
    on: Vec<bool>,
    d: Vec<f32>,
    /// Maxima of the distance transform by persistence (largest first): (persistence, pixel).
    lives: Vec<(f32, usize)>,
    eight: bool,
}

impl Splitter {
    /// The distance transform of `blob` and its maxima ranked by persistence (once per blob; then
    /// [`Splitter::pieces`] for each k). None for a blob without a contour or with more holes than
    /// [`MAX_HOLES`] (texture).
    pub fn new(blob: &Blob, eight: bool) -> Result<Option<Splitter>, VisionError> {
        if blob.outer_contour_px.len() < 3 || blob.holes as usize > MAX_HOLES {
            return Ok(None);
        }
        // Touching parts leave a notch where they meet: a nearly convex blob (two rectangles side
        // by side, a tag's square) has one core, so it is not worth a distance transform.
        if solidity(&blob.outer_contour_px)? > MAX_SPLIT_SOLIDITY {
            return Ok(None);
        }
        let (local, ox, oy) = redraw(blob)?;
        let mut dist = Mat::default();
        imgproc::distance_transform(&local, &mut dist, imgproc::DIST_L2, 5, opencv::core::CV_32F)
            .map_err(backend)?;
        let on: Vec<bool> = local
            .data_bytes()
            .map_err(backend)?
            .iter()
            .map(|&v| v != 0)
            .collect();
        let d: Vec<f32> = dist.data_typed::<f32>().map_err(backend)?.to_vec();
        let (w, h) = (local.cols() as usize, local.rows() as usize);
        let max = d.iter().copied().fold(0.0f32, f32::max);
        if max <= 1.0 {
            return Ok(None);
        }
        let lives = persistent_maxima(&on, &d, w, h);
        Ok(Some(Splitter {
            w,
            h,
            ox,
            oy,
            on,
            d,
            lives,
            eight,
        }))
    }

    /// The blob split into `k` pieces, or None when it has fewer than `k` persistent maxima.
    pub fn pieces(&self, k: usize) -> Result<Option<Vec<Blob>>, VisionError> {
        let (w, h, d, on) = (self.w, self.h, &self.d, &self.on);
        let (ox, oy, eight) = (self.ox, self.oy, self.eight);
        let lives = &self.lives;
        if k < 2 {
            return Ok(None);
        }
        let neighbours = |i: usize| neighbours4(i, w, h);
        // The k-th must stand at least 2 px and a quarter of its own height above where it meets a
        // stronger one: a real part's core, not a bump on a ridge.
        let Some(&(pers, pk)) = lives.get(k - 1) else {
            return Ok(None);
        };
        if pers < 2.0f32.max(0.25 * d[pk]) {
            return Ok(None);
        }
        let mut lab = vec![0i32; w * h];
        for (n, &(_, pk)) in lives.iter().take(k).enumerate() {
            lab[pk] = n as i32 + 1;
        }
        // Flood down the distance transform from the seeds: a bucket queue on d quantised to 1/8 px
        // (linear in the blob; the highest bucket first, within a bucket the last pushed first).
        // Sized from the highest distance of the whole window: the first-ranked maximum is not
        // always it (a window holding several components has one ever-living root each, ranked by
        // index, not by height).
        let key = |i: usize| (d[i].max(0.0) * 8.0) as usize;
        let top_key = d.iter().map(|&v| (v.max(0.0) * 8.0) as usize).max().unwrap_or(0);
        let mut buckets: Vec<Vec<usize>> = vec![Vec::new(); top_key + 1];
        let mut top = 0;
        for (i, _) in lab.iter().enumerate().filter(|(_, &l)| l > 0) {
            buckets[key(i)].push(i);
            top = top.max(key(i));
        }
        loop {
            let Some(i) = buckets[top].pop() else {
                if top == 0 {
                    break;
                }
                top -= 1;
                continue;
            };
            for j in neighbours(i).into_iter().flatten() {
                if on[j] && lab[j] == 0 {
                    lab[j] = lab[i];
                    buckets[key(j)].push(j);
                    top = top.max(key(j));
                }
            }
        }
        let mut pieces = Vec::with_capacity(k);
        for piece in 1..=k as i32 {
            let data = lab.iter().map(|&v| if v == piece { 255 } else { 0 }).collect();
            let mask = GreyImage {
                width: w,
                height: h,
                data,
            };
            let Some(mut b) = find_blobs(&mask, eight, 1)?.into_iter().next() else {
                return Ok(None);
            };
            shift(&mut b, ox as f64, oy as f64);
            b.label = 0;
            b.touches_border = false;
            pieces.push(b);
        }
        pieces.sort_by(|a, b| {
            b.area_px
                .total_cmp(&a.area_px)
                .then(a.centroid_px[0].total_cmp(&b.centroid_px[0]))
                .then(a.centroid_px[1].total_cmp(&b.centroid_px[1]))
        });
        Ok(Some(pieces))
    }
}

/// The blob re-drawn from its contours in its box, padded by one pixel of background (holes'
/// interiors background, their boundary pixels the blob's), and the box's origin in the image.
fn redraw(blob: &Blob) -> Result<(Mat, i32, i32), VisionError> {
    let [bx, by, bw, bh] = blob.bbox_px;
    let (pw, ph) = (bw as i32 + 2, bh as i32 + 2);
    let (ox, oy) = (bx as i32 - 1, by as i32 - 1);
    let to_vec = |c: &[[f64; 2]]| -> Vector<Point> {
        c.iter()
            .map(|p| Point::new(p[0].round() as i32 - ox, p[1].round() as i32 - oy))
            .collect()
    };
    let mut local =
        Mat::new_rows_cols_with_default(ph, pw, opencv::core::CV_8UC1, opencv::core::Scalar::all(0.0))
            .map_err(backend)?;
    let mut outer: Vector<Vector<Point>> = Vector::new();
    outer.push(to_vec(&blob.outer_contour_px));
    let draw = |m: &mut Mat, cs: &Vector<Vector<Point>>, v: f64, thickness: i32| {
        imgproc::draw_contours(
            m,
            cs,
            -1,
            opencv::core::Scalar::all(v),
            thickness,
            imgproc::LINE_8,
            &opencv::core::no_array(),
            i32::MAX,
            Point::new(0, 0),
        )
        .map_err(backend)
    };
    draw(&mut local, &outer, 255.0, imgproc::FILLED)?;
    let holes: Vector<Vector<Point>> = blob.hole_contours_px.iter().map(|h| to_vec(h)).collect();
    if !holes.is_empty() {
        // A hole's interior is background; its boundary pixels (on the contour) belong to the blob.
        draw(&mut local, &holes, 0.0, imgproc::FILLED)?;
        draw(&mut local, &holes, 255.0, 1)?;
    }
    Ok((local, ox, oy))
}

/// The maxima of the distance transform `d` over the `w`×`h` pixels `on`, by persistence (largest
/// first; ties: lower pixel index): (persistence, pixel).
///
/// Seeds: the k most persistent maxima of the distance transform. Pixels join in decreasing
/// distance (ties: lower index) with a union-find; where two components meet, the one with the
/// lower peak dies, its persistence its peak minus the meeting distance; the last one lives for
/// ever. A part's core is one persistent maximum; the small bumps along a ridge are not.
fn persistent_maxima(on: &[bool], d: &[f32], w: usize, h: usize) -> Vec<(f32, usize)> {
    use std::cmp::Reverse;
    let neighbours = |i: usize| neighbours4(i, w, h);
    let mut order: Vec<usize> = (0..w * h).filter(|&i| on[i]).collect();
    order.sort_by(|&a, &b| d[b].total_cmp(&d[a]).then(a.cmp(&b)));
    // A component's root is its peak: pixels join in decreasing distance, and the root with the
    // higher peak is the one kept.
    let mut parent: Vec<usize> = (0..w * h).collect();
    let mut done = vec![false; w * h];
    let mut dead: Vec<(f32, usize)> = Vec::new();
    fn root(parent: &mut [usize], mut i: usize) -> usize {
        while parent[i] != i {
            parent[i] = parent[parent[i]];
            i = parent[i];
        }
        i
    }
    for &p in &order {
        done[p] = true;
        for q in neighbours(p).into_iter().flatten() {
            if !done[q] {
                continue;
            }
            let (rp, rq) = (root(&mut parent, p), root(&mut parent, q));
            if rp == rq {
                continue;
            }
            // The higher peak survives (ties: the lower peak index).
            let (keep, die) = if (d[rp], Reverse(rp)) >= (d[rq], Reverse(rq)) {
                (rp, rq)
            } else {
                (rq, rp)
            };
            if die != p {
                dead.push((d[die] - d[p], die));
            }
            parent[die] = keep;
        }
    }
    let mut lives: Vec<(f32, usize)> = Vec::new();
    for &p in &order {
        if root(&mut parent, p) == p {
            lives.push((f32::INFINITY, p));
        }
    }
    lives.extend(dead);
    lives.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
    lives
}

/// The 4-neighbours of pixel `i` of a `w`×`h` raster (None beyond the border).
fn neighbours4(i: usize, w: usize, h: usize) -> [Option<usize>; 4] {
    let (x, y) = (i % w, i / w);
    [
        (x > 0).then(|| i - 1),
        (x + 1 < w).then(|| i + 1),
        (y > 0).then(|| i - w),
        (y + 1 < h).then(|| i + w),
    ]
}

/// Blobs more convex than this (area ÷ convex hull area of the outer contour) are not split: two
/// discs overlapping by a fifth of their diameter are 0.94.
pub const MAX_SPLIT_SOLIDITY: f64 = 0.97;

/// Area of a closed contour ÷ the area of its convex hull (1 for a convex shape).
fn solidity(c: &[[f64; 2]]) -> Result<f64, VisionError> {
    let pts: Vector<opencv::core::Point2f> = c
        .iter()
        .map(|p| opencv::core::Point2f::new(p[0] as f32, p[1] as f32))
        .collect();
    let mut hull: Vector<opencv::core::Point2f> = Vector::new();
    imgproc::convex_hull(&pts, &mut hull, false, true).map_err(backend)?;
    let a = imgproc::contour_area(&pts, false).map_err(backend)?;
    let h = imgproc::contour_area(&hull, false).map_err(backend)?;
    Ok(if h > 0.0 { a / h } else { 1.0 })
}

/// Moves a blob measured in a window whose origin is (`dx`, `dy`) px into image coordinates.
fn shift(b: &mut Blob, dx: f64, dy: f64) {
    let m = &b.moments;
    let n = m.m00;
    let (x, y) = (dx, dy);
    // Raw moments of the shifted points (x′ = x + dx, y′ = y + dy), binomially.
    let raw = [
        n,
        m.m10 + x * n,
        m.m01 + y * n,
        m.m20 + 2.0 * x * m.m10 + x * x * n,
        m.m11 + x * m.m01 + y * m.m10 + x * y * n,
        m.m02 + 2.0 * y * m.m01 + y * y * n,
        m.m30 + 3.0 * x * m.m20 + 3.0 * x * x * m.m10 + x * x * x * n,
        m.m21 + 2.0 * x * m.m11 + x * x * m.m01 + y * m.m20 + 2.0 * x * y * m.m10 + x * x * y * n,
        m.m12 + 2.0 * y * m.m11 + y * y * m.m10 + x * m.m02 + 2.0 * x * y * m.m01 + x * y * y * n,
        m.m03 + 3.0 * y * m.m02 + 3.0 * y * y * m.m01 + y * y * y * n,
    ];
    b.moments = Moments::from_raw(raw);
    b.centroid_px = [b.centroid_px[0] + dx, b.centroid_px[1] + dy];
    b.bbox_px[0] = (b.bbox_px[0] as f64 + dx) as u32;
    b.bbox_px[1] = (b.bbox_px[1] as f64 + dy) as u32;
    for p in b
        .outer_contour_px
        .iter_mut()
        .chain(b.hole_contours_px.iter_mut().flatten())
    {
        p[0] += dx;
        p[1] += dy;
    }
}
