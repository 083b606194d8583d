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
    assemble, check_edges, fill_tags, mask_blobs, outcome, same_blob, within_tag, Analysis, AnalyzeError,
    Outcome, Refine,
};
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

/// Sets what the helper publishes when it leaves without having done so (a panic): the waiting
/// thread then sees an error or a stopped helper instead of waiting for ever.
struct Publish<'a> {
    seg: &'a OnceLock<Result<(Segmented, Refine), AnalyzeError>>,
    spec: &'a OnceLock<Result<Speculation, AnalyzeError>>,
    handover: &'a Handover,
}

impl Drop for Publish<'_> {
    fn drop(&mut self) {
        let gone = || AnalyzeError::Vision(VisionError::Backend("the part analysis thread stopped".into()));
        let _ = self.seg.set(Err(gone()));
        let _ = self.spec.set(Err(gone()));
        if let Ok(mut d) = self.handover.done.lock() {
            d.1 = true;
        }
        self.handover.ready.notify_all();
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
    let v = &cell.vision;
    let seg: OnceLock<Result<(Segmented, Refine), AnalyzeError>> = OnceLock::new();
    let spec: OnceLock<Result<Speculation, AnalyzeError>> = OnceLock::new();
    let handover = Handover {
        done: Mutex::new((Vec::new(), false)),
        ready: Condvar::new(),
    };
    let deadline = crate::budget::deadline();
    let t0 = std::time::Instant::now();
    let threads = detector.threads();
    helper_pool()?.in_place_scope(|scope| {
        scope.spawn(|_| {
            let _budget = deadline.map(crate::budget::start);
            let _publish = Publish {
                seg: &seg,
                spec: &spec,
                handover: &handover,
            };
            let s = threshold::segment(img, v.threshold, v.invert, v.background.as_deref())
                .map_err(AnalyzeError::from)
                .and_then(|s| {
                    check_edges(cell, &s.mask)?;
                    let refine = Refine::of(&s);
                    Ok((s, refine))
                });
            let _ = seg.set(s);
            let Some(Ok((s, refine))) = seg.get() else {
                return;
            };
            let sp = mask_blobs(cell, &s.mask).map(|blobs| Speculation {
                state: blobs.iter().map(|_| AtomicU8::new(FREE)).collect(),
                blobs,
            });
            if let Ok(sp) = &sp {
                if let Ok(mut d) = handover.done.lock() {
                    d.0 = sp.blobs.iter().map(|_| None).collect();
                }
            }
            let _ = spec.set(sp);
            let Some(Ok(sp)) = spec.get() else {
                return;
            };
            let level_img = s.flattened.as_ref().unwrap_or(img);
            for (j, b) in sp.blobs.iter().enumerate() {
                if sp.state[j]
                    .compare_exchange(FREE, TAKEN, Ordering::AcqRel, Ordering::Acquire)
                    .is_err()
                {
                    continue;
                }
                let r = outcome(cell, camera_from_plane, level_img, *refine, b);
                let failed = r.is_err();
                if let Ok(mut d) = handover.done.lock() {
                    d.0[j] = Some(r);
                }
                handover.ready.notify_all();
                if failed {
                    // This thread's budget ran out: the other thread reports it.
                    break;
                }
            }
        });

        let t = std::time::Instant::now();
        detector.use_threads(threads.saturating_sub(1));
        let dets = detector.detect(img);
        detector.use_threads(threads);
        let tags_ms = ms_since(t);
        let cancel_all = |sp: &Speculation| {
            for st in &sp.state {
                let _ = st.compare_exchange(FREE, CANCELLED, Ordering::AcqRel, Ordering::Acquire);
            }
        };
        let (s, refine) = match seg.wait() {
            Ok(x) => x,
            Err(e) => return Err(e.clone()),
        };
        let dets = match dets {
            Ok(d) => d,
            Err(e) => {
                if let Ok(sp) = spec.wait() {
                    cancel_all(sp);
                }
                return Err(e.into());
            }
        };
        crate::budget::check("tag detection")?;
        let quads: Vec<[[f64; 2]; 4]> = dets.iter().map(|d| d.corners_px).collect();
        let mut mask = s.mask.clone();
        fill_tags(&mut mask, &quads);
        let blobs = mask_blobs(cell, &mask);
        let sp = match spec.wait() {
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
        // What each final blob is: a tag's, the twin of a blob of the unfilled mask, or new (changed
        // by the fill); blobs of the unfilled mask without a twin are cancelled.
        let mut has_twin = vec![false; sp.blobs.len()];
        let kinds: Vec<Kind> = blobs
            .iter()
            .map(|b| {
                if within_tag(cell, b, &quads) {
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
        let level_img = s.flattened.as_ref().unwrap_or(img);
        let mut outcomes: Vec<Option<Option<Outcome>>> = Vec::with_capacity(blobs.len());
        let mut waiting = Vec::new();
        for (i, (b, kind)) in blobs.iter().zip(&kinds).enumerate() {
            let mine = match *kind {
                Kind::Tag => {
                    outcomes.push(Some(None));
                    continue;
                }
                Kind::New => true,
                Kind::Twin(j) => {
                    let claimed =
                        sp.state[j].compare_exchange(FREE, TAKEN, Ordering::AcqRel, Ordering::Acquire);
                    if claimed.is_err() {
                        waiting.push((i, j));
                    }
                    claimed.is_ok()
                }
            };
            if mine {
                match outcome(cell, camera_from_plane, level_img, *refine, b) {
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
        for (i, j) in waiting {
            let got = {
                let Ok(mut d) = handover.done.lock() else {
                    return Err(AnalyzeError::Vision(VisionError::Backend(
                        "part analysis handover poisoned".into(),
                    )));
                };
                loop {
                    if let Some(r) = d.0[j].take() {
                        break Some(r);
                    }
                    if d.1 {
                        break None;
                    }
                    d = match handover.ready.wait(d) {
                        Ok(d) => d,
                        Err(_) => {
                            return Err(AnalyzeError::Vision(VisionError::Backend(
                                "part analysis handover poisoned".into(),
                            )))
                        }
                    };
                }
            };
            // A helper that stopped without this blob's outcome left it to this thread.
            let r = got.unwrap_or_else(|| outcome(cell, camera_from_plane, level_img, *refine, &blobs[i]));
            outcomes[i] = Some(Some(r?));
        }
        let outcomes = outcomes.into_iter().map(|o| o.flatten()).collect();
        let mut analysis = assemble(level_img, *refine, blobs, outcomes, mask);
        analysis.segmentation = s.method;
        Ok(Found {
            dets,
            analysis,
            tags_ms,
            parts_ms: ms_since(t0),
        })
    })
}
