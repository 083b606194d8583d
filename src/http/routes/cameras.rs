//! Camera sources: `GET /v1/cameras` (each camera's state), `PUT /v1/cameras/{id}/frame` (a frame
//! for a push camera), `GET /v1/cameras/{id}/frame` (the latest frame as PNG). Token-guarded when
//! a token is set.

use super::super::error::ApiError;
use super::super::extract::ImageUpload;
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
    Json(api::CamerasAnswer::of(&st.cameras().statuses()))
}

/// The body is an image in any form the image routes take (raw or a multipart `image` part). It
/// must be a frame this cell's camera could have taken: its header's size the camera's (checked
/// before anything is decoded: 400 `IMAGE_SIZE_MISMATCH`), and it must decode whole (its own
/// code otherwise). Only then does it become the camera's latest frame: a bad push is refused
/// and the camera keeps its last good frame, so one bad request cannot take it out for the picks.
async fn push(
    State(st): State<AppState>,
    Path(id): Path<String>,
    upload: ImageUpload<serde_json::Value>,
) -> Result<Json<api::FrameStored>, ApiError> {
    let sources = st.cameras();
    let src = sources.get(&id)?.clone();
    let bytes = upload.bytes;
    let frame = st
        .on_pool(move |cell, _| {
            crate::perception::decode(cell, &bytes).map_err(api::Error::from)?;
            Ok(src.push(bytes)?)
        })
        .await?;
    Ok(Json(api::FrameStored::of(&id, &frame)))
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct FrameQuery {
    /// `1`/`true`: draw the part analysis (contours, centroids, principal axes, labels) on it.
    overlay: Option<String>,
    /// Eye-in-hand cells: the joints at capture, which place the work plane for the overlay.
    current_deg: Option<String>,
}

/// What the camera sees now: its latest frame (whatever its age) decoded and sent as PNG, with the
/// frame headers; with `overlay=1` the part analysis drawn on it.
async fn latest(
    State(st): State<AppState>,
    Path(id): Path<String>,
    q: Result<axum::extract::Query<FrameQuery>, axum::extract::rejection::QueryRejection>,
) -> Result<Response, ApiError> {
    let axum::extract::Query(q) = q.map_err(|e| {
        ApiError::new(
            crate::error::ErrorCode::BadArgument,
            format!("query: {}", e.body_text()),
        )
    })?;
    let overlay = match q.overlay.as_deref() {
        None => false,
        Some(o) => api::flag_text(o).ok_or_else(|| {
            ApiError::new(
                crate::error::ErrorCode::BadArgument,
                format!("overlay must be 0 or 1, got `{o}`"),
            )
        })?,
    };
    let sources = st.cameras();
    let src = sources.get(&id)?;
    let frame = src
        .latest()
        .ok_or_else(|| crate::cameras::SourceError::NoFrame(id.clone()))?;
    let bytes = frame.bytes.clone();
    let fields = api::PickFields {
        current_deg: q.current_deg.map(serde_json::Value::String),
        target: None,
        camera: None,
        overlay: None,
    };
    let png = st
        .on_pool(move |cell, _| {
            let d = crate::perception::decode(cell, &bytes)?;
            if !overlay {
                return Ok(crate::vision::encode_png(&d.image)?);
            }
            let capture = api::pick_request(cell, &fields)?.current;
            let camera_from_plane = cell.camera_from_plane(capture.as_deref())?;
            let a = crate::perception::analyze(cell, &d.image, &camera_from_plane)?;
            Ok(crate::perception::overlay_png(&d.image, &a)?)
        })
        .await?;
    let resp = ([(header::CONTENT_TYPE, "image/png")], png).into_response();
    Ok(super::headers::with_headers(
        resp,
        super::headers::frame_headers(&id, &frame),
    ))
}
