//! ChArUco boards through OpenCV's aruco module, and printable images of every board kind.

use super::board::{circle_grid_centres, circle_grid_size_m, Board};
use super::corners::{refine_corners, ViewPoints};
use crate::vision::{backend, GreyImage, VisionError};
use opencv::core::{no_array, Mat, Point2f, Point3f, Ptr, Size, Vector};
use opencv::prelude::*;

/// Corners a view must show for its ChArUco points to be used (fewer cannot constrain a homography
/// reliably alongside the others).
pub const MIN_CHARUCO_CORNERS: usize = 6;

fn board_ptr(board: &Board) -> Result<Ptr<opencv::aruco::CharucoBoard>, VisionError> {
    let Board::Charuco {
        squares_x,
        squares_y,
        square_m,
        marker_m,
        dictionary,
    } = board
    else {
        return Err(VisionError::BadArgument("not a ChArUco board".into()));
    };
    let dict = opencv::aruco::get_predefined_dictionary_i32(dictionary.0).map_err(backend)?;
    opencv::aruco::CharucoBoard::create(
        *squares_x as i32,
        *squares_y as i32,
        *square_m as f32,
        *marker_m as f32,
        &dict,
    )
    .map_err(backend)
}

/// The ChArUco corners found in one view (object points in the board frame of OpenCV: origin at
/// the first inner corner's square's outer corner, x along the squares, y down), or the reason none were.
pub fn find_points(img: &GreyImage, board: &Board) -> Result<Result<ViewPoints, String>, VisionError> {
    let b = board_ptr(board)?;
    let mat = img.as_mat()?;
    let Board::Charuco { dictionary, .. } = board else {
        return Err(VisionError::BadArgument("not a ChArUco board".into()));
    };
    let dict = opencv::aruco::get_predefined_dictionary_i32(dictionary.0).map_err(backend)?;
    let params = opencv::aruco::DetectorParameters::create().map_err(backend)?;
    let mut marker_corners: Vector<Vector<Point2f>> = Vector::new();
    let mut ids: Vector<i32> = Vector::new();
    let mut rejected: Vector<Vector<Point2f>> = Vector::new();
    opencv::aruco::detect_markers(&mat, &dict, &mut marker_corners, &mut ids, &params, &mut rejected)
        .map_err(backend)?;
    if ids.is_empty() {
        return Ok(Err("no ChArUco marker found".into()));
    }
    let mut corners: Vector<Point2f> = Vector::new();
    let mut corner_ids: Vector<i32> = Vector::new();
    opencv::aruco::interpolate_corners_charuco(
        &marker_corners,
        &ids,
        &mat,
        &b,
        &mut corners,
        &mut corner_ids,
        &no_array(),
        &no_array(),
        2,
    )
    .map_err(backend)?;
    if corners.len() >= 2 {
        // OpenCV's interpolated corners carry the markers' contour bias (measured on rendered views:
        // +0.3 px in x and y in every view, 0.9 px of principal point); refine them again on the
        // saddle itself, with a window that stays inside the white margin around the markers.
        let Board::Charuco {
            square_m, marker_m, ..
        } = board
        else {
            unreachable!("checked by board_ptr")
        };
        let pts: Vec<Point2f> = corners.iter().collect();
        let mut nearest = f32::INFINITY;
        for (i, a) in pts.iter().enumerate() {
            for b in &pts[i + 1..] {
                nearest = nearest.min((a.x - b.x).hypot(a.y - b.y));
            }
        }
        let margin_px = nearest as f64 * (square_m - marker_m) / (2.0 * square_m);
        let half = (0.8 * margin_px).floor().clamp(2.0, 11.0) as i32;
        refine_corners(&mat, &mut corners, half, 50)?;
    }
    if corners.len() < MIN_CHARUCO_CORNERS {
        return Ok(Err(format!(
            "only {} ChArUco corners found ({} markers); at least {MIN_CHARUCO_CORNERS} are needed",
            corners.len(),
            ids.len()
        )));
    }
    let all: Vector<Point3f> = b.chessboard_corners();
    let (mut obj, mut pts) = (
        Vec::with_capacity(corners.len()),
        Vec::with_capacity(corners.len()),
    );
    for (p, id) in corners.iter().zip(corner_ids.iter()) {
        let Ok(o) = all.get(id as usize) else { continue };
        obj.push([o.x as f64, o.y as f64, o.z as f64]);
        pts.push([p.x as f64, p.y as f64]);
    }
    Ok(Ok((obj, pts)))
}

