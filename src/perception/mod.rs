//! Perception: a decoded image → located tags, tag bundles and parts in the camera frame (threshold,
//! blobs, recognition, back-projection onto the work plane, tag-on-plane fits and silhouette fusion).
//! Uses `vision`, `parts`, `config` and `geometry`; no I/O.

mod analysis;
mod error;
mod input;
mod locate;
mod measure;
mod on_plane;
mod parallel;

pub use analysis::{
    analyze, analyze_encoded, overlay_png, overlay_png_at_most, Analysis, BlobVerdict, FoundPart, Outline,
    Verdict, MAX_OUTLINE_POINTS, SPLIT_AREA_RATIO, TOUCHING_AREA_RATIO,
};
pub use error::AnalyzeError;
pub use input::decode;
pub use locate::{locate, locate_encoded, locate_tags, Located, LocatedTag, StageTimings};
pub use measure::{back_project, camera_from_object, measure, LocalizeError, PlaneRegion};
pub use on_plane::{fuse_with_silhouette, tag_on_plane, PlanePose, PART_PIXEL_SIGMA};
