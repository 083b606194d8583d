//! The service's settings (`workcell serve`'s flags, validated by the CLI).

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
