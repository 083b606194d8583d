//! Camera intrinsics from views of a planar target (chessboard, AprilTag grid, circle grids, ChArUco), with the quality
//! checks: per-view errors, outlier rejection with reasons, intrinsic standard deviations, coverage.

use super::board::circle_grid_centres;
pub use super::board::{ArucoDictionary, Board, ARUCO_DICTIONARIES};
use super::corners::refine_corners;
pub use super::corners::ViewPoints;
use crate::geometry::camera::CameraModel;
use crate::vision::{backend, GreyImage, TagFamily, VisionError};
use opencv::calib3d;
use opencv::core::{Mat, Point2f, Point3f, Size, TermCriteria, TermCriteria_Type, Vector};
use opencv::prelude::*;

/// Calibration options (OpenCV flags).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Options {
    pub fix_aspect_ratio: bool,
    pub zero_tangent: bool,
    pub fix_k3: bool,
    pub rational: bool,
    /// Views whose RMS error exceeds this many times the median (default 3) and 1.5 px are rejected.
    pub outlier_factor: Option<f64>,
}

/// A view is only an outlier above this RMS (px): OpenCV's own sample set has a 1.2 px view that its
/// published calibration keeps.
pub const OUTLIER_MIN_PX: f64 = 1.5;

/// One view's outcome.
#[derive(Debug, Clone)]
pub struct ViewReport {
    pub name: String,
    pub points: usize,
    pub rms_px: f64,
}

/// A rejected view and why.
#[derive(Debug, Clone, PartialEq)]
pub struct Rejected {
    pub name: String,
    pub reason: String,
}

/// The calibration result.
#[derive(Debug, Clone)]
pub struct Calibration {
    pub camera: CameraModel,
    pub rms_px: f64,
    pub camera_matrix: [[f64; 3]; 3],
    pub distortion: Vec<f64>,
    /// σ of fx, fy, cx, cy, then the distortion coefficients.
    pub std_dev: Vec<f64>,
    pub per_view: Vec<ViewReport>,
    pub rejected: Vec<Rejected>,
    /// Fraction of an 8×6 grid of image cells that contain at least one corner.
    pub coverage: f64,
    /// Corners per cell of that grid (6 rows of 8, top row first): the coverage as a heat map.
    pub coverage_grid: Vec<Vec<u32>>,
    pub warnings: Vec<String>,
    /// Used views whose corners differ from every other used view's (the same view sent twice
    /// counts once).
    pub distinct_views: usize,
}

/// Two views are the same view when their corners lie within this of each other on average (px).
pub const SAME_VIEW_PX: f64 = 1.0;

fn distinct(views: &[Vec<[f64; 2]>]) -> usize {
    let same = |a: &Vec<[f64; 2]>, b: &Vec<[f64; 2]>| {
        a.len() == b.len()
            && a.iter()
                .zip(b)
                .map(|(p, q)| (p[0] - q[0]).hypot(p[1] - q[1]))
                .sum::<f64>()
                / (a.len().max(1) as f64)
                < SAME_VIEW_PX
    };
    (0..views.len())
        .filter(|&i| !(0..i).any(|j| same(&views[i], &views[j])))
        .count()
}

/// What a calibration must show before it may replace a cell's camera file (a lower RMS alone is not
/// quality: one view sent five times fits itself well).
pub const WRITE_MIN_DISTINCT_VIEWS: usize = 5;
pub const WRITE_MIN_COVERAGE: f64 = 0.25;
/// σ of fx and fy relative to their value, and σ of cx and cy (px).
pub const WRITE_MAX_REL_SIGMA_F: f64 = 0.01;
pub const WRITE_MAX_SIGMA_C_PX: f64 = 5.0;

