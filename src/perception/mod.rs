//! Perception: a decoded image → located tags, tag bundles and parts in the camera frame (threshold,
//! blobs, recognition, back-projection onto the work plane, tag-on-plane fits and silhouette fusion).
//! Uses `vision`, `parts`, `config` and `geometry`; no I/O.

mod analysis;
mod flat;
mod locate;
mod measure;
mod parallel;

pub use analysis::{
    analyze, analyze_encoded, overlay_png, overlay_png_at_most, Analysis, AnalyzeError, BlobVerdict,
    FoundPart, Outline, Verdict, MAX_OUTLINE_POINTS, SPLIT_AREA_RATIO, TOUCHING_AREA_RATIO,
};
pub use flat::{fuse_with_silhouette, tag_on_plane, FlatPose, PART_PIXEL_SIGMA};
pub use locate::{decode, locate, locate_encoded, locate_tags, Located, LocatedTag, StageTimings};
pub use measure::{back_project, camera_from_object, measure, LocalizeError, PlaneRegion};
