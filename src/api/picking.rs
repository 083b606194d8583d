//! The pick use case, one for every caller: the plan of an image for the fields asked (`plan`), and
//! the journal row of an answer with the request spelled one way (`Asked`, `journal_row`). The
//! running service (`service::pick`, `service::plc`: HTTP, the PLC routes, Modbus), `workcell pick`
//! and `workcell batch` call these.

use super::{Error, PickFields, PlcRequest};
use crate::config::Cell;
use crate::pick::PickPlan;
use crate::vision::TagDetector;
use serde::Serialize;

/// The request as the journal keeps it, one spelling for every route (absent fields left out).
#[derive(Debug, Default, Serialize)]
pub struct Asked<'a> {
    #[serde(skip_serializing_if = "Option::is_none")]
    pub seq: Option<u64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub target: Option<&'a str>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub current_deg: Option<&'a serde_json::Value>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub camera: Option<&'a str>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub overlay: Option<bool>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fresh: Option<bool>,
    /// A batch replay's image file name.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub image: Option<&'a str>,
}

impl<'a> Asked<'a> {
    /// The fields of an image pick.
    pub fn of_fields(f: &'a PickFields) -> Asked<'a> {
        Asked {
            target: f.target.as_deref(),
            current_deg: f.current_deg.as_ref(),
            camera: f.camera.as_deref(),
            overlay: f.overlay,
            ..Asked::default()
        }
    }

    /// The fields of a PLC pick.
    pub fn of_plc(r: &'a PlcRequest) -> Asked<'a> {
        Asked {
            seq: Some(r.seq),
            target: r.target.as_deref(),
            current_deg: r.current_deg.as_ref(),
            camera: r.camera.as_deref(),
            fresh: Some(r.fresh),
            ..Asked::default()
        }
    }

    /// The JSON the journal keeps.
    pub fn text(&self) -> String {
        serde_json::to_string(self).unwrap_or_default()
    }
}

/// The cell an answer was made with, as the journal names it: `pick::config_hash` and the files'
/// hashes (`Cell::hashes`).
pub struct Made<'a> {
    pub config_hash: &'a str,
    pub files: &'a [(String, String)],
}

/// The journal row of one answer of `route` (the caller adds what its route knows: seq, camera,
/// frame, target, σ, time, image).
pub fn journal_row(
    made: Made,
    route: &str,
    status: &str,
    answer: String,
    asked: &Asked,
) -> crate::journal::Record {
    crate::journal::Record::new(route, status, answer, made.config_hash, made.files, asked.text())
}

/// The plan of an image for the fields asked (on a worker: `cell` and `det` are its).
pub fn plan(
    cell: &Cell,
    det: &mut TagDetector,
    image: &[u8],
    fields: &PickFields,
) -> Result<PickPlan, Error> {
    let request = super::pick_request(cell, fields)?;
    Ok(crate::pick::plan_encoded(cell, det, image, &request)?)
}
