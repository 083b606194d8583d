//! Request bodies under two bounds beyond the per-request size limit:
//! - **idle time**: a body that sends nothing for `body_idle_timeout` is abandoned (408
//!   `BODY_TIMEOUT`), so a client that stops mid-body (or a chunked body that never ends) cannot
//!   hold a connection and its buffer;
//! - **memory in flight**: all bodies being received or held by requests in progress share one
//!   byte budget (`max_inflight_body_bytes`), taken by the bytes as they *arrive* — not by what
//!   `Content-Length` declares, so connections that declare 32 MiB and trickle a byte at a time hold
//!   a byte each, not the budget. A body that would exceed it is refused with 503 `OVERLOADED`.
//!   One client address may hold at most half the budget, and with a token configured, requests
//!   that do not carry it at most half together, so one client, or unauthenticated uploads, cannot
//!   take what the others need;
//! - **size per route**: the JSON routes of kinematics and the gripper take at most
//!   [`SMALL_JSON_BYTES`], the PLC routes [`PLC_BODY_BYTES`] — refused at once when the declared
//!   length is over it (the PLC routes answer in their flat format), else when the bytes pass it.

use super::conn::Peer;
use super::error::ApiError;
use super::inflight::{InflightBytes, Ticket};
use crate::error::ErrorCode;
use crate::service::Service;
use axum::body::{Body, Bytes};
use axum::extract::{Request, State};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use http_body::Frame;
use std::future::Future;
use std::pin::Pin;

use std::sync::Arc;
use std::task::{Context, Poll};
use std::time::Duration;

/// Largest body of `/v1/fk`, `/v1/ik` and `/v1/gripper` (their requests are a few hundred bytes).
pub const SMALL_JSON_BYTES: usize = 64 << 10;
/// Largest body of the PLC routes (their fields are a few dozen bytes).
pub const PLC_BODY_BYTES: usize = 8 << 10;

/// The body limit of a route: small for the JSON routes that take a few numbers, else `default`.
pub(super) fn route_limit(path: &str, default: usize) -> usize {
    match path {
        "/v1/fk" | "/v1/ik" | "/v1/gripper" => SMALL_JSON_BYTES,
        p if p.starts_with("/v1/plc/") => PLC_BODY_BYTES,
        _ => default,
    }
}

/// Why a body was abandoned (the extractors map these to their codes).
#[derive(Debug, thiserror::Error)]
pub(super) enum BodyError {
    #[error("request body idle for {0:?}: abandoned (body read timeout)")]
    Idle(Duration),
    #[error(
        "the service is receiving too many request bodies at once (in-flight body budget full); retry later"
    )]
    Budget,
    #[error("request body exceeds this route's {0} bytes")]
    TooLarge(usize),
}

/// The error answer for a body that could not be read: ours by kind, the size limit 413, anything
/// else (a bad chunk, a client that went away) 400.
pub(super) fn read_error(e: &(dyn std::error::Error + 'static), limit: usize) -> ApiError {
    let mut cur: Option<&(dyn std::error::Error + 'static)> = Some(e);
    let mut text = String::new();
    while let Some(err) = cur {
        if let Some(b) = err.downcast_ref::<BodyError>() {
            return body_error(b);
        }
        text.push_str(&err.to_string());
        text.push(' ');
        cur = err.source();
    }
    // Some wrappers keep only the message, not the source.
    if text.contains("body read timeout") {
        return ApiError::new(ErrorCode::BodyTimeout, text.trim().to_string());
    }
    if text.contains("in-flight body budget") {
        return ApiError::new(ErrorCode::Overloaded, text.trim().to_string());
    }
    if text.contains("length limit exceeded") {
        return ApiError::new(ErrorCode::BodyTooLarge, format!("body exceeds {limit} bytes"));
    }
    ApiError::new(
        ErrorCode::BadArgument,
        format!("request body could not be read: {}", text.trim()),
    )
}

fn body_error(b: &BodyError) -> ApiError {
    match b {
        BodyError::Idle(_) => ApiError::new(ErrorCode::BodyTimeout, b.to_string()),
        BodyError::Budget => ApiError::new(ErrorCode::Overloaded, b.to_string()),
        BodyError::TooLarge(_) => ApiError::new(ErrorCode::BodyTooLarge, b.to_string()),
    }
}

/// The body wrapper: the idle timer and the byte accounting.
struct Guarded {
    inner: Body,
    ticket: Arc<Ticket>,
    /// Bytes received so far, and the route's limit.
    received: usize,
    limit: usize,
    idle: Duration,
    timer: Option<Pin<Box<tokio::time::Sleep>>>,
}

impl http_body::Body for Guarded {
    type Data = Bytes;
    type Error = axum::BoxError;

    fn poll_frame(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
    ) -> Poll<Option<Result<Frame<Bytes>, axum::BoxError>>> {
        let this = &mut *self;
        match Pin::new(&mut this.inner).poll_frame(cx) {
            Poll::Pending => {
                let idle = this.idle;
                let timer = this
                    .timer
                    .get_or_insert_with(|| Box::pin(tokio::time::sleep(idle)));
                match timer.as_mut().poll(cx) {
                    Poll::Ready(()) => Poll::Ready(Some(Err(Box::new(BodyError::Idle(idle))))),
                    Poll::Pending => Poll::Pending,
                }
            }
            Poll::Ready(Some(Ok(frame))) => {
                this.timer = None;
                if let Some(data) = frame.data_ref() {
                    let n = data.len();
                    this.received = this.received.saturating_add(n);
                    if this.received > this.limit {
                        return Poll::Ready(Some(Err(Box::new(BodyError::TooLarge(this.limit)))));
                    }
                    if !this.ticket.take(n) {
                        return Poll::Ready(Some(Err(Box::new(BodyError::Budget))));
                    }
                }
                Poll::Ready(Some(Ok(frame)))
            }
            Poll::Ready(Some(Err(e))) => Poll::Ready(Some(Err(e.into()))),
            Poll::Ready(None) => Poll::Ready(None),
        }
    }

    fn is_end_stream(&self) -> bool {
        self.inner.is_end_stream()
    }

    fn size_hint(&self) -> http_body::SizeHint {
        self.inner.size_hint()
    }
}

/// The middleware: wraps every request body; refuses at once a body whose declared length is over
/// its route's limit (the PLC routes in their flat format).
pub(super) async fn guard(
    State(st): State<Service>,
    State(budget): State<Arc<InflightBytes>>,
    req: Request,
    next: Next,
) -> Response {
    let settings = st.settings();
    let token = settings.token.as_deref();
    let open = token.is_some() && !super::auth::plc_authorized(token, req.headers(), req.uri().query());
    let ticket = Arc::new(Ticket::new(
        budget,
        open,
        req.extensions().get::<Peer>().map(|p| p.0),
    ));
    let path = req.uri().path().to_string();
    let limit = route_limit(&path, settings.body_limit_bytes);
    let declared = req
        .headers()
        .get(axum::http::header::CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.trim().parse::<u64>().ok())
        .unwrap_or(0);
    if declared > limit as u64 {
        if path.starts_with("/v1/plc/") {
            return super::error::flat_refusal(&st, ErrorCode::BodyTooLarge);
        }
        let e = BodyError::TooLarge(limit);
        return body_error(&e).into_response();
    }
    let (parts, body) = req.into_parts();
    let body = Body::new(Guarded {
        inner: body,
        ticket: ticket.clone(),
        received: 0,
        limit,
        idle: settings.body_idle_timeout,
        timer: None,
    });
    let resp = next.run(Request::from_parts(parts, body)).await;
    drop(ticket);
    resp
}
