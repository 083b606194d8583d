//! HTTP service: the only module that names axum types. A thin shell: each handler extracts its
//! request, runs one `api` use case (CPU work on the worker pool) and sends the answer type back.
//!
//! - `state`: the running `service::Service` and the HTTP server's own parts (body budget, key
//!   limiter, connections), each reached by the layer that uses it through `FromRef`;
//! - `extract`: the image-upload and JSON-body extractors; `error`: the error answer;
//! - `auth`: the bearer-token layer on the protected groups; `metrics`: Prometheus text and the
//!   access log; `routes/`: one file per route group, each naming its routes once.
//!
//! Every error has the shape `{"error": {"code", "numeric_code", "message", "details"}}`, including
//! unknown paths (404) and wrong methods (405, with `Allow`).

mod auth;
mod body;
mod conn;
mod conns;
mod error;
mod extract;
mod inflight;
mod metrics;
mod origin;
mod routes;
mod state;

pub use auth::authorized;
#[cfg(feature = "testing")]
pub(crate) use auth::{basic_password, plc_authorized};
pub use error::{status_of, ApiError};
pub use state::AppState;

use crate::error::ErrorCode;
use axum::Router;

/// Every routed (method, path), protected groups included (kept in step with `openapi.yaml` by a test).
pub fn routes() -> Vec<(&'static str, &'static str)> {
    [
        routes::info::ROUTES,
        routes::console::ROUTES,
        routes::vision::ROUTES,
        routes::motion::ROUTES,
        routes::calibrate::ROUTES,
        routes::cell::ROUTES,
        routes::cameras::ROUTES,
        routes::plc::ROUTES,
        routes::journal::ROUTES,
    ]
    .concat()
}

async fn not_found() -> ApiError {
    ApiError::new(ErrorCode::NotFound, "no such route (see openapi.yaml)")
}

async fn method_not_allowed() -> ApiError {
    ApiError::new(
        ErrorCode::MethodNotAllowed,
        "this route does not take that method (see the Allow header)",
    )
}

/// Builds the router: open groups (info, motion), token-guarded groups (vision, calibrate, cell), the
/// JSON 404 and 405 answers, the body limit and the metrics/access-log layer.
pub fn router(state: AppState) -> Router {
    let keys = state.keys().clone();
    let guard = || axum::middleware::from_fn_with_state(keys.clone(), auth::require_token);
    let limit = state.settings().body_limit_bytes;
    Router::new()
        .merge(routes::info::router())
        .merge(routes::console::router())
        .merge(routes::motion::router())
        .merge(routes::vision::router().route_layer(guard()))
        .merge(routes::calibrate::router().route_layer(guard()))
        .merge(routes::cell::router().route_layer(guard()))
        .merge(routes::cameras::router().route_layer(guard()))
        .merge(routes::journal::router().route_layer(guard()))
        .merge(
            routes::plc::router().route_layer(axum::middleware::from_fn_with_state(
                state.clone(),
                routes::plc::require_key,
            )),
        )
        .fallback(not_found)
        .method_not_allowed_fallback(method_not_allowed)
        .layer(axum::extract::DefaultBodyLimit::max(limit))
        .layer(axum::middleware::from_fn_with_state(state.clone(), body::guard))
        .layer(axum::middleware::from_fn_with_state(state.clone(), origin::guard))
        .layer(axum::middleware::from_fn_with_state(
            metrics::Observer {
                st: state.clone(),
                known: std::sync::Arc::new(routes().iter().map(|(_, p)| *p).collect()),
            },
            metrics::observe,
        ))
        .with_state(state)
}

/// Largest request head (request line and headers) read: 256 KiB.
const MAX_HEAD_BYTES: usize = 256 << 10;

/// How long a shutdown waits for open connections to finish their requests.
const DRAIN: std::time::Duration = std::time::Duration::from_secs(10);

