//! The image routes: `/v1/pick`, `/v1/locate`, `/v1/analyze` (token-guarded when a token is set).

use super::super::error::ApiError;
use super::super::extract::ImageUpload;
use super::super::metrics::record_stages;
use super::super::pool::on_pool;
use super::super::state::AppState;
use crate::api;
use axum::extract::{Query, State};
use axum::response::{IntoResponse, Response};
use axum::Json;

routes! {
    post "/v1/pick" => pick,
    post "/v1/locate" => locate,
    post "/v1/analyze" => analyze,
}

type QueryResult = Result<Query<api::PickFields>, axum::extract::rejection::QueryRejection>;

/// The query string's pick fields; the extractor's own rejection is plain text, so it is mapped here
/// to the common error shape.
fn query_fields(q: QueryResult) -> Result<api::PickFields, ApiError> {
    let Query(q) = q.map_err(|e| {
        ApiError::new(
            crate::error::ErrorCode::BadArgument,
            format!("query: {}", e.body_text()),
        )
    })?;
    Ok(q)
}

async fn pick(
    State(st): State<AppState>,
    q: QueryResult,
    upload: ImageUpload<api::PickFields>,
) -> Result<Response, ApiError> {
    let fields = api::PickFields::merged(query_fields(q)?, upload.request)?;
    let bytes = upload.bytes;
    // The answer is built on the worker, with the cell the plan was made with (a reload meanwhile
    // must not change its vendor format or names).
    let (plan, answer) = on_pool(&st, move |cell, det| {
        let request = api::pick_request(cell, &fields)?;
        let plan = crate::pick::plan_encoded(cell, det, &bytes, &request)?;
        let answer = api::PickAnswer::new(&plan, cell);
        Ok((plan, answer))
    })
    .await?;
    record_stages(&st, &plan.timings_ms);
    if let Some(code) = api::refusal_code(plan.status) {
        let msg = plan.warnings.last().cloned().unwrap_or_else(|| code.to_string());
        return Err(ApiError::new(code, msg).with(serde_json::to_value(&answer)?));
    }
    Ok(Json(answer).into_response())
}

/// `current_deg` (query or `request` part) is the joint state at capture, required by eye-in-hand
/// cells; `target` is not used here.
async fn locate(
    State(st): State<AppState>,
    q: QueryResult,
    upload: ImageUpload<api::PickFields>,
) -> Result<Json<api::LocateAnswer>, ApiError> {
    let fields = api::PickFields::merged(query_fields(q)?, upload.request)?;
    let bytes = upload.bytes;
    let out = on_pool(&st, move |cell, det| {
        let capture = api::pick_request(cell, &fields)?.current;
        Ok(crate::perception::locate_encoded(
            cell,
            det,
            &bytes,
            capture.as_deref(),
        )?)
    })
    .await?;
    record_stages(&st, &out.timings_ms);
    Ok(Json(api::LocateAnswer::from(&out)))
}

/// As `locate`: `current_deg` places the work plane of an eye-in-hand cell.
async fn analyze(
    State(st): State<AppState>,
    q: QueryResult,
    upload: ImageUpload<api::PickFields>,
) -> Result<Json<api::AnalyzeAnswer>, ApiError> {
    let fields = api::PickFields::merged(query_fields(q)?, upload.request)?;
    let bytes = upload.bytes;
    let out = on_pool(&st, move |cell, _| {
        let capture = api::pick_request(cell, &fields)?.current;
        Ok(crate::perception::analyze_encoded(
            cell,
            &bytes,
            capture.as_deref(),
        )?)
    })
    .await?;
    Ok(Json(api::AnalyzeAnswer::from(&out)))
}
