//! One function per command: read the files the command names, call one library function, return
//! the answer to print.

use super::args::{BoardArgs, ServeArgs};
use super::Output;
use crate::api::{self, Error};
use crate::calibrate::board::{parse_size, BoardSpec};
use crate::config::Cell;
use crate::error::ErrorCode;
use crate::kinematics::Robot;
use serde_json::json;
use std::path::Path;

/// The file's bytes, or 400-class `BAD_ARGUMENT` naming it.
fn read(path: &Path) -> Result<Vec<u8>, Error> {
    std::fs::read(path).map_err(|e| Error::new(ErrorCode::BadArgument, format!("{}: {e}", path.display())))
}

fn write(path: &Path, bytes: &[u8]) -> Result<(), Error> {
    std::fs::write(path, bytes)
        .map_err(|e| Error::new(ErrorCode::BadArgument, format!("{}: {e}", path.display())))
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

pub(super) fn fk(
    robot: &str,
    deg: Option<&str>,
    rad: Option<&str>,
    robots_dir: &Path,
) -> Result<Output, Error> {
    let robot = Robot::resolve(robot, robots_dir)?;
    let deg = deg.map(|d| api::number_list(d, "--joints-deg")).transpose()?;
    let rad = rad.map(|r| api::number_list(r, "--joints-rad")).transpose()?;
    let q = api::fk_joints(&robot, deg.as_deref(), rad.as_deref())?;
    Output::answered(&api::fk_of(&robot, &q)?)
}

pub(super) fn ik(
    robot: &str,
    matrix: &str,
    current_deg: Option<&str>,
    numeric: bool,
    robots_dir: &Path,
) -> Result<Output, Error> {
    let robot = Robot::resolve(robot, robots_dir)?;
    let rows: Vec<Vec<f64>> = serde_json::from_str(matrix).map_err(|e| {
        Error::new(
            ErrorCode::BadMatrix,
            format!("--matrix is not a JSON array of 4 rows of 4 numbers: {e}"),
        )
    })?;
    let target = crate::geometry::frames::Transform::from_nested(&rows)
        .map_err(|e| Error::new(ErrorCode::BadMatrix, e.to_string()))?;
    let current = current_deg
        .map(|c| Ok::<_, Error>(robot.joints_from_user(&api::number_list(c, "--current-deg")?)))
        .transpose()?;
    match api::ik_of(&robot, &target, current.as_deref(), numeric) {
        Ok(answer) => Output::answered(&answer),
        // No solution for a valid pose: the reason on stdout, exit 1.
        Err(e) if e.code == ErrorCode::Unreachable => Output::unanswered(
            &json!({"error": {"code": e.code.as_str(), "message": e.message, "details": e.details}}),
        ),
        Err(e) => Err(e),
    }
}

pub(super) fn fuzzy(
    rules: &Path,
    inputs: &[String],
    explain: bool,
    export: Option<&str>,
    semantics: Option<&str>,
) -> Result<Output, Error> {
    let semantics = semantics
        .map(|s| match s {
            "matlab" => Ok(crate::fuzzy::Semantics::Matlab),
            "fuzzylite" => Ok(crate::fuzzy::Semantics::Fuzzylite),
            o => Err(Error::new(
                ErrorCode::BadArgument,
                format!("--semantics `{o}` is not matlab or fuzzylite"),
            )),
        })
        .transpose()?;
    let sys = crate::fuzzy::load_as(rules, semantics)?;
    if let Some(f) = export {
        let format = crate::fuzzy::Format::parse(f).ok_or_else(|| {
            Error::new(
                ErrorCode::BadArgument,
                format!("--export `{f}` is not fcl, fis, fll or toml"),
            )
        })?;
        return Output::text(crate::fuzzy::export(&sys, format)?);
    }
    Output::answered(&api::evaluate_fuzzy(&sys, inputs, explain)?)
}

pub(super) fn grip(
    gripper: &Path,
    width_m: f64,
    mass_kg: f64,
    fragility: f64,
    confidence: f64,
) -> Result<Output, Error> {
    let g = crate::fuzzy::gripper::Gripper::load(gripper)?;
    let r = api::GripRequest {
        width_m,
        mass_kg,
        fragility,
        confidence,
    };
    match api::grip_with(&g, &r) {
        Ok(answer) => Output::answered(&answer),
        Err(e) if e.code == ErrorCode::PartTooWide => {
            Output::unanswered(&json!({"error": {"code": e.code.as_str(), "message": e.message}}))
        }
        Err(e) => Err(e),
    }
}

/// The joint state at capture (internal units) from `--current-deg`.
fn capture(cell: &Cell, current_deg: Option<String>) -> Result<Option<Vec<f64>>, Error> {
    let fields = api::PickFields {
        current_deg: current_deg.map(serde_json::Value::String),
        target: None,
        camera: None,
        overlay: None,
    };
    Ok(api::pick_request(cell, &fields)?.current)
}

pub(super) fn analyze(
    image: &Path,
    cell: &Path,
    overlay: Option<&Path>,
    current_deg: Option<String>,
) -> Result<Output, Error> {
    let cell = Cell::load(cell)?;
    let capture = capture(&cell, current_deg)?;
    let camera_from_plane = cell.camera_from_plane(capture.as_deref())?;
    let decoded = crate::perception::decode(&cell, &read(image)?)?;
    let mut a = crate::perception::analyze(&cell, &decoded.image, &camera_from_plane)?;
    a.warnings.splice(0..0, decoded.warnings);
    if let Some(path) = overlay {
        write(path, &crate::perception::overlay_png(&decoded.image, &a)?)?;
    }
    Output::answered(&api::AnalyzeAnswer::from(&a))
}

/// `workcell locate`'s overrides of the cell's camera and tag settings.
pub(super) struct LocateOverrides {
    pub camera: Option<std::path::PathBuf>,
    pub family: Option<String>,
    pub tag_size_m: Option<f64>,
}

pub(super) fn locate(
    image: &Path,
    cell: &Path,
    o: &LocateOverrides,
    current_deg: Option<String>,
) -> Result<Output, Error> {
    let mut cell = Cell::load(cell)?;
    let (camera, family, tag_size_m) = (o.camera.as_deref(), o.family.as_deref(), o.tag_size_m);
    if let Some(c) = camera {
        cell.camera = crate::geometry::camera::CameraModel::load_yaml(c)
            .map_err(|e| Error::new(ErrorCode::BadConfig, e.to_string()))?;
    }
    if let Some(f) = family {
        cell.tags.detector.family = crate::vision::TagFamily::parse(f)?;
    }
    if let Some(s) = tag_size_m {
        if !(s.is_finite() && s > 0.0) {
            return Err(Error::new(
                ErrorCode::BadArgument,
                format!("--tag-size-m must be > 0, got {s}"),
            ));
        }
        cell.tags.sizes.clear();
        cell.tags.default_size_m = Some(s);
    }
    let mut det = crate::vision::TagDetector::new(&cell.tags.detector)?;
    let capture = capture(&cell, current_deg)?;
    let located = crate::perception::locate_encoded(&cell, &mut det, &read(image)?, capture.as_deref())?;
    Output::answered(&api::LocateAnswer::from(&located))
}

pub(super) fn render(scene: &Path, out: &Path, count: Option<usize>, seed: u64) -> Result<Output, Error> {
    let written = crate::sim::scene_set::render_set(scene, out, count, seed)?;
    let images: Vec<String> = written.iter().map(|p| p.display().to_string()).collect();
    Output::answered(&json!({"images": images}))
}

pub(super) fn pick(
    image: &Path,
    cell: &Path,
    current_deg: Option<String>,
    target: Option<String>,
) -> Result<Output, Error> {
    let cell = Cell::load(cell)?;
    let fields = api::PickFields {
        current_deg: current_deg.map(serde_json::Value::String),
        target,
        camera: None,
        overlay: None,
    };
    let request = api::pick_request(&cell, &fields)?;
    let mut det = crate::vision::TagDetector::new(&cell.tags.detector)?;
    let plan = crate::pick::plan_encoded(&cell, &mut det, &read(image)?, &request)?;
    let answer = api::PickAnswer::new(&plan, &cell);
    if plan.status == crate::pick::Status::Ok {
        Output::answered(&answer)
    } else {
        Output::unanswered(&answer)
    }
}

pub(super) fn calibrate_camera(
    images: &Path,
    board: &BoardArgs,
    opts: &crate::calibrate::camera::Options,
    out: Option<&Path>,
    force: bool,
) -> Result<Output, Error> {
    let spec = board_spec(board)?;
    spec.board()?;
    let mut names: Vec<std::path::PathBuf> = std::fs::read_dir(images)
        .map_err(|e| Error::new(ErrorCode::BadArgument, format!("{}: {e}", images.display())))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension().and_then(|e| e.to_str()).is_some_and(|e| {
                ["png", "jpg", "jpeg", "bmp", "pgm", "tif", "tiff"].contains(&e.to_ascii_lowercase().as_str())
            })
        })
        .collect();
    names.sort();
    let mut views = Vec::with_capacity(names.len());
    for p in names {
        let name = p
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        views.push((name, read(&p)?));
    }
    let max = crate::vision::image::DEFAULT_MAX_PIXELS;
    Output::answered(&api::calibrate_camera(views, &spec, opts, max, out, force)?)
}

