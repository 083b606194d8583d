//! HTTP service (the only module that names axum types).
//!
//! CPU work runs on a bounded pool: as many workers as cores (each with its own tag detector); up to
//! `queue` more requests wait; beyond that the answer is 503 `OVERLOADED`. Bodies are read up to the
//! configured limit (413 `BODY_TOO_LARGE`), requests time out (504 `TIMEOUT`), every error has the same
//! JSON shape `{"error": {"code", "numeric_code", "message", "details"}}`.

use crate::cell::Cell;
use crate::pipeline::{self, PickRequest, Status};
use crate::vision::TagDetector;
use axum::body::Body;
use axum::extract::{Query, State};
use axum::http::{header, HeaderMap, Request, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use serde::Deserialize;
use serde_json::{json, Value};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Every routed path (kept in step with `openapi.yaml` by a test).
pub const ROUTES: [(&str, &str); 12] = [
    ("get", "/healthz"),
    ("get", "/readyz"),
    ("get", "/metrics"),
    ("get", "/v1/cell"),
    ("post", "/v1/pick"),
    ("post", "/v1/locate"),
    ("post", "/v1/fk"),
    ("post", "/v1/ik"),
    ("post", "/v1/gripper"),
    ("post", "/v1/analyze"),
    ("post", "/v1/calibrate/camera"),
    ("post", "/v1/calibrate/hand-eye"),
];

/// The error table: code → (HTTP status, numeric code for PLCs).
pub const ERRORS: [(&str, u16, u32); 33] = [
    ("BAD_JSON", 400, 10),
    ("NOT_FINITE", 400, 11),
    ("BAD_JOINTS", 400, 12),
    ("BAD_MATRIX", 400, 13),
    ("BAD_ARGUMENT", 400, 14),
    ("CORRUPT_IMAGE", 400, 15),
    ("TRUNCATED_IMAGE", 400, 16),
    ("EMPTY_IMAGE", 400, 17),
    ("ZERO_SIZE_IMAGE", 400, 18),
    ("IMAGE_SIZE_MISMATCH", 400, 19),
    ("CURRENT_REQUIRED", 400, 20),
    ("BAD_INPUT", 400, 21),
    ("IMAGE_TOO_LARGE", 413, 30),
    ("BODY_TOO_LARGE", 413, 31),
    ("UNSUPPORTED_IMAGE", 415, 40),
    ("UNSUPPORTED_MEDIA_TYPE", 415, 41),
    ("UNREACHABLE", 422, 50),
    ("NO_TARGET", 422, 51),
    ("UNKNOWN_TARGET", 422, 52),
    ("OUTSIDE_WORKSPACE", 422, 53),
    ("OUTSIDE_JOINT_LIMITS", 422, 54),
    ("TOO_UNCERTAIN", 422, 55),
    ("AMBIGUOUS_POSE", 422, 56),
    ("PART_TOO_WIDE", 422, 57),
    ("DEGENERATE_SAMPLES", 422, 58),
    ("TOO_FEW_VIEWS", 422, 59),
    ("CALIBRATION_NOT_WRITTEN", 409, 72),
    ("UNAUTHORIZED", 401, 70),
    ("NOT_FOUND", 404, 71),
    ("OVERLOADED", 503, 60),
    ("TIMEOUT", 504, 61),
    ("NOT_CONFIGURED", 500, 91),
    ("INTERNAL", 500, 90),
];

/// An error response.
#[derive(Debug)]
pub struct ApiError {
    pub code: &'static str,
    pub message: String,
    pub details: Value,
}

impl ApiError {
    pub fn new(code: &'static str, message: impl Into<String>) -> Self {
        ApiError {
            code,
            message: message.into(),
            details: Value::Null,
        }
    }
    fn with(mut self, details: Value) -> Self {
        self.details = details;
        self
    }
    fn status_and_number(&self) -> (StatusCode, u32) {
        let (_, s, n) = ERRORS
            .iter()
            .find(|e| e.0 == self.code)
            .copied()
            .unwrap_or(("INTERNAL", 500, 90));
        (
            StatusCode::from_u16(s).unwrap_or(StatusCode::INTERNAL_SERVER_ERROR),
            n,
        )
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let (status, n) = self.status_and_number();
        let body = json!({"error": {"code": self.code, "numeric_code": n, "message": self.message, "details": self.details}});
        (status, Json(body)).into_response()
    }
}

/// Service settings.
#[derive(Debug, Clone)]
pub struct Settings {
    pub workers: usize,
    pub queue: usize,
    pub body_limit_bytes: usize,
    pub timeout: Duration,
    pub token: Option<String>,
    /// One JSON line per request on stderr (request id, route, status, ms).
    pub access_log: bool,
}

impl Default for Settings {
    fn default() -> Self {
        let workers = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(2);
        Settings {
            workers,
            // Requests beyond the workers wait here (bodies are already read); beyond it, 503.
            queue: 128,
            body_limit_bytes: 32 << 20,
            timeout: Duration::from_secs(10),
            token: None,
            access_log: true,
        }
    }
}

/// Counts per bucket, sum (s) and count of one histogram.
type Histogram = ([u64; 9], f64, u64);

#[derive(Default)]
struct Metrics {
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

fn record_stages(st: &AppState, t: &crate::analyze::StageTimings) {
    if let Ok(mut m) = st.0.metrics.lock() {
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

/// A unit of CPU work for the pool.
type Job = Box<dyn FnOnce(&Cell, &mut TagDetector) + Send>;

/// The CPU pool: a bounded FIFO of waiting jobs and a stack of idle workers. A new job goes to the
/// most recently idle worker (its caches and allocator arena are warm: at low load one worker serves
/// every request); a worker that finishes takes the next queued job itself, without a round trip
/// through the async runtime.
struct Pool {
    state: Mutex<PoolState>,
    wake: Vec<std::sync::Condvar>,
    capacity: usize,
}

struct PoolState {
    queue: std::collections::VecDeque<Job>,
    /// Idle workers, most recently idle last.
    idle: Vec<usize>,
    /// A job handed straight to an idle worker.
    slot: Vec<Option<Job>>,
    closed: bool,
}

enum Submit {
    Full,
    Closed,
}

impl Pool {
    fn new(workers: usize, capacity: usize) -> Pool {
        Pool {
            state: Mutex::new(PoolState {
                queue: std::collections::VecDeque::new(),
                idle: Vec::new(),
                slot: (0..workers).map(|_| None).collect(),
                closed: false,
            }),
            wake: (0..workers).map(|_| std::sync::Condvar::new()).collect(),
            capacity,
        }
    }

    fn submit(&self, job: Job) -> Result<(), Submit> {
        let mut s = self.state.lock().map_err(|_| Submit::Closed)?;
        if s.closed {
            return Err(Submit::Closed);
        }
        if let Some(w) = s.idle.pop() {
            s.slot[w] = Some(job);
            self.wake[w].notify_one();
        } else if s.queue.len() < self.capacity {
            s.queue.push_back(job);
        } else {
            return Err(Submit::Full);
        }
        Ok(())
    }

    /// The next job for worker `w`; None when the pool is closed.
    fn next(&self, w: usize) -> Option<Job> {
        let mut s = self.state.lock().ok()?;
        loop {
            if let Some(j) = s.slot[w].take() {
                return Some(j);
            }
            if s.closed {
                return None;
            }
            if let Some(j) = s.queue.pop_front() {
                return Some(j);
            }
            if !s.idle.contains(&w) {
                s.idle.push(w);
            }
            s = self.wake[w].wait(s).ok()?;
        }
    }

    fn close(&self) {
        if let Ok(mut s) = self.state.lock() {
            s.closed = true;
        }
        for c in &self.wake {
            c.notify_all();
        }
    }
}

struct Inner {
    cell: Arc<Cell>,
    settings: Settings,
    pool: Arc<Pool>,
    metrics: Mutex<Metrics>,
    next_id: AtomicU64,
}

impl Drop for Inner {
    fn drop(&mut self) {
        // The last handle is gone: let the workers finish their job and exit.
        self.pool.close();
    }
}

/// Shared state.
#[derive(Clone)]
pub struct AppState(Arc<Inner>);

/// Pool worker `w`: owns its tag detector; exits when the pool closes.
fn worker(w: usize, cell: Arc<Cell>, mut det: TagDetector, pool: Arc<Pool>) {
    while let Some(job) = pool.next(w) {
        let ok = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| job(&cell, &mut det))).is_ok();
        if !ok {
            // The job's answer channel is gone (the handler reports INTERNAL); start from a fresh
            // detector in case the panic left it half-updated.
            match TagDetector::new(&cell.tags.detector) {
                Ok(d) => det = d,
                Err(_) => return,
            }
        }
    }
}

impl AppState {
    pub fn new(cell: Cell, settings: Settings) -> Result<Self, ApiError> {
        // The workers are the unit of parallelism (and 1-worker numbers stay meaningful).
        crate::vision::single_threaded_backend().map_err(|e| ApiError::new("INTERNAL", e.to_string()))?;
        let cell = Arc::new(cell);
        let workers = settings.workers.max(1);
        let pool = Arc::new(Pool::new(workers, settings.queue));
        let mut dets = Vec::with_capacity(workers);
        for _ in 0..workers {
            dets.push(
                TagDetector::new(&cell.tags.detector)
                    .map_err(|e| ApiError::new("NOT_CONFIGURED", e.to_string()))?,
            );
        }
        for (k, det) in dets.into_iter().enumerate() {
            let (cell, pool) = (cell.clone(), pool.clone());
            std::thread::Builder::new()
                .name(format!("workcell-worker-{k}"))
                .spawn(move || worker(k, cell, det, pool))
                .map_err(|e| ApiError::new("INTERNAL", format!("worker thread: {e}")))?;
        }
        Ok(AppState(Arc::new(Inner {
            cell,
            settings,
            pool,
            metrics: Mutex::new(Metrics::default()),
            next_id: AtomicU64::new(1),
        })))
    }
}

/// Runs CPU work on the bounded pool with a worker's tag detector: queued when every worker is
/// busy, 503 OVERLOADED when the queue is full, 504 TIMEOUT when no answer comes in time.
async fn on_pool<T: Send + 'static>(
    st: &AppState,
    work: impl FnOnce(&Cell, &mut TagDetector) -> Result<T, ApiError> + Send + 'static,
) -> Result<T, ApiError> {
    let (tx, rx) = tokio::sync::oneshot::channel();
    let job: Job = Box::new(move |cell, det| {
        let _ = tx.send(work(cell, det));
    });
    st.0.pool.submit(job).map_err(|e| match e {
        Submit::Full => ApiError::new(
            "OVERLOADED",
            "all workers are busy and the queue is full; retry later",
        ),
        Submit::Closed => ApiError::new("INTERNAL", "worker pool stopped"),
    })?;
    let timeout = st.0.settings.timeout;
    match tokio::time::timeout(timeout, rx).await {
        Ok(Ok(r)) => r,
        Ok(Err(_)) => Err(ApiError::new("INTERNAL", "worker failed on this request")),
        Err(_) => Err(ApiError::new(
            "TIMEOUT",
            format!("no answer within {} s", timeout.as_secs_f64()),
        )),
    }
}

async fn read_body(st: &AppState, body: Body) -> Result<bytes_vec::Bytes, ApiError> {
    axum::body::to_bytes(body, st.0.settings.body_limit_bytes)
        .await
        .map_err(|_| {
            ApiError::new(
                "BODY_TOO_LARGE",
                format!("body exceeds {} bytes", st.0.settings.body_limit_bytes),
            )
        })
}

mod bytes_vec {
    pub type Bytes = axum::body::Bytes;
}

fn check_auth(st: &AppState, headers: &HeaderMap) -> Result<(), ApiError> {
    let Some(tok) = &st.0.settings.token else {
        return Ok(());
    };
    let got = headers
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.strip_prefix("Bearer "));
    if got == Some(tok.as_str()) {
        Ok(())
    } else {
        Err(ApiError::new("UNAUTHORIZED", "missing or wrong bearer token"))
    }
}

