//! `workcell batch`: runs an image set (progress on stderr, lines to --out in name order, the summary
//! on stdout), joins shard outputs (`--merge`) and compares two runs (`--compare`).

use super::Output;
use crate::api::batch::{self, Line};
use crate::api::Error;
use crate::config::Cell;
use crate::error::ErrorCode;
use serde_json::json;
use std::io::{IsTerminal, Write};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

fn io_err(path: &Path) -> impl Fn(std::io::Error) -> Error + '_ {
    move |e| Error::new(ErrorCode::BadArgument, format!("{}: {e}", path.display()))
}

/// `K/N` with 0 ≤ K < N.
fn parse_shard(s: &str) -> Result<(usize, usize), Error> {
    let bad = || {
        Error::new(
            ErrorCode::BadArgument,
            format!("--shard `{s}`: K/N with 0 ≤ K < N"),
        )
    };
    let (k, n) = s.split_once('/').ok_or_else(bad)?;
    let (k, n): (usize, usize) = (
        k.trim().parse().map_err(|_| bad())?,
        n.trim().parse().map_err(|_| bad())?,
    );
    if n == 0 || k >= n {
        return Err(bad());
    }
    Ok((k, n))
}

/// A flag set by Ctrl-C (the run then finishes the images in progress and stops).
fn stop_on_ctrl_c() -> Arc<AtomicBool> {
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    let _ = std::thread::Builder::new()
        .name("workcell-ctrl-c".into())
        .spawn(move || {
            if let Ok(rt) = tokio::runtime::Builder::new_current_thread().enable_all().build() {
                if rt.block_on(tokio::signal::ctrl_c()).is_ok() {
                    flag.store(true, Ordering::Relaxed);
                }
            }
        });
    stop
}

/// Progress on stderr: one updating line on a terminal (count, rate, ETA), else a line per 10 %.
struct Progress {
    total: usize,
    done: usize,
    start: std::time::Instant,
    tty: bool,
    last_decile: usize,
}

impl Progress {
    fn tick(&mut self) {
        self.done += 1;
        let secs = self.start.elapsed().as_secs_f64().max(1e-9);
        let rate = self.done as f64 / secs;
        let eta = (self.total - self.done) as f64 / rate.max(1e-9);
        if self.tty {
            eprint!(
                "\r  {}/{}  {rate:.1} img/s  ETA {eta:.0} s   ",
                self.done, self.total
            );
            if self.done == self.total {
                eprintln!();
            }
        } else {
            let decile = self.done * 10 / self.total.max(1);
            if decile > self.last_decile || self.done == self.total {
                self.last_decile = decile;
                eprintln!("batch: {}/{} ({rate:.1} img/s)", self.done, self.total);
            }
        }
    }
}

fn write_lines(path: &Path, lines: &[Line]) -> Result<(), Error> {
    let mut f = std::io::BufWriter::new(std::fs::File::create(path).map_err(io_err(path))?);
    for l in lines {
        writeln!(f, "{}", serde_json::to_string(l)?).map_err(io_err(path))?;
    }
    f.flush().map_err(io_err(path))
}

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

/// Where a run writes.
pub(super) struct Outputs<'a> {
    pub lines: Option<&'a Path>,
    pub report: Option<&'a Path>,
    /// `--journal`: every replayed answer journaled as route `batch`.
    pub journal: Option<&'a Path>,
}

/// Thumbnails in the report: every failure and this many of the largest errors.
const WORST: usize = 8;

