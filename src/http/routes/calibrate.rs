//! Calibration over HTTP: `/v1/calibrate/camera` (board views as multipart) and
//! `/v1/calibrate/hand-eye` (JSON samples); token-guarded when a token is set.

use super::super::error::ApiError;
use super::super::extract::{content_type, multipart, next_part, parse_json, JsonBody};
use super::super::state::AppState;
use crate::api;
use crate::error::ErrorCode;
use axum::body::Body;
use axum::extract::State;
use axum::http::Request;
use axum::Json;

routes! {
    post "/v1/calibrate/camera" => camera,
    post "/v1/calibrate/hand-eye" => hand_eye,
    get "/v1/calibrations" => calibrations,
    post "/v1/calibrations/restore" => restore,
}

/// Any write to the cell's files needs a token, unless the service was started with
/// `--allow-unauthenticated-writes` (the token itself is checked by the group's auth layer).
fn writes_allowed(st: &AppState) -> Result<(), ApiError> {
    if st.settings().token.is_none() && !st.settings().allow_unauthenticated_writes {
        return Err(ApiError::new(
            ErrorCode::WritesDisabled,
            "calibration writes need WORKCELL_TOKEN (or serve --allow-unauthenticated-writes)",
        ));
    }
    Ok(())
}

/// Views one calibration request may carry.
pub const MAX_VIEWS: usize = 200;

/// Camera intrinsics from uploaded views of a board: multipart with one `request` JSON part and the
/// views as `image` parts (their file names name the views); with `write` the result replaces the
/// cell's camera file and is in effect for the next request.
async fn camera(
    State(st): State<AppState>,
    req: Request<Body>,
) -> Result<Json<api::CameraCalAnswer>, ApiError> {
    if !content_type(&req).starts_with("multipart/form-data") {
        return Err(ApiError::new(
            ErrorCode::UnsupportedMediaType,
            "send multipart/form-data with a `request` part and `image` parts",
        ));
    }
    let mut mp = multipart(req).await?;
    let (mut request, mut views): (Option<api::CameraCalRequest>, Vec<(String, Vec<u8>)>) =
        (None, Vec::new());
    while let Some((name, file, data)) = next_part(&mut mp).await? {
        match name.as_str() {
            "request" => request = Some(parse_json(&data, "request part")?),
            "image" => {
                if views.len() >= MAX_VIEWS {
                    return Err(ApiError::new(
                        ErrorCode::BadInput,
                        format!("at most {MAX_VIEWS} views per calibration"),
                    ));
                }
                let view = file.unwrap_or_else(|| format!("view_{:03}", views.len()));
                views.push((view, data.to_vec()));
            }
            other => {
                return Err(ApiError::new(
                    ErrorCode::BadArgument,
                    format!("unexpected multipart part `{other}`"),
                ))
            }
        }
    }
    let r = request
        .ok_or_else(|| ApiError::new(ErrorCode::BadArgument, "multipart form has no `request` part"))?;
    // Refuse a bad board before any view is decoded.
    r.board_spec().board()?;
    if r.write {
        writes_allowed(&st)?;
    }
    let mut out = st
        .on_pool(move |cell, _| api::calibrate_cell_camera(cell, &r, views))
        .await?;
    if out.written.is_some() {
        applied(&st, &mut out.warnings).await;
    }
    Ok(Json(out))
}

/// Hand-eye calibration from posted samples (joints through the named or the cell's robot). Answers
/// the result; writing it into the cell is left to the integrator.
async fn hand_eye(
    State(st): State<AppState>,
    JsonBody(r): JsonBody<api::HandEyeRequest>,
) -> Result<Json<api::HandEyeAnswer>, ApiError> {
    Ok(Json(
        st.on_pool(move |cell, _| api::calibrate_cell_hand_eye(cell, r))
            .await?,
    ))
}

/// The cell's camera file, the camera the service loaded, and the kept versions (newest first).
async fn calibrations(State(st): State<AppState>) -> Result<Json<api::CalibrationsAnswer>, ApiError> {
    Ok(Json(st.on_pool(|cell, _| api::list_calibrations(cell)).await?))
}

/// Puts a kept version back as the cell's camera file (token required, like every write) and puts it
/// in effect; answers the new listing.
async fn restore(
    State(st): State<AppState>,
    JsonBody(r): JsonBody<api::RestoreRequest>,
) -> Result<Json<api::CalibrationsAnswer>, ApiError> {
    writes_allowed(&st)?;
    let mut out = st
        .on_pool(move |cell, _| api::restore_calibration(cell, &r))
        .await?;
    applied(&st, &mut out.warnings).await;
    if out.warnings.is_empty() {
        out.loaded = out.current.clone();
    }
    Ok(Json(out))
}

/// After a write: the cell is reloaded so the new camera serves the next request; a reload that
/// fails (another file broken meanwhile) leaves the running cell and says so.
async fn applied(st: &AppState, warnings: &mut Vec<String>) {
    if let Err(e) = super::cell::reload_now(st).await {
        warnings.push(format!(
            "written, but the cell was not reloaded (the running cell stays): {}",
            e.message
        ));
    }
}
