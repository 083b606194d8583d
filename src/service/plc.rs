//! The PLC pick flow, whatever carries it (`POST /v1/plc/pick`, Modbus registers): the answer store
//! decides whether a request is a retry, reused, busy or new; a new one runs in its own task
//! (bounded by `serve --plc-timeout-ms`), so a client that goes away still finds the answer when it
//! asks again. One motion per request.
//!
//! Retry safety (`plc_store`): the same request again (same camera, `seq`, target, joints, `fresh`,
//! within `serve --plc-replay-s`) returns the first answer's bytes, never a second motion; the same
//! `seq` with another request is `SEQ_REUSED`. With `serve --journal`, each answer is committed to
//! the journal before it is stored (and so before it is sent), and the journal's last answers are
//! read back at start-up: a retry after a restart gets the first answer's bytes.

pub use super::plc_store::{Ask, Slot, Stored};
use super::Service;
use crate::api;
use crate::error::ErrorCode;
use std::sync::Arc;
use std::time::Instant;

/// Where a PLC pick came from: its journal route.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Via {
    Http,
    Modbus,
}

impl Via {
    fn route(self) -> &'static str {
        match self {
            Via::Http => "plc",
            Via::Modbus => "modbus",
        }
    }
}

/// A PLC pick: what the store says of its request (its answer when it is a retry, running, reused,
/// busy), or it is started now in its own task. A camera the cell does not have is refused before
/// the store.
pub fn start(
    st: &Service,
    req: api::PlcRequest,
    started: Instant,
    via: Via,
) -> Result<(Ask, Slot), ErrorCode> {
    let cell = st.cell();
    let ask = Ask::of(&req, &cell).ok_or(if cell.cameras.is_empty() {
        ErrorCode::NotConfigured
    } else {
        ErrorCode::UnknownCamera
    })?;
    let slot = st.plc().begin(&ask, st.settings().plc_replay_max_age);
    if let Slot::Started = slot {
        let (st2, ask2) = (st.clone(), ask.clone());
        tokio::spawn(async move {
            let asked = req.clone();
            let (flat, text, taken) = run(&st2, req, started).await;
            if let Some(j) = st2.journal().cloned() {
                let row = journal_row(&st2, via, &flat, &text, &api::Asked::of_plc(&asked), taken);
                // Committed before the answer is stored (and sent): a retry after a restart finds it.
                let _ = tokio::task::spawn_blocking(move || j.write_sync(row)).await;
            }
            st2.plc().finish(
                &ask2,
                Stored {
                    text: text.into(),
                    flat,
                },
            );
        });
    }
    Ok((ask, slot))
}

/// The journal row of a PLC answer.
fn journal_row(
    st: &Service,
    via: Via,
    flat: &api::Flat,
    text: &str,
    asked: &api::Asked,
    taken: Taken,
) -> crate::journal::Record {
    let cell = st.cell();
    let hash = crate::pick::config_hash(&cell);
    let made = api::picking::Made {
        config_hash: &hash,
        files: &cell.hashes,
    };
    let row = api::picking::journal_row(made, via.route(), flat.message_or_ok(), text.to_string(), asked);
    let row = crate::journal::Record {
        seq: asked.seq,
        total_ms: Some(flat.ms as f64),
        ..row
    };
    match taken {
        Some((camera, frame_id, image)) => crate::journal::Record {
            camera: Some(camera),
            frame_id: Some(frame_id),
            ..row
        }
        .with_image(&image, st.recorder().is_some()),
        None => row,
    }
}

/// A refusal in the flat format, rendered for the cell in effect.
pub fn refusal(st: &Service, code: ErrorCode, seq: u64) -> String {
    let cell = st.cell();
    let layout = api::Layout::of(&cell);
    api::Flat::refusal(&layout, code, seq).render(&layout)
}

/// What the journal keeps of a PLC pick besides its answer: the camera, the frame's number and
/// its bytes (None when no frame was taken).
type Taken = Option<(String, u64, Arc<Vec<u8>>)>;

