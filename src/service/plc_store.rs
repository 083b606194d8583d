//! The PLC answer store: one motion per request, whichever way it comes (HTTP or Modbus).
//!
//! A PLC retries a pick it got no answer to with the same `seq` and the same fields. So an answer is
//! replayed only for the **same request**: the same camera (stores are per camera), the same `seq`
//! and the same fingerprint (camera, target, current joints, `fresh`), and only while it is younger
//! than `serve --plc-replay-s` (60 s by default). The same `seq` with another request within that
//! time is refused `SEQ_REUSED` (nothing stored, nothing moved) — never the old answer; a `seq`
//! whose answer is older starts a new pick (a PLC whose counter restarted). At most
//! [`KEPT_ANSWERS`] answers are kept per camera; one pick runs per camera at a time (`BUSY` for
//! another seq on that camera).
//!
//! With `serve --journal`, the journal's last answers are read into the store once at start-up
//! (with their age), so a retry after a restart is answered from memory, never by a query on the
//! request's path.

use crate::api;
use crate::config::Cell;
use std::collections::{BTreeMap, VecDeque};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Answers kept per camera for retries and `GET /v1/plc/result`.
pub const KEPT_ANSWERS: usize = 64;

/// A stored answer: the flat text `/v1/plc/*` sends, and its numbers (the Modbus registers).
pub struct Stored {
    pub text: Arc<str>,
    pub flat: api::Flat,
}

/// What a PLC request is: its camera (resolved: none means the cell's first), its seq, and the
/// fingerprint of the fields a retry repeats — their canonical JSON itself, not a hash of it, so
/// that no other request can be made to match.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Ask {
    pub camera: String,
    pub seq: u64,
    pub fingerprint: Arc<str>,
}

impl Ask {
    /// The request's identity on `cell`; None when it names no camera of the cell (or the cell
    /// has none), which is answered without touching the store.
    pub fn of(req: &api::PlcRequest, cell: &Cell) -> Option<Ask> {
        let camera = match &req.camera {
            Some(c) => cell.cameras.iter().find(|k| &k.id == c)?.id.clone(),
            None => cell.cameras.first()?.id.clone(),
        };
        let key = serde_json::json!([camera, req.target, req.current_deg, req.fresh]).to_string();
        Some(Ask {
            fingerprint: key.into(),
            camera,
            seq: req.seq,
        })
    }
}

struct Entry {
    seq: u64,
    fingerprint: Arc<str>,
    at: Instant,
    answer: Arc<Stored>,
}

/// One camera's answers and its running pick.
#[derive(Default)]
struct Camera {
    running: Option<(u64, Arc<str>)>,
    answers: VecDeque<Entry>,
}

#[derive(Default)]
struct Inner {
    cameras: BTreeMap<String, Camera>,
    /// The last answered seq and its status (any camera).
    last: Option<(u64, u32)>,
}

/// What a pick request finds in the store.
pub enum Slot {
    /// The same request answered before (a retry): its answer.
    Stored(Arc<Stored>),
    /// This request is running (a retry): its answer comes.
    Running,
    /// The same seq with another request (camera, target, joints or `fresh` differ): refused.
    Reused,
    /// Another seq is running on this camera: refused, not stored (it can be sent again).
    Busy,
    /// Started now: the caller runs it and calls [`PlcStore::finish`].
    Started,
}

/// The PLC answers: per camera, the running pick and the stored answers.
#[derive(Default)]
pub struct PlcStore {
    inner: Mutex<Inner>,
    pub(crate) done: tokio::sync::Notify,
}

impl PlcStore {
    fn lock(&self) -> std::sync::MutexGuard<'_, Inner> {
        self.inner.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Takes `ask`: its answer when it is a retry of an answered request younger than `max_age`,
    /// else running, reused, busy, or started (marked running).
    pub fn begin(&self, ask: &Ask, max_age: Duration) -> Slot {
        let mut g = self.lock();
        let cam = g.cameras.entry(ask.camera.clone()).or_default();
        if let Some((seq, fp)) = &cam.running {
            if *seq == ask.seq {
                return if *fp == ask.fingerprint {
                    Slot::Running
                } else {
                    Slot::Reused
                };
            }
        }
        let recent = cam
            .answers
            .iter()
            .rev()
            .find(|e| e.seq == ask.seq && e.at.elapsed() <= max_age);
        if let Some(e) = recent {
            return if e.fingerprint == ask.fingerprint {
                Slot::Stored(e.answer.clone())
            } else {
                Slot::Reused
            };
        }
        if cam.running.is_some() {
            return Slot::Busy;
        }
        // A new pick of this seq: its older answer (beyond the window) is no answer to it, nor to
        // a read of the seq's result.
        cam.answers.retain(|e| e.seq != ask.seq);
        cam.running = Some((ask.seq, ask.fingerprint.clone()));
        Slot::Started
    }

