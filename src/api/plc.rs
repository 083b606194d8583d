//! The PLC routes' contract (`/v1/plc/pick`, `/v1/plc/result`, `/v1/plc/status`): a request from a
//! JSON body whatever the Content-Type says, a form body, or the query string; and a flat answer —
//! compact ASCII JSON, every field always present in a fixed order, numbers with fixed decimals and
//! one short message — that fits a Siemens S7 `STRING` (254 characters) for a 6-axis robot.
//!
//! Keys (in this order; the README has the table): `st` status (0 = OK, else the numeric code of the
//! main API's table), `seq` (echoed), `j1`…`jN` joint targets (revolute deg, prismatic mm, 2
//! decimals), `x`,`y`,`z` the TCP at the grasp in the robot base (mm, 2 decimals), the orientation in
//! the cell's vendor format (ABB `q1`…`q4`, 4 decimals, q1 ≥ 0; KUKA `a`,`b`,`c` and FANUC `w`,`p`,`r`
//! deg, 2 decimals; UR `rx`,`ry`,`rz` rad, 4 decimals), `ap` the pre-grasp: the approach distance (mm,
//! 0 decimals) the TCP backs off along its own −z from the grasp (ABB `RelTool(p,0,0,-ap)`, KUKA
//! `p:{X 0,Y 0,Z -ap}`), `gw` gripper opening (mm, 1 decimal), `gf` grip force (N, 0 decimals), `gv`
//! closing speed (mm/s, 0 decimals), `fa` frame age (ms), `nc` candidate targets found, `ms` time
//! of the answer (ms) — `fa`, `ms` saturate at 9999 and `nc` at 99 —, and `m`: "" when `st` is 0,
//! else the code's name (at most 23 characters). A refusal has every number 0.
//!
//! The keys are short on purpose: with the long names (`grip_width_mm`, …) the answer is 330 bytes.

use super::error::Error;
use crate::config::Cell;
use crate::error::ErrorCode;
use crate::geometry::frames::VendorFormat;
use crate::kinematics::JointType;
use serde_json::Value;

/// The size the answer must fit: a Siemens S7 `STRING`.
pub const PLC_STRING_BYTES: usize = 254;
/// `seq` runs 1–65535 (a PLC's `UINT`/`WORD`).
pub const SEQ_MAX: u64 = 65_535;
/// `fa` and `ms` saturate here (a 4-digit field).
pub const MS_SATURATE: u64 = 9_999;
/// `nc` saturates here.
pub const CANDIDATES_SATURATE: usize = 99;

/// A PLC pick request.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PlcRequest {
    /// A camera of the cell; none: the cell's first camera.
    pub camera: Option<String>,
    pub seq: u64,
    /// `tag:ID` or a part name; none: the best target.
    pub target: Option<String>,
    /// Current joints (revolute deg, prismatic m): a list, or "a,b,…".
    pub current_deg: Option<Value>,
    /// Wait for a frame newer than the request (triggered capture) instead of the latest fresh one.
    pub fresh: bool,
}

/// The fields of one source (query, or body), before merging.
#[derive(Debug, Default, PartialEq)]
struct Partial {
    camera: Option<String>,
    seq: Option<u64>,
    target: Option<String>,
    current_deg: Option<Value>,
    fresh: Option<bool>,
}

fn bad(m: impl Into<String>) -> Error {
    Error::new(ErrorCode::BadArgument, m)
}

fn text(k: &str, v: &Value) -> Result<String, Error> {
    match v {
        Value::String(s) => Ok(s.clone()),
        _ => Err(bad(format!("`{k}` must be a string"))),
    }
}

fn seq_of(v: &Value) -> Result<u64, Error> {
    let n = match v {
        Value::Number(n) => n.as_u64(),
        Value::String(s) => s.trim().parse::<u64>().ok(),
        _ => None,
    };
    n.filter(|n| (1..=SEQ_MAX).contains(n))
        .ok_or_else(|| bad(format!("`seq` must be an integer 1–{SEQ_MAX}, got {v}")))
}

