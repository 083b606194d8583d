//! `workcell calibrate`: one file per calibration (camera intrinsics, hand-eye, work plane, the
//! empty table's background); the board flags the camera and plane calibrations share are here.

mod background;
mod camera;
mod hand_eye;
mod plane;

use crate::api::Error;
use crate::calibrate::board::{parse_size, BoardSpec};
use crate::cli::Output;
use clap::Subcommand;

#[derive(Subcommand)]
pub(crate) enum CalibrateCmd {
    /// Intrinsics from a folder of images of a board.
    Camera(camera::CameraArgs),
    /// Hand-eye from a JSON sample file (see the README).
    HandEye(hand_eye::HandEyeArgs),
    /// A reference image of the empty table for `vision.background` (`threshold = "difference"`):
    /// the mean of several frames taken under the cell's working light, nothing on the table.
    Background(background::BackgroundArgs),
    /// The work plane from one image of a board on the work surface: camera_from_plane, and
    /// base_from_plane for a cell with a robot (eye-in-hand: give the joint state at capture).
    Plane(plane::PlaneArgs),
}

pub(crate) fn exec(what: CalibrateCmd) -> Result<Output, Error> {
    match what {
        CalibrateCmd::Camera(a) => camera::exec(a),
        CalibrateCmd::HandEye(a) => hand_eye::exec(a),
        CalibrateCmd::Background(a) => background::exec(a),
        CalibrateCmd::Plane(a) => plane::exec(a),
    }
}

/// A calibration board, as flags.
#[derive(clap::Args, Clone)]
pub(crate) struct BoardArgs {
    /// chessboard, apriltag_grid, circles_grid, asymmetric_circles_grid or charuco (`-` for `_` works).
    #[arg(long, default_value = "chessboard")]
    board: String,
    /// Chessboard inner corners, AprilTag grid tags, circles, or ChArUco squares, as COLSxROWS.
    #[arg(long, visible_alias = "size", default_value = "9x6")]
    inner_corners: String,
    /// Chessboard and ChArUco square side (m).
    #[arg(long, default_value_t = 0.025)]
    square_m: f64,
    /// Circle grids: centre spacing (m; asymmetric: between rows).
    #[arg(long, default_value_t = 0.02)]
    spacing_m: f64,
    /// ChArUco: marker side (m) and OpenCV dictionary.
    #[arg(long, default_value_t = 0.018)]
    marker_m: f64,
    #[arg(long, default_value = "DICT_5X5_100")]
    dictionary: String,
    /// AprilTag grid: tag side and centre pitch (m), family.
    #[arg(long, default_value_t = 0.04)]
    tag_size_m: f64,
    #[arg(long, default_value_t = 0.05)]
    pitch_m: f64,
    #[arg(long, default_value = "tag36h11")]
    family: String,
}

fn board_spec(b: &BoardArgs) -> Result<BoardSpec, Error> {
    let (cols, rows) = parse_size(&b.inner_corners)?;
    Ok(BoardSpec {
        kind: b.board.clone(),
        cols,
        rows,
        square_m: Some(b.square_m),
        tag_size_m: Some(b.tag_size_m),
        pitch_m: Some(b.pitch_m),
        family: Some(b.family.clone()),
        spacing_m: Some(b.spacing_m),
        marker_m: Some(b.marker_m),
        dictionary: Some(b.dictionary.clone()),
    })
}
