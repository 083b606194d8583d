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
