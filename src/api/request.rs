//! Request fields shared by the HTTP routes and the CLI, parsed once into domain values.

use super::error::Error;
use crate::config::Cell;
use crate::error::ErrorCode;
use crate::kinematics::Robot;
use serde::Deserialize;
use serde_json::Value;

/// The fields of a pick request (query string, multipart `request` part, or CLI flags).
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PickFields {
    /// Current joints: revolute in degrees, prismatic in metres; a list, or `"a,b,…"` in a query.
    pub current_deg: Option<Value>,
    /// `tag:ID`, a part name, or none for the best target.
    pub target: Option<String>,
    /// A camera of the cell (`[[cameras]]`): work on its latest fresh frame instead of a posted
    /// image (the request then has no body).
    pub camera: Option<String>,
    /// `1` (or `true`): the pick answer carries `overlay`, what to draw over the image.
    #[serde(default, deserialize_with = "flag")]
    pub overlay: Option<bool>,
}

/// A 0/1 flag's text (`0`/`1`, `false`/`true`, surrounding blanks ignored), as every route reads it.
pub fn flag_text(s: &str) -> Option<bool> {
    match s.trim() {
        "1" | "true" => Some(true),
        "0" | "false" => Some(false),
        _ => None,
    }
}

/// A flag as a query string or JSON gives it: `0`/`1`, `false`/`true` (a string or not).
fn flag<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Option<bool>, D::Error> {
    use serde::de::Error as _;
    match Option::<Value>::deserialize(d)? {
        None | Some(Value::Null) => Ok(None),
        Some(Value::Bool(b)) => Ok(Some(b)),
        Some(v) => {
            let text = v.as_str().map(str::to_owned).unwrap_or_else(|| v.to_string());
            flag_text(&text)
                .map(Some)
                .ok_or_else(|| D::Error::custom(format!("overlay must be 0 or 1, got `{text}`")))
        }
    }
}

impl PickFields {
    /// The fields of a request that may carry them twice (query string and a multipart `request`
    /// part): either one, or both when they agree; 400 `BAD_ARGUMENT` when they differ.
    pub fn merged(query: PickFields, part: Option<PickFields>) -> Result<PickFields, Error> {
        match part {
            None => Ok(query),
            Some(p) if query == PickFields::default() || query == p => Ok(p),
            Some(_) => Err(Error::new(
                ErrorCode::BadArgument,
                "the query string and the `request` part disagree; give the fields once",
            )),
        }
    }
}

/// The cell's robot, or 500 `NOT_CONFIGURED` for a vision-only cell.
pub fn cell_robot(cell: &Cell) -> Result<&Robot, Error> {
    cell.robot
        .as_ref()
        .map(|r| &r.robot)
        .ok_or_else(|| Error::new(ErrorCode::NotConfigured, "the cell has no robot"))
}

/// Comma-separated numbers (`"0,90,-45"`), each finite, else 400 `BAD_ARGUMENT` naming `what`.
pub fn number_list(s: &str, what: &str) -> Result<Vec<f64>, Error> {
    s.split(',')
        .map(|t| {
            let t = t.trim();
            t.parse::<f64>().ok().filter(|v| v.is_finite()).ok_or_else(|| {
                Error::new(
                    ErrorCode::BadArgument,
                    format!("{what}: `{t}` is not a finite number"),
                )
            })
        })
        .collect()
}

/// Joint values given as a JSON list of numbers or a comma-separated string (user units).
pub fn joints_value(v: &Value) -> Result<Vec<f64>, Error> {
    let list: Vec<f64> = match v {
        Value::String(s) => s
            .split(',')
            .map(|t| {
                t.trim()
                    .parse::<f64>()
                    .map_err(|_| Error::new(ErrorCode::BadJoints, format!("`{t}` is not a number")))
            })
            .collect::<Result<_, _>>()?,
        Value::Array(a) => a
            .iter()
            .map(|x| {
                x.as_f64()
                    .ok_or_else(|| Error::new(ErrorCode::BadJoints, "current_deg must be numbers"))
            })
            .collect::<Result<_, _>>()?,
        _ => {
            return Err(Error::new(
                ErrorCode::BadJoints,
                "current_deg must be a list or a comma-separated string",
            ))
        }
    };
    if list.iter().any(|x| !x.is_finite()) {
        return Err(Error::new(
            ErrorCode::NotFinite,
            "current_deg has a non-finite value",
        ));
    }
    Ok(list)
}

/// The robot's current joints in internal units from user values: the count must match the robot
/// and every joint must be within its limits (a robot cannot stand outside them; a value there is a
/// unit or ordering mistake), else 400 `BAD_JOINTS` naming the joint.
pub fn joints_for(robot: &Robot, user: &[f64]) -> Result<Vec<f64>, Error> {
    if user.len() != robot.dof() {
        return Err(Error::new(
            ErrorCode::BadJoints,
            format!("expected {} joint values, got {}", robot.dof(), user.len()),
        ));
    }
    let q = robot.joints_from_user(user);
    for (i, (v, j)) in q.iter().zip(&robot.joints).enumerate() {
        // A thousandth of a degree (or µm) of rounding in what a controller reports is not outside.
        const SLACK: f64 = 2e-5;
        if *v < j.min - SLACK || *v > j.max + SLACK {
            let to = |x: f64| match j.kind {
                crate::kinematics::JointType::Revolute => x.to_degrees(),
                crate::kinematics::JointType::Prismatic => x,
            };
            return Err(Error::new(
                ErrorCode::BadJoints,
                format!(
                    "joint {} at {} is outside its limits [{}, {}] (degrees, or m for prismatic joints)",
                    i + 1,
                    user[i],
                    to(j.min),
                    to(j.max)
                ),
            ));
        }
    }
    Ok(q)
}

/// `current_deg` of a request → internal joint values.
pub fn current_joints(robot: &Robot, v: &Value) -> Result<Vec<f64>, Error> {
    joints_for(robot, &joints_value(v)?)
}

/// A pick request from its fields.
pub fn pick_request(cell: &Cell, f: &PickFields) -> Result<crate::pick::PickRequest, Error> {
    let current = match &f.current_deg {
        None => None,
        Some(v) => Some(current_joints(cell_robot(cell)?, v)?),
    };
    let target = f
        .target
        .as_deref()
        .map(crate::pick::Target::parse)
        .transpose()
        .map_err(|m| Error::new(ErrorCode::BadArgument, m))?;
    Ok(crate::pick::PickRequest { current, target })
}
