//! The pick journal (issue 22): every pick answer — HTTP, the PLC route, Modbus, batch replays — one
//! row, in an embedded SQLite file (bundled SQLite, WAL mode; [`sqlite`]) or in a PostgreSQL database
//! that every cell of a plant shares (`--journal postgres://…`; [`postgres`]), each row naming its cell.
//!
//! Writes go through a bounded queue to one writer thread, off the request path: a full queue or a
//! failing disk or database drops the row, counts it and shows as a warning in `/readyz`, never fails
//! a pick. The writer commits what the queue holds together (at most [`BATCH`] rows a transaction),
//! so a database round trip is paid once per burst, not per row. The one row that waits is a PLC
//! answer, which must survive a restart before it is sent (a PLC that retries its `seq` after the
//! service restarted gets the stored bytes, not a second motion): it waits for its commit, bounded
//! by [`SYNC_WAIT`]. Reads (a PLC retry's lookup, `GET /v1/journal`, exports) run on a reader thread
//! of their own behind a queue of [`READ_QUEUE`], each bounded by [`READ_WAIT`].
//!
//! Schema: versioned migrations per backend, applied in order at open (PostgreSQL: under an advisory
//! lock, so cells starting together migrate once), the version in `meta.schema_version`; a store
//! newer than this service is refused. Retention: this cell's rows older than `max_age_days` and
//! beyond `max_rows` (oldest first) are deleted every [`PRUNE_EVERY`] writes and at open.

pub mod postgres;
pub mod sqlite;
mod time;

use time::now_ms;
pub use time::parse_time_ms;

use crate::error::ErrorCode;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// Rows waiting for the writer at most; beyond, a row is dropped (and counted).
pub const QUEUE: usize = 4096;
/// Rows one transaction commits at most.
pub const BATCH: usize = 256;
/// How long a PLC answer waits for its row's commit.
pub const SYNC_WAIT: Duration = Duration::from_secs(2);
/// Reads waiting for the reader thread at most; beyond, a read fails at once ("busy").
pub const READ_QUEUE: usize = 16;
/// How long a read waits for its answer.
pub const READ_WAIT: Duration = Duration::from_secs(2);
/// Writes between retention passes.
pub const PRUNE_EVERY: u64 = 1000;
/// Rows one query returns at most.
pub const MAX_LIMIT: usize = 1000;

/// The fingerprint the journal keeps of an image: CRC-32 (IEEE, as zlib's `crc32`) of its bytes, hex.
pub fn image_hash(bytes: &[u8]) -> String {
    format!("{:08x}", crc32fast::hash(bytes))
}

/// `serve --journal` alone (no path) is the file `STEM.journal.sqlite` beside the cell file; a path
/// or URL is itself.
pub fn beside_cell(journal: Option<&Path>, cell_file: &Path) -> PathBuf {
    match journal {
        Some(j) => j.to_path_buf(),
        None => cell_file.with_file_name(format!("{}.journal.sqlite", cell_name(cell_file, None))),
    }
}

/// A cell's name in the journal: `given`, else the cell file's name without its extension.
pub fn cell_name(cell_file: &Path, given: Option<&str>) -> String {
    given
        .map(str::to_string)
        .or_else(|| cell_file.file_stem().map(|n| n.to_string_lossy().into_owned()))
        .unwrap_or_else(|| "cell".into())
}

/// Where the journal lives: `serve --journal PATH` (a SQLite file) or `--journal postgres://…`.
#[derive(Debug, Clone, PartialEq)]
pub enum Location {
    File(PathBuf),
    /// A libpq-style URL (`postgres://user:password@host:port/dbname?…`).
    Postgres(String),
}

impl Location {
    /// A `postgres://` or `postgresql://` URL is a database, anything else a file.
    pub fn of(arg: &Path) -> Location {
        match arg.to_str() {
            Some(s) if s.starts_with("postgres://") || s.starts_with("postgresql://") => {
                Location::Postgres(s.to_string())
            }
            _ => Location::File(arg.to_path_buf()),
        }
    }

    /// For messages: the file's path, or the URL without its password.
    pub fn display(&self) -> String {
        match self {
            Location::File(p) => p.display().to_string(),
            Location::Postgres(url) => postgres::redact(url),
        }
    }

