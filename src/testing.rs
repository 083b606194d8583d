//! Internals the test suite checks on their own (the `testing` feature, which the tests turn on
//! through the package's dev-dependency on itself): not the library's API, and absent from a build
//! without the feature.

use crate::vision::{GreyImage, VisionError};

/// Whether `p` is inside the polygon (the overlay's hit test).
pub fn inside(poly: &[[f64; 2]], p: [f64; 2]) -> bool {
    crate::api::inside(poly, p)
}

/// A PLC flat field: `v` with `dp` decimals, never `-0`.
pub fn fixed(v: f64, dp: usize) -> String {
    crate::api::fixed(v, dp)
}

/// The 6×6 determinant the manipulability measure uses.
pub fn det6(m: &nalgebra::Matrix6<f64>) -> f64 {
    crate::kinematics::det6(m)
}

/// The fast path of an 8-bit binary PGM.
pub fn raw_grey8_pgm(bytes: &[u8]) -> Option<GreyImage> {
    crate::vision::image::raw_grey8_pgm(bytes)
}

/// The fast path of an 8-bit grey PNG.
pub fn decode_grey8_png(bytes: &[u8]) -> Option<GreyImage> {
    crate::vision::image::decode_grey8_png(bytes)
}

/// OpenCV's decode without the integrity checks (the reference the fast paths are compared with).
pub fn decode_grey_unchecked(bytes: &[u8]) -> Result<GreyImage, VisionError> {
    crate::vision::decode_grey_unchecked(bytes)
}

/// A GenICam camera's Bayer frame as grey.
pub fn bayer_to_grey(raw: &[u8], w: usize, h: usize) -> Vec<u8> {
    crate::cameras::bayer_to_grey(raw, w, h)
}

/// A grey frame as a binary PGM.
pub fn pgm(grey: &[u8], w: usize, h: usize) -> Vec<u8> {
    crate::cameras::pgm(grey, w, h)
}

/// The password of a Basic `Authorization` header's value.
pub fn basic_password(v: &[u8]) -> Option<Vec<u8>> {
    crate::http::basic_password(v)
}

/// Whether a PLC request carries the token (any of its four ways).
pub fn plc_authorized(token: Option<&str>, headers: &axum::http::HeaderMap, query: Option<&str>) -> bool {
    crate::http::plc_authorized(token, headers, query)
}
