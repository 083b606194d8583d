//! `workcell` command line: parses arguments, calls the library, prints JSON.
//! Exit codes: 0 ok, 1 no answer for valid input (e.g. unreachable), 2 bad input or configuration.

use clap::{Parser, Subcommand};
use serde_json::json;
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use workcell::frames::{Base, Flange, Transform};
use workcell::fuzzy;
use workcell::kinematics::{self, IkOptions, KinError, Robot};

#[derive(Parser)]
#[command(name = "workcell", version, about = "Vision-guided robot workcell")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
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
    /// Evaluate a fuzzy controller (TOML or MATLAB .fis).
    Fuzzy {
        #[arg(long)]
        rules: PathBuf,
        /// name=value, once per input.
        #[arg(long = "input", allow_hyphen_values = true)]
        inputs: Vec<String>,
        /// Add memberships, rule strengths and the aggregated output shapes.
        #[arg(long)]
        explain: bool,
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
    },
    /// Locate tags (poses, ambiguity, σ), tag bundles and parts in an image.
    Locate {
        image: PathBuf,
        #[arg(long, default_value = "calibration/cells/demo.toml")]
        cell: PathBuf,
        /// Override the cell's camera (OpenCV YAML).
        #[arg(long)]
        camera: Option<PathBuf>,
        /// Override the tag family.
        #[arg(long)]
        family: Option<String>,
        /// Override the tag size for every id (m).
        #[arg(long)]
        tag_size_m: Option<f64>,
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
    /// Calibrations: camera intrinsics, hand-eye, work plane.
    Calibrate {
        #[command(subcommand)]
        what: CalibrateCmd,
    },
    /// Serve HTTP.
    Serve {
        /// Cell configuration (validated before the port opens once the pipeline exists).
        #[arg(long, default_value = "calibration/cells/demo.toml")]
        cell: PathBuf,
        #[arg(long, default_value = "127.0.0.1:8080")]
        bind: String,
        /// CPU workers (default: one per core).
        #[arg(long)]
        workers: Option<usize>,
        /// Requests that may wait for a worker before the service answers 503.
        #[arg(long)]
        queue: Option<usize>,
        /// Largest accepted request body, MiB.
        #[arg(long, default_value_t = 32)]
        body_limit_mib: usize,
        /// Per-request time limit, seconds.
        #[arg(long, default_value_t = 10.0)]
        timeout_s: f64,
    },
}

#[derive(clap::Args, Clone)]
struct BoardArgs {
    /// chessboard or apriltag-grid.
    #[arg(long, default_value = "chessboard")]
    board: String,
    /// Chessboard inner corners (or AprilTag grid tags) as COLSxROWS.
    #[arg(long, default_value = "9x6")]
    inner_corners: String,
    /// Chessboard square side (m).
    #[arg(long, default_value_t = 0.025)]
    square_m: f64,
    /// AprilTag grid: tag side and centre pitch (m), family.
    #[arg(long, default_value_t = 0.04)]
    tag_size_m: f64,
    #[arg(long, default_value_t = 0.05)]
    pitch_m: f64,
    #[arg(long, default_value = "tag36h11")]
    family: String,
}

impl BoardArgs {
    fn board(&self) -> Result<workcell::calibrate::camera::Board, Fatal> {
        let (c, r) = self
            .inner_corners
            .split_once('x')
            .and_then(|(a, b)| Some((a.parse::<u32>().ok()?, b.parse::<u32>().ok()?)))
            .filter(|(a, b)| *a >= 2 && *b >= 2 && *a <= 100 && *b <= 100)
            .ok_or_else(|| {
                Fatal(format!(
                    "BAD_ARGUMENT: --inner-corners `{}` is not COLSxROWS",
                    self.inner_corners
                ))
            })?;
        let pos = |v: f64, n: &str| {
            if v.is_finite() && v > 0.0 {
                Ok(v)
            } else {
                Err(Fatal(format!("BAD_ARGUMENT: {n} must be > 0")))
            }
        };
        match self.board.as_str() {
            "chessboard" => Ok(workcell::calibrate::camera::Board::Chessboard {
                cols: c,
                rows: r,
                square_m: pos(self.square_m, "--square-m")?,
            }),
            "apriltag-grid" => Ok(workcell::calibrate::camera::Board::AprilGrid {
                cols: c,
                rows: r,
                tag_size_m: pos(self.tag_size_m, "--tag-size-m")?,
                pitch_m: pos(self.pitch_m, "--pitch-m")?,
                family: self.family.clone(),
            }),
            other => Err(Fatal(format!(
                "BAD_ARGUMENT: --board `{other}` is not chessboard or apriltag-grid"
            ))),
        }
    }
}

