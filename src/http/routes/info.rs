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
    Json(
        json!({"status": "ready", "cell": cell, "workers": st.settings().workers, "warnings": st.settings().warnings}),
    )
}

async fn cell(State(st): State<AppState>) -> Json<api::CellSummary> {
    Json(api::CellSummary::from(&*st.cell()))
}