fn parse_json<T: serde::de::DeserializeOwned>(b: &[u8]) -> Result<T, ApiError> {
    serde_json::from_slice(b).map_err(|e| ApiError::new("BAD_JSON", format!("request body: {e}")))
}

fn vision_err(e: crate::vision::VisionError) -> ApiError {
    ApiError::new(e.code(), e.to_string())
}

fn decode(cell: &Cell, bytes: &[u8]) -> Result<crate::vision::GreyImage, ApiError> {
    crate::vision::image::decode_checked(bytes, cell.vision.max_pixels).map_err(vision_err)
}

/// The request's content type, lower case ("" when absent).
fn content_type(req: &Request<Body>) -> String {
    req.headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("")
        .to_ascii_lowercase()
}

/// Image bytes from a raw body (any image/* or application/octet-stream) or a multipart form with an
/// `image` part and an optional `request` JSON part.
async fn image_and_request(
    st: &AppState,
    req: Request<Body>,
) -> Result<(Vec<u8>, Option<PickJson>), ApiError> {
    let ct = content_type(&req);
    if ct.starts_with("multipart/form-data") {
        use axum::extract::FromRequest;
        let mut mp = axum::extract::Multipart::from_request(req, &())
            .await
            .map_err(|e| ApiError::new("BAD_ARGUMENT", format!("multipart: {e}")))?;
        let (mut image, mut request) = (None, None);
        while let Some(field) = mp
            .next_field()
            .await
            .map_err(|e| ApiError::new("BAD_ARGUMENT", format!("multipart: {e}")))?
        {
            let name = field.name().unwrap_or("").to_string();
            let data = field
                .bytes()
                .await
                .map_err(|_| ApiError::new("BODY_TOO_LARGE", "multipart part could not be read"))?;
            match name.as_str() {
                "image" => image = Some(data.to_vec()),
                "request" => request = Some(parse_json::<PickJson>(&data)?),
                other => {
                    return Err(ApiError::new(
                        "BAD_ARGUMENT",
                        format!("unexpected multipart part `{other}`"),
                    ))
                }
            }
        }
        let image =
            image.ok_or_else(|| ApiError::new("BAD_ARGUMENT", "multipart form has no `image` part"))?;
        return Ok((image, request));
    }
    if !(ct.starts_with("image/") || ct.starts_with("application/octet-stream") || ct.is_empty()) {
        return Err(ApiError::new(
            "UNSUPPORTED_MEDIA_TYPE",
            format!("content type `{ct}`: send an image body or multipart/form-data"),
        ));
    }
    let b = read_body(st, req.into_body()).await?;
    Ok((b.to_vec(), None))
}