fn flag_of(v: &Value) -> Result<bool, Error> {
    match v {
        Value::Bool(b) => Ok(*b),
        Value::Number(n) if n.as_u64() == Some(0) => Ok(false),
        Value::Number(n) if n.as_u64() == Some(1) => Ok(true),
        Value::String(s) => {
            super::request::flag_text(s).ok_or_else(|| bad(format!("`fresh` must be 0 or 1, got `{s}`")))
        }
        _ => Err(bad(format!("`fresh` must be 0 or 1, got {v}"))),
    }
}

fn partial(fields: impl IntoIterator<Item = (String, Value)>) -> Result<Partial, Error> {
    let mut p = Partial::default();
    for (k, v) in fields {
        let dup = || bad(format!("`{k}` given twice"));
        match k.as_str() {
            "camera" if p.camera.is_none() => p.camera = Some(text(&k, &v)?),
            "seq" if p.seq.is_none() => p.seq = Some(seq_of(&v)?),
            "target" if p.target.is_none() => p.target = Some(text(&k, &v)?),
            "current_deg" if p.current_deg.is_none() => {
                super::request::joints_value(&v)?;
                p.current_deg = Some(v)
            }
            "fresh" if p.fresh.is_none() => p.fresh = Some(flag_of(&v)?),
            "camera" | "seq" | "target" | "current_deg" | "fresh" => return Err(dup()),
            other => {
                return Err(bad(format!(
                    "unknown field `{other}` (camera, seq, target, current_deg, fresh)"
                )))
            }
        }
    }
    Ok(p)
}

/// A JSON object's members in order, a repeated key kept twice (a map would keep one of them, and a
/// body with `seq` twice is not one request).
struct Pairs(Vec<(String, Value)>);

impl<'de> serde::Deserialize<'de> for Pairs {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Members;
        impl<'de> serde::de::Visitor<'de> for Members {
            type Value = Pairs;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a JSON object")
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(self, mut m: A) -> Result<Pairs, A::Error> {
                let mut out = Vec::new();
                while let Some(kv) = m.next_entry::<String, Value>()? {
                    out.push(kv);
                }
                Ok(Pairs(out))
            }
        }
        d.deserialize_map(Members)
    }
}

/// Either side's value, or both when they agree.
fn one<T: PartialEq>(a: Option<T>, b: Option<T>, k: &str) -> Result<Option<T>, Error> {
    match (a, b) {
        (Some(a), Some(b)) if a != b => Err(bad(format!("`{k}` differs between the query and the body"))),
        (a, b) => Ok(a.or(b)),
    }
}

/// The request of a PLC pick: `query` pairs (the API key `key` already removed) and the body — JSON
/// whatever the Content-Type says, a form (`a=1&b=2`), or empty.
pub fn plc_request(query: Vec<(String, String)>, body: &[u8]) -> Result<PlcRequest, Error> {
    let q = partial(query.into_iter().map(|(k, v)| (k, Value::String(v))))?;
    let b = body_partial(body)?;
    Ok(PlcRequest {
        camera: one(q.camera, b.camera, "camera")?,
        seq: one(q.seq, b.seq, "seq")?.ok_or_else(|| bad("`seq` is required (1–65535)"))?,
        target: one(q.target, b.target, "target")?,
        current_deg: one(q.current_deg, b.current_deg, "current_deg")?,
        fresh: one(q.fresh, b.fresh, "fresh")?.unwrap_or(false),
    })
}

/// The body's fields: none when it is empty, a JSON object's members, or a form's pairs.
fn body_partial(body: &[u8]) -> Result<Partial, Error> {
    let trimmed = body.trim_ascii();
    if trimmed.is_empty() {
        return Ok(Partial::default());
    }
    if trimmed.starts_with(b"{") {
        let Pairs(pairs) = serde_json::from_slice(trimmed)
            .map_err(|e| Error::new(ErrorCode::BadJson, format!("body: {e}")))?;
        return partial(pairs);
    }
    let s = std::str::from_utf8(trimmed).map_err(|_| bad("body: neither JSON nor a form"))?;
    let mut pairs = Vec::new();
    for pair in s.split('&').filter(|p| !p.is_empty()) {
        let (k, v) = pair.split_once('=').unwrap_or((pair, ""));
        pairs.push((k.trim().to_string(), Value::String(v.trim().to_string())));
    }
    partial(pairs)
}

