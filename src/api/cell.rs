//! `GET /v1/cell`: what the service loaded.

use crate::config::modbus::{Encoding, ModbusConfig, WordOrder};
use crate::config::{Cell, Mounting, RobotCell, WorkPlane};
use serde::Serialize;
use serde_json::{json, Value};

/// The camera's size and focal lengths.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CameraSummary {
    pub fx_px: f64,
    pub fy_px: f64,
    pub height_px: u32,
    pub width_px: u32,
}

/// A configuration file and its FNV-1a 64 hash.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FileHash {
    pub file: String,
    pub fnv1a64: String,
}

/// The loaded cell (fields in alphabetical order, as the answer has always had them).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CellSummary {
    pub camera: CameraSummary,
    pub file: String,
    pub files: Vec<FileHash>,
    pub parts: Vec<String>,
    pub robot: Option<String>,
    pub tag_family: &'static str,
    /// Where tags are searched for: `image`, `foreground` or `candidates` (`tags.search = "auto"`
    /// resolved at load).
    pub tag_search: &'static str,
    /// The coarse pass's decimation of `candidates`; null otherwise.
    pub tag_coarse_decimate: Option<f32>,
    /// Why the search is what it is.
    pub tag_search_note: String,
}

impl From<&Cell> for CellSummary {
    fn from(c: &Cell) -> Self {
        CellSummary {
            camera: CameraSummary {
                fx_px: c.camera.fx_px,
                fy_px: c.camera.fy_px,
                height_px: c.camera.height_px,
                width_px: c.camera.width_px,
            },
            // The cell file's name: answers carry no absolute paths.
            file: c
                .file
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default(),
            files: c
                .hashes
                .iter()
                .map(|(f, h)| FileHash {
                    file: f.clone(),
                    fnv1a64: h.clone(),
                })
                .collect(),
            parts: c.parts.parts.iter().map(|p| p.name.clone()).collect(),
            robot: c.robot.as_ref().map(|r| r.robot.name.clone()),
            tag_family: c.tags.detector.family.name(),
            tag_search: c.tags.search.name(),
            tag_coarse_decimate: c.tags.detector.coarse_decimate,
            tag_search_note: c.tags.search_note.clone(),
        }
    }
}

/// Validates cell text as a sibling of the served cell (its references resolve from the served
/// cell's folder and must stay inside the calibration folder above it): the summary of the cell it
/// would load, or `BAD_CONFIG` with the file and key. Nothing is loaded into the service.
pub fn check_cell(served: &Cell, text: &str) -> Result<CellSummary, super::Error> {
    let dir = served.file.parent().unwrap_or(std::path::Path::new("."));
    let root = dir.parent().unwrap_or(dir);
    let checked = Cell::check_text(text, &dir.join("(posted cell).toml"), root)?;
    Ok(CellSummary::from(&checked))
}

/// `POST /v1/cell/reload`: the cell now in effect and which of its files changed (by hash).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReloadAnswer {
    pub cell: CellSummary,
    /// Files (as the cell names them) whose content differs from the cell that was in effect, or
    /// that the new cell names and the old one did not; sorted.
    pub changed: Vec<String>,
}

/// Loads the served cell's file again, with every file it names: the new cell and what changed,
/// or `BAD_CONFIG` with the file and key (paths relative to the cell's folder) — the caller keeps
/// the running cell then.
pub fn reload_cell(current: &Cell) -> Result<(Cell, ReloadAnswer), super::Error> {
    let new = Cell::load(&current.file).map_err(|e| {
        let mut err = super::Error::from(e);
        if let Some(dir) = current.file.parent() {
            err.message = err.message.replace(&format!("{}/", dir.display()), "");
        }
        err
    })?;
    let old: std::collections::BTreeMap<&str, &str> = current
        .hashes
        .iter()
        .map(|(f, h)| (f.as_str(), h.as_str()))
        .collect();
    let mut changed: Vec<String> = new
        .hashes
        .iter()
        .filter(|(f, h)| old.get(f.as_str()) != Some(&h.as_str()))
        .map(|(f, _)| f.clone())
        .collect();
    changed.sort();
    let answer = ReloadAnswer {
        cell: CellSummary::from(&new),
        changed,
    };
    Ok((new, answer))
}

/// Every setting of a loaded cell as it takes effect — defaults filled in, `auto` choices resolved,
/// files named as the cell names them (`workcell cell check`). Floats as loaded; enums by name.
pub fn resolved_cell(c: &Cell) -> serde_json::Value {
    let summary = CellSummary::from(c);
    json!({
        "file": summary.file,
        "files": summary.files,
        "camera": camera_settings(c),
        "plane": plane_settings(c),
        // What the calibration files state about their own uncertainty (null: not stated).
        "uncertainty": {
            "intrinsics_sigma": c.uncertainty.intrinsics_sigma,
            "mounting_covariance": c.uncertainty.mounting.as_ref().map(crate::config::uncertainty::rows),
            "plane_covariance": c.uncertainty.plane.as_ref().map(crate::config::uncertainty::rows),
        },
        "parts": c.parts.parts.iter().map(|p| p.name.clone()).collect::<Vec<_>>(),
        "part_analysis": !c.parts.parts.is_empty(),
        "part_library": part_library(c),
        "vision": vision_settings(c),
        "tags": tag_settings(c),
        "robot": c.robot.as_ref().map(robot_settings),
        "cameras": c.cameras.iter().map(|s| s.id.clone()).collect::<Vec<_>>(),
        "modbus": c.modbus.as_ref().map(|m| modbus_settings(c, m)),
    })
}