#[derive(Subcommand)]
enum CalibrateCmd {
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
    },
    /// camera_from_plane from one image of a board on the work surface.
    Plane {
        image: PathBuf,
        #[arg(long, default_value = "calibration/cells/demo.toml")]
        cell: PathBuf,
        #[command(flatten)]
        board: BoardArgs,
    },
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSamples {
    robot: Option<String>,
    samples: Vec<workcell::calibrate::hand_eye::RawSample>,
}

fn calibrate_cmd(what: CalibrateCmd) -> Result<(serde_json::Value, bool), Fatal> {
    use workcell::calibrate::{camera as cc, hand_eye as he};
    match what {
        CalibrateCmd::Camera {
            images,
            board,
            fix_aspect_ratio,
            zero_tangent,
            fix_k3,
            rational,
            out,
            force,
        } => {
            let board = board.board()?;
            let mut names: Vec<PathBuf> = std::fs::read_dir(&images)
                .map_err(|e| Fatal(format!("BAD_ARGUMENT: {}: {e}", images.display())))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| {
                    p.extension().and_then(|e| e.to_str()).is_some_and(|e| {
                        ["png", "jpg", "jpeg", "bmp", "pgm", "tif", "tiff"]
                            .contains(&e.to_ascii_lowercase().as_str())
                    })
                })
                .collect();
            names.sort();
            let mut views = Vec::new();
            let mut unreadable = Vec::new();
            for p in names {
                let bytes = std::fs::read(&p).map_err(|e| Fatal(format!("IO: {}: {e}", p.display())))?;
                match workcell::vision::decode_grey(&bytes) {
                    Ok(img) => views.push((
                        p.file_name()
                            .map(|n| n.to_string_lossy().into_owned())
                            .unwrap_or_default(),
                        img,
                    )),
                    Err(e) => unreadable.push(
                        json!({"name": p.display().to_string(), "reason": format!("{}: {e}", e.code())}),
                    ),
                }
            }
            let opts = cc::Options {
                fix_aspect_ratio,
                zero_tangent,
                fix_k3,
                rational,
                outlier_factor: None,
            };
            let cal =
                cc::calibrate(&views, &board, &opts).map_err(|e| Fatal(format!("{}: {e}", e.code())))?;
            if let Some(path) = &out {
                workcell::calibrate::file::write_camera(path, &cal.camera, cal.rms_px, force)
                    .map_err(|e| Fatal(format!("CALIBRATION_NOT_WRITTEN: {e}")))?;
            }
            let mut v = serde_json::to_value(&cal).expect("serialisable");
            v["unreadable"] = json!(unreadable);
            Ok((v, true))
        }
        CalibrateCmd::HandEye {
            samples,
            mode,
            out,
            robots_dir,
        } => {
            let mode = match mode.as_str() {
                "eye-in-hand" => he::Mode::EyeInHand,
                "eye-to-hand" => he::Mode::EyeToHand,
                m => {
                    return Err(Fatal(format!(
                        "BAD_ARGUMENT: --mode `{m}` is not eye-in-hand or eye-to-hand"
                    )))
                }
            };
            let text = std::fs::read_to_string(&samples)
                .map_err(|e| Fatal(format!("BAD_ARGUMENT: {}: {e}", samples.display())))?;
            let raw: RawSamples = serde_json::from_str(&text)
                .map_err(|e| Fatal(format!("BAD_INPUT: {}: {e}", samples.display())))?;
            let robot = match &raw.robot {
                Some(r) => Some(Robot::resolve(r, &robots_dir)?),
                None => None,
            };
            let list = he::parse_samples(&raw.samples, robot.as_ref())
                .map_err(|e| Fatal(format!("BAD_INPUT: {e}")))?;
            let res = he::calibrate(mode, &list).map_err(|e| Fatal(format!("{}: {e}", e.code())))?;
            let v = serde_json::to_value(&res).expect("serialisable");
            if let Some(path) = out {
                workcell::calibrate::file::write_atomic(
                    &path,
                    serde_json::to_string_pretty(&v).expect("json").as_bytes(),
                )
                .map_err(|e| Fatal(format!("IO: {}: {e}", path.display())))?;
            }
            Ok((v, true))
        }
        CalibrateCmd::Plane { image, cell, board } => {
            let board = board.board()?;
            let cell = workcell::cell::Cell::load(&cell).map_err(|e| Fatal(format!("BAD_CONFIG: {e}")))?;
            let bytes = std::fs::read(&image)
                .map_err(|e| Fatal(format!("BAD_ARGUMENT: {}: {e}", image.display())))?;
            let img =
                workcell::vision::decode_grey(&bytes).map_err(|e| Fatal(format!("{}: {e}", e.code())))?;
            let (t, rms) = cc::plane_from_board_view(&cell.camera, &img, &board)
                .map_err(|e| Fatal(format!("{}: {e}", e.code())))?;
            Ok((
                json!({"camera_from_plane": t.to_rows(), "reprojection_px": rms}),
                true,
            ))
        }
    }
}

