//! The command line as clap parses it (raw strings and paths; validated by the commands).

use clap::{Parser, Subcommand};
use std::path::PathBuf;

#[derive(Parser)]
#[command(name = "workcell", version, about = "Vision-guided robot workcell")]
pub struct Cli {
    #[command(subcommand)]
    pub cmd: Cmd,
}

#[derive(Subcommand)]
pub enum Cmd {
    /// Forward kinematics: joint values → ^base T_flange.
    Fk {
        /// Shipped robot name (calibration/robots/NAME.toml) or a path to a robot file.
        #[arg(long)]
        robot: String,
        /// Joint values in degrees (prismatic joints in metres), comma-separated.
        #[arg(long, allow_hyphen_values = true, conflicts_with = "joints_rad")]
        joints_deg: Option<String>,
        /// Joint values in radians (prismatic joints in metres), comma-separated.
        #[arg(long, allow_hyphen_values = true)]
        joints_rad: Option<String>,
        /// Folder of shipped robot files.
        #[arg(long, default_value = "calibration/robots")]
        robots_dir: PathBuf,
    },
    /// Inverse kinematics: ^base T_flange → every joint solution, ranked.
    Ik {
        #[arg(long)]
        robot: String,
        /// 4×4 row-major matrix in metres, as JSON: '[[...],[...],[...],[...]]'.
        #[arg(long, allow_hyphen_values = true)]
        matrix: String,
        /// Current joint state in degrees (prismatic in metres), for ranking.
        #[arg(long, allow_hyphen_values = true)]
        current_deg: Option<String>,
        /// Use the numeric solver even where a closed form exists.
        #[arg(long)]
        numeric: bool,
        #[arg(long, default_value = "calibration/robots")]
        robots_dir: PathBuf,
    },
    /// Evaluate a fuzzy controller (TOML, .fis, .fll or .fcl; a gripper file's controller), or
    /// convert it with --export.
    Fuzzy {
        #[arg(long)]
        rules: PathBuf,
        /// name=value, once per input.
        #[arg(long = "input", allow_hyphen_values = true)]
        inputs: Vec<String>,
        /// Add memberships, rule strengths and the aggregated output shapes.
        #[arg(long)]
        explain: bool,
        /// Write the controller to stdout as fcl, fis, fll or toml instead of evaluating it.
        #[arg(long, conflicts_with_all = ["inputs", "explain"])]
        export: Option<String>,
        /// Read a .fis file as `matlab` (evalfis: 101 points) or `fuzzylite` (fuzzylite 6) instead
        /// of what the file says or was written by.
        #[arg(long)]
        semantics: Option<String>,
    },
    /// The fuzzy gripper command for a part.
    Grip {
        #[arg(long, allow_hyphen_values = true)]
        width_m: f64,
        #[arg(long, allow_hyphen_values = true)]
        mass_kg: f64,
        #[arg(long, allow_hyphen_values = true)]
        fragility: f64,
        #[arg(long, allow_hyphen_values = true)]
        confidence: f64,
        #[arg(long, default_value = "calibration/gripper.toml")]
        gripper: PathBuf,
    },
    /// Analyse an image: blobs, recognised parts with camera_from_object, warnings.
    Analyze {
        image: PathBuf,
        #[arg(long, default_value = "calibration/cells/demo.toml")]
        cell: PathBuf,
        /// Write an overlay PNG (contours, centroids, principal axes, labels).
        #[arg(long)]
        overlay: Option<PathBuf>,
        /// Joint state at capture, degrees (prismatic in metres): places the plane of an eye-in-hand cell.
        #[arg(long, allow_hyphen_values = true)]
        current_deg: Option<String>,
    },
    /// Locate tags (poses, ambiguity, σ), tag bundles and parts in an image. The overrides change
    /// those settings of the one cell given (its other settings stay); a cell without parts runs
    /// no part analysis (calibration/cells/tags_only.toml).
    Locate {
        image: PathBuf,
        #[arg(long, default_value = "calibration/cells/demo.toml")]
        cell: PathBuf,
        /// Override the cell's camera (OpenCV YAML).
        #[arg(long)]
        camera: Option<PathBuf>,
        /// Override the cell's tag family.
        #[arg(long)]
        family: Option<String>,
        /// Override the cell's tag sizes: this size for every id (m).
        #[arg(long)]
        tag_size_m: Option<f64>,
        /// Joint state at capture, degrees (prismatic in metres): places the plane of an eye-in-hand cell.
        #[arg(long, allow_hyphen_values = true)]
        current_deg: Option<String>,
    },
    /// Render ground-truth scenes: images plus one JSON sidecar each.
    Render {
        #[arg(long)]
        scene: PathBuf,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Number of images with random placements (default: one image of the scene's objects).
        #[arg(long)]
        count: Option<usize>,
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
    /// Run an image set: every image planned and compared with its truth; one JSON line per image
    /// (--out), a summary on stdout. Exit 0 when every image meets its tolerances, 1 when some do not,
    /// 2 on a bad set or cell. With --merge: join shard outputs; with --compare: what changed.
    Batch {
        /// The set folder: images, optional NAME.json truth sidecars, optional set.toml.
        set: Option<PathBuf>,
        /// The cell (default: `cell` of set.toml).
        #[arg(long)]
        cell: Option<PathBuf>,
        /// Where the JSON lines go (written in name order as they complete).
        #[arg(long)]
        out: Option<PathBuf>,
        /// One self-contained HTML report: summary, error histograms, stage times, confusion matrix,
        /// overlay thumbnails of failures and of the largest errors.
        #[arg(long)]
        report: Option<PathBuf>,
        /// Worker threads, one tag detector each (0: one per core).
        #[arg(long, default_value_t = 0)]
        jobs: usize,
        /// Leave the timing fields out (then the lines are the same bytes on every run).
        #[arg(long)]
        no_timings: bool,
        /// `K/N`: every N-th image from K (0-based), for running a set on N machines.
        #[arg(long)]
        shard: Option<String>,
        /// Shard outputs to join into the lines one run gives (written to --out).
        #[arg(long, num_args = 1.., conflicts_with_all = ["set", "compare"])]
        merge: Vec<PathBuf>,
        /// OLD.jsonl NEW.jsonl: status changes, pose moves beyond the tolerances; exit 1 on a
        /// regression.
        #[arg(long, num_args = 2, conflicts_with = "set")]
        compare: Vec<PathBuf>,
        /// Journal every replayed answer in this file (route `batch`, beside the service's rows).
        #[arg(long)]
        journal: Option<PathBuf>,
    },
    /// The fastest tag-detector settings that still find every tag at the same corners on these
    /// images of the cell (against decimate 1, min_white_black_diff 5, the whole image).
    Tune {
        #[arg(required = true)]
        images: Vec<PathBuf>,
        #[arg(long, default_value = "calibration/cells/demo.toml")]
        cell: PathBuf,
        /// Largest corner difference (px) that still counts as the same corners.
        #[arg(long, default_value_t = 0.1)]
        corner_tolerance_px: f64,
    },
    /// Plan a pick: target, hand pose, joint targets (rad and deg, all ranked solutions), gripper command.
    Pick {
        image: PathBuf,
        #[arg(long, default_value = "calibration/cells/demo.toml")]
        cell: PathBuf,
        #[arg(long, allow_hyphen_values = true)]
        current_deg: Option<String>,
        /// `tag:ID` or a part name; default: the most confident reachable target.
        #[arg(long)]
        target: Option<String>,
    },
    /// Cell files: `cell check FILE` validates one and prints it resolved, defaults included.
    Cell {
        #[command(subcommand)]
        what: CellCmd,
    },
    /// Calibrations: camera intrinsics, hand-eye, work plane.
    Calibrate {
        #[command(subcommand)]
        what: CalibrateCmd,
    },
    /// The pick journal (`serve --journal`): `journal export` writes its rows as a batch set.
    Journal {
        #[command(subcommand)]
        what: JournalCmd,
    },
    /// Serve HTTP.
    Serve(ServeArgs),
}

#[derive(Subcommand)]
pub enum JournalCmd {
    /// Journaled picks that kept their image (`serve --record` on) → a batch set in `--out`:
    /// images, sidecars with the journaled answers, set.toml; `workcell batch DIR` replays them.
    Export {
        /// The journal: a SQLite file or a `postgres://` URL.
        #[arg(long)]
        journal: PathBuf,
        /// Only this cell's rows (the name it journals under: `serve --cell-name`, else its cell
        /// file's name without `.toml`).
        #[arg(long)]
        cell_name: Option<String>,
        #[arg(long)]
        out: PathBuf,
        /// From this time on (unix ms or RFC 3339 UTC, e.g. 2026-12-17T14:00:00Z).
        #[arg(long)]
        since: Option<String>,
        /// Before this time.
        #[arg(long)]
        until: Option<String>,
        /// Only this status (OK, TOO_UNCERTAIN, …).
        #[arg(long)]
        status: Option<String>,
        /// Only this route (pick, plc, modbus).
        #[arg(long)]
        route: Option<String>,
        /// The cell the set names (replays plan with it).
        #[arg(long, default_value = "calibration/cells/demo.toml")]
        cell: PathBuf,
    },
}

/// `workcell serve`.
#[derive(clap::Args)]
pub struct ServeArgs {
    /// Cell configuration (loaded and validated before the port opens).
    #[arg(long, default_value = "calibration/cells/demo.toml")]
    pub cell: PathBuf,
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub bind: String,
    /// CPU workers (default: one per core).
    #[arg(long)]
    pub workers: Option<usize>,
    /// Requests that may wait for a worker before the service answers 503.
    #[arg(long)]
    pub queue: Option<usize>,
    /// Largest accepted request body, MiB.
    #[arg(long, default_value_t = 32)]
    pub body_limit_mib: usize,
    /// Per-request time limit, seconds.
    #[arg(long, default_value_t = 10.0)]
    pub timeout_s: f64,
    /// Open connections at most (beyond it a new one closes the longest-idle one, or is closed at
    /// once when all are busy).
    #[arg(long, default_value_t = 256)]
    pub max_connections: usize,
    /// Open connections from one client address at most.
    #[arg(long, default_value_t = 64)]
    pub max_connections_per_client: usize,
    /// A host name this service answers to besides IP addresses and localhost (repeatable): bound
    /// to loopback, another `Host` is refused (DNS rebinding); a POST from a browser page is taken
    /// only from this service's own origin or one of these names.
    #[arg(long = "allow-host")]
    pub allow_hosts: Vec<String>,
    /// Seconds a client has to send a request's headers before its connection is closed.
    #[arg(long, default_value_t = 10.0)]
    pub header_timeout_s: f64,
    /// Seconds a request body may send nothing before it is abandoned (408 BODY_TIMEOUT).
    #[arg(long, default_value_t = 10.0)]
    pub body_timeout_s: f64,
    /// MiB of request bodies all requests in progress may hold together (503 OVERLOADED beyond).
    #[arg(long, default_value_t = 256)]
    pub max_inflight_body_mib: usize,
    /// Accept `write: true` calibrations when no WORKCELL_TOKEN is set (off: such writes are 403).
    #[arg(long)]
    pub allow_unauthenticated_writes: bool,
    /// Watch the cell's files: every this many seconds their hashes are compared and, on a change,
    /// the cell is reloaded (a broken file is logged and the running cell kept). 0: off.
    #[arg(long, default_value_t = 0.0)]
    pub watch_s: f64,
    /// Milliseconds a PLC pick (`/v1/plc/pick`) may take, frame wait included (1–9999; `st` TIMEOUT
    /// beyond).
    #[arg(long, default_value_t = 5000)]
    pub plc_timeout_ms: u64,
    /// Seconds a PLC answer is replayed to the same request (a retry: same camera, seq, target,
    /// joints); after that the seq starts a new pick, and within it the same seq with another
    /// request is refused SEQ_REUSED (1–86400).
    #[arg(long, default_value_t = 60.0)]
    pub plc_replay_s: f64,
    /// Save every image pick (image, request, answer) into this folder as a set `workcell batch`
    /// replays; never blocks or fails a request.
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// The recording folder's size at most, MiB (oldest records deleted first).
    #[arg(long, default_value_t = 1024)]
    pub record_max_mib: u64,
    /// Journal every pick answer (HTTP, PLC, Modbus) in this SQLite file (created and migrated;
    /// WAL; `--journal` alone: `STEM.journal.sqlite` beside the cell file), or in the plant's
    /// PostgreSQL database (`postgres://user:password@host:port/dbname`; schema `workcell` created
    /// and migrated); a PLC's repeated seq after a restart answers from it. Writes never fail a pick.
    #[arg(long, num_args = 0..=1)]
    pub journal: Option<Option<PathBuf>>,
    /// This cell's name in the journal (default: the cell file's name without `.toml`); cells that
    /// share one database need names of their own.
    #[arg(long)]
    pub cell_name: Option<String>,
    /// Journal rows older than this are deleted (days).
    #[arg(long, default_value_t = 90.0)]
    pub journal_max_age_days: f64,
    /// Journal rows at most (oldest deleted first).
    #[arg(long, default_value_t = 1_000_000)]
    pub journal_max_rows: u64,
    /// The journal file's size at most, MiB (0: no limit); beyond, writes fail (a warning in
    /// `/readyz`), picks do not.
    #[arg(long, default_value_t = 0)]
    pub journal_max_mib: u64,
}

/// A calibration board, as flags.
#[derive(clap::Args, Clone)]
pub struct BoardArgs {
    /// chessboard, apriltag_grid, circles_grid, asymmetric_circles_grid or charuco (`-` for `_` works).
    #[arg(long, default_value = "chessboard")]
    pub board: String,
    /// Chessboard inner corners, AprilTag grid tags, circles, or ChArUco squares, as COLSxROWS.
    #[arg(long, visible_alias = "size", default_value = "9x6")]
    pub inner_corners: String,
    /// Chessboard and ChArUco square side (m).
    #[arg(long, default_value_t = 0.025)]
    pub square_m: f64,
    /// Circle grids: centre spacing (m; asymmetric: between rows).
    #[arg(long, default_value_t = 0.02)]
    pub spacing_m: f64,
    /// ChArUco: marker side (m) and OpenCV dictionary.
    #[arg(long, default_value_t = 0.018)]
    pub marker_m: f64,
    #[arg(long, default_value = "DICT_5X5_100")]
    pub dictionary: String,
    /// AprilTag grid: tag side and centre pitch (m), family.
    #[arg(long, default_value_t = 0.04)]
    pub tag_size_m: f64,
    #[arg(long, default_value_t = 0.05)]
    pub pitch_m: f64,
    #[arg(long, default_value = "tag36h11")]
    pub family: String,
}

#[derive(Subcommand)]
pub enum CellCmd {
    /// Load and validate a cell file; print every setting as it takes effect (exit 2 with the file
    /// and key when it is invalid).
    Check { file: PathBuf },
}

#[derive(Subcommand)]
pub enum CalibrateCmd {
    /// Intrinsics from a folder of images of a board.
    Camera {
        #[arg(long)]
        images: PathBuf,
        #[command(flatten)]
        board: BoardArgs,
        #[arg(long)]
        fix_aspect_ratio: bool,
        #[arg(long)]
        zero_tangent: bool,
        #[arg(long)]
        fix_k3: bool,
        #[arg(long)]
        rational: bool,
        /// Output OpenCV YAML (written atomically; a better existing calibration is kept unless --force).
        #[arg(long)]
        out: Option<PathBuf>,
        #[arg(long)]
        force: bool,
    },
    /// Hand-eye from a JSON sample file (see the README).
    HandEye {
        #[arg(long)]
        samples: PathBuf,
        #[arg(long)]
        mode: String,
        #[arg(long)]
        out: Option<PathBuf>,
        #[arg(long, default_value = "calibration/robots")]
        robots_dir: PathBuf,
        /// The camera file (OpenCV YAML) for samples that carry image points: they are then refined
        /// on their reprojection error.
        #[arg(long)]
        camera: Option<PathBuf>,
    },
    /// A reference image of the empty table for `vision.background` (`threshold = "difference"`):
    /// the mean of several frames taken under the cell's working light, nothing on the table.
    Background {
        /// Frames of the empty table (same camera, same light).
        #[arg(required = true)]
        images: Vec<PathBuf>,
        /// The PNG to write (atomically); without it the report only.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// The work plane from one image of a board on the work surface: camera_from_plane, and
    /// base_from_plane for a cell with a robot (eye-in-hand: give the joint state at capture).
    Plane {
        image: PathBuf,
        #[arg(long, default_value = "calibration/cells/demo.toml")]
        cell: PathBuf,
        /// Joint state at capture, degrees (prismatic in metres); required for eye-in-hand cells.
        #[arg(long, allow_hyphen_values = true)]
        current_deg: Option<String>,
        #[command(flatten)]
        board: BoardArgs,
    },
}
