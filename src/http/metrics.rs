//! Prometheus metrics: requests by route and status, latency by route, pipeline stage durations.

use super::state::AppState;
use axum::body::Body;
use axum::extract::State;
use axum::http::{header, Request};
use axum::response::{IntoResponse, Response};
use serde_json::json;
use std::sync::atomic::Ordering;
use std::time::Instant;

pub(super) async fn metrics(State(st): State<AppState>) -> Response {
    let m = st.metrics().lock().map(|m| {
        let mut out = m.text();
        out += &format!(
            "# TYPE workcell_inflight_body_bytes gauge\nworkcell_inflight_body_bytes {}\n",
            st.inflight().used()
        );
        if let Some(c) = st.conns() {
            use std::sync::atomic::Ordering::Relaxed;
            out += &format!(
                "# TYPE workcell_connections_open gauge\nworkcell_connections_open {}\n# TYPE workcell_connections_closed_total counter\nworkcell_connections_closed_total{{reason=\"evicted_idle\"}} {}\nworkcell_connections_closed_total{{reason=\"refused_all_busy\"}} {}\n",
                c.len(),
                c.evicted.load(Relaxed),
                c.refused.load(Relaxed)
            );
        }
        let cams = st.cameras().statuses();
        out += "# TYPE workcell_camera_frames_total counter\n# TYPE workcell_camera_errors_total counter\n# TYPE workcell_camera_connected gauge\n# TYPE workcell_camera_frame_age_seconds gauge\n";
        for c in &cams {
            let id = &c.id;
            out += &format!("workcell_camera_frames_total{{camera=\"{id}\"}} {}\n", c.frames_total);
            out += &format!("workcell_camera_errors_total{{camera=\"{id}\"}} {}\n", c.errors_total);
            out += &format!("workcell_camera_connected{{camera=\"{id}\"}} {}\n", u8::from(c.connected));
            if let Some(age) = c.last_frame_age_ms {
                out += &format!("workcell_camera_frame_age_seconds{{camera=\"{id}\"}} {}\n", age / 1e3);
            }
        }
        if let Some(j) = st.journal() {
            use std::sync::atomic::Ordering::Relaxed;
            let h = &j.health;
            out += &format!(
                "# TYPE workcell_journal_total counter\nworkcell_journal_total{{result=\"written\"}} {}\nworkcell_journal_total{{result=\"dropped\"}} {}\nworkcell_journal_total{{result=\"failed\"}} {}\n",
                h.written.load(Relaxed),
                h.dropped.load(Relaxed),
                h.failed.load(Relaxed)
            );
            out += &format!(
                "# TYPE workcell_journal_file_replaced gauge\nworkcell_journal_file_replaced {}\n",
                u8::from(j.file_replaced())
            );
        }
        if let Some(r) = st.recorder() {
            let (w, d, f) = r.counts();
            out += &format!(
                "# TYPE workcell_record_total counter\nworkcell_record_total{{result=\"written\"}} {w}\nworkcell_record_total{{result=\"dropped\"}} {d}\nworkcell_record_total{{result=\"failed\"}} {f}\n"
            );
        }
        out
    });
    (
        [(header::CONTENT_TYPE, "text/plain; version=0.0.4")],
        m.unwrap_or_default(),
    )
        .into_response()
}

/// What the request observer needs: the state and the routed paths (others count as `other`).
#[derive(Clone)]
pub(super) struct Observer {
    pub st: AppState,
    pub known: std::sync::Arc<std::collections::BTreeSet<&'static str>>,
}

/// Counts and times every request (by route; unknown paths as `other`), sets `x-request-id`, and
/// writes the access log line.
pub(super) async fn observe(
    State(Observer { st, known }): State<Observer>,
    req: Request<Body>,
    next: axum::middleware::Next,
) -> Response {
    let route = req.uri().path().to_string();
    let id = st.next_id().fetch_add(1, Ordering::Relaxed);
    let t = Instant::now();
    let mut resp = next.run(req).await;
    let secs = t.elapsed().as_secs_f64();
    let status = resp.status().as_u16();
    if let Ok(v) = id.to_string().parse() {
        resp.headers_mut().insert("x-request-id", v);
    }
    let key = if known.contains(route.as_str()) {
        route.clone()
    } else {
        "other".into()
    };
    if let Ok(mut m) = st.metrics().lock() {
        m.record_request(key, status, secs);
    }
    if st.settings().access_log {
        eprintln!(
            "{}",
            json!({"request_id": id, "route": route, "status": status, "ms": secs * 1e3})
        );
    }
    resp
}
