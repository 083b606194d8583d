//! The plant journal: one PostgreSQL database that every cell writes to (`--journal
//! postgres://user:password@host:port/dbname`), each row naming its cell. Tables live in the schema
//! `workcell` (`workcell.meta`, `workcell.answers`); the service creates and migrates them, under
//! an advisory lock so cells that start together migrate once.
//!
//! A lost connection is re-opened on the next use, at most once per [`RECONNECT_EVERY`]; until then
//! a write fails at once (counted, a warning in `/readyz`, never a failed pick). Every statement
//! is bounded on the server (`statement_timeout`) and the connection by TCP keepalives and a user
//! timeout, so a database that stops answering cannot hold the writer or the reader for long.
//! Plain TCP (no TLS): a plant network or a local TLS proxy carries it.

use super::{row_of, sql, JournalError, Query, Record, Retention, Row, Store};
use ::postgres::{Client, Config, GenericClient, NoTls, Statement};
use std::collections::HashMap;
use std::str::FromStr;
use std::time::{Duration, Instant};

/// The schema, one migration per version (index + 1).
pub const MIGRATIONS: &[&str] = &["CREATE TABLE workcell.answers (
        id BIGINT GENERATED ALWAYS AS IDENTITY PRIMARY KEY,
        cell TEXT NOT NULL,
        time_ms BIGINT NOT NULL,
        time TIMESTAMPTZ GENERATED ALWAYS AS (to_timestamp(time_ms / 1000.0)) STORED,
        route TEXT NOT NULL,
        seq BIGINT,
        camera TEXT,
        frame_id BIGINT,
        image_hash TEXT,
        image BYTEA,
        request TEXT NOT NULL,
        config_hash TEXT NOT NULL,
        config_files TEXT NOT NULL,
        status TEXT NOT NULL,
        target TEXT,
        position_sigma_m DOUBLE PRECISION,
        total_ms DOUBLE PRECISION,
        answer TEXT NOT NULL
    );
    CREATE INDEX answers_time ON workcell.answers (time_ms);
    CREATE INDEX answers_cell_time ON workcell.answers (cell, time_ms);
    CREATE INDEX answers_cell_id ON workcell.answers (cell, id);"];

/// The advisory lock the migrations run under (any number of the plant's; "workcell" in ASCII).
const MIGRATION_LOCK: i64 = 0x776f_726b_6365_6c6c;
/// A lost connection is tried again at most this often.
pub const RECONNECT_EVERY: Duration = Duration::from_secs(1);
/// Connecting gives up after this long.
pub const CONNECT_TIMEOUT: Duration = Duration::from_secs(2);
/// One statement at most (the server cancels it beyond).
pub const STATEMENT_TIMEOUT_MS: u64 = 5000;

/// A connection to the plant's journal database.
pub struct Pg {
    config: Config,
    client: Option<Client>,
    statements: HashMap<&'static str, Statement>,
    retry_at: Option<Instant>,
}

/// `url` without its password (in the user part or a `password=` parameter), for messages.
pub fn redact(url: &str) -> String {
    let Some((scheme, rest)) = url.split_once("://") else {
        return url.to_string();
    };
    let (auth, host) = match rest.rsplit_once('@') {
        Some((a, h)) => (Some(a), h),
        None => (None, rest),
    };
    let host = match host.split_once('?') {
        Some((h, q)) => {
            let kept: Vec<&str> = q.split('&').filter(|p| !p.starts_with("password=")).collect();
            if kept.is_empty() {
                h.to_string()
            } else {
                format!("{h}?{}", kept.join("&"))
            }
        }
        None => host.to_string(),
    };
    match auth {
        Some(a) => {
            let user = a.split_once(':').map(|(u, _)| u).unwrap_or(a);
            format!("{scheme}://{user}@{host}")
        }
        None => format!("{scheme}://{host}"),
    }
}

/// A shared statement in PostgreSQL's dialect: the `workcell.answers` table.
fn text(s: &str) -> String {
    s.replace("{t}", "workcell.answers")
}

fn err(e: ::postgres::Error) -> String {
    // The server's own message (a constraint, a full disk) rather than "db error".
    match e.as_db_error() {
        Some(d) => format!("{}: {}", d.code().code(), d.message()),
        None => e.to_string(),
    }
}

