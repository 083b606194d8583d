//! The one parser of calibration-board descriptions, shared by the CLI flags and the HTTP request:
//! a [`BoardSpec`] (strings and optional numbers, as given) → a validated [`Board`].

use super::camera::{ArucoDictionary, Board};
use crate::error::ErrorCode;
use crate::vision::TagFamily;

/// Board kinds, as spelled on the wire and on the command line.
pub const BOARD_KINDS: [&str; 5] = [
    "chessboard",
    "apriltag_grid",
    "circles_grid",
    "asymmetric_circles_grid",
    "charuco",
];

/// Inner corners (chessboard) or tags (grid) per side: 2 to this.
pub const MAX_BOARD_SIDE: u32 = 100;

/// Board lengths (square, tag side, pitch) outside this are typing mistakes, not boards: a 1e-12 m
/// square was once accepted and gave wrong intrinsics, 1e-300 an OpenCV fault (0.1 mm – 10 m).
pub const MIN_LENGTH_M: f64 = 1e-4;
pub const MAX_LENGTH_M: f64 = 10.0;

/// A board as the user describes it.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct BoardSpec {
    /// One of [`BOARD_KINDS`] (`-` for `_` is accepted).
    pub kind: String,
    /// Inner corners (chessboard), tags (AprilTag grid), circles (circle grids) or squares (ChArUco):
    /// columns, rows.
    pub cols: u32,
    pub rows: u32,
    /// Circle grids: the centre spacing (m; asymmetric: between rows).
    pub spacing_m: Option<f64>,
    /// ChArUco: marker side (m, smaller than `square_m`) and dictionary (default DICT_5X5_100).
    pub marker_m: Option<f64>,
    pub dictionary: Option<String>,
    /// Chessboard square side (m).
    pub square_m: Option<f64>,
    /// AprilTag grid: tag side and centre pitch (m), family name.
    pub tag_size_m: Option<f64>,
    pub pitch_m: Option<f64>,
    pub family: Option<String>,
}

/// Why a board description was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BoardError {
    #[error("board `{0}`: use chessboard, apriltag_grid, circles_grid, asymmetric_circles_grid or charuco")]
    UnknownBoard(String),
    #[error("ChArUco: {0}")]
    Charuco(String),
    #[error("board size {cols}×{rows}: each side must be 2–{MAX_BOARD_SIDE}")]
    BadSize { cols: u32, rows: u32 },
    #[error("`{0}` is not COLSxROWS (e.g. 9x6)")]
    BadSizeText(String),
    #[error("{0} (m, {MIN_LENGTH_M} to {MAX_LENGTH_M}) is required for this board")]
    Missing(&'static str),
    #[error("{0} must be finite")]
    NotFinite(&'static str),
    #[error("{name} must be {MIN_LENGTH_M} to {MAX_LENGTH_M} m, got {value}")]
    OutOfRange { name: &'static str, value: f64 },
    #[error(transparent)]
    Family(#[from] crate::vision::VisionError),
}

impl BoardError {
    pub fn code(&self) -> ErrorCode {
        match self {
            BoardError::UnknownBoard(_) => ErrorCode::UnknownBoard,
            BoardError::Family(e) => e.code(),
            BoardError::NotFinite(_) => ErrorCode::NotFinite,
            BoardError::BadSize { .. }
            | BoardError::Charuco(_)
            | BoardError::BadSizeText(_)
            | BoardError::Missing(_)
            | BoardError::OutOfRange { .. } => ErrorCode::BadInput,
        }
    }
}

/// Parses `COLSxROWS` (e.g. `9x6`).
pub fn parse_size(text: &str) -> Result<(u32, u32), BoardError> {
    text.split_once('x')
        .and_then(|(a, b)| Some((a.trim().parse::<u32>().ok()?, b.trim().parse::<u32>().ok()?)))
        .ok_or_else(|| BoardError::BadSizeText(text.to_string()))
}

fn length(v: Option<f64>, name: &'static str) -> Result<f64, BoardError> {
    match v {
        None => Err(BoardError::Missing(name)),
        Some(v) if !v.is_finite() => Err(BoardError::NotFinite(name)),
        Some(v) if (MIN_LENGTH_M..=MAX_LENGTH_M).contains(&v) => Ok(v),
        Some(value) => Err(BoardError::OutOfRange { name, value }),
    }
}

impl BoardSpec {
    /// The validated board.
    pub fn board(&self) -> Result<Board, BoardError> {
        let (cols, rows) = (self.cols, self.rows);
        let kind = self.kind.replace('-', "_");
        let kind = kind.as_str();
        if !BOARD_KINDS.contains(&kind) {
            return Err(BoardError::UnknownBoard(self.kind.clone()));
        }
        if !(2..=MAX_BOARD_SIDE).contains(&cols) || !(2..=MAX_BOARD_SIDE).contains(&rows) {
            return Err(BoardError::BadSize { cols, rows });
        }
        if kind == "chessboard" {
            return Ok(Board::Chessboard {
                cols,
                rows,
                square_m: length(self.square_m, "square_m")?,
            });
        }
        if kind.ends_with("circles_grid") {
            return Ok(Board::CircleGrid {
                cols,
                rows,
                spacing_m: length(self.spacing_m, "spacing_m")?,
                asymmetric: kind.starts_with("asymmetric"),
            });
        }
        if kind == "charuco" {
            let square_m = length(self.square_m, "square_m")?;
            let marker_m = length(self.marker_m, "marker_m")?;
            if marker_m >= square_m {
                return Err(BoardError::Charuco(format!(
                    "marker_m {marker_m} must be smaller than square_m {square_m}"
                )));
            }
            let name = self.dictionary.as_deref().unwrap_or("DICT_5X5_100");
            let dictionary = ArucoDictionary::parse(name).ok_or_else(|| {
                BoardError::Charuco(format!(
                    "dictionary `{name}` is not one of OpenCV's ({})",
                    super::camera::ARUCO_DICTIONARIES.join(", ")
                ))
            })?;
            // Markers sit in the white squares: about half of them.
            let markers = (cols * rows).div_ceil(2);
            if markers > dictionary.size() {
                return Err(BoardError::Charuco(format!(
                    "a {cols}×{rows} board needs {markers} markers; {} holds {}",
                    dictionary.name(),
                    dictionary.size()
                )));
            }
            return Ok(Board::Charuco {
                squares_x: cols,
                squares_y: rows,
                square_m,
                marker_m,
                dictionary,
            });
        }
        let family = match &self.family {
            None => TagFamily::default(),
            Some(f) => TagFamily::parse(f)?,
        };
        Ok(Board::AprilGrid {
            cols,
            rows,
            tag_size_m: length(self.tag_size_m, "tag_size_m")?,
            pitch_m: length(self.pitch_m, "pitch_m")?,
            family,
        })
    }
}
