//! Tags and parts of one request on two threads, when the pool lends the request a second core
//! ([`crate::vision::TagDetector::threads`] ≥ 2): this thread detects the tags while a helper
//! thresholds the image, labels it and examines its blobs; once the tags are known, this thread
//! labels the mask with the tags' squares filled in and shares the remaining blobs with the helper.
//!
//! The answer equals one thread's ([`super::analysis::analyze_mask`] after the tags): a blob's
//! outcome depends on nothing but its own pixels, so an outcome the helper found for a blob of the
//! unfilled mask holds for the same blob (same contours) after filling; blobs the tags change, and
//! the tags' own blobs, are the only ones treated differently, and those are examined (or given
//! verdict `tag`) exactly as one thread would.
//!
//! Work sharing: each blob of the unfilled mask has a state — free, taken (by whichever thread
//! claimed it first) or cancelled (no blob of the filled mask is the same: the helper skips it).
//! Outcomes the helper finishes are handed over through a mutex; a helper that stops (an error, or
//! a panic) leaves its unfinished blobs to this thread, which never waits on a helper that is gone.

use super::analysis::{
    assemble, fill_tags, mask_blobs, outcome, same_blob, within_tag, Analysis, Outcome, Refine,
};
use super::error::AnalyzeError;
use super::input::check_edges;
use crate::config::Cell;
use crate::geometry::frames::{Camera, Plane, Transform};
use crate::vision::blobs::Blob;
use crate::vision::threshold::{self, Segmented};
use crate::vision::{GreyImage, TagDetection, TagDetector, VisionError};
use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::{Condvar, Mutex, OnceLock};

/// What a blob of the filled mask is to the work sharing.
enum Kind {
    /// Inside a detected tag's outline: verdict `tag`, not examined.
    Tag,
    /// The same blob as this one of the unfilled mask: its outcome is shared.
    Twin(usize),
    /// Changed by the fill: examined here.
    New,
}

const FREE: u8 = 0;
const TAKEN: u8 = 1;
const CANCELLED: u8 = 2;

/// The blobs of the unfilled mask, each with its claim state.
struct Speculation {
    blobs: Vec<Blob>,
    state: Vec<AtomicU8>,
}

/// An outcome the helper finished (or the error it stopped on), by blob of the unfilled mask.
type Finished = Vec<Option<Result<Outcome, AnalyzeError>>>;

/// Outcomes the helper finished, and whether it has stopped.
struct Handover {
    done: Mutex<(Finished, bool)>,
    ready: Condvar,
}

/// What [`tags_and_parts`] found: the segmentation, the tags, the analysis (with the tags' squares
/// filled in) and the wall time of each side (ms; they overlap).
pub(super) struct Found {
    pub dets: Vec<TagDetection>,
    pub analysis: Analysis,
    pub tags_ms: f64,
    pub parts_ms: f64,
}

/// The helper threads (one per core beyond the first, started once): persistent, so a request's
/// parts side starts on a warm thread the scheduler keeps on another core, instead of a new thread
/// per request.
fn helper_pool() -> Result<&'static rayon_core::ThreadPool, AnalyzeError> {
    static POOL: OnceLock<Result<rayon_core::ThreadPool, String>> = OnceLock::new();
    POOL.get_or_init(|| {
        let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(2);
        rayon_core::ThreadPoolBuilder::new()
            .num_threads(cores.saturating_sub(1).max(1))
            .thread_name(|i| format!("workcell-parts-{i}"))
            .build()
            .map_err(|e| e.to_string())
    })
    .as_ref()
    .map_err(|e| AnalyzeError::Vision(VisionError::Backend(format!("helper threads: {e}"))))
}

fn ms_since(t: std::time::Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// What the two threads of one request share: the segmentation, the speculation over the unfilled
/// mask's blobs, and the outcomes handed over.
struct Shared {
    seg: OnceLock<Result<(Segmented, Refine), AnalyzeError>>,
    spec: OnceLock<Result<Speculation, AnalyzeError>>,
    handover: Handover,
}

/// The request both threads work on: the cell, the image and the work plane as seen in it.
#[derive(Clone, Copy)]
struct Request<'a> {
    cell: &'a Cell,
    img: &'a GreyImage,
    camera_from_plane: &'a Transform<Camera, Plane>,
}

impl Request<'_> {
    /// One blob's [`outcome`], measured on `level_img` (the image the level was found on).
    fn outcome(&self, level_img: &GreyImage, refine: Refine, b: &Blob) -> Result<Outcome, AnalyzeError> {
        outcome(self.cell, self.camera_from_plane, level_img, refine, b)
    }
}

/// Per blob of the filled mask: its outcome (`Some(None)` for a tag's blob), or None while the
/// helper's is awaited.
type Outcomes = Vec<Option<Option<Outcome>>>;

