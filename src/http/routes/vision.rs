//! The image routes: `/v1/pick`, `/v1/locate`, `/v1/analyze` (token-guarded when a token is set).

use super::super::error::ApiError;
use super::super::extract::ImageUpload;
use super::super::state::AppState;
use super::headers::{frame_headers, with_headers};
use crate::api;
use crate::service::pick;
use axum::extract::{Query, State};
use axum::response::{IntoResponse, Response};
use axum::Json;
use std::sync::Arc;

routes! {
    post "/v1/pick" => pick,
    post "/v1/locate" => locate,
    post "/v1/analyze" => analyze,
}

type QueryResult = Result<Query<api::PickFields>, axum::extract::rejection::QueryRejection>;

/// The image to work on: the posted one, or with `camera` (and no body) that camera's latest frame
/// if it is fresh (503 `NO_FRAME`, `STALE_FRAME`, `CAMERA_DOWN` otherwise; 404 `UNKNOWN_CAMERA`).
fn image_or_frame(
    st: &AppState,
    fields: &api::PickFields,
    posted: Vec<u8>,
) -> Result<(Arc<Vec<u8>>, Option<crate::cameras::Frame>), ApiError> {
    let Some(id) = &fields.camera else {
        return Ok((Arc::new(posted), None));
    };
    if !posted.is_empty() {
        return Err(ApiError::new(
            crate::error::ErrorCode::BadArgument,
            format!("both an image and camera `{id}` given: send one"),
        ));
    }
    let frame = st.cameras().get(id)?.fresh()?;
    Ok((frame.bytes.clone(), Some(frame)))
}

/// The frame headers of an answer made from a camera's frame (none for a posted image).
fn headers_of(
    frame: &Option<crate::cameras::Frame>,
    camera: &Option<String>,
) -> Vec<(axum::http::HeaderName, String)> {
    match (frame, camera) {
        (Some(f), Some(c)) => frame_headers(c, f),
        _ => Vec::new(),
    }
}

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
    let (bytes, frame) = image_or_frame(&st, &fields, upload.bytes)?;
    let headers = headers_of(&frame, &fields.camera);
    let p = pick::pick(&st, fields, bytes, frame.as_ref().map(|f| f.seq)).await?;
    if let Some(code) = api::refusal_code(p.plan.status) {
        let msg = p
            .plan
            .warnings
            .last()
            .cloned()
            .unwrap_or_else(|| code.to_string());
        let err = ApiError::new(code, msg).with(serde_json::to_value(&p.answer)?);
        return Ok(with_headers(err.into_response(), headers));
    }
    let body = ([(axum::http::header::CONTENT_TYPE, "application/json")], p.text);
    Ok(with_headers(body.into_response(), headers))
}

/// `current_deg` (query or `request` part) is the joint state at capture, required by eye-in-hand
/// cells; `target` is not used here.
async fn locate(
    State(st): State<AppState>,
    q: QueryResult,
    upload: ImageUpload<api::PickFields>,
) -> Result<Response, ApiError> {
    let fields = api::PickFields::merged(query_fields(q)?, upload.request)?;
    let (bytes, frame) = image_or_frame(&st, &fields, upload.bytes)?;
    let camera = fields.camera.clone();
    let out = st
        .on_pool(move |cell, det| {
            let capture = api::pick_request(cell, &fields)?.current;
            Ok(crate::perception::locate_encoded(
                cell,
                det,
                &bytes,
                capture.as_deref(),
            )?)
        })
        .await?;
    st.record_stages(&out.timings_ms);
    let answer = Json(api::LocateAnswer::from(&out)).into_response();
    Ok(with_headers(answer, headers_of(&frame, &camera)))
}

/// As `locate`: `current_deg` places the work plane of an eye-in-hand cell.
async fn analyze(
    State(st): State<AppState>,
    q: QueryResult,
    upload: ImageUpload<api::PickFields>,
) -> Result<Response, ApiError> {
    let fields = api::PickFields::merged(query_fields(q)?, upload.request)?;
    let (bytes, frame) = image_or_frame(&st, &fields, upload.bytes)?;
    let camera = fields.camera.clone();
    let out = st
        .on_pool(move |cell, _| {
            let capture = api::pick_request(cell, &fields)?.current;
            Ok(crate::perception::analyze_encoded(
                cell,
                &bytes,
                capture.as_deref(),
            )?)
        })
        .await?;
    let answer = Json(api::AnalyzeAnswer::from(&out)).into_response();
    Ok(with_headers(answer, headers_of(&frame, &camera)))
}
