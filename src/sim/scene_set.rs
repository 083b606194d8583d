//! `workcell render`: a scene file → images and their ground-truth sidecars in a folder.

use super::render::{random_placements, render_with_tags, RenderError, Rng, SceneFile, Stage};
use crate::error::ErrorCode;
use std::path::{Path, PathBuf};

/// Why a scene set was not rendered.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SetError {
    #[error("{path}: {reason}")]
    Io { path: String, reason: String },
    #[error("{file}: {reason}")]
    Scene { file: String, reason: String },
    #[error(transparent)]
    Cell(#[from] crate::config::CellError),
    #[error(transparent)]
    Render(#[from] RenderError),
}

impl SetError {
    pub fn code(&self) -> ErrorCode {
        match self {
            SetError::Io { .. } => ErrorCode::BadArgument,
            SetError::Scene { .. } | SetError::Cell(_) => ErrorCode::BadConfig,
            SetError::Render(e) => e.code(),
        }
    }
}

impl RenderError {
    pub fn code(&self) -> ErrorCode {
        match self {
            RenderError::UnknownPart(_) | RenderError::Bad(_) => ErrorCode::BadInput,
            RenderError::Camera(_) => ErrorCode::BadConfig,
            RenderError::Vision(e) => e.code(),
        }
    }
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> SetError + '_ {
    move |e| SetError::Io {
        path: path.display().to_string(),
        reason: e.to_string(),
    }
}

/// Renders `count` images with random placements (or, without `count`, one image of the scene's own
/// objects) into `out`: `scene_SEED_KKKK.png|jpg` and `scene_SEED_KKKK.json` each. Returns the image
/// paths in order. The same scene and seed give the same bytes.
pub fn render_set(
    scene: &Path,
    out: &Path,
    count: Option<usize>,
    seed: u64,
) -> Result<Vec<PathBuf>, SetError> {
    let text = std::fs::read_to_string(scene).map_err(io(scene))?;
    let sf: SceneFile = toml::from_str(&text).map_err(|e| SetError::Scene {
        file: scene.display().to_string(),
        reason: e.message().to_string(),
    })?;
    let cell_path = scene.parent().unwrap_or(Path::new(".")).join(&sf.cell);
    let cell = crate::config::Cell::load(&cell_path)?;
    let capture = match (&sf.capture_deg, &cell.robot) {
        (Some(q), Some(rc)) if q.len() == rc.robot.dof() => Some(rc.robot.joints_from_user(q)),
        (Some(q), _) => {
            return Err(SetError::Scene {
                file: scene.display().to_string(),
                reason: format!(
                    "capture_deg has {} values; the cell's robot has other joints",
                    q.len()
                ),
            })
        }
        (None, _) => None,
    };
    let stage = Stage::at(&cell, capture.as_deref())?;
    std::fs::create_dir_all(out).map_err(io(out))?;
    let mut rng = Rng::new(seed);
    let mut written = Vec::new();
    for k in 0..count.unwrap_or(1) {
        let placements = if count.is_some() {
            random_placements(
                &cell.parts,
                sf.random.parts_per_image,
                sf.random.half_extent_m,
                sf.random.gap_m,
                &mut rng,
            )
        } else {
            sf.objects.clone()
        };
        let (img, mut truth) = render_with_tags(
            &stage,
            &placements,
            &sf.tags,
            cell.tags.detector.family,
            &sf.look,
            seed * 1_000_003 + k as u64,
        )?;
        truth.capture_deg = sf.capture_deg.clone();
        let (ext, bytes) = if sf.look.jpeg_quality > 0 {
            ("jpg", crate::vision::encode_jpeg(&img, sf.look.jpeg_quality))
        } else {
            ("png", crate::vision::encode_png(&img))
        };
        let bytes = bytes.map_err(RenderError::from)?;
        let stem = format!("scene_{seed}_{k:04}");
        let ip = out.join(format!("{stem}.{ext}"));
        std::fs::write(&ip, bytes).map_err(io(&ip))?;
        let jp = out.join(format!("{stem}.json"));
        let json = serde_json::to_string_pretty(&truth).map_err(|e| SetError::Io {
            path: jp.display().to_string(),
            reason: e.to_string(),
        })?;
        std::fs::write(&jp, json).map_err(io(&jp))?;
        written.push(ip);
    }
    Ok(written)
}
