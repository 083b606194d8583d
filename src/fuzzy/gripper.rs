//! The fuzzy gripper command: part width, mass, fragility and pose confidence → opening, grip force
//! and closing speed, clamped to the gripper's limits.
//!
//! `calibration/gripper.toml` is a fuzzy controller file (see the README) plus a `[limits]` table. Its
//! inputs must be `width_m`, `mass_kg`, `fragility`, `confidence` and its outputs `clearance_m`,
//! `force_n`, `speed_m_s`. The opening is the width plus the fuzzy clearance (which grows as the pose
//! confidence drops).

use super::{FuzzyError, System};
use serde::Deserialize;

pub const INPUTS: [&str; 4] = ["width_m", "mass_kg", "fragility", "confidence"];
pub const OUTPUTS: [&str; 3] = ["clearance_m", "force_n", "speed_m_s"];

/// The gripper's physical limits.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Limits {
    /// Largest opening (m).
    pub stroke_m: f64,
    pub min_force_n: f64,
    pub max_force_n: f64,
    pub min_speed_m_s: f64,
    pub max_speed_m_s: f64,
}

/// A loaded gripper controller.
#[derive(Debug, Clone)]
pub struct Gripper {
    pub system: System,
    pub limits: Limits,
    idx_in: [usize; 4],
    idx_out: [usize; 3],
}

/// A fired rule in the command's explanation.
#[derive(Debug, Clone, PartialEq)]
pub struct FiredRule {
    pub index: usize,
    pub rule: String,
    pub strength: f64,
}

/// What the gripper must do, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct GripCommand {
    pub opening_m: f64,
    pub force_n: f64,
    pub speed_m_s: f64,
    pub clearance_m: f64,
    /// Input memberships: input → [(term, μ)].
    pub memberships: Vec<(String, Vec<(String, f64)>)>,
    /// Rules with non-zero strength, in file order.
    pub fired_rules: Vec<FiredRule>,
    pub warnings: Vec<String>,
}

/// Gripper inputs.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
pub struct GripInput {
    pub width_m: f64,
    pub mass_kg: f64,
    pub fragility: f64,
    pub confidence: f64,
}

/// Errors specific to gripping.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GripError {
    #[error(transparent)]
    Fuzzy(#[from] FuzzyError),
    #[error("part is {width_m} m wide, the gripper stroke is {stroke_m} m")]
    PartTooWide { width_m: f64, stroke_m: f64 },
}

impl GripError {
    pub fn code(&self) -> crate::error::ErrorCode {
        match self {
            GripError::Fuzzy(e) => e.code(),
            GripError::PartTooWide { .. } => crate::error::ErrorCode::PartTooWide,
        }
    }
}

impl Gripper {
    /// Parses a gripper file; `file` names the source in errors.
    pub fn from_toml_str(text: &str, file: &str) -> Result<Self, FuzzyError> {
        let err = |message: String| FuzzyError::File {
            file: file.into(),
            message,
        };
        let mut table: toml::Table = toml::from_str(text).map_err(|e| err(e.message().to_string()))?;
        let limits_v = table
            .remove("limits")
            .ok_or_else(|| err("missing [limits] table".into()))?;
        let limits: Limits = limits_v
            .try_into()
            .map_err(|e: toml::de::Error| err(format!("[limits]: {}", e.message())))?;
        let l = &limits;
        let ok = [
            l.stroke_m,
            l.min_force_n,
            l.max_force_n,
            l.min_speed_m_s,
            l.max_speed_m_s,
        ]
        .iter()
        .all(|v| v.is_finite())
            && l.stroke_m > 0.0
            && 0.0 <= l.min_force_n
            && l.min_force_n <= l.max_force_n
            && 0.0 <= l.min_speed_m_s
            && l.min_speed_m_s <= l.max_speed_m_s;
        if !ok {
            return Err(err(format!(
                "[limits]: need stroke_m > 0 and 0 ≤ min ≤ max for force and speed, got {l:?}"
            )));
        }
        let rest = toml::to_string(&table).map_err(|e| err(e.to_string()))?;
        let system = super::load_toml_str(&rest, file)?;
        let idx_in = INPUTS.map(|n| system.input_index(n));
        let idx_out = OUTPUTS.map(|n| system.output_index(n));
        if idx_in.iter().any(Option::is_none) || idx_out.iter().any(Option::is_none) {
            return Err(err(format!(
                "a gripper controller needs inputs {INPUTS:?} and outputs {OUTPUTS:?}"
            )));
        }
        Ok(Gripper {
            // cannot fire: every index was found (checked just above).
            idx_in: idx_in.map(|i| i.expect("checked")),
            idx_out: idx_out.map(|i| i.expect("checked")),
            system,
            limits,
        })
    }

