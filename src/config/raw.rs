//! The cell file as serde reads it: raw sections, converted into validated types by the sibling
//! modules (one conversion per section).

use serde::Deserialize;
use std::path::PathBuf;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawVision {
    #[serde(default = "default_threshold")]
    pub threshold: toml::Value,
    #[serde(default)]
    pub invert: bool,
    #[serde(default = "default_min_area")]
    pub min_area_px: u32,
    #[serde(default = "default_conn")]
    pub connectivity: u8,
    #[serde(default = "default_max_pixels")]
    pub max_pixels: u64,
    /// Frames whose threshold mask has more edges per pixel pair than this are refused as texture or
    /// noise (422 UNANALYSABLE_IMAGE) before any blob or tag work.
    #[serde(default = "default_max_edge_density")]
    pub max_edge_density: f64,
    /// `reject` (default: a damaged PNG/JPEG is 400) or `warn` (analysed with a warning, no pick).
    #[serde(default = "default_damaged_images")]
    pub damaged_images: String,
    /// `flatten` / `auto`: half the side of the square the illumination is estimated with (px);
    /// wider than the widest part seen in the image.
    #[serde(default = "default_flatten_radius")]
    pub flatten_radius_px: u32,
    /// Holes enclosing less than this (px²) are noise, filled (a real hole is far larger).
    #[serde(default = "default_min_hole_area")]
    pub min_hole_area_px: f64,
    /// A reference image of the empty table (PNG or JPEG, relative to the cell file), written by
    /// `workcell calibrate background`: `threshold = "difference"` needs it, `auto` uses it.
    #[serde(default)]
    pub background: Option<PathBuf>,
}
fn default_threshold() -> toml::Value {
    toml::Value::String("otsu".into())
}

