//! Cell configuration (`calibration/cells/NAME.toml`): parsed once, validated, then immutable.
//! This version carries the vision part of a cell: camera, work plane, part library and vision
//! parameters. Paths are relative to the cell file.

use crate::geometry::camera::CameraModel;
use crate::geometry::frames::{Base, Camera, Plane, Transform};
use crate::geometry::rays::RayMap;
use crate::parts::PartLibrary;
use crate::vision::threshold::Method;
pub use plane::{PlaneError, WorkPlane, PLANE_AGREE_M, PLANE_AGREE_RAD};
use raw::RawCell;

pub mod cameras;
pub mod file;
pub mod modbus;
mod plane;
mod raw;
mod robot;
mod tags;
pub use tags::{smallest_tag_px, COARSE_MAX_DECIMATE, COARSE_MIN_CELL_PX};
pub mod uncertainty;
mod vision;
use std::path::{Path, PathBuf};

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
    /// σ of each joint's reading at capture (rad, or m for prismatic joints): enters the hand pose's
    /// σ for eye-in-hand cells, whose camera pose comes from the joints (`mounting.joint_sigma_deg`).
    pub joint_sigma: Vec<f64>,
}

/// Where the detector looks for tags.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TagSearch {
    /// The whole image, at `tags.decimate`.
    #[default]
    Image,
    /// Only inside the bounding box of the threshold's foreground (grown by
    /// `FOREGROUND_MARGIN_PX`). Valid when every tag is printed on something the threshold marks as
    /// foreground (white paper or white parts on a darker table); then detection skips the empty
    /// table.
    Foreground,
    /// Two passes (`DetectorConfig::coarse_decimate`): tags found on a coarser decimation give
    /// columns of the image, and only those are searched at `tags.decimate`. Either polarity, any
    /// table; finds every tag large enough for the coarse pass (`tags.search = "auto"` enables it
    /// only where the cell's geometry guarantees that).
    Candidates,
}

impl TagSearch {
    pub fn name(self) -> &'static str {
        match self {
            TagSearch::Image => "image",
            TagSearch::Foreground => "foreground",
            TagSearch::Candidates => "candidates",
        }
    }
}

/// AprilTag settings of a cell.
#[derive(Debug, Clone, Default)]
pub struct TagsConfig {
    pub detector: crate::vision::DetectorConfig,
    pub default_size_m: Option<f64>,
    pub sizes: std::collections::BTreeMap<usize, f64>,
    pub corner_sigma_px: Option<f64>,
    pub on_plane: bool,
    /// Where tags are searched for (`tags.search`; `auto` resolved at load).
    pub search: TagSearch,
    /// Why the search is what it is (for `auto`: the smallest tag the cell's geometry allows, and
    /// the coarse decimation it affords, or why the whole image is searched).
    pub search_note: String,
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
    /// Holes enclosing less than this (px²) are taken for noise and filled.
    pub min_hole_area_px: f64,
    pub eight_connected: bool,
    pub max_pixels: u64,
    /// See `vision.max_edge_density` (`vision::blobs::edge_density`).
    pub max_edge_density: f64,
    /// `vision.damaged_images`: what a damaged PNG/JPEG gets (`vision::integrity`).
    pub damaged_images: crate::vision::image::DamagedImages,
    /// `vision.background`: the camera's reference image of the empty table, decoded at load.
    pub background: Option<std::sync::Arc<crate::vision::GreyImage>>,
}

