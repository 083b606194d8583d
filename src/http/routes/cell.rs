//! `POST /v1/cell/check`: validate a cell file before deploying it (token-guarded when a token is set).

use super::super::error::ApiError;
use super::super::extract::read_body;
use super::super::pool::on_pool;
use super::super::state::AppState;
use crate::api;
use crate::error::ErrorCode;
use axum::body::Body;
use axum::extract::State;
use axum::http::Request;
use axum::Json;

routes! {
    post "/v1/cell/check" => check,
}

/// The body is the cell's TOML text (any content type); its files resolve from the served cell's
/// folder and must lie inside the calibration folder. 200 with the summary of the cell it would
/// load, 400 `BAD_CONFIG` with `details.key` otherwise.
async fn check(State(st): State<AppState>, req: Request<Body>) -> Result<Json<api::CellSummary>, ApiError> {
    let bytes = read_body(&st, req.into_body()).await?;
    let text = String::from_utf8(bytes.to_vec())
        .map_err(|_| ApiError::new(ErrorCode::BadConfig, "the cell file is not UTF-8 text"))?;
    Ok(Json(
        on_pool(&st, move |cell, _| api::check_cell(cell, &text)).await?,
    ))
}
