//! The frame headers of answers made from a camera's frame.

use axum::http::header;
use axum::response::Response;

/// `x-frame-camera`, `x-frame-seq` and `x-frame-age-ms` of an answer made from a camera's frame.
pub(super) fn frame_headers(camera: &str, f: &crate::cameras::Frame) -> Vec<(header::HeaderName, String)> {
    vec![
        (
            header::HeaderName::from_static("x-frame-camera"),
            camera.to_string(),
        ),
        (header::HeaderName::from_static("x-frame-seq"), f.seq.to_string()),
        (
            header::HeaderName::from_static("x-frame-age-ms"),
            f.age().as_millis().to_string(),
        ),
    ]
}

/// The response with `headers` set (a value that is not a header value is left out).
pub(super) fn with_headers(mut resp: Response, headers: Vec<(header::HeaderName, String)>) -> Response {
    for (k, v) in headers {
        if let Ok(v) = header::HeaderValue::from_str(&v) {
            resp.headers_mut().insert(k, v);
        }
    }
    resp
}