struct Fatal(String);

/// Reads and decodes an image file with the header checks and the cell's pixel limit.
fn read_image(path: &std::path::Path, max_pixels: u64) -> Result<workcell::vision::GreyImage, Fatal> {
    let bytes = std::fs::read(path).map_err(|e| Fatal(format!("BAD_ARGUMENT: {}: {e}", path.display())))?;
    workcell::vision::image::decode_checked(&bytes, max_pixels)
        .map_err(|e| Fatal(format!("{}: {e}", e.code())))
}

impl From<KinError> for Fatal {
    fn from(e: KinError) -> Self {
        Fatal(format!("{}: {e}", e.code()))
    }
}

fn parse_list(s: &str, what: &str) -> Result<Vec<f64>, Fatal> {
    s.split(',')
        .map(|t| {
            let t = t.trim();
            t.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| Fatal(format!("BAD_ARGUMENT: {what}: `{t}` is not a finite number")))
        })
        .collect()
}

/// Converts user joint values to internal units: revolute joints from degrees, prismatic stay in metres.
fn joints_from_deg(robot: &Robot, deg: &[f64]) -> Vec<f64> {
    deg.iter()
        .zip(&robot.joints)
        .map(|(&v, j)| {
            if j.kind == kinematics::JointType::Revolute {
                v.to_radians()
            } else {
                v
            }
        })
        .collect()
}