pub(super) fn run(
    set: &Path,
    cell: Option<&Path>,
    outputs: Outputs,
    jobs: usize,
    timings: bool,
    shard: Option<&str>,
) -> Result<Output, Error> {
    let s = batch::load_set(set, cell)?;
    let cell = Cell::load(&s.cell_file)?;
    let items = match shard.map(parse_shard).transpose()? {
        Some((k, n)) => batch::shard(s.items, k, n),
        None => s.items,
    };
    let jobs = if jobs == 0 {
        std::thread::available_parallelism().map(|n| n.get()).unwrap_or(2)
    } else {
        jobs
    };
    let mut file = match outputs.lines {
        Some(p) => Some(std::io::BufWriter::new(
            std::fs::File::create(p).map_err(io_err(p))?,
        )),
        None => None,
    };
    let journal = match outputs.journal {
        Some(p) => {
            let name = crate::journal::cell_name(&s.cell_file, None);
            Some(
                crate::journal::Journal::open(p, &name, crate::journal::Retention::default())
                    .map_err(|e| Error::new(e.code(), e.to_string()))?,
            )
        }
        None => None,
    };
    let config_hash = crate::pick::config_hash(&cell);
    // Each line's image file, found by its name once (the lines come back in any order).
    let image_of: std::collections::HashMap<&str, &Path> = items
        .iter()
        .map(|i| (i.name.as_str(), i.image.as_path()))
        .collect();
    let stop = stop_on_ctrl_c();
    let mut progress = Progress {
        total: items.len(),
        done: 0,
        start: std::time::Instant::now(),
        tty: std::io::stderr().is_terminal(),
        last_decile: 0,
    };
    let mut write_error = None;
    let lines = batch::run(&cell, &items, &s.tolerances, jobs, timings, &stop, |l| {
        progress.tick();
        if let Some(j) = &journal {
            let (line, image) = (l.clone(), image_of.get(l.image.as_str()).map(|p| p.to_path_buf()));
            let (hashes, config_hash) = (cell.hashes.clone(), config_hash.clone());
            j.submit_with(move || {
                let row = crate::journal::Record::new(
                    "batch",
                    &line.status,
                    serde_json::to_string(&line).unwrap_or_default(),
                    &config_hash,
                    &hashes,
                    json!({"image": line.image}).to_string(),
                );
                let row = crate::journal::Record {
                    target: line.target.as_ref().map(|t| t.name.clone()),
                    ..row
                };
                match image.and_then(|p| std::fs::read(p).ok()) {
                    Some(bytes) => row.with_image(&bytes, false),
                    None => row,
                }
            });
        }
        if let (Some(f), None) = (file.as_mut(), &write_error) {
            // Each line is flushed: a stopped run keeps what was written.
            let r = serde_json::to_string(l).map_err(|e| e.to_string()).and_then(|t| {
                writeln!(f, "{t}")
                    .and_then(|_| f.flush())
                    .map_err(|e| e.to_string())
            });
            if let Err(e) = r {
                write_error = Some(e);
            }
        }
    })?;
    if let Some(j) = journal {
        let h = j.close();
        let dropped = h.dropped.load(std::sync::atomic::Ordering::Relaxed)
            + h.failed.load(std::sync::atomic::Ordering::Relaxed);
        if dropped > 0 {
            eprintln!("workcell batch: {dropped} answer(s) not journaled");
        }
    }
    if let Some(e) = write_error {
        return Err(Error::new(ErrorCode::BadArgument, format!("--out: {e}")));
    }
    let stopped = lines.len() < items.len();
    let summary = batch::summary(&lines);
    if let Some(path) = outputs.report {
        let thumbs: Vec<_> = crate::api::batch_report::thumbnail_lines(&lines, WORST)
            .into_iter()
            .filter_map(|l| {
                let item = items.iter().find(|i| i.name == l.image)?;
                batch::thumbnail(&cell, item, l)
            })
            .collect();
        let title = format!("workcell batch: {}", set.display());
        let html = crate::api::batch_report::report_html(&title, &lines, &summary, &thumbs);
        std::fs::write(path, html).map_err(io_err(path))?;
    }
    answer(&summary, json!({"stopped": stopped, "jobs": jobs}))
}

pub(super) fn merge(parts: &[std::path::PathBuf], out: Option<&Path>) -> Result<Output, Error> {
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

pub(super) fn compare(old: &Path, new: &Path) -> Result<Output, Error> {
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