/// The shape of a cell's flat answer: its joints and vendor orientation.
#[derive(Debug, Clone, PartialEq)]
pub struct Layout {
    prismatic: Vec<bool>,
    orient_keys: &'static [&'static str],
    orient_decimals: usize,
    vendor: VendorFormat,
}

impl Layout {
    /// Per joint: prismatic (mm) or revolute (deg).
    pub fn prismatic(&self) -> &[bool] {
        &self.prismatic
    }

    /// Whether the orientation values are angles in degrees (KUKA, FANUC) rather than unitless or
    /// radians (ABB quaternion, UR rotation vector).
    pub fn orientation_in_degrees(&self) -> bool {
        matches!(self.vendor, VendorFormat::Kuka | VendorFormat::Fanuc)
    }

    pub fn of(cell: &Cell) -> Layout {
        let (prismatic, vendor) = match &cell.robot {
            Some(rc) => (
                rc.robot
                    .joints
                    .iter()
                    .map(|j| j.kind == JointType::Prismatic)
                    .collect(),
                rc.vendor_format,
            ),
            None => (Vec::new(), VendorFormat::Abb),
        };
        let (orient_keys, orient_decimals): (&'static [&'static str], usize) = match vendor {
            VendorFormat::Abb => (&["q1", "q2", "q3", "q4"], 4),
            VendorFormat::Kuka => (&["a", "b", "c"], 2),
            VendorFormat::Fanuc => (&["w", "p", "r"], 2),
            VendorFormat::Ur => (&["rx", "ry", "rz"], 4),
        };
        Layout {
            prismatic,
            orient_keys,
            orient_decimals,
            vendor,
        }
    }
}

/// The numbers of a flat answer (user units as sent).
#[derive(Debug, Clone, PartialEq)]
pub struct Flat {
    pub status: u32,
    pub seq: u64,
    /// Revolute deg, prismatic mm.
    pub joints: Vec<f64>,
    pub xyz_mm: [f64; 3],
    pub orientation: Vec<f64>,
    pub approach_mm: f64,
    pub grip_width_mm: f64,
    pub grip_force_n: f64,
    pub grip_speed_mm_s: f64,
    pub frame_age_ms: u64,
    pub n_candidates: usize,
    pub ms: u64,
    /// "" for OK, else the code's name.
    pub message: &'static str,
}

/// `v` with `dp` decimals, never "-0.00".
pub fn fixed(v: f64, dp: usize) -> String {
    let s = format!("{v:.dp$}");
    match s.strip_prefix('-') {
        Some(rest) if rest.bytes().all(|b| b == b'0' || b == b'.') => rest.to_string(),
        _ => s,
    }
}

impl Flat {
    /// An answer without a motion: every number 0, the code in `st` and `m`.
    pub fn refusal(layout: &Layout, code: ErrorCode, seq: u64) -> Flat {
        Flat {
            status: code.numeric(),
            seq,
            joints: vec![0.0; layout.prismatic.len()],
            xyz_mm: [0.0; 3],
            orientation: vec![0.0; layout.orient_keys.len()],
            approach_mm: 0.0,
            grip_width_mm: 0.0,
            grip_force_n: 0.0,
            grip_speed_mm_s: 0.0,
            frame_age_ms: 0,
            n_candidates: 0,
            ms: 0,
            message: code.as_str(),
        }
    }

