//! `workcell tune`: the fastest tag-detector settings that still find every tag the most thorough
//! settings find, at the same corners, on a cell's own images.

use super::error::Error;
use crate::config::{Cell, TagSearch};
use crate::error::ErrorCode;
use crate::vision::{GreyImage, TagDetector};
use serde::Serialize;

/// One detector setting tried.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TuneCandidate {
    pub decimate: f32,
    pub min_white_black_diff: u8,
    /// `image` (whole image), `foreground` (around the threshold's foreground) or `candidates`
    /// (columns around the tags of a coarse pass at `coarse_decimate`).
    pub search: &'static str,
    pub coarse_decimate: Option<f32>,
    /// Median over the images of the detection stage's time (the best of three runs each), ms.
    pub tags_ms: f64,
    /// Every reference tag found (same id) with its corners within `corner_tolerance_px`.
    pub finds_every_tag: bool,
    /// The largest corner difference to the reference over every matched tag (px).
    pub max_corner_diff_px: f64,
    /// Reference tags missed, over all images.
    pub missed: usize,
}

/// The answer of `workcell tune`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TuneAnswer {
    pub images: usize,
    /// Tags the reference settings find over all images.
    pub reference_tags: usize,
    pub corner_tolerance_px: f64,
    /// The reference (decimate 1, `min_white_black_diff` 5, the whole image) and the cell's own
    /// settings, as candidates.
    pub reference: TuneCandidate,
    pub current: TuneCandidate,
    /// The fastest candidate that finds every tag (ties: the earlier in `candidates`); null when
    /// none but the reference does.
    pub recommended: Option<TuneCandidate>,
    /// Every candidate, fastest first.
    pub candidates: Vec<TuneCandidate>,
}

type Corners = Vec<(usize, [[f64; 2]; 4])>;

/// One detector setting: decimation, quad contrast, search and the coarse pass's decimation.
#[derive(Debug, Clone, Copy)]
struct Setting {
    decimate: f32,
    wbd: u8,
    search: TagSearch,
    coarse: Option<f32>,
}

/// Runs the cell's locate stage with the detector settings of `c` on `img`: the tags and the
/// detection time (best of three).
fn detect_with(cell: &Cell, det: &mut TagDetector, img: &GreyImage) -> Result<(Corners, f64), Error> {
    let plane = cell
        .camera_from_plane(None)
        .map_err(|e| Error::new(e.code(), e.to_string()))?;
    let mut best = f64::INFINITY;
    let mut tags = Vec::new();
    for _ in 0..3 {
        let l = crate::perception::locate(cell, det, img, &plane)
            .map_err(|e| Error::new(e.code(), e.to_string()))?;
        best = best.min(l.timings_ms.tags);
        tags = l.tags.iter().map(|t| (t.id, t.corners_px)).collect();
    }
    tags.sort_by(|a, b| a.0.cmp(&b.0).then(a.1[0][0].total_cmp(&b.1[0][0])));
    Ok((tags, best))
}

/// Tries decimate ∈ {1, 1.5, 2, 3, 4} × `min_white_black_diff` ∈ {5, 10, 20, 40} × search ∈ {image,
/// foreground, candidates with a coarse pass at 4, 6 or 8 (at least twice the decimation)} on `images` (decoded, the cell's size) and reports them against the reference.
/// Eye-in-hand cells are refused (their plane needs a capture pose per image).
pub fn tune(mut cell: Cell, images: &[GreyImage], corner_tolerance_px: f64) -> Result<TuneAnswer, Error> {
    check_request(&cell, images, corner_tolerance_px)?;
    // The cell's own settings, before the candidates overwrite them.
    let own = Setting {
        decimate: cell.tags.detector.decimate,
        wbd: cell.tags.detector.min_white_black_diff,
        search: cell.tags.search,
        coarse: cell.tags.detector.coarse_decimate,
    };
    let thorough = Setting {
        decimate: 1.0,
        wbd: 5,
        search: TagSearch::Image,
        coarse: None,
    };
    let (tags, reference_ms) = run(&mut cell, images, thorough)?;
    let reference = Reference {
        tags,
        corner_tolerance_px,
    };
    let mut candidates = Vec::new();
    for s in grid() {
        let (found, ms) = run(&mut cell, images, s)?;
        candidates.push(reference.judge(s, &found, ms));
    }
    let (found, ms) = run(&mut cell, images, own)?;
    let current = reference.judge(own, &found, ms);
    candidates.sort_by(|a, b| a.tags_ms.total_cmp(&b.tags_ms));
    let recommended = candidates.iter().find(|c| c.finds_every_tag).cloned();
    Ok(TuneAnswer {
        images: images.len(),
        reference_tags: reference.tags.iter().map(Vec::len).sum(),
        corner_tolerance_px,
        reference: reference.judge(thorough, &reference.tags, reference_ms),
        current,
        recommended,
        candidates,
    })
}

