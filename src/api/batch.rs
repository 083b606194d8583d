//! Offline batch runs over an image set (`workcell batch`): each image planned as `/v1/pick` would,
//! compared with its ground truth, one JSON line per image in name order, and a summary.
//!
//! A set is a folder of images (PNG, JPEG, BMP, PNM, TIFF), each with an optional sidecar
//! `NAME.json` — the renderer's truth file as it is (`parts` with `camera_from_object` and
//! `centroid_px`, `tags`) — and an optional `set.toml`:
//!
//! ```toml
//! cell = "../../calibration/cells/demo.toml"   # relative to set.toml (`--cell` overrides)
//! [tolerances]
//! position_mm = 1.0      # hand (TCP) position against the truth
//! rotation_deg = 0.5     # hand rotation (parts whose direction is defined)
//! joints_deg = 0.1       # joint targets against the IK of the true hand pose
//! [[images]]             # per-image request and expectation (sidecars stay renderer output)
//! name = "scene_7_0003.jpg"
//! target = "tag:99"
//! current_deg = [0, 0, 0, 0, 0, 0]
//! expect = "UNKNOWN_TARGET"
//! ```
//!
//! An image passes when its status is the expected one (`OK` unless `expect` says otherwise) and,
//! with truth, its errors are within the tolerances and every true part is recognised as its class.
//! Lines never depend on the number of workers; timing fields are left out with `timings = false`.

use super::error::Error;
use crate::config::Cell;
use crate::error::ErrorCode;
use crate::geometry::frames::{Base, Camera, Flange, Object, Tcp, Transform};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Mutex;

fn bad(m: impl Into<String>) -> Error {
    Error::new(ErrorCode::BadInput, m)
}

/// Tolerances an image must meet.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Tolerances {
    pub position_mm: f64,
    pub rotation_deg: f64,
    pub joints_deg: f64,
}

impl Default for Tolerances {
    fn default() -> Self {
        Tolerances {
            position_mm: 1.0,
            rotation_deg: 0.5,
            joints_deg: 0.1,
        }
    }
}

/// A per-image request and expectation from `set.toml`.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImageSpec {
    pub name: String,
    pub target: Option<String>,
    pub current_deg: Option<Vec<f64>>,
    /// The status the image must give (`OK`, or an error code such as `NO_TARGET`).
    pub expect: Option<String>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct SetToml {
    cell: Option<PathBuf>,
    #[serde(default)]
    tolerances: Tolerances,
    #[serde(default)]
    images: Vec<ImageSpec>,
    /// Default joints at capture for every image (eye-in-hand sets).
    current_deg: Option<Vec<f64>>,
}

/// One image of a set.
#[derive(Debug, Clone)]
pub struct Item {
    pub name: String,
    pub image: PathBuf,
    pub sidecar: Option<PathBuf>,
    pub spec: ImageSpec,
}

/// A loaded set.
#[derive(Debug, Clone)]
pub struct BatchSet {
    pub cell_file: PathBuf,
    pub tolerances: Tolerances,
    /// In name order.
    pub items: Vec<Item>,
}

