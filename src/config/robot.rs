//! The robot side of a cell: robot, mounting, world and tool transforms, gripper, safety, tagged
//! objects, vendor format.

use super::raw::{RawCell, RawMounting};
use super::{fnv, CellError, KeyErr, Mounting, RobotCell, Safety, TaggedObject};
use crate::geometry::frames::Transform;
use crate::parts::PartLibrary;
use std::path::Path;

/// σ of a joint reading when the cell does not say (deg, or mm for prismatic joints): a 20-bit
/// absolute encoder resolves 0.0003°, gear backlash and elasticity of a small arm add about ten times
/// that at the joint.
pub const DEFAULT_JOINT_SIGMA_DEG: f64 = 0.003;

/// The longest pre-grasp back-off (`safety.approach_m`): 1 m, beyond the reach of the arms this
/// drives, so a larger value is a unit mistake (mm for m) rather than a plan.
pub const MAX_APPROACH_M: f64 = 1.0;

/// The cell's robot: a path (`.toml`, or with a `/`) is a robot file relative to the cell file; a
/// name is `NAME.toml` in the robots folder beside the cells, else a robot shipped with workcell.
/// Files are read through [`super::file`] (regular files under the cap only).
fn robot_file(rname: &str, dir: &Path, at: &KeyErr) -> Result<crate::kinematics::Robot, CellError> {
    let key_err = |reason: String| at.err("robot", reason);
    let is_path = rname.ends_with(".toml") || rname.contains('/');
    let named = dir.join("../robots").join(format!("{rname}.toml"));
    let rpath = if is_path {
        let p = at.find(dir, Path::new(rname));
        at.confined("robot", &p)?;
        p
    } else if is_robot_name(rname) && std::fs::symlink_metadata(&named).is_ok() {
        named
    } else {
        return crate::kinematics::Robot::resolve(rname, &dir.join("../robots"))
            .map_err(|e| key_err(e.to_string()));
    };
    let text = super::file::read_config_text(&rpath, super::file::MAX_TEXT_BYTES)
        .map_err(|e| key_err(e.to_string()))?;
    crate::kinematics::Robot::from_toml_str(&text, &rpath.display().to_string())
        .map_err(|e| key_err(e.to_string()))
}

/// A robot name as `Robot::resolve` takes it: ASCII letters, digits, `_` and `-`.
fn is_robot_name(s: &str) -> bool {
    !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
}

/// The validated robot side (None for a vision-only cell); the gripper file's hash joins `hashes`.
pub(super) fn robot_cell(
    raw: &RawCell,
    dir: &Path,
    parts: &PartLibrary,
    hashes: &mut Vec<(String, String)>,
    at: &KeyErr,
) -> Result<Option<RobotCell>, CellError> {
    let key_err = |key: &str, reason: String| at.err(key, reason);
    let Some(rname) = &raw.robot else {
        return Ok(None);
    };
    let robot = robot_file(rname, dir, at)?;
    let m = raw
        .mounting
        .as_ref()
        .ok_or_else(|| key_err("mounting", "required with `robot`".into()))?;
    let mounting = mounting(m, at)?;
    let world_from_base = match &raw.world_from_base {
        None => Transform::identity(),
        Some(rows) => Transform::from_nested(rows).map_err(|e| key_err("world_from_base", e.to_string()))?,
    };
    let flange_from_tcp = Transform::from_nested(
        raw.flange_from_tcp
            .as_ref()
            .ok_or_else(|| key_err("flange_from_tcp", "required with `robot`".into()))?,
    )
    .map_err(|e| key_err("flange_from_tcp", e.to_string()))?;
    let gripper = gripper_file(raw, dir, hashes, at)?;
    let safety = safety(raw, at)?;
    let tagged = tagged_objects(raw, parts, at)?;
    let joint_sigma = joint_sigma(m, &robot, at)?;
    let vendor_format = match &raw.vendor_format {
        None => crate::geometry::frames::VendorFormat::Abb,
        Some(v) => crate::geometry::frames::VendorFormat::parse(v)
            .ok_or_else(|| key_err("vendor_format", format!("`{v}` is not abb, kuka, fanuc or ur")))?,
    };
    Ok(Some(RobotCell {
        robot,
        mounting,
        world_from_base,
        flange_from_tcp,
        gripper,
        safety,
        tagged_objects: tagged,
        vendor_format,
        joint_sigma,
    }))
}