/// Why a calibration may not replace a camera file, if it may not.
pub fn write_gate(c: &Calibration) -> Result<(), String> {
    if c.distinct_views < WRITE_MIN_DISTINCT_VIEWS {
        return Err(format!(
            "{} distinct view(s); at least {WRITE_MIN_DISTINCT_VIEWS} are needed to replace a calibration",
            c.distinct_views
        ));
    }
    if c.coverage < WRITE_MIN_COVERAGE {
        return Err(format!(
            "corners cover {:.0} % of the image; at least {:.0} % are needed",
            c.coverage * 100.0,
            WRITE_MIN_COVERAGE * 100.0
        ));
    }
    let [fx, fy] = [c.camera_matrix[0][0], c.camera_matrix[1][1]];
    let sd = |i: usize| c.std_dev.get(i).copied().unwrap_or(f64::NAN);
    let rel_f = (sd(0) / fx).max(sd(1) / fy);
    let sig_c = sd(2).max(sd(3));
    if !(rel_f.is_finite() && rel_f <= WRITE_MAX_REL_SIGMA_F) {
        return Err(format!(
            "σ of the focal length is {:.2} % of it (at most {:.0} %)",
            rel_f * 100.0,
            WRITE_MAX_REL_SIGMA_F * 100.0
        ));
    }
    if !(sig_c.is_finite() && sig_c <= WRITE_MAX_SIGMA_C_PX) {
        return Err(format!(
            "σ of the principal point is {sig_c:.2} px (at most {WRITE_MAX_SIGMA_C_PX} px)"
        ));
    }
    Ok(())
}

