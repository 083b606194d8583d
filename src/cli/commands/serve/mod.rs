//! `workcell serve`: the HTTP service (and the cell's Modbus server) until Ctrl-C. The flags are
//! checked in one place, [`validate::validate`], before anything starts.

mod validate;

use crate::api::Error;
use crate::cli::Output;
use crate::error::ErrorCode;
use serde_json::json;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

/// `workcell serve`'s flags, as parsed ([`validate::validate`] checks them).
#[derive(clap::Args)]
pub(crate) struct ServeArgs {
    /// Cell configuration (loaded and validated before the port opens).
    #[arg(long, default_value = "calibration/cells/demo.toml")]
    cell: PathBuf,
    #[arg(long, default_value = "127.0.0.1:8080")]
    bind: String,
    /// CPU workers (default: one per core).
    #[arg(long)]
    workers: Option<usize>,
    /// Requests that may wait for a worker before the service answers 503.
    #[arg(long)]
    queue: Option<usize>,
    /// Largest accepted request body, MiB.
    #[arg(long, default_value_t = 32)]
    body_limit_mib: usize,
    /// Per-request time limit, seconds.
    #[arg(long, default_value_t = 10.0)]
    timeout_s: f64,
    /// Open connections at most (beyond it a new one closes the longest-idle one, or is closed at
    /// once when all are busy).
    #[arg(long, default_value_t = 256)]
    max_connections: usize,
    /// Open connections from one client address at most.
    #[arg(long, default_value_t = 64)]
    max_connections_per_client: usize,
    /// A host name this service answers to besides IP addresses and localhost (repeatable): bound
    /// to loopback, another `Host` is refused (DNS rebinding); a POST from a browser page is taken
    /// only from this service's own origin or one of these names.
    #[arg(long = "allow-host")]
    allow_hosts: Vec<String>,
    /// Seconds a client has to send a request's headers before its connection is closed.
    #[arg(long, default_value_t = 10.0)]
    header_timeout_s: f64,
    /// Seconds a request body may send nothing before it is abandoned (408 BODY_TIMEOUT).
    #[arg(long, default_value_t = 10.0)]
    body_timeout_s: f64,
    /// MiB of request bodies all requests in progress may hold together (503 OVERLOADED beyond).
    #[arg(long, default_value_t = 256)]
    max_inflight_body_mib: usize,
    /// Accept `write: true` calibrations when no WORKCELL_TOKEN is set (off: such writes are 403).
    #[arg(long)]
    allow_unauthenticated_writes: bool,
    /// Watch the cell's files: every this many seconds their hashes are compared and, on a change,
    /// the cell is reloaded (a broken file is logged and the running cell kept). 0: off.
    #[arg(long, default_value_t = 0.0)]
    watch_s: f64,
    /// Milliseconds a PLC pick (`/v1/plc/pick`) may take, frame wait included (1–9999; `st` TIMEOUT
    /// beyond).
    #[arg(long, default_value_t = 5000)]
    plc_timeout_ms: u64,
    /// Seconds a PLC answer is replayed to the same request (a retry: same camera, seq, target,
    /// joints); after that the seq starts a new pick, and within it the same seq with another
    /// request is refused SEQ_REUSED (1–86400).
    #[arg(long, default_value_t = 60.0)]
    plc_replay_s: f64,
    /// Save every image pick (image, request, answer) into this folder as a set `workcell batch`
    /// replays; never blocks or fails a request.
    #[arg(long)]
    record: Option<PathBuf>,
    /// The recording folder's size at most, MiB (oldest records deleted first).
    #[arg(long, default_value_t = 1024)]
    record_max_mib: u64,
    /// Journal every pick answer (HTTP, PLC, Modbus) in this SQLite file (created and migrated;
    /// WAL; `--journal` alone: `STEM.journal.sqlite` beside the cell file), or in the plant's
    /// PostgreSQL database (`postgres://user:password@host:port/dbname`; schema `workcell` created
    /// and migrated); a PLC's repeated seq after a restart answers from it. Writes never fail a pick.
    #[arg(long, num_args = 0..=1)]
    journal: Option<Option<PathBuf>>,
    /// This cell's name in the journal (default: the cell file's name without `.toml`); cells that
    /// share one database need names of their own.
    #[arg(long)]
    cell_name: Option<String>,
    /// Journal rows older than this are deleted (days).
    #[arg(long, default_value_t = 90.0)]
    journal_max_age_days: f64,
    /// Journal rows at most (oldest deleted first).
    #[arg(long, default_value_t = 1_000_000)]
    journal_max_rows: u64,
    /// The journal file's size at most, MiB (0: no limit); beyond, writes fail (a warning in
    /// `/readyz`), picks do not.
    #[arg(long, default_value_t = 0)]
    journal_max_mib: u64,
}

pub(crate) fn exec(a: ServeArgs) -> Result<Output, Error> {
    let validate::ServeInputs {
        addr,
        cell,
        settings,
        watch,
    } = validate::validate(&a)?;
    for w in &settings.warnings {
        eprintln!("workcell: WARNING: {w}");
    }
    let state = crate::http::AppState::new(cell, settings)?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|e| Error::new(ErrorCode::Internal, e.to_string()))?;
    rt.block_on(serve(addr, state, watch))?;
    Output::answered(&json!({"status": "stopped"}))
}

/// Binds the port (and the cell's Modbus port), then serves until the service stops.
async fn serve(addr: SocketAddr, state: crate::http::AppState, watch: Option<Duration>) -> Result<(), Error> {
    let listener = tokio::net::TcpListener::bind(addr)
        .await
        .map_err(|e| Error::new(ErrorCode::BadArgument, format!("cannot bind {addr}: {e}")))?;
    eprintln!("workcell listening on http://{addr}");
    if let Some(m) = state.cell().modbus.clone() {
        let l = tokio::net::TcpListener::bind(m.bind).await.map_err(|e| {
            Error::new(
                ErrorCode::BadArgument,
                format!("cannot bind modbus {}: {e}", m.bind),
            )
        })?;
        eprintln!("workcell modbus tcp on {} (unit {})", m.bind, m.unit_id);
        tokio::spawn(crate::modbus::serve(l, state.service().clone()));
    }
    if let Some(period) = watch {
        tokio::spawn(crate::http::watch(state.clone(), period));
    }
    crate::http::serve(listener, state)
        .await
        .map_err(|e| Error::new(ErrorCode::Internal, e.to_string()))
}
