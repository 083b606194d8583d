//! The browser console at `/`: one page, its script and its style sheet, embedded in the binary
//! (no CDN, no build step). The console calls only the public API, so it needs no token itself;
//! the API routes it calls are guarded as for any client.

use axum::http::header;
use axum::response::{IntoResponse, Response};

routes! {
    get "/" => index,
    get "/console/app.js" => script,
    get "/console/app.css" => style,
}

/// The console's files as compiled in.
pub const INDEX_HTML: &str = include_str!("../console/index.html");
pub const APP_JS: &str = include_str!("../console/app.js");
pub const APP_CSS: &str = include_str!("../console/app.css");

/// Only this service's own scripts, styles and API; images from blob URLs of the files a user
/// chose (and the empty data-URI favicon).
const CSP: &str = "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' blob: data:; connect-src 'self'; form-action 'none'; frame-ancestors 'none'; base-uri 'none'";

fn asset(content_type: &'static str, body: &'static str) -> Response {
    (
        [
            (header::CONTENT_TYPE, content_type),
            // Revalidated on every load: a new binary serves its own console at once.
            (header::CACHE_CONTROL, "no-cache"),
            (header::CONTENT_SECURITY_POLICY, CSP),
            (header::X_CONTENT_TYPE_OPTIONS, "nosniff"),
        ],
        body,
    )
        .into_response()
}

async fn index() -> Response {
    asset("text/html; charset=utf-8", INDEX_HTML)
}

async fn script() -> Response {
    asset("text/javascript; charset=utf-8", APP_JS)
}

async fn style() -> Response {
    asset("text/css; charset=utf-8", APP_CSS)
}