pub(super) fn calibrate_hand_eye(
    samples: &Path,
    mode: &str,
    out: Option<&Path>,
    robots_dir: &Path,
    camera: Option<&Path>,
) -> Result<Output, Error> {
    let mode = api::hand_eye_mode(mode)?;
    let camera = camera
        .map(crate::geometry::camera::CameraModel::load_yaml)
        .transpose()
        .map_err(|e| Error::new(ErrorCode::BadArgument, e.to_string()))?;
    let file: crate::calibrate::hand_eye::SampleFile = serde_json::from_slice(&read(samples)?)
        .map_err(|e| Error::new(ErrorCode::BadInput, format!("{}: {e}", samples.display())))?;
    let answer = api::hand_eye(mode, &file, robots_dir, None, camera.as_ref())?;
    if let Some(path) = out {
        let text = serde_json::to_string_pretty(&answer)?;
        crate::calibrate::file::write_atomic(path, text.as_bytes())
            .map_err(|e| Error::new(ErrorCode::BadArgument, format!("{}: {e}", path.display())))?;
    }
    Output::answered(&answer)
}

pub(super) fn calibrate_background(
    images: &[std::path::PathBuf],
    out: Option<&Path>,
) -> Result<Output, Error> {
    let mut frames = Vec::with_capacity(images.len());
    for p in images {
        frames.push((p.display().to_string(), read(p)?));
    }
    let (png, mut answer) = api::background(&frames, crate::vision::image::DEFAULT_MAX_PIXELS)?;
    if let Some(out) = out {
        crate::calibrate::file::write_atomic(out, &png)
            .map_err(|e| Error::new(ErrorCode::BadArgument, format!("{}: {e}", out.display())))?;
        answer.written = Some(out.display().to_string());
    }
    Output::answered(&answer)
}