    /// The answer for a plan of `cell`.
    pub fn of_plan(plan: &crate::pick::PickPlan, cell: &Cell, layout: &Layout, seq: u64) -> Flat {
        let n_candidates = plan.target.is_some() as usize + plan.alternatives.len();
        let ok = (|| {
            if plan.status != crate::pick::Status::Ok {
                return None;
            }
            let rc = cell.robot.as_ref()?;
            let (grasp, frames, grip) = (
                plan.grasp.as_ref()?,
                plan.frames.as_ref()?,
                plan.gripper.as_ref()?,
            );
            let t = &frames.base_from_tcp_grasp;
            let p = t.translation();
            let mut orientation =
                crate::geometry::frames::VendorPose::from_transform(t, layout.vendor).orientation;
            if layout.vendor == VendorFormat::Abb && orientation[0] < 0.0 {
                orientation.iter_mut().for_each(|q| *q = -*q);
            }
            let joints = grasp
                .joints_deg
                .iter()
                .zip(&layout.prismatic)
                .map(|(v, pr)| if *pr { v * 1e3 } else { *v })
                .collect();
            Some(Flat {
                status: 0,
                seq,
                joints,
                xyz_mm: [p.x * 1e3, p.y * 1e3, p.z * 1e3],
                orientation,
                approach_mm: rc.safety.approach_m * 1e3,
                grip_width_mm: grip.opening_m * 1e3,
                grip_force_n: grip.force_n,
                grip_speed_mm_s: grip.speed_m_s * 1e3,
                frame_age_ms: 0,
                n_candidates,
                ms: 0,
                message: "",
            })
        })();
        ok.unwrap_or_else(|| {
            let code = super::pick::refusal_code(plan.status).unwrap_or(ErrorCode::Internal);
            Flat {
                n_candidates,
                ..Flat::refusal(layout, code, seq)
            }
        })
    }

    /// The answer's bytes: compact JSON in the fixed key order.
    /// The status as the journal names it: `OK` or the code's name.
    pub fn message_or_ok(&self) -> &'static str {
        if self.message.is_empty() {
            "OK"
        } else {
            self.message
        }
    }

    /// Reads a flat answer back from the text [`Flat::render`] wrote for `layout` (a journaled
    /// answer after a restart); None when the text is not such an answer.
    pub fn parse(text: &str, layout: &Layout) -> Option<Flat> {
        let v: serde_json::Value = serde_json::from_str(text).ok()?;
        let o = v.as_object()?;
        let num = |k: &str| o.get(k).and_then(serde_json::Value::as_f64);
        let int = |k: &str| o.get(k).and_then(serde_json::Value::as_u64);
        let joints = (1..=layout.prismatic.len())
            .map(|i| num(&format!("j{i}")))
            .collect::<Option<Vec<f64>>>()?;
        let orientation = layout
            .orient_keys
            .iter()
            .map(|k| num(k))
            .collect::<Option<Vec<f64>>>()?;
        let m = o.get("m")?.as_str()?;
        let message = if m.is_empty() {
            ""
        } else {
            ErrorCode::parse(m)?.as_str()
        };
        Some(Flat {
            status: u32::try_from(int("st")?).ok()?,
            seq: int("seq")?,
            joints,
            xyz_mm: [num("x")?, num("y")?, num("z")?],
            orientation,
            approach_mm: num("ap")?,
            grip_width_mm: num("gw")?,
            grip_force_n: num("gf")?,
            grip_speed_mm_s: num("gv")?,
            frame_age_ms: int("fa")?,
            n_candidates: usize::try_from(int("nc")?).ok()?,
            ms: int("ms")?,
            message,
        })
    }

    pub fn render(&self, layout: &Layout) -> String {
        use std::fmt::Write;
        let mut s = String::with_capacity(256);
        let _ = write!(s, "{{\"st\":{},\"seq\":{}", self.status, self.seq);
        for (i, v) in self.joints.iter().enumerate() {
            let _ = write!(s, ",\"j{}\":{}", i + 1, fixed(*v, 2));
        }
        for (k, v) in ["x", "y", "z"].iter().zip(self.xyz_mm) {
            let _ = write!(s, ",\"{k}\":{}", fixed(v, 2));
        }
        for (k, v) in layout.orient_keys.iter().zip(&self.orientation) {
            let _ = write!(s, ",\"{k}\":{}", fixed(*v, layout.orient_decimals));
        }
        let _ = write!(
            s,
            ",\"ap\":{},\"gw\":{},\"gf\":{},\"gv\":{},\"fa\":{},\"nc\":{},\"ms\":{},\"m\":\"{}\"}}",
            fixed(self.approach_mm, 0),
            fixed(self.grip_width_mm, 1),
            fixed(self.grip_force_n, 0),
            fixed(self.grip_speed_mm_s, 0),
            self.frame_age_ms.min(MS_SATURATE),
            self.n_candidates.min(CANDIDATES_SATURATE),
            self.ms.min(MS_SATURATE),
            self.message
        );
        s
    }
}

