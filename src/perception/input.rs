//! What an image must pass before tags or parts are looked for: decoding with the cell's pixel limit
//! and damage policy, its size against the camera's, and a threshold mask that is not texture.

use super::error::AnalyzeError;
use crate::config::Cell;
use crate::vision::{GreyImage, VisionError};

/// `SIZE_MISMATCH` unless the image is the size of the cell's camera.
pub(super) fn check_size(cell: &Cell, img: &GreyImage) -> Result<(), AnalyzeError> {
    check_dims(cell, img.width, img.height)
}

/// `SIZE_MISMATCH` unless an image of `width`×`height` is the size of the cell's camera.
pub(super) fn check_dims(cell: &Cell, width: usize, height: usize) -> Result<(), AnalyzeError> {
    let cam = &cell.camera;
    if width != cam.width_px as usize || height != cam.height_px as usize {
        return Err(AnalyzeError::SizeMismatch {
            got_w: width,
            got_h: height,
            want_w: cam.width_px,
            want_h: cam.height_px,
        });
    }
    Ok(())
}

/// Refuses a mask that is texture or noise (`vision.max_edge_density`) before blob or tag work.
pub(super) fn check_edges(cell: &Cell, mask: &GreyImage) -> Result<(), AnalyzeError> {
    let d = crate::vision::blobs::edge_density(mask);
    let max = cell.vision.max_edge_density;
    if d > max {
        return Err(VisionError::Unanalysable(format!(
            "{:.1} % of neighbouring pixels differ in the threshold mask (at most {:.1} %): texture or noise, not parts",
            d * 100.0,
            max * 100.0
        ))
        .into());
    }
    Ok(())
}

/// Decodes an encoded image with the cell's pixel limit and damage policy (`vision.max_pixels`,
/// `vision.damaged_images`).
pub fn decode(cell: &Cell, image_bytes: &[u8]) -> Result<crate::vision::image::Decoded, AnalyzeError> {
    // The size from the header, before any pixel is decoded: a small file can declare a huge
    // image, and one the camera cannot have taken is refused at the cost of reading its header.
    // (Zero and over-the-limit sizes keep their own codes, given by the decoder from the header.)
    let h = crate::vision::image::read_header(image_bytes)?;
    let within = h.width > 0 && h.height > 0 && h.width.saturating_mul(h.height) <= cell.vision.max_pixels;
    if within {
        check_dims(cell, h.width as usize, h.height as usize)?;
    }
    Ok(crate::vision::image::decode_inspected(
        image_bytes,
        cell.vision.max_pixels,
        cell.vision.damaged_images,
    )?)
}
