//! The pick use case of the running service (`api::picking` without the service: the plan and
//! answer of an image, and the journal row): on the worker pool with the cell in effect, journaled
//! and recorded when those are on. `/v1/pick` answers the JSON; the PLC flow (`plc`, for the HTTP
//! flat routes and Modbus) renders the same plan flat.

use super::Service;
use crate::api::{self, picking, Asked};
use crate::config::Cell;
use crate::pick::PickPlan;
use std::sync::Arc;

/// An answered image pick.
pub struct Picked {
    pub plan: PickPlan,
    pub answer: api::PickAnswer,
    /// The answer's JSON, once: the response body and the journal's row.
    pub text: String,
}

/// An image pick (`/v1/pick`): planned on the pool with the cell in effect, answered, journaled
/// and recorded when those are on. `frame` is the camera frame the image is, if it is one.
pub async fn pick(
    st: &Service,
    fields: api::PickFields,
    image: Arc<Vec<u8>>,
    frame: Option<u64>,
) -> Result<Picked, api::Error> {
    let (bytes, f, cell) = (image.clone(), fields.clone(), st.cell());
    // The answer is built on the worker, with the cell the plan was made with (a reload meanwhile
    // must not change its vendor format or names).
    let (plan, answer) = st
        .on_cell(cell.clone(), move |cell, det| {
            let plan = picking::plan(cell, det, &bytes, &f)?;
            let answer = api::PickAnswer::with_overlay(&plan, cell, f.overlay == Some(true));
            Ok((plan, answer))
        })
        .await?;
    st.record_stages(&plan.timings_ms);
    let text = serde_json::to_string(&answer)?;
    let picked = Picked { plan, answer, text };
    journal(st, &cell, &picked, &fields, &image, frame);
    record(st, &picked, &fields, &image);
    Ok(picked)
}

/// Journals an image pick; the row is built on the journal's writer thread (the image hash costs
/// the request nothing).
fn journal(
    st: &Service,
    cell: &Arc<Cell>,
    p: &Picked,
    fields: &api::PickFields,
    image: &Arc<Vec<u8>>,
    frame: Option<u64>,
) {
    let Some(j) = st.journal() else { return };
    let (cell, fields, image, keep) = (
        cell.clone(),
        fields.clone(),
        image.clone(),
        st.recorder().is_some(),
    );
    let (status, text, total, hash) = (
        p.answer.status,
        p.text.clone(),
        p.plan.timings_ms.total,
        p.plan.config_hash.clone(),
    );
    let (target, sigma) = (
        p.answer.target.as_ref().map(|t| t.name.clone()),
        p.answer.position_sigma_m,
    );
    j.submit_with(move || {
        let made = picking::Made {
            config_hash: &hash,
            files: &cell.hashes,
        };
        let row = picking::journal_row(made, "pick", status, text, &Asked::of_fields(&fields));
        crate::journal::Record {
            camera: fields.camera.clone(),
            frame_id: frame,
            target,
            position_sigma_m: sigma,
            total_ms: Some(total),
            ..row
        }
        .with_image(&image, keep)
    });
}

/// Saves an image pick as a replayable record (`serve --record`).
fn record(st: &Service, p: &Picked, f: &api::PickFields, image: &Arc<Vec<u8>>) {
    let Some(rec) = st.recorder() else { return };
    rec.record(super::record::Record {
        image: image.clone(),
        sidecar: serde_json::json!({
            "route": "/v1/pick",
            "request": {"target": f.target, "current_deg": f.current_deg, "camera": f.camera},
            "recorded": {
                "status": p.answer.status,
                "target": p.answer.target.as_ref().map(|t| &t.name),
                "joints_deg": p.answer.grasp.as_ref().map(|g| &g.joints_deg),
            },
        }),
    });
}