/// The pick request fields (JSON part or query string).
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PickJson {
    /// Current joints, degrees (prismatic: m), comma-separated in the query or a list in JSON.
    current_deg: Option<Value>,
    target: Option<String>,
}

fn parse_current(cell: &Cell, v: &Option<Value>) -> Result<Option<Vec<f64>>, ApiError> {
    let Some(v) = v else { return Ok(None) };
    let list: Vec<f64> = match v {
        Value::String(s) => s
            .split(',')
            .map(|t| {
                t.trim()
                    .parse::<f64>()
                    .map_err(|_| ApiError::new("BAD_JOINTS", format!("`{t}` is not a number")))
            })
            .collect::<Result<_, _>>()?,
        Value::Array(a) => a
            .iter()
            .map(|x| {
                x.as_f64()
                    .ok_or_else(|| ApiError::new("BAD_JOINTS", "current_deg must be numbers"))
            })
            .collect::<Result<_, _>>()?,
        _ => {
            return Err(ApiError::new(
                "BAD_JOINTS",
                "current_deg must be a list or a comma-separated string",
            ))
        }
    };
    if list.iter().any(|x| !x.is_finite()) {
        return Err(ApiError::new("NOT_FINITE", "current_deg has a non-finite value"));
    }
    let rc = cell
        .robot
        .as_ref()
        .ok_or_else(|| ApiError::new("NOT_CONFIGURED", "the cell has no robot"))?;
    if list.len() != rc.robot.dof() {
        return Err(ApiError::new(
            "BAD_JOINTS",
            format!("expected {} joint values, got {}", rc.robot.dof(), list.len()),
        ));
    }
    Ok(Some(
        list.iter()
            .zip(&rc.robot.joints)
            .map(|(&v, j)| {
                if j.kind == crate::kinematics::JointType::Revolute {
                    v.to_radians()
                } else {
                    v
                }
            })
            .collect(),
    ))
}