/// The longer of `a` and `b` as formatted with `dp` decimals.
fn longer(a: f64, b: f64, dp: usize) -> f64 {
    if fixed(a, dp).len() >= fixed(b, dp).len() {
        a
    } else {
        b
    }
}

/// The longest answer this cell can give: every number at the bound of its field (joint limits,
/// the workspace box, the gripper's limits, the orientation's range, the saturations), the longest
/// status and seq; and the longest refusal. Its length is what a PLC's receive buffer needs.
pub fn longest_answer(cell: &Cell) -> String {
    let layout = Layout::of(cell);
    let longest_code = ErrorCode::ALL
        .iter()
        .copied()
        .max_by_key(|c| (c.as_str().len(), c.numeric().to_string().len()))
        .unwrap_or(ErrorCode::Internal);
    let mut refusal = Flat::refusal(&layout, longest_code, SEQ_MAX);
    refusal.frame_age_ms = MS_SATURATE;
    refusal.ms = MS_SATURATE;
    refusal.n_candidates = CANDIDATES_SATURATE;
    let refusal = refusal.render(&layout);
    let Some(rc) = &cell.robot else {
        return refusal;
    };
    let joints = rc
        .robot
        .joints
        .iter()
        .map(|j| match j.kind {
            JointType::Revolute => longer(j.min.to_degrees(), j.max.to_degrees(), 2),
            JointType::Prismatic => longer(j.min * 1e3, j.max * 1e3, 2),
        })
        .collect();
    let (lo, hi) = (rc.safety.workspace_min_m, rc.safety.workspace_max_m);
    let xyz_mm = [0, 1, 2].map(|i| longer(lo[i] * 1e3, hi[i] * 1e3, 2));
    // Jointly possible extremes: (0.5, −0.5, −0.5, −0.5) is a unit quaternion with q1 ≥ 0; KUKA/FANUC
    // angles (−180, −90, −180) bound their fields; a rotation vector's components are ≥ −π.
    let orientation = match layout.vendor {
        VendorFormat::Abb => vec![0.5, -0.5, -0.5, -0.5],
        VendorFormat::Kuka => vec![-179.99, -89.99, -179.99],
        VendorFormat::Fanuc => vec![-179.99, -89.99, -179.99],
        VendorFormat::Ur => vec![-std::f64::consts::PI; 3],
    };
    let l = &rc.gripper.limits;
    let ok = Flat {
        status: 0,
        seq: SEQ_MAX,
        joints,
        xyz_mm,
        orientation,
        approach_mm: rc.safety.approach_m * 1e3,
        grip_width_mm: l.stroke_m * 1e3,
        grip_force_n: l.max_force_n,
        grip_speed_mm_s: l.max_speed_m_s * 1e3,
        frame_age_ms: MS_SATURATE,
        n_candidates: CANDIDATES_SATURATE,
        ms: MS_SATURATE,
        message: "",
    }
    .render(&layout);
    if ok.len() >= refusal.len() {
        ok
    } else {
        refusal
    }
}

/// `GET /v1/plc/status`, flat: `st` 0 (or the code of what is wrong), `state` 0 ready / 1 busy /
/// 2 error, `seq` and `last` the last answered seq and its status, `bytes` the longest answer this
/// cell can give, `m` "ready", "busy" or the code's name.
pub fn status_answer(
    state: u8,
    problem: Option<ErrorCode>,
    last: Option<(u64, u32)>,
    bytes: usize,
) -> String {
    let (seq, last_st) = last.unwrap_or((0, 0));
    let m = match (state, problem) {
        (1, _) => "busy",
        (_, Some(c)) => c.as_str(),
        _ => "ready",
    };
    format!(
        "{{\"st\":{},\"state\":{state},\"seq\":{seq},\"last\":{last_st},\"bytes\":{bytes},\"m\":\"{m}\"}}",
        problem.map(|c| c.numeric()).unwrap_or(0)
    )
}
