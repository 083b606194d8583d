//! Camera sources: `GET /v1/cameras` (each camera's state), `PUT /v1/cameras/{id}/frame` (a frame
//! for a push camera), `GET /v1/cameras/{id}/frame` (the latest frame as PNG). Token-guarded when
//! a token is set.

use super::super::error::ApiError;
use super::super::extract::ImageUpload;
use super::super::pool::on_pool;
use super::super::state::AppState;
use crate::api;
use axum::extract::{Path, State};
use axum::http::header;
use axum::response::{IntoResponse, Response};
use axum::Json;

routes! {
    get "/v1/cameras" => cameras,
    put "/v1/cameras/{id}/frame" => push,
    get "/v1/cameras/{id}/frame" => latest,
}

async fn cameras(State(st): State<AppState>) -> Json<api::CamerasAnswer> {
    Json(api::CamerasAnswer::of(&st.sources().statuses()))
}

/// The body is an image in any form the image routes take (raw or a multipart `image` part); its
/// header is checked (format, size) and it becomes the camera's latest frame.
async fn push(
    State(st): State<AppState>,
    Path(id): Path<String>,
    upload: ImageUpload<serde_json::Value>,
) -> Result<Json<api::FrameStored>, ApiError> {
    let sources = st.sources();
    let src = sources.get(&id)?;
    let frame = src.push(upload.bytes)?;
    Ok(Json(api::FrameStored::of(&id, &frame)))
}

/// What the camera sees now: its latest frame (whatever its age) decoded and sent as PNG, with
/// `x-frame-seq` and `x-frame-age-ms` headers.
async fn latest(State(st): State<AppState>, Path(id): Path<String>) -> Result<Response, ApiError> {
    let sources = st.sources();
    let src = sources.get(&id)?;
    let frame = src
        .latest()
        .ok_or_else(|| crate::sources::SourceError::NoFrame(id.clone()))?;
    let age_ms = frame.age().as_millis().to_string();
    let bytes = frame.bytes.clone();
    let png = on_pool(&st, move |cell, _| {
        let d = crate::perception::decode(cell, &bytes)?;
        Ok(crate::vision::encode_png(&d.image)?)
    })
    .await?;
    Ok((
        [
            (header::CONTENT_TYPE, "image/png".to_string()),
            (
                header::HeaderName::from_static("x-frame-seq"),
                frame.seq.to_string(),
            ),
            (header::HeaderName::from_static("x-frame-age-ms"), age_ms),
        ],
        png,
    )
        .into_response())
}
