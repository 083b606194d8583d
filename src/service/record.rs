//! `serve --record DIR --record-max-mib N`: every `/v1/pick` that carried an image is saved as an
//! image set `workcell batch DIR` replays — the image as it came, a sidecar with the request and the
//! answer's status, target and joint targets, and `set.toml` naming the cell.
//!
//! Writing never blocks or fails a request: records go through a bounded queue to one writer
//! thread; a full queue drops the record (counted), a failing disk is a warning in `/readyz`
//! (and counted), and the folder is kept under its size by deleting the oldest records.

use crate::vision::image::extension_of as extension;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};

/// Records waiting for the writer at most.
const QUEUE: usize = 32;

/// One request to save.
pub(crate) struct Record {
    pub image: Arc<Vec<u8>>,
    pub sidecar: serde_json::Value,
}

#[derive(Default)]
struct Counters {
    written: AtomicU64,
    dropped: AtomicU64,
    failed: AtomicU64,
    last_error: Mutex<Option<String>>,
}

/// The recorder of a running service.
pub(crate) struct Recorder {
    tx: SyncSender<Record>,
    counters: Arc<Counters>,
}

/// The record files of `dir`, oldest first, with their sizes.
fn records(dir: &Path) -> Vec<(PathBuf, u64)> {
    let mut v: Vec<(PathBuf, u64)> = std::fs::read_dir(dir)
        .map(|r| {
            r.filter_map(|e| e.ok())
                .filter(|e| e.file_name().to_string_lossy().starts_with("rec_"))
                .filter_map(|e| Some((e.path(), e.metadata().ok()?.len())))
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

impl Recorder {
    /// Creates `dir` and its `set.toml` (naming `cell_file`), and starts the writer.
    pub(crate) fn start(dir: &Path, max_bytes: u64, cell_file: &Path) -> std::io::Result<Recorder> {
        std::fs::create_dir_all(dir)?;
        let cell = std::fs::canonicalize(cell_file).unwrap_or_else(|_| cell_file.to_path_buf());
        let toml = format!(
            "# Recorded by `workcell serve --record`: replay with `workcell batch {}`.\ncell = {}\n",
            dir.display(),
            toml::Value::String(cell.display().to_string())
        );
        std::fs::write(dir.join("set.toml"), toml)?;
        let (tx, rx) = sync_channel::<Record>(QUEUE);
        let counters = Arc::new(Counters::default());
        let (c, d) = (counters.clone(), dir.to_path_buf());
        std::thread::Builder::new()
            .name("workcell-recorder".into())
            .spawn(move || {
                let mut total: u64 = records(&d).iter().map(|r| r.1).sum();
                let mut n = 0u64;
                while let Ok(r) = rx.recv() {
                    n += 1;
                    let ms = std::time::SystemTime::now()
                        .duration_since(std::time::UNIX_EPOCH)
                        .map(|t| t.as_millis())
                        .unwrap_or(0);
                    let stem = format!("rec_{ms:013}_{n:06}");
                    let image = d.join(format!("{stem}.{}", extension(&r.image)));
                    let side = d.join(format!("{stem}.json"));
                    let text = serde_json::to_string_pretty(&r.sidecar).unwrap_or_default();
                    let res = std::fs::write(&image, &*r.image).and_then(|_| std::fs::write(&side, &text));
                    match res {
                        Ok(()) => {
                            c.written.fetch_add(1, Ordering::Relaxed);
                            if let Ok(mut e) = c.last_error.lock() {
                                *e = None;
                            }
                            total += r.image.len() as u64 + text.len() as u64;
                        }
                        Err(e) => {
                            c.failed.fetch_add(1, Ordering::Relaxed);
                            let _ = std::fs::remove_file(&image);
                            if let Ok(mut l) = c.last_error.lock() {
                                *l = Some(format!("{}: {e}", d.display()));
                            }
                        }
                    }
                    if total > max_bytes {
                        // Oldest first, a record's image and sidecar together (same stem).
                        let all = records(&d);
                        total = all.iter().map(|r| r.1).sum();
                        for (p, len) in all {
                            if total <= max_bytes {
                                break;
                            }
                            if std::fs::remove_file(&p).is_ok() {
                                total = total.saturating_sub(len);
                            }
                        }
                    }
                }
            })?;
        Ok(Recorder { tx, counters })
    }

    /// Queues a record; a full queue drops it (counted), never waits.
    pub(crate) fn record(&self, r: Record) {
        if let Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) = self.tx.try_send(r) {
            self.counters.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// What `/readyz` should say about recording, if anything.
    pub(crate) fn warning(&self) -> Option<String> {
        let e = self.counters.last_error.lock().ok()?.clone()?;
        Some(format!("recording failed (requests are not affected): {e}"))
    }

    /// (written, dropped, failed) for `/metrics`.
    pub(crate) fn counts(&self) -> (u64, u64, u64) {
        let c = &self.counters;
        (
            c.written.load(Ordering::Relaxed),
            c.dropped.load(Ordering::Relaxed),
            c.failed.load(Ordering::Relaxed),
        )
    }
}