/// Errors of calibration.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CalibError {
    #[error("only {found} usable view(s); at least {needed} are needed")]
    TooFewViews {
        found: usize,
        needed: usize,
        /// The views rejected on the way, with their reasons.
        rejected: Vec<Rejected>,
    },
    #[error(transparent)]
    Vision(#[from] VisionError),
    #[error("bad board: {0}")]
    BadBoard(String),
    #[error(transparent)]
    Budget(#[from] crate::deadline::Exceeded),
}

impl CalibError {
    pub fn code(&self) -> crate::error::ErrorCode {
        match self {
            CalibError::TooFewViews { .. } => crate::error::ErrorCode::TooFewViews,
            CalibError::Vision(e) => e.code(),
            CalibError::BadBoard(_) => crate::error::ErrorCode::BadInput,
            CalibError::Budget(e) => e.code(),
        }
    }
}

/// (name, object points, image points) of a used view.
type UsedView = (String, Vec<[f64; 3]>, Vec<[f64; 2]>);

/// Board points (object, image) found in one view, or the reason none were.
pub fn find_points(img: &GreyImage, board: &Board) -> Result<Result<ViewPoints, String>, VisionError> {
    match board {
        Board::Chessboard { cols, rows, square_m } => chessboard_points(img, *cols, *rows, *square_m),
        Board::CircleGrid {
            cols,
            rows,
            spacing_m,
            asymmetric,
        } => circle_grid_points(img, *cols, *rows, *spacing_m, *asymmetric),
        Board::Charuco { .. } => super::charuco::find_points(img, board),
        Board::AprilGrid {
            cols,
            rows,
            tag_size_m,
            pitch_m,
            family,
        } => april_grid_points(img, (*cols, *rows), *tag_size_m, *pitch_m, *family),
    }
}

/// A chessboard's inner corners (sub-pixel, 11 px window) and their board positions.
fn chessboard_points(
    img: &GreyImage,
    cols: u32,
    rows: u32,
    square_m: f64,
) -> Result<Result<ViewPoints, String>, VisionError> {
    let mat = img.as_mat()?;
    let mut corners: Vector<Point2f> = Vector::new();
    let size = Size::new(cols as i32, rows as i32);
    let ok = calib3d::find_chessboard_corners(
        &mat,
        size,
        &mut corners,
        calib3d::CALIB_CB_ADAPTIVE_THRESH | calib3d::CALIB_CB_NORMALIZE_IMAGE | calib3d::CALIB_CB_FAST_CHECK,
    )
    .map_err(backend)?;
    if !ok {
        return Ok(Err(format!("chessboard {cols}×{rows} not found")));
    }
    refine_corners(&mat, &mut corners, 11, 30)?;
    let obj: Vec<[f64; 3]> = (0..rows)
        .flat_map(|r| (0..cols).map(move |c| [c as f64 * square_m, r as f64 * square_m, 0.0]))
        .collect();
    let pts: Vec<[f64; 2]> = corners.iter().map(|p| [p.x as f64, p.y as f64]).collect();
    Ok(Ok((obj, pts)))
}

/// A circle grid's centres in the image, in the board's order, and on the board
/// ([`circle_grid_centres`]); refused when mirrored beyond repair or out of order.
fn circle_grid_points(
    img: &GreyImage,
    cols: u32,
    rows: u32,
    spacing_m: f64,
    asymmetric: bool,
) -> Result<Result<ViewPoints, String>, VisionError> {
    let Some(found) = detect_circle_grid(img, cols, rows, asymmetric)? else {
        return Ok(Err(format!(
            "{} circle grid {cols}×{rows} not found",
            if asymmetric { "asymmetric" } else { "symmetric" }
        )));
    };
    let pts = match unmirror_rows(found, cols as usize, rows as usize, asymmetric) {
        Ok(pts) => pts,
        Err(why) => return Ok(Err(why)),
    };
    let obj: Vec<[f64; 3]> = circle_grid_centres(cols, rows, spacing_m, asymmetric)
        .into_iter()
        .map(|[x, y]| [x, y, 0.0])
        .collect();
    if let Some(why) = grid_order_inconsistent(&obj, &pts)? {
        return Ok(Err(why));
    }
    Ok(Ok((obj, pts)))
}

/// The grid's `cols × rows` centres as OpenCV's `findCirclesGrid` orders them (the grid search, then
/// clustering); None unless every one is found.
fn detect_circle_grid(
    img: &GreyImage,
    cols: u32,
    rows: u32,
    asymmetric: bool,
) -> Result<Option<Vec<[f64; 2]>>, VisionError> {
    let mat = img.as_mat()?;
    let mut centers: Vector<Point2f> = Vector::new();
    let size = Size::new(cols as i32, rows as i32);
    let flags = if asymmetric {
        calib3d::CALIB_CB_ASYMMETRIC_GRID
    } else {
        calib3d::CALIB_CB_SYMMETRIC_GRID
    };
    // Blobs up to the largest a whole grid in this image can show (OpenCV's default caps the
    // area at 5000 px; a cap far above the circles' size was measured to make the grid
    // search fail on views it otherwise finds).
    let mut params = opencv::features2d::SimpleBlobDetector_Params::default().map_err(backend)?;
    params.max_area = ((img.width * img.height) as f32 / (cols * rows) as f32).max(params.max_area);
    let detector: opencv::core::Ptr<opencv::features2d::Feature2D> =
        opencv::features2d::SimpleBlobDetector::create(params)
            .map_err(backend)?
            .into();
    // The grid search first; clustering (better with clutter, worse under perspective) second.
    let ok = calib3d::find_circles_grid(&mat, size, &mut centers, flags, Some(&detector)).map_err(backend)?
        || calib3d::find_circles_grid(
            &mat,
            size,
            &mut centers,
            flags | calib3d::CALIB_CB_CLUSTERING,
            Some(&detector),
        )
        .map_err(backend)?;
    if !ok || centers.len() != (cols * rows) as usize {
        return Ok(None);
    }
    Ok(Some(centers.iter().map(|p| [p.x as f64, p.y as f64]).collect()))
}

/// The `c × r` centres with their rows in the board's handedness, or why they cannot be.
fn unmirror_rows(pts: Vec<[f64; 2]>, c: usize, r: usize, asymmetric: bool) -> Result<Vec<[f64; 2]>, String> {
    // A grid's order is fixed only up to its symmetry, and OpenCV sometimes returns the
    // mirror image (rows run the other way), which no rigid board pose explains. A board
    // seen from the front has its rows (+x) and columns (+y, down) in the image's own
    // handedness; where they are not, take the rows in reverse (a mirror back; for an
    // asymmetric grid only when that keeps the stagger, i.e. an odd row count).
    let u = [pts[c - 1][0] - pts[0][0], pts[c - 1][1] - pts[0][1]];
    let v = [pts[(r - 1) * c][0] - pts[0][0], pts[(r - 1) * c][1] - pts[0][1]];
    if u[0] * v[1] - u[1] * v[0] < 0.0 {
        if asymmetric && r.is_multiple_of(2) {
            return Err("circle grid seen mirrored (an even row count cannot be re-ordered)".into());
        }
        return Ok(pts.chunks(c).rev().flatten().copied().collect());
    }
    Ok(pts)
}

/// The corners of an AprilTag grid's tags (ids below `cols × rows`) and their board positions; at
/// least 16 corners are needed.
fn april_grid_points(
    img: &GreyImage,
    (cols, rows): (u32, u32),
    tag_size_m: f64,
    pitch_m: f64,
    family: TagFamily,
) -> Result<Result<ViewPoints, String>, VisionError> {
    let mut det = crate::vision::TagDetector::new(&crate::vision::DetectorConfig {
        family,
        ..Default::default()
    })?;
    let dets = det.detect(img)?;
    let (mut obj, mut pts) = (Vec::new(), Vec::new());
    for d in dets {
        if d.id as u32 >= cols * rows {
            continue;
        }
        let (r, c) = ((d.id as u32 / cols) as f64, (d.id as u32 % cols) as f64);
        // Board axes: x right, y down the rows; the tag's own y is up, so flip.
        for (k, o) in crate::vision::tags::tag_corners(tag_size_m).iter().enumerate() {
            obj.push([c * pitch_m + o.x, r * pitch_m - o.y, 0.0]);
            pts.push(d.corners_px[k]);
        }
    }
    if pts.len() < 16 {
        return Ok(Err(format!("only {} tag corners of the grid found", pts.len())));
    }
    Ok(Ok((obj, pts)))
}

/// A detected grid must be the board seen through a lens: the homography from board to image
/// explains every point to a fraction of the point spacing (a lens bends the grid by far less than
/// that across neighbours; a mis-ordered grid misses by a whole spacing). Returns why not, if not.
fn grid_order_inconsistent(obj: &[[f64; 3]], pts: &[[f64; 2]]) -> Result<Option<String>, VisionError> {
    let src: Vector<opencv::core::Point2d> = obj
        .iter()
        .map(|o| opencv::core::Point2d::new(o[0], o[1]))
        .collect();
    let dst: Vector<opencv::core::Point2d> = pts
        .iter()
        .map(|p| opencv::core::Point2d::new(p[0], p[1]))
        .collect();
    let h = calib3d::find_homography(&src, &dst, &mut opencv::core::no_array(), 0, 3.0).map_err(backend)?;
    if h.empty() {
        return Ok(Some("circle grid points fit no homography".into()));
    }
    let m = |r: i32, c: i32| h.at_2d::<f64>(r, c).copied().unwrap_or(f64::NAN);
    let spacing = pts
        .windows(2)
        .map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]))
        .fold(f64::INFINITY, f64::min);
    let mut worst: f64 = 0.0;
    for (o, p) in obj.iter().zip(pts) {
        let w = m(2, 0) * o[0] + m(2, 1) * o[1] + m(2, 2);
        let x = (m(0, 0) * o[0] + m(0, 1) * o[1] + m(0, 2)) / w;
        let y = (m(1, 0) * o[0] + m(1, 1) * o[1] + m(1, 2)) / w;
        worst = worst.max((x - p[0]).hypot(y - p[1]));
    }
    let fits = worst <= 0.25 * spacing; // false for NaN too
    Ok((!fits).then(|| {
        format!("circle grid found out of order (a point {worst:.1} px from the board's homography, spacing {spacing:.1} px)")
    }))
}