/// Serves HTTP/1.1 until Ctrl-C / SIGTERM, then stops accepting and lets open connections finish
/// (up to `DRAIN`). At most `max_connections` are open at once and `max_connections_per_client`
/// from one address; a new one beyond a limit closes the longest-idle connection in its way (one
/// still sending its request head is idle), or is closed at once when all of those are busy
/// (`conns`). A client that does not send its request headers within `header_read_timeout` is
/// dropped, so slow clients cannot hold the service.
pub async fn serve(listener: tokio::net::TcpListener, state: AppState) -> std::io::Result<()> {
    let settings = state.settings().clone();
    let conns = conns::Conns::new(settings.max_connections, settings.max_connections_per_client);
    state.set_conns(conns.clone());
    let app = router(state);
    let shutdown = shutdown_signal();
    tokio::pin!(shutdown);
    loop {
        let (stream, peer) = tokio::select! {
            r = listener.accept() => match r {
                Ok(s) => s,
                // A failed accept (e.g. out of descriptors) is not fatal: wait a little and go on.
                Err(_) => {
                    tokio::time::sleep(std::time::Duration::from_millis(50)).await;
                    continue;
                }
            },
            _ = &mut shutdown => break,
        };
        let Some(handle) = conns.admit(peer.ip()) else {
            drop(stream);
            continue;
        };
        let _ = stream.set_nodelay(true);
        let peer = conn::Peer(peer.ip());
        tokio::spawn(connection(
            stream,
            peer,
            app.clone(),
            handle,
            settings.header_read_timeout,
        ));
    }
    let until = tokio::time::Instant::now() + DRAIN;
    while conns.len() > 0 && tokio::time::Instant::now() < until {
        tokio::time::sleep(std::time::Duration::from_millis(20)).await;
    }
    Ok(())
}

/// One connection until it ends or is closed to make room; busy while a request is answered.
async fn connection(
    stream: tokio::net::TcpStream,
    peer: conn::Peer,
    app: Router,
    handle: conns::Handle,
    header_timeout: std::time::Duration,
) {
    use hyper::service::Service;
    let handle = std::sync::Arc::new(handle);
    let close = handle.close.clone();
    let h = handle.clone();
    let svc = hyper::service::service_fn(move |mut req: hyper::Request<hyper::body::Incoming>| {
        // Busy from the request head until its answer's body has been sent.
        let busy = conns::Busy::new(h.clone());
        req.extensions_mut().insert(peer);
        let call = hyper_util::service::TowerToHyperService::new(app.clone()).call(req);
        async move {
            let resp = call.await?;
            Ok::<_, std::convert::Infallible>(
                resp.map(|inner| axum::body::Body::new(conns::Sending { inner, _busy: busy })),
            )
        }
    });
    let mut b = hyper::server::conn::http1::Builder::new();
    b.timer(hyper_util::rt::TokioTimer::new())
        .header_read_timeout(header_timeout)
        // The request head (line + headers) must fit; beyond it hyper answers 431.
        .max_buf_size(MAX_HEAD_BYTES);
    let conn = b.serve_connection(hyper_util::rt::TokioIo::new(conn::JsonErrors::new(stream)), svc);
    tokio::select! {
        _ = conn => {}
        _ = close.notified() => {}
    }
    drop(handle);
}

/// Whether any file of the cell differs from what was loaded (by FNV-1a hash; a file that cannot be
/// read counts as changed, so the reload reports it).
fn cell_files_changed(cell: &crate::config::Cell) -> bool {
    let dir = cell.file.parent().unwrap_or(std::path::Path::new("."));
    cell.hashes
        .iter()
        .any(|(name, hash)| match std::fs::read(dir.join(name)) {
            Ok(b) => crate::config::fnv(&b) != *hash,
            Err(_) => true,
        })
}

/// `serve --watch-s S`: every `period`, reloads the cell when one of its files changed. A failed
/// reload is logged once per change and the running cell stays.
pub async fn watch(state: AppState, period: std::time::Duration) {
    let mut failed_on: Option<Vec<(String, String)>> = None;
    loop {
        tokio::time::sleep(period).await;
        let cell = state.cell();
        let changed = tokio::task::spawn_blocking(move || cell_files_changed(&cell))
            .await
            .unwrap_or(false);
        if !changed {
            continue;
        }
        match routes::cell::reload_now(&state).await {
            Ok(a) => {
                failed_on = None;
                eprintln!(
                    "{}",
                    serde_json::json!({"level": "info", "event": "cell reloaded", "changed": a.changed})
                );
            }
            Err(e) => {
                // Log a broken file once, not every period.
                let now = state.cell().hashes.clone();
                if failed_on.as_ref() != Some(&now) {
                    eprintln!(
                        "{}",
                        serde_json::json!({"level": "warn", "event": "cell reload refused", "code": e.code.as_str(), "message": e.message})
                    );
                    failed_on = Some(now);
                }
            }
        }
    }
}

/// Ctrl-C or SIGTERM.
async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        if let Ok(mut s) = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            s.recv().await;
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! { _ = ctrl_c => {}, _ = term => {} }
}
