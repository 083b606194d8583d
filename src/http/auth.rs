//! Bearer-token authorisation as a layer on the protected route groups (image routes and
//! calibration). Without a configured token every request passes. Wrong keys are counted by
//! client address ([`Guesses`]): beyond [`MAX_FAILED_KEYS`] in [`GUESS_WINDOW`] the address is
//! refused for [`SHUT_OUT`], doubling with each further shut-out up to [`MAX_SHUT_OUT`], without
//! its key being compared.

use super::error::ApiError;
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

/// The layer: 401 `UNAUTHORIZED` in the common error shape unless the token matches; 429
/// `TOO_MANY_ATTEMPTS` while the client's address is shut out for wrong keys ([`Guesses`]).
pub(super) async fn require_token(State(keys): State<Keys>, req: Request<Body>, next: Next) -> Response {
    let presented = req.headers().contains_key(header::AUTHORIZATION);
    let check = keys.check(req.extensions(), presented, || {
        authorized(keys.token(), req.headers())
    });
    match check {
        KeyCheck::Ok => next.run(req).await,
        KeyCheck::Wrong => {
            ApiError::new(ErrorCode::Unauthorized, "missing or wrong bearer token").into_response()
        }
        KeyCheck::ShutOut => ApiError::new(
            ErrorCode::TooManyAttempts,
            format!(
                "too many wrong keys from this address: refused for {} s",
                SHUT_OUT.as_secs()
            ),
        )
        .into_response(),
    }
}

/// Failed keys an address may send within [`GUESS_WINDOW`] before it is shut out.
pub const MAX_FAILED_KEYS: u32 = 10;
/// The window failed keys are counted in.
pub const GUESS_WINDOW: std::time::Duration = std::time::Duration::from_secs(60);
/// How long an address that sent too many wrong keys is refused (429 `TOO_MANY_ATTEMPTS`) before
/// its key is compared again — a correct one included: the comparisons are what is limited. Each
/// further shut-out of the same address doubles it, up to [`MAX_SHUT_OUT`].
pub const SHUT_OUT: std::time::Duration = std::time::Duration::from_secs(30);
/// The longest shut-out.
pub const MAX_SHUT_OUT: std::time::Duration = std::time::Duration::from_secs(3600);
/// Addresses tracked at most (the oldest entry is forgotten first).
const TRACKED: usize = 4096;

/// Wrong keys by client address: at most [`MAX_FAILED_KEYS`] per [`GUESS_WINDOW`], then a shut-out
/// without a comparison (issue 33: 2,857 guesses a second went unchecked).
#[derive(Default)]
pub struct Guesses {
    by_address: std::sync::Mutex<std::collections::HashMap<std::net::IpAddr, Guessing>>,
}

#[derive(Clone, Copy)]
struct Guessing {
    since: std::time::Instant,
    failed: u32,
    shut_until: Option<std::time::Instant>,
    /// Shut-outs so far (each doubles the next).
    strikes: u32,
}

impl Guesses {
    fn lock(&self) -> std::sync::MutexGuard<'_, std::collections::HashMap<std::net::IpAddr, Guessing>> {
        self.by_address.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Whether `ip` is shut out now.
    pub fn shut_out(&self, ip: std::net::IpAddr) -> bool {
        let now = std::time::Instant::now();
        self.lock()
            .get(&ip)
            .and_then(|g| g.shut_until)
            .is_some_and(|t| now < t)
    }

    /// Counts a wrong key from `ip`.
    pub fn failed(&self, ip: std::net::IpAddr) {
        let now = std::time::Instant::now();
        let mut m = self.lock();
        if m.len() >= TRACKED && !m.contains_key(&ip) {
            if let Some(oldest) = m.iter().min_by_key(|(_, g)| g.since).map(|(k, _)| *k) {
                m.remove(&oldest);
            }
        }
        let g = m.entry(ip).or_insert(Guessing {
            since: now,
            failed: 0,
            shut_until: None,
            strikes: 0,
        });
        if now.duration_since(g.since) > GUESS_WINDOW {
            (g.since, g.failed) = (now, 0);
        }
        g.failed += 1;
        if g.failed > MAX_FAILED_KEYS {
            let shut = SHUT_OUT.saturating_mul(1 << g.strikes.min(7)).min(MAX_SHUT_OUT);
            g.strikes += 1;
            g.shut_until = Some(now + shut);
            (g.since, g.failed) = (now + shut, 0);
        }
    }
}

/// What the key check says of a request: `Ok`, `Wrong` (counted), or `ShutOut` (not compared).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum KeyCheck {
    Ok,
    Wrong,
    ShutOut,
}

/// The configured token and the wrong-key limiter: what the key checks of every route use.
#[derive(Clone)]
pub(super) struct Keys {
    token: Option<std::sync::Arc<str>>,
    guesses: std::sync::Arc<Guesses>,
}

impl Keys {
    pub(super) fn new(token: Option<String>) -> Keys {
        Keys {
            token: token.map(Into::into),
            guesses: Default::default(),
        }
    }

    pub(super) fn token(&self) -> Option<&str> {
        self.token.as_deref()
    }

    /// Checks a request's key with `check`, unless its address is shut out; a wrong key that was
    /// sent (`presented`) is counted against its address.
    pub(super) fn check(
        &self,
        ext: &axum::http::Extensions,
        presented: bool,
        check: impl FnOnce() -> bool,
    ) -> KeyCheck {
        let ip = ext.get::<super::conn::Peer>().map(|p| p.0);
        if ip.is_some_and(|ip| self.guesses.shut_out(ip)) {
            return KeyCheck::ShutOut;
        }
        if check() {
            return KeyCheck::Ok;
        }
        if let (Some(ip), true) = (ip, presented) {
            self.guesses.failed(ip);
        }
        KeyCheck::Wrong
    }
}

/// Whether a PLC request carries the token: as a bearer token, an `X-API-Key` header, a `key`
/// query parameter, or the password of Basic auth (any user name). Always true without a token.
pub fn plc_authorized(token: Option<&str>, headers: &HeaderMap, query: Option<&str>) -> bool {
    let Some(t) = token else { return true };
    if authorized(Some(t), headers) {
        return true;
    }
    let eq = |got: &[u8]| constant_time_eq(got, t.as_bytes());
    if headers
        .get("x-api-key")
        .is_some_and(|v| eq(v.as_bytes().trim_ascii()))
    {
        return true;
    }
    let in_query = query
        .is_some_and(|q| form_urlencoded::parse(q.as_bytes()).any(|(k, v)| k == "key" && eq(v.as_bytes())));
    in_query
        || headers
            .get(header::AUTHORIZATION)
            .and_then(|v| basic_password(v.as_bytes()))
            .is_some_and(|p| eq(&p))
}

/// The password of `Basic base64(user:password)` (standard base64, with or without padding).
pub fn basic_password(v: &[u8]) -> Option<Vec<u8>> {
    use base64::Engine as _;
    let (scheme, rest) = (v.get(..6)?, v.get(6..)?);
    if !scheme.eq_ignore_ascii_case(b"basic ") || rest.len() > 4096 {
        return None;
    }
    let engine = base64::engine::GeneralPurpose::new(
        &base64::alphabet::STANDARD,
        base64::engine::GeneralPurposeConfig::new()
            .with_decode_padding_mode(base64::engine::DecodePaddingMode::Indifferent)
            .with_decode_allow_trailing_bits(true),
    );
    let decoded = engine.decode(rest.trim_ascii()).ok()?;
    let colon = decoded.iter().position(|&c| c == b':')?;
    Some(decoded[colon + 1..].to_vec())
}