/// Columns and rows of the coverage grid over the image.
pub const COVERAGE_GRID: (usize, usize) = (8, 6);

/// Corners of the used views in each cell of the [`COVERAGE_GRID`] (rows top to bottom, columns
/// left to right).
fn coverage_grid(points: &[Vec<[f64; 2]>], w: usize, h: usize) -> Vec<Vec<u32>> {
    let (cols, rows) = COVERAGE_GRID;
    let mut cells = vec![vec![0u32; cols]; rows];
    for p in points.iter().flatten() {
        let cx = ((p[0] / w as f64) * cols as f64).clamp(0.0, cols as f64 - 1e-3) as usize;
        let cy = ((p[1] / h as f64) * rows as f64).clamp(0.0, rows as f64 - 1e-3) as usize;
        cells[cy][cx] += 1;
    }
    cells
}

/// The fraction of grid cells holding at least one corner.
fn coverage(grid: &[Vec<u32>]) -> f64 {
    let all = grid.iter().flatten().count().max(1);
    grid.iter().flatten().filter(|c| **c > 0).count() as f64 / all as f64
}

/// Most views one solve takes: OpenCV's calibration is cubic in the view count (measured in the
/// test profile: 20 views 1.2 s, 40 views 2.0 s, 60 views 3.8 s, 200 views over 9 minutes), and 40
/// well-spread views determine the intrinsics as well as any number. Beyond it, the most diverse
/// board poses are kept ([`most_diverse`]) and the others listed as not needed.
pub const MAX_SOLVED_VIEWS: usize = 40;

