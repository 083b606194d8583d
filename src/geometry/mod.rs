//! Geometry: typed frames and transforms, the camera model, ray maps and region moments.
//! Pure `nalgebra`; the bottom floor (uses no other module of the crate).

pub mod camera;
pub mod frames;
pub mod moments;
pub mod rays;