    /// The journal here cannot be opened, for `reason`.
    fn error(&self, reason: impl std::fmt::Display) -> JournalError {
        JournalError::Open {
            path: self.display(),
            reason: reason.to_string(),
        }
    }
}

/// Retention limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Retention {
    pub max_age_days: f64,
    /// This cell's rows at most.
    pub max_rows: u64,
    /// The file's size at most (MiB; SQLite's `max_page_count`): beyond it a write fails like on a
    /// full disk — counted, a warning, never a failed pick. 0: no limit. SQLite only: a PostgreSQL
    /// database's size is its administrator's (a tablespace on a volume of its own).
    pub max_mib: u64,
}

impl Default for Retention {
    fn default() -> Self {
        Retention {
            max_age_days: 90.0,
            max_rows: 1_000_000,
            max_mib: 0,
        }
    }
}

/// One journaled answer.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Record {
    pub time_ms: i64,
    /// `pick`, `plc`, `modbus` or `batch`.
    pub route: String,
    pub seq: Option<u64>,
    pub camera: Option<String>,
    pub frame_id: Option<u64>,
    pub image_hash: Option<String>,
    /// The image itself (only when the service records images).
    #[serde(skip)]
    pub image: Option<Vec<u8>>,
    /// The request's parameters as JSON.
    pub request: String,
    pub config_hash: String,
    /// Every cell file's hash as JSON ([[name, hash], …]).
    pub config_files: String,
    pub status: String,
    pub target: Option<String>,
    pub position_sigma_m: Option<f64>,
    pub total_ms: Option<f64>,
    /// The answer as it was sent (JSON, or the PLC's flat text).
    pub answer: String,
}

impl Record {
    /// A row of `route` stamped now, with the answer as sent, its status, the plan's config hash and
    /// every cell file's hash; the optional columns empty (set them with struct update or
    /// [`Record::with_image`]).
    pub fn new(
        route: &str,
        status: &str,
        answer: String,
        config_hash: &str,
        hashes: &[(String, String)],
        request: String,
    ) -> Record {
        Record {
            time_ms: now_ms(),
            route: route.into(),
            seq: None,
            camera: None,
            frame_id: None,
            image_hash: None,
            image: None,
            request,
            config_hash: config_hash.into(),
            config_files: serde_json::to_string(hashes).unwrap_or_default(),
            status: status.into(),
            target: None,
            position_sigma_m: None,
            total_ms: None,
            answer,
        }
    }

    /// The image's hash, and the image itself when `keep` (the service records images).
    pub fn with_image(mut self, bytes: &[u8], keep: bool) -> Record {
        self.image_hash = Some(image_hash(bytes));
        self.image = keep.then(|| bytes.to_vec());
        self
    }
}

/// A row read back.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Row {
    pub id: i64,
    pub cell: String,
    #[serde(flatten)]
    pub record: Record,
    pub has_image: bool,
}

/// Why the journal cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum JournalError {
    #[error("journal {path}: {reason}")]
    Open { path: String, reason: String },
    #[error("journal query: {0}")]
    Query(String),
    #[error("journal schema version {found} is newer than this service's {known}")]
    TooNew { found: usize, known: usize },
}

impl JournalError {
    pub fn code(&self) -> ErrorCode {
        match self {
            JournalError::Open { .. } | JournalError::TooNew { .. } => ErrorCode::BadConfig,
            JournalError::Query(_) => ErrorCode::JournalDown,
        }
    }
}

/// Counters for `/readyz` and `/metrics`.
#[derive(Debug, Default)]
pub struct Health {
    pub written: AtomicU64,
    pub dropped: AtomicU64,
    pub failed: AtomicU64,
    pub last_error: Mutex<Option<String>>,
}

impl Health {
    fn error(&self, e: String) {
        *self.last_error.lock().unwrap_or_else(|p| p.into_inner()) = Some(e);
    }
}

/// What a query asks for.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Query {
    /// Rows at or after this time (unix ms).
    pub since_ms: Option<i64>,
    /// Rows before this time (unix ms).
    pub until_ms: Option<i64>,
    pub status: Option<String>,
    pub route: Option<String>,
    /// Rows of this cell only (else every cell's).
    pub cell: Option<String>,
    /// Rows after this row id (paging).
    pub after_id: Option<i64>,
    /// At most this many rows (oldest first); at most [`MAX_LIMIT`].
    pub limit: usize,
}

