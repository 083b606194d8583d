//! The pick journal (issue 22): every pick answer — HTTP, the PLC route, Modbus, batch replays — one
//! row, in an embedded SQLite file (bundled SQLite, WAL mode).
//!
//! Writes go through a bounded queue to one writer thread, off the request path: a full queue or a
//! failing disk drops the row, counts it and shows as a warning in `/readyz`, never fails a pick.
//! The one exception is a PLC answer, which must survive a restart before it is sent (a PLC that
//! retries its `seq` after the service restarted gets the stored bytes, not a second motion): it
//! waits for its row's commit, bounded by [`SYNC_WAIT`]. WAL with `synchronous = NORMAL`: a commit
//! survives the process being killed; a power cut may lose the last transactions.
//!
//! Schema: versioned migrations ([`MIGRATIONS`]) applied in order at open, the version in
//! `meta.schema_version`. Retention: rows older than `max_age_days` and beyond `max_rows` (oldest
//! first) are deleted every [`PRUNE_EVERY`] writes and at open.

use crate::error::ErrorCode;
use rusqlite::{params, Connection, OptionalExtension};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// Rows waiting for the writer at most; beyond, a row is dropped (and counted).
pub const QUEUE: usize = 4096;
/// How long a PLC answer waits for its row's commit.
pub const SYNC_WAIT: Duration = Duration::from_secs(2);
/// Writes between retention passes.
pub const PRUNE_EVERY: u64 = 1000;
/// The fingerprint the journal keeps of an image: CRC-32 (IEEE, as zlib's `crc32`) of its bytes, hex.
pub fn image_hash(bytes: &[u8]) -> String {
    format!("{:08x}", crc32fast::hash(bytes))
}

/// Rows one query returns at most.
pub const MAX_LIMIT: usize = 1000;

/// The schema, one migration per version (index + 1).
pub const MIGRATIONS: &[&str] = &["CREATE TABLE answers (
        id INTEGER PRIMARY KEY,
        cell TEXT NOT NULL,
        time_ms INTEGER NOT NULL,
        route TEXT NOT NULL,
        seq INTEGER,
        camera TEXT,
        frame_id INTEGER,
        image_hash TEXT,
        image BLOB,
        request TEXT NOT NULL,
        config_hash TEXT NOT NULL,
        config_files TEXT NOT NULL,
        status TEXT NOT NULL,
        target TEXT,
        position_sigma_m REAL,
        total_ms REAL,
        answer TEXT NOT NULL
    );
    CREATE INDEX answers_time ON answers (time_ms);
    CREATE INDEX answers_seq ON answers (cell, route, seq);"];

/// Retention limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Retention {
    pub max_age_days: f64,
    pub max_rows: u64,
    /// The file's size at most (MiB; SQLite's `max_page_count`): beyond it a write fails like on a
    /// full disk — counted, a warning, never a failed pick. 0: no limit.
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
            JournalError::Query(_) => ErrorCode::Internal,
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

/// Builds a row on the writer thread (hashing the image and serialising the answer are then off
/// the request path).
pub type Build = Box<dyn FnOnce() -> Record + Send>;

enum Job {
    Write(Box<Record>, Option<SyncSender<Result<(), String>>>),
    Build(Build),
}

/// The journal: a writer thread behind a bounded queue, and a reader connection.
pub struct Journal {
    tx: SyncSender<Job>,
    writer: Option<std::thread::JoinHandle<()>>,
    reader: Mutex<Connection>,
    cell: String,
    path: PathBuf,
    pub health: Arc<Health>,
}

fn open_err(path: &Path, e: impl std::fmt::Display) -> JournalError {
    JournalError::Open {
        path: path.display().to_string(),
        reason: e.to_string(),
    }
}

fn connect(path: &Path) -> Result<Connection, JournalError> {
    let c = Connection::open(path).map_err(|e| open_err(path, e))?;
    c.busy_timeout(Duration::from_secs(2))
        .map_err(|e| open_err(path, e))?;
    c.pragma_update(None, "journal_mode", "WAL")
        .map_err(|e| open_err(path, e))?;
    c.pragma_update(None, "synchronous", "NORMAL")
        .map_err(|e| open_err(path, e))?;
    Ok(c)
}

