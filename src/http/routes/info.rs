//! Liveness, readiness, metrics and the loaded cell.

use super::super::state::AppState;
use crate::api;
use axum::extract::State;
use axum::Json;
use serde_json::{json, Value};

routes! {
    get "/healthz" => healthz,
    get "/readyz" => readyz,
    get "/metrics" => super::super::metrics::metrics,
    get "/v1/cell" => cell,
}

async fn healthz() -> Json<Value> {
    Json(json!({"status": "ok", "version": env!("CARGO_PKG_VERSION")}))
}

/// Ready: the cell is loaded. `cell` is the cell file's name (no absolute paths in answers);
/// `warnings` lists what an operator must see (e.g. exposed without a token).
async fn readyz(State(st): State<AppState>) -> Json<Value> {
    let cell = st
        .cell()
        .file
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    // Cameras: up or not, and how old their latest frame is (a down camera is not a service
    // failure: the image routes still serve posted images).
    let cameras: Vec<Value> = st
        .cameras()
        .statuses()
        .iter()
        .map(|c| json!({"id": c.id, "connected": c.connected, "last_frame_age_ms": c.last_frame_age_ms}))
        .collect();
    let mut warnings = st.settings().warnings.clone();
    warnings.extend(st.recorder().and_then(|r| r.warning()));
    warnings.extend(st.journal().and_then(|j| j.warning()));
    let longest = api::longest_answer(&st.cell()).len();
    if longest > api::PLC_STRING_BYTES {
        warnings.push(format!(
            "the longest /v1/plc/pick answer of this cell is {longest} bytes, more than a PLC string's {} (joint limits, workspace box or gripper limits with more digits)",
            api::PLC_STRING_BYTES
        ));
    }
    Json(
        json!({"status": "ready", "cell": cell, "workers": st.settings().workers, "warnings": warnings, "cameras": cameras}),
    )
}

async fn cell(State(st): State<AppState>) -> Json<api::CellSummary> {
    Json(api::CellSummary::from(&*st.cell()))
}