/// A journal backend: one connection, used from one thread at a time. SQL text is shared by the
/// backends ([`sql`]): `$n` parameters (SQLite reads them as `?n`), `{t}` the answers table.
pub trait Store: Send {
    /// Commits `rows` of `cell` in one transaction.
    fn insert(&mut self, cell: &str, rows: &[&Record]) -> Result<(), String>;
    /// Deletes `cell`'s rows beyond the retention limits.
    fn prune(&mut self, cell: &str, r: &Retention) -> Result<(), String>;
    /// The cell's last `recent` PLC answers (route `plc` or `modbus`), newest first.
    fn plc_recent(&mut self, cell: &str, recent: usize) -> Result<Vec<PlcAnswer>, String>;
    fn query(&mut self, q: &Query) -> Result<Vec<Row>, String>;
    fn image(&mut self, id: i64) -> Result<Option<Vec<u8>>, String>;
    /// Rows in the store (every cell).
    fn count(&mut self) -> Result<u64, String>;
    /// The service is stopping: the last word to the store (a checkpoint).
    fn close(&mut self) {}
}

/// A journaled PLC answer: its seq, when (ms since the Unix epoch), the request as journaled (JSON)
/// and the flat answer.
#[derive(Debug, Clone, PartialEq)]
pub struct PlcAnswer {
    pub seq: u64,
    pub time_ms: i64,
    pub request: String,
    pub answer: String,
}

/// The statements both backends run.
pub mod sql {
    pub const INSERT: &str = "INSERT INTO {t} (cell, time_ms, route, seq, camera, frame_id, image_hash,
             image, request, config_hash, config_files, status, target, position_sigma_m, total_ms, answer)
         VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12, $13, $14, $15, $16)";
    pub const PRUNE_AGE: &str = "DELETE FROM {t} WHERE cell = $1 AND time_ms < $2";
    /// Keeps the newest `$2` rows of the cell.
    pub const PRUNE_ROWS: &str = "DELETE FROM {t} WHERE cell = $1 AND id <=
         (SELECT id FROM {t} WHERE cell = $1 ORDER BY id DESC LIMIT 1 OFFSET $2)";
    pub const PLC_RECENT: &str = "SELECT seq, time_ms, request, answer FROM {t}
         WHERE cell = $1 AND route IN ('plc', 'modbus') AND seq IS NOT NULL ORDER BY id DESC LIMIT $2";
    /// Columns in [`super::Row`]'s order (`row_of!`).
    pub const QUERY: &str = "SELECT id, cell, time_ms, route, seq, camera, frame_id, image_hash,
             request, config_hash, config_files, status, target, position_sigma_m, total_ms, answer,
             image IS NOT NULL
         FROM {t} WHERE time_ms >= $1 AND time_ms < $2
           AND (CAST($3 AS TEXT) IS NULL OR status = $3) AND (CAST($4 AS TEXT) IS NULL OR route = $4)
           AND (CAST($5 AS TEXT) IS NULL OR cell = $5) AND id > $6
         ORDER BY id LIMIT $7";
    pub const IMAGE: &str = "SELECT image FROM {t} WHERE id = $1";
    pub const COUNT: &str = "SELECT COUNT(*) FROM {t}";
}

/// A [`Row`] from a result row of [`sql::QUERY`]; `$get` is the backend's fallible getter.
macro_rules! row_of {
    ($r:expr, $get:ident) => {
        $crate::journal::Row {
            id: $r.$get(0)?,
            cell: $r.$get(1)?,
            record: $crate::journal::Record {
                time_ms: $r.$get(2)?,
                route: $r.$get(3)?,
                seq: $r.$get::<_, Option<i64>>(4)?.map(|v| v as u64),
                camera: $r.$get(5)?,
                frame_id: $r.$get::<_, Option<i64>>(6)?.map(|v| v as u64),
                image_hash: $r.$get(7)?,
                image: None,
                request: $r.$get(8)?,
                config_hash: $r.$get(9)?,
                config_files: $r.$get(10)?,
                status: $r.$get(11)?,
                target: $r.$get(12)?,
                position_sigma_m: $r.$get(13)?,
                total_ms: $r.$get(14)?,
                answer: $r.$get(15)?,
            },
            has_image: $r.$get(16)?,
        }
    };
}
pub(crate) use row_of;