/// Refuses no images, a tolerance that is not a positive number, and an eye-in-hand cell.
fn check_request(cell: &Cell, images: &[GreyImage], corner_tolerance_px: f64) -> Result<(), Error> {
    if images.is_empty() {
        return Err(Error::new(ErrorCode::BadArgument, "no images given"));
    }
    if !(corner_tolerance_px.is_finite() && corner_tolerance_px > 0.0) {
        return Err(Error::new(
            ErrorCode::BadArgument,
            "--corner-tolerance-px must be > 0",
        ));
    }
    if cell.needs_capture_joints() {
        return Err(Error::new(
            ErrorCode::BadArgument,
            "tune needs a fixed camera (an eye-in-hand cell's plane depends on each image's capture pose)",
        ));
    }
    Ok(())
}

/// The settings tried, in order: decimation, then contrast, then search (image, foreground, then the
/// coarse passes at least twice the decimation).
fn grid() -> Vec<Setting> {
    let mut out = Vec::new();
    for decimate in [1.0f32, 1.5, 2.0, 3.0, 4.0] {
        for wbd in [5u8, 10, 20, 40] {
            let mut searches = vec![(TagSearch::Image, None), (TagSearch::Foreground, None)];
            for coarse in [4.0f32, 6.0, 8.0] {
                if coarse >= 2.0 * decimate {
                    searches.push((TagSearch::Candidates, Some(coarse)));
                }
            }
            for (search, coarse) in searches {
                out.push(Setting {
                    decimate,
                    wbd,
                    search,
                    coarse,
                });
            }
        }
    }
    out
}

/// Runs setting `s` (one detector thread) on every image: the tags of each and the median of the
/// detection times.
fn run(cell: &mut Cell, images: &[GreyImage], s: Setting) -> Result<(Vec<Corners>, f64), Error> {
    cell.tags.detector.decimate = s.decimate;
    cell.tags.detector.min_white_black_diff = s.wbd;
    cell.tags.detector.threads = 1;
    cell.tags.detector.coarse_decimate = s.coarse;
    cell.tags.search = s.search;
    let mut det = TagDetector::new(&cell.tags.detector).map_err(|e| Error::new(e.code(), e.to_string()))?;
    let mut all = Vec::with_capacity(images.len());
    let mut times = Vec::with_capacity(images.len());
    for img in images {
        crate::deadline::check("tuning").map_err(|e| Error::new(e.code(), e.to_string()))?;
        let (tags, ms) = detect_with(cell, &mut det, img)?;
        all.push(tags);
        times.push(ms);
    }
    times.sort_by(f64::total_cmp);
    Ok((all, times[times.len() / 2]))
}

/// What the reference settings find on each image, and how close a corner must come to count.
struct Reference {
    tags: Vec<Corners>,
    corner_tolerance_px: f64,
}

impl Reference {
    /// Setting `s` as a candidate: what it missed of the reference and its worst corner difference.
    fn judge(&self, s: Setting, found: &[Corners], ms: f64) -> TuneCandidate {
        let (mut missed, mut worst) = (0usize, 0.0f64);
        for (want, got) in self.tags.iter().zip(found) {
            for (id, corners) in want {
                let best = got
                    .iter()
                    .filter(|(g, _)| g == id)
                    .map(|(_, c)| {
                        (0..4)
                            .map(|k| (c[k][0] - corners[k][0]).hypot(c[k][1] - corners[k][1]))
                            .fold(0.0, f64::max)
                    })
                    .fold(f64::INFINITY, f64::min);
                if best.is_finite() {
                    worst = worst.max(best);
                }
                if best > self.corner_tolerance_px {
                    missed += 1;
                }
            }
        }
        TuneCandidate {
            decimate: s.decimate,
            min_white_black_diff: s.wbd,
            search: s.search.name(),
            coarse_decimate: s.coarse,
            tags_ms: ms,
            finds_every_tag: missed == 0,
            max_corner_diff_px: worst,
            missed,
        }
    }
}