/// Reads a set folder: its images in name order, their sidecars and `set.toml`.
pub fn load_set(dir: &Path, cell: Option<&Path>) -> Result<BatchSet, Error> {
    let toml_path = dir.join("set.toml");
    let st: SetToml = match std::fs::read_to_string(&toml_path) {
        Ok(t) => toml::from_str(&t).map_err(|e| {
            Error::new(
                ErrorCode::BadConfig,
                format!("{}: {}", toml_path.display(), e.message()),
            )
        })?,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => SetToml::default(),
        Err(e) => return Err(bad(format!("{}: {e}", toml_path.display()))),
    };
    let cell_file = match (cell, &st.cell) {
        (Some(c), _) => c.to_path_buf(),
        (None, Some(c)) => dir.join(c),
        (None, None) => return Err(bad("no cell: give --cell or `cell` in set.toml")),
    };
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .map_err(|e| bad(format!("{}: {e}", dir.display())))?
        .filter_map(|e| e.ok())
        .filter(|e| e.path().is_file())
        .filter_map(|e| e.file_name().to_str().map(str::to_string))
        .filter(|n| crate::vision::image::is_image_path(Path::new(n)))
        .collect();
    names.sort();
    if names.is_empty() {
        return Err(bad(format!("{}: no images", dir.display())));
    }
    for s in &st.images {
        if !names.contains(&s.name) {
            return Err(Error::new(
                ErrorCode::BadConfig,
                format!(
                    "{}: images: `{}` is not an image of the set",
                    toml_path.display(),
                    s.name
                ),
            ));
        }
    }
    let items = names
        .into_iter()
        .map(|name| {
            let stem = Path::new(&name)
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
            let sidecar = Some(dir.join(format!("{stem}.json"))).filter(|p| p.is_file());
            let mut spec = st
                .images
                .iter()
                .find(|s| s.name == name)
                .cloned()
                .unwrap_or_default();
            spec.name = name.clone();
            if spec.current_deg.is_none() {
                spec.current_deg = st.current_deg.clone();
            }
            Item {
                image: dir.join(&name),
                name,
                sidecar,
                spec,
            }
        })
        .collect();
    Ok(BatchSet {
        cell_file,
        tolerances: st.tolerances,
        items,
    })
}

/// `--shard K/N`: every N-th item from K (0 ≤ K < N), in the set's order.
pub fn shard(items: Vec<Item>, k: usize, n: usize) -> Vec<Item> {
    items
        .into_iter()
        .enumerate()
        .filter(|(i, _)| i % n == k)
        .map(|(_, it)| it)
        .collect()
}

/// The truth of an image: the renderer's sidecar (other keys ignored).
#[derive(Debug, Clone, Deserialize)]
struct Sidecar {
    #[serde(default)]
    parts: Vec<TruthPart>,
    #[serde(default)]
    tags: Vec<TruthTag>,
    /// A recorded request (`serve --record`): its fields, when set.toml gives none.
    request: Option<SidecarRequest>,
    /// A recorded answer: the replay must give the same.
    recorded: Option<Recorded>,
    /// The joints at capture the renderer placed the camera with (eye-in-hand scenes), deg.
    capture_deg: Option<Vec<f64>>,
}

#[derive(Debug, Clone, Deserialize)]
struct SidecarRequest {
    target: Option<String>,
    current_deg: Option<serde_json::Value>,
}

/// A recorded answer. `target` and `joints_deg` are compared only when the record has them: a PLC
/// row's record is its status alone (its joints are rounded to 0.01°), so `None` means "not
/// recorded", `Some(None)` "recorded as none".
#[derive(Debug, Clone, Deserialize)]
struct Recorded {
    status: String,
    #[serde(default, deserialize_with = "present")]
    target: Option<Option<String>>,
    #[serde(default, deserialize_with = "present")]
    joints_deg: Option<Option<Vec<f64>>>,
}

/// A key that is present (its value may be null): `Some`; an absent key stays the default `None`.
fn present<'de, D, T>(d: D) -> Result<Option<Option<T>>, D::Error>
where
    D: serde::Deserializer<'de>,
    T: Deserialize<'de>,
{
    Option::<T>::deserialize(d).map(Some)
}

/// A replayed joint target equals the recorded one within this (deg; the JSON round trip is exact,
/// so this only absorbs floating-point differences between builds).
const REPLAY_JOINTS_DEG: f64 = 1e-6;

#[derive(Debug, Clone, Deserialize)]
struct TruthTag {
    id: usize,
}

#[derive(Debug, Clone, Deserialize)]
struct TruthPart {
    part: String,
    camera_from_object: [[f64; 4]; 4],
    centroid_px: [f64; 2],
}

