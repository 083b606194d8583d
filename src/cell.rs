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
struct RawBundleTag {
    id: usize,
    size_m: f64,
    bundle_from_tag: Vec<Vec<f64>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBundle {
    name: String,
    tags: Vec<RawBundleTag>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTags {
    #[serde(default = "default_family")]
    family: String,
    #[serde(default = "default_one")]
    decimate: f32,
    #[serde(default)]
    sigma: f32,
    #[serde(default = "default_true")]
    refine_edges: bool,
    #[serde(default = "default_hamming")]
    max_hamming: usize,
    #[serde(default = "default_threads")]
    threads: u8,
    /// Size for ids not in `sizes`; without it an unlisted id gets no pose (a warning).
    default_size_m: Option<f64>,
    #[serde(default)]
    sizes: std::collections::BTreeMap<String, f64>,
    corner_sigma_px: Option<f64>,
    /// Tags lie on the work plane: its normal is the prior for ambiguous poses.
    #[serde(default)]
    on_plane: bool,
    #[serde(default)]
    bundles: Vec<RawBundle>,
}
fn default_family() -> String {
    "tag36h11".into()
}
fn default_one() -> f32 {
    1.0
}
fn default_true() -> bool {
    true
}
fn default_hamming() -> usize {
    1
}
fn default_threads() -> u8 {
    1
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCell {
    camera: PathBuf,
    parts: PathBuf,
    camera_from_plane: Vec<Vec<f64>>,
    vision: RawVision,
    tags: Option<RawTags>,
}

/// AprilTag settings of a cell.
#[derive(Debug, Clone, Default)]
pub struct TagsConfig {
    pub detector: crate::vision::DetectorConfig,
    pub default_size_m: Option<f64>,
    pub sizes: std::collections::BTreeMap<usize, f64>,
    pub corner_sigma_px: Option<f64>,
    pub on_plane: bool,
    pub bundles: Vec<crate::vision::tags::Bundle>,
}

impl TagsConfig {
    /// The configured size of a tag id: `sizes`, else the id's size in a bundle, else
    /// `default_size_m` (never a silent built-in default).
    pub fn size_of(&self, id: usize) -> Option<f64> {
        self.sizes
            .get(&id)
            .copied()
            .or_else(|| {
                self.bundles
                    .iter()
                    .flat_map(|b| &b.tags)
                    .find(|t| t.0 == id)
                    .map(|t| t.1)
            })
            .or(self.default_size_m)
    }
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
    pub tags: TagsConfig,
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
        let tags = match raw.tags {
            None => TagsConfig::default(),
            Some(t) => {
                let size_ok = |v: f64| v.is_finite() && v > 0.0 && v < 10.0;
                if let Some(d) = t.default_size_m {
                    if !size_ok(d) {
                        return Err(key_err(
                            "tags.default_size_m",
                            format!("must be in (0, 10) m, got {d}"),
                        ));
                    }
                }
                let mut sizes = std::collections::BTreeMap::new();
                for (k, v) in &t.sizes {
                    let id: usize = k
                        .parse()
                        .map_err(|_| key_err(&format!("tags.sizes.{k}"), "keys are tag ids".into()))?;
                    if !size_ok(*v) {
                        return Err(key_err(
                            &format!("tags.sizes.{k}"),
                            format!("must be in (0, 10) m, got {v}"),
                        ));
                    }
                    sizes.insert(id, *v);
                }
                if let Some(s) = t.corner_sigma_px {
                    if !(s.is_finite() && s > 0.0) {
                        return Err(key_err("tags.corner_sigma_px", format!("must be > 0, got {s}")));
                    }
                }
                let detector = crate::vision::DetectorConfig {
                    family: t.family.clone(),
                    decimate: t.decimate,
                    sigma: t.sigma,
                    refine_edges: t.refine_edges,
                    max_hamming: t.max_hamming,
                    threads: t.threads,
                };
                crate::vision::TagDetector::new(&detector).map_err(|e| key_err("tags", e.to_string()))?;
                let mut bundles = Vec::new();
                for b in t.bundles {
                    let mut tags_v = Vec::new();
                    for bt in b.tags {
                        if !size_ok(bt.size_m) {
                            return Err(key_err(
                                &format!("tags.bundles.{}.size_m", b.name),
                                format!("got {}", bt.size_m),
                            ));
                        }
                        let tf = Transform::from_nested(&bt.bundle_from_tag).map_err(|e| {
                            key_err(&format!("tags.bundles.{}.bundle_from_tag", b.name), e.to_string())
                        })?;
                        tags_v.push((bt.id, bt.size_m, tf));
                    }
                    bundles.push(crate::vision::tags::Bundle {
                        name: b.name,
                        tags: tags_v,
                    });
                }
                TagsConfig {
                    detector,
                    default_size_m: t.default_size_m,
                    sizes,
                    corner_sigma_px: t.corner_sigma_px,
                    on_plane: t.on_plane,
                    bundles,
                }
            }
        };
        Ok(Cell {
            tags,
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
