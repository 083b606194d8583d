//! Cell configuration (`calibration/cells/NAME.toml`): parsed once, validated, then immutable.
//! This version carries the vision part of a cell: camera, work plane, part library and vision
//! parameters. Paths are relative to the cell file.

use crate::geometry::camera::CameraModel;
use crate::geometry::frames::{Camera, Plane, Transform};
use crate::geometry::rays::RayMap;
use crate::parts::PartLibrary;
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
    #[serde(default = "default_white_black")]
    min_white_black_diff: u8,
    /// Size for ids not in `sizes`; without it an unlisted id gets no pose (a warning).
    default_size_m: Option<f64>,
    #[serde(default)]
    sizes: std::collections::BTreeMap<String, f64>,
    corner_sigma_px: Option<f64>,
    /// Tags lie on the work plane: its normal is the prior for ambiguous poses.
    #[serde(default)]
    on_plane: bool,
    /// "image" (default) or "foreground".
    #[serde(default = "default_search")]
    search: String,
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
fn default_search() -> String {
    "image".into()
}
fn default_white_black() -> u8 {
    5
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMounting {
    /// "eye_to_hand" (needs base_from_camera) or "eye_in_hand" (needs flange_from_camera).
    kind: String,
    base_from_camera: Option<Vec<Vec<f64>>>,
    flange_from_camera: Option<Vec<Vec<f64>>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSafety {
    /// Workspace box in the base frame: [[x_min, y_min, z_min], [x_max, y_max, z_max]] (m), for the TCP.
    workspace_box_m: [[f64; 3]; 2],
    /// Pre-grasp distance along the grasp's −z (m).
    approach_m: f64,
    /// Largest acceptable hand-pose σ.
    max_position_sigma_m: f64,
    max_rotation_sigma_rad: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTagged {
    tag: usize,
    object: String,
    object_from_tag: Vec<Vec<f64>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCell {
    camera: PathBuf,
    parts: PathBuf,
    camera_from_plane: Vec<Vec<f64>>,
    vision: RawVision,
    tags: Option<RawTags>,
    robot: Option<String>,
    mounting: Option<RawMounting>,
    world_from_base: Option<Vec<Vec<f64>>>,
    flange_from_tcp: Option<Vec<Vec<f64>>>,
    gripper: Option<PathBuf>,
    safety: Option<RawSafety>,
    #[serde(default)]
    tagged_objects: Vec<RawTagged>,
    /// Vendor pose format in pick plans (abb, kuka, fanuc, ur).
    vendor_format: Option<String>,
}

/// Where the camera is mounted.
#[derive(Debug, Clone, Copy)]
pub enum Mounting {
    EyeToHand {
        base_from_camera: Transform<crate::geometry::frames::Base, Camera>,
    },
    EyeInHand {
        flange_from_camera: Transform<crate::geometry::frames::Flange, Camera>,
    },
}

/// Safety limits of picking.
#[derive(Debug, Clone, Copy)]
pub struct Safety {
    pub workspace_min_m: [f64; 3],
    pub workspace_max_m: [f64; 3],
    pub approach_m: f64,
    pub max_position_sigma_m: f64,
    pub max_rotation_sigma_rad: f64,
}

/// An object located by a tag.
#[derive(Debug, Clone)]
pub struct TaggedObject {
    pub tag: usize,
    pub object: String,
    pub object_from_tag: Transform<crate::geometry::frames::Object, crate::geometry::frames::Tag>,
}

/// The robot side of a cell (present when the cell can plan picks).
pub struct RobotCell {
    pub robot: crate::kinematics::Robot,
    pub mounting: Mounting,
    pub world_from_base: Transform<crate::geometry::frames::World, crate::geometry::frames::Base>,
    pub flange_from_tcp: Transform<crate::geometry::frames::Flange, crate::geometry::frames::Tcp>,
    pub gripper: crate::fuzzy::gripper::Gripper,
    pub safety: Safety,
    pub tagged_objects: Vec<TaggedObject>,
    pub vendor_format: crate::geometry::frames::VendorFormat,
}

/// AprilTag settings of a cell.
#[derive(Debug, Clone, Default)]
pub struct TagsConfig {
    pub detector: crate::vision::DetectorConfig,
    pub default_size_m: Option<f64>,
    pub sizes: std::collections::BTreeMap<usize, f64>,
    pub corner_sigma_px: Option<f64>,
    pub on_plane: bool,
    /// Search for tags only inside the bounding box of the threshold's foreground (grown by
    /// `FOREGROUND_MARGIN_PX`). Valid when every tag is printed on something the threshold marks as
    /// foreground (white paper or white parts on a darker table); then detection skips the empty
    /// table. Off by default: the whole image is searched.
    pub search_foreground: bool,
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
    /// The camera calibration file the cell names (where `POST /v1/calibrate/camera` writes).
    pub camera_file: PathBuf,
    pub camera: CameraModel,
    pub camera_from_plane: Transform<Camera, Plane>,
    pub parts: PartLibrary,
    pub vision: VisionConfig,
    pub tags: TagsConfig,
    /// Robot, mounting, tool, gripper and safety; None for a vision-only cell.
    pub robot: Option<RobotCell>,
    /// Hash (FNV-1a, hex) of every configuration file's bytes, by file name.
    pub hashes: Vec<(String, String)>,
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

impl CellError {
    pub fn code(&self) -> crate::error::ErrorCode {
        crate::error::ErrorCode::BadConfig
    }
}

/// FNV-1a 64-bit hash, hex: a stable fingerprint of a configuration file.
pub fn fnv(bytes: &[u8]) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h ^= *b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!("{h:016x}")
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
                    family: crate::vision::TagFamily::parse(&t.family)
                        .map_err(|e| key_err("tags.family", e.to_string()))?,
                    decimate: t.decimate,
                    sigma: t.sigma,
                    refine_edges: t.refine_edges,
                    max_hamming: t.max_hamming,
                    threads: t.threads,
                    min_white_black_diff: t.min_white_black_diff,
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
                let search_foreground = match t.search.as_str() {
                    "image" => false,
                    "foreground" => true,
                    other => {
                        return Err(key_err(
                            "tags.search",
                            format!("`{other}`: use \"image\" or \"foreground\""),
                        ))
                    }
                };
                TagsConfig {
                    detector,
                    default_size_m: t.default_size_m,
                    sizes,
                    corner_sigma_px: t.corner_sigma_px,
                    on_plane: t.on_plane,
                    search_foreground,
                    bundles,
                }
            }
        };
        let mut hashes = vec![(file.clone(), fnv(text.as_bytes()))];
        for extra in [dir.join(&raw.camera), dir.join(&raw.parts)] {
            if let Ok(b) = std::fs::read(&extra) {
                hashes.push((extra.display().to_string(), fnv(&b)));
            }
        }
        let robot = match &raw.robot {
            None => None,
            Some(rname) => {
                // A name is a shipped robot (calibration/robots); a path is relative to the cell file.
                let robot = if rname.ends_with(".toml") || rname.contains('/') {
                    crate::kinematics::Robot::load(&dir.join(rname))
                } else {
                    crate::kinematics::Robot::resolve(rname, &dir.join("../robots"))
                }
                .map_err(|e| key_err("robot", e.to_string()))?;
                let m = raw
                    .mounting
                    .as_ref()
                    .ok_or_else(|| key_err("mounting", "required with `robot`".into()))?;
                let mounting = match m.kind.as_str() {
                    "eye_to_hand" => Mounting::EyeToHand {
                        base_from_camera: Transform::from_nested(m.base_from_camera.as_ref().ok_or_else(
                            || key_err("mounting.base_from_camera", "required for eye_to_hand".into()),
                        )?)
                        .map_err(|e| key_err("mounting.base_from_camera", e.to_string()))?,
                    },
                    "eye_in_hand" => Mounting::EyeInHand {
                        flange_from_camera: Transform::from_nested(
                            m.flange_from_camera.as_ref().ok_or_else(|| {
                                key_err("mounting.flange_from_camera", "required for eye_in_hand".into())
                            })?,
                        )
                        .map_err(|e| key_err("mounting.flange_from_camera", e.to_string()))?,
                    },
                    other => {
                        return Err(key_err(
                            "mounting.kind",
                            format!("`{other}` is not eye_to_hand or eye_in_hand"),
                        ))
                    }
                };
                if m.kind == "eye_to_hand" && m.flange_from_camera.is_some()
                    || m.kind == "eye_in_hand" && m.base_from_camera.is_some()
                {
                    return Err(key_err(
                        "mounting",
                        "give only the transform of the chosen kind".into(),
                    ));
                }
                let world_from_base = match &raw.world_from_base {
                    None => Transform::identity(),
                    Some(rows) => {
                        Transform::from_nested(rows).map_err(|e| key_err("world_from_base", e.to_string()))?
                    }
                };
                let flange_from_tcp = Transform::from_nested(
                    raw.flange_from_tcp
                        .as_ref()
                        .ok_or_else(|| key_err("flange_from_tcp", "required with `robot`".into()))?,
                )
                .map_err(|e| key_err("flange_from_tcp", e.to_string()))?;
                let gpath = dir.join(
                    raw.gripper
                        .as_ref()
                        .ok_or_else(|| key_err("gripper", "required with `robot`".into()))?,
                );
                let gripper = crate::fuzzy::gripper::Gripper::load(&gpath)
                    .map_err(|e| key_err("gripper", e.to_string()))?;
                if let Ok(b) = std::fs::read(&gpath) {
                    hashes.push((gpath.display().to_string(), fnv(&b)));
                }
                let sf = raw
                    .safety
                    .as_ref()
                    .ok_or_else(|| key_err("safety", "required with `robot`".into()))?;
                let [lo, hi] = sf.workspace_box_m;
                if (0..3).any(|i| !(lo[i].is_finite() && hi[i].is_finite() && lo[i] < hi[i])) {
                    return Err(key_err(
                        "safety.workspace_box_m",
                        "needs finite [min, max] with min < max per axis".into(),
                    ));
                }
                if !(sf.approach_m.is_finite()
                    && sf.approach_m >= 0.0
                    && sf.max_position_sigma_m > 0.0
                    && sf.max_rotation_sigma_rad > 0.0)
                {
                    return Err(key_err(
                        "safety",
                        "approach_m ≥ 0 and σ limits > 0 are required".into(),
                    ));
                }
                let mut tagged = Vec::new();
                for t in &raw.tagged_objects {
                    if parts.get(&t.object).is_none() {
                        return Err(key_err(
                            "tagged_objects.object",
                            format!("`{}` is not in the part library", t.object),
                        ));
                    }
                    let ot = Transform::from_nested(&t.object_from_tag)
                        .map_err(|e| key_err("tagged_objects.object_from_tag", e.to_string()))?;
                    tagged.push(TaggedObject {
                        tag: t.tag,
                        object: t.object.clone(),
                        object_from_tag: ot,
                    });
                }
                let vendor_format = match &raw.vendor_format {
                    None => crate::geometry::frames::VendorFormat::Abb,
                    Some(v) => crate::geometry::frames::VendorFormat::parse(v).ok_or_else(|| {
                        key_err("vendor_format", format!("`{v}` is not abb, kuka, fanuc or ur"))
                    })?,
                };
                Some(RobotCell {
                    robot,
                    mounting,
                    world_from_base,
                    flange_from_tcp,
                    gripper,
                    safety: Safety {
                        workspace_min_m: lo,
                        workspace_max_m: hi,
                        approach_m: sf.approach_m,
                        max_position_sigma_m: sf.max_position_sigma_m,
                        max_rotation_sigma_rad: sf.max_rotation_sigma_rad,
                    },
                    tagged_objects: tagged,
                    vendor_format,
                })
            }
        };
        Ok(Cell {
            camera_file: std::fs::canonicalize(dir.join(&raw.camera))
                .unwrap_or_else(|_| dir.join(&raw.camera)),
            robot,
            hashes,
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

    /// The folder of shipped robots beside the cell's folder (`calibration/robots` for
    /// `calibration/cells/NAME.toml`), where robot names resolve.
    pub fn robots_dir(&self) -> PathBuf {
        self.file.parent().unwrap_or(Path::new(".")).join("../robots")
    }

    /// The camera's ray map (built on first use, then shared).
    pub fn rays(&self) -> Result<&RayMap, crate::geometry::camera::CameraError> {
        if let Some(r) = self.rays.get() {
            return Ok(r);
        }
        let r = RayMap::new(&self.camera)?;
        Ok(self.rays.get_or_init(|| r))
    }
}