/// Applies the migrations the file lacks; the version it ends at.
fn migrate(c: &mut Connection, path: &Path) -> Result<usize, JournalError> {
    c.execute_batch("CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)")
        .map_err(|e| open_err(path, e))?;
    let found: usize = c
        .query_row("SELECT value FROM meta WHERE key = 'schema_version'", [], |r| {
            r.get::<_, String>(0)
        })
        .optional()
        .map_err(|e| open_err(path, e))?
        .and_then(|v| v.parse().ok())
        .unwrap_or(0);
    if found > MIGRATIONS.len() {
        return Err(JournalError::TooNew {
            found,
            known: MIGRATIONS.len(),
        });
    }
    for (i, m) in MIGRATIONS.iter().enumerate().skip(found) {
        let tx = c.transaction().map_err(|e| open_err(path, e))?;
        tx.execute_batch(m).map_err(|e| open_err(path, e))?;
        tx.execute(
            "INSERT INTO meta (key, value) VALUES ('schema_version', ?1)
             ON CONFLICT(key) DO UPDATE SET value = excluded.value",
            params![(i + 1).to_string()],
        )
        .map_err(|e| open_err(path, e))?;
        tx.commit().map_err(|e| open_err(path, e))?;
    }
    Ok(MIGRATIONS.len())
}

fn now_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis() as i64)
        .unwrap_or(0)
}

fn prune(c: &Connection, r: &Retention) -> rusqlite::Result<()> {
    let cutoff = now_ms() - (r.max_age_days * 86_400_000.0) as i64;
    c.execute("DELETE FROM answers WHERE time_ms < ?1", params![cutoff])?;
    c.execute(
        "DELETE FROM answers WHERE id <= (SELECT MAX(id) FROM answers) - ?1",
        params![r.max_rows as i64],
    )?;
    Ok(())
}

fn insert(c: &Connection, cell: &str, r: &Record) -> rusqlite::Result<()> {
    c.execute(
        "INSERT INTO answers (cell, time_ms, route, seq, camera, frame_id, image_hash, image, request,
             config_hash, config_files, status, target, position_sigma_m, total_ms, answer)
         VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15, ?16)",
        params![
            cell,
            r.time_ms,
            r.route,
            r.seq.map(|s| s as i64),
            r.camera,
            r.frame_id.map(|s| s as i64),
            r.image_hash,
            r.image,
            r.request,
            r.config_hash,
            r.config_files,
            r.status,
            r.target,
            r.position_sigma_m,
            r.total_ms,
            r.answer
        ],
    )?;
    Ok(())
}

/// The writer's nice value: it takes what the picks leave of the CPU.
const WRITER_NICE: i32 = 10;

fn writer(c: Connection, cell: String, retention: Retention, rx: Receiver<Job>, health: Arc<Health>) {
    // SAFETY: gettid and setpriority take and return plain integers and touch no memory of ours;
    // on Linux PRIO_PROCESS with a thread id sets that thread's nice value only. A failure leaves
    // the thread at the normal priority, which is only slower for the picks, not wrong.
    unsafe {
        let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
        libc::setpriority(libc::PRIO_PROCESS, tid, WRITER_NICE);
    }
    let mut since_prune = 0u64;
    while let Ok(job) = rx.recv() {
        let (r, ack) = match job {
            Job::Write(r, ack) => (r, ack),
            Job::Build(f) => (Box::new(f()), None),
        };
        let res = insert(&c, &cell, &r).map_err(|e| e.to_string());
        match &res {
            Ok(()) => {
                health.written.fetch_add(1, Ordering::Relaxed);
                since_prune += 1;
            }
            Err(e) => {
                health.failed.fetch_add(1, Ordering::Relaxed);
                *health.last_error.lock().unwrap_or_else(|p| p.into_inner()) = Some(e.clone());
            }
        }
        if let Some(a) = ack {
            let _ = a.try_send(res);
        }
        if since_prune >= PRUNE_EVERY {
            since_prune = 0;
            if let Err(e) = prune(&c, &retention) {
                *health.last_error.lock().unwrap_or_else(|p| p.into_inner()) =
                    Some(format!("retention: {e}"));
            }
        }
    }
    // The queue closed: the service is stopping; checkpoint what is written.
    let _ = c.execute_batch("PRAGMA wal_checkpoint(PASSIVE)");
}

