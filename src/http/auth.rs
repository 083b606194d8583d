//! Bearer-token authorisation as a layer on the protected route groups (image routes and
//! calibration). Without a configured token every request passes.

use super::error::ApiError;
use super::state::AppState;
use crate::error::ErrorCode;
use axum::body::Body;
use axum::extract::State;
use axum::http::{header, HeaderMap, Request};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

/// Equal in time independent of where the bytes differ (the length is not secret).
pub(super) fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    if a.len() != b.len() {
        return false;
    }
    a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// The credentials of an `Authorization: Bearer TOKEN` header (scheme case-insensitive, RFC 7235).
fn bearer(headers: &HeaderMap) -> Option<&[u8]> {
    let v = headers.get(header::AUTHORIZATION)?.as_bytes();
    let (scheme, rest) = (v.get(..7)?, v.get(7..)?);
    scheme.eq_ignore_ascii_case(b"bearer ").then(|| rest.trim_ascii())
}

/// Whether the headers carry the configured token (always true without one).
pub fn authorized(token: Option<&str>, headers: &HeaderMap) -> bool {
    match token {
        None => true,
        Some(t) => bearer(headers).is_some_and(|got| constant_time_eq(got, t.as_bytes())),
    }
}

/// The layer: 401 `UNAUTHORIZED` in the common error shape unless the token matches.
pub(super) async fn require_token(State(st): State<AppState>, req: Request<Body>, next: Next) -> Response {
    if authorized(st.settings().token.as_deref(), req.headers()) {
        next.run(req).await
    } else {
        ApiError::new(ErrorCode::Unauthorized, "missing or wrong bearer token").into_response()
    }
}
