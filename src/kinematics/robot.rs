//! Robot description files (`calibration/robots/NAME.toml`) and the validated [`Robot`].

use super::KinError;
use crate::geometry::frames::{Flange, LastLink, Transform};
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// Joint kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JointType {
    Revolute,
    Prismatic,
}

/// DH convention of the table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DhConvention {
    /// The book's (standard, distal) DH: A = Rz(θ)·Tz(d)·Tx(a)·Rx(α).
    StandardDh,
    /// Craig's modified (proximal) DH: A = Rx(α)·Tx(a)·Rz(θ)·Tz(d); row i holds α_{i−1}, a_{i−1}.
    ModifiedDh,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawJoint {
    #[serde(rename = "type")]
    kind: JointType,
    theta_offset_deg: f64,
    d_m: f64,
    a_m: f64,
    alpha_deg: f64,
    min_deg: Option<f64>,
    max_deg: Option<f64>,
    min_m: Option<f64>,
    max_m: Option<f64>,
    /// Optional weight in the joint-distance ranking (default 1).
    weight: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRobot {
    name: String,
    convention: DhConvention,
    joints: Vec<RawJoint>,
    /// Optional: ^flange T_last as a 4×4 row-major matrix (metres).
    flange_from_last: Option<Vec<Vec<f64>>>,
    /// Optional free-text source of the numbers.
    source: Option<String>,
}

/// One validated joint. Angles in radians, lengths in metres. The DH joint angle is
/// θ = q + theta_offset (revolute) and the offset is d = q + d (prismatic).
#[derive(Debug, Clone, PartialEq)]
pub struct Joint {
    pub kind: JointType,
    pub theta_offset_rad: f64,
    pub d_m: f64,
    pub a_m: f64,
    pub alpha_rad: f64,
    /// Lower limit of q (rad or m).
    pub min: f64,
    /// Upper limit of q (rad or m).
    pub max: f64,
    pub weight: f64,
    pub(crate) sin_alpha: f64,
    pub(crate) cos_alpha: f64,
}

/// A validated serial robot.
#[derive(Debug, Clone)]
pub struct Robot {
    pub name: String,
    pub convention: DhConvention,
    pub joints: Vec<Joint>,
    /// ^flange T_last; identity when the flange is the last DH frame.
    pub flange_from_last: Transform<Flange, LastLink>,
    pub source: Option<String>,
}

/// sin/cos that return exact 0/±1 at multiples of 90° so DH tables with 90° twists are exact.
pub(crate) fn exact_sin_cos(a_rad: f64) -> (f64, f64) {
    let quarter = a_rad / std::f64::consts::FRAC_PI_2;
    let r = quarter.round();
    if (quarter - r).abs() < 1e-12 {
        match (r as i64).rem_euclid(4) {
            0 => (0.0, 1.0),
            1 => (1.0, 0.0),
            2 => (0.0, -1.0),
            _ => (-1.0, 0.0),
        }
    } else {
        a_rad.sin_cos()
    }
}

/// The robots shipped in `calibration/robots`, compiled in: a shipped name resolves for a cell
/// stored anywhere (a file of that name in the robots folder beside the cell's folder still wins).
pub const SHIPPED: [(&str, &str); 4] = [
    ("irb120", include_str!("../../calibration/robots/irb120.toml")),
    ("niku6", include_str!("../../calibration/robots/niku6.toml")),
    ("puma560", include_str!("../../calibration/robots/puma560.toml")),
    ("ur5e", include_str!("../../calibration/robots/ur5e.toml")),
];

/// A joint table entry checked (finite DH values, limits in the kind's units with min < max, a
/// positive weight) and converted to radians; `bad` makes the error of one of its keys.
fn joint(j: &RawJoint, bad: &dyn Fn(&str, String) -> KinError) -> Result<Joint, KinError> {
    for (k, v) in [
        ("theta_offset_deg", j.theta_offset_deg),
        ("d_m", j.d_m),
        ("a_m", j.a_m),
        ("alpha_deg", j.alpha_deg),
    ] {
        if !v.is_finite() {
            return Err(bad(k, format!("must be finite, got {v}")));
        }
    }
    let (min, max) = match j.kind {
        JointType::Revolute => {
            if j.min_m.is_some() || j.max_m.is_some() {
                return Err(bad("min_m", "revolute joints take min_deg/max_deg".into()));
            }
            let lo = j.min_deg.ok_or_else(|| bad("min_deg", "missing".into()))?;
            let hi = j.max_deg.ok_or_else(|| bad("max_deg", "missing".into()))?;
            (lo.to_radians(), hi.to_radians())
        }
        JointType::Prismatic => {
            if j.min_deg.is_some() || j.max_deg.is_some() {
                return Err(bad("min_deg", "prismatic joints take min_m/max_m".into()));
            }
            let lo = j.min_m.ok_or_else(|| bad("min_m", "missing".into()))?;
            let hi = j.max_m.ok_or_else(|| bad("max_m", "missing".into()))?;
            (lo, hi)
        }
    };
    if !(min.is_finite() && max.is_finite() && min < max) {
        return Err(bad(
            "min",
            format!("limits must be finite with min < max, got [{min}, {max}]"),
        ));
    }
    let weight = j.weight.unwrap_or(1.0);
    if !(weight.is_finite() && weight > 0.0) {
        return Err(bad("weight", format!("must be > 0, got {weight}")));
    }
    let alpha_rad = j.alpha_deg.to_radians();
    let (sin_alpha, cos_alpha) = exact_sin_cos(alpha_rad);
    Ok(Joint {
        kind: j.kind,
        theta_offset_rad: j.theta_offset_deg.to_radians(),
        d_m: j.d_m,
        a_m: j.a_m,
        alpha_rad,
        min,
        max,
        weight,
        sin_alpha,
        cos_alpha,
    })
}

impl Robot {
    /// Parses robot TOML; `file` names the source in errors.
    pub fn from_toml_str(text: &str, file: &str) -> Result<Self, KinError> {
        let bad = |key: String, reason: String| KinError::RobotFile {
            file: file.into(),
            key,
            reason,
        };
        let raw: RawRobot = toml::from_str(text).map_err(|e| KinError::RobotFile {
            file: file.into(),
            key: "(parse)".into(),
            reason: e.message().to_string(),
        })?;
        if raw.joints.is_empty() {
            return Err(bad("joints".into(), "at least one joint is required".into()));
        }
        if raw.joints.len() > 12 {
            return Err(bad(
                "joints".into(),
                format!("{} joints is more than the supported 12", raw.joints.len()),
            ));
        }
        let mut joints = Vec::with_capacity(raw.joints.len());
        for (i, j) in raw.joints.iter().enumerate() {
            joints.push(joint(j, &|k, reason| bad(format!("joints[{i}].{k}"), reason))?);
        }
        let flange_from_last = match &raw.flange_from_last {
            None => Transform::identity(),
            Some(rows) => {
                Transform::from_nested(rows).map_err(|e| bad("flange_from_last".into(), e.to_string()))?
            }
        };
        if raw.name.trim().is_empty() {
            return Err(bad("name".into(), "must not be empty".into()));
        }
        Ok(Robot {
            name: raw.name,
            convention: raw.convention,
            joints,
            flange_from_last,
            source: raw.source,
        })
    }

    /// Loads a robot file.
    pub fn load(path: &Path) -> Result<Self, KinError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| KinError::RobotFile {
            file: file.clone(),
            key: "(file)".into(),
            reason: e.to_string(),
        })?;
        Self::from_toml_str(&text, &file)
    }

    /// Resolves `NAME` (a robot file `NAME.toml` in `dir`, else a robot shipped with workcell:
    /// [`SHIPPED`]) or a path to a `.toml` file.
    pub fn resolve(name_or_path: &str, dir: &Path) -> Result<Self, KinError> {
        let as_path = PathBuf::from(name_or_path);
        if name_or_path.ends_with(".toml") || as_path.components().count() > 1 {
            return Self::load(&as_path);
        }
        let valid = !name_or_path.is_empty()
            && name_or_path
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
        let candidate = dir.join(format!("{name_or_path}.toml"));
        if valid && candidate.is_file() {
            return Self::load(&candidate);
        }
        match SHIPPED.iter().find(|(n, _)| valid && *n == name_or_path) {
            Some((n, text)) => Self::from_toml_str(text, &format!("(shipped) {n}.toml")),
            None => Err(KinError::UnknownRobot {
                name: name_or_path.into(),
                known: Self::shipped_names(dir),
            }),
        }
    }

    /// Names of the robot files in `dir` and of the robots compiled in ([`SHIPPED`]), sorted,
    /// without repeats.
    pub fn shipped_names(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .map(|rd| {
                rd.filter_map(|e| e.ok())
                    .filter_map(|e| {
                        let p = e.path();
                        (p.extension()? == "toml")
                            .then(|| p.file_stem().map(|s| s.to_string_lossy().into_owned()))?
                    })
                    .collect()
            })
            .unwrap_or_default();
        v.extend(SHIPPED.iter().map(|(n, _)| n.to_string()));
        v.sort();
        v.dedup();
        v
    }

    /// Number of joints.
    pub fn dof(&self) -> usize {
        self.joints.len()
    }

    /// Joint values as users write them (revolute in degrees, prismatic in metres) → internal units
    /// (radians, metres). Values beyond the chain's joints are dropped; `check_joints` reports the count.
    pub fn joints_from_user(&self, values: &[f64]) -> Vec<f64> {
        values
            .iter()
            .zip(&self.joints)
            .map(|(&v, j)| match j.kind {
                JointType::Revolute => v.to_radians(),
                JointType::Prismatic => v,
            })
            .chain(values.iter().skip(self.dof()).copied())
            .collect()
    }

    /// Internal joint values → the user's units (revolute in degrees, prismatic in metres).
    pub fn joints_to_user(&self, q: &[f64]) -> Vec<f64> {
        q.iter()
            .zip(&self.joints)
            .map(|(&v, j)| match j.kind {
                JointType::Revolute => v.to_degrees(),
                JointType::Prismatic => v,
            })
            .collect()
    }

    /// Checks a joint vector's length and finiteness.
    pub fn check_joints(&self, q: &[f64]) -> Result<(), KinError> {
        if q.len() != self.dof() {
            return Err(KinError::BadJoints {
                expected: self.dof(),
                got: q.len(),
            });
        }
        if let Some((i, v)) = q.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(KinError::NotFinite {
                what: format!("joint {} value {v}", i + 1),
            });
        }
        Ok(())
    }

    /// Smallest distance to a limit over all joints (negative when a joint is outside).
    pub fn limit_margin(&self, q: &[f64]) -> f64 {
        self.joints
            .iter()
            .zip(q)
            .map(|(j, &v)| (v - j.min).min(j.max - v))
            .fold(f64::INFINITY, f64::min)
    }

    /// Sum of |a| and |d| over the chain plus the flange offset: an upper bound on reach (m).
    pub fn reach_bound_m(&self) -> f64 {
        self.joints
            .iter()
            .map(|j| {
                j.a_m.abs()
                    + if j.kind == JointType::Prismatic {
                        j.d_m.abs() + j.max.abs().max(j.min.abs())
                    } else {
                        j.d_m.abs()
                    }
            })
            .sum::<f64>()
            + self.flange_from_last.translation().norm()
    }
}
