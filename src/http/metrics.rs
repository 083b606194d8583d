//! Prometheus metrics: requests by route and status, latency by route, pipeline stage durations.

use super::state::AppState;
use axum::body::Body;
use axum::extract::State;
use axum::http::{header, Request};
use axum::response::{IntoResponse, Response};
use serde_json::json;
use std::sync::atomic::Ordering;
use std::time::Instant;

/// Counts per bucket, sum (s) and count of one histogram.
type Histogram = ([u64; 9], f64, u64);

#[derive(Default)]
pub(super) struct Metrics {
    /// (route, status) → count
    requests: std::collections::BTreeMap<(String, u16), u64>,
    /// route → latency histogram
    latency: std::collections::BTreeMap<String, Histogram>,
    /// pipeline stage → duration histogram (pick and locate requests)
    stages: std::collections::BTreeMap<&'static str, Histogram>,
}

fn observe_into(h: &mut Histogram, secs: f64) {
    if let Some(i) = BUCKETS.iter().position(|b| secs <= *b) {
        h.0[i] += 1;
    }
    h.1 += secs;
    h.2 += 1;
}

pub(super) fn record_stages(st: &AppState, t: &crate::perception::StageTimings) {
    if let Ok(mut m) = st.metrics().lock() {
        for (stage, ms) in t.stages() {
            observe_into(m.stages.entry(stage).or_insert(([0; 9], 0.0, 0)), ms / 1e3);
        }
    }
}

fn histogram_text(out: &mut String, name: &str, label: &str, key: &str, (counts, sum, n): &Histogram) {
    let mut acc = 0;
    for (b, c) in BUCKETS.iter().zip(counts) {
        acc += c;
        *out += &format!("{name}_bucket{{{label}=\"{key}\",le=\"{b}\"}} {acc}\n");
    }
    *out += &format!("{name}_bucket{{{label}=\"{key}\",le=\"+Inf\"}} {n}\n");
    *out += &format!("{name}_sum{{{label}=\"{key}\"}} {sum}\n{name}_count{{{label}=\"{key}\"}} {n}\n");
}

const BUCKETS: [f64; 9] = [0.005, 0.01, 0.02, 0.04, 0.08, 0.16, 0.32, 0.64, 1.28];

pub(super) async fn metrics(State(st): State<AppState>) -> Response {
    let m = st.metrics().lock().map(|m| {
        let mut out = String::from("# TYPE workcell_requests_total counter\n");
        for ((route, status), n) in &m.requests {
            out += &format!("workcell_requests_total{{route=\"{route}\",status=\"{status}\"}} {n}\n");
        }
        out += "# TYPE workcell_request_duration_seconds histogram\n";
        for (route, h) in &m.latency {
            histogram_text(&mut out, "workcell_request_duration_seconds", "route", route, h);
        }
        out += "# TYPE workcell_stage_duration_seconds histogram\n";
        for (stage, h) in &m.stages {
            histogram_text(&mut out, "workcell_stage_duration_seconds", "stage", stage, h);
        }
        out += &format!(
            "# TYPE workcell_inflight_body_bytes gauge\nworkcell_inflight_body_bytes {}\n",
            st.body_budget().used()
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
        let cams = st.sources().statuses();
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

/// Counts and times every request (by route; unknown paths as `other`), sets `x-request-id`, and
/// writes the access log line.
pub(super) async fn observe(
    State(st): State<AppState>,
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
    let known = super::routes().iter().any(|(_, p)| *p == route);
    let key = if known { route.clone() } else { "other".into() };
    if let Ok(mut m) = st.metrics().lock() {
        *m.requests.entry((key.clone(), status)).or_default() += 1;
        observe_into(m.latency.entry(key).or_insert(([0; 9], 0.0, 0)), secs);
    }
    if st.settings().access_log {
        eprintln!(
            "{}",
            json!({"request_id": id, "route": route, "status": status, "ms": secs * 1e3})
        );
    }
    resp
}