/// The parameters of [`sql::QUERY`] from `q`, in order.
fn query_params(q: &Query) -> (i64, i64, i64, i64) {
    (
        q.since_ms.unwrap_or(i64::MIN),
        q.until_ms.unwrap_or(i64::MAX),
        q.after_id.unwrap_or(0),
        q.limit.min(MAX_LIMIT) as i64,
    )
}

/// The oldest time retention keeps (unix ms).
fn cutoff_ms(r: &Retention) -> i64 {
    now_ms() - (r.max_age_days * 86_400_000.0) as i64
}

/// Builds a row on the writer thread (hashing the image and serialising the answer are then off
/// the request path).
pub type Build = Box<dyn FnOnce() -> Record + Send>;

/// Where a synchronous write hears of its commit.
type Ack = SyncSender<Result<(), String>>;

enum Job {
    Write(Box<Record>, Option<Ack>),
    Build(Build),
}

/// The writer's nice value: it takes what the picks leave of the CPU (under contention about 1.5 %
/// of a core, ~150 rows a second at the demo's row size — more than a cell picks).
const WRITER_NICE: i32 = 19;

fn writer(
    mut store: Box<dyn Store>,
    cell: String,
    retention: Retention,
    rx: Receiver<Job>,
    health: Arc<Health>,
) {
    // SAFETY: gettid and setpriority take and return plain integers and touch no memory of ours;
    // on Linux PRIO_PROCESS with a thread id sets that thread's nice value only. A failure leaves
    // the thread at the normal priority, which is only slower for the picks, not wrong.
    unsafe {
        let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
        libc::setpriority(libc::PRIO_PROCESS, tid, WRITER_NICE);
    }
    let mut since_prune = 0u64;
    while let Ok(first) = rx.recv() {
        // What the queue holds now, committed together.
        let mut jobs = vec![first];
        while jobs.len() < BATCH {
            match rx.try_recv() {
                Ok(j) => jobs.push(j),
                Err(_) => break,
            }
        }
        let rows: Vec<(Record, Option<Ack>)> = jobs
            .into_iter()
            .map(|j| match j {
                Job::Write(r, ack) => (*r, ack),
                Job::Build(f) => (f(), None),
            })
            .collect();
        let all: Vec<&Record> = rows.iter().map(|(r, _)| r).collect();
        let results: Vec<Result<(), String>> = match store.insert(&cell, &all) {
            Ok(()) => vec![Ok(()); rows.len()],
            // One bad row must not cost the others: each on its own.
            Err(e) if rows.len() == 1 => vec![Err(e)],
            Err(_) => rows.iter().map(|(r, _)| store.insert(&cell, &[r])).collect(),
        };
        for ((_, ack), res) in rows.into_iter().zip(results) {
            match &res {
                Ok(()) => {
                    health.written.fetch_add(1, Ordering::Relaxed);
                    since_prune += 1;
                }
                Err(e) => {
                    health.failed.fetch_add(1, Ordering::Relaxed);
                    health.error(e.clone());
                }
            }
            if let Some(a) = ack {
                let _ = a.try_send(res);
            }
        }
        if since_prune >= PRUNE_EVERY {
            since_prune = 0;
            if let Err(e) = store.prune(&cell, &retention) {
                health.error(format!("retention: {e}"));
            }
        }
    }
    // The queue closed: the service is stopping.
    store.close();
}

type Read = Box<dyn FnOnce(&mut dyn Store) + Send>;

fn reader(mut store: Box<dyn Store>, rx: Receiver<Read>) {
    while let Ok(f) = rx.recv() {
        f(store.as_mut());
    }
}

/// The journal: a writer thread behind a bounded queue, and a reader thread.
pub struct Journal {
    tx: SyncSender<Job>,
    writer: Option<std::thread::JoinHandle<()>>,
    reads: SyncSender<Read>,
    cell: String,
    location: Location,
    pub health: Arc<Health>,
    /// The SQLite file's identity (device, inode) when it was opened: a file deleted or replaced
    /// under the running service is noticed by comparing it with the path's.
    file_id: Option<(u64, u64)>,
}

/// The (device, inode) of the file at `p`, if there is one.
fn file_id(p: &Path) -> Option<(u64, u64)> {
    use std::os::unix::fs::MetadataExt;
    std::fs::metadata(p).ok().map(|m| (m.dev(), m.ino()))
}

