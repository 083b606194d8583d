//! Part shapes, exact polygon moments, the part library (`calibration/parts.toml`) and moment-based
//! recognition (pure: no image types).
//!
//! Every part's **object frame** is canonical and computed from its shape at load: origin at the
//! centroid of the top face, x along the principal (major) axis pointing toward the heavier
//! third-moment tail, y = z × x, z out of the top face. For shapes whose principal axis or its sign is
//! undefined (discs, rectangles) the shape's own x is kept and the part is marked symmetric.

use crate::geometry::frames::{Grasp, Object, Transform};
use crate::geometry::moments::{principal_frame, region_moments, Moments};
use serde::Deserialize;

/// A closed outline in a 2-D frame (metres).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Outline {
    /// Vertices in order (either orientation).
    Polygon(Vec<[f64; 2]>),
    /// Radius.
    Circle(f64),
    /// Length × width rectangle centred at the origin, long side along x.
    Rect([f64; 2]),
    /// Stadium: overall length × width, long side along x.
    Slot([f64; 2]),
}

/// Circles and slot ends become polygons with this many segments per full turn (area error < 1e-4).
pub const ARC_SEGMENTS: usize = 256;

impl Outline {
    /// Counter-clockwise polygon (x right, y up), optionally shifted to `at`.
    pub fn polygon(&self, at: [f64; 2]) -> Vec<[f64; 2]> {
        let mut p: Vec<[f64; 2]> = match self {
            Outline::Polygon(v) => v.clone(),
            Outline::Circle(r) => (0..ARC_SEGMENTS)
                .map(|k| {
                    let t = 2.0 * std::f64::consts::PI * k as f64 / ARC_SEGMENTS as f64;
                    [r * t.cos(), r * t.sin()]
                })
                .collect(),
            Outline::Rect([l, w]) => vec![
                [-l / 2.0, -w / 2.0],
                [l / 2.0, -w / 2.0],
                [l / 2.0, w / 2.0],
                [-l / 2.0, w / 2.0],
            ],
            Outline::Slot([l, w]) => {
                let r = w / 2.0;
                let c = (l - w).max(0.0) / 2.0;
                let half = ARC_SEGMENTS / 2;
                let mut v = Vec::with_capacity(ARC_SEGMENTS + 2);
                for k in 0..=half {
                    let t = -std::f64::consts::FRAC_PI_2 + std::f64::consts::PI * k as f64 / half as f64;
                    v.push([c + r * t.cos(), r * t.sin()]);
                }
                for k in 0..=half {
                    let t = std::f64::consts::FRAC_PI_2 + std::f64::consts::PI * k as f64 / half as f64;
                    v.push([-c + r * t.cos(), r * t.sin()]);
                }
                v
            }
        };
        for q in &mut p {
            q[0] += at[0];
            q[1] += at[1];
        }
        if signed_area(&p) < 0.0 {
            p.reverse();
        }
        p
    }
}

fn signed_area(p: &[[f64; 2]]) -> f64 {
    let n = p.len();
    0.5 * (0..n)
        .map(|i| p[i][0] * p[(i + 1) % n][1] - p[(i + 1) % n][0] * p[i][1])
        .sum::<f64>()
}

/// Rotation-, translation- and scale-invariant shape features plus the metric area.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
pub struct Signature {
    pub area_m2: f64,
    /// Hu φ₁ and φ₂.
    pub hu1: f64,
    pub hu2: f64,
    /// √(λ₂/λ₁) of the second-moment ellipse (1 for isotropic shapes).
    pub aspect: f64,
    /// |μ′₃₀| / (A·λ₁^1.5) and |μ′₀₃| / (A·λ₂^1.5): normalised third moments along the principal axes
    /// (these tell apart parts whose first and second moments agree, book EX11.13's idea).
    pub skew_major: f64,
    pub skew_minor: f64,
    pub holes: u32,
}

/// Signature of a region's moments.
pub fn signature(m: &Moments, holes: u32) -> Signature {
    let hu = m.hu();
    let (theta, l1, l2) = m.principal();
    let skew_major = if l1 > 0.0 {
        m.skew_along(theta).abs() / (m.m00 * l1.powf(1.5))
    } else {
        0.0
    };
    let skew_minor = if l2 > 0.0 {
        m.skew_along(theta + std::f64::consts::FRAC_PI_2).abs() / (m.m00 * l2.powf(1.5))
    } else {
        0.0
    };
    Signature {
        area_m2: m.m00,
        hu1: hu[0],
        hu2: hu[1],
        aspect: if l1 > 0.0 { (l2 / l1).max(0.0).sqrt() } else { 1.0 },
        skew_major,
        skew_minor,
        holes,
    }
}

/// Per-feature tolerances (one standard deviation of the expected measurement scatter).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Tolerances {
    /// Relative area tolerance.
    pub area_rel: f64,
    pub hu1: f64,
    pub hu2: f64,
    pub aspect: f64,
    pub skew: f64,
    pub holes: f64,
}

