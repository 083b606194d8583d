//! `workcell journal export`: journaled picks that kept their image → a batch set.

use crate::api::Error;
use crate::cli::Output;
use crate::error::ErrorCode;
use clap::Subcommand;
use std::path::PathBuf;

#[derive(Subcommand)]
pub(crate) enum JournalCmd {
    /// Journaled picks that kept their image (`serve --record` on) → a batch set in `--out`:
    /// images, sidecars with the journaled answers, set.toml; `workcell batch DIR` replays them.
    Export(ExportArgs),
}

/// `workcell journal export`'s flags.
#[derive(clap::Args)]
pub(crate) struct ExportArgs {
    /// The journal: a SQLite file or a `postgres://` URL.
    #[arg(long)]
    journal: PathBuf,
    /// Only this cell's rows (the name it journals under: `serve --cell-name`, else its cell
    /// file's name without `.toml`).
    #[arg(long)]
    cell_name: Option<String>,
    #[arg(long)]
    out: PathBuf,
    /// From this time on (unix ms or RFC 3339 UTC, e.g. 2026-12-17T14:00:00Z).
    #[arg(long)]
    since: Option<String>,
    /// Before this time.
    #[arg(long)]
    until: Option<String>,
    /// Only this status (OK, TOO_UNCERTAIN, …).
    #[arg(long)]
    status: Option<String>,
    /// Only this route (pick, plc, modbus).
    #[arg(long)]
    route: Option<String>,
    /// The cell the set names (replays plan with it).
    #[arg(long, default_value = "calibration/cells/demo.toml")]
    cell: PathBuf,
}

/// `--since`/`--until` (flag `k`) in unix ms.
fn time(k: &str, v: Option<&str>) -> Result<Option<i64>, Error> {
    v.map(|s| {
        crate::journal::parse_time_ms(s).ok_or_else(|| {
            Error::new(
                ErrorCode::BadArgument,
                format!("--{k} `{s}`: not unix ms or an RFC 3339 UTC time"),
            )
        })
    })
    .transpose()
}

pub(crate) fn exec(what: JournalCmd) -> Result<Output, Error> {
    let JournalCmd::Export(a) = what;
    let q = crate::journal::Query {
        since_ms: time("since", a.since.as_deref())?,
        until_ms: time("until", a.until.as_deref())?,
        status: a.status,
        route: a.route,
        cell: a.cell_name,
        after_id: None,
        limit: 0,
    };
    Output::answered(&crate::api::export_journal(&a.journal, &q, &a.out, &a.cell)?)
}