pub(super) fn tune(
    images: &[std::path::PathBuf],
    cell: &Path,
    corner_tolerance_px: f64,
) -> Result<Output, Error> {
    let c = Cell::load(cell)?;
    let mut decoded = Vec::with_capacity(images.len());
    for p in images {
        let img = crate::vision::image::decode_checked(&read(p)?, c.vision.max_pixels)
            .map_err(|e| Error::new(e.code(), format!("{}: {e}", p.display())))?;
        decoded.push(img);
    }
    Output::answered(&api::tune(c, &decoded, corner_tolerance_px)?)
}

pub(super) fn calibrate_plane(
    image: &Path,
    cell: &Path,
    board: &BoardArgs,
    current_deg: Option<String>,
) -> Result<Output, Error> {
    let spec = board_spec(board)?;
    let cell = Cell::load(cell)?;
    let capture = capture(&cell, current_deg)?;
    Output::answered(&api::calibrate_plane(
        &cell,
        &spec,
        &read(image)?,
        capture.as_deref(),
    )?)
}

pub(super) fn serve(a: &ServeArgs) -> Result<Output, Error> {
    let bad = |m: String| Error::new(ErrorCode::BadArgument, m);
    let addr: std::net::SocketAddr = a
        .bind
        .parse()
        .map_err(|_| bad(format!("--bind `{}` is not an address:port", a.bind)))?;
    let positive = |v: f64| v.is_finite() && v > 0.0;
    if !(positive(a.timeout_s) && positive(a.header_timeout_s) && positive(a.body_timeout_s))
        || a.workers == Some(0)
        || a.body_limit_mib == 0
        || a.max_connections == 0
        || a.max_inflight_body_mib == 0
    {
        return Err(bad(
            "--workers, --body-limit-mib, --timeout-s, --max-connections, --header-timeout-s, --body-timeout-s and --max-inflight-body-mib must be positive"
                .into(),
        ));
    }
    if !(1..=crate::api::MS_SATURATE).contains(&a.plc_timeout_ms) {
        return Err(bad(format!(
            "--plc-timeout-ms must be 1–{}, got {}",
            crate::api::MS_SATURATE,
            a.plc_timeout_ms
        )));
    }
    if !(a.plc_replay_s.is_finite() && (1.0..=86_400.0).contains(&a.plc_replay_s)) {
        return Err(bad(format!(
            "--plc-replay-s must be 1–86400, got {}",
            a.plc_replay_s
        )));
    }
    // The cell is loaded and validated before the port opens.
    let cell = Cell::load(&a.cell)?;
    let d = crate::http::Settings::default();
    let token = std::env::var("WORKCELL_TOKEN").ok().filter(|t| !t.is_empty());
    let mut warnings = Vec::new();
    if token.is_none() && !addr.ip().is_loopback() {
        warnings.push(format!(
            "bound to {addr} beyond loopback without WORKCELL_TOKEN: anyone on the network can post picks and calibrations"
        ));
    }
    for w in &warnings {
        eprintln!("workcell: WARNING: {w}");
    }
    let settings = crate::http::Settings {
        token,
        warnings,
        loopback_only: addr.ip().is_loopback(),
        allowed_hosts: a.allow_hosts.clone(),
        workers: a.workers.unwrap_or(d.workers),
        queue: a.queue.unwrap_or(d.queue),
        body_limit_bytes: a.body_limit_mib.saturating_mul(1 << 20),
        timeout: std::time::Duration::from_secs_f64(a.timeout_s.min(3600.0)),
        access_log: true,
        allow_unauthenticated_writes: a.allow_unauthenticated_writes,
        max_connections: a.max_connections,
        max_connections_per_client: a.max_connections_per_client.max(1),
        header_read_timeout: std::time::Duration::from_secs_f64(a.header_timeout_s.min(3600.0)),
        body_idle_timeout: std::time::Duration::from_secs_f64(a.body_timeout_s.min(3600.0)),
        max_inflight_body_bytes: a.max_inflight_body_mib.saturating_mul(1 << 20),
        plc_timeout: std::time::Duration::from_millis(a.plc_timeout_ms),
        plc_replay_max_age: std::time::Duration::from_secs_f64(a.plc_replay_s),
        record_dir: a.record.clone(),
        record_max_bytes: a.record_max_mib.saturating_mul(1 << 20),
        journal: a
            .journal
            .as_ref()
            .map(|j| crate::journal::beside_cell(j.as_deref(), &a.cell)),
        cell_name: a.cell_name.clone(),
        journal_retention: crate::journal::Retention {
            max_age_days: a.journal_max_age_days.max(0.0),
            max_rows: a.journal_max_rows.max(1),
            max_mib: a.journal_max_mib,
        },
    };
    let state = crate::http::AppState::new(cell, settings)?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|e| Error::new(ErrorCode::Internal, e.to_string()))?;
    rt.block_on(async {
        let listener = tokio::net::TcpListener::bind(addr)
            .await
            .map_err(|e| Error::new(ErrorCode::BadArgument, format!("cannot bind {addr}: {e}")))?;
        eprintln!("workcell listening on http://{addr}");
        if let Some(m) = state.cell().modbus.clone() {
            let l = tokio::net::TcpListener::bind(m.bind).await.map_err(|e| {
                Error::new(
                    ErrorCode::BadArgument,
                    format!("cannot bind modbus {}: {e}", m.bind),
                )
            })?;
            eprintln!("workcell modbus tcp on {} (unit {})", m.bind, m.unit_id);
            tokio::spawn(crate::http::serve_modbus(l, state.clone()));
        }
        if a.watch_s.is_finite() && a.watch_s > 0.0 {
            let period = std::time::Duration::from_secs_f64(a.watch_s.clamp(0.05, 3600.0));
            tokio::spawn(crate::http::watch(state.clone(), period));
        }
        crate::http::serve(listener, state)
            .await
            .map_err(|e| Error::new(ErrorCode::Internal, e.to_string()))
    })?;
    Output::answered(&json!({"status": "stopped"}))
}