    /// Loads a gripper file.
    pub fn load(path: &std::path::Path) -> Result<Self, FuzzyError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| FuzzyError::File {
            file: file.clone(),
            message: e.to_string(),
        })?;
        Self::from_toml_str(&text, &file)
    }

    /// Computes the command.
    pub fn command(&self, input: &GripInput) -> Result<GripCommand, GripError> {
        let x = self.checked_inputs(input)?;
        let ev = self.system.evaluate(&x)?;
        let (mu, firing) = self.system.memberships_and_firing(&x)?;
        let mut warnings = ev.warnings;
        let [ci, fi, si] = self.idx_out;
        let clearance_m = ev.outputs[ci].max(0.0);
        let l = &self.limits;
        let opening_m = clamp(
            input.width_m + clearance_m,
            0.0,
            l.stroke_m,
            "opening_m",
            &mut warnings,
        );
        let force_n = clamp(
            ev.outputs[fi],
            l.min_force_n,
            l.max_force_n,
            "force_n",
            &mut warnings,
        );
        let speed_m_s = clamp(
            ev.outputs[si],
            l.min_speed_m_s,
            l.max_speed_m_s,
            "speed_m_s",
            &mut warnings,
        );
        Ok(GripCommand {
            opening_m,
            force_n,
            speed_m_s,
            clearance_m,
            memberships: self.memberships(mu),
            fired_rules: self.fired_rules(&firing),
            warnings,
        })
    }

    /// The controller's input vector for `input`, once its width is known to fit the stroke.
    fn checked_inputs(&self, input: &GripInput) -> Result<Vec<f64>, GripError> {
        let raw = [input.width_m, input.mass_kg, input.fragility, input.confidence];
        let mut x = vec![0.0; self.system.inputs.len()];
        for (k, &i) in self.idx_in.iter().enumerate() {
            x[i] = raw[k];
        }
        if !input.width_m.is_finite() || input.width_m < 0.0 {
            return Err(FuzzyError::BadInput(format!(
                "width_m must be a finite value ≥ 0, got {}",
                input.width_m
            ))
            .into());
        }
        if input.width_m > self.limits.stroke_m {
            return Err(GripError::PartTooWide {
                width_m: input.width_m,
                stroke_m: self.limits.stroke_m,
            });
        }
        Ok(x)
    }

    /// Input memberships `mu` by input and term name.
    fn memberships(&self, mu: Vec<Vec<f64>>) -> Vec<(String, Vec<(String, f64)>)> {
        self.system
            .inputs
            .iter()
            .zip(mu)
            .map(|(v, m)| {
                (
                    v.name.clone(),
                    v.terms.iter().map(|t| t.name.clone()).zip(m).collect(),
                )
            })
            .collect()
    }

    /// The rules with non-zero `firing` strength, in file order.
    fn fired_rules(&self, firing: &[f64]) -> Vec<FiredRule> {
        self.system
            .rules()
            .zip(firing)
            .enumerate()
            .filter(|(_, (_, &s))| s > 0.0)
            .map(|(i, (r, &s))| FiredRule {
                index: i + 1,
                rule: r.text.clone(),
                strength: s,
            })
            .collect()
    }
}

/// `v` clamped to [`lo`, `hi`], with a warning naming `name` when that changed it.
fn clamp(v: f64, lo: f64, hi: f64, name: &str, w: &mut Vec<String>) -> f64 {
    let c = v.clamp(lo, hi);
    if c != v {
        w.push(format!("{name} {v} clamped to the gripper limit {c}"));
    }
    c
}
