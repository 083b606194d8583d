//! The deadline of the request a thread is working on, set by the service pool's worker
//! around each job (the request's time limit from when it was queued) and checked by the long
//! stages at their natural boundaries — per view of a calibration, per blob of an analysis, between
//! the stages of a pick. A request whose client has already been told 504 `TIMEOUT` therefore stops
//! at the next boundary instead of keeping its worker; the longest uninterruptible step is one
//! OpenCV or AprilTag call on one image. Threads without a deadline (the CLI, tests) never stop.

use std::cell::Cell;
use std::time::Instant;

thread_local! {
    static DEADLINE: Cell<Option<Instant>> = const { Cell::new(None) };
}

/// The deadline passed (`TIMEOUT`, 504): where the work stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("the request's time limit ran out during {stage}; the work was stopped")]
pub struct Exceeded {
    pub stage: &'static str,
}

impl Exceeded {
    pub fn code(&self) -> crate::error::ErrorCode {
        crate::error::ErrorCode::Timeout
    }
}

/// Sets this thread's deadline until the guard is dropped.
pub fn start(deadline: Instant) -> Guard {
    DEADLINE.with(|d| d.set(Some(deadline)));
    Guard(())
}

/// Clears the deadline when dropped (also on unwind).
pub struct Guard(());

impl Drop for Guard {
    fn drop(&mut self) {
        DEADLINE.with(|d| d.set(None));
    }
}

/// Err when this thread's deadline has passed.
pub fn check(stage: &'static str) -> Result<(), Exceeded> {
    match DEADLINE.with(Cell::get) {
        Some(d) if Instant::now() >= d => Err(Exceeded { stage }),
        _ => Ok(()),
    }
}

/// This thread's deadline, for a helper thread that works on the same request
/// (`start(deadline)` there).
pub fn deadline() -> Option<Instant> {
    DEADLINE.with(Cell::get)
}

/// Whether this thread's deadline has passed.
pub fn exceeded() -> bool {
    check("").is_err()
}