/// Where a view puts the board: the image positions of its four extreme detected board points (by
/// x + y and x − y on the board), over the image size — position, scale, rotation and tilt in 8
/// numbers.
fn pose_signature(v: &UsedView, size: (usize, usize)) -> [f64; 8] {
    let (w, h) = (size.0.max(1) as f64, size.1.max(1) as f64);
    let pick = |key: &dyn Fn(&[f64; 3]) -> f64| {
        let mut best = 0;
        for (i, o) in v.1.iter().enumerate() {
            if key(o) > key(&v.1[best]) {
                best = i;
            }
        }
        v.2.get(best).copied().unwrap_or([0.0, 0.0])
    };
    let a = pick(&|o| o[0] + o[1]);
    let b = pick(&|o| -(o[0] + o[1]));
    let c = pick(&|o| o[0] - o[1]);
    let d = pick(&|o| o[1] - o[0]);
    [
        a[0] / w,
        a[1] / h,
        b[0] / w,
        b[1] / h,
        c[0] / w,
        c[1] / h,
        d[0] / w,
        d[1] / h,
    ]
}

/// Splits views into the `n` most diverse (farthest-point sampling on [`pose_signature`], from the
/// view whose board spans the most image; ties to the earlier view) and the rest, both in input
/// order.
fn most_diverse(views: Vec<UsedView>, size: (usize, usize), n: usize) -> (Vec<UsedView>, Vec<UsedView>) {
    let sig: Vec<[f64; 8]> = views.iter().map(|v| pose_signature(v, size)).collect();
    let dist = |a: &[f64; 8], b: &[f64; 8]| a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>();
    let span = |s: &[f64; 8]| (s[0] - s[2]).powi(2) + (s[1] - s[3]).powi(2);
    let mut first = 0;
    for i in 1..sig.len() {
        if span(&sig[i]) > span(&sig[first]) {
            first = i;
        }
    }
    let mut chosen = vec![false; views.len()];
    let mut nearest = vec![f64::INFINITY; views.len()];
    let mut next = first;
    for _ in 0..n.min(views.len()) {
        chosen[next] = true;
        for i in 0..sig.len() {
            nearest[i] = nearest[i].min(dist(&sig[i], &sig[next]));
        }
        let mut best: Option<usize> = None;
        for i in 0..sig.len() {
            if !chosen[i] && best.is_none_or(|b| nearest[i] > nearest[b]) {
                best = Some(i);
            }
        }
        match best {
            Some(b) => next = b,
            None => break,
        }
    }
    let (mut keep, mut rest) = (Vec::new(), Vec::new());
    for (v, c) in views.into_iter().zip(chosen) {
        if c {
            keep.push(v);
        } else {
            rest.push(v);
        }
    }
    (keep, rest)
}

/// Views smaller than this on either side are rejected (no board fits; OpenCV's detectors assert).
pub const MIN_VIEW_SIDE_PX: usize = 32;

/// The image size of a calibration: the most common among the views (ties: the larger area, then
/// the first seen). Views of any other size are rejected with the reason.
fn view_size(views: &[(String, GreyImage)]) -> Option<(usize, usize)> {
    let mut counts: Vec<((usize, usize), usize)> = Vec::new();
    for (_, v) in views {
        let s = (v.width, v.height);
        match counts.iter_mut().find(|c| c.0 == s) {
            Some(c) => c.1 += 1,
            None => counts.push((s, 1)),
        }
    }
    let mut best: Option<((usize, usize), usize)> = None;
    for c in counts {
        let better = match best {
            None => true,
            Some(b) => c.1 > b.1 || (c.1 == b.1 && c.0 .0 * c.0 .1 > b.0 .0 * b.0 .1),
        };
        if better {
            best = Some(c);
        }
    }
    best.map(|b| b.0)
}

