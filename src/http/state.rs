//! Service settings and the shared state every handler receives.

use super::error::ApiError;
use super::metrics::Metrics;
use super::pool::{worker, Pool};
use crate::config::Cell;
use crate::error::ErrorCode;
use crate::vision::TagDetector;
use std::sync::atomic::AtomicU64;
use std::sync::{Arc, Mutex};
use std::time::Duration;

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
    /// Open connections at most; beyond it a new one closes the longest-idle one, or is closed at
    /// once when all are busy (`http::conns`).
    pub max_connections: usize,
    /// Open connections from one client address at most (the same rule within that address).
    pub max_connections_per_client: usize,
    /// A client must send a request's headers within this, or its connection is closed.
    pub header_read_timeout: Duration,
    /// A request body that sends nothing for this long is abandoned (408 `BODY_TIMEOUT`).
    pub body_idle_timeout: Duration,
    /// Bytes of request bodies all requests in progress may hold together (503 `OVERLOADED` beyond).
    pub max_inflight_body_bytes: usize,
    /// A PLC pick (`/v1/plc/pick`) answers within this, frame wait included (`TIMEOUT` beyond);
    /// at most 9999 ms, the width of the answer's `ms` field.
    pub plc_timeout: Duration,
    /// A PLC request repeated within this gets its first answer (a retry); an older answer is not
    /// replayed, and its seq starts a new pick (`serve --plc-replay-s`).
    pub plc_replay_max_age: Duration,
    /// `serve --record DIR`: every image pick saved as a replayable set (None: off).
    pub record_dir: Option<std::path::PathBuf>,
    /// The recording folder's size at most (oldest records dropped first).
    pub record_max_bytes: u64,
    /// `serve --journal PATH|postgres://…`: every pick answer journaled in this SQLite file or
    /// PostgreSQL database (None: off).
    pub journal: Option<std::path::PathBuf>,
    /// `serve --cell-name`: the cell's name in the journal (None: the cell file's stem).
    pub cell_name: Option<String>,
    pub journal_retention: crate::journal::Retention,
    /// Let `write: true` calibrations through without a configured token
    /// (`serve --allow-unauthenticated-writes`); off by default.
    pub allow_unauthenticated_writes: bool,
    /// Bound to a loopback address: a `Host` that names something else is refused (DNS rebinding).
    pub loopback_only: bool,
    /// `serve --allow-host NAME`: host names this service answers to besides IP literals and
    /// `localhost` (and the origins whose state-changing requests it takes).
    pub allowed_hosts: Vec<String>,
    /// Conditions an operator must see (e.g. bound beyond loopback without a token): logged at start
    /// and listed by `/readyz`.
    pub warnings: Vec<String>,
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
            warnings: Vec::new(),
            loopback_only: true,
            allowed_hosts: Vec::new(),
            allow_unauthenticated_writes: false,
            max_connections: 256,
            max_connections_per_client: 64,
            plc_timeout: Duration::from_secs(5),
            plc_replay_max_age: Duration::from_secs(60),
            record_dir: None,
            record_max_bytes: 1 << 30,
            journal: None,
            cell_name: None,
            journal_retention: crate::journal::Retention::default(),
            header_read_timeout: Duration::from_secs(10),
            body_idle_timeout: Duration::from_secs(10),
            // Eight bodies at the default limit: the queue cannot hold more than this in memory.
            max_inflight_body_bytes: 256 << 20,
        }
    }
}

struct Inner {
    /// The cell in effect: replaced whole by a reload; each request works on the one it started with.
    cell: std::sync::RwLock<Arc<Cell>>,
    /// The cell's camera sources (rebuilt by a reload that changes `[[cameras]]`).
    sources: std::sync::RwLock<Arc<crate::sources::Sources>>,
    /// Serialises reloads (a reload reads files; two at once would race on which one wins).
    reloading: tokio::sync::Mutex<()>,
    settings: Settings,
    pool: Arc<Pool>,
    metrics: Mutex<Metrics>,
    next_id: AtomicU64,
    body_budget: Arc<super::body::BodyBudget>,
    plc: super::plc_store::PlcStore,
    recorder: Option<super::record::Recorder>,
    journal: Option<Arc<crate::journal::Journal>>,
    /// Wrong keys by client address.
    guesses: super::auth::Guesses,
    /// The HTTP server's connection registry, once `serve` runs (for the metrics).
    conns: std::sync::OnceLock<Arc<super::conns::Conns>>,
}

impl Drop for Inner {
    fn drop(&mut self) {
        // The last handle is gone: let the workers finish their job and exit.
        self.pool.close();
    }
}

/// Shared state: the loaded cell, the settings, the worker pool and the metrics.
#[derive(Clone)]
pub struct AppState(Arc<Inner>);