fn status_code(s: Status) -> &'static str {
    match s {
        Status::Ok => "OK",
        Status::NoTarget => "NO_TARGET",
        Status::UnknownTarget => "UNKNOWN_TARGET",
        Status::OutsideWorkspace => "OUTSIDE_WORKSPACE",
        Status::Unreachable => "UNREACHABLE",
        Status::OutsideJointLimits => "OUTSIDE_JOINT_LIMITS",
        Status::TooUncertain => "TOO_UNCERTAIN",
        Status::AmbiguousPose => "AMBIGUOUS_POSE",
    }
}

async fn pick(
    State(st): State<AppState>,
    q: Result<Query<PickJson>, axum::extract::rejection::QueryRejection>,
    req: Request<Body>,
) -> Result<Response, ApiError> {
    check_auth(&st, req.headers())?;
    // The extractor's own rejection is plain text; every error here has the common JSON shape.
    let Query(q) = q.map_err(|e| ApiError::new("BAD_ARGUMENT", format!("query: {}", e.body_text())))?;
    let (bytes, body_req) = image_and_request(&st, req).await?;
    let r = body_req.unwrap_or(q);
    let plan = on_pool(&st, move |cell, det| {
        let current = parse_current(cell, &r.current_deg)?;
        let t = Instant::now();
        let img = decode(cell, &bytes)?;
        let decode_ms = t.elapsed().as_secs_f64() * 1e3;
        let mut plan = pipeline::plan_pick(
            cell,
            det,
            &img,
            &PickRequest {
                current,
                target: r.target.clone(),
            },
        )
        .map_err(|e| ApiError::new(e.code(), e.to_string()))?;
        plan.timings_ms.decode = decode_ms;
        plan.timings_ms.total += decode_ms;
        Ok(plan)
    })
    .await?;
    record_stages(&st, &plan.timings_ms);
    if plan.status != Status::Ok {
        let code = status_code(plan.status);
        let msg = plan.warnings.last().cloned().unwrap_or_else(|| code.to_string());
        return Err(ApiError::new(code, msg).with(serde_json::to_value(&plan).unwrap_or(Value::Null)));
    }
    Ok(Json(plan).into_response())
}