/// The target an image's plan chose.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LineTarget {
    pub kind: String,
    pub name: String,
    pub tag_id: Option<usize>,
}

/// A true part and the class it was recognised as (None: not found or rejected).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LineRecognition {
    pub truth: String,
    pub found: Option<String>,
}

/// One image's result: a line of the JSONL.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Line {
    pub image: String,
    pub status: String,
    pub expected: String,
    pub pass: bool,
    /// Why it did not pass (empty when it did).
    pub failures: Vec<String>,
    pub message: Option<String>,
    pub target: Option<LineTarget>,
    /// Hand (TCP) position error against the truth, mm.
    pub position_error_mm: Option<f64>,
    /// Hand rotation error, degrees (None for parts whose direction is a convention).
    pub rotation_error_deg: Option<f64>,
    /// Largest joint difference from the IK of the true hand pose, degrees.
    pub joint_error_deg: Option<f64>,
    pub recognition: Vec<LineRecognition>,
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub timings_ms: Option<BTreeMap<String, f64>>,
}

/// A recognised part is matched to the true part whose centroid is within this many pixels.
const MATCH_PX: f64 = 12.0;

/// Plans one image and compares it with its truth: its expectation, its plan (or the error that
/// ends the line), the plan against a recorded answer and the truth, then the tolerances.
fn evaluate(
    cell: &Cell,
    det: &mut crate::vision::TagDetector,
    item: &Item,
    tol: &Tolerances,
    timings: bool,
) -> Line {
    let (truth, sidecar_error) = match read_sidecar(item) {
        Ok(t) => (t, None),
        Err(e) => (None, Some(e)),
    };
    let recorded = truth.as_ref().and_then(|t| t.recorded.clone());
    let expected = item
        .spec
        .expect
        .clone()
        .or_else(|| recorded.as_ref().map(|r| r.status.clone()))
        .unwrap_or_else(|| "OK".into());
    let mut line = Line::empty(&item.name, "", &expected);
    line.failures.extend(sidecar_error);
    // Read once: the plan and the recognition check both work on these bytes.
    let bytes = std::fs::read(&item.image).map_err(|e| bad(format!("{}: {e}", item.name)));
    let plan = match plan_item(cell, det, item, truth.as_ref(), &bytes) {
        Ok(p) => p,
        Err(e) => return error_line(line, e),
    };
    plan_fields(&mut line, &plan, timings);
    if let Some(r) = &recorded {
        compare_recorded(&mut line, r, &plan);
    }
    if let Some(truth) = &truth {
        compare_hand(cell, &plan, truth, &mut line);
        if let Ok(bytes) = &bytes {
            line.recognition = recognition(cell, bytes, truth, plan.capture_joints.as_deref());
        }
    }
    judge(&mut line, tol);
    line
}

/// Plans an item's bytes as `/v1/pick` would, with its request from set.toml or the sidecar.
fn plan_item(
    cell: &Cell,
    det: &mut crate::vision::TagDetector,
    item: &Item,
    truth: Option<&Sidecar>,
    bytes: &Result<Vec<u8>, Error>,
) -> Result<crate::pick::PickPlan, Error> {
    let bytes = bytes
        .as_ref()
        .map_err(|e| Error::new(e.code, e.message.clone()))?;
    let side_req = truth.and_then(|t| t.request.as_ref());
    let fields = super::PickFields {
        current_deg: current_deg(item, truth),
        target: item
            .spec
            .target
            .clone()
            .or_else(|| side_req.and_then(|r| r.target.clone())),
        camera: None,
        overlay: None,
    };
    super::picking::plan(cell, det, bytes, &fields)
}

/// The line of an image that gave an error instead of a plan: the error's code as its status.
fn error_line(mut line: Line, e: Error) -> Line {
    line.status = e.code.as_str().to_string();
    line.message = Some(e.message);
    line.pass = line.status == line.expected && line.failures.is_empty();
    if line.status != line.expected {
        line.failures
            .push(format!("status {} (expected {})", line.status, line.expected));
    }
    line
}

