//! `POST /v1/cell/check`: validate a cell file before deploying it; `POST /v1/cell/reload`: put the
//! cell's files, as they are now on disk, in effect (both token-guarded when a token is set).

use super::super::error::ApiError;
use super::super::extract::read_body;
use super::super::state::AppState;
use crate::api;
use crate::error::ErrorCode;
use axum::body::Body;
use axum::extract::State;
use axum::http::Request;
use axum::Json;

routes! {
    get "/v1/cell/resolved" => resolved,
    post "/v1/cell/check" => check,
    post "/v1/cell/reload" => reload,
}

/// The served cell with every default filled in, as `workcell cell check` prints it: camera model,
/// plane, mounting, robot, tool, safety box, part outlines, tags, cameras and file hashes.
async fn resolved(State(st): State<AppState>) -> Json<serde_json::Value> {
    Json(api::resolved_cell(&st.cell()))
}

/// Reloads the served cell file and every file it names, atomically: the new cell serves the next
/// request, requests in flight finish on the old one; a bad file is 400 `BAD_CONFIG` with the file
/// and key, and the running cell stays.
async fn reload(State(st): State<AppState>) -> Result<Json<api::ReloadAnswer>, ApiError> {
    Ok(Json(reload_now(&st).await?))
}

/// The reload itself (also run after a calibration write, so the new camera is in effect at once).
pub(in crate::http) async fn reload_now(st: &AppState) -> Result<api::ReloadAnswer, ApiError> {
    let _one_at_a_time = st.reload_lock().await;
    let current = st.cell();
    let (cell, answer) = tokio::task::spawn_blocking(move || api::reload_cell(&current))
        .await
        .map_err(|e| ApiError::new(ErrorCode::Internal, format!("reload: {e}")))??;
    st.replace_cell(cell);
    Ok(answer)
}

/// The body is the cell's TOML text (any content type); its files resolve from the served cell's
/// folder and must lie inside the calibration folder. 200 with the summary of the cell it would
/// load, 400 `BAD_CONFIG` with `details.key` otherwise.
async fn check(State(st): State<AppState>, req: Request<Body>) -> Result<Json<api::CellSummary>, ApiError> {
    let bytes = read_body(&st, req.into_body()).await?;
    let text = String::from_utf8(bytes.to_vec())
        .map_err(|_| ApiError::new(ErrorCode::BadConfig, "the cell file is not UTF-8 text"))?;
    Ok(Json(
        st.on_pool(move |cell, _| api::check_cell(cell, &text)).await?,
    ))
}