fn run(cli: Cli) -> Result<(serde_json::Value, bool), Fatal> {
    match cli.cmd {
        Cmd::Fk {
            robot,
            joints_deg,
            joints_rad,
            robots_dir,
        } => {
            let robot = Robot::resolve(&robot, &robots_dir)?;
            let q = match (joints_deg, joints_rad) {
                (Some(d), None) => joints_from_deg(&robot, &parse_list(&d, "--joints-deg")?),
                (None, Some(r)) => parse_list(&r, "--joints-rad")?,
                _ => return Err(Fatal("BAD_ARGUMENT: give --joints-deg or --joints-rad".into())),
            };
            robot.check_joints(&q)?;
            let out = kinematics::FkJson::new(&robot, &q)?;
            Ok((serde_json::to_value(out).expect("serialisable"), true))
        }
        Cmd::Ik {
            robot,
            matrix,
            current_deg,
            numeric,
            robots_dir,
        } => {
            let robot = Robot::resolve(&robot, &robots_dir)?;
            let rows: Vec<Vec<f64>> = serde_json::from_str(&matrix).map_err(|e| {
                Fatal(format!(
                    "BAD_MATRIX: --matrix is not a JSON array of 4 rows of 4 numbers: {e}"
                ))
            })?;
            let target = Transform::<Base, Flange>::from_nested(&rows)
                .map_err(|e| Fatal(format!("BAD_MATRIX: {e}")))?;
            let current = match current_deg {
                Some(c) => Some(joints_from_deg(&robot, &parse_list(&c, "--current-deg")?)),
                None => None,
            };
            if let Some(c) = &current {
                robot.check_joints(c)?;
            }
            let opts = IkOptions {
                current: current.as_deref(),
                force_numeric: numeric,
            };
            match kinematics::ik(&robot, &target, &opts) {
                Ok(res) => Ok((serde_json::to_value(res).expect("serialisable"), true)),
                Err(e @ KinError::Unreachable { .. }) => {
                    let KinError::Unreachable {
                        reason,
                        wrist_distance_m,
                        reach_min_m,
                        reach_max_m,
                    } = &e
                    else {
                        unreachable!()
                    };
                    Ok((
                        json!({"error": {"code": e.code(), "message": e.to_string(), "details": {
                            "reason": reason, "wrist_distance_m": wrist_distance_m,
                            "reach_min_m": reach_min_m, "reach_max_m": reach_max_m}}}),
                        false,
                    ))
                }
                Err(e) => Err(e.into()),
            }
        }
        Cmd::Fuzzy {
            rules,
            inputs,
            explain,
        } => {
            let sys = fuzzy::load(&rules).map_err(|e| Fatal(format!("{}: {e}", e.code())))?;
            let mut x: Vec<Option<f64>> = vec![None; sys.inputs.len()];
            for kv in &inputs {
                let (k, v) = kv
                    .split_once('=')
                    .ok_or_else(|| Fatal(format!("BAD_ARGUMENT: --input `{kv}` is not name=value")))?;
                let i = sys.input_index(k.trim()).ok_or_else(|| {
                    let names: Vec<&str> = sys.inputs.iter().map(|v| v.name.as_str()).collect();
                    Fatal(format!("BAD_ARGUMENT: unknown input `{k}` (inputs: {names:?})"))
                })?;
                x[i] = Some(parse_list(v, "--input")?[0]);
            }
            let missing: Vec<&str> = sys
                .inputs
                .iter()
                .zip(&x)
                .filter(|(_, v)| v.is_none())
                .map(|(v, _)| v.name.as_str())
                .collect();
            if !missing.is_empty() {
                return Err(Fatal(format!("BAD_ARGUMENT: missing --input for {missing:?}")));
            }
            let x: Vec<f64> = x.into_iter().map(|v| v.expect("checked")).collect();
            let ev = sys
                .evaluate(&x)
                .map_err(|e| Fatal(format!("{}: {e}", e.code())))?;
            let outputs: serde_json::Map<String, serde_json::Value> = sys
                .outputs
                .iter()
                .zip(&ev.outputs)
                .map(|(o, v)| (o.var.name.clone(), json!(v)))
                .collect();
            let mut out = json!({"outputs": outputs, "warnings": ev.warnings});
            if explain {
                let ex = sys.explain(&x).map_err(|e| Fatal(format!("{}: {e}", e.code())))?;
                out["explanation"] = json!({
                    "memberships": sys.inputs.iter().zip(&ex.memberships).map(|(v, m)| (v.name.clone(), json!(m))).collect::<serde_json::Map<_, _>>(),
                    "rules": sys.rules.iter().zip(&ex.firing).map(|(r, f)| json!({"rule": r.text, "strength": f})).collect::<Vec<_>>(),
                    "aggregated": sys.outputs.iter().zip(&ex.aggregated).map(|(o, a)| (o.var.name.clone(), json!(a))).collect::<serde_json::Map<_, _>>(),
                });
            }
            Ok((out, true))
        }
        Cmd::Grip {
            width_m,
            mass_kg,
            fragility,
            confidence,
            gripper,
        } => {
            let g =
                fuzzy::gripper::Gripper::load(&gripper).map_err(|e| Fatal(format!("{}: {e}", e.code())))?;
            let input = fuzzy::gripper::GripInput {
                width_m,
                mass_kg,
                fragility,
                confidence,
            };
            match g.command(&input) {
                Ok(cmd) => Ok((serde_json::to_value(cmd).expect("serialisable"), true)),
                Err(e @ fuzzy::gripper::GripError::PartTooWide { .. }) => Ok((
                    json!({"error": {"code": e.code(), "message": e.to_string()}}),
                    false,
                )),
                Err(e) => Err(Fatal(format!("{}: {e}", e.code()))),
            }
        }
        Cmd::Analyze { image, cell, overlay } => {
            let cell = workcell::cell::Cell::load(&cell).map_err(|e| Fatal(format!("BAD_CONFIG: {e}")))?;
            let img = read_image(&image, cell.vision.max_pixels)?;
            let a =
                workcell::analyze::analyze(&cell, &img).map_err(|e| Fatal(format!("{}: {e}", e.code())))?;
            if let Some(path) = overlay {
                let marks: Vec<workcell::vision::overlay::Mark> = a
                    .parts
                    .iter()
                    .map(|p| {
                        let b = &a.blobs[p.blob];
                        workcell::vision::overlay::Mark {
                            contour_px: &b.outer_contour_px,
                            centroid_px: b.centroid_px,
                            axis: (!b.orientation_ambiguous)
                                .then_some((b.orientation_rad, 0.5 * b.min_rect_length_px)),
                            label: format!(
                                "{} {:.2}",
                                p.recognition.part.as_deref().unwrap_or("?"),
                                p.recognition.confidence
                            ),
                            ok: p.recognition.part.is_some(),
                        }
                    })
                    .collect();
                let png = workcell::vision::overlay::draw_png(&img, &marks)
                    .map_err(|e| Fatal(format!("{}: {e}", e.code())))?;
                std::fs::write(&path, png).map_err(|e| Fatal(format!("IO: {}: {e}", path.display())))?;
            }
            Ok((serde_json::to_value(a).expect("serialisable"), true))
        }
        Cmd::Locate {
            image,
            cell,
            camera,
            family,
            tag_size_m,
        } => {
            let mut cell =
                workcell::cell::Cell::load(&cell).map_err(|e| Fatal(format!("BAD_CONFIG: {e}")))?;
            if let Some(c) = camera {
                cell.camera = workcell::camera::CameraModel::load_yaml(&c)
                    .map_err(|e| Fatal(format!("BAD_CONFIG: {e}")))?;
            }
            if let Some(f) = family {
                cell.tags.detector.family = f;
            }
            if let Some(s) = tag_size_m {
                if !(s.is_finite() && s > 0.0) {
                    return Err(Fatal(format!("BAD_ARGUMENT: --tag-size-m must be > 0, got {s}")));
                }
                cell.tags.sizes.clear();
                cell.tags.default_size_m = Some(s);
            }
            let mut det = workcell::vision::TagDetector::new(&cell.tags.detector)
                .map_err(|e| Fatal(format!("{}: {e}", e.code())))?;
            let img = read_image(&image, cell.vision.max_pixels)?;
            let located = workcell::analyze::locate(&cell, &mut det, &img)
                .map_err(|e| Fatal(format!("{}: {e}", e.code())))?;
            Ok((serde_json::to_value(located).expect("serialisable"), true))
        }
        Cmd::Render {
            scene,
            out,
            count,
            seed,
        } => {
            use workcell::render::{random_placements, render_with_tags, Rng, SceneFile};
            let text = std::fs::read_to_string(&scene)
                .map_err(|e| Fatal(format!("BAD_ARGUMENT: {}: {e}", scene.display())))?;
            let sf: SceneFile = toml::from_str(&text)
                .map_err(|e| Fatal(format!("BAD_CONFIG: {}: {}", scene.display(), e.message())))?;
            let cell_path = scene.parent().unwrap_or(std::path::Path::new(".")).join(&sf.cell);
            let cell =
                workcell::cell::Cell::load(&cell_path).map_err(|e| Fatal(format!("BAD_CONFIG: {e}")))?;
            let stage = workcell::render::Stage::of(&cell).map_err(|e| Fatal(format!("BAD_CONFIG: {e}")))?;
            std::fs::create_dir_all(&out).map_err(|e| Fatal(format!("IO: {}: {e}", out.display())))?;
            let mut rng = Rng::new(seed);
            let n = count.unwrap_or(1);
            let mut written = Vec::new();
            for k in 0..n {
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
                let (img, truth) = render_with_tags(
                    &stage,
                    &placements,
                    &sf.tags,
                    &cell.tags.detector.family,
                    &sf.look,
                    seed * 1_000_003 + k as u64,
                )
                .map_err(|e| Fatal(format!("BAD_SCENE: {e}")))?;
                let (ext, bytes) = if sf.look.jpeg_quality > 0 {
                    ("jpg", workcell::vision::encode_jpeg(&img, sf.look.jpeg_quality))
                } else {
                    ("png", workcell::vision::encode_png(&img))
                };
                let bytes = bytes.map_err(|e| Fatal(format!("{}: {e}", e.code())))?;
                let stem = format!("scene_{seed}_{k:04}");
                let ip = out.join(format!("{stem}.{ext}"));
                std::fs::write(&ip, bytes).map_err(|e| Fatal(format!("IO: {}: {e}", ip.display())))?;
                let jp = out.join(format!("{stem}.json"));
                std::fs::write(&jp, serde_json::to_string_pretty(&truth).expect("json"))
                    .map_err(|e| Fatal(format!("IO: {}: {e}", jp.display())))?;
                written.push(ip.display().to_string());
            }
            Ok((json!({"images": written}), true))
        }
        Cmd::Calibrate { what } => calibrate_cmd(what),
        Cmd::Pick {
            image,
            cell,
            current_deg,
            target,
        } => {
            let cell = workcell::cell::Cell::load(&cell).map_err(|e| Fatal(format!("BAD_CONFIG: {e}")))?;
            let rc = cell
                .robot
                .as_ref()
                .ok_or_else(|| Fatal("NOT_CONFIGURED: the cell has no robot section".into()))?;
            let current = match current_deg {
                Some(c) => Some(joints_from_deg(&rc.robot, &parse_list(&c, "--current-deg")?)),
                None => None,
            };
            let mut det = workcell::vision::TagDetector::new(&cell.tags.detector)
                .map_err(|e| Fatal(format!("{}: {e}", e.code())))?;
            let t = std::time::Instant::now();
            let img = read_image(&image, cell.vision.max_pixels)?;
            let decode_ms = t.elapsed().as_secs_f64() * 1e3;
            let mut plan = workcell::pipeline::plan_pick(
                &cell,
                &mut det,
                &img,
                &workcell::pipeline::PickRequest { current, target },
            )
            .map_err(|e| Fatal(format!("{}: {e}", e.code())))?;
            plan.timings_ms.decode = decode_ms;
            plan.timings_ms.total += decode_ms;
            let ok = plan.status == workcell::pipeline::Status::Ok;
            Ok((serde_json::to_value(plan).expect("serialisable"), ok))
        }
        Cmd::Serve {
            cell,
            bind,
            workers,
            queue,
            body_limit_mib,
            timeout_s,
        } => {
            let addr: std::net::SocketAddr = bind
                .parse()
                .map_err(|_| Fatal(format!("BAD_ARGUMENT: --bind `{bind}` is not an address:port")))?;
            // The cell is loaded and validated before the port opens.
            let cell = workcell::cell::Cell::load(&cell).map_err(|e| Fatal(format!("BAD_CONFIG: {e}")))?;
            if !(timeout_s.is_finite() && timeout_s > 0.0) || workers == Some(0) || body_limit_mib == 0 {
                return Err(Fatal(
                    "BAD_ARGUMENT: --workers, --body-limit-mib and --timeout-s must be positive".into(),
                ));
            }
            let d = workcell::http::Settings::default();
            let settings = workcell::http::Settings {
                token: std::env::var("WORKCELL_TOKEN").ok().filter(|t| !t.is_empty()),
                workers: workers.unwrap_or(d.workers),
                queue: queue.unwrap_or(d.queue),
                body_limit_bytes: body_limit_mib.saturating_mul(1 << 20),
                timeout: std::time::Duration::from_secs_f64(timeout_s.min(3600.0)),
                access_log: true,
            };
            let state = workcell::http::AppState::new(cell, settings)
                .map_err(|e| Fatal(format!("{}: {}", e.code, e.message)))?;
            let rt = tokio::runtime::Builder::new_multi_thread()
                .enable_all()
                .build()
                .map_err(|e| Fatal(format!("INTERNAL: {e}")))?;
            rt.block_on(async {
                let listener = tokio::net::TcpListener::bind(addr)
                    .await
                    .map_err(|e| Fatal(format!("BIND_FAILED: {addr}: {e}")))?;
                eprintln!("workcell listening on http://{addr}");
                workcell::http::serve(listener, state)
                    .await
                    .map_err(|e| Fatal(format!("INTERNAL: {e}")))
            })?;
            Ok((json!({"status": "stopped"}), true))
        }
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok((v, ok)) => {
            // A closed pipe (`| head`) is not an error worth a panic.
            let _ = writeln!(
                std::io::stdout(),
                "{}",
                serde_json::to_string_pretty(&v).expect("json")
            );
            if ok {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(1)
            }
        }
        Err(Fatal(msg)) => {
            eprintln!("error: {}", msg.replace('\n', " "));
            ExitCode::from(2)
        }
    }
}