/// A printable image of a chessboard, circle grid or ChArUco board at `px_per_m` with a white margin
/// of `margin_m` on every side;
/// returns the image and its physical size (m). The board's points lie where [`find_points`] and
/// `camera::find_points` put them, relative to the board's own origin, offset by the margin.
pub fn board_image(
    board: &Board,
    px_per_m: f64,
    margin_m: f64,
) -> Result<(GreyImage, [f64; 2]), VisionError> {
    let px = |m: f64| (m * px_per_m).round() as usize;
    if matches!(board, Board::AprilGrid { .. }) {
        return Err(VisionError::BadArgument(
            "an AprilTag grid is printed from its family's tag images (vision::tags::tag_image)".into(),
        ));
    }
    if !(px_per_m.is_finite() && px_per_m > 0.0 && margin_m.is_finite() && margin_m >= 0.0) {
        return Err(VisionError::BadArgument(format!(
            "px_per_m {px_per_m}, margin_m {margin_m}"
        )));
    }
    let size_m = board_size_m(board);
    let (w, h) = (px(size_m.0 + 2.0 * margin_m), px(size_m.1 + 2.0 * margin_m));
    if w == 0 || h == 0 || w.saturating_mul(h) > 100_000_000 {
        return Err(VisionError::BadArgument(format!("a {w}×{h} px board image")));
    }
    let mut sheet = Sheet {
        img: GreyImage::new(w, h, 255),
        px_per_m,
        margin_m,
        size_m,
    };
    match board {
        Board::Chessboard { cols, rows, square_m } => sheet.draw_chessboard(*cols, *rows, *square_m),
        Board::CircleGrid {
            cols,
            rows,
            spacing_m,
            asymmetric,
        } => sheet.draw_circle_grid(*cols, *rows, *spacing_m, *asymmetric),
        Board::Charuco { .. } => sheet.draw_charuco(board)?,
        // cannot fire: refused above.
        Board::AprilGrid { .. } => unreachable!("refused above"),
    }
    Ok((sheet.img, [w as f64 / px_per_m, h as f64 / px_per_m]))
}

/// The board's own size (m, width × height), without the margin.
fn board_size_m(board: &Board) -> (f64, f64) {
    match board {
        Board::Chessboard { cols, rows, square_m } => {
            ((*cols + 1) as f64 * square_m, (*rows + 1) as f64 * square_m)
        }
        Board::AprilGrid {
            cols,
            rows,
            tag_size_m,
            pitch_m,
            ..
        } => (
            (*cols - 1) as f64 * pitch_m + tag_size_m,
            (*rows - 1) as f64 * pitch_m + tag_size_m,
        ),
        Board::CircleGrid {
            cols,
            rows,
            spacing_m,
            asymmetric,
        } => circle_grid_size_m(*cols, *rows, *spacing_m, *asymmetric),
        Board::Charuco {
            squares_x,
            squares_y,
            square_m,
            ..
        } => (*squares_x as f64 * square_m, *squares_y as f64 * square_m),
    }
}

/// A board image being drawn: the white sheet, its scale, the margin around the board and the
/// board's own size (m).
struct Sheet {
    img: GreyImage,
    px_per_m: f64,
    margin_m: f64,
    size_m: (f64, f64),
}