fn row_of(r: &rusqlite::Row<'_>) -> rusqlite::Result<Row> {
    Ok(Row {
        id: r.get(0)?,
        cell: r.get(1)?,
        record: Record {
            time_ms: r.get(2)?,
            route: r.get(3)?,
            seq: r.get::<_, Option<i64>>(4)?.map(|v| v as u64),
            camera: r.get(5)?,
            frame_id: r.get::<_, Option<i64>>(6)?.map(|v| v as u64),
            image_hash: r.get(7)?,
            image: None,
            request: r.get(8)?,
            config_hash: r.get(9)?,
            config_files: r.get(10)?,
            status: r.get(11)?,
            target: r.get(12)?,
            position_sigma_m: r.get(13)?,
            total_ms: r.get(14)?,
            answer: r.get(15)?,
        },
        has_image: r.get(16)?,
    })
}

const COLUMNS: &str = "id, cell, time_ms, route, seq, camera, frame_id, image_hash, request, config_hash,
     config_files, status, target, position_sigma_m, total_ms, answer, image IS NOT NULL";

/// What a query asks for.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Query {
    /// Rows at or after this time (unix ms).
    pub since_ms: Option<i64>,
    /// Rows before this time (unix ms).
    pub until_ms: Option<i64>,
    pub status: Option<String>,
    pub route: Option<String>,
    /// Rows after this row id (paging).
    pub after_id: Option<i64>,
    /// At most this many rows (oldest first); at most [`MAX_LIMIT`].
    pub limit: usize,
}

impl Journal {
    /// Opens (creating and migrating) the journal at `path` for the cell named `cell`.
    pub fn open(path: &Path, cell: &str, retention: Retention) -> Result<Journal, JournalError> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| open_err(path, e))?;
        }
        let mut w = connect(path)?;
        migrate(&mut w, path)?;
        if retention.max_mib > 0 {
            let page: i64 = w
                .query_row("PRAGMA page_size", [], |r| r.get(0))
                .map_err(|e| open_err(path, e))?;
            let pages = (retention.max_mib as i64).saturating_mul(1 << 20) / page.max(512);
            w.query_row(&format!("PRAGMA max_page_count = {}", pages.max(1)), [], |_| {
                Ok(())
            })
            .map_err(|e| open_err(path, e))?;
        }
        prune(&w, &retention).map_err(|e| open_err(path, e))?;
        let reader = connect(path)?;
        let (tx, rx) = sync_channel(QUEUE);
        let health = Arc::new(Health::default());
        let (h, name) = (health.clone(), cell.to_string());
        let handle = std::thread::Builder::new()
            .name("journal".into())
            .spawn(move || writer(w, name, retention, rx, h))
            .map_err(|e| open_err(path, e))?;
        Ok(Journal {
            tx,
            writer: Some(handle),
            reader: Mutex::new(reader),
            cell: cell.into(),
            path: path.into(),
            health,
        })
    }

    /// Opens an existing journal for reading only (no migration, no retention pass, no writer):
    /// for exports. Rows submitted to it are dropped.
    pub fn open_read(path: &Path) -> Result<Journal, JournalError> {
        if !path.is_file() {
            return Err(open_err(path, "no such file"));
        }
        let reader = connect(path)?;
        let (tx, _) = sync_channel(1);
        Ok(Journal {
            tx,
            writer: None,
            reader: Mutex::new(reader),
            cell: String::new(),
            path: path.into(),
            health: Arc::new(Health::default()),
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

    pub fn path(&self) -> &Path {
        &self.path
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

    /// The stored answer of a PLC `seq` (route `plc` or `modbus`) of this cell, when it is among
    /// the last `recent` PLC answers — what the service kept in memory before a restart. Older ones
    /// are not answers to a retry: PLCs reuse their seq numbers (a 16-bit Modbus counter wraps),
    /// and a reused seq must start a new pick.
    pub fn plc_answer(&self, seq: u64, recent: usize) -> Result<Option<String>, JournalError> {
        let c = self.reader.lock().unwrap_or_else(|p| p.into_inner());
        c.query_row(
            "SELECT answer FROM (SELECT id, seq, answer FROM answers
                 WHERE cell = ?1 AND route IN ('plc', 'modbus') ORDER BY id DESC LIMIT ?3)
             WHERE seq = ?2 ORDER BY id DESC LIMIT 1",
            params![self.cell, seq as i64, recent as i64],
            |r| r.get(0),
        )
        .optional()
        .map_err(|e| JournalError::Query(e.to_string()))
    }

    /// Rows of every cell in this file matching `q`, oldest first.
    pub fn query(&self, q: &Query) -> Result<Vec<Row>, JournalError> {
        let c = self.reader.lock().unwrap_or_else(|p| p.into_inner());
        let sql = format!(
            "SELECT {COLUMNS} FROM answers WHERE time_ms >= ?1 AND time_ms < ?2
               AND (?3 IS NULL OR status = ?3) AND (?4 IS NULL OR route = ?4) AND id > ?6
             ORDER BY id LIMIT ?5"
        );
        let mut st = c
            .prepare_cached(&sql)
            .map_err(|e| JournalError::Query(e.to_string()))?;
        let rows = st
            .query_map(
                params![
                    q.since_ms.unwrap_or(i64::MIN),
                    q.until_ms.unwrap_or(i64::MAX),
                    q.status,
                    q.route,
                    q.limit.min(MAX_LIMIT) as i64,
                    q.after_id.unwrap_or(0)
                ],
                row_of,
            )
            .map_err(|e| JournalError::Query(e.to_string()))?;
        rows.collect::<Result<Vec<_>, _>>()
            .map_err(|e| JournalError::Query(e.to_string()))
    }

    /// The image of a row, when it was recorded.
    pub fn image(&self, id: i64) -> Result<Option<Vec<u8>>, JournalError> {
        let c = self.reader.lock().unwrap_or_else(|p| p.into_inner());
        c.query_row("SELECT image FROM answers WHERE id = ?1", params![id], |r| {
            r.get::<_, Option<Vec<u8>>>(0)
        })
        .optional()
        .map(Option::flatten)
        .map_err(|e| JournalError::Query(e.to_string()))
    }

    /// Rows in the file (every cell).
    pub fn count(&self) -> Result<u64, JournalError> {
        let c = self.reader.lock().unwrap_or_else(|p| p.into_inner());
        c.query_row("SELECT COUNT(*) FROM answers", [], |r| r.get::<_, i64>(0))
            .map(|n| n as u64)
            .map_err(|e| JournalError::Query(e.to_string()))
    }

    /// A warning for `/readyz` when rows were dropped or failed, else None.
    pub fn warning(&self) -> Option<String> {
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
            self.path.display(),
            last.map(|e| format!(" (last: {e})")).unwrap_or_default()
        ))
    }

    /// The current unix time in ms (the journal's clock).
    pub fn now_ms() -> i64 {
        now_ms()
    }
}