/// Sets what the helper publishes when it leaves without having done so (a panic): the waiting
/// thread then sees an error or a stopped helper instead of waiting for ever.
struct Publish<'a>(&'a Shared);

impl Drop for Publish<'_> {
    fn drop(&mut self) {
        let gone = || AnalyzeError::Vision(VisionError::Backend("the part analysis thread stopped".into()));
        let _ = self.0.seg.set(Err(gone()));
        let _ = self.0.spec.set(Err(gone()));
        if let Ok(mut d) = self.0.handover.done.lock() {
            d.1 = true;
        }
        self.0.handover.ready.notify_all();
    }
}

/// Tags on this thread (the detector at one thread fewer than it was lent), parts on a helper,
/// the remaining blobs shared; see the module's documentation. Errors as one thread would report
/// them: the segmentation's first, then the detector's, then the analysis's.
pub(super) fn tags_and_parts(
    cell: &Cell,
    detector: &mut TagDetector,
    img: &GreyImage,
    camera_from_plane: &Transform<Camera, Plane>,
) -> Result<Found, AnalyzeError> {
    let req = Request {
        cell,
        img,
        camera_from_plane,
    };
    let shared = Shared {
        seg: OnceLock::new(),
        spec: OnceLock::new(),
        handover: Handover {
            done: Mutex::new((Vec::new(), false)),
            ready: Condvar::new(),
        },
    };
    let deadline = crate::deadline::deadline();
    let t0 = std::time::Instant::now();
    let threads = detector.threads();
    helper_pool()?.in_place_scope(|scope| {
        scope.spawn(|_| {
            let _budget = deadline.map(crate::deadline::start);
            let _publish = Publish(&shared);
            speculate(req, &shared);
        });

        let t = std::time::Instant::now();
        detector.use_threads(threads.saturating_sub(1));
        let dets = detector.detect(img);
        detector.use_threads(threads);
        let tags_ms = ms_since(t);
        let (dets, analysis) = parts_after_tags(req, &shared, dets)?;
        Ok(Found {
            dets,
            analysis,
            tags_ms,
            parts_ms: ms_since(t0),
        })
    })
}

/// The helper's side: thresholds the image and labels the unfilled mask (publishing both), then
/// examines every blob this thread has not claimed first, handing each outcome over.
fn speculate(req: Request, shared: &Shared) {
    let v = &req.cell.vision;
    let s = threshold::segment(req.img, v.threshold, v.invert, v.background.as_deref())
        .map_err(AnalyzeError::from)
        .and_then(|s| {
            check_edges(req.cell, &s.mask)?;
            let refine = Refine::of(&s);
            Ok((s, refine))
        });
    let _ = shared.seg.set(s);
    let Some(Ok((s, refine))) = shared.seg.get() else {
        return;
    };
    let sp = mask_blobs(req.cell, &s.mask).map(|blobs| Speculation {
        state: blobs.iter().map(|_| AtomicU8::new(FREE)).collect(),
        blobs,
    });
    if let Ok(sp) = &sp {
        if let Ok(mut d) = shared.handover.done.lock() {
            d.0 = sp.blobs.iter().map(|_| None).collect();
        }
    }
    let _ = shared.spec.set(sp);
    let Some(Ok(sp)) = shared.spec.get() else {
        return;
    };
    let level_img = s.flattened.as_ref().unwrap_or(req.img);
    for (j, b) in sp.blobs.iter().enumerate() {
        if sp.state[j]
            .compare_exchange(FREE, TAKEN, Ordering::AcqRel, Ordering::Acquire)
            .is_err()
        {
            continue;
        }
        let r = req.outcome(level_img, *refine, b);
        let failed = r.is_err();
        if let Ok(mut d) = shared.handover.done.lock() {
            d.0[j] = Some(r);
        }
        shared.handover.ready.notify_all();
        if failed {
            // This thread's budget ran out: the other thread reports it.
            break;
        }
    }
}