/// The plan's status (against the expected one), its target and, when asked for, its timings.
fn plan_fields(line: &mut Line, plan: &crate::pick::PickPlan, timings: bool) {
    line.status = super::status_name(plan.status).to_string();
    if line.status != line.expected {
        line.failures
            .push(format!("status {} (expected {})", line.status, line.expected));
    }
    line.target = plan.target.as_ref().map(|t| LineTarget {
        kind: t.kind().as_str().to_string(),
        name: t.name.clone(),
        tag_id: t.tag_id,
    });
    if timings {
        let t = &plan.timings_ms;
        line.timings_ms = Some(BTreeMap::from([
            ("decode".to_string(), t.decode),
            ("tags".to_string(), t.tags),
            ("parts".to_string(), t.parts),
            ("tag_poses".to_string(), t.tag_poses),
            ("plan".to_string(), t.plan),
            ("total".to_string(), t.total),
        ]));
    }
}

/// A replayed answer against the recorded one: its target and joints, where the record has them.
fn compare_recorded(line: &mut Line, r: &Recorded, plan: &crate::pick::PickPlan) {
    let now_target = plan.target.as_ref().map(|t| t.name.clone());
    let now_joints = plan.grasp.as_ref().map(|g| g.joints_deg.clone());
    let same_joints = match (&r.joints_deg, &now_joints) {
        (None, _) | (Some(None), None) => true,
        (Some(Some(a)), Some(b)) => {
            a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() <= REPLAY_JOINTS_DEG)
        }
        _ => false,
    };
    let same_target = r.target.as_ref().is_none_or(|t| *t == now_target);
    if !same_target || !same_joints {
        line.failures.push(format!(
            "answer changed: target {:?} → {:?}, joints {:?} → {:?}",
            r.target.clone().flatten(),
            now_target,
            r.joints_deg.clone().flatten(),
            now_joints
        ));
    }
}

/// The errors beyond the tolerances and the parts recognised as another class, as failures; the
/// line passes without any.
fn judge(line: &mut Line, tol: &Tolerances) {
    if let Some(e) = line.position_error_mm.filter(|e| *e > tol.position_mm) {
        line.failures
            .push(format!("hand position error {e:.3} mm > {} mm", tol.position_mm));
    }
    if let Some(e) = line.rotation_error_deg.filter(|e| *e > tol.rotation_deg) {
        line.failures
            .push(format!("hand rotation error {e:.3}° > {}°", tol.rotation_deg));
    }
    if let Some(e) = line.joint_error_deg.filter(|e| *e > tol.joints_deg) {
        line.failures
            .push(format!("joint error {e:.3}° > {}°", tol.joints_deg));
    }
    for r in &line.recognition {
        if r.found.as_deref() != Some(r.truth.as_str()) {
            line.failures.push(format!(
                "{} recognised as {}",
                r.truth,
                r.found.as_deref().unwrap_or("nothing")
            ));
        }
    }
    line.pass = line.failures.is_empty();
}