/// A thread that makes its store (connecting, migrating: a database client must not be made on
/// an async runtime's thread) and then runs `run` with it; returns once the store is made.
fn start(
    name: &str,
    loc: &Location,
    make: impl FnOnce() -> Result<Box<dyn Store>, JournalError> + Send + 'static,
    run: impl FnOnce(Box<dyn Store>) + Send + 'static,
) -> Result<std::thread::JoinHandle<()>, JournalError> {
    let (otx, orx) = sync_channel(1);
    let h = std::thread::Builder::new()
        .name(name.into())
        .spawn(move || match make() {
            Ok(s) => {
                let _ = otx.send(Ok(()));
                run(s)
            }
            Err(e) => {
                let _ = otx.send(Err(e));
            }
        })
        .map_err(|e| loc.error(e))?;
    orx.recv()
        .map_err(|_| loc.error(format!("the {name} thread ended")))??;
    Ok(h)
}

/// Makes the writer's store: created or migrated, the size limit set, pruned once.
fn make_writer(loc: &Location, cell: &str, retention: &Retention) -> Result<Box<dyn Store>, JournalError> {
    let mut w: Box<dyn Store> = match loc {
        Location::File(p) => Box::new(sqlite::Sqlite::open_writer(p, retention)?),
        Location::Postgres(url) => {
            if retention.max_mib > 0 {
                return Err(loc.error(
                    "a size limit (--journal-max-mib) is for a SQLite file; a PostgreSQL \
                     database's size is its administrator's",
                ));
            }
            Box::new(postgres::Pg::open(url, cell, true)?)
        }
    };
    w.prune(cell, retention)
        .map_err(|e| loc.error(format!("retention: {e}")))?;
    Ok(w)
}

/// Makes a reader's store (the schema must be there).
fn make_reader(loc: &Location, cell: &str) -> Result<Box<dyn Store>, JournalError> {
    Ok(match loc {
        Location::File(p) => {
            if !p.is_file() {
                return Err(loc.error("no such file"));
            }
            Box::new(sqlite::Sqlite::open(p)?)
        }
        Location::Postgres(url) => Box::new(postgres::Pg::open(url, cell, false)?),
    })
}

impl Journal {
    /// Opens (creating and migrating) the journal at `at` — a file path or a `postgres://` URL —
    /// for the cell named `cell`.
    pub fn open(at: &Path, cell: &str, retention: Retention) -> Result<Journal, JournalError> {
        let location = Location::of(at);
        let (tx, rx) = sync_channel(QUEUE);
        let health = Arc::new(Health::default());
        let (h, name, loc) = (health.clone(), cell.to_string(), location.clone());
        let handle = start(
            "journal",
            &location,
            move || make_writer(&loc, &name, &retention),
            {
                let name = cell.to_string();
                move |w| writer(w, name, retention, rx, h)
            },
        )?;
        let (reads, rrx) = sync_channel(READ_QUEUE);
        let (loc, name) = (location.clone(), cell.to_string());
        start(
            "journal-read",
            &location,
            move || make_reader(&loc, &name),
            move |r| reader(r, rrx),
        )?;
        let file_id = match &location {
            Location::File(p) => file_id(p),
            Location::Postgres(_) => None,
        };
        Ok(Journal {
            tx,
            writer: Some(handle),
            reads,
            cell: cell.into(),
            location,
            health,
            file_id,
        })
    }

    /// Opens an existing journal for reading only (no migration, no retention pass, no writer):
    /// for exports. Rows submitted to it are dropped.
    pub fn open_read(at: &Path) -> Result<Journal, JournalError> {
        let location = Location::of(at);
        let (tx, _) = sync_channel(1);
        let (reads, rrx) = sync_channel(READ_QUEUE);
        let loc = location.clone();
        start(
            "journal-read",
            &location,
            move || make_reader(&loc, "export"),
            move |r| reader(r, rrx),
        )?;
        Ok(Journal {
            tx,
            writer: None,
            reads,
            cell: String::new(),
            location,
            health: Arc::new(Health::default()),
            file_id: None,
        })
    }

    /// Stops taking rows and waits until every queued row is written (a command-line run that
    /// ends); the counters stay readable through the returned health.
    pub fn close(self) -> Arc<Health> {
        let Journal {
            tx, writer, health, ..
        } = self;
        drop(tx);
        if let Some(w) = writer {
            let _ = w.join();
        }
        health
    }

