//! The embedded journal: one SQLite file (bundled SQLite), WAL with `synchronous = NORMAL` — a
//! commit survives the process being killed; a power cut may lose the last transactions.

use super::{row_of, sql, JournalError, Query, Record, Retention, Row, Store};
use rusqlite::{params, Connection, OptionalExtension};
use std::path::Path;
use std::time::Duration;

/// The schema, one migration per version (index + 1).
pub const MIGRATIONS: &[&str] = &[
    "CREATE TABLE answers (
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
    CREATE INDEX answers_seq ON answers (cell, route, seq);",
    // 2: a cell's rows by id — retention by rows and a retry's look-up read only that cell's newest
    // rows instead of scanning the table.
    "CREATE INDEX answers_cell_id ON answers (cell, id);",
];

/// A connection to a journal file.
pub struct Sqlite(Connection);

fn open_err(path: &Path, e: impl std::fmt::Display) -> JournalError {
    JournalError::Open {
        path: path.display().to_string(),
        reason: e.to_string(),
    }
}

/// A shared statement in SQLite's dialect: `?n` parameters, the `answers` table.
fn text(s: &str) -> String {
    s.replace('$', "?").replace("{t}", "answers")
}

fn err(e: rusqlite::Error) -> String {
    e.to_string()
}

impl Sqlite {
    /// Opens the file (it must exist or its directory be creatable).
    pub fn open(path: &Path) -> Result<Sqlite, JournalError> {
        let c = Connection::open(path).map_err(|e| open_err(path, e))?;
        c.busy_timeout(Duration::from_secs(2))
            .map_err(|e| open_err(path, e))?;
        c.pragma_update(None, "journal_mode", "WAL")
            .map_err(|e| open_err(path, e))?;
        c.pragma_update(None, "synchronous", "NORMAL")
            .map_err(|e| open_err(path, e))?;
        Ok(Sqlite(c))
    }

    /// Opens, creating the file and its directory, migrating the schema and setting the size limit.
    pub fn open_writer(path: &Path, retention: &Retention) -> Result<Sqlite, JournalError> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| open_err(path, e))?;
        }
        let mut s = Sqlite::open(path)?;
        migrate(&mut s.0, path)?;
        if retention.max_mib > 0 {
            let page: i64 =
                s.0.query_row("PRAGMA page_size", [], |r| r.get(0))
                    .map_err(|e| open_err(path, e))?;
            let pages = (retention.max_mib as i64).saturating_mul(1 << 20) / page.max(512);
            s.0.query_row(&format!("PRAGMA max_page_count = {}", pages.max(1)), [], |_| {
                Ok(())
            })
            .map_err(|e| open_err(path, e))?;
        }
        Ok(s)
    }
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

impl Store for Sqlite {
    fn insert(&mut self, cell: &str, rows: &[&Record]) -> Result<(), String> {
        let tx = self.0.transaction().map_err(err)?;
        {
            let mut st = tx.prepare_cached(&text(sql::INSERT)).map_err(err)?;
            for r in rows {
                st.execute(params![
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
                ])
                .map_err(err)?;
            }
        }
        tx.commit().map_err(err)
    }

    fn prune(&mut self, cell: &str, r: &Retention) -> Result<(), String> {
        self.0
            .execute(&text(sql::PRUNE_AGE), params![cell, super::cutoff_ms(r)])
            .map_err(err)?;
        self.0
            .execute(&text(sql::PRUNE_ROWS), params![cell, r.max_rows as i64])
            .map_err(err)?;
        Ok(())
    }

    fn plc_recent(&mut self, cell: &str, recent: usize) -> Result<Vec<super::PlcAnswer>, String> {
        let mut st = self.0.prepare_cached(&text(sql::PLC_RECENT)).map_err(err)?;
        let rows = st
            .query_map(params![cell, recent as i64], |r| {
                Ok(super::PlcAnswer {
                    seq: r.get::<_, i64>(0)?.max(0) as u64,
                    time_ms: r.get(1)?,
                    request: r.get(2)?,
                    answer: r.get(3)?,
                })
            })
            .map_err(err)?;
        rows.collect::<Result<_, _>>().map_err(err)
    }

    fn query(&mut self, q: &Query) -> Result<Vec<Row>, String> {
        let (since, until, after, limit) = super::query_params(q);
        let mut st = self.0.prepare_cached(&text(sql::QUERY)).map_err(err)?;
        let rows = st
            .query_map(
                params![since, until, q.status, q.route, q.cell, after, limit],
                |r| Ok(row_of!(r, get)),
            )
            .map_err(err)?;
        rows.collect::<Result<Vec<_>, _>>().map_err(err)
    }

    fn image(&mut self, id: i64) -> Result<Option<Vec<u8>>, String> {
        self.0
            .query_row(&text(sql::IMAGE), params![id], |r| r.get::<_, Option<Vec<u8>>>(0))
            .optional()
            .map(Option::flatten)
            .map_err(err)
    }

    fn count(&mut self) -> Result<u64, String> {
        self.0
            .query_row(&text(sql::COUNT), [], |r| r.get::<_, i64>(0))
            .map(|n| n as u64)
            .map_err(err)
    }

    fn close(&mut self) {
        let _ = self.0.execute_batch("PRAGMA wal_checkpoint(PASSIVE)");
    }
}