impl Sheet {
    /// `m` metres in whole pixels.
    fn px(&self, m: f64) -> usize {
        (m * self.px_per_m).round() as usize
    }

    /// Black squares where (column + row) is even, `cols + 1` × `rows + 1` of them.
    fn draw_chessboard(&mut self, cols: u32, rows: u32, square_m: f64) {
        let (w, h) = (self.img.width, self.img.height);
        let (ox, oy) = (self.margin_m, self.margin_m);
        let (w_m, h_m) = self.size_m;
        for y in 0..h {
            for x in 0..w {
                let (bx, by) = (
                    (x as f64 + 0.5) / self.px_per_m - ox,
                    (y as f64 + 0.5) / self.px_per_m - oy,
                );
                if bx < 0.0 || by < 0.0 || bx >= w_m || by >= h_m {
                    continue;
                }
                let (sx, sy) = ((bx / square_m) as u32, (by / square_m) as u32);
                if sx <= cols && sy <= rows && (sx + sy) % 2 == 0 {
                    self.img.set(x, y, 0);
                }
            }
        }
    }

    /// Dark discs at the grid's centres ([`circle_grid_centres`], half a spacing in from the board's
    /// corner), anti-aliased.
    fn draw_circle_grid(&mut self, cols: u32, rows: u32, spacing_m: f64, asymmetric: bool) {
        let r = spacing_m * if asymmetric { 0.35 } else { 0.3 };
        let centres: Vec<(f64, f64)> = circle_grid_centres(cols, rows, spacing_m, asymmetric)
            .into_iter()
            .map(|[x, y]| (x + 0.5 * spacing_m, y + 0.5 * spacing_m))
            .collect();
        for &(cx, cy) in &centres {
            self.draw_disc(cx, cy, r);
        }
    }

    /// A dark disc of radius `r` at (`cx`, `cy`) on the board (m): 4×4 supersampling per pixel, so
    /// the edge is anti-aliased and the centre lies where the geometry says.
    fn draw_disc(&mut self, cx: f64, cy: f64, r: f64) {
        let (w, h) = (self.img.width, self.img.height);
        let (ox, oy) = (self.margin_m, self.margin_m);
        let (x0, x1) = (
            self.px(cx + ox - r).saturating_sub(1),
            (self.px(cx + ox + r) + 1).min(w),
        );
        let (y0, y1) = (
            self.px(cy + oy - r).saturating_sub(1),
            (self.px(cy + oy + r) + 1).min(h),
        );
        for y in y0..y1 {
            for x in x0..x1 {
                let mut inside = 0;
                for sy in 0..4 {
                    for sx in 0..4 {
                        let bx = (x as f64 + (sx as f64 + 0.5) / 4.0) / self.px_per_m - ox - cx;
                        let by = (y as f64 + (sy as f64 + 0.5) / 4.0) / self.px_per_m - oy - cy;
                        if bx * bx + by * by <= r * r {
                            inside += 1;
                        }
                    }
                }
                let v = 255 - (255 * inside / 16) as u8;
                self.img.set(x, y, self.img.get(x, y).min(v));
            }
        }
    }

    /// OpenCV's drawing of the ChArUco board, pasted inside the margin.
    fn draw_charuco(&mut self, board: &Board) -> Result<(), VisionError> {
        let (w, h) = (self.img.width, self.img.height);
        let mut b = board_ptr(board)?;
        let mut out = Mat::default();
        let inner = (self.px(self.size_m.0), self.px(self.size_m.1));
        b.draw(Size::new(inner.0 as i32, inner.1 as i32), &mut out, 0, 1)
            .map_err(backend)?;
        let drawn = crate::vision::mat_to_grey_pub(&out)?;
        let (mx, my) = (self.px(self.margin_m), self.px(self.margin_m));
        for y in 0..drawn.height.min(h - my) {
            for x in 0..drawn.width.min(w - mx) {
                self.img.set(mx + x, my + y, drawn.get(x, y));
            }
        }
        Ok(())
    }
}