/// The plan's hand pose against the true one: the TCP the chosen part's truth (nearest of its class,
/// over its grasps) asks for, and the IK of that pose.
fn compare_hand(cell: &Cell, plan: &crate::pick::PickPlan, truth: &Sidecar, line: &mut Line) {
    let (Some(rc), Some(frames), Some(target)) = (&cell.robot, &plan.frames, &plan.target) else {
        return;
    };
    if truth.parts.is_empty() {
        return; // a recorded sidecar: no truth poses
    }
    let Some(part) = cell.parts.get(&target.name) else {
        return;
    };
    // The joints the plan placed the camera with (eye-in-hand), whichever source gave them.
    let capture = plan.capture_joints.clone();
    let Ok(bfc) = cell.base_from_camera(capture.as_deref()) else {
        return;
    };
    let got = &frames.base_from_tcp_grasp;
    let best = truth
        .parts
        .iter()
        .filter(|t| t.part == target.name)
        .filter_map(|t| Transform::<Camera, Object>::from_rows(&t.camera_from_object).ok())
        .flat_map(|cfo| {
            part.grasps
                .iter()
                .map(move |g| -> Transform<Base, Tcp> { (bfc * cfo * g.object_from_grasp).identify_src() })
        })
        .min_by(|a, b| a.distance_to(got).0.total_cmp(&b.distance_to(got).0));
    let Some(want) = best else {
        line.failures
            .push(format!("no true {} in the sidecar", target.name));
        return;
    };
    let (dp, dr) = want.distance_to(got);
    line.position_error_mm = Some(dp * 1e3);
    if !part.direction_defined {
        return;
    }
    line.rotation_error_deg = Some(dr.to_degrees());
    let (Some(grasp), true) = (&plan.grasp, plan.status == crate::pick::Status::Ok) else {
        return;
    };
    let true_flange: Transform<Base, Flange> = want * rc.flange_from_tcp.inverse();
    let current = capture.clone().or_else(|| Some(grasp.joints_rad.clone()));
    if let Ok(res) = crate::kinematics::ik(
        &rc.robot,
        &true_flange,
        &crate::kinematics::IkOptions {
            current: current.as_deref(),
            force_numeric: false,
        },
    ) {
        if let Some(best) = res.solutions.first() {
            let d = best
                .joints_deg
                .iter()
                .zip(&grasp.joints_deg)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            line.joint_error_deg = Some(d);
        }
    }
}

/// Each true part and what the analysis recognised at its centroid.
fn recognition(cell: &Cell, bytes: &[u8], truth: &Sidecar, capture: Option<&[f64]>) -> Vec<LineRecognition> {
    let found = crate::perception::analyze_encoded(cell, bytes, capture)
        .map(|a| a.parts)
        .unwrap_or_default();
    // A part that carries one of the image's tags is located by it, not by its silhouette (the
    // printed tag is a hole in it): not a recognition case.
    let by_tag: Vec<&str> = cell
        .robot
        .iter()
        .flat_map(|rc| &rc.tagged_objects)
        .filter(|o| truth.tags.iter().any(|t| t.id == o.tag))
        .map(|o| o.object.as_str())
        .collect();
    truth
        .parts
        .iter()
        .filter(|t| !by_tag.contains(&t.part.as_str()))
        .map(|t| {
            let near = found
                .iter()
                .map(|f| {
                    let d = ((f.centroid_px[0] - t.centroid_px[0]).powi(2)
                        + (f.centroid_px[1] - t.centroid_px[1]).powi(2))
                    .sqrt();
                    (d, f)
                })
                .filter(|(d, _)| *d <= MATCH_PX)
                .min_by(|a, b| a.0.total_cmp(&b.0));
            LineRecognition {
                truth: t.part.clone(),
                found: near.and_then(|(_, f)| f.recognition.part.clone()),
            }
        })
        .collect()
}