impl Pg {
    /// Connects to `url` for cell `cell`; `migrate`: create or migrate the schema (the writer),
    /// else check it is there and not newer than this service (the reader, an export).
    pub fn open(url: &str, cell: &str, migrate: bool) -> Result<Pg, JournalError> {
        // Errors name the database once, here (the writer's warnings name it too).
        let open_err = |reason: String| JournalError::Open {
            path: redact(url),
            reason,
        };
        let mut config = Config::from_str(url).map_err(|e| open_err(e.to_string()))?;
        config
            .application_name(&format!("workcell {cell}"))
            .connect_timeout(CONNECT_TIMEOUT)
            .keepalives(true)
            .keepalives_idle(Duration::from_secs(10))
            .keepalives_interval(Duration::from_secs(2))
            .keepalives_retries(3)
            .tcp_user_timeout(Duration::from_secs(10));
        // The URL's own `options` kept, the statement bound added.
        let options = match config.get_options() {
            Some(o) if !o.is_empty() => format!("{o} -c statement_timeout={STATEMENT_TIMEOUT_MS}"),
            _ => format!("-c statement_timeout={STATEMENT_TIMEOUT_MS}"),
        };
        config.options(&options);
        let mut pg = Pg {
            config,
            client: None,
            statements: HashMap::new(),
            retry_at: None,
        };
        let c = pg.client().map_err(open_err)?;
        let found = if migrate {
            // Up to date: no DDL, no lock (a role with only row rights then works).
            match version(c).map_err(open_err)? {
                Some(v) if v >= MIGRATIONS.len() => v,
                _ => apply_migrations(c).map_err(open_err)?,
            }
        } else {
            version(c)
                .map_err(open_err)?
                .ok_or_else(|| open_err("no workcell journal in this database (no workcell.meta)".into()))?
        };
        if found > MIGRATIONS.len() {
            return Err(JournalError::TooNew {
                found,
                known: MIGRATIONS.len(),
            });
        }
        Ok(pg)
    }

    /// The connection, re-opened when it was lost (not more often than [`RECONNECT_EVERY`]).
    fn client(&mut self) -> Result<&mut Client, String> {
        if self.client.as_ref().is_some_and(|c| c.is_closed()) {
            self.client = None;
        }
        if self.client.is_none() {
            if let Some(t) = self.retry_at.filter(|t| Instant::now() < *t) {
                return Err(format!(
                    "not connected (next attempt in {} ms)",
                    (t - Instant::now()).as_millis()
                ));
            }
            self.statements.clear();
            match self.config.connect(NoTls) {
                Ok(c) => {
                    self.client = Some(c);
                    self.retry_at = None;
                }
                Err(e) => {
                    self.retry_at = Some(Instant::now() + RECONNECT_EVERY);
                    return Err(err(e));
                }
            }
        }
        self.client.as_mut().ok_or_else(|| "not connected".into())
    }

    /// `sql`'s prepared statement on the current connection, and the connection.
    fn prepared(&mut self, sql: &'static str) -> Result<(&mut Client, Statement), String> {
        self.client()?;
        let Pg {
            client, statements, ..
        } = self;
        let c = client.as_mut().ok_or("not connected")?;
        let st = match statements.get(sql) {
            Some(s) => s.clone(),
            None => {
                let s = c.prepare(&text(sql)).map_err(err)?;
                statements.insert(sql, s.clone());
                s
            }
        };
        Ok((c, st))
    }
}

/// The schema version in `workcell.meta`, None when there is no journal in the database.
fn version(c: &mut Client) -> Result<Option<usize>, String> {
    let has = c
        .query_one("SELECT to_regclass('workcell.meta') IS NOT NULL", &[])
        .map_err(err)?
        .get::<_, bool>(0);
    if !has {
        return Ok(None);
    }
    let v = c
        .query_opt(
            "SELECT value FROM workcell.meta WHERE key = 'schema_version'",
            &[],
        )
        .map_err(err)?;
    Ok(Some(
        v.and_then(|r| r.get::<_, String>(0).parse().ok()).unwrap_or(0),
    ))
}