impl AppState {
    /// Starts one worker thread per `settings.workers`, each with its own tag detector.
    pub fn new(cell: Cell, settings: Settings) -> Result<Self, ApiError> {
        // The workers are the unit of parallelism (and 1-worker numbers stay meaningful).
        crate::vision::single_threaded_backend()?;
        let cell = Arc::new(cell);
        let workers = settings.workers.max(1);
        let pool = Arc::new(Pool::new(workers, settings.queue));
        let mut dets = Vec::with_capacity(workers);
        for _ in 0..workers {
            dets.push(TagDetector::new(&cell.tags.detector)?);
        }
        for (k, det) in dets.into_iter().enumerate() {
            let (config, pool) = (cell.tags.detector.clone(), pool.clone());
            std::thread::Builder::new()
                .name(format!("workcell-worker-{k}"))
                .spawn(move || worker(k, det, config, pool))
                .map_err(|e| ApiError::new(ErrorCode::Internal, format!("worker thread: {e}")))?;
        }
        let sources = Arc::new(crate::sources::Sources::start(&cell.cameras));
        let recorder = match &settings.record_dir {
            None => None,
            Some(d) => Some(
                super::record::Recorder::start(d, settings.record_max_bytes, &cell.file).map_err(|e| {
                    ApiError::new(ErrorCode::BadArgument, format!("--record {}: {e}", d.display()))
                })?,
            ),
        };
        let journal = match &settings.journal {
            None => None,
            Some(p) => {
                let name = crate::journal::cell_name(&cell.file, settings.cell_name.as_deref());
                Some(Arc::new(
                    crate::journal::Journal::open(p, &name, settings.journal_retention)
                        .map_err(|e| ApiError::new(ErrorCode::BadArgument, format!("--journal: {e}")))?,
                ))
            }
        };
        let plc = super::plc_store::PlcStore::default();
        if let Some(j) = &journal {
            // A retry after a restart is answered from memory: the journal is read once, here.
            let rows = j
                .plc_recent(4 * super::plc_store::KEPT_ANSWERS)
                .map_err(|e| ApiError::new(ErrorCode::BadArgument, format!("--journal: {e}")))?;
            plc.preload(&cell, &rows, settings.plc_replay_max_age);
        }
        Ok(AppState(Arc::new(Inner {
            recorder,
            journal,
            sources: std::sync::RwLock::new(sources),
            cell: std::sync::RwLock::new(cell),
            reloading: tokio::sync::Mutex::new(()),
            pool,
            metrics: Mutex::new(Metrics::default()),
            next_id: AtomicU64::new(1),
            body_budget: Arc::new(super::body::BodyBudget::new(
                settings.max_inflight_body_bytes,
                settings.body_limit_bytes,
            )),
            plc,
            conns: std::sync::OnceLock::new(),
            guesses: Default::default(),
            settings,
        })))
    }

    /// The cell in effect now (a request keeps the one it got, whatever reloads happen meanwhile).
    pub fn cell(&self) -> Arc<Cell> {
        // A poisoned lock only means a panic elsewhere while swapping an Arc: the value is whole.
        match self.0.cell.read() {
            Ok(c) => c.clone(),
            Err(p) => p.into_inner().clone(),
        }
    }

    /// The camera sources in effect.
    pub fn sources(&self) -> Arc<crate::sources::Sources> {
        match self.0.sources.read() {
            Ok(s) => s.clone(),
            Err(p) => p.into_inner().clone(),
        }
    }

    /// Puts a new cell in effect; requests in flight finish on the old one. The camera sources are
    /// restarted only when `[[cameras]]` changed (their frames and counters are kept otherwise).
    pub fn replace_cell(&self, cell: Cell) {
        if self.sources().configs() != cell.cameras {
            let fresh = Arc::new(crate::sources::Sources::start(&cell.cameras));
            match self.0.sources.write() {
                Ok(mut s) => *s = fresh,
                Err(p) => *p.into_inner() = fresh,
            }
        }
        let cell = Arc::new(cell);
        match self.0.cell.write() {
            Ok(mut c) => *c = cell,
            Err(p) => *p.into_inner() = cell,
        }
    }

    /// Held while a reload reads and checks the new files.
    pub(super) async fn reload_lock(&self) -> tokio::sync::MutexGuard<'_, ()> {
        self.0.reloading.lock().await
    }

    pub fn settings(&self) -> &Settings {
        &self.0.settings
    }

    pub(super) fn pool(&self) -> &Pool {
        &self.0.pool
    }

    pub(super) fn metrics(&self) -> &Mutex<Metrics> {
        &self.0.metrics
    }

    pub(super) fn next_id(&self) -> &AtomicU64 {
        &self.0.next_id
    }

    pub(super) fn recorder(&self) -> Option<&super::record::Recorder> {
        self.0.recorder.as_ref()
    }

    /// The pick journal (`serve --journal`), when on.
    pub fn journal(&self) -> Option<&Arc<crate::journal::Journal>> {
        self.0.journal.as_ref()
    }

    pub(super) fn plc(&self) -> &super::plc_store::PlcStore {
        &self.0.plc
    }

    pub(super) fn guesses(&self) -> &super::auth::Guesses {
        &self.0.guesses
    }

    pub(super) fn set_conns(&self, c: Arc<super::conns::Conns>) {
        let _ = self.0.conns.set(c);
    }

    /// The connection registry, when the HTTP server runs.
    pub(super) fn conns(&self) -> Option<&Arc<super::conns::Conns>> {
        self.0.conns.get()
    }

    pub(super) fn body_budget(&self) -> Arc<super::body::BodyBudget> {
        self.0.body_budget.clone()
    }
}
