//! Board points found in one view, and their sub-pixel refinement: what every board's detector
//! (`camera`, `charuco`) shares.

use crate::vision::{backend, VisionError};
use opencv::core::{Point2f, Size, TermCriteria, TermCriteria_Type, Vector};

/// Board points of one view: object (m, board frame) and image (px).
pub type ViewPoints = (Vec<[f64; 3]>, Vec<[f64; 2]>);

/// Sub-pixel refinement of saddle points in a (2·`half` + 1)² window, to 0.001 px or `iterations`.
pub(crate) fn refine_corners(
    mat: &impl opencv::core::ToInputArray,
    corners: &mut Vector<Point2f>,
    half: i32,
    iterations: i32,
) -> Result<(), VisionError> {
    let crit = TermCriteria::new(
        TermCriteria_Type::COUNT as i32 + TermCriteria_Type::EPS as i32,
        iterations,
        0.001,
    )
    .map_err(backend)?;
    opencv::imgproc::corner_sub_pix(mat, corners, Size::new(half, half), Size::new(-1, -1), crit)
        .map_err(backend)
}