impl Default for Tolerances {
    fn default() -> Self {
        Tolerances {
            area_rel: 0.05,
            hu1: 0.004,
            hu2: 0.006,
            aspect: 0.03,
            skew: 0.05,
            holes: 0.25,
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawHole {
    outline: Outline,
    #[serde(default)]
    at: [f64; 2],
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawGrasp {
    name: String,
    object_from_grasp: Vec<Vec<f64>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPart {
    name: String,
    thickness_m: f64,
    mass_kg: f64,
    fragility: f64,
    /// Grey level of the part in rendered scenes (0–255).
    #[serde(default = "default_grey")]
    grey: u8,
    outline: Outline,
    #[serde(default)]
    holes: Vec<RawHole>,
    tolerances: Option<Tolerances>,
    grasps: Vec<RawGrasp>,
}

fn default_grey() -> u8 {
    200
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLibrary {
    /// Matches farther than this (normalised distance) are rejected.
    reject_distance: f64,
    tolerances: Option<Tolerances>,
    parts: Vec<RawPart>,
}

/// A named grasp on a part.
#[derive(Debug, Clone)]
pub struct GraspDef {
    pub name: String,
    pub object_from_grasp: Transform<Object, Grasp>,
}

/// A part of the library, in its canonical object frame.
#[derive(Debug, Clone)]
pub struct Part {
    pub name: String,
    pub thickness_m: f64,
    pub mass_kg: f64,
    pub fragility: f64,
    pub grey: u8,
    /// Top-face outline and holes in the object frame (CCW outer, CW holes), metres.
    pub outer: Vec<[f64; 2]>,
    pub holes: Vec<Vec<[f64; 2]>>,
    pub signature: Signature,
    pub tolerances: Tolerances,
    /// The principal axis is undefined (isotropic) or its direction is (symmetric part).
    pub axis_defined: bool,
    pub direction_defined: bool,
    /// Width across the principal axis (m): the gripper's closing width for a grasp along y.
    pub width_m: f64,
    pub grasps: Vec<GraspDef>,
}

/// Errors of the part library.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PartError {
    #[error("{file}: {message}")]
    File { file: String, message: String },
}

/// The part library (empty by default: a cell that only locates tags).
#[derive(Debug, Clone, Default)]
pub struct PartLibrary {
    pub parts: Vec<Part>,
    pub reject_distance: f64,
}

fn transform_pts(p: &[[f64; 2]], c: [f64; 2], angle: f64) -> Vec<[f64; 2]> {
    let (s, co) = angle.sin_cos();
    p.iter()
        .map(|q| {
            let (dx, dy) = (q[0] - c[0], q[1] - c[1]);
            [co * dx + s * dy, -s * dx + co * dy]
        })
        .collect()
}

impl Part {
    /// A library entry checked and brought into its object frame (centroid at the origin, the
    /// principal axis along x when it is defined); `tolerances`: the library's default.
    fn from_raw(p: &RawPart, tolerances: Option<Tolerances>) -> Result<Part, String> {
        if !(p.thickness_m >= 0.0 && p.mass_kg > 0.0 && (0.0..=1.0).contains(&p.fragility)) {
            return Err("need thickness_m ≥ 0, mass_kg > 0 and 0 ≤ fragility ≤ 1".into());
        }
        let outer = p.outline.polygon([0.0, 0.0]);
        if outer.len() < 3 || outer.iter().flatten().any(|v| !v.is_finite()) {
            return Err("outline needs at least 3 finite vertices".into());
        }
        let holes: Vec<Vec<[f64; 2]>> = p
            .holes
            .iter()
            .map(|h| {
                let mut v = h.outline.polygon(h.at);
                v.reverse(); // holes clockwise
                v
            })
            .collect();
        let m = region_moments(&outer, &holes);
        if m.m00.is_nan() || m.m00 <= 0.0 {
            return Err("outline has no area (holes larger than the outline?)".into());
        }
        let (c, angle, axis, sign) = principal_frame(&m);
        let angle = if axis { angle } else { 0.0 };
        let outer_o = transform_pts(&outer, c, angle);
        let holes_o: Vec<Vec<[f64; 2]>> = holes.iter().map(|h| transform_pts(h, c, angle)).collect();
        let mo = region_moments(&outer_o, &holes_o);
        let sig = signature(&mo, holes_o.len() as u32);
        let width_m = outer_o.iter().map(|q| q[1]).fold(f64::NEG_INFINITY, f64::max)
            - outer_o.iter().map(|q| q[1]).fold(f64::INFINITY, f64::min);
        if p.grasps.is_empty() {
            return Err("needs at least one grasp".into());
        }
        let mut grasps = Vec::new();
        for g in &p.grasps {
            let t = Transform::<Object, Grasp>::from_nested(&g.object_from_grasp)
                .map_err(|e| format!("grasp `{}`: object_from_grasp: {e}", g.name))?;
            grasps.push(GraspDef {
                name: g.name.clone(),
                object_from_grasp: t,
            });
        }
        Ok(Part {
            name: p.name.clone(),
            thickness_m: p.thickness_m,
            mass_kg: p.mass_kg,
            fragility: p.fragility,
            grey: p.grey,
            outer: outer_o,
            holes: holes_o,
            signature: sig,
            tolerances: p.tolerances.or(tolerances).unwrap_or_default(),
            axis_defined: axis,
            direction_defined: sign,
            width_m,
            grasps,
        })
    }
}

impl PartLibrary {
    pub fn from_toml_str(text: &str, file: &str) -> Result<Self, PartError> {
        let err = |message: String| PartError::File {
            file: file.into(),
            message,
        };
        let raw: RawLibrary = toml::from_str(text).map_err(|e| err(e.message().to_string()))?;
        if !(raw.reject_distance.is_finite() && raw.reject_distance > 0.0) {
            return Err(err("reject_distance must be > 0".into()));
        }
        let mut parts = Vec::new();
        let mut names = std::collections::BTreeSet::new();
        for p in raw.parts {
            let perr = |m: String| err(format!("part `{}`: {m}", p.name));
            if !names.insert(p.name.clone()) {
                return Err(perr("name used twice".into()));
            }
            let part = Part::from_raw(&p, raw.tolerances).map_err(perr)?;
            parts.push(part);
        }
        if parts.is_empty() {
            return Err(err("the library has no parts".into()));
        }
        Ok(PartLibrary {
            parts,
            reject_distance: raw.reject_distance,
        })
    }

    pub fn load(path: &std::path::Path) -> Result<Self, PartError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| PartError::File {
            file: file.clone(),
            message: e.to_string(),
        })?;
        Self::from_toml_str(&text, &file)
    }

    pub fn get(&self, name: &str) -> Option<&Part> {
        self.parts.iter().find(|p| p.name == name)
    }

    /// Nearest part in the normalised feature space.
    pub fn recognise(&self, s: &Signature) -> Recognition {
        let mut d: Vec<(f64, usize)> = self
            .parts
            .iter()
            .enumerate()
            .map(|(i, p)| (distance(s, &p.signature, &p.tolerances), i))
            .collect();
        d.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let (best_d, bi) = d[0];
        let second = d.get(1).copied();
        // Posterior of the best class under equal priors and Gaussian likelihoods, times a fit term
        // that decays with the absolute distance.
        let z: f64 = d
            .iter()
            .map(|(dk, _)| (-(dk * dk - best_d * best_d) / 2.0).exp())
            .sum();
        let posterior = 1.0 / z;
        let fit = (-(best_d * best_d) / 18.0).exp();
        let accepted = best_d <= self.reject_distance;
        Recognition {
            part: accepted.then(|| self.parts[bi].name.clone()),
            nearest: self.parts[bi].name.clone(),
            distance: best_d,
            confidence: if accepted { posterior * fit } else { 0.0 },
            runner_up: second.map(|(dd, i)| (self.parts[i].name.clone(), dd)),
        }
    }
}

/// Each feature's deviation of `s` from `e`, in tolerances, by name.
fn deviations(s: &Signature, e: &Signature, t: &Tolerances) -> [(&'static str, f64); 7] {
    [
        ("area", (s.area_m2 / e.area_m2 - 1.0) / t.area_rel),
        ("hu1", (s.hu1 - e.hu1) / t.hu1),
        ("hu2", (s.hu2 - e.hu2) / t.hu2),
        ("aspect", (s.aspect - e.aspect) / t.aspect),
        ("skew_major", (s.skew_major - e.skew_major) / t.skew),
        ("skew_minor", (s.skew_minor - e.skew_minor) / t.skew),
        ("holes", (s.holes as f64 - e.holes as f64) / t.holes),
    ]
}

/// Normalised feature distance.
pub fn distance(s: &Signature, e: &Signature, t: &Tolerances) -> f64 {
    deviations(s, e, t).iter().map(|(_, v)| v * v).sum::<f64>().sqrt()
}

/// The feature of `s` furthest from `e` in tolerances (its signed deviation): which of area, Hu
/// invariants, aspect, skew or holes made a distance large.
pub fn worst_feature(s: &Signature, e: &Signature, t: &Tolerances) -> (&'static str, f64) {
    deviations(s, e, t).into_iter().fold(
        ("area", 0.0),
        |best, (n, v)| if v.abs() > best.1.abs() { (n, v) } else { best },
    )
}

/// The outcome of matching one blob.
#[derive(Debug, Clone, PartialEq)]
pub struct Recognition {
    /// The class, or None when rejected (distance above the library's reject distance).
    pub part: Option<String>,
    pub nearest: String,
    pub distance: f64,
    /// 0–1.
    pub confidence: f64,
    /// (name, distance) of the second-nearest part.
    pub runner_up: Option<(String, f64)>,
}