/// This thread's side once the tags are known (`dets`): the mask with the tags' squares filled in,
/// its blobs sorted into kinds, their outcomes found here or taken from the helper, and the analysis.
fn parts_after_tags(
    req: Request,
    shared: &Shared,
    dets: Result<Vec<TagDetection>, VisionError>,
) -> Result<(Vec<TagDetection>, Analysis), AnalyzeError> {
    let (s, refine) = match shared.seg.wait() {
        Ok(x) => x,
        Err(e) => return Err(e.clone()),
    };
    let dets = match dets {
        Ok(d) => d,
        Err(e) => {
            if let Ok(sp) = shared.spec.wait() {
                cancel_all(sp);
            }
            return Err(e.into());
        }
    };
    crate::deadline::check("tag detection")?;
    let quads: Vec<[[f64; 2]; 4]> = dets.iter().map(|d| d.corners_px).collect();
    let mut mask = s.mask.clone();
    fill_tags(&mut mask, &quads);
    let blobs = mask_blobs(req.cell, &mask);
    let sp = match shared.spec.wait() {
        Ok(sp) => sp,
        Err(e) => return Err(e.clone()),
    };
    let blobs = match blobs {
        Ok(b) => b,
        Err(e) => {
            cancel_all(sp);
            return Err(e);
        }
    };
    let kinds = classify(req.cell, sp, &blobs, &quads);
    let level_img = s.flattened.as_ref().unwrap_or(req.img);
    let (mut outcomes, waiting) = examine_own(req, level_img, *refine, sp, &blobs, &kinds)?;
    for (i, j) in waiting {
        let got = handed_over(&shared.handover, j)?;
        // A helper that stopped without this blob's outcome left it to this thread.
        let r = got.unwrap_or_else(|| req.outcome(level_img, *refine, &blobs[i]));
        outcomes[i] = Some(Some(r?));
    }
    let outcomes = outcomes.into_iter().map(|o| o.flatten()).collect();
    let mut analysis = assemble(level_img, *refine, blobs, outcomes, mask);
    analysis.segmentation = s.method;
    Ok((dets, analysis))
}

/// Cancels every blob of the speculation not yet claimed (this thread leaves with an error).
fn cancel_all(sp: &Speculation) {
    for st in &sp.state {
        let _ = st.compare_exchange(FREE, CANCELLED, Ordering::AcqRel, Ordering::Acquire);
    }
}

/// What each final blob is: a tag's, the twin of a blob of the unfilled mask, or new (changed by the
/// fill); blobs of the unfilled mask without a twin are cancelled.
fn classify(cell: &Cell, sp: &Speculation, blobs: &[Blob], quads: &[[[f64; 2]; 4]]) -> Vec<Kind> {
    let mut has_twin = vec![false; sp.blobs.len()];
    let kinds: Vec<Kind> = blobs
        .iter()
        .map(|b| {
            if within_tag(cell, b, quads) {
                return Kind::Tag;
            }
            match (0..sp.blobs.len()).find(|&j| !has_twin[j] && same_blob(&sp.blobs[j], b)) {
                Some(j) => {
                    has_twin[j] = true;
                    Kind::Twin(j)
                }
                None => Kind::New,
            }
        })
        .collect();
    for (j, st) in sp.state.iter().enumerate() {
        if !has_twin[j] {
            let _ = st.compare_exchange(FREE, CANCELLED, Ordering::AcqRel, Ordering::Acquire);
        }
    }
    kinds
}

/// The outcomes this thread finds: new blobs and the twins it claims first (a tag's blob has none);
/// the twins the helper took are left open and listed as (blob, twin) to wait for.
fn examine_own(
    req: Request,
    level_img: &GreyImage,
    refine: Refine,
    sp: &Speculation,
    blobs: &[Blob],
    kinds: &[Kind],
) -> Result<(Outcomes, Vec<(usize, usize)>), AnalyzeError> {
    let mut outcomes: Outcomes = Vec::with_capacity(blobs.len());
    let mut waiting = Vec::new();
    for (i, (b, kind)) in blobs.iter().zip(kinds).enumerate() {
        let mine = match *kind {
            Kind::Tag => {
                outcomes.push(Some(None));
                continue;
            }
            Kind::New => true,
            Kind::Twin(j) => {
                let claimed = sp.state[j].compare_exchange(FREE, TAKEN, Ordering::AcqRel, Ordering::Acquire);
                if claimed.is_err() {
                    waiting.push((i, j));
                }
                claimed.is_ok()
            }
        };
        if mine {
            match req.outcome(level_img, refine, b) {
                Ok(o) => outcomes.push(Some(Some(o))),
                Err(e) => {
                    cancel_all(sp);
                    return Err(e);
                }
            }
        } else {
            outcomes.push(None);
        }
    }
    Ok((outcomes, waiting))
}

/// Waits for the helper's outcome of blob `j` of the unfilled mask; None when the helper stopped
/// without it.
fn handed_over(handover: &Handover, j: usize) -> Result<Option<Result<Outcome, AnalyzeError>>, AnalyzeError> {
    let poisoned = || AnalyzeError::Vision(VisionError::Backend("part analysis handover poisoned".into()));
    let Ok(mut d) = handover.done.lock() else {
        return Err(poisoned());
    };
    loop {
        if let Some(r) = d.0[j].take() {
            return Ok(Some(r));
        }
        if d.1 {
            return Ok(None);
        }
        d = match handover.ready.wait(d) {
            Ok(d) => d,
            Err(_) => return Err(poisoned()),
        };
    }
}