/// Calibrates from named views. Views of another size than the most common, too small, or where the board is not found are rejected with the reason; then
/// outlier views (see [`Options::outlier_factor`]) are rejected and the calibration repeated.
pub fn calibrate(
    views: &[(String, GreyImage)],
    board: &Board,
    opts: &Options,
) -> Result<Calibration, CalibError> {
    let size = view_size(views).ok_or(CalibError::TooFewViews {
        found: 0,
        needed: 3,
        rejected: Vec::new(),
    })?;
    let (mut used, mut rejected) = board_views(views, board, size)?;
    if used.len() > MAX_SOLVED_VIEWS {
        let (keep, rest) = most_diverse(used, size, MAX_SOLVED_VIEWS);
        used = keep;
        rejected.extend(rest.into_iter().map(|u| Rejected {
            name: u.0,
            reason: format!(
                "not needed: the {MAX_SOLVED_VIEWS} most diverse board poses were solved (the solve is cubic in the view count)"
            ),
        }));
    }
    let flags = solve_flags(opts);
    let factor = opts.outlier_factor.unwrap_or(3.0);
    loop {
        crate::deadline::check("calibration")?;
        if used.len() < 3 {
            return Err(CalibError::TooFewViews {
                found: used.len(),
                needed: 3,
                rejected: rejected.clone(),
            });
        }
        let solved = solve(&used, size, flags)?;
        if let Some((i, reason)) = outlier(&solved.per_view, factor) {
            rejected.push(Rejected {
                name: used[i].0.clone(),
                reason,
            });
            used.remove(i);
            continue;
        }
        return report(&solved, used, rejected, size, opts);
    }
}

/// The views of the calibration's `size` that show the board, and the others with the reason.
fn board_views(
    views: &[(String, GreyImage)],
    board: &Board,
    size: (usize, usize),
) -> Result<(Vec<UsedView>, Vec<Rejected>), CalibError> {
    let mut rejected = Vec::new();
    let mut used: Vec<UsedView> = Vec::new();
    for (name, img) in views {
        crate::deadline::check("board detection")?;
        let reject = |reason: String| Rejected {
            name: name.clone(),
            reason,
        };
        if (img.width, img.height) != size {
            rejected.push(reject(format!(
                "{}×{}, the other views are {}×{}",
                img.width, img.height, size.0, size.1
            )));
            continue;
        }
        if img.width.min(img.height) < MIN_VIEW_SIDE_PX {
            rejected.push(reject(format!(
                "{}×{} is too small to show a board (at least {MIN_VIEW_SIDE_PX} px a side)",
                img.width, img.height
            )));
            continue;
        }
        match find_points(img, board) {
            Ok(Ok((o, p))) => used.push((name.clone(), o, p)),
            Ok(Err(reason)) => rejected.push(reject(reason)),
            // The detector failing on one view (an OpenCV exception) rejects that view only.
            Err(e) => rejected.push(reject(format!("board detection failed: {e}"))),
        }
    }
    Ok((used, rejected))
}

/// OpenCV's calibration flags for the options.
fn solve_flags(opts: &Options) -> i32 {
    let mut flags = 0;
    if opts.fix_aspect_ratio {
        flags |= calib3d::CALIB_FIX_ASPECT_RATIO;
    }
    if opts.zero_tangent {
        flags |= calib3d::CALIB_ZERO_TANGENT_DIST;
    }
    if opts.fix_k3 {
        flags |= calib3d::CALIB_FIX_K3;
    }
    if opts.rational {
        flags |= calib3d::CALIB_RATIONAL_MODEL;
    }
    flags
}

/// One OpenCV solve over the used views: the overall RMS (px), the camera matrix, the distortion,
/// the intrinsics' standard deviations and each view's RMS (px).
struct Solved {
    rms: f64,
    k: Mat,
    d: Mat,
    std_dev_intrinsics: Mat,
    per_view: Vec<f64>,
}

/// Solves the intrinsics from the used views (`calibrateCameraExtended`, to machine precision or 100
/// iterations).
fn solve(used: &[UsedView], size: (usize, usize), flags: i32) -> Result<Solved, CalibError> {
    let obj: Vector<Vector<Point3f>> = used
        .iter()
        .map(|u| {
            u.1.iter()
                .map(|p| Point3f::new(p[0] as f32, p[1] as f32, p[2] as f32))
                .collect()
        })
        .collect();
    let img: Vector<Vector<Point2f>> = used
        .iter()
        .map(|u| {
            u.2.iter()
                .map(|p| Point2f::new(p[0] as f32, p[1] as f32))
                .collect()
        })
        .collect();
    let mut k = Mat::eye(3, 3, opencv::core::CV_64F)
        .map_err(backend_c)?
        .to_mat()
        .map_err(backend_c)?;
    let mut d = Mat::default();
    let (mut rv, mut tv) = (Vector::<Mat>::new(), Vector::<Mat>::new());
    let (mut sdi, mut sde, mut pve) = (Mat::default(), Mat::default(), Mat::default());
    let crit = TermCriteria::new(
        TermCriteria_Type::COUNT as i32 + TermCriteria_Type::EPS as i32,
        100,
        f64::EPSILON,
    )
    .map_err(backend_c)?;
    let rms = calib3d::calibrate_camera_extended(
        &obj,
        &img,
        Size::new(size.0 as i32, size.1 as i32),
        &mut k,
        &mut d,
        &mut rv,
        &mut tv,
        &mut sdi,
        &mut sde,
        &mut pve,
        flags,
        crit,
    )
    .map_err(backend_c)?;
    let per_view: Vec<f64> = (0..used.len() as i32)
        .map(|i| pve.at::<f64>(i).copied().unwrap_or(f64::NAN))
        .collect();
    Ok(Solved {
        rms,
        k,
        d,
        std_dev_intrinsics: sdi,
        per_view,
    })
}

