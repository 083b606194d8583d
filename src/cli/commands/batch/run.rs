//! `workcell batch SET`: every image of the set planned and compared with its truth; progress on
//! stderr, the lines to --out in name order, the summary on stdout.

use super::{answer, io_err, BatchArgs};
use crate::api::batch::{self, Item, Line};
use crate::api::{self, Error};
use crate::cli::Output;
use crate::config::Cell;
use crate::error::ErrorCode;
use crate::journal::Journal;
use serde_json::json;
use std::collections::HashMap;
use std::fs::File;
use std::io::{BufWriter, IsTerminal, Write};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// Thumbnails in the report: every failure and this many of the largest errors.
const WORST: usize = 8;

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
    fn new(total: usize) -> Progress {
        Progress {
            total,
            done: 0,
            start: std::time::Instant::now(),
            tty: std::io::stderr().is_terminal(),
            last_decile: 0,
        }
    }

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

/// `--journal`: the journal every replayed answer goes to (route `batch`), named as the set's cell.
fn open_journal(path: Option<&Path>, cell_file: &Path) -> Result<Option<Journal>, Error> {
    let Some(p) = path else { return Ok(None) };
    let name = crate::journal::cell_name(cell_file, None);
    Journal::open(p, &name, crate::journal::Retention::default())
        .map(Some)
        .map_err(|e| Error::new(e.code(), e.to_string()))
}

/// Where each finished line goes: the progress line, the journal, the --out file.
struct Sink<'a> {
    progress: Progress,
    journal: Option<Journal>,
    file: Option<BufWriter<File>>,
    /// The first failure to write --out (the run goes on; it is the answer at the end).
    write_error: Option<String>,
    cell: &'a Cell,
    config_hash: String,
    /// Each line's image file, found by its name once (the lines come back in any order).
    image_of: HashMap<&'a str, &'a Path>,
}

impl Sink<'_> {
    fn line(&mut self, l: &Line) {
        self.progress.tick();
        if let Some(j) = &self.journal {
            self.journal_line(j, l);
        }
        if let (Some(f), None) = (self.file.as_mut(), &self.write_error) {
            // Each line is flushed: a stopped run keeps what was written.
            let r = serde_json::to_string(l).map_err(|e| e.to_string()).and_then(|t| {
                writeln!(f, "{t}")
                    .and_then(|_| f.flush())
                    .map_err(|e| e.to_string())
            });
            if let Err(e) = r {
                self.write_error = Some(e);
            }
        }
    }

    /// The line as a journal row (built on the journal's thread), with its image when it reads.
    fn journal_line(&self, j: &Journal, l: &Line) {
        let (line, image) = (
            l.clone(),
            self.image_of.get(l.image.as_str()).map(|p| p.to_path_buf()),
        );
        let (hashes, config_hash) = (self.cell.hashes.clone(), self.config_hash.clone());
        j.submit_with(move || {
            let made = api::picking::Made {
                config_hash: &config_hash,
                files: &hashes,
            };
            let asked = api::Asked {
                image: Some(&line.image),
                ..Default::default()
            };
            let answer = serde_json::to_string(&line).unwrap_or_default();
            let row = api::picking::journal_row(made, "batch", &line.status, answer, &asked);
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

    /// Closes the journal (a count of the answers it lost on stderr); the --out write error, if any.
    fn finish(self) -> Result<(), Error> {
        if let Some(j) = self.journal {
            let h = j.close();
            let dropped = h.dropped.load(Ordering::Relaxed) + h.failed.load(Ordering::Relaxed);
            if dropped > 0 {
                eprintln!("workcell batch: {dropped} answer(s) not journaled");
            }
        }
        match self.write_error {
            Some(e) => Err(Error::new(ErrorCode::BadArgument, format!("--out: {e}"))),
            None => Ok(()),
        }
    }
}

/// `--report`: the HTML report, with thumbnails of the failures and of the largest errors.
fn write_report(
    path: &Path,
    set: &Path,
    cell: &Cell,
    items: &[Item],
    lines: &[Line],
    summary: &batch::Summary,
) -> Result<(), Error> {
    let thumbs: Vec<_> = crate::api::batch_report::thumbnail_lines(lines, WORST)
        .into_iter()
        .filter_map(|l| {
            let item = items.iter().find(|i| i.name == l.image)?;
            batch::thumbnail(cell, item, l)
        })
        .collect();
    let title = format!("workcell batch: {}", set.display());
    let html = crate::api::batch_report::report_html(&title, lines, summary, &thumbs);
    std::fs::write(path, html).map_err(io_err(path))
}

pub(super) fn run(set: &Path, a: &BatchArgs) -> Result<Output, Error> {
    let s = batch::load_set(set, a.cell.as_deref())?;
    let cell = Cell::load(&s.cell_file)?;
    let items = match a.shard.as_deref().map(parse_shard).transpose()? {
        Some((k, n)) => batch::shard(s.items, k, n),
        None => s.items,
    };
    let jobs = if a.jobs == 0 {
        std::thread::available_parallelism().map(|n| n.get()).unwrap_or(2)
    } else {
        a.jobs
    };
    let file = match a.out.as_deref() {
        Some(p) => Some(BufWriter::new(File::create(p).map_err(io_err(p))?)),
        None => None,
    };
    let journal = open_journal(a.journal.as_deref(), &s.cell_file)?;
    let stop = stop_on_ctrl_c();
    let mut sink = Sink {
        progress: Progress::new(items.len()),
        journal,
        file,
        write_error: None,
        cell: &cell,
        config_hash: crate::pick::config_hash(&cell),
        image_of: items
            .iter()
            .map(|i| (i.name.as_str(), i.image.as_path()))
            .collect(),
    };
    let timings = !a.no_timings;
    let lines = batch::run(&cell, &items, &s.tolerances, jobs, timings, &stop, |l| {
        sink.line(l)
    })?;
    sink.finish()?;
    let stopped = lines.len() < items.len();
    let summary = batch::summary(&lines);
    if let Some(path) = a.report.as_deref() {
        write_report(path, set, &cell, &items, &lines, &summary)?;
    }
    answer(&summary, json!({"stopped": stopped, "jobs": jobs}))
}