    /// Stores the answer of a started `ask` (replacing one of the same seq) and wakes its waiters.
    pub fn finish(&self, ask: &Ask, answer: Stored) {
        let status = answer.flat.status;
        let mut g = self.lock();
        g.last = Some((ask.seq, status));
        let cam = g.cameras.entry(ask.camera.clone()).or_default();
        cam.keep(ask, Instant::now(), Arc::new(answer));
        if cam
            .running
            .as_ref()
            .is_some_and(|(s, f)| *s == ask.seq && *f == ask.fingerprint)
        {
            cam.running = None;
        }
        drop(g);
        self.done.notify_waiters();
    }

    /// The answer of exactly `ask` (seq and fingerprint), if stored.
    pub fn answer_of(&self, ask: &Ask) -> Option<Arc<Stored>> {
        let g = self.lock();
        let cam = g.cameras.get(&ask.camera)?;
        cam.answers
            .iter()
            .rev()
            .find(|e| e.seq == ask.seq && e.fingerprint == ask.fingerprint)
            .map(|e| e.answer.clone())
    }

    /// The newest stored answer of `seq` on `camera`, whatever its request or age (a read: the
    /// result block of Modbus, `GET /v1/plc/result`).
    pub fn stored(&self, camera: &str, seq: u64) -> Option<Arc<Stored>> {
        let g = self.lock();
        let cam = g.cameras.get(camera)?;
        cam.answers
            .iter()
            .rev()
            .find(|e| e.seq == seq)
            .map(|e| e.answer.clone())
    }

    /// The seq being picked on `camera` now.
    pub fn running(&self, camera: &str) -> Option<u64> {
        self.lock().cameras.get(camera)?.running.as_ref().map(|r| r.0)
    }

    /// Whether any camera has a pick running, and the last answered seq and status.
    pub fn status(&self) -> (bool, Option<(u64, u32)>) {
        let g = self.lock();
        (g.cameras.values().any(|c| c.running.is_some()), g.last)
    }

    /// The journal's last PLC answers (newest first) into the store, with their age; those older
    /// than `max_age`, of no camera of `cell`, or not parseable are left out.
    pub fn preload(&self, cell: &Cell, rows: &[crate::journal::PlcAnswer], max_age: Duration) {
        let layout = api::Layout::of(cell);
        let now_ms = crate::journal::Journal::now_ms();
        let mut g = self.lock();
        for row in rows.iter().rev() {
            let age = Duration::from_millis(now_ms.saturating_sub(row.time_ms).max(0) as u64);
            let (Some(at), true) = (Instant::now().checked_sub(age), age <= max_age) else {
                continue;
            };
            let Some(ask) = journaled_ask(&row.request, row.seq, cell) else {
                continue;
            };
            let Some(flat) = api::Flat::parse(&row.answer, &layout) else {
                continue;
            };
            let answer = Arc::new(Stored {
                text: row.answer.as_str().into(),
                flat,
            });
            let cam = g.cameras.entry(ask.camera.clone()).or_default();
            cam.keep(&ask, at, answer);
        }
    }
}

impl Camera {
    /// Keeps `ask`'s answer (replacing one of the same seq), the oldest dropped beyond
    /// [`KEPT_ANSWERS`].
    fn keep(&mut self, ask: &Ask, at: Instant, answer: Arc<Stored>) {
        self.answers.retain(|e| e.seq != ask.seq);
        self.answers.push_back(Entry {
            seq: ask.seq,
            fingerprint: ask.fingerprint.clone(),
            at,
            answer,
        });
        while self.answers.len() > KEPT_ANSWERS {
            self.answers.pop_front();
        }
    }
}

/// The identity of a journaled PLC request (the JSON `service::plc` journals, `api::Asked`).
fn journaled_ask(request: &str, seq: u64, cell: &Cell) -> Option<Ask> {
    let v: serde_json::Value = serde_json::from_str(request).ok()?;
    let text = |k: &str| v.get(k).and_then(|x| x.as_str()).map(str::to_string);
    let req = api::PlcRequest {
        camera: text("camera"),
        seq,
        target: text("target"),
        current_deg: v.get("current_deg").filter(|x| !x.is_null()).cloned(),
        fresh: v.get("fresh").and_then(|x| x.as_bool()).unwrap_or(false),
    };
    Ask::of(&req, cell)
}