/// Applies the migrations the database lacks, in one transaction under the advisory lock; the
/// version found before (a newer one is left untouched and refused by the caller).
fn apply_migrations(c: &mut Client) -> Result<usize, String> {
    let mut tx = c.transaction().map_err(err)?;
    tx.execute("SELECT pg_advisory_xact_lock($1)", &[&MIGRATION_LOCK])
        .map_err(err)?;
    tx.batch_execute(
        "CREATE SCHEMA IF NOT EXISTS workcell;
         CREATE TABLE IF NOT EXISTS workcell.meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);",
    )
    .map_err(err)?;
    let found: usize = tx
        .query_opt(
            "SELECT value FROM workcell.meta WHERE key = 'schema_version'",
            &[],
        )
        .map_err(err)?
        .and_then(|r| r.get::<_, String>(0).parse().ok())
        .unwrap_or(0);
    if found > MIGRATIONS.len() {
        return Ok(found);
    }
    for (i, m) in MIGRATIONS.iter().enumerate().skip(found) {
        tx.batch_execute(m).map_err(err)?;
        tx.execute(
            "INSERT INTO workcell.meta (key, value) VALUES ('schema_version', $1)
             ON CONFLICT (key) DO UPDATE SET value = excluded.value",
            &[&(i + 1).to_string()],
        )
        .map_err(err)?;
    }
    tx.commit().map_err(err)?;
    Ok(found)
}

/// Inserts one row of `cell` through `c` (a client or a transaction).
fn insert_row(c: &mut impl GenericClient, st: &Statement, cell: &str, r: &Record) -> Result<(), String> {
    let (seq, frame_id) = (r.seq.map(|s| s as i64), r.frame_id.map(|s| s as i64));
    c.execute(
        st,
        &[
            &cell,
            &r.time_ms,
            &r.route,
            &seq,
            &r.camera,
            &frame_id,
            &r.image_hash,
            &r.image,
            &r.request,
            &r.config_hash,
            &r.config_files,
            &r.status,
            &r.target,
            &r.position_sigma_m,
            &r.total_ms,
            &r.answer,
        ],
    )
    .map(|_| ())
    .map_err(err)
}

impl Store for Pg {
    fn insert(&mut self, cell: &str, rows: &[&Record]) -> Result<(), String> {
        let (c, st) = self.prepared(sql::INSERT)?;
        // One row commits by itself (one round trip); several in one transaction.
        if let [r] = rows {
            return insert_row(c, &st, cell, r);
        }
        let mut tx = c.transaction().map_err(err)?;
        for r in rows {
            insert_row(&mut tx, &st, cell, r)?;
        }
        tx.commit().map_err(err)
    }

    fn prune(&mut self, cell: &str, r: &Retention) -> Result<(), String> {
        let (c, st) = self.prepared(sql::PRUNE_AGE)?;
        c.execute(&st, &[&cell, &super::cutoff_ms(r)]).map_err(err)?;
        let (c, st) = self.prepared(sql::PRUNE_ROWS)?;
        c.execute(&st, &[&cell, &(r.max_rows as i64)]).map_err(err)?;
        Ok(())
    }

    fn plc_recent(&mut self, cell: &str, recent: usize) -> Result<Vec<super::PlcAnswer>, String> {
        let (c, st) = self.prepared(sql::PLC_RECENT)?;
        let rows = c.query(&st, &[&cell, &(recent as i64)]).map_err(err)?;
        rows.iter()
            .map(|r| {
                Ok(super::PlcAnswer {
                    seq: r.try_get::<_, i64>(0).map_err(err)?.max(0) as u64,
                    time_ms: r.try_get(1).map_err(err)?,
                    request: r.try_get(2).map_err(err)?,
                    answer: r.try_get(3).map_err(err)?,
                })
            })
            .collect()
    }

    fn query(&mut self, q: &Query) -> Result<Vec<Row>, String> {
        let (since, until, after, limit) = super::query_params(q);
        let (c, st) = self.prepared(sql::QUERY)?;
        let rows = c
            .query(
                &st,
                &[&since, &until, &q.status, &q.route, &q.cell, &after, &limit],
            )
            .map_err(err)?;
        rows.iter()
            .map(|r| -> Result<Row, ::postgres::Error> { Ok(row_of!(r, try_get)) })
            .collect::<Result<Vec<_>, _>>()
            .map_err(err)
    }

    fn image(&mut self, id: i64) -> Result<Option<Vec<u8>>, String> {
        let (c, st) = self.prepared(sql::IMAGE)?;
        c.query_opt(&st, &[&id])
            .map(|r| r.and_then(|r| r.get::<_, Option<Vec<u8>>>(0)))
            .map_err(err)
    }

    fn count(&mut self) -> Result<u64, String> {
        let (c, st) = self.prepared(sql::COUNT)?;
        c.query_one(&st, &[])
            .map(|r| r.get::<_, i64>(0) as u64)
            .map_err(err)
    }
}
