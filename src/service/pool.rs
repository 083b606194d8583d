//! The CPU pool: a fixed set of worker threads, each owning its tag detector, with a bounded FIFO of
//! waiting jobs. Work is handed over with [`Pool::run`]: queued when every worker is busy, 503
//! `OVERLOADED` when the queue is full, 504 `TIMEOUT` when no answer comes in time.

use crate::api::Error as ApiError;
use crate::config::Cell;
use crate::error::ErrorCode;
use crate::vision::TagDetector;
use std::sync::{Arc, Mutex};

/// A unit of CPU work for the pool: it gets the worker's detectors.
type Job = Box<dyn FnOnce(&mut Detectors) + Send>;

/// A worker's tag detector, rebuilt only when a job's cell (after a reload) asks for other
/// detector settings — construction is expensive and stays off the hot path otherwise.
pub(crate) struct Detectors {
    det: TagDetector,
    config: crate::vision::DetectorConfig,
}

impl Detectors {
    fn for_cell(&mut self, cell: &Cell) -> Result<&mut TagDetector, ApiError> {
        if self.config != cell.tags.detector {
            self.det = TagDetector::new(&cell.tags.detector)?;
            self.config = cell.tags.detector.clone();
        }
        Ok(&mut self.det)
    }
}

/// The CPU pool: a bounded FIFO of waiting jobs and a stack of idle workers. A new job goes to the
/// most recently idle worker (its caches and allocator arena are warm: at low load one worker serves
/// every request); a worker that finishes takes the next queued job itself, without a round trip
/// through the async runtime.
pub(crate) struct Pool {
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

pub(crate) enum Submit {
    Full,
    Closed,
}

impl Pool {
    pub(crate) fn new(workers: usize, capacity: usize) -> Pool {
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

    pub(crate) fn submit(&self, job: Job) -> Result<(), Submit> {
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
    pub(crate) fn next(&self, w: usize) -> Option<Job> {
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

    /// Workers waiting for work now.
    pub(crate) fn idle_workers(&self) -> usize {
        self.state.lock().map(|s| s.idle.len()).unwrap_or(0)
    }

    pub(crate) fn close(&self) {
        if let Ok(mut s) = self.state.lock() {
            s.closed = true;
        }
        for c in &self.wake {
            c.notify_all();
        }
    }
}

/// Pool worker `w`: owns its tag detector; exits when the pool closes.
pub(crate) fn worker(w: usize, det: TagDetector, config: crate::vision::DetectorConfig, pool: Arc<Pool>) {
    let mut dets = Detectors { det, config };
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    while let Some(job) = pool.next(w) {
        // An idle machine lends this request the cores of the idle workers (the detector's threads);
        // under load every worker detects on its own thread, so throughput still scales by worker.
        let spare = pool
            .idle_workers()
            .min(cores.saturating_sub(1))
            .min(u8::MAX as usize) as u8;
        dets.det.lend_threads(spare);
        let ok = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| job(&mut dets))).is_ok();
        if !ok {
            // The job's answer channel is gone (the handler reports INTERNAL); start from a fresh
            // detector in case the panic left it half-updated.
            match TagDetector::new(&dets.config) {
                Ok(d) => dets.det = d,
                Err(_) => return,
            }
        }
    }
}

impl Pool {
    /// Runs CPU work on the pool with a worker's tag detector, on `cell` (the one in effect when the
    /// request came: a reload meanwhile does not change its answer): queued when every worker is
    /// busy, 503 OVERLOADED when the queue is full, 504 TIMEOUT when no answer comes in `timeout`.
    pub(crate) async fn run<T: Send + 'static>(
        &self,
        cell: Arc<Cell>,
        timeout: std::time::Duration,
        work: impl FnOnce(&Cell, &mut TagDetector) -> Result<T, ApiError> + Send + 'static,
    ) -> Result<T, ApiError> {
        let (tx, rx) = tokio::sync::oneshot::channel();
        // The request's budget runs from now: a job still queued at its deadline is dropped unrun,
        // and a running one stops at its next stage boundary (`budget`), so a timed-out request
        // never keeps its worker.
        let deadline = std::time::Instant::now() + timeout;
        let job: Job = Box::new(move |dets| {
            if tx.is_closed() || std::time::Instant::now() >= deadline {
                return;
            }
            let _budget = crate::deadline::start(deadline);
            let _ = tx.send(dets.for_cell(&cell).and_then(|det| work(&cell, det)));
        });
        self.submit(job).map_err(|e| match e {
            Submit::Full => ApiError::new(
                ErrorCode::Overloaded,
                "all workers are busy and the queue is full; retry later",
            ),
            Submit::Closed => ApiError::new(ErrorCode::Internal, "worker pool stopped"),
        })?;
        let late = || {
            ApiError::new(
                ErrorCode::Timeout,
                format!("no answer within {} s", timeout.as_secs_f64()),
            )
        };
        match tokio::time::timeout(timeout, rx).await {
            Ok(Ok(r)) => r,
            // The job was dropped unrun at its deadline (the timer lost the race by a hair), or the
            // worker failed on it.
            Ok(Err(_)) if std::time::Instant::now() >= deadline => Err(late()),
            Ok(Err(_)) => Err(ApiError::new(
                ErrorCode::Internal,
                "worker failed on this request",
            )),
            Err(_) => Err(late()),
        }
    }
}
