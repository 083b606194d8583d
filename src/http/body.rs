//! Request bodies under two bounds beyond the per-request size limit:
//! - **idle time**: a body that sends nothing for `body_idle_timeout` is abandoned (408
//!   `BODY_TIMEOUT`), so a client that stops mid-body (or a chunked body that never ends) cannot
//!   hold a connection and its buffer;
//! - **memory in flight**: all bodies being received or held by requests in progress share one
//!   byte budget (`max_inflight_body_bytes`); a body that would exceed it is refused with 503
//!   `OVERLOADED` (at once when its `Content-Length` says so), so many large unfinished uploads
//!   cannot grow the process.

use super::error::ApiError;
use super::state::AppState;
use crate::error::ErrorCode;
use axum::body::{Body, Bytes};
use axum::extract::{Request, State};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use http_body::Frame;
use std::future::Future;
use std::pin::Pin;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::task::{Context, Poll};
use std::time::Duration;

/// The shared byte budget of bodies in flight.
#[derive(Debug)]
pub(super) struct BodyBudget {
    limit: usize,
    used: AtomicUsize,
}

impl BodyBudget {
    pub(super) fn new(limit: usize) -> Self {
        BodyBudget {
            limit,
            used: AtomicUsize::new(0),
        }
    }

    /// Bytes held by requests in progress.
    pub(super) fn used(&self) -> usize {
        self.used.load(Ordering::Relaxed)
    }

    fn take(&self, n: usize) -> bool {
        self.used
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |u| {
                u.checked_add(n).filter(|&t| t <= self.limit)
            })
            .is_ok()
    }

    fn give(&self, n: usize) {
        self.used.fetch_sub(n, Ordering::AcqRel);
    }
}

/// One request's share of the budget; given back when the request is done (the last holder — the
/// body or the middleware — drops it).
struct Ticket {
    budget: Arc<BodyBudget>,
    held: AtomicUsize,
}

impl Ticket {
    fn take(&self, n: usize) -> bool {
        let ok = self.budget.take(n);
        if ok {
            self.held.fetch_add(n, Ordering::AcqRel);
        }
        ok
    }
}

impl Drop for Ticket {
    fn drop(&mut self) {
        self.budget.give(self.held.load(Ordering::Acquire));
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
    }
}

/// The body wrapper: the idle timer and the byte accounting.
struct Guarded {
    inner: Body,
    ticket: Arc<Ticket>,
    /// Bytes taken up front from `Content-Length`, not yet received.
    reserved: usize,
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
                    let from_reserve = n.min(this.reserved);
                    this.reserved -= from_reserve;
                    if n > from_reserve && !this.ticket.take(n - from_reserve) {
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

/// The middleware: wraps every request body; refuses at once a body whose declared length does not
/// fit the budget.
pub(super) async fn guard(State(st): State<AppState>, req: Request, next: Next) -> Response {
    let settings = st.settings();
    let ticket = Arc::new(Ticket {
        budget: st.body_budget(),
        held: AtomicUsize::new(0),
    });
    let declared = req
        .headers()
        .get(axum::http::header::CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.parse::<usize>().ok())
        .unwrap_or(0);
    // Over the per-request limit the extractor answers 413; only what could be read is reserved.
    let reserved = declared.min(settings.body_limit_bytes);
    if reserved > 0 && !ticket.take(reserved) {
        return body_error(&BodyError::Budget).into_response();
    }
    let (parts, body) = req.into_parts();
    let body = Body::new(Guarded {
        inner: body,
        ticket: ticket.clone(),
        reserved,
        idle: settings.body_idle_timeout,
        timer: None,
    });
    let resp = next.run(Request::from_parts(parts, body)).await;
    drop(ticket);
    resp
}
