//! Requests a browser was tricked into sending, and the `nosniff` header on every answer.
//!
//! - **DNS rebinding**: a page on `evil.example` whose name is made to resolve to 127.0.0.1 can
//!   read what the service answers, with `Host: evil.example`. A `Host` that is not an IP
//!   literal, `localhost` or a name given with `serve --allow-host` is refused (403
//!   `FORBIDDEN_ORIGIN`) while the service is bound to loopback, or whenever `--allow-host` names
//!   any; bound beyond loopback without it, names are not known in advance (the token protects such
//!   a service).
//! - **Cross-site requests (CSRF)**: a page elsewhere can make the browser `POST` a `text/plain`
//!   body without a preflight — a PLC pick, a reload. A state-changing request (`POST`, `PUT`,
//!   `DELETE`, `PATCH`) whose `Origin` is not this service's own (its host and port equal to
//!   `Host`, or an `--allow-host` name) is refused, and so is one a browser marks
//!   `Sec-Fetch-Site: cross-site`; one it marks `same-origin` passes. Clients that are not browsers
//!   send none of these headers.
//!
//! A request without `Host` (an HTTP/1.0 PLC) passes. The PLC routes answer in their flat format.

use super::state::AppState;
use crate::error::ErrorCode;
use axum::extract::{Request, State};
use axum::http::{header, HeaderMap, HeaderValue, Method};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

/// The host name of a `host[:port]` authority (brackets of an IPv6 literal kept off).
fn host_name(authority: &str) -> &str {
    if let Some(rest) = authority.strip_prefix('[') {
        return rest.split(']').next().unwrap_or("");
    }
    authority.rsplit_once(':').map_or(authority, |(h, _)| h)
}

/// Whether `name` needs no configuration to be trusted: an IP literal or `localhost`.
fn literal_or_localhost(name: &str) -> bool {
    name.parse::<std::net::IpAddr>().is_ok() || name.eq_ignore_ascii_case("localhost")
}

fn allowed_name(name: &str, allowed: &[String]) -> bool {
    allowed.iter().any(|a| a.eq_ignore_ascii_case(name))
}

/// Why the request is refused, if it is.
fn refusal(method: &Method, headers: &HeaderMap, loopback: bool, allowed: &[String]) -> Option<String> {
    let text = |h: header::HeaderName| headers.get(h).and_then(|v| v.to_str().ok()).map(str::trim);
    let host = text(header::HOST);
    if let Some(h) = host {
        let name = host_name(h);
        let checked = loopback || !allowed.is_empty();
        if checked && !literal_or_localhost(name) && !allowed_name(name, allowed) {
            return Some(format!(
                "Host `{h}` is not this service's (an IP address, localhost, or serve --allow-host)"
            ));
        }
    }
    let changes = [Method::POST, Method::PUT, Method::DELETE, Method::PATCH].contains(method);
    if !changes {
        return None;
    }
    let fetch_site = headers
        .get("sec-fetch-site")
        .map(|v| v.as_bytes().to_ascii_lowercase());
    match fetch_site.as_deref() {
        Some(b"cross-site") => {
            return Some("a cross-site request from a browser (Sec-Fetch-Site: cross-site)".into())
        }
        // The browser says the page is this service's own (behind a proxy `Origin` may name the
        // public host while `Host` is the proxy's, and a no-referrer page sends `Origin: null`).
        Some(b"same-origin") => return None,
        _ => {}
    }
    let origin = text(header::ORIGIN)?;
    let authority = origin.split_once("://").map_or("", |(_, a)| a);
    let same = host.is_some_and(|h| h.eq_ignore_ascii_case(authority));
    if same || (!authority.is_empty() && allowed_name(host_name(authority), allowed)) {
        return None;
    }
    Some(format!("Origin `{origin}` is not this service's own"))
}

/// The layer: refuses what [`refusal`] names, and marks every answer `nosniff`.
pub(super) async fn guard(State(st): State<AppState>, req: Request, next: Next) -> Response {
    let s = st.settings();
    let why = refusal(req.method(), req.headers(), s.loopback_only, &s.allowed_hosts);
    let mut resp = match why {
        Some(_) if req.uri().path().starts_with("/v1/plc/") => {
            super::error::flat_refusal(&st, ErrorCode::ForbiddenOrigin)
        }
        Some(m) => super::error::ApiError::new(ErrorCode::ForbiddenOrigin, m).into_response(),
        None => next.run(req).await,
    };
    resp.headers_mut().insert(
        header::X_CONTENT_TYPE_OPTIONS,
        HeaderValue::from_static("nosniff"),
    );
    resp
}