async fn locate(State(st): State<AppState>, req: Request<Body>) -> Result<Response, ApiError> {
    check_auth(&st, req.headers())?;
    let (bytes, _) = image_and_request(&st, req).await?;
    let out = on_pool(&st, move |cell, det| {
        let t = Instant::now();
        let img = decode(cell, &bytes)?;
        let decode_ms = t.elapsed().as_secs_f64() * 1e3;
        let mut out =
            crate::analyze::locate(cell, det, &img).map_err(|e| ApiError::new(e.code(), e.to_string()))?;
        out.timings_ms.decode = decode_ms;
        out.timings_ms.total += decode_ms;
        Ok(out)
    })
    .await?;
    record_stages(&st, &out.timings_ms);
    Ok(Json(out).into_response())
}

async fn analyze(State(st): State<AppState>, req: Request<Body>) -> Result<Response, ApiError> {
    check_auth(&st, req.headers())?;
    let (bytes, _) = image_and_request(&st, req).await?;
    let out = on_pool(&st, move |cell, _| {
        let img = decode(cell, &bytes)?;
        crate::analyze::analyze(cell, &img).map_err(|e| ApiError::new(e.code(), e.to_string()))
    })
    .await?;
    Ok(Json(out).into_response())
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FkReq {
    joints_deg: Option<Vec<f64>>,
    joints_rad: Option<Vec<f64>>,
}

fn robot(cell: &Cell) -> Result<&crate::kinematics::Robot, ApiError> {
    cell.robot
        .as_ref()
        .map(|r| &r.robot)
        .ok_or_else(|| ApiError::new("NOT_CONFIGURED", "the cell has no robot"))
}

fn kin_err(e: crate::kinematics::KinError) -> ApiError {
    let details = match &e {
        crate::kinematics::KinError::Unreachable {
            reason,
            wrist_distance_m,
            reach_min_m,
            reach_max_m,
        } => {
            json!({"reason": reason, "wrist_distance_m": wrist_distance_m, "reach_min_m": reach_min_m, "reach_max_m": reach_max_m})
        }
        _ => Value::Null,
    };
    ApiError::new(e.code(), e.to_string()).with(details)
}

async fn fk(State(st): State<AppState>, body: Body) -> Result<Response, ApiError> {
    let b = read_body(&st, body).await?;
    let r: FkReq = parse_json(&b)?;
    let rb = robot(&st.0.cell)?;
    let q = match (r.joints_deg, r.joints_rad) {
        (Some(d), None) => d
            .iter()
            .zip(&rb.joints)
            .map(|(&v, j)| {
                if j.kind == crate::kinematics::JointType::Revolute {
                    v.to_radians()
                } else {
                    v
                }
            })
            .chain(d.iter().skip(rb.dof()).copied())
            .collect::<Vec<f64>>(),
        (None, Some(q)) => q,
        _ => {
            return Err(ApiError::new(
                "BAD_ARGUMENT",
                "give exactly one of joints_deg or joints_rad",
            ))
        }
    };
    let out = crate::kinematics::FkJson::new(rb, &q).map_err(kin_err)?;
    Ok(Json(out).into_response())
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct IkReq {
    matrix: Vec<Vec<f64>>,
    current_deg: Option<Value>,
}

async fn ik(State(st): State<AppState>, body: Body) -> Result<Response, ApiError> {
    let b = read_body(&st, body).await?;
    let r: IkReq = parse_json(&b)?;
    let out = on_pool(&st, move |cell, _| {
        let rb = robot(cell)?;
        let t =
            crate::frames::Transform::<crate::frames::Base, crate::frames::Flange>::from_nested(&r.matrix)
                .map_err(|e| ApiError::new("BAD_MATRIX", e.to_string()))?;
        let current = parse_current(cell, &r.current_deg)?;
        crate::kinematics::ik(
            rb,
            &t,
            &crate::kinematics::IkOptions {
                current: current.as_deref(),
                force_numeric: false,
            },
        )
        .map_err(kin_err)
    })
    .await?;
    Ok(Json(out).into_response())
}

async fn gripper(State(st): State<AppState>, body: Body) -> Result<Response, ApiError> {
    let b = read_body(&st, body).await?;
    let r: crate::fuzzy::gripper::GripInput = parse_json(&b)?;
    let rc =
        st.0.cell
            .robot
            .as_ref()
            .ok_or_else(|| ApiError::new("NOT_CONFIGURED", "the cell has no gripper"))?;
    if [r.width_m, r.mass_kg, r.fragility, r.confidence]
        .iter()
        .any(|v| !v.is_finite())
    {
        return Err(ApiError::new("NOT_FINITE", "gripper inputs must be finite"));
    }
    let cmd = rc
        .gripper
        .command(&r)
        .map_err(|e| ApiError::new(e.code(), e.to_string()))?;
    Ok(Json(cmd).into_response())
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct HandEyeReq {
    mode: crate::calibrate::hand_eye::Mode,
    samples: Vec<crate::calibrate::hand_eye::RawSample>,
}

/// Hand-eye calibration from posted samples (joints go through the cell's robot). Answers the result;
/// writing it into the cell is left to the integrator. Needs the bearer token when one is configured.
async fn calibrate_hand_eye(
    State(st): State<AppState>,
    headers: HeaderMap,
    body: Body,
) -> Result<Response, ApiError> {
    check_auth(&st, &headers)?;
    let b = read_body(&st, body).await?;
    let r: HandEyeReq = parse_json(&b)?;
    let out = on_pool(&st, move |cell, _| {
        let robot = cell.robot.as_ref().map(|rc| &rc.robot);
        let samples = crate::calibrate::hand_eye::parse_samples(&r.samples, robot)
            .map_err(|e| ApiError::new("BAD_INPUT", e))?;
        crate::calibrate::hand_eye::calibrate(r.mode, &samples).map_err(|e| {
            let code = match e.code() {
                "NOT_FINITE" => "NOT_FINITE",
                "INTERNAL" => "INTERNAL",
                _ => "DEGENERATE_SAMPLES",
            };
            ApiError::new(code, e.to_string()).with(json!({"reason": e.code()}))
        })
    })
    .await?;
    Ok(Json(out).into_response())
}

/// The `request` part of `POST /v1/calibrate/camera`.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CameraCalReq {
    /// "chessboard" or "apriltag_grid".
    board: String,
    /// Inner corners (chessboard) or tags (grid): [columns, rows].
    size: [u32; 2],
    square_m: Option<f64>,
    tag_size_m: Option<f64>,
    pitch_m: Option<f64>,
    family: Option<String>,
    #[serde(default)]
    fix_aspect_ratio: bool,
    #[serde(default)]
    zero_tangent: bool,
    #[serde(default)]
    fix_k3: bool,
    #[serde(default)]
    rational: bool,
    /// Write the result to the cell's camera file (atomic, `.bak` kept; refused when the file holds
    /// a lower RMS unless `force`). The running service keeps its loaded camera until restarted.
    #[serde(default)]
    write: bool,
    #[serde(default)]
    force: bool,
}

fn board_of(r: &CameraCalReq) -> Result<crate::calibrate::camera::Board, ApiError> {
    use crate::calibrate::camera::Board;
    let [cols, rows] = r.size;
    if !(2..=100).contains(&cols) || !(2..=100).contains(&rows) {
        return Err(ApiError::new(
            "BAD_INPUT",
            "size must be [cols, rows], each 2–100",
        ));
    }
    let pos = |v: Option<f64>, n: &str| match v {
        Some(v) if v.is_finite() && v > 0.0 && v < 10.0 => Ok(v),
        Some(v) if !v.is_finite() => Err(ApiError::new("NOT_FINITE", format!("{n} must be finite"))),
        _ => Err(ApiError::new(
            "BAD_INPUT",
            format!("{n} (m, in (0, 10)) is required for this board"),
        )),
    };
    match r.board.as_str() {
        "chessboard" => Ok(Board::Chessboard {
            cols,
            rows,
            square_m: pos(r.square_m, "square_m")?,
        }),
        "apriltag_grid" => Ok(Board::AprilGrid {
            cols,
            rows,
            tag_size_m: pos(r.tag_size_m, "tag_size_m")?,
            pitch_m: pos(r.pitch_m, "pitch_m")?,
            family: r.family.clone().unwrap_or_else(|| "tag36h11".into()),
        }),
        other => Err(ApiError::new(
            "BAD_INPUT",
            format!("board `{other}`: use chessboard or apriltag_grid"),
        )),
    }
}

/// Camera intrinsics from uploaded views of a board: multipart with one `request` JSON part and
/// the views as `image` parts (their file names name the views). Needs the bearer token when one is
/// configured; with `write` the result replaces the cell's camera file.
async fn calibrate_camera(State(st): State<AppState>, req: Request<Body>) -> Result<Response, ApiError> {
    use axum::extract::FromRequest;
    check_auth(&st, req.headers())?;
    let ct = content_type(&req);
    if !ct.starts_with("multipart/form-data") {
        return Err(ApiError::new(
            "UNSUPPORTED_MEDIA_TYPE",
            "send multipart/form-data with a `request` part and `image` parts",
        ));
    }
    let mut mp = axum::extract::Multipart::from_request(req, &())
        .await
        .map_err(|e| ApiError::new("BAD_ARGUMENT", format!("multipart: {e}")))?;
    let (mut request, mut images): (Option<CameraCalReq>, Vec<(String, Vec<u8>)>) = (None, Vec::new());
    while let Some(field) = mp
        .next_field()
        .await
        .map_err(|e| ApiError::new("BAD_ARGUMENT", format!("multipart: {e}")))?
    {
        let name = field.name().unwrap_or("").to_string();
        let file = field.file_name().map(str::to_string);
        let data = field
            .bytes()
            .await
            .map_err(|_| ApiError::new("BODY_TOO_LARGE", "multipart part could not be read"))?;
        match name.as_str() {
            "request" => request = Some(parse_json(&data)?),
            "image" => {
                if images.len() >= 200 {
                    return Err(ApiError::new("BAD_INPUT", "at most 200 views per calibration"));
                }
                let view = file.unwrap_or_else(|| format!("view_{:03}", images.len()));
                images.push((view, data.to_vec()));
            }
            other => {
                return Err(ApiError::new(
                    "BAD_ARGUMENT",
                    format!("unexpected multipart part `{other}`"),
                ))
            }
        }
    }
    let r = request.ok_or_else(|| ApiError::new("BAD_ARGUMENT", "multipart form has no `request` part"))?;
    let board = board_of(&r)?;
    let out = on_pool(&st, move |cell, _| {
        use crate::calibrate::camera as cc;
        let mut views = Vec::new();
        let mut unreadable = Vec::new();
        for (name, bytes) in images {
            match crate::vision::image::decode_checked(&bytes, cell.vision.max_pixels) {
                Ok(img) => views.push((name, img)),
                Err(e) => unreadable.push(json!({"name": name, "reason": format!("{}: {e}", e.code())})),
            }
        }
        let opts = cc::Options {
            fix_aspect_ratio: r.fix_aspect_ratio,
            zero_tangent: r.zero_tangent,
            fix_k3: r.fix_k3,
            rational: r.rational,
            outlier_factor: None,
        };
        let cal = cc::calibrate(&views, &board, &opts)
            .map_err(|e| ApiError::new(e.code(), e.to_string()).with(json!({"unreadable": unreadable})))?;
        let written = if r.write {
            crate::calibrate::file::write_camera(&cell.camera_file, &cal.camera, cal.rms_px, r.force)
                .map_err(|e| ApiError::new("CALIBRATION_NOT_WRITTEN", e.to_string()))?;
            Some(cell.camera_file.display().to_string())
        } else {
            None
        };
        let mut v = serde_json::to_value(&cal).map_err(|e| ApiError::new("INTERNAL", e.to_string()))?;
        v["unreadable"] = json!(unreadable);
        v["written"] = json!(written);
        Ok(v)
    })
    .await?;
    Ok(Json(out).into_response())
}

async fn cell_summary(State(st): State<AppState>) -> Json<Value> {
    let c = &st.0.cell;
    Json(json!({
        "file": c.file.display().to_string(),
        "camera": {"width_px": c.camera.width_px, "height_px": c.camera.height_px, "fx_px": c.camera.fx_px, "fy_px": c.camera.fy_px},
        "robot": c.robot.as_ref().map(|r| r.robot.name.clone()),
        "parts": c.parts.parts.iter().map(|p| p.name.clone()).collect::<Vec<_>>(),
        "tag_family": c.tags.detector.family,
        "files": c.hashes.iter().map(|(f, h)| json!({"file": f, "fnv1a64": h})).collect::<Vec<_>>(),
    }))
}

async fn healthz() -> Json<Value> {
    Json(json!({"status": "ok", "version": env!("CARGO_PKG_VERSION")}))
}

async fn readyz(State(st): State<AppState>) -> Json<Value> {
    Json(
        json!({"status": "ready", "cell": st.0.cell.file.display().to_string(), "workers": st.0.settings.workers}),
    )
}

async fn metrics(State(st): State<AppState>) -> Response {
    let m = st.0.metrics.lock().map(|m| {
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
        out
    });
    (
        [(header::CONTENT_TYPE, "text/plain; version=0.0.4")],
        m.unwrap_or_default(),
    )
        .into_response()
}

async fn not_found() -> ApiError {
    ApiError::new("NOT_FOUND", "no such route (see openapi.yaml)")
}

async fn observe(State(st): State<AppState>, req: Request<Body>, next: axum::middleware::Next) -> Response {
    let route = req.uri().path().to_string();
    let id = st.0.next_id.fetch_add(1, Ordering::Relaxed);
    let t = Instant::now();
    let mut resp = next.run(req).await;
    let secs = t.elapsed().as_secs_f64();
    let status = resp.status().as_u16();
    if let Ok(v) = id.to_string().parse() {
        resp.headers_mut().insert("x-request-id", v);
    }
    let known = ROUTES.iter().any(|(_, p)| *p == route);
    let key = if known { route.clone() } else { "other".into() };
    if let Ok(mut m) = st.0.metrics.lock() {
        *m.requests.entry((key.clone(), status)).or_default() += 1;
        observe_into(m.latency.entry(key).or_insert(([0; 9], 0.0, 0)), secs);
    }
    if st.0.settings.access_log {
        eprintln!(
            "{}",
            json!({"request_id": id, "route": route, "status": status, "ms": secs * 1e3})
        );
    }
    resp
}

/// Builds the router.
pub fn router(state: AppState) -> Router {
    Router::new()
        .route("/healthz", get(healthz))
        .route("/readyz", get(readyz))
        .route("/metrics", get(metrics))
        .route("/v1/cell", get(cell_summary))
        .route("/v1/pick", post(pick))
        .route("/v1/locate", post(locate))
        .route("/v1/analyze", post(analyze))
        .route("/v1/fk", post(fk))
        .route("/v1/ik", post(ik))
        .route("/v1/gripper", post(gripper))
        .route("/v1/calibrate/camera", post(calibrate_camera))
        .route("/v1/calibrate/hand-eye", post(calibrate_hand_eye))
        .fallback(not_found)
        .layer(axum::extract::DefaultBodyLimit::max(st_limit(&state)))
        .layer(axum::middleware::from_fn_with_state(state.clone(), observe))
        .with_state(state)
}

fn st_limit(s: &AppState) -> usize {
    s.0.settings.body_limit_bytes
}

/// Serves until Ctrl-C / SIGTERM, then shuts down gracefully.
pub async fn serve(listener: tokio::net::TcpListener, state: AppState) -> std::io::Result<()> {
    axum::serve(listener, router(state))
        .with_graceful_shutdown(async {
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
        })
        .await
}