/// A loaded cell.
pub struct Cell {
    pub file: PathBuf,
    /// The camera calibration file the cell names (where `POST /v1/calibrate/camera` writes).
    pub camera_file: PathBuf,
    /// The camera file as the cell names it (relative to the cell's folder), for answers.
    pub camera_ref: String,
    pub camera: CameraModel,
    /// The work plane, fixed in the camera or in the robot base (see [`WorkPlane`]).
    pub plane: WorkPlane,
    pub parts: PartLibrary,
    pub vision: VisionConfig,
    pub tags: TagsConfig,
    /// Robot, mounting, tool, gripper and safety; None for a vision-only cell.
    pub robot: Option<RobotCell>,
    /// Hash (FNV-1a, hex) of every configuration file's bytes, by file name.
    pub hashes: Vec<(String, String)>,
    /// Undistortion map of the camera, built once at load (used by the renderer).
    pub rays: std::sync::OnceLock<RayMap>,
    /// Camera sources (`[[cameras]]`), in file order.
    pub cameras: Vec<cameras::CameraSource>,
    /// The Modbus TCP server (`[modbus]`); none: no Modbus.
    pub modbus: Option<modbus::ModbusConfig>,
    /// The calibrations' stated uncertainty (camera, mounting, plane), for the picks' σ budget.
    pub uncertainty: uncertainty::CalibrationUncertainty,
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

/// The folders a cell's file references are looked up in after its own (see `KeyErr::find`):
/// this project's `calibration/`, then `$WORKCELL_DATA`'s folders.
pub fn search_dirs() -> Vec<PathBuf> {
    let mut out = vec![PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("calibration")];
    if let Some(v) = std::env::var_os("WORKCELL_DATA") {
        out.extend(std::env::split_paths(&v).filter(|p| !p.as_os_str().is_empty()));
    }
    out
}

/// Where a key error points: the file, and the folder every referenced file must stay inside
/// (for cell text that arrives over the network).
pub(crate) struct KeyErr {
    file: String,
    root: Option<PathBuf>,
}

impl KeyErr {
    pub(crate) fn err(&self, key: &str, reason: String) -> CellError {
        CellError::Key {
            file: self.file.clone(),
            key: key.into(),
            reason,
        }
    }

    /// Where a file the cell names is: beside the cell (relative to its folder); for a cell read
    /// from disk that lacks it there, the same relative path in this project's `calibration/`
    /// folder (as built), then in each folder of `$WORKCELL_DATA` (`:`-separated). A cell posted over
    /// HTTP (confined) only ever looks beside itself.
    pub(crate) fn find(&self, dir: &Path, rel: &Path) -> PathBuf {
        let beside = dir.join(rel);
        if beside.exists() || self.root.is_some() || rel.is_absolute() {
            return beside;
        }
        search_dirs()
            .into_iter()
            .map(|d| d.join(rel))
            .find(|p| p.exists())
            .unwrap_or(beside)
    }

