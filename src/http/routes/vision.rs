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
/// The image to work on: the posted one, or with `camera` (and no body) that camera's latest frame
/// if it is fresh (503 `NO_FRAME`, `STALE_FRAME`, `CAMERA_DOWN` otherwise; 404 `UNKNOWN_CAMERA`).
fn image_or_frame(
    st: &AppState,
    fields: &api::PickFields,
    posted: Vec<u8>,
) -> Result<(std::sync::Arc<Vec<u8>>, Option<crate::sources::Frame>), ApiError> {
    let Some(id) = &fields.camera else {
        return Ok((std::sync::Arc::new(posted), None));
    };
    if !posted.is_empty() {
        return Err(ApiError::new(
            crate::error::ErrorCode::BadArgument,
            format!("both an image and camera `{id}` given: send one"),
        ));
    }
    let frame = st.sources().get(id)?.fresh()?;
    Ok((frame.bytes.clone(), Some(frame)))
}

/// The frame headers of an answer made from a camera's frame (none for a posted image).
fn frame_headers(
    frame: &Option<crate::sources::Frame>,
    camera: &Option<String>,
) -> Vec<(axum::http::HeaderName, String)> {
    match (frame, camera) {
        (Some(f), Some(c)) => super::cameras::frame_headers(c, f),
        _ => Vec::new(),
    }
}

pub(super) fn with_headers(mut resp: Response, headers: Vec<(axum::http::HeaderName, String)>) -> Response {
    for (k, v) in headers {
        if let Ok(v) = axum::http::HeaderValue::from_str(&v) {
            resp.headers_mut().insert(k, v);
        }
    }
    resp
}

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
    let camera = fields.camera.clone();
    let recorded = st.recorder().map(|_| (bytes.clone(), fields.clone()));
    let journaled = st.journal().map(|_| (bytes.clone(), fields.clone()));
    // The answer is built on the worker, with the cell the plan was made with (a reload meanwhile
    // must not change its vendor format or names).
    let (plan, answer, hashes) = on_pool(&st, move |cell, det| {
        let request = api::pick_request(cell, &fields)?;
        let plan = crate::pick::plan_encoded(cell, det, &bytes, &request)?;
        let answer = api::PickAnswer::with_overlay(&plan, cell, fields.overlay == Some(true));
        Ok((plan, answer, cell.hashes.clone()))
    })
    .await?;
    record_stages(&st, &plan.timings_ms);
    // The answer's JSON, once: the response body and the journal's row.
    let text = serde_json::to_string(&answer)?;
    if let (Some(j), Some((image, f))) = (st.journal(), journaled) {
        // Built on the journal's writer thread: the image hash costs the request nothing.
        let (a, keep, frame_id, total) = (
            text.clone(),
            st.recorder().is_some(),
            frame.as_ref().map(|fr| fr.seq),
            plan.timings_ms.total,
        );
        let (status, config_hash, target, sigma) = (
            answer.status,
            answer.config_hash.clone(),
            answer.target.as_ref().map(|t| t.name.clone()),
            answer.position_sigma_m,
        );
        j.submit_with(move || {
            let request =
                serde_json::json!({"target": f.target, "current_deg": f.current_deg, "camera": f.camera, "overlay": f.overlay});
            let row = crate::journal::Record::new("pick", status, a, &config_hash, &hashes, request.to_string());
            crate::journal::Record {
                camera: f.camera,
                frame_id,
                target,
                position_sigma_m: sigma,
                total_ms: Some(total),
                ..row
            }
            .with_image(&image, keep)
        });
    }
    if let (Some(rec), Some((image, f))) = (st.recorder(), recorded) {
        rec.record(super::super::record::Record {
            image,
            sidecar: serde_json::json!({
                "route": "/v1/pick",
                "request": {"target": f.target, "current_deg": f.current_deg, "camera": f.camera},
                "recorded": {
                    "status": answer.status,
                    "target": answer.target.as_ref().map(|t| &t.name),
                    "joints_deg": answer.grasp.as_ref().map(|g| &g.joints_deg),
                },
            }),
        });
    }
    let headers = frame_headers(&frame, &camera);
    if let Some(code) = api::refusal_code(plan.status) {
        let msg = plan.warnings.last().cloned().unwrap_or_else(|| code.to_string());
        let err = ApiError::new(code, msg).with(serde_json::to_value(&answer)?);
        return Ok(with_headers(err.into_response(), headers));
    }
    let body = ([(axum::http::header::CONTENT_TYPE, "application/json")], text);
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
    let answer = Json(api::LocateAnswer::from(&out)).into_response();
    Ok(with_headers(answer, frame_headers(&frame, &camera)))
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
    let out = on_pool(&st, move |cell, _| {
        let capture = api::pick_request(cell, &fields)?.current;
        Ok(crate::perception::analyze_encoded(
            cell,
            &bytes,
            capture.as_deref(),
        )?)
    })
    .await?;
    let answer = Json(api::AnalyzeAnswer::from(&out)).into_response();
    Ok(with_headers(answer, frame_headers(&frame, &camera)))
}
