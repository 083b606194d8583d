//! The PLC routes: `POST /v1/plc/pick` (a pick from a camera's frame, answered synchronously in the
//! flat format of `api::plc`), `GET /v1/plc/result?seq=N` (a stored answer), `GET /v1/plc/status`.
//!
//! Every answer is HTTP 200 with the flat body — `st` carries the outcome — because PLC HTTP
//! clients report other statuses as transport faults and some drop their body; the one exception is
//! 401 (with `WWW-Authenticate: Basic`), which Basic-auth clients need to send their credentials.
//!
//! The flow (retries, `SEQ_REUSED`, the journal) is `service::plc`'s. While a pick runs on a
//! camera, its own request waits for its answer and any other `seq` on that camera is answered
//! `BUSY` (and not stored: it can be sent again).

use super::super::auth::{plc_authorized, KeyCheck, Keys};
use super::super::error::flat;
use crate::api;
use crate::error::ErrorCode;
use crate::service::plc::{self, Slot, Via};
use crate::service::Service;
use axum::body::Bytes;
use axum::extract::{Query, State};
use axum::http::{header, StatusCode};
use axum::response::{IntoResponse, Response};
use std::time::Instant;

routes! {
    post "/v1/plc/pick" => pick,
    get "/v1/plc/result" => result,
    get "/v1/plc/status" => status,
}

/// Largest PLC request body (its fields are a few dozen bytes).
const MAX_BODY: usize = super::super::body::PLC_BODY_BYTES;

/// The query pairs, the API key (`key`) taken out.
fn pairs(q: Vec<(String, String)>) -> Vec<(String, String)> {
    q.into_iter().filter(|(k, _)| k != "key").collect()
}

async fn pick(
    State(st): State<Service>,
    Query(q): Query<Vec<(String, String)>>,
    body: axum::body::Body,
) -> Response {
    let started = Instant::now();
    // Read here, not by an extractor: every error of the body is a flat answer too.
    let body: Bytes = match axum::body::to_bytes(body, MAX_BODY).await {
        Ok(b) => b,
        Err(e) => {
            return flat(plc::refusal(
                &st,
                super::super::body::read_error(&e, MAX_BODY).code,
                0,
            ))
        }
    };
    let req = match api::plc_request(pairs(q), &body) {
        Ok(r) => r,
        Err(e) => return flat(plc::refusal(&st, e.code, 0)),
    };
    let seq = req.seq;
    let ask = match plc::start(&st, req, started, Via::Http) {
        Ok((_, Slot::Stored(a))) => return flat(a.text.to_string()),
        Ok((_, Slot::Busy)) => return flat(plc::refusal(&st, ErrorCode::Busy, seq)),
        Ok((_, Slot::Reused)) => return flat(plc::refusal(&st, ErrorCode::SeqReused, seq)),
        Ok((ask, Slot::Running | Slot::Started)) => ask,
        Err(code) => return flat(plc::refusal(&st, code, seq)),
    };
    match plc::answer_of(&st, &ask).await {
        Some(a) => flat(a.text.to_string()),
        None => flat(plc::refusal(&st, ErrorCode::Timeout, seq)),
    }
}

/// `seq` and `camera` of a result query (`key` aside); None for anything else or a bad seq.
fn result_query(q: Vec<(String, String)>) -> Option<(u64, Option<String>)> {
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
            _ => return None,
        }
    }
    Some((seq?, camera))
}

/// A stored answer, byte for byte (the newest of that seq on `camera`, default the cell's first);
/// `BUSY` while that seq runs, `NOT_FOUND` when it is not stored.
async fn result(State(st): State<Service>, Query(q): Query<Vec<(String, String)>>) -> Response {
    let Some((seq, camera)) = result_query(q) else {
        return flat(plc::refusal(&st, ErrorCode::BadArgument, 0));
    };
    let cell = st.cell();
    let Some(camera) = camera.or_else(|| cell.cameras.first().map(|c| c.id.clone())) else {
        return flat(plc::refusal(&st, ErrorCode::NotConfigured, seq));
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
    flat(plc::refusal(&st, code, seq))
}

/// Ready, busy or error, the last answered seq, and the longest answer this cell can give.
async fn status(State(st): State<Service>) -> Response {
    let cell = st.cell();
    let (running, last) = st.plc().status();
    let problem = plc::problem(&st, None);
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

/// The PLC routes' guard: 401 with the flat body and `WWW-Authenticate: Basic` unless
/// [`plc_authorized`]; `st` 68 `TOO_MANY_ATTEMPTS` while the address is shut out for wrong keys.
pub(in crate::http) async fn require_key(
    State(keys): State<Keys>,
    State(st): State<Service>,
    req: axum::extract::Request,
    next: axum::middleware::Next,
) -> Response {
    let h = req.headers();
    let presented = h.contains_key(header::AUTHORIZATION)
        || h.contains_key("x-api-key")
        || req
            .uri()
            .query()
            .is_some_and(|q| q.split('&').any(|p| p.starts_with("key=")));
    let check = keys.check(req.extensions(), presented, || {
        plc_authorized(keys.token(), req.headers(), req.uri().query())
    });
    match check {
        KeyCheck::Ok => next.run(req).await,
        KeyCheck::ShutOut => flat(plc::refusal(&st, ErrorCode::TooManyAttempts, 0)),
        KeyCheck::Wrong => (
            StatusCode::UNAUTHORIZED,
            [
                (header::CONTENT_TYPE, "application/json"),
                (header::WWW_AUTHENTICATE, "Basic realm=\"workcell\""),
            ],
            plc::refusal(&st, ErrorCode::Unauthorized, 0),
        )
            .into_response(),
    }
}