/// The frame a PLC pick works on: the latest fresh one of `id`, or with `fresh` the next one,
/// waited for up to 80 % of the PLC timeout.
async fn frame_for(st: &Service, id: &str, fresh: bool) -> Result<crate::cameras::Frame, api::Error> {
    let src = st.cameras().get(id)?.clone();
    if !fresh {
        return Ok(src.fresh()?);
    }
    let (after, wait) = (src.last_seq(), st.settings().plc_timeout.mul_f64(0.8));
    tokio::task::spawn_blocking(move || src.wait_newer(after, wait))
        .await
        .map_err(|e| api::Error::new(ErrorCode::Internal, format!("frame wait: {e}")))?
        .map_err(Into::into)
}

/// The plan of a PLC pick on the pool, as the flat answer, and what the journal keeps of it.
async fn plan_flat(
    st: &Service,
    req: &api::PlcRequest,
    layout: &api::Layout,
) -> Result<(api::Flat, (String, u64, Arc<Vec<u8>>)), api::Error> {
    let cell = st.cell();
    let id = req
        .camera
        .clone()
        .or_else(|| cell.cameras.first().map(|c| c.id.clone()))
        .ok_or_else(|| api::Error::new(ErrorCode::NotConfigured, "the cell has no camera"))?;
    let frame = frame_for(st, &id, req.fresh).await?;
    let taken = (id.clone(), frame.seq, frame.bytes.clone());
    let fields = api::PickFields {
        current_deg: req.current_deg.clone(),
        target: req.target.clone(),
        camera: Some(id),
        overlay: None,
    };
    let (bytes, lay, seq) = (frame.bytes.clone(), layout.clone(), req.seq);
    let (mut flat, timings) = st
        .on_pool(move |cell, det| {
            let plan = api::picking::plan(cell, det, &bytes, &fields)?;
            Ok((api::Flat::of_plan(&plan, cell, &lay, seq), plan.timings_ms))
        })
        .await?;
    st.record_stages(&timings);
    flat.frame_age_ms = frame.age().as_millis() as u64;
    Ok((flat, taken))
}

/// One PLC pick: the frame, the plan on the pool, the flat answer; the whole within
/// `serve --plc-timeout-ms` (else `TIMEOUT`).
async fn run(st: &Service, req: api::PlcRequest, started: Instant) -> (api::Flat, String, Taken) {
    let cell = st.cell();
    let layout = api::Layout::of(&cell);
    let seq = req.seq;
    let work = plan_flat(st, &req, &layout);
    let (mut flat, taken) = match tokio::time::timeout(st.settings().plc_timeout, work).await {
        Ok(Ok((f, t))) => (f, Some(t)),
        Ok(Err(e)) => (api::Flat::refusal(&layout, e.code, seq), None),
        Err(_) => (api::Flat::refusal(&layout, ErrorCode::Timeout, seq), None),
    };
    flat.ms = started.elapsed().as_millis() as u64;
    let text = flat.render(&layout);
    (flat, text, taken)
}

/// Why a PLC pick on `camera` (none: the cell's first) could not run now: no robot or camera
/// configured, or the camera's frame missing, stale or the camera down; None when it could.
pub fn problem(st: &Service, camera: Option<&str>) -> Option<ErrorCode> {
    let cell = st.cell();
    if cell.robot.is_none() {
        return Some(ErrorCode::NotConfigured);
    }
    let Some(id) = camera.or(cell.cameras.first().map(|c| c.id.as_str())) else {
        return Some(ErrorCode::NotConfigured);
    };
    match st.cameras().get(id) {
        Ok(s) => s.fresh().err().map(|e| e.code()),
        Err(e) => Some(e.code()),
    }
}

/// Waits for the answer of `ask` (ours, or the first call's when this is a retry), up to the PLC
/// timeout and a second; None beyond (the pick task bounds itself by the timeout: a last resort).
pub async fn answer_of(st: &Service, ask: &Ask) -> Option<Arc<Stored>> {
    let store = st.plc();
    let wait = st.settings().plc_timeout + std::time::Duration::from_secs(1);
    let until = tokio::time::Instant::now() + wait;
    loop {
        let notified = store.done.notified();
        tokio::pin!(notified);
        notified.as_mut().enable();
        if let Some(a) = store.answer_of(ask) {
            return Some(a);
        }
        if tokio::time::timeout_at(until, notified).await.is_err() {
            return None;
        }
    }
}
