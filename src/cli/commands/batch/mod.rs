//! `workcell batch`: runs an image set ([`run`]), joins shard outputs (`--merge`) and compares two
//! runs (`--compare`).

mod run;

use crate::api::batch::{self, Line};
use crate::api::Error;
use crate::cli::Output;
use crate::error::ErrorCode;
use serde_json::json;
use std::io::Write;
use std::path::{Path, PathBuf};

/// `workcell batch`'s flags.
#[derive(clap::Args)]
pub(crate) struct BatchArgs {
    /// The set folder: images, optional NAME.json truth sidecars, optional set.toml.
    set: Option<PathBuf>,
    /// The cell (default: `cell` of set.toml).
    #[arg(long)]
    cell: Option<PathBuf>,
    /// Where the JSON lines go (written in name order as they complete).
    #[arg(long)]
    out: Option<PathBuf>,
    /// One self-contained HTML report: summary, error histograms, stage times, confusion matrix,
    /// overlay thumbnails of failures and of the largest errors.
    #[arg(long)]
    report: Option<PathBuf>,
    /// Worker threads, one tag detector each (0: one per core).
    #[arg(long, default_value_t = 0)]
    jobs: usize,
    /// Leave the timing fields out (then the lines are the same bytes on every run).
    #[arg(long)]
    no_timings: bool,
    /// `K/N`: every N-th image from K (0-based), for running a set on N machines.
    #[arg(long)]
    shard: Option<String>,
    /// Shard outputs to join into the lines one run gives (written to --out).
    #[arg(long, num_args = 1.., conflicts_with_all = ["set", "compare"])]
    merge: Vec<PathBuf>,
    /// OLD.jsonl NEW.jsonl: status changes, pose moves beyond the tolerances; exit 1 on a
    /// regression.
    #[arg(long, num_args = 2, conflicts_with = "set")]
    compare: Vec<PathBuf>,
    /// Journal every replayed answer in this file (route `batch`, beside the service's rows).
    #[arg(long)]
    journal: Option<PathBuf>,
}

pub(crate) fn exec(a: BatchArgs) -> Result<Output, Error> {
    if !a.merge.is_empty() {
        merge(&a.merge, a.out.as_deref())
    } else if a.compare.len() == 2 {
        compare(&a.compare[0], &a.compare[1])
    } else {
        let set = a
            .set
            .as_deref()
            .ok_or_else(|| Error::new(ErrorCode::BadArgument, "give a set folder, --merge or --compare"))?;
        run::run(set, &a)
    }
}

fn io_err(path: &Path) -> impl Fn(std::io::Error) -> Error + '_ {
    move |e| Error::new(ErrorCode::BadArgument, format!("{}: {e}", path.display()))
}

fn write_lines(path: &Path, lines: &[Line]) -> Result<(), Error> {
    let mut f = std::io::BufWriter::new(std::fs::File::create(path).map_err(io_err(path))?);
    for l in lines {
        writeln!(f, "{}", serde_json::to_string(l)?).map_err(io_err(path))?;
    }
    f.flush().map_err(io_err(path))
}

/// The summary with `extra`'s fields: answered when every image passed and the run was not stopped.
fn answer(summary: &batch::Summary, extra: serde_json::Value) -> Result<Output, Error> {
    let mut v = serde_json::to_value(summary)?;
    if let (Some(m), serde_json::Value::Object(e)) = (v.as_object_mut(), extra) {
        m.extend(e);
    }
    if summary.failed == 0 && v.get("stopped") != Some(&json!(true)) {
        Output::answered(&v)
    } else {
        Output::unanswered(&v)
    }
}

fn merge(parts: &[PathBuf], out: Option<&Path>) -> Result<Output, Error> {
    let read = parts
        .iter()
        .map(|p| batch::read_lines(p))
        .collect::<Result<Vec<_>, _>>()?;
    let lines = batch::merge(read)?;
    if let Some(p) = out {
        write_lines(p, &lines)?;
    }
    answer(&batch::summary(&lines), json!({}))
}

fn compare(old: &Path, new: &Path) -> Result<Output, Error> {
    let (o, n) = (batch::read_lines(old)?, batch::read_lines(new)?);
    let changes = batch::compare(&o, &n, &batch::Tolerances::default());
    let regressions = changes.iter().filter(|c| c.kind == "regression").count();
    let v = json!({"changes": changes, "regressions": regressions});
    if regressions == 0 {
        Output::answered(&v)
    } else {
        Output::unanswered(&v)
    }
}
