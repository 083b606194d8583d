//! `workcell journal export`: journaled picks as a batch set — each row that kept its image (the
//! service recorded images: `serve --record`) becomes `rec_<time ms>_<row id>.<ext>`, a sidecar
//! with the request and the journaled answer (`recorded`: status, target, joint targets) and the
//! row's journal fields, and `set.toml` names the cell; `workcell batch DIR` replays them and
//! checks each answer is the journaled one.

use super::error::Error;
use crate::error::ErrorCode;
use crate::journal::{Journal, Query};
use crate::vision::image::extension_of as extension;
use serde::Serialize;
use serde_json::{json, Value};
use std::path::Path;

/// What an export wrote.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ExportAnswer {
    pub rows: usize,
    pub exported: usize,
    /// Rows without an image (journaled while the service did not record images): not exported.
    pub without_image: usize,
    pub out: String,
}

/// The `recorded` block of a sidecar from a journaled answer: an HTTP answer's status, target and
/// grasp joints; a PLC flat answer's status only (its joints are rounded to 0.01°).
fn recorded(route: &str, status: &str, answer: &str) -> Value {
    let v: Value = serde_json::from_str(answer).unwrap_or(Value::Null);
    if route == "pick" {
        json!({
            "status": status,
            "target": v["target"]["name"],
            "joints_deg": v["grasp"]["joints_deg"],
        })
    } else {
        json!({"status": status})
    }
}

/// Exports the rows of `journal` matching `q` (all of them when `q.limit` is 0) into `out` as a
/// batch set for `cell_file`.
pub fn export_journal(
    journal: &Path,
    q: &Query,
    out: &Path,
    cell_file: &Path,
) -> Result<ExportAnswer, Error> {
    let j = Journal::open_read(journal).map_err(|e| Error::new(e.code(), e.to_string()))?;
    std::fs::create_dir_all(out)
        .map_err(|e| Error::new(ErrorCode::BadArgument, format!("{}: {e}", out.display())))?;
    let io = |e: std::io::Error| Error::new(ErrorCode::BadArgument, format!("{}: {e}", out.display()));
    let cell = std::fs::canonicalize(cell_file).unwrap_or_else(|_| cell_file.to_path_buf());
    std::fs::write(
        out.join("set.toml"),
        format!(
            "# Exported by `workcell journal export` from {}: replay with `workcell batch {}`.\ncell = {}\n",
            journal.display(),
            out.display(),
            toml::Value::String(cell.display().to_string())
        ),
    )
    .map_err(io)?;
    let (mut rows, mut exported, mut without_image) = (0, 0, 0);
    let mut page = Query {
        limit: crate::journal::MAX_LIMIT,
        ..q.clone()
    };
    loop {
        let batch = j.query(&page).map_err(|e| Error::new(e.code(), e.to_string()))?;
        if batch.is_empty() {
            break;
        }
        for r in &batch {
            rows += 1;
            let Some(image) = j.image(r.id).map_err(|e| Error::new(e.code(), e.to_string()))? else {
                without_image += 1;
                continue;
            };
            let stem = format!("rec_{:013}_{:06}", r.record.time_ms, r.id);
            let request: Value = serde_json::from_str(&r.record.request).unwrap_or(Value::Null);
            let sidecar = json!({
                "route": r.record.route,
                "request": {"target": request["target"], "current_deg": request["current_deg"], "camera": request["camera"]},
                "recorded": recorded(&r.record.route, &r.record.status, &r.record.answer),
                "journal": {"id": r.id, "cell": r.cell, "time_ms": r.record.time_ms, "seq": r.record.seq,
                            "config_hash": r.record.config_hash, "image_hash": r.record.image_hash},
            });
            std::fs::write(out.join(format!("{stem}.{}", extension(&image))), &image).map_err(io)?;
            std::fs::write(
                out.join(format!("{stem}.json")),
                serde_json::to_string_pretty(&sidecar).unwrap_or_default(),
            )
            .map_err(io)?;
            exported += 1;
            if q.limit > 0 && rows >= q.limit {
                break;
            }
        }
        if q.limit > 0 && rows >= q.limit {
            break;
        }
        // The next page: the rows after the last one.
        page.after_id = batch.last().map(|r| r.id);
    }
    Ok(ExportAnswer {
        rows,
        exported,
        without_image,
        out: out.display().to_string(),
    })
}
