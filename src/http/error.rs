//! Rendering of [`crate::api::Error`] as the HTTP error answer: the code's status and
//! `{"error": {"code", "numeric_code", "message", "details"}}`; a 5xx is logged once with its cause.

use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde_json::json;

/// Every HTTP error answer.
pub use crate::api::Error as ApiError;

/// The HTTP status of an error answer.
pub fn status_of(e: &ApiError) -> StatusCode {
    // Every code's status is a valid error status (tested in `error.rs`): the fallback cannot fire.
    StatusCode::from_u16(e.code.http_status()).unwrap_or(StatusCode::INTERNAL_SERVER_ERROR)
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let status = status_of(&self);
        if status.is_server_error() {
            eprintln!(
                "{}",
                json!({"level": "error", "code": self.code.as_str(), "cause": self.message})
            );
        }
        (status, Json(error_body(self.code, &self.message, self.details))).into_response()
    }
}

/// The error answer's JSON, `{"error": {"code", "numeric_code", "message", "details"}}`.
pub(super) fn error_body(
    code: crate::error::ErrorCode,
    message: &str,
    details: serde_json::Value,
) -> serde_json::Value {
    json!({"error": {
        "code": code.as_str(),
        "numeric_code": code.numeric(),
        "message": message,
        "details": details,
    }})
}

/// A PLC route's answer: HTTP 200 and the flat body (PLC clients report other statuses as transport
/// faults and some drop their body).
pub(super) fn flat(body: impl Into<String>) -> Response {
    (
        StatusCode::OK,
        [(axum::http::header::CONTENT_TYPE, "application/json")],
        body.into(),
    )
        .into_response()
}

/// A refusal in the PLC routes' flat format (for the layers in front of them too).
pub(super) fn flat_refusal(st: &crate::service::Service, code: crate::error::ErrorCode) -> Response {
    flat(crate::service::plc::refusal(st, code, 0))
}
