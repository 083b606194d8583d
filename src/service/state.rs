//! The running service, whatever the protocol: the cell in effect and its reloads, the camera
//! sources, the worker pool, the metrics, the PLC answer store, the recorder and the journal.
//! HTTP and Modbus each hold one [`Service`] (a cheap handle: clones share it).

use super::metrics::Metrics;
use super::pool::{worker, Pool};
use super::settings::Settings;
use crate::api::Error as ApiError;
use crate::config::Cell;
use crate::error::ErrorCode;
use crate::vision::TagDetector;
use std::sync::{Arc, Mutex};

struct Inner {
    /// The cell in effect: replaced whole by a reload; each request works on the one it started with.
    cell: std::sync::RwLock<Arc<Cell>>,
    /// The cell's camera sources (rebuilt by a reload that changes `[[cameras]]`).
    sources: std::sync::RwLock<Arc<crate::cameras::Sources>>,
    /// Serialises reloads (a reload reads files; two at once would race on which one wins).
    reloading: tokio::sync::Mutex<()>,
    settings: Settings,
    pool: Arc<Pool>,
    metrics: Mutex<Metrics>,
    plc: super::plc_store::PlcStore,
    recorder: Option<super::record::Recorder>,
    journal: Option<Arc<crate::journal::Journal>>,
}

impl Drop for Inner {
    fn drop(&mut self) {
        // The last handle is gone: let the workers finish their job and exit.
        self.pool.close();
    }
}

/// The running service: the loaded cell, the settings, the worker pool and the metrics.
#[derive(Clone)]
pub struct Service(Arc<Inner>);

/// Starts one worker thread per `workers`, each with its own tag detector.
fn start_pool(cell: &Cell, settings: &Settings) -> Result<Arc<Pool>, ApiError> {
    // The workers are the unit of parallelism (and 1-worker numbers stay meaningful).
    crate::vision::single_threaded_backend()?;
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
    Ok(pool)
}

/// The journal of `serve --journal` and the PLC answer store, preloaded from the journal's last
/// answers (a retry after a restart is answered from memory: the journal is read once, here).
fn open_journal(
    cell: &Cell,
    settings: &Settings,
) -> Result<(Option<Arc<crate::journal::Journal>>, super::plc_store::PlcStore), ApiError> {
    let plc = super::plc_store::PlcStore::default();
    let Some(p) = &settings.journal else {
        return Ok((None, plc));
    };
    let bad =
        |e: crate::journal::JournalError| ApiError::new(ErrorCode::BadArgument, format!("--journal: {e}"));
    let name = crate::journal::cell_name(&cell.file, settings.cell_name.as_deref());
    let j = crate::journal::Journal::open(p, &name, settings.journal_retention).map_err(bad)?;
    let rows = j.plc_recent(4 * super::plc_store::KEPT_ANSWERS).map_err(bad)?;
    plc.preload(cell, &rows, settings.plc_replay_max_age);
    Ok((Some(Arc::new(j)), plc))
}

impl Service {
    /// Starts the workers, the camera sources, the recorder and the journal.
    pub fn new(cell: Cell, settings: Settings) -> Result<Self, ApiError> {
        let pool = start_pool(&cell, &settings)?;
        let sources = Arc::new(crate::cameras::Sources::start(&cell.cameras));
        let recorder = match &settings.record_dir {
            None => None,
            Some(d) => Some(
                super::record::Recorder::start(d, settings.record_max_bytes, &cell.file).map_err(|e| {
                    ApiError::new(ErrorCode::BadArgument, format!("--record {}: {e}", d.display()))
                })?,
            ),
        };
        let (journal, plc) = open_journal(&cell, &settings)?;
        Ok(Service(Arc::new(Inner {
            recorder,
            journal,
            sources: std::sync::RwLock::new(sources),
            cell: std::sync::RwLock::new(Arc::new(cell)),
            reloading: tokio::sync::Mutex::new(()),
            pool,
            metrics: Mutex::new(Metrics::default()),
            plc,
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
    pub fn cameras(&self) -> Arc<crate::cameras::Sources> {
        match self.0.sources.read() {
            Ok(s) => s.clone(),
            Err(p) => p.into_inner().clone(),
        }
    }

    /// Puts a new cell in effect; requests in flight finish on the old one. The camera sources are
    /// restarted only when `[[cameras]]` changed (their frames and counters are kept otherwise).
    pub fn replace_cell(&self, cell: Cell) {
        if self.cameras().configs() != cell.cameras {
            let fresh = Arc::new(crate::cameras::Sources::start(&cell.cameras));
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
    pub(crate) async fn reload_lock(&self) -> tokio::sync::MutexGuard<'_, ()> {
        self.0.reloading.lock().await
    }

    pub fn settings(&self) -> &Settings {
        &self.0.settings
    }

    /// Runs CPU work on the worker pool with the cell in effect now, within the request time limit
    /// (`Pool::run`).
    pub(crate) async fn on_pool<T: Send + 'static>(
        &self,
        work: impl FnOnce(&Cell, &mut TagDetector) -> Result<T, ApiError> + Send + 'static,
    ) -> Result<T, ApiError> {
        self.on_cell(self.cell(), work).await
    }

    /// As [`Service::on_pool`], on a cell the caller holds.
    pub(crate) async fn on_cell<T: Send + 'static>(
        &self,
        cell: Arc<Cell>,
        work: impl FnOnce(&Cell, &mut TagDetector) -> Result<T, ApiError> + Send + 'static,
    ) -> Result<T, ApiError> {
        self.0.pool.run(cell, self.settings().timeout, work).await
    }

    pub(crate) fn metrics(&self) -> &Mutex<Metrics> {
        &self.0.metrics
    }

    /// Counts a pick's or locate's stage durations.
    pub(crate) fn record_stages(&self, t: &crate::perception::StageTimings) {
        if let Ok(mut m) = self.0.metrics.lock() {
            m.record_stages(t);
        }
    }

    pub(crate) fn recorder(&self) -> Option<&super::record::Recorder> {
        self.0.recorder.as_ref()
    }

    /// The pick journal (`serve --journal`), when on.
    pub fn journal(&self) -> Option<&Arc<crate::journal::Journal>> {
        self.0.journal.as_ref()
    }

    pub(crate) fn plc(&self) -> &super::plc_store::PlcStore {
        &self.0.plc
    }
}