/// Runs the set's items on `jobs` threads (one tag detector each); `done(line)` is called in item
/// order as soon as every earlier line is done (so a stopped run keeps a prefix). Stops early when
/// `stop` is set. Returns the lines in item order.
pub fn run(
    cell: &Cell,
    items: &[Item],
    tol: &Tolerances,
    jobs: usize,
    timings: bool,
    stop: &AtomicBool,
    mut done: impl FnMut(&Line) + Send,
) -> Result<Vec<Line>, Error> {
    let n = items.len();
    let next = AtomicUsize::new(0);
    let slots: Mutex<Vec<Option<Line>>> = Mutex::new(vec![None; n]);
    let ready = std::sync::Condvar::new();
    let jobs = jobs.clamp(1, 64).min(n.max(1));
    let mut dets = Vec::with_capacity(jobs);
    for _ in 0..jobs {
        dets.push(crate::vision::TagDetector::new(&cell.tags.detector)?);
    }
    let mut emitted = Vec::with_capacity(n);
    std::thread::scope(|s| {
        for mut det in dets {
            let (next, slots, ready) = (&next, &slots, &ready);
            s.spawn(move || loop {
                if stop.load(Ordering::Relaxed) {
                    break;
                }
                let i = next.fetch_add(1, Ordering::Relaxed);
                if i >= n {
                    break;
                }
                let item = &items[i];
                // A fault on one image is that image's INTERNAL line, never a stalled run.
                let line = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                    evaluate(cell, &mut det, item, tol, timings)
                }))
                .unwrap_or_else(|_| internal_line(item));
                if let Ok(mut g) = slots.lock() {
                    g[i] = Some(line);
                }
                ready.notify_all();
            });
        }
        // The writer: lines in order as they complete; after a stop, the ones already started.
        let mut i = 0;
        let mut g = slots.lock().unwrap_or_else(|p| p.into_inner());
        while i < n {
            if let Some(line) = g[i].take() {
                drop(g);
                done(&line);
                emitted.push(line);
                i += 1;
                g = slots.lock().unwrap_or_else(|p| p.into_inner());
                continue;
            }
            if stop.load(Ordering::Relaxed) && i >= next.load(Ordering::Relaxed).min(n) {
                break;
            }
            g = match ready.wait_timeout(g, std::time::Duration::from_millis(50)) {
                Ok((g, _)) => g,
                Err(p) => p.into_inner().0,
            };
        }
    });
    Ok(emitted)
}

fn internal_line(item: &Item) -> Line {
    let expected = item.spec.expect.clone().unwrap_or_else(|| "OK".into());
    let mut l = Line::empty(&item.name, ErrorCode::Internal.as_str(), &expected);
    l.failures
        .push("the evaluation failed (a fault of the service)".into());
    l
}

impl Line {
    /// A line with no results yet.
    fn empty(image: &str, status: &str, expected: &str) -> Line {
        Line {
            image: image.to_string(),
            status: status.to_string(),
            expected: expected.to_string(),
            pass: false,
            failures: Vec::new(),
            message: None,
            target: None,
            position_error_mm: None,
            rotation_error_deg: None,
            joint_error_deg: None,
            recognition: Vec::new(),
            timings_ms: None,
        }
    }
}

/// An item's sidecar: None without one, the reason when it cannot be read or parsed.
fn read_sidecar(item: &Item) -> Result<Option<Sidecar>, String> {
    let Some(p) = &item.sidecar else {
        return Ok(None);
    };
    let text = std::fs::read_to_string(p).map_err(|e| format!("sidecar: {e}"))?;
    serde_json::from_str(&text)
        .map(Some)
        .map_err(|e| format!("sidecar: {e}"))
}

/// The joints at capture of an item (user units): set.toml's, else the sidecar's recorded request,
/// else the renderer's capture joints.
fn current_deg(item: &Item, side: Option<&Sidecar>) -> Option<serde_json::Value> {
    item.spec
        .current_deg
        .as_ref()
        .map(|q| serde_json::json!(q))
        .or_else(|| {
            side.and_then(|s| s.request.as_ref())
                .and_then(|r| r.current_deg.clone())
        })
        .or_else(|| {
            side.and_then(|s| s.capture_deg.as_ref())
                .map(|q| serde_json::json!(q))
        })
}

/// A thumbnail for the report: the image's name, its caption and its overlay PNG.
pub struct Thumb {
    pub image: String,
    pub caption: String,
    pub png: Vec<u8>,
}