impl Default for RawVision {
    /// A cell without `[vision]`: every key at its default (Otsu's threshold).
    fn default() -> Self {
        // cannot fire: an empty table deserialises, every key having a default.
        toml::from_str("").expect("every [vision] key has a default")
    }
}
fn default_min_hole_area() -> f64 {
    20.0
}
fn default_flatten_radius() -> u32 {
    64
}
fn default_damaged_images() -> String {
    "reject".into()
}
fn default_min_area() -> u32 {
    300
}
fn default_conn() -> u8 {
    8
}
fn default_max_edge_density() -> f64 {
    0.15
}
fn default_max_pixels() -> u64 {
    crate::vision::image::DEFAULT_MAX_PIXELS
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawBundleTag {
    pub id: usize,
    pub size_m: f64,
    pub bundle_from_tag: Vec<Vec<f64>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawBundle {
    pub name: String,
    pub tags: Vec<RawBundleTag>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawTags {
    #[serde(default = "default_family")]
    pub family: String,
    #[serde(default = "default_one")]
    pub decimate: f32,
    #[serde(default)]
    pub sigma: f32,
    #[serde(default = "default_true")]
    pub refine_edges: bool,
    #[serde(default = "default_hamming")]
    pub max_hamming: usize,
    #[serde(default = "default_threads")]
    pub threads: u8,
    #[serde(default = "default_white_black")]
    pub min_white_black_diff: u8,
    pub coarse_decimate: Option<f32>,
    /// Size for ids not in `sizes`; without it an unlisted id gets no pose (a warning).
    pub default_size_m: Option<f64>,
    #[serde(default)]
    pub sizes: std::collections::BTreeMap<String, f64>,
    pub corner_sigma_px: Option<f64>,
    /// Tags lie on the work plane: its normal is the prior for ambiguous poses.
    #[serde(default)]
    pub on_plane: bool,
    /// "auto" (default), "image", "foreground" or "candidates".
    #[serde(default = "default_search")]
    pub search: String,
    #[serde(default)]
    pub bundles: Vec<RawBundle>,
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
    "auto".into()
}
fn default_white_black() -> u8 {
    5
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawMounting {
    /// "eye_to_hand" (needs base_from_camera) or "eye_in_hand" (needs flange_from_camera).
    pub kind: String,
    pub base_from_camera: Option<Vec<Vec<f64>>>,
    pub flange_from_camera: Option<Vec<Vec<f64>>>,
    /// σ of a joint reading at capture: degrees for revolute joints, mm for prismatic ones (default
    /// `DEFAULT_JOINT_SIGMA_DEG`).
    pub joint_sigma_deg: Option<f64>,
    /// 6×6 covariance of the mounting (see `config::uncertainty`); the one that matches `kind`.
    pub base_from_camera_covariance: Option<Vec<Vec<f64>>>,
    pub flange_from_camera_covariance: Option<Vec<Vec<f64>>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawSafety {
    /// Workspace box in the base frame: [[x_min, y_min, z_min], [x_max, y_max, z_max]] (m), for the TCP.
    pub workspace_box_m: [[f64; 3]; 2],
    /// Pre-grasp distance along the grasp's −z (m).
    pub approach_m: f64,
    /// Largest acceptable hand-pose σ.
    pub max_position_sigma_m: f64,
    pub max_rotation_sigma_rad: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawTagged {
    pub tag: usize,
    pub object: String,
    pub object_from_tag: Vec<Vec<f64>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawCell {
    pub camera: PathBuf,
    /// The part library; none: a cell that only locates tags (no part analysis).
    pub parts: Option<PathBuf>,
    /// The work plane in the camera frame (eye-to-hand and vision-only cells).
    pub camera_from_plane: Option<Vec<Vec<f64>>>,
    /// The work plane in the robot base (required for eye-in-hand cells).
    pub base_from_plane: Option<Vec<Vec<f64>>>,
    /// 3×3 covariance of the plane (tilt x, tilt y, offset; see `config::uncertainty`), for the one
    /// of the two plane keys the cell uses.
    pub camera_from_plane_covariance: Option<Vec<Vec<f64>>>,
    pub base_from_plane_covariance: Option<Vec<Vec<f64>>>,
    #[serde(default)]
    pub vision: RawVision,
    pub tags: Option<RawTags>,
    pub robot: Option<String>,
    pub mounting: Option<RawMounting>,
    pub world_from_base: Option<Vec<Vec<f64>>>,
    pub flange_from_tcp: Option<Vec<Vec<f64>>>,
    pub gripper: Option<PathBuf>,
    pub safety: Option<RawSafety>,
    #[serde(default)]
    pub tagged_objects: Vec<RawTagged>,
    /// Vendor pose format in pick plans (abb, kuka, fanuc, ur).
    pub vendor_format: Option<String>,
    #[serde(default)]
    pub cameras: Vec<RawCameraSource>,
    pub modbus: Option<super::modbus::RawModbus>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawCameraSource {
    pub id: String,
    pub source: String,
    pub path: Option<PathBuf>,
    /// folder: one frame per interval; video files: the pace (default: the file's frame rate).
    pub interval_ms: Option<u64>,
    #[serde(default = "default_true", rename = "loop")]
    pub looping: bool,
    #[serde(default = "default_keep")]
    pub keep: usize,
    #[serde(default)]
    pub max_frame_age_ms: u64,
    /// genicam: the Aravis device id, or an IP address; none: the first camera found.
    pub device: Option<String>,
    /// genicam: `mono8` or a Bayer 8-bit format (turned grey).
    pub pixel_format: Option<String>,
    pub exposure_us: Option<f64>,
    pub gain_db: Option<f64>,
    /// genicam: `free` (default), `software` or `hardware`.
    pub trigger: Option<String>,
    /// genicam: free-running frame rate (default: the camera's).
    pub frame_rate_hz: Option<f64>,
    /// genicam: sensor region [x, y, width, height] (default: the camera's).
    pub region_px: Option<[u32; 4]>,
    /// video: a file path (relative to the cell file), an RTSP/HTTP URL or a GStreamer pipeline.
    pub url: Option<String>,
    /// video: a camera device index (`/dev/videoN`).
    pub device_index: Option<u32>,
}
fn default_keep() -> usize {
    4
}
