//! `[tags]`: detector settings, sizes, corner noise, plane prior, search window, bundles.

use super::raw::RawTags;
use super::{CellError, KeyErr, TagsConfig};
use crate::geometry::frames::Transform;

/// The validated tag settings (the library's defaults without a `[tags]` table).
pub(super) fn tags_config(raw: Option<RawTags>, at: &KeyErr) -> Result<TagsConfig, CellError> {
    let key_err = |key: &str, reason: String| at.err(key, reason);
    Ok(match raw {
        None => TagsConfig::default(),
        Some(t) => {
            let size_ok = |v: f64| v.is_finite() && v > 0.0 && v < 10.0;
            if let Some(d) = t.default_size_m {
                if !size_ok(d) {
                    return Err(key_err(
                        "tags.default_size_m",
                        format!("must be in (0, 10) m, got {d}"),
                    ));
                }
            }
            let mut sizes = std::collections::BTreeMap::new();
            for (k, v) in &t.sizes {
                let id: usize = k
                    .parse()
                    .map_err(|_| key_err(&format!("tags.sizes.{k}"), "keys are tag ids".into()))?;
                if !size_ok(*v) {
                    return Err(key_err(
                        &format!("tags.sizes.{k}"),
                        format!("must be in (0, 10) m, got {v}"),
                    ));
                }
                sizes.insert(id, *v);
            }
            if let Some(s) = t.corner_sigma_px {
                if !(s.is_finite() && s > 0.0) {
                    return Err(key_err("tags.corner_sigma_px", format!("must be > 0, got {s}")));
                }
            }
            let detector = crate::vision::DetectorConfig {
                family: crate::vision::TagFamily::parse(&t.family)
                    .map_err(|e| key_err("tags.family", e.to_string()))?,
                decimate: t.decimate,
                sigma: t.sigma,
                refine_edges: t.refine_edges,
                max_hamming: t.max_hamming,
                threads: t.threads,
                min_white_black_diff: t.min_white_black_diff,
            };
            crate::vision::TagDetector::new(&detector).map_err(|e| key_err("tags", e.to_string()))?;
            let mut bundles = Vec::new();
            for b in t.bundles {
                let mut tags_v = Vec::new();
                for bt in b.tags {
                    if !size_ok(bt.size_m) {
                        return Err(key_err(
                            &format!("tags.bundles.{}.size_m", b.name),
                            format!("got {}", bt.size_m),
                        ));
                    }
                    let tf = Transform::from_nested(&bt.bundle_from_tag).map_err(|e| {
                        key_err(&format!("tags.bundles.{}.bundle_from_tag", b.name), e.to_string())
                    })?;
                    tags_v.push((bt.id, bt.size_m, tf));
                }
                bundles.push(crate::vision::tags::Bundle {
                    name: b.name,
                    tags: tags_v,
                });
            }
            let search_foreground = match t.search.as_str() {
                "image" => false,
                "foreground" => true,
                other => {
                    return Err(key_err(
                        "tags.search",
                        format!("`{other}`: use \"image\" or \"foreground\""),
                    ))
                }
            };
            TagsConfig {
                detector,
                default_size_m: t.default_size_m,
                sizes,
                corner_sigma_px: t.corner_sigma_px,
                on_plane: t.on_plane,
                search_foreground,
                bundles,
            }
        }
    })
}
