//! Cell configuration (`calibration/cells/NAME.toml`): parsed once, validated, then immutable.
//! This version carries the vision part of a cell: camera, work plane, part library and vision
//! parameters. Paths are relative to the cell file.

use crate::camera::CameraModel;
use crate::frames::{Camera, Plane, Transform};
use crate::recognition::PartLibrary;
use crate::render::RayMap;
use crate::vision::threshold::Method;
use serde::Deserialize;
use std::path::{Path, PathBuf};

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawVision {
    threshold: toml::Value,
    #[serde(default)]
    invert: bool,
    #[serde(default = "default_min_area")]
    min_area_px: u32,
    #[serde(default = "default_conn")]
    connectivity: u8,
    #[serde(default = "default_max_pixels")]
    max_pixels: u64,
}
fn default_min_area() -> u32 {
    300
}
fn default_conn() -> u8 {
    8
}
fn default_max_pixels() -> u64 {
    crate::vision::image::DEFAULT_MAX_PIXELS
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCell {
    camera: PathBuf,
    parts: PathBuf,
    camera_from_plane: Vec<Vec<f64>>,
    vision: RawVision,
}

/// Vision settings.
#[derive(Debug, Clone, PartialEq)]
pub struct VisionConfig {
    pub threshold: Method,
    pub invert: bool,
    pub min_area_px: u32,
    pub eight_connected: bool,
    pub max_pixels: u64,
}

/// A loaded cell.
pub struct Cell {
    pub file: PathBuf,
    pub camera: CameraModel,
    pub camera_from_plane: Transform<Camera, Plane>,
    pub parts: PartLibrary,
    pub vision: VisionConfig,
    /// Undistortion map of the camera, built once at load (used by the renderer).
    pub rays: std::sync::OnceLock<RayMap>,
}

/// Errors of cell loading: the file, the key and what is wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CellError {
    #[error("{file}: key `{key}`: {reason}")]
    Key {
        file: String,
        key: String,
        reason: String,
    },
}

impl Cell {
    pub fn load(path: &Path) -> Result<Cell, CellError> {
        let file = path.display().to_string();
        let key_err = |key: &str, reason: String| CellError::Key {
            file: file.clone(),
            key: key.into(),
            reason,
        };
        let text = std::fs::read_to_string(path).map_err(|e| key_err("(file)", e.to_string()))?;
        let raw: RawCell = toml::from_str(&text).map_err(|e| key_err("(parse)", e.message().to_string()))?;
        let dir = path.parent().unwrap_or(Path::new("."));
        let camera =
            CameraModel::load_yaml(&dir.join(&raw.camera)).map_err(|e| key_err("camera", e.to_string()))?;
        let parts = PartLibrary::load(&dir.join(&raw.parts)).map_err(|e| key_err("parts", e.to_string()))?;
        let camera_from_plane = Transform::from_nested(&raw.camera_from_plane)
            .map_err(|e| key_err("camera_from_plane", e.to_string()))?;
        if camera_from_plane.translation().z <= 0.0 {
            return Err(key_err(
                "camera_from_plane",
                "the plane origin must be in front of the camera (z > 0); is this plane_from_camera?".into(),
            ));
        }
        let v = &raw.vision;
        let threshold = match &v.threshold {
            toml::Value::String(s) => match s.as_str() {
                "otsu" => Method::Otsu,
                "valley" => Method::Valley,
                "adaptive_mean" => Method::AdaptiveMean { block: 51, c: -10.0 },
                "adaptive_gaussian" => Method::AdaptiveGaussian { block: 51, c: -10.0 },
                other => {
                    return Err(key_err(
                        "vision.threshold",
                        format!("`{other}` is not otsu, valley, adaptive_mean, adaptive_gaussian or 0–255"),
                    ))
                }
            },
            toml::Value::Integer(t) if (0..=255).contains(t) => Method::Fixed(*t as u8),
            other => {
                return Err(key_err(
                    "vision.threshold",
                    format!("`{other}` is not a method name or 0–255"),
                ))
            }
        };
        if v.connectivity != 4 && v.connectivity != 8 {
            return Err(key_err(
                "vision.connectivity",
                format!("must be 4 or 8, got {}", v.connectivity),
            ));
        }
        Ok(Cell {
            file: path.to_path_buf(),
            camera,
            camera_from_plane,
            parts,
            vision: VisionConfig {
                threshold,
                invert: v.invert,
                min_area_px: v.min_area_px,
                eight_connected: v.connectivity == 8,
                max_pixels: v.max_pixels,
            },
            rays: std::sync::OnceLock::new(),
        })
    }

    /// The camera's ray map (built on first use, then shared).
    pub fn rays(&self) -> Result<&RayMap, crate::camera::CameraError> {
        if let Some(r) = self.rays.get() {
            return Ok(r);
        }
        let r = RayMap::new(&self.camera)?;
        Ok(self.rays.get_or_init(|| r))
    }
}
