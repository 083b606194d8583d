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

async fn readyz(State(st): State<AppState>) -> Json<Value> {
    Json(
        json!({"status": "ready", "cell": st.cell().file.display().to_string(), "workers": st.settings().workers}),
    )
}

async fn cell(State(st): State<AppState>) -> Json<api::CellSummary> {
    Json(api::CellSummary::from(st.cell()))
}