/// The overlay thumbnail (at most 320 px wide) of an item, for the report; None when the image
/// cannot be decoded or analysed.
pub fn thumbnail(cell: &Cell, item: &Item, line: &Line) -> Option<Thumb> {
    let bytes = std::fs::read(&item.image).ok()?;
    let side = read_sidecar(item).ok().flatten();
    let user = current_deg(item, side.as_ref()).and_then(|v| super::joints_value(&v).ok());
    let capture = match (&cell.robot, &user) {
        (Some(rc), Some(q)) => Some(rc.robot.joints_from_user(q)),
        _ => None,
    };
    let decoded = crate::perception::decode(cell, &bytes).ok()?;
    let plane = cell.camera_from_plane(capture.as_deref()).ok()?;
    let a = crate::perception::analyze(cell, &decoded.image, &plane).ok()?;
    let png = crate::perception::overlay_png_at_most(&decoded.image, &a, 320).ok()?;
    let caption = if line.pass {
        format!(
            "{} · position error {:.4} mm",
            line.status,
            line.position_error_mm.unwrap_or(0.0)
        )
    } else {
        format!("{} · {}", line.status, line.failures.join("; "))
    };
    Some(Thumb {
        image: line.image.clone(),
        caption,
        png,
    })
}

/// median, p95, max of a sample.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Spread {
    pub n: usize,
    pub median: Option<f64>,
    pub p95: Option<f64>,
    pub max: Option<f64>,
}

impl Spread {
    pub fn of(mut v: Vec<f64>) -> Spread {
        v.retain(|x| x.is_finite());
        v.sort_by(f64::total_cmp);
        let q = |p: f64| -> Option<f64> {
            if v.is_empty() {
                return None;
            }
            // Nearest rank.
            let k = ((p * v.len() as f64).ceil() as usize).clamp(1, v.len());
            Some(v[k - 1])
        };
        Spread {
            n: v.len(),
            median: q(0.5),
            p95: q(0.95),
            max: v.last().copied(),
        }
    }
}

/// The summary of a run (from its lines alone, so merged shards summarise as one run).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    pub images: usize,
    pub passed: usize,
    pub failed: usize,
    pub by_status: BTreeMap<String, usize>,
    pub position_error_mm: Spread,
    pub rotation_error_deg: Spread,
    pub joint_error_deg: Spread,
    /// Recognised as their class ÷ true parts (None without truth).
    pub recognition_accuracy: Option<f64>,
    /// truth class → recognised class (`none` when not found) → count.
    pub confusion: BTreeMap<String, BTreeMap<String, usize>>,
    /// Per image and per stage (ms); absent with `--no-timings`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub time_ms: Option<BTreeMap<String, Spread>>,
    /// The images that did not pass, in order.
    pub failures: Vec<String>,
}

pub fn summary(lines: &[Line]) -> Summary {
    let mut by_status = BTreeMap::new();
    let mut confusion: BTreeMap<String, BTreeMap<String, usize>> = BTreeMap::new();
    let (mut right, mut total) = (0usize, 0usize);
    for l in lines {
        *by_status.entry(l.status.clone()).or_insert(0) += 1;
        for r in &l.recognition {
            total += 1;
            right += (r.found.as_deref() == Some(r.truth.as_str())) as usize;
            *confusion
                .entry(r.truth.clone())
                .or_default()
                .entry(r.found.clone().unwrap_or_else(|| "none".into()))
                .or_insert(0) += 1;
        }
    }
    let timed: Vec<&BTreeMap<String, f64>> = lines.iter().filter_map(|l| l.timings_ms.as_ref()).collect();
    let time_ms = (!timed.is_empty()).then(|| {
        let stages: std::collections::BTreeSet<&String> = timed.iter().flat_map(|t| t.keys()).collect();
        stages
            .into_iter()
            .map(|k| {
                (
                    k.clone(),
                    Spread::of(timed.iter().filter_map(|t| t.get(k).copied()).collect()),
                )
            })
            .collect()
    });
    let passed = lines.iter().filter(|l| l.pass).count();
    Summary {
        images: lines.len(),
        passed,
        failed: lines.len() - passed,
        by_status,
        position_error_mm: Spread::of(lines.iter().filter_map(|l| l.position_error_mm).collect()),
        rotation_error_deg: Spread::of(lines.iter().filter_map(|l| l.rotation_error_deg).collect()),
        joint_error_deg: Spread::of(lines.iter().filter_map(|l| l.joint_error_deg).collect()),
        recognition_accuracy: (total > 0).then(|| right as f64 / total as f64),
        confusion,
        time_ms,
        failures: lines
            .iter()
            .filter(|l| !l.pass)
            .map(|l| l.image.clone())
            .collect(),
    }
}