    /// Refuses a referenced file outside the confining folder (when there is one).
    pub(crate) fn confined(&self, key: &str, path: &Path) -> Result<(), CellError> {
        let Some(root) = &self.root else { return Ok(()) };
        let inside = std::fs::canonicalize(path).is_ok_and(|p| p.starts_with(root));
        if inside {
            Ok(())
        } else {
            Err(self.err(
                key,
                "the file must exist inside the served calibration folder".into(),
            ))
        }
    }
}

/// A camera file read: its model, its intrinsics' σ when it states them, and its bytes.
type CameraFile = (CameraModel, Option<[f64; uncertainty::INTRINSICS]>, Vec<u8>);

/// The camera file (inside the confining folder, when there is one): the camera, the σ it states, and
/// its bytes (for the hash) — all from one read, so they agree.
fn camera_file(path: &Path, at: &KeyErr) -> Result<CameraFile, CellError> {
    at.confined("camera", path)?;
    let err = |reason: String| at.err("camera", reason);
    let text = file::read_config_text(path, file::MAX_TEXT_BYTES).map_err(|e| err(e.to_string()))?;
    let name = path.display().to_string();
    let camera = CameraModel::from_yaml_str(&text, &name).map_err(|e| err(e.to_string()))?;
    let sigma = uncertainty::intrinsics_sigma(&text, &name).map_err(err)?;
    Ok((camera, sigma, text.into_bytes()))
}

/// The part library file (inside the confining folder, when there is one) and its bytes.
fn parts_file(path: &Path, at: &KeyErr) -> Result<(PartLibrary, Option<Vec<u8>>), CellError> {
    at.confined("parts", path)?;
    let err = |reason: String| at.err("parts", reason);
    let text = file::read_config_text(path, file::MAX_TEXT_BYTES).map_err(|e| err(e.to_string()))?;
    let parts =
        PartLibrary::from_toml_str(&text, &path.display().to_string()).map_err(|e| err(e.to_string()))?;
    Ok((parts, Some(text.into_bytes())))
}

/// A checked cell's error with the files it names relative to the cell's folder (`dir`): answers
/// over HTTP carry no absolute paths.
fn relative(e: CellError, dir: &Path) -> CellError {
    let CellError::Key { file, key, reason } = e;
    let prefix = format!("{}/", dir.display());
    CellError::Key {
        file: file.replace(&prefix, ""),
        key,
        reason: reason.replace(&prefix, ""),
    }
}

/// `vision.background`, the reference image of the empty table (as large as the camera's images;
/// its hash joins `hashes`), into `vision`; the `difference` threshold needs one.
fn background_image(
    raw: &RawCell,
    dir: &Path,
    vision: &mut VisionConfig,
    camera: &CameraModel,
    hashes: &mut Vec<(String, String)>,
    at: &KeyErr,
) -> Result<(), CellError> {
    let key_err = |key: &str, reason: String| at.err(key, reason);
    if let Some(rel) = &raw.vision.background {
        let p = dir.join(rel);
        at.confined("vision.background", &p)?;
        let bytes = file::read_config_file(&p, file::MAX_IMAGE_BYTES)
            .map_err(|e| key_err("vision.background", e.to_string()))?;
        let img = crate::vision::image::decode_checked(&bytes, vision.max_pixels)
            .map_err(|e| key_err("vision.background", e.to_string()))?;
        if img.width != camera.width_px as usize || img.height != camera.height_px as usize {
            return Err(key_err(
                "vision.background",
                format!(
                    "the reference image is {}×{}, the camera {}×{}",
                    img.width, img.height, camera.width_px, camera.height_px
                ),
            ));
        }
        hashes.push((rel.display().to_string(), fnv(&bytes)));
        vision.background = Some(std::sync::Arc::new(img));
    } else if vision.threshold == Method::Difference {
        return Err(key_err(
            "vision.threshold",
            "`difference` needs a reference image of the empty table: vision.background (see `workcell calibrate background`)".into(),
        ));
    }
    Ok(())
}

impl Cell {
    /// Loads and validates a cell file; referenced files are relative to it.
    pub fn load(path: &Path) -> Result<Cell, CellError> {
        let at = KeyErr {
            file: path.display().to_string(),
            root: None,
        };
        let text = file::read_config_text(path, file::MAX_TEXT_BYTES)
            .map_err(|e| at.err("(file)", e.to_string()))?;
        Cell::parse(&text, path, at)
    }

    /// Validates cell text as if it were the file `path` (its references relative to `path`'s
    /// folder), every referenced file inside `root`: how a cell posted over HTTP is checked without
    /// letting it name files elsewhere on the machine. Nothing is written.
    pub fn check_text(text: &str, path: &Path, root: &Path) -> Result<Cell, CellError> {
        let root = std::fs::canonicalize(root).map_err(|e| CellError::Key {
            file: path.display().to_string(),
            key: "(root)".into(),
            reason: e.to_string(),
        })?;
        let at = KeyErr {
            file: path
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default(),
            root: Some(root),
        };
        let dir = path.parent().unwrap_or(Path::new("."));
        Cell::parse(text, path, at).map_err(|e| relative(e, dir))
    }