/// `[mounting]`: the camera's transform of the chosen kind (and not the other one).
fn mounting(m: &RawMounting, at: &KeyErr) -> Result<Mounting, CellError> {
    let key_err = |key: &str, reason: String| at.err(key, reason);
    let mounting =
        match m.kind.as_str() {
            "eye_to_hand" => Mounting::EyeToHand {
                base_from_camera: Transform::from_nested(m.base_from_camera.as_ref().ok_or_else(|| {
                    key_err("mounting.base_from_camera", "required for eye_to_hand".into())
                })?)
                .map_err(|e| key_err("mounting.base_from_camera", e.to_string()))?,
            },
            "eye_in_hand" => Mounting::EyeInHand {
                flange_from_camera: Transform::from_nested(m.flange_from_camera.as_ref().ok_or_else(
                    || key_err("mounting.flange_from_camera", "required for eye_in_hand".into()),
                )?)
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
    Ok(mounting)
}

/// The gripper controller file (relative to `dir`, inside the cell's root); its hash joins `hashes`.
fn gripper_file(
    raw: &RawCell,
    dir: &Path,
    hashes: &mut Vec<(String, String)>,
    at: &KeyErr,
) -> Result<crate::fuzzy::gripper::Gripper, CellError> {
    let key_err = |key: &str, reason: String| at.err(key, reason);
    let gpath = at.find(
        dir,
        raw.gripper
            .as_ref()
            .ok_or_else(|| key_err("gripper", "required with `robot`".into()))?,
    );
    at.confined("gripper", &gpath)?;
    let gbytes = super::file::read_config_text(&gpath, crate::fuzzy::MAX_FILE_BYTES)
        .map_err(|e| key_err("gripper", e.to_string()))?;
    let gripper = crate::fuzzy::gripper::Gripper::from_toml_str(&gbytes, &gpath.display().to_string())
        .map_err(|e| key_err("gripper", e.to_string()))?;
    if let Some(rel) = raw.gripper.as_ref() {
        hashes.push((rel.display().to_string(), fnv(gbytes.as_bytes())));
    }
    Ok(gripper)
}

/// `[safety]`: a workspace box, the pre-grasp back-off and the σ limits.
fn safety(raw: &RawCell, at: &KeyErr) -> Result<Safety, CellError> {
    let key_err = |key: &str, reason: String| at.err(key, reason);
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
    if !(0.0..=MAX_APPROACH_M).contains(&sf.approach_m) {
        return Err(key_err(
            "safety.approach_m",
            format!(
                "must be 0–{MAX_APPROACH_M} m (the pre-grasp back-off), got {:?}",
                sf.approach_m
            ),
        ));
    }
    if !(sf.max_position_sigma_m > 0.0 && sf.max_rotation_sigma_rad > 0.0) {
        return Err(key_err("safety", "σ limits > 0 are required".into()));
    }
    Ok(Safety {
        workspace_min_m: lo,
        workspace_max_m: hi,
        approach_m: sf.approach_m,
        max_position_sigma_m: sf.max_position_sigma_m,
        max_rotation_sigma_rad: sf.max_rotation_sigma_rad,
    })
}

/// `[[tagged_objects]]`: parts of the library located by a tag.
fn tagged_objects(raw: &RawCell, parts: &PartLibrary, at: &KeyErr) -> Result<Vec<TaggedObject>, CellError> {
    let key_err = |key: &str, reason: String| at.err(key, reason);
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
    Ok(tagged)
}

/// σ of each joint's reading (rad, or m for prismatic joints) from `mounting.joint_sigma_deg`.
fn joint_sigma(
    m: &RawMounting,
    robot: &crate::kinematics::Robot,
    at: &KeyErr,
) -> Result<Vec<f64>, CellError> {
    let sigma_user = m.joint_sigma_deg.unwrap_or(DEFAULT_JOINT_SIGMA_DEG);
    if !(sigma_user.is_finite() && (0.0..=10.0).contains(&sigma_user)) {
        return Err(at.err(
            "mounting.joint_sigma_deg",
            format!("must be in [0, 10] (deg, or mm for prismatic joints), got {sigma_user}"),
        ));
    }
    Ok(robot
        .joints
        .iter()
        .map(|j| match j.kind {
            crate::kinematics::JointType::Revolute => sigma_user.to_radians(),
            crate::kinematics::JointType::Prismatic => sigma_user * 1e-3,
        })
        .collect())
}

/// The mounting's covariance key that matches `mounting.kind` (the other one is refused).
pub(super) fn mounting_covariance(
    raw: &RawCell,
    at: &KeyErr,
) -> Result<Option<super::uncertainty::Cov6>, CellError> {
    let Some(m) = &raw.mounting else {
        return Ok(None);
    };
    let eye_in_hand = m.kind == "eye_in_hand";
    let (mine, theirs, key, other) = if eye_in_hand {
        (
            &m.flange_from_camera_covariance,
            &m.base_from_camera_covariance,
            "mounting.flange_from_camera_covariance",
            "mounting.base_from_camera_covariance",
        )
    } else {
        (
            &m.base_from_camera_covariance,
            &m.flange_from_camera_covariance,
            "mounting.base_from_camera_covariance",
            "mounting.flange_from_camera_covariance",
        )
    };
    if theirs.is_some() {
        return Err(at.err(
            other,
            format!("does not match mounting.kind = \"{}\"; use `{key}`", m.kind),
        ));
    }
    mine.as_ref()
        .map(|rows| super::uncertainty::mounting(rows, key, at))
        .transpose()
}