/// The worst view if it is an outlier (its RMS above `factor` × the median and [`OUTLIER_MIN_PX`],
/// with more than 3 views left): its index and the reason.
fn outlier(per_view: &[f64], factor: f64) -> Option<(usize, String)> {
    let mut sorted = per_view.to_vec();
    sorted.sort_by(f64::total_cmp);
    let median = sorted[sorted.len() / 2];
    let (i, e) = per_view
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))
        .map(|(i, e)| (i, *e))?;
    (e > factor * median && e > OUTLIER_MIN_PX && per_view.len() > 3).then(|| {
        (
            i,
            format!("view RMS {e:.3} px > {factor} × median {median:.3} px"),
        )
    })
}

/// The calibration from the last solve: the camera model, its σ, each view's error and the coverage.
fn report(
    s: &Solved,
    used: Vec<UsedView>,
    rejected: Vec<Rejected>,
    size: (usize, usize),
    opts: &Options,
) -> Result<Calibration, CalibError> {
    let kk = |r: i32, c: i32| s.k.at_2d::<f64>(r, c).copied().unwrap_or(f64::NAN);
    let dist: Vec<f64> = (0..s.d.total() as i32)
        .map(|i| s.d.at::<f64>(i).copied().unwrap_or(0.0))
        .collect();
    let nd = if opts.rational { 8 } else { 5 };
    let dist: Vec<f64> = dist.into_iter().take(nd).collect();
    let camera = CameraModel::new(
        kk(0, 0),
        kk(1, 1),
        kk(0, 2),
        kk(1, 2),
        &dist,
        size.0 as u32,
        size.1 as u32,
    )
    .map_err(|e| CalibError::BadBoard(e.to_string()))?;
    let nsd = 4 + nd;
    let std_dev: Vec<f64> = (0..nsd as i32)
        .map(|i| s.std_dev_intrinsics.at::<f64>(i).copied().unwrap_or(f64::NAN))
        .collect();
    let pts: Vec<Vec<[f64; 2]>> = used.iter().map(|u| u.2.clone()).collect();
    let grid = coverage_grid(&pts, size.0, size.1);
    let cov = coverage(&grid);
    let distinct_views = distinct(&pts);
    let mut warnings = Vec::new();
    if cov < 0.6 {
        warnings.push(format!(
            "corners cover only {:.0} % of the image; distortion away from the covered area is extrapolated",
            cov * 100.0
        ));
    }
    Ok(Calibration {
        camera_matrix: camera.camera_matrix(),
        distortion: camera.distortion[..nd].to_vec(),
        camera,
        rms_px: s.rms,
        std_dev,
        per_view: used
            .iter()
            .zip(&s.per_view)
            .map(|(u, e)| ViewReport {
                name: u.0.clone(),
                points: u.2.len(),
                rms_px: *e,
            })
            .collect(),
        rejected,
        coverage: cov,
        coverage_grid: grid,
        warnings,
        distinct_views,
    })
}

fn backend_c(e: opencv::Error) -> CalibError {
    CalibError::Vision(backend(e))
}

/// A work plane from one board view: `camera_from_plane`, the view's reprojection RMS (px) and the
/// plane's 3×3 covariance (`calibrate::plane_sigma`; None when the points do not constrain it).
pub type BoardPlane = (
    crate::geometry::frames::Transform<crate::geometry::frames::Camera, crate::geometry::frames::Plane>,
    f64,
    Option<nalgebra::Matrix3<f64>>,
);

