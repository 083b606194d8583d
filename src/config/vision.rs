//! `[vision]`: threshold method, polarity, blob size, connectivity, pixel limit.

use super::raw::RawVision;
use super::{CellError, KeyErr, VisionConfig};
use crate::vision::threshold::Method;

/// The threshold methods a cell may name.
const METHODS: &str =
    "one of otsu, valley, adaptive_mean, adaptive_gaussian, flatten, difference, edges, auto, or 0–255";

/// The validated vision settings.
pub(super) fn vision_config(v: &RawVision, at: &KeyErr) -> Result<VisionConfig, CellError> {
    let key_err = |key: &str, reason: String| at.err(key, reason);
    let threshold = match &v.threshold {
        toml::Value::String(s) => match s.as_str() {
            "otsu" => Method::Otsu,
            "valley" => Method::Valley,
            "adaptive_mean" => Method::AdaptiveMean { block: 51, c: -10.0 },
            "adaptive_gaussian" => Method::AdaptiveGaussian { block: 51, c: -10.0 },
            "flatten" => Method::Flatten {
                radius_px: v.flatten_radius_px,
            },
            "auto" => Method::Auto {
                radius_px: v.flatten_radius_px,
            },
            "difference" => Method::Difference,
            "edges" => Method::Edges {
                radius_px: v.flatten_radius_px,
            },
            other => return Err(key_err("vision.threshold", format!("`{other}`: {METHODS}"))),
        },
        toml::Value::Integer(t) if (0..=255).contains(t) => Method::Fixed(*t as u8),
        other => {
            return Err(key_err(
                "vision.threshold",
                format!("`{other}` is not a method name or 0–255"),
            ))
        }
    };
    if !(8..=1024).contains(&v.flatten_radius_px) {
        return Err(key_err(
            "vision.flatten_radius_px",
            format!(
                "must be 8–1024 px (wider than the widest part), got {}",
                v.flatten_radius_px
            ),
        ));
    }
    if !(v.min_hole_area_px.is_finite() && v.min_hole_area_px >= 0.0) {
        return Err(key_err(
            "vision.min_hole_area_px",
            format!("must be ≥ 0, got {}", v.min_hole_area_px),
        ));
    }
    if v.connectivity != 4 && v.connectivity != 8 {
        return Err(key_err(
            "vision.connectivity",
            format!("must be 4 or 8, got {}", v.connectivity),
        ));
    }
    if !(v.max_edge_density.is_finite() && v.max_edge_density > 0.0 && v.max_edge_density <= 1.0) {
        return Err(key_err(
            "vision.max_edge_density",
            format!("must be in (0, 1], got {}", v.max_edge_density),
        ));
    }
    let damaged_images = match v.damaged_images.as_str() {
        "reject" => crate::vision::image::DamagedImages::Reject,
        "warn" => crate::vision::image::DamagedImages::Warn,
        other => {
            return Err(key_err(
                "vision.damaged_images",
                format!("must be `reject` or `warn`, got `{other}`"),
            ))
        }
    };
    Ok(VisionConfig {
        threshold,
        invert: v.invert,
        min_area_px: v.min_area_px,
        min_hole_area_px: v.min_hole_area_px,
        eight_connected: v.connectivity == 8,
        max_pixels: v.max_pixels,
        max_edge_density: v.max_edge_density,
        damaged_images,
        background: None,
    })
}