    /// Where the journal is.
    pub fn location(&self) -> &Location {
        &self.location
    }

    /// The cell name this journal writes its rows under.
    pub fn cell(&self) -> &str {
        &self.cell
    }

    /// Queues a row built on the writer thread by `build`; a full queue drops it (counted).
    pub fn submit_with(&self, build: impl FnOnce() -> Record + Send + 'static) {
        if self.tx.try_send(Job::Build(Box::new(build))).is_err() {
            self.health.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Queues a row and waits (at most [`SYNC_WAIT`]) for its commit. Blocking: call it off the
    /// async runtime.
    pub fn write_sync(&self, r: Record) -> Result<(), String> {
        let (atx, arx) = sync_channel(1);
        if self.tx.try_send(Job::Write(Box::new(r), Some(atx))).is_err() {
            self.health.dropped.fetch_add(1, Ordering::Relaxed);
            return Err("the journal queue is full".into());
        }
        arx.recv_timeout(SYNC_WAIT)
            .map_err(|_| "the journal did not commit in time".to_string())?
    }

    /// Runs `f` on the reader thread and waits for it, at most [`READ_WAIT`].
    fn read<T: Send + 'static>(
        &self,
        f: impl FnOnce(&mut dyn Store) -> Result<T, String> + Send + 'static,
    ) -> Result<T, JournalError> {
        let (atx, arx) = sync_channel(1);
        self.reads
            .try_send(Box::new(move |s: &mut dyn Store| {
                let _ = atx.send(f(s));
            }))
            .map_err(|_| JournalError::Query("busy: too many reads waiting".into()))?;
        arx.recv_timeout(READ_WAIT)
            .map_err(|_| JournalError::Query(format!("no answer in {} s", READ_WAIT.as_secs())))?
            .map_err(JournalError::Query)
    }

    /// The cell's last `recent` PLC answers, newest first — what the service kept in memory before
    /// a restart, read once when it starts. Older ones are not answers to a retry: PLCs reuse their
    /// seq numbers (a 16-bit Modbus counter wraps), and a reused seq must start a new pick.
    pub fn plc_recent(&self, recent: usize) -> Result<Vec<PlcAnswer>, JournalError> {
        let cell = self.cell.clone();
        self.read(move |s| s.plc_recent(&cell, recent))
    }

    /// Rows matching `q` (every cell's unless `q.cell`), oldest first.
    pub fn query(&self, q: &Query) -> Result<Vec<Row>, JournalError> {
        let q = q.clone();
        self.read(move |s| s.query(&q))
    }

    /// The image of a row, when it was recorded.
    pub fn image(&self, id: i64) -> Result<Option<Vec<u8>>, JournalError> {
        self.read(move |s| s.image(id))
    }

    /// Rows in the store (every cell).
    pub fn count(&self) -> Result<u64, JournalError> {
        self.read(|s| s.count())
    }

    /// Whether the journal file was deleted or replaced since it was opened (rows then go to a file
    /// no one can read; a retry after a restart cannot be answered from them).
    pub fn file_replaced(&self) -> bool {
        match &self.location {
            Location::File(p) => self.file_id.is_some() && file_id(p) != self.file_id,
            Location::Postgres(_) => false,
        }
    }

    /// A warning for `/readyz` when the file was deleted or replaced, or rows were dropped or
    /// failed, else None.
    pub fn warning(&self) -> Option<String> {
        if let (true, Location::File(p)) = (self.file_replaced(), &self.location) {
            return Some(format!(
                "journal {}: the file was deleted or replaced under the running service; its rows are lost to readers and to retries after a restart: restart serve",
                p.display()
            ));
        }
        let (d, f) = (
            self.health.dropped.load(Ordering::Relaxed),
            self.health.failed.load(Ordering::Relaxed),
        );
        if d == 0 && f == 0 {
            return None;
        }
        let last = self
            .health
            .last_error
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone();
        Some(format!(
            "journal {}: {d} row(s) dropped (queue full), {f} failed to write{}",
            self.location.display(),
            last.map(|e| format!(" (last: {e})")).unwrap_or_default()
        ))
    }

    /// The current unix time in ms (the journal's clock).
    pub fn now_ms() -> i64 {
        now_ms()
    }
}