    fn parse(text: &str, path: &Path, at: KeyErr) -> Result<Cell, CellError> {
        let file = path.display().to_string();
        let key_err = |key: &str, reason: String| at.err(key, reason);
        let mut raw: RawCell =
            toml::from_str(text).map_err(|e| key_err("(parse)", e.message().to_string()))?;
        let dir = path.parent().unwrap_or(Path::new("."));
        let camera_path = at.find(dir, &raw.camera);
        let (camera, intrinsics_sigma, camera_bytes) = camera_file(&camera_path, &at)?;
        let parts_path = raw.parts.as_ref().map(|rel| at.find(dir, rel));
        let (parts, parts_bytes) = match &parts_path {
            Some(p) => parts_file(p, &at)?,
            None => (PartLibrary::default(), None),
        };
        let mut vision = vision::vision_config(&raw.vision, &at)?;
        let (mut tags, auto_search) = tags::tags_config(raw.tags.take(), &at)?;
        // Files by the names the cell gives them (relative to its folder): answers carry no
        // absolute paths.
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or(file);
        let mut hashes = vec![(name, fnv(text.as_bytes()))];
        hashes.push((raw.camera.display().to_string(), fnv(&camera_bytes)));
        if let (Some(rel), Some(b)) = (&raw.parts, &parts_bytes) {
            hashes.push((rel.display().to_string(), fnv(b)));
        }
        background_image(&raw, dir, &mut vision, &camera, &mut hashes, &at)?;
        let robot = robot::robot_cell(&raw, dir, &parts, &mut hashes, &at)?;
        let plane = plane::work_plane(&raw, robot.as_ref(), &at)?;
        let uncertainty = uncertainty::CalibrationUncertainty {
            intrinsics_sigma,
            mounting: robot::mounting_covariance(&raw, &at)?,
            plane: plane::plane_covariance(&raw, &plane, &at)?,
        };
        if auto_search {
            tags::resolve_auto_search(&mut tags, &camera, &plane).map_err(|e| key_err("tags.search", e))?;
        }
        let cameras = cameras::camera_sources(&raw.cameras, dir, &at)?;
        let camera_ids: Vec<&str> = cameras.iter().map(|c| c.id.as_str()).collect();
        let modbus = match &raw.modbus {
            Some(m) => Some(modbus::modbus(m, &camera_ids, &at)?),
            None => None,
        };
        Ok(Cell {
            cameras,
            modbus,
            uncertainty,
            camera_ref: raw.camera.display().to_string(),
            camera_file: std::fs::canonicalize(&camera_path).unwrap_or_else(|_| camera_path.clone()),
            robot,
            hashes,
            tags,
            file: path.to_path_buf(),
            camera,
            plane,
            parts,
            vision,
            rays: std::sync::OnceLock::new(),
        })
    }

    /// The work plane in the camera frame for an image taken at joint state `capture` (rad / m):
    /// fixed for eye-to-hand and vision-only cells; for eye-in-hand cells
    /// `(base_from_flange(capture) · flange_from_camera)⁻¹ · base_from_plane`.
    pub fn camera_from_plane(&self, capture: Option<&[f64]>) -> Result<Transform<Camera, Plane>, PlaneError> {
        match self.plane {
            WorkPlane::InCamera(t) => Ok(t),
            WorkPlane::InBase(base_from_plane) => {
                Ok(self.base_from_camera(capture)?.inverse() * base_from_plane)
            }
            WorkPlane::Unset => Err(PlaneError::NoPlane),
        }
    }

    /// The camera in the robot base at joint state `capture`: fixed for eye-to-hand, through FK for
    /// eye-in-hand (which needs `capture`). `CaptureRequired` for a cell without a robot side.
    pub fn base_from_camera(&self, capture: Option<&[f64]>) -> Result<Transform<Base, Camera>, PlaneError> {
        let rc = self.robot.as_ref().ok_or(PlaneError::NoRobot)?;
        match rc.mounting {
            Mounting::EyeToHand { base_from_camera } => Ok(base_from_camera),
            Mounting::EyeInHand { flange_from_camera } => {
                let q = capture.ok_or(PlaneError::CaptureRequired)?;
                Ok(crate::kinematics::fk(&rc.robot, q)? * flange_from_camera)
            }
        }
    }

    /// Whether images of this cell need the joint state at capture (eye-in-hand).
    pub fn needs_capture_joints(&self) -> bool {
        matches!(self.plane, WorkPlane::InBase(_))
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