/// Unix ms from `1734444180000` or `2026-12-17T14:03:00Z` / `…:00.250Z`.
pub fn parse_time_ms(s: &str) -> Option<i64> {
    let s = s.trim();
    if let Ok(v) = s.parse::<i64>() {
        return Some(v);
    }
    let s = s.strip_suffix('Z').or_else(|| s.strip_suffix("+00:00"))?;
    let (date, time) = s.split_once('T')?;
    let d: Vec<i64> = date.split('-').map(|p| p.parse().ok()).collect::<Option<_>>()?;
    let (hms, frac) = time.split_once('.').unwrap_or((time, ""));
    let t: Vec<i64> = hms.split(':').map(|p| p.parse().ok()).collect::<Option<_>>()?;
    let (&[y, mo, da], &[h, mi, se]) = (d.as_slice(), t.as_slice()) else {
        return None;
    };
    if !((1..=12).contains(&mo)
        && (1..=31).contains(&da)
        && h < 24
        && mi < 60
        && se < 61
        && h >= 0
        && mi >= 0
        && se >= 0)
    {
        return None;
    }
    let ms: i64 = if frac.is_empty() {
        0
    } else {
        let f: String = frac.chars().chain("000".chars()).take(3).collect();
        f.parse().ok()?
    };
    // Days from the civil date (Howard Hinnant's algorithm).
    let (y2, m2) = if mo <= 2 { (y - 1, mo + 9) } else { (y, mo - 3) };
    let era = y2.div_euclid(400);
    let yoe = y2 - era * 400;
    let doy = (153 * m2 + 2) / 5 + da - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    let days = era * 146_097 + doe - 719_468;
    Some(((days * 24 + h) * 60 + mi) * 60_000 + se * 1000 + ms)
}