/// `camera_from_plane` from one view of a board lying on the work surface: PnP on the undistorted
/// board points. The plane frame is the board's origin with z out of the board toward the camera
/// (board frame rotated 180° about x), so the plane's x follows the board's x.
pub fn plane_from_board_view(
    camera: &CameraModel,
    img: &GreyImage,
    board: &Board,
) -> Result<BoardPlane, CalibError> {
    let (obj, px) = find_points(img, board)?.map_err(CalibError::BadBoard)?;
    let op: Vector<opencv::core::Point3d> = obj
        .iter()
        .map(|p| opencv::core::Point3d::new(p[0], p[1], p[2]))
        .collect();
    let mut ip: Vector<opencv::core::Point2d> = Vector::new();
    for p in &px {
        let n = camera
            .undistort_normalized(nalgebra::Vector2::new(p[0], p[1]))
            .map_err(|e| CalibError::BadBoard(e.to_string()))?;
        ip.push(opencv::core::Point2d::new(n.x, n.y));
    }
    let k = Mat::from_slice_2d(&[[1.0f64, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]).map_err(backend_c)?;
    let (mut rv, mut tv) = (Mat::default(), Mat::default());
    calib3d::solve_pnp(
        &op,
        &ip,
        &k,
        &Mat::default(),
        &mut rv,
        &mut tv,
        false,
        calib3d::SOLVEPNP_ITERATIVE,
    )
    .map_err(backend_c)?;
    let g = |m: &Mat, i: i32| m.at::<f64>(i).copied().map_err(backend_c);
    let r = crate::geometry::frames::matrix_from_rotvec([g(&rv, 0)?, g(&rv, 1)?, g(&rv, 2)?])
        .map_err(|e| CalibError::BadBoard(e.to_string()))?;
    let camera_from_board = crate::geometry::frames::Transform::<
        crate::geometry::frames::Camera,
        crate::geometry::frames::Any,
    >::from_parts_unchecked(
        r, nalgebra::Vector3::new(g(&tv, 0)?, g(&tv, 1)?, g(&tv, 2)?)
    );
    let board_from_plane = crate::geometry::frames::rot_x(std::f64::consts::PI);
    let t = (camera_from_board * board_from_plane)
        .identify_dst::<crate::geometry::frames::Camera>()
        .identify_src::<crate::geometry::frames::Plane>();
    let mut s = 0.0;
    for (o, p) in obj.iter().zip(&px) {
        let q = camera
            .project(&camera_from_board.transform_point(&nalgebra::Vector3::new(o[0], o[1], o[2])))
            .map_err(|e| CalibError::BadBoard(e.to_string()))?;
        s += (q.x - p[0]).powi(2) + (q.y - p[1]).powi(2);
    }
    let rms = (s / obj.len() as f64).sqrt();
    let in_plane: Vec<nalgebra::Vector3<f64>> = obj
        .iter()
        .map(|o| nalgebra::Vector3::new(o[0], -o[1], -o[2]))
        .collect();
    let cov = super::plane_sigma::plane_covariance(camera, &t, &in_plane, rms);
    Ok((t, rms, cov))
}

/// A view that could not be decoded, and why (`CODE: message`).
#[derive(Debug, Clone, PartialEq)]
pub struct Unreadable {
    pub name: String,
    pub reason: String,
}

/// Calibrates from encoded views (name, file bytes): each is decoded with the header checks and the
/// pixel limit; views that do not decode are listed as unreadable (the calibration goes on without
/// them). The one function the CLI (files in a folder) and HTTP (multipart parts) both call.
pub fn calibrate_encoded(
    views: Vec<(String, Vec<u8>)>,
    board: &Board,
    opts: &Options,
    max_pixels: u64,
) -> Result<(Calibration, Vec<Unreadable>), (CalibError, Vec<Unreadable>)> {
    let mut decoded = Vec::with_capacity(views.len());
    let mut unreadable = Vec::new();
    for (name, bytes) in views {
        if let Err(e) = crate::deadline::check("decoding views") {
            return Err((e.into(), unreadable));
        }
        match crate::vision::image::decode_checked(&bytes, max_pixels) {
            Ok(img) => decoded.push((name, img)),
            Err(e) => unreadable.push(Unreadable {
                name,
                reason: format!("{}: {e}", e.code()),
            }),
        }
    }
    match calibrate(&decoded, board, opts) {
        Ok(c) => Ok((c, unreadable)),
        Err(e) => Err((e, unreadable)),
    }
}