/// Reads a JSONL of lines.
pub fn read_lines(path: &Path) -> Result<Vec<Line>, Error> {
    let text = std::fs::read_to_string(path).map_err(|e| bad(format!("{}: {e}", path.display())))?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            serde_json::from_str(l)
                .map_err(|e| Error::new(ErrorCode::BadJson, format!("{}:{}: {e}", path.display(), i + 1)))
        })
        .collect()
}

/// Shard outputs joined into the lines one run would give (sorted by image name; an image twice is
/// an error).
pub fn merge(parts: Vec<Vec<Line>>) -> Result<Vec<Line>, Error> {
    let mut all: Vec<Line> = parts.into_iter().flatten().collect();
    all.sort_by(|a, b| a.image.cmp(&b.image));
    if let Some(w) = all.windows(2).find(|w| w[0].image == w[1].image) {
        return Err(bad(format!("{} is in two shard outputs", w[0].image)));
    }
    Ok(all)
}

/// One image's change between two runs.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Change {
    pub image: String,
    /// `regression` (passed, now fails, or gone), `fixed`, `changed` (status, target or pose moved
    /// beyond the tolerance while passing both times), `new`.
    pub kind: &'static str,
    pub detail: String,
}

/// What changed from `old` to `new`; the position/rotation moves are judged against `tol`.
pub fn compare(old: &[Line], new: &[Line], tol: &Tolerances) -> Vec<Change> {
    let mut out = Vec::new();
    let olds: BTreeMap<&str, &Line> = old.iter().map(|l| (l.image.as_str(), l)).collect();
    let news: BTreeMap<&str, &Line> = new.iter().map(|l| (l.image.as_str(), l)).collect();
    for (name, o) in &olds {
        let Some(n) = news.get(name) else {
            out.push(Change {
                image: name.to_string(),
                kind: "regression",
                detail: "missing from the new run".into(),
            });
            continue;
        };
        let c = |kind, detail: String| Change {
            image: name.to_string(),
            kind,
            detail,
        };
        if o.pass && !n.pass {
            out.push(c("regression", n.failures.join("; ")));
        } else if !o.pass && n.pass {
            out.push(c("fixed", format!("was: {}", o.failures.join("; "))));
        } else if o.status != n.status || o.target != n.target {
            out.push(c(
                "changed",
                format!(
                    "status {} → {}, target {:?} → {:?}",
                    o.status,
                    n.status,
                    o.target.as_ref().map(|t| &t.name),
                    n.target.as_ref().map(|t| &t.name)
                ),
            ));
        } else {
            let moved = |a: Option<f64>, b: Option<f64>, t: f64| match (a, b) {
                (Some(a), Some(b)) => (b - a).abs() > t,
                _ => false,
            };
            if moved(o.position_error_mm, n.position_error_mm, tol.position_mm)
                || moved(o.rotation_error_deg, n.rotation_error_deg, tol.rotation_deg)
            {
                out.push(c(
                    "changed",
                    format!(
                        "position error {:?} → {:?} mm, rotation error {:?} → {:?}°",
                        o.position_error_mm, n.position_error_mm, o.rotation_error_deg, n.rotation_error_deg
                    ),
                ));
            }
        }
    }
    for name in news.keys().filter(|n| !olds.contains_key(*n)) {
        out.push(Change {
            image: name.to_string(),
            kind: "new",
            detail: String::new(),
        });
    }
    out
}
