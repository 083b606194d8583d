//! Extractors shared by the routes, each rejecting in the common error shape:
//! - [`ImageUpload`]: an image as a raw body (`image/*`, `application/octet-stream` or no content
//!   type) or a `multipart/form-data` form with one `image` part and an optional `request` JSON part;
//! - [`JsonBody`]: a JSON body read up to the body limit.

use super::error::ApiError;
use super::state::AppState;
use crate::error::ErrorCode;
use axum::body::Body;
use axum::extract::{FromRequest, Multipart};
use axum::http::{header, Request};
use serde::de::DeserializeOwned;

/// The request's content type, lower case ("" when absent).
pub(super) fn content_type(req: &Request<Body>) -> String {
    req.headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("")
        .to_ascii_lowercase()
}

/// The whole body, up to the configured limit (413 `BODY_TOO_LARGE` beyond it).
pub(super) async fn read_body(st: &AppState, body: Body) -> Result<axum::body::Bytes, ApiError> {
    let limit = st.settings().body_limit_bytes;
    axum::body::to_bytes(body, limit)
        .await
        .map_err(|e| super::body::read_error(&e, limit))
}

/// Parses JSON, 400 `BAD_JSON` with serde's message (line, column, field) otherwise.
pub(super) fn parse_json<T: DeserializeOwned>(b: &[u8], what: &str) -> Result<T, ApiError> {
    serde_json::from_slice(b).map_err(|e| ApiError::new(ErrorCode::BadJson, format!("{what}: {e}")))
}

fn multipart_err(e: impl std::fmt::Display) -> ApiError {
    ApiError::new(ErrorCode::BadArgument, format!("multipart: {e}"))
}

/// Opens a multipart form (the caller checked the content type).
pub(super) async fn multipart(req: Request<Body>) -> Result<Multipart, ApiError> {
    Multipart::from_request(req, &()).await.map_err(multipart_err)
}

/// The next part of a form: (name, file name, bytes).
pub(super) async fn next_part(
    mp: &mut Multipart,
) -> Result<Option<(String, Option<String>, axum::body::Bytes)>, ApiError> {
    let Some(field) = mp.next_field().await.map_err(form_err)? else {
        return Ok(None);
    };
    let name = field.name().unwrap_or("").to_string();
    let file = field.file_name().map(str::to_string);
    let data = field.bytes().await.map_err(form_err)?;
    Ok(Some((name, file, data)))
}

/// A form that could not be read: 413 when the body limit stopped it, else 400 (it ends early, has no
/// closing boundary, a bad chunk): the client's mistake, not "too large".
fn form_err(e: axum::extract::multipart::MultipartError) -> ApiError {
    // The body guard's own refusals (idle body, in-flight budget) keep their codes; the size limit
    // (found in the error chain by the same walk) is 413.
    let guarded = super::body::read_error(&e, 0);
    if [ErrorCode::BodyTimeout, ErrorCode::Overloaded].contains(&guarded.code) {
        return guarded;
    }
    if e.status() == axum::http::StatusCode::PAYLOAD_TOO_LARGE || guarded.code == ErrorCode::BodyTooLarge {
        ApiError::new(
            ErrorCode::BodyTooLarge,
            format!("multipart form too large: {}", e.body_text()),
        )
    } else {
        multipart_err(e.body_text())
    }
}

/// An uploaded image and, from a multipart form, its `request` part parsed as `R`.
pub struct ImageUpload<R> {
    pub bytes: Vec<u8>,
    pub request: Option<R>,
}

impl<R: DeserializeOwned + Send> FromRequest<AppState> for ImageUpload<R> {
    type Rejection = ApiError;

    async fn from_request(req: Request<Body>, st: &AppState) -> Result<Self, ApiError> {
        let ct = content_type(&req);
        if ct.starts_with("multipart/form-data") {
            let mut mp = multipart(req).await?;
            let (mut image, mut request) = (None, None);
            let duplicate = |n: &str| {
                ApiError::new(
                    ErrorCode::BadArgument,
                    format!("multipart part `{n}` given twice"),
                )
            };
            while let Some((name, _, data)) = next_part(&mut mp).await? {
                match name.as_str() {
                    "image" if image.is_some() => return Err(duplicate("image")),
                    "request" if request.is_some() => return Err(duplicate("request")),
                    "image" => image = Some(data.to_vec()),
                    "request" => request = Some(parse_json::<R>(&data, "request part")?),
                    other => {
                        return Err(ApiError::new(
                            ErrorCode::BadArgument,
                            format!("unexpected multipart part `{other}`"),
                        ))
                    }
                }
            }
            let bytes = image
                .ok_or_else(|| ApiError::new(ErrorCode::BadArgument, "multipart form has no `image` part"))?;
            return Ok(ImageUpload { bytes, request });
        }
        if !(ct.starts_with("image/") || ct.starts_with("application/octet-stream") || ct.is_empty()) {
            return Err(ApiError::new(
                ErrorCode::UnsupportedMediaType,
                format!("content type `{ct}`: send an image body or multipart/form-data"),
            ));
        }
        let b = read_body(st, req.into_body()).await?;
        Ok(ImageUpload {
            bytes: b.to_vec(),
            request: None,
        })
    }
}

/// A JSON request body parsed as `T` (unknown fields are refused where `T` says so).
pub struct JsonBody<T>(pub T);

impl<T: DeserializeOwned> FromRequest<AppState> for JsonBody<T> {
    type Rejection = ApiError;

    /// Every JSON body is an object: serde would also read a struct from an array of its fields in
    /// order, which is not a contract anyone can keep.
    async fn from_request(req: Request<Body>, st: &AppState) -> Result<Self, ApiError> {
        let b = read_body(st, req.into_body()).await?;
        let v: serde_json::Value = parse_json(&b, "request body")?;
        if !v.is_object() {
            return Err(ApiError::new(
                ErrorCode::BadJson,
                "request body: must be a JSON object",
            ));
        }
        let t = serde_json::from_value(v)
            .map_err(|e| ApiError::new(ErrorCode::BadJson, format!("request body: {e}")))?;
        Ok(JsonBody(t))
    }
}
