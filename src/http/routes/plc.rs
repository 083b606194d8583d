//! The PLC routes: `POST /v1/plc/pick` (a pick from a camera's frame, answered synchronously in the
//! flat format of `api::plc`), `GET /v1/plc/result?seq=N` (a stored answer), `GET /v1/plc/status`.
//!
//! Every answer is HTTP 200 with the flat body — `st` carries the outcome — because PLC HTTP
//! clients report other statuses as transport faults and some drop their body; the one exception is
//! 401 (with `WWW-Authenticate: Basic`), which Basic-auth clients need to send their credentials.
//!
//! Retry safety (`super::super::plc_store`): the same request again (same camera, `seq`, target,
//! joints, `fresh`, within `serve --plc-replay-s`) returns the first answer's bytes, never a second
//! motion; the same `seq` with another request is `SEQ_REUSED`. While a pick runs on a camera, its
//! own request waits for its answer and any other `seq` on that camera is answered `BUSY` (and not
//! stored: it can be sent again). The pick runs in its own task, so a PLC that gives up on the
//! connection still finds the answer on its retry. With `serve --journal`, each answer is committed
//! to the journal before it is stored (and so before it is sent), and the journal's last answers
//! are read back at start-up: a retry after a restart gets the first answer's bytes.

use super::super::plc_store::{Ask, Slot, Stored};
use super::super::pool::on_pool;
use super::super::state::AppState;
use crate::api;
use crate::error::ErrorCode;
use axum::body::Bytes;
use axum::extract::{Query, State};
use axum::http::{header, HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use std::sync::Arc;
use std::time::Instant;

routes! {
    post "/v1/plc/pick" => pick,
    get "/v1/plc/result" => result,
    get "/v1/plc/status" => status,
}

/// Largest PLC request body (its fields are a few dozen bytes).
const MAX_BODY: usize = super::super::body::PLC_BODY_BYTES;

/// A PLC pick (HTTP or Modbus): what the store says of its request (its answer when it is a
/// retry, running, reused, busy), or it is started now in its own task (bounded by
/// `serve --plc-timeout-ms`), so a client that goes away still finds the answer when it asks
/// again. One motion per request. A camera the cell does not have is refused before the store.
pub(in crate::http) fn start(
    st: &AppState,
    req: api::PlcRequest,
    started: Instant,
    route: &'static str,
) -> Result<(Ask, Slot), ErrorCode> {
    let cell = st.cell();
    let ask = Ask::of(&req, &cell).ok_or(if cell.cameras.is_empty() {
        ErrorCode::NotConfigured
    } else {
        ErrorCode::UnknownCamera
    })?;
    let slot = st.plc().begin(&ask, st.settings().plc_replay_max_age);
    if let Slot::Started = slot {
        let (st2, ask2) = (st.clone(), ask.clone());
        tokio::spawn(async move {
            let request = serde_json::json!({
                "seq": req.seq, "target": req.target, "current_deg": req.current_deg,
                "camera": req.camera, "fresh": req.fresh,
            });
            let (flat, text, taken) = run(&st2, req, started).await;
            if let Some(j) = st2.journal().cloned() {
                let row = journal_row(&st2, route, &flat, &text, request.to_string(), ask2.seq, taken);
                // Committed before the answer is stored (and sent): a retry after a restart finds it.
                let _ = tokio::task::spawn_blocking(move || j.write_sync(row)).await;
            }
            st2.plc().finish(
                &ask2,
                Stored {
                    text: text.into(),
                    flat,
                },
            );
        });
    }
    Ok((ask, slot))
}

/// The journal row of a PLC answer.
fn journal_row(
    st: &AppState,
    route: &'static str,
    flat: &api::Flat,
    text: &str,
    request: String,
    seq: u64,
    taken: Taken,
) -> crate::journal::Record {
    let cell = st.cell();
    let row = crate::journal::Record::new(
        route,
        flat.message_or_ok(),
        text.to_string(),
        &crate::pick::config_hash(&cell),
        &cell.hashes,
        request,
    );
    let row = crate::journal::Record {
        seq: Some(seq),
        total_ms: Some(flat.ms as f64),
        ..row
    };
    match taken {
        Some((camera, frame_id, image)) => crate::journal::Record {
            camera: Some(camera),
            frame_id: Some(frame_id),
            ..row
        }
        .with_image(&image, st.recorder().is_some()),
        None => row,
    }
}

fn flat(body: impl Into<String>) -> Response {
    (
        StatusCode::OK,
        [(header::CONTENT_TYPE, "application/json")],
        body.into(),
    )
        .into_response()
}

/// A refusal in the flat format, as a response (for the layers in front of the PLC routes).
pub(in crate::http) fn flat_refusal(st: &AppState, code: ErrorCode) -> Response {
    flat(refusal(st, code, 0))
}

fn refusal(st: &AppState, code: ErrorCode, seq: u64) -> String {
    let cell = st.cell();
    let layout = api::Layout::of(&cell);
    api::Flat::refusal(&layout, code, seq).render(&layout)
}

/// The query pairs, the API key (`key`) taken out.
fn pairs(q: Vec<(String, String)>) -> Vec<(String, String)> {
    q.into_iter().filter(|(k, _)| k != "key").collect()
}

async fn pick(
    State(st): State<AppState>,
    Query(q): Query<Vec<(String, String)>>,
    body: axum::body::Body,
) -> Response {
    let started = Instant::now();
    // Read here, not by an extractor: every error of the body is a flat answer too.
    let body: Bytes = match axum::body::to_bytes(body, MAX_BODY).await {
        Ok(b) => b,
        Err(e) => return flat(refusal(&st, super::super::body::read_error(&e, MAX_BODY).code, 0)),
    };
    let req = match api::plc_request(pairs(q), &body) {
        Ok(r) => r,
        Err(e) => return flat(refusal(&st, e.code, 0)),
    };
    let seq = req.seq;
    let ask = match start(&st, req, started, "plc") {
        Ok((_, Slot::Stored(a))) => return flat(a.text.to_string()),
        Ok((_, Slot::Busy)) => return flat(refusal(&st, ErrorCode::Busy, seq)),
        Ok((_, Slot::Reused)) => return flat(refusal(&st, ErrorCode::SeqReused, seq)),
        Ok((ask, Slot::Running | Slot::Started)) => ask,
        Err(code) => return flat(refusal(&st, code, seq)),
    };
    // Wait for this request's answer (ours, or the first call's when this is a retry).
    let store = st.plc();
    let wait = st.settings().plc_timeout + std::time::Duration::from_secs(1);
    let until = tokio::time::Instant::now() + wait;
    loop {
        let notified = store.done.notified();
        tokio::pin!(notified);
        notified.as_mut().enable();
        if let Some(a) = store.answer_of(&ask) {
            return flat(a.text.to_string());
        }
        if tokio::time::timeout_at(until, notified).await.is_err() {
            // The pick task bounds itself by plc_timeout; this is a last resort.
            return flat(refusal(&st, ErrorCode::Timeout, seq));
        }
    }
}

/// What the journal keeps of a PLC pick besides its answer: the camera, the frame's number and
/// its bytes (None when no frame was taken).
type Taken = Option<(String, u64, Arc<Vec<u8>>)>;

/// One PLC pick: the frame (the latest fresh one, or with `fresh` the next one, waited for up to
/// 80 % of the timeout), the plan on the pool, the flat answer; the whole within `serve --plc-timeout-ms` (else `TIMEOUT`).
async fn run(st: &AppState, req: api::PlcRequest, started: Instant) -> (api::Flat, String, Taken) {
    let cell = st.cell();
    let layout = api::Layout::of(&cell);
    let seq = req.seq;
    let timeout = st.settings().plc_timeout;
    let work = async {
        let sources = st.sources();
        let id = match req
            .camera
            .clone()
            .or_else(|| cell.cameras.first().map(|c| c.id.clone()))
        {
            Some(id) => id,
            None => {
                return Err(api::Error::new(
                    ErrorCode::NotConfigured,
                    "the cell has no camera",
                ))
            }
        };
        let src = sources.get(&id)?.clone();
        let frame = if req.fresh {
            // 80 % of the time for the frame, the rest for the pick.
            let (after, src, wait) = (src.last_seq(), src.clone(), timeout.mul_f64(0.8));
            tokio::task::spawn_blocking(move || src.wait_newer(after, wait))
                .await
                .map_err(|e| api::Error::new(ErrorCode::Internal, format!("frame wait: {e}")))??
        } else {
            src.fresh()?
        };
        let taken = (id.clone(), frame.seq, frame.bytes.clone());
        let fields = api::PickFields {
            current_deg: req.current_deg.clone(),
            target: req.target.clone(),
            camera: Some(id),
            overlay: None,
        };
        let bytes = frame.bytes.clone();
        let lay = layout.clone();
        let (mut flat, timings) = on_pool(st, move |cell, det| {
            let request = api::pick_request(cell, &fields)?;
            let plan = crate::pick::plan_encoded(cell, det, &bytes, &request)?;
            Ok((api::Flat::of_plan(&plan, cell, &lay, seq), plan.timings_ms))
        })
        .await?;
        super::super::metrics::record_stages(st, &timings);
        flat.frame_age_ms = frame.age().as_millis() as u64;
        Ok((flat, taken))
    };
    let (mut flat, taken) = match tokio::time::timeout(timeout, work).await {
        Ok(Ok((f, t))) => (f, Some(t)),
        Ok(Err(e)) => (api::Flat::refusal(&layout, e.code, seq), None),
        Err(_) => (api::Flat::refusal(&layout, ErrorCode::Timeout, seq), None),
    };
    flat.ms = started.elapsed().as_millis() as u64;
    let text = flat.render(&layout);
    (flat, text, taken)
}

/// A stored answer, byte for byte (the newest of that seq on `camera`, default the cell's first);
/// `BUSY` while that seq runs, `NOT_FOUND` when it is not stored.
async fn result(State(st): State<AppState>, Query(q): Query<Vec<(String, String)>>) -> Response {
    let (mut seq, mut camera) = (None, None);
    for (k, v) in q {
        match k.as_str() {
            "seq" => {
                seq = v
                    .trim()
                    .parse::<u64>()
                    .ok()
                    .filter(|s| (1..=api::SEQ_MAX).contains(s))
            }
            "camera" => camera = Some(v),
            "key" => {}
            _ => return flat(refusal(&st, ErrorCode::BadArgument, 0)),
        }
    }
    let Some(seq) = seq else {
        return flat(refusal(&st, ErrorCode::BadArgument, 0));
    };
    let cell = st.cell();
    let Some(camera) = camera.or_else(|| cell.cameras.first().map(|c| c.id.clone())) else {
        return flat(refusal(&st, ErrorCode::NotConfigured, seq));
    };
    let store = st.plc();
    if let Some(a) = store.stored(&camera, seq) {
        return flat(a.text.to_string());
    }
    let code = if store.running(&camera) == Some(seq) {
        ErrorCode::Busy
    } else {
        ErrorCode::NotFound
    };
    flat(refusal(&st, code, seq))
}

/// Why a PLC pick on `camera` (none: the cell's first) could not run now: no robot or camera
/// configured, or the camera's frame missing, stale or the camera down; None when it could.
pub(in crate::http) fn problem(st: &AppState, camera: Option<&str>) -> Option<ErrorCode> {
    let cell = st.cell();
    if cell.robot.is_none() {
        return Some(ErrorCode::NotConfigured);
    }
    let Some(id) = camera.or(cell.cameras.first().map(|c| c.id.as_str())) else {
        return Some(ErrorCode::NotConfigured);
    };
    match st.sources().get(id) {
        Ok(s) => s.fresh().err().map(|e| e.code()),
        Err(e) => Some(e.code()),
    }
}

/// Ready, busy or error, the last answered seq, and the longest answer this cell can give.
async fn status(State(st): State<AppState>) -> Response {
    let cell = st.cell();
    let (running, last) = st.plc().status();
    let problem = problem(&st, None);
    let state = if running {
        1
    } else if problem.is_some() {
        2
    } else {
        0
    };
    flat(api::status_answer(
        state,
        problem,
        last,
        api::longest_answer(&cell).len(),
    ))
}

/// Whether a PLC request carries the token: as a bearer token, an `X-API-Key` header, a `key`
/// query parameter, or the password of Basic auth (any user name). Always true without a token.
pub fn plc_authorized(token: Option<&str>, headers: &HeaderMap, query: Option<&str>) -> bool {
    let Some(t) = token else { return true };
    if super::super::auth::authorized(Some(t), headers) {
        return true;
    }
    let eq = |got: &[u8]| super::super::auth::constant_time_eq(got, t.as_bytes());
    if headers
        .get("x-api-key")
        .is_some_and(|v| eq(v.as_bytes().trim_ascii()))
    {
        return true;
    }
    if let Some(q) = query {
        let found = q
            .split('&')
            .filter_map(|p| p.split_once('='))
            .any(|(k, v)| k == "key" && eq(percent_decode(v).as_bytes()));
        if found {
            return true;
        }
    }
    headers
        .get(header::AUTHORIZATION)
        .and_then(|v| basic_password(v.as_bytes()))
        .is_some_and(|p| eq(&p))
}

/// `%XX` and `+` decoded (a query value).
fn percent_decode(s: &str) -> String {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        match b[i] {
            b'+' => out.push(b' '),
            b'%' if i + 2 < b.len() && b[i + 1].is_ascii_hexdigit() && b[i + 2].is_ascii_hexdigit() => {
                let hex = |c: u8| (c as char).to_digit(16).unwrap_or(0) as u8;
                out.push(hex(b[i + 1]) * 16 + hex(b[i + 2]));
                i += 2;
            }
            c => out.push(c),
        }
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

/// The password of `Basic base64(user:password)`.
pub fn basic_password(v: &[u8]) -> Option<Vec<u8>> {
    let (scheme, rest) = (v.get(..6)?, v.get(6..)?);
    if !scheme.eq_ignore_ascii_case(b"basic ") {
        return None;
    }
    let decoded = base64_decode(rest.trim_ascii())?;
    let colon = decoded.iter().position(|&c| c == b':')?;
    Some(decoded[colon + 1..].to_vec())
}

/// Standard base64 (RFC 4648, with or without padding).
fn base64_decode(s: &[u8]) -> Option<Vec<u8>> {
    let val = |c: u8| -> Option<u32> {
        Some(match c {
            b'A'..=b'Z' => c - b'A',
            b'a'..=b'z' => c - b'a' + 26,
            b'0'..=b'9' => c - b'0' + 52,
            b'+' => 62,
            b'/' => 63,
            _ => return None,
        } as u32)
    };
    let s: Vec<u8> = s.iter().copied().filter(|&c| c != b'=').collect();
    if s.len() % 4 == 1 || s.len() > 4096 {
        return None;
    }
    let mut out = Vec::with_capacity(s.len() * 3 / 4);
    for chunk in s.chunks(4) {
        let mut n = 0u32;
        for (i, &c) in chunk.iter().enumerate() {
            n |= val(c)? << (18 - 6 * i);
        }
        let bytes = [(n >> 16) as u8, (n >> 8) as u8, n as u8];
        out.extend_from_slice(&bytes[..chunk.len() - 1]);
    }
    Some(out)
}

/// The PLC routes' guard: 401 with the flat body and `WWW-Authenticate: Basic` unless
/// [`plc_authorized`]; `st` 68 `TOO_MANY_ATTEMPTS` while the address is shut out for wrong keys.
pub(in crate::http) async fn require_key(
    State(st): State<AppState>,
    req: axum::extract::Request,
    next: axum::middleware::Next,
) -> Response {
    let token = st.settings().token.clone();
    let h = req.headers();
    let presented = h.contains_key(header::AUTHORIZATION)
        || h.contains_key("x-api-key")
        || req
            .uri()
            .query()
            .is_some_and(|q| q.split('&').any(|p| p.starts_with("key=")));
    let check = super::super::auth::check_key(&st, req.extensions(), presented, || {
        plc_authorized(token.as_deref(), req.headers(), req.uri().query())
    });
    match check {
        super::super::auth::KeyCheck::Ok => next.run(req).await,
        super::super::auth::KeyCheck::ShutOut => flat(refusal(&st, ErrorCode::TooManyAttempts, 0)),
        super::super::auth::KeyCheck::Wrong => (
            StatusCode::UNAUTHORIZED,
            [
                (header::CONTENT_TYPE, "application/json"),
                (header::WWW_AUTHENTICATE, "Basic realm=\"workcell\""),
            ],
            refusal(&st, ErrorCode::Unauthorized, 0),
        )
            .into_response(),
    }
}