/// The camera file and its model.
fn camera_settings(c: &Cell) -> Value {
    json!({
        "file": c.camera_ref,
        "fx_px": c.camera.fx_px, "fy_px": c.camera.fy_px, "cx_px": c.camera.cx_px, "cy_px": c.camera.cy_px,
        "distortion": c.camera.distortion, "width_px": c.camera.width_px, "height_px": c.camera.height_px,
    })
}

/// The work plane and the frame it is fixed in; null when unset.
fn plane_settings(c: &Cell) -> Value {
    match &c.plane {
        WorkPlane::InCamera(p) => json!({"fixed_in": "camera", "camera_from_plane": p.to_rows()}),
        WorkPlane::InBase(p) => json!({"fixed_in": "base", "base_from_plane": p.to_rows()}),
        WorkPlane::Unset => json!(null),
    }
}

/// Each part's top face in its object frame (origin at the centroid, x along the principal axis), as
/// recognition expects it: what a viewer draws.
fn part_library(c: &Cell) -> Value {
    json!(c.parts.parts.iter().map(|p| json!({
        "name": p.name,
        "outline_m": p.outer,
        "holes_m": p.holes,
        "thickness_m": p.thickness_m,
        "width_m": p.width_m,
        "mass_kg": p.mass_kg,
        "fragility": p.fragility,
        "grasps": p.grasps.iter().map(|g| json!({"name": g.name, "object_from_grasp": g.object_from_grasp.to_rows()})).collect::<Vec<_>>(),
    })).collect::<Vec<_>>())
}

/// The image analysis settings.
fn vision_settings(c: &Cell) -> Value {
    let v = &c.vision;
    json!({
        "threshold": format!("{:?}", v.threshold),
        "invert": v.invert,
        "min_area_px": v.min_area_px,
        "min_hole_area_px": v.min_hole_area_px,
        "connectivity": if v.eight_connected { 8 } else { 4 },
        "max_pixels": v.max_pixels,
        "max_edge_density": v.max_edge_density,
        "damaged_images": format!("{:?}", v.damaged_images).to_ascii_lowercase(),
        "background": v.background.is_some(),
    })
}

/// The tag detector, the search as resolved, the sizes and the bundles.
fn tag_settings(c: &Cell) -> Value {
    let t = &c.tags;
    let d = &t.detector;
    json!({
        "family": d.family.name(),
        "decimate": d.decimate,
        "sigma": d.sigma,
        "refine_edges": d.refine_edges,
        "max_hamming": d.max_hamming,
        "threads": d.threads,
        "min_white_black_diff": d.min_white_black_diff,
        "search": t.search.name(),
        "coarse_decimate": d.coarse_decimate,
        "search_note": t.search_note,
        "default_size_m": t.default_size_m,
        "sizes_m": t.sizes.iter().map(|(k, s)| (k.to_string(), *s)).collect::<std::collections::BTreeMap<_, _>>(),
        "corner_sigma_px": t.corner_sigma_px,
        "on_plane": t.on_plane,
        "bundles": t.bundles.iter().map(|b| b.name.clone()).collect::<Vec<_>>(),
    })
}

/// The robot side: the robot, its mounting, frames, gripper, safety and tagged objects.
fn robot_settings(r: &RobotCell) -> Value {
    let mounting = match r.mounting {
        Mounting::EyeToHand { base_from_camera } => {
            json!({"kind": "eye_to_hand", "base_from_camera": base_from_camera.to_rows()})
        }
        Mounting::EyeInHand { flange_from_camera } => {
            json!({"kind": "eye_in_hand", "flange_from_camera": flange_from_camera.to_rows()})
        }
    };
    json!({
        "name": r.robot.name,
        "dof": r.robot.joints.len(),
        "mounting": mounting,
        "world_from_base": r.world_from_base.to_rows(),
        "flange_from_tcp": r.flange_from_tcp.to_rows(),
        "gripper": {"name": r.gripper.system.name, "inputs": r.gripper.system.inputs.len(),
                    "rules": r.gripper.system.rules().count()},
        "safety": {
            "workspace_min_m": r.safety.workspace_min_m,
            "workspace_max_m": r.safety.workspace_max_m,
            "approach_m": r.safety.approach_m,
            "max_position_sigma_m": r.safety.max_position_sigma_m,
            "max_rotation_sigma_rad": r.safety.max_rotation_sigma_rad,
        },
        "tagged_objects": r.tagged_objects.iter().map(|o| json!({"tag": o.tag, "object": o.object})).collect::<Vec<_>>(),
        "vendor_format": format!("{:?}", r.vendor_format).to_ascii_lowercase(),
        "joint_sigma": r.joint_sigma,
    })
}

/// The Modbus server: its address, register map, camera and encoding.
fn modbus_settings(c: &Cell, m: &ModbusConfig) -> Value {
    let (encoding, scale) = match m.encoding {
        Encoding::Float32 => ("float32", json!(null)),
        Encoding::Int32(s) => (
            "int32",
            json!({
                "mm_per_count": s.mm, "deg_per_count": s.deg,
                "orientation_per_count": s.orientation, "n_per_count": s.n,
            }),
        ),
    };
    json!({
        "bind": m.bind.to_string(),
        "unit_id": m.unit_id,
        "register_base": m.register_base,
        "camera": m.camera.clone().or_else(|| c.cameras.first().map(|s| s.id.clone())),
        "encoding": encoding,
        "scale": scale,
        "word_order": match m.word_order {
            WordOrder::Abcd => "ABCD",
            WordOrder::Cdab => "CDAB",
        },
    })
}
