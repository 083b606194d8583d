//! Calibration boards: the [`Board`] kinds and their geometry, and the one parser of board
//! descriptions, shared by the CLI flags and the HTTP request: a [`BoardSpec`] (strings and optional
//! numbers, as given) → a validated [`Board`].

use crate::error::ErrorCode;
use crate::vision::TagFamily;

/// A planar calibration target.
#[derive(Debug, Clone, PartialEq)]
pub enum Board {
    /// Inner corners (columns × rows) and square side (m).
    Chessboard { cols: u32, rows: u32, square_m: f64 },
    /// A grid of AprilTags: ids 0, 1, … row by row from the top-left as printed; tag side and the
    /// centre-to-centre pitch (m). Board frame: origin at the top-left tag's centre, x right, y down
    /// the rows, z into the board (so it is right-handed).
    AprilGrid {
        cols: u32,
        rows: u32,
        tag_size_m: f64,
        pitch_m: f64,
        family: TagFamily,
    },
    /// Dark circles on a light board, `cols` per row, `rows` rows (OpenCV's `findCirclesGrid`).
    /// Symmetric: centres `spacing_m` apart along rows and columns. Asymmetric (OpenCV's
    /// `acircles_pattern`): every other row shifted by half a pitch; `spacing_m` is the distance
    /// between rows, half the distance between neighbours in one row (OpenCV's sample convention).
    CircleGrid {
        cols: u32,
        rows: u32,
        spacing_m: f64,
        asymmetric: bool,
    },
    /// ChArUco: a chessboard of `squares_x × squares_y` squares (`square_m`) with ArUco markers
    /// (`marker_m`, from `dictionary`) in its white squares (OpenCV's aruco module); its inner
    /// corners, identified by the markers, are the points — a view needs only part of the board.
    Charuco {
        squares_x: u32,
        squares_y: u32,
        square_m: f64,
        marker_m: f64,
        dictionary: ArucoDictionary,
    },
}

/// OpenCV's predefined ArUco dictionaries (`cv::aruco::PREDEFINED_DICTIONARY_NAME`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ArucoDictionary(pub i32);

/// Names of the predefined dictionaries, in OpenCV's numbering.
pub const ARUCO_DICTIONARIES: [&str; 21] = [
    "DICT_4X4_50",
    "DICT_4X4_100",
    "DICT_4X4_250",
    "DICT_4X4_1000",
    "DICT_5X5_50",
    "DICT_5X5_100",
    "DICT_5X5_250",
    "DICT_5X5_1000",
    "DICT_6X6_50",
    "DICT_6X6_100",
    "DICT_6X6_250",
    "DICT_6X6_1000",
    "DICT_7X7_50",
    "DICT_7X7_100",
    "DICT_7X7_250",
    "DICT_7X7_1000",
    "DICT_ARUCO_ORIGINAL",
    "DICT_APRILTAG_16h5",
    "DICT_APRILTAG_25h9",
    "DICT_APRILTAG_36h10",
    "DICT_APRILTAG_36h11",
];

impl ArucoDictionary {
    /// `DICT_5X5_100` or `5x5_100` (any case).
    pub fn parse(name: &str) -> Option<ArucoDictionary> {
        let n = name.trim().to_ascii_uppercase();
        let n = n.strip_prefix("DICT_").unwrap_or(&n);
        ARUCO_DICTIONARIES
            .iter()
            .position(|d| d[5..].eq_ignore_ascii_case(n))
            .map(|i| ArucoDictionary(i as i32))
    }
    pub fn name(self) -> &'static str {
        ARUCO_DICTIONARIES[self.0 as usize]
    }
    /// How many markers the dictionary holds.
    pub fn size(self) -> u32 {
        match self.name().rsplit('_').next().unwrap_or("") {
            "50" => 50,
            "100" => 100,
            "250" => 250,
            "1000" => 1000,
            "ORIGINAL" => 1024,
            "16h5" => 30,
            "25h9" => 35,
            "36h10" => 2320,
            _ => 587,
        }
    }
}

/// A circle grid's centres (m, board frame: origin at the first centre, x along the rows, y down),
/// row by row as OpenCV's `findCirclesGrid` orders them. Symmetric: `spacing_m` apart along rows and
/// columns; asymmetric: every other row shifted by half a pitch, `spacing_m` between rows and twice
/// that between neighbours in one row ([`Board::CircleGrid`]).
pub fn circle_grid_centres(cols: u32, rows: u32, spacing_m: f64, asymmetric: bool) -> Vec<[f64; 2]> {
    (0..rows)
        .flat_map(|r| {
            (0..cols).map(move |c| {
                let across = if asymmetric { 2 * c + r % 2 } else { c };
                [across as f64 * spacing_m, r as f64 * spacing_m]
            })
        })
        .collect()
}

/// A printed circle grid's size (m, width × height): its centres' extent ([`circle_grid_centres`])
/// with half a spacing of white beyond the outer centres on every side.
pub fn circle_grid_size_m(cols: u32, rows: u32, spacing_m: f64, asymmetric: bool) -> (f64, f64) {
    let across = if asymmetric { 2 * cols - 1 } else { cols - 1 };
    ((across as f64 + 1.0) * spacing_m, (rows as f64) * spacing_m)
}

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
                    ARUCO_DICTIONARIES.join(", ")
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
