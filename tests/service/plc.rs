//! The cell network's side: a client that behaves like a PLC (raw TCP, HTTP/1.0 or 1.1 keep-alive, no
//! `Host`, `Content-Type: text/html`, retries with the same `seq`) against a real listener, with
//! `folder` and `push` cameras; the flat answer's size and order; busy, stale, no frame, camera down;
//! the API key and Basic auth.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::time::Duration;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use workcell::config::Cell;
use workcell::error::ErrorCode;
use workcell::{http::AppState, service::Settings};

use crate::support::{demo_png, root};
use workcell_test_support::{postgres as pg, scratch};

mod hardening;

/// calibration/ copied for test `tag`, the demo cell's `[[cameras]]` replaced by `cameras` (TOML).
fn cell_with_cameras(tag: &str, cameras: &str) -> PathBuf {
    let dir = scratch::calibration_copy("plc", tag);
    let file = dir.join("cells/demo.toml");
    let text = std::fs::read_to_string(&file).unwrap();
    let cut = text.find("[[cameras]]").unwrap();
    std::fs::write(&file, format!("{}{cameras}", &text[..cut])).unwrap();
    file
}

/// Serves `cell` on a loopback port; returns the address.
async fn serve(cell: &Path, settings: Settings) -> std::net::SocketAddr {
    let st = AppState::new(Cell::load(cell).unwrap(), settings).unwrap();
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    tokio::spawn(workcell::http::serve(listener, st));
    addr
}

fn quiet() -> Settings {
    Settings {
        access_log: false,
        plc_timeout: Duration::from_millis(1500),
        ..Settings::default()
    }
}

/// One HTTP answer read off a stream: status line, headers (lower-case names), body by
/// Content-Length.
struct Answer {
    status: u16,
    headers: Vec<(String, String)>,
    body: Vec<u8>,
}

impl Answer {
    fn header(&self, k: &str) -> Option<&str> {
        self.headers.iter().find(|(n, _)| n == k).map(|(_, v)| v.as_str())
    }
    fn json(&self) -> Value {
        serde_json::from_slice(&self.body)
            .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&self.body)))
    }
    fn text(&self) -> String {
        String::from_utf8_lossy(&self.body).into_owned()
    }
}

async fn read_answer(s: &mut TcpStream) -> Answer {
    let mut buf = Vec::new();
    let mut tmp = [0u8; 4096];
    let head_end = loop {
        if let Some(i) = buf.windows(4).position(|w| w == b"\r\n\r\n") {
            break i + 4;
        }
        let n = tokio::time::timeout(Duration::from_secs(10), s.read(&mut tmp))
            .await
            .expect("no answer within 10 s")
            .unwrap();
        assert!(
            n > 0,
            "connection closed before the head: {}",
            String::from_utf8_lossy(&buf)
        );
        buf.extend_from_slice(&tmp[..n]);
    };
    let head = String::from_utf8_lossy(&buf[..head_end]).into_owned();
    let mut lines = head.split("\r\n");
    let status: u16 = lines.next().unwrap().split(' ').nth(1).unwrap().parse().unwrap();
    let headers: Vec<(String, String)> = lines
        .filter_map(|l| l.split_once(':'))
        .map(|(k, v)| (k.trim().to_ascii_lowercase(), v.trim().to_string()))
        .collect();
    let len: usize = headers
        .iter()
        .find(|(k, _)| k == "content-length")
        .map(|(_, v)| v.parse().unwrap())
        .expect("a PLC answer has Content-Length");
    let mut body = buf[head_end..].to_vec();
    while body.len() < len {
        let n = tokio::time::timeout(Duration::from_secs(10), s.read(&mut tmp))
            .await
            .unwrap()
            .unwrap();
        assert!(n > 0);
        body.extend_from_slice(&tmp[..n]);
    }
    body.truncate(len);
    Answer {
        status,
        headers,
        body,
    }
}

/// What a PLC sends: HTTP/1.0 (or 1.1), no Host, `text/html`, the JSON as the body.
fn plc_request(version: &str, path: &str, body: &str, extra: &str) -> Vec<u8> {
    format!(
        "POST {path} HTTP/{version}\r\nContent-Type: text/html\r\n{extra}Content-Length: {}\r\n\r\n{body}",
        body.len()
    )
    .into_bytes()
}

/// One request on a fresh HTTP/1.0 connection.
async fn plc(addr: std::net::SocketAddr, path: &str, body: &str, extra: &str) -> Answer {
    let mut s = TcpStream::connect(addr).await.unwrap();
    s.write_all(&plc_request("1.0", path, body, extra)).await.unwrap();
    read_answer(&mut s).await
}

async fn get(addr: std::net::SocketAddr, path: &str) -> Answer {
    let mut s = TcpStream::connect(addr).await.unwrap();
    s.write_all(format!("GET {path} HTTP/1.0\r\n\r\n").as_bytes())
        .await
        .unwrap();
    read_answer(&mut s).await
}

async fn push(addr: std::net::SocketAddr, camera: &str, png: &[u8]) {
    let mut s = TcpStream::connect(addr).await.unwrap();
    let mut req = format!(
        "PUT /v1/cameras/{camera}/frame HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: image/png\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
        png.len()
    )
    .into_bytes();
    req.extend_from_slice(png);
    s.write_all(&req).await.unwrap();
    let a = read_answer(&mut s).await;
    assert_eq!(a.status, 200, "{}", a.text());
}

/// The keys of a flat answer in the order they appear.
fn key_order(text: &str) -> Vec<String> {
    text.trim_matches(|c| c == '{' || c == '}')
        .split(',')
        .map(|kv| kv.split(':').next().unwrap().trim_matches('"').to_string())
        .collect()
}

const ABB_KEYS: [&str; 23] = [
    "st", "seq", "j1", "j2", "j3", "j4", "j5", "j6", "x", "y", "z", "q1", "q2", "q3", "q4", "ap", "gw", "gf",
    "gv", "fa", "nc", "ms", "m",
];

fn st(a: &Answer) -> u64 {
    a.json()["st"].as_u64().unwrap()
}

#[test]
fn the_longest_possible_answer_fits_an_s7_string() {
    // Every field at its bound for the demo cell (6-axis IRB 120, ABB quaternion): joint limits, the
    // workspace box, the gripper's limits, saturated timings, seq 65535.
    let cell = Cell::load(&root().join("calibration/cells/demo.toml")).unwrap();
    let longest = workcell::api::longest_answer(&cell);
    assert!(
        longest.len() <= workcell::api::PLC_STRING_BYTES,
        "{} bytes: {longest}",
        longest.len()
    );
    assert_eq!(key_order(&longest), ABB_KEYS);
    assert!(longest.is_ascii());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_plc_client_picks_from_push_and_folder_cameras_and_retries_get_the_same_bytes() {
    let frames = std::env::temp_dir().join(format!("workcell_plc_frames_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&frames);
    std::fs::create_dir_all(&frames).unwrap();
    std::fs::write(frames.join("a.png"), demo_png()).unwrap();
    let cell = cell_with_cameras(
        "cams",
        &format!(
            r#"
[[cameras]]
id = "station"
source = "push"
max_frame_age_ms = 400

[[cameras]]
id = "table"
source = "folder"
path = "{}"
interval_ms = 50

[[cameras]]
id = "gone"
source = "folder"
path = "no/such/folder"
"#,
            frames.display()
        ),
    );
    let addr = serve(&cell, quiet()).await;

    // No frame yet on the push camera: NO_FRAME, as a number, over HTTP 200 with Content-Length.
    let a = plc(addr, "/v1/plc/pick", r#"{"seq":1,"camera":"station"}"#, "").await;
    assert_eq!(a.status, 200);
    assert_eq!(st(&a), ErrorCode::NoFrame.numeric() as u64, "{}", a.text());
    assert_eq!(a.json()["m"], "NO_FRAME");
    assert_eq!(key_order(&a.text()), ABB_KEYS);
    assert_eq!(a.header("content-type"), Some("application/json"));

    // A folder that does not exist: the camera is down.
    tokio::time::sleep(Duration::from_millis(300)).await;
    let a = plc(addr, "/v1/plc/pick", r#"{"seq":2,"camera":"gone"}"#, "").await;
    assert_eq!(st(&a), ErrorCode::CameraDown.numeric() as u64, "{}", a.text());

    // A pushed frame: a pick; the same seq again (a PLC retry) is the same bytes, `ms` included.
    push(addr, "station", &demo_png()).await;
    let first = plc(addr, "/v1/plc/pick", r#"{"seq":3,"camera":"station"}"#, "").await;
    assert_eq!(st(&first), 0, "{}", first.text());
    assert!(
        first.body.len() <= workcell::api::PLC_STRING_BYTES,
        "{}",
        first.text()
    );
    let v = first.json();
    assert_eq!(v["seq"], 3);
    assert_eq!(v["m"], "");
    assert!(v["gw"].as_f64().unwrap() > 0.0 && v["gf"].as_f64().unwrap() > 0.0);
    assert!(v["nc"].as_u64().unwrap() >= 1);
    let q: Vec<f64> = ["q1", "q2", "q3", "q4"]
        .iter()
        .map(|k| v[*k].as_f64().unwrap())
        .collect();
    assert!(q[0] >= 0.0 && (q.iter().map(|x| x * x).sum::<f64>().sqrt() - 1.0).abs() < 3e-4);
    let retry = plc(addr, "/v1/plc/pick", r#"{"seq":3,"camera":"station"}"#, "").await;
    assert_eq!(
        retry.body, first.body,
        "a retried seq must return the first answer byte for byte"
    );
    // …also when sent from the query string on HTTP/1.1 keep-alive, twice on one connection.
    let mut s = TcpStream::connect(addr).await.unwrap();
    for _ in 0..2 {
        s.write_all(&plc_request("1.1", "/v1/plc/pick?seq=3&camera=station", "", ""))
            .await
            .unwrap();
        let again = read_answer(&mut s).await;
        assert_eq!(again.body, first.body);
    }
    // …and on HTTP/1.0 with `Connection: keep-alive` (CODESYS clients), twice on one connection.
    let mut s = TcpStream::connect(addr).await.unwrap();
    for _ in 0..2 {
        s.write_all(&plc_request(
            "1.0",
            "/v1/plc/pick",
            r#"{"seq":3}"#,
            "Connection: keep-alive\r\n",
        ))
        .await
        .unwrap();
        let again = read_answer(&mut s).await;
        assert_eq!(again.body, first.body);
    }
    let stored = get(addr, "/v1/plc/result?seq=3").await;
    assert_eq!(stored.body, first.body);

    // What the camera sees, and with the analysis drawn on it.
    let plain = get(addr, "/v1/cameras/station/frame").await;
    let drawn = get(addr, "/v1/cameras/station/frame?overlay=1").await;
    assert_eq!((plain.status, drawn.status), (200, 200));
    assert_eq!(drawn.header("content-type"), Some("image/png"));
    assert_eq!(drawn.header("x-frame-camera"), Some("station"));
    assert_eq!(&drawn.body[16..24], &plain.body[16..24], "same size");
    assert_ne!(drawn.body, plain.body, "the overlay draws on the frame");
    assert_eq!(get(addr, "/v1/cameras/station/frame?overlay=2").await.status, 400);

    // The same joints as the main API on the same image (to the answer's 0.01°).
    let mut s = TcpStream::connect(addr).await.unwrap();
    let png = demo_png();
    let mut req = format!(
        "POST /v1/pick HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: image/png\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
        png.len()
    )
    .into_bytes();
    req.extend_from_slice(&png);
    s.write_all(&req).await.unwrap();
    let main = read_answer(&mut s).await.json();
    for (i, j) in main["grasp"]["joints_deg"].as_array().unwrap().iter().enumerate() {
        let flat = v[format!("j{}", i + 1)].as_f64().unwrap();
        assert!(
            (flat - j.as_f64().unwrap()).abs() <= 0.005 + 1e-9,
            "j{}: {flat} vs {j}",
            i + 1
        );
    }
    let pos = &main["frames"]["base_from_tcp_grasp"]["position_m"];
    for (i, k) in ["x", "y", "z"].iter().enumerate() {
        let mm = pos[i].as_f64().unwrap() * 1e3;
        assert!((v[*k].as_f64().unwrap() - mm).abs() <= 0.005 + 1e-9, "{k}");
    }

    // The frame ages past max_frame_age_ms: STALE_FRAME.
    tokio::time::sleep(Duration::from_millis(500)).await;
    let a = plc(addr, "/v1/plc/pick", r#"{"seq":4,"camera":"station"}"#, "").await;
    assert_eq!(st(&a), ErrorCode::StaleFrame.numeric() as u64, "{}", a.text());

    // A folder camera.
    let a = plc(addr, "/v1/plc/pick", "seq=5&camera=table", "").await;
    assert_eq!(st(&a), 0, "{}", a.text());
    assert_eq!(a.json()["j1"], v["j1"]);

    // Bad requests are flat answers too.
    let a = plc(addr, "/v1/plc/pick", r#"{"camera":"table"}"#, "").await;
    assert_eq!(st(&a), ErrorCode::BadArgument.numeric() as u64);
    let a = plc(addr, "/v1/plc/pick", r#"{"seq":6,"camera":"nope"}"#, "").await;
    assert_eq!(st(&a), ErrorCode::UnknownCamera.numeric() as u64);
    let a = get(addr, "/v1/plc/result?seq=999").await;
    assert_eq!(st(&a), ErrorCode::NotFound.numeric() as u64);
    // The last answered seq is 5: a camera the cell does not have is refused before the store.
    let status = get(addr, "/v1/plc/status").await.json();
    assert_eq!(
        (status["seq"].as_u64(), status["state"].as_u64()),
        (Some(5), Some(2))
    );
    std::fs::remove_dir_all(&frames).ok();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_new_seq_while_a_pick_runs_is_busy_and_the_waiting_pick_completes() {
    let cell = cell_with_cameras("busy", "[[cameras]]\nid = \"station\"\nsource = \"push\"\n");
    let addr = serve(&cell, quiet()).await;
    // seq 1 asks for a fresh frame (triggered capture): it waits for the next push.
    let waiting = tokio::spawn(async move { plc(addr, "/v1/plc/pick", r#"{"seq":1,"fresh":1}"#, "").await });
    tokio::time::sleep(Duration::from_millis(200)).await;
    let busy = plc(addr, "/v1/plc/pick", r#"{"seq":2}"#, "").await;
    assert_eq!(st(&busy), ErrorCode::Busy.numeric() as u64, "{}", busy.text());
    let status = get(addr, "/v1/plc/status").await.json();
    assert_eq!(status["state"], 1);
    assert_eq!(status["m"], "busy");
    push(addr, "station", &demo_png()).await;
    let done = waiting.await.unwrap();
    assert_eq!(st(&done), 0, "{}", done.text());
    // BUSY was not stored: seq 2 can run now. A fresh pick with no new frame gives NO_FRAME in time.
    let a = plc(addr, "/v1/plc/pick", r#"{"seq":2}"#, "").await;
    assert_eq!(st(&a), 0, "{}", a.text());
    let a = plc(addr, "/v1/plc/pick", r#"{"seq":3,"fresh":1}"#, "").await;
    assert_eq!(st(&a), ErrorCode::NoFrame.numeric() as u64, "{}", a.text());
    // It waited 80 % of the PLC timeout for the frame (the rest is the pick's).
    assert!(a.json()["ms"].as_u64().unwrap() >= 1200, "{}", a.text());
    let status = get(addr, "/v1/plc/status").await.json();
    assert_eq!(
        (status["state"].as_u64(), status["seq"].as_u64()),
        (Some(0), Some(3))
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn plc_routes_take_an_api_key_or_basic_auth() {
    let cell = cell_with_cameras("auth", "[[cameras]]\nid = \"station\"\nsource = \"push\"\n");
    let addr = serve(
        &cell,
        Settings {
            token: Some("s3cret".into()),
            ..quiet()
        },
    )
    .await;
    let a = plc(addr, "/v1/plc/pick", r#"{"seq":1}"#, "").await;
    assert_eq!(a.status, 401);
    assert_eq!(a.header("www-authenticate"), Some("Basic realm=\"workcell\""));
    assert_eq!(st(&a), ErrorCode::Unauthorized.numeric() as u64);
    for (path, extra) in [
        ("/v1/plc/pick?key=s3cret", ""),
        ("/v1/plc/pick", "X-API-Key: s3cret\r\n"),
        // plc:s3cret
        ("/v1/plc/pick", "Authorization: Basic cGxjOnMzY3JldA==\r\n"),
        ("/v1/plc/pick", "Authorization: Bearer s3cret\r\n"),
    ] {
        let a = plc(addr, path, r#"{"seq":1}"#, extra).await;
        assert_eq!(a.status, 200, "{path} {extra}");
        assert_eq!(st(&a), ErrorCode::NoFrame.numeric() as u64, "{}", a.text());
    }
    let a = plc(addr, "/v1/plc/pick?key=wrong", r#"{"seq":1}"#, "").await;
    assert_eq!(a.status, 401);
}

/// Aravis's simulated GigE Vision camera on loopback (`arv-fake-gv-camera-0.8` from Debian's
/// aravis-tools), stopped when dropped. One at a time: they all listen on GVCP port 3956.
struct FakeCamera(std::process::Child);

impl FakeCamera {
    fn start() -> FakeCamera {
        let child = std::process::Command::new("arv-fake-gv-camera-0.8")
            .args(["-i", "127.0.0.1", "-s", "WCTEST"])
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .expect("arv-fake-gv-camera-0.8 (Debian's aravis-tools; scripts/install-deps.sh installs it)");
        FakeCamera(child)
    }
}

impl Drop for FakeCamera {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

static SIMULATOR: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

/// The camera's `frames_total` and `connected` from `GET /v1/cameras`.
async fn camera_state(addr: std::net::SocketAddr, id: &str) -> (u64, bool) {
    let v = get(addr, "/v1/cameras").await.json();
    let c = v["cameras"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["id"] == id)
        .unwrap()
        .clone();
    (
        c["frames_total"].as_u64().unwrap(),
        c["connected"].as_bool().unwrap(),
    )
}

/// Polls `f` every 100 ms for up to `secs`; panics with `what` when it never holds.
async fn within<F, Fut>(secs: u64, what: &str, mut f: F)
where
    F: FnMut() -> Fut,
    Fut: std::future::Future<Output = bool>,
{
    let until = std::time::Instant::now() + Duration::from_secs(secs);
    while std::time::Instant::now() < until {
        if f().await {
            return;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    panic!("not within {secs} s: {what}");
}

const CAMERA_STATES: [ErrorCode; 4] = [
    ErrorCode::NoFrame,
    ErrorCode::StaleFrame,
    ErrorCode::CameraDown,
    ErrorCode::Timeout,
];

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_genicam_camera_streams_goes_down_when_killed_and_recovers() {
    let _one = SIMULATOR.lock().await;
    let sim = FakeCamera::start();
    let cell = cell_with_cameras(
        "gige",
        "[[cameras]]\nid = \"gige\"\nsource = \"genicam\"\ndevice = \"127.0.0.1\"\nregion_px = [0, 0, 1280, 720]\nframe_rate_hz = 10.0\nmax_frame_age_ms = 2000\n",
    );
    let addr = serve(&cell, quiet()).await;
    within(15, "frames from the simulated camera", || async {
        camera_state(addr, "gige").await.0 >= 2
    })
    .await;
    // What the camera sees: a 1280×720 grey frame through the GigE Vision stack.
    let png = get(addr, "/v1/cameras/gige/frame").await;
    assert_eq!(png.status, 200);
    assert_eq!(&png.body[..8], b"\x89PNG\r\n\x1a\n");
    assert_eq!(u32::from_be_bytes(png.body[16..20].try_into().unwrap()), 1280);
    assert_eq!(u32::from_be_bytes(png.body[20..24].try_into().unwrap()), 720);
    // A pick answer on its frame: the simulator's test pattern holds no part, so a plan status, not
    // a camera state.
    let a = plc(addr, "/v1/plc/pick", r#"{"seq":1,"camera":"gige"}"#, "").await;
    let code = st(&a);
    assert!(
        !CAMERA_STATES.iter().any(|c| c.numeric() as u64 == code),
        "{}",
        a.text()
    );
    assert!(a.json()["fa"].as_u64().unwrap() < 2000);

    // The camera dies: down (CAMERA_DOWN), never an old frame.
    drop(sim);
    within(10, "camera down after the simulator was killed", || async {
        !camera_state(addr, "gige").await.1
    })
    .await;
    let a = plc(addr, "/v1/plc/pick", r#"{"seq":2,"camera":"gige"}"#, "").await;
    assert_eq!(st(&a), ErrorCode::CameraDown.numeric() as u64, "{}", a.text());

    // It comes back: frames again, and picks.
    let _sim = FakeCamera::start();
    let before = camera_state(addr, "gige").await.0;
    within(20, "frames again after the simulator restarted", || async {
        let (n, up) = camera_state(addr, "gige").await;
        up && n > before
    })
    .await;
    let a = plc(addr, "/v1/plc/pick", r#"{"seq":3,"camera":"gige"}"#, "").await;
    assert!(
        !CAMERA_STATES.iter().any(|c| c.numeric() as u64 == st(&a)),
        "{}",
        a.text()
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_software_triggered_genicam_camera_takes_a_frame_per_fresh_pick() {
    let _one = SIMULATOR.lock().await;
    let _sim = FakeCamera::start();
    let cell = cell_with_cameras(
        "trig",
        "[[cameras]]\nid = \"gige\"\nsource = \"genicam\"\ndevice = \"127.0.0.1\"\nregion_px = [0, 0, 1280, 720]\ntrigger = \"software\"\n",
    );
    // The service's default PLC time (5 s, of which 4 s for the triggered frame): on a loaded CI
    // machine the simulator's frame took longer than the 1.2 s of `quiet()`.
    let settings = Settings {
        plc_timeout: Duration::from_secs(5),
        ..quiet()
    };
    let addr = serve(&cell, settings).await;
    within(15, "the triggered camera connects", || async {
        camera_state(addr, "gige").await.1
    })
    .await;
    tokio::time::sleep(Duration::from_millis(500)).await;
    // No trigger, no frame.
    assert_eq!(camera_state(addr, "gige").await.0, 0);
    let a = plc(addr, "/v1/plc/pick", r#"{"seq":1,"camera":"gige"}"#, "").await;
    assert_eq!(st(&a), ErrorCode::NoFrame.numeric() as u64, "{}", a.text());
    // A fresh pick triggers one frame and waits for it.
    for seq in 2..4 {
        let a = plc(
            addr,
            "/v1/plc/pick",
            &format!(r#"{{"seq":{seq},"camera":"gige","fresh":1}}"#),
            "",
        )
        .await;
        assert!(
            !CAMERA_STATES.iter().any(|c| c.numeric() as u64 == st(&a)),
            "{}; the camera: {}",
            a.text(),
            get(addr, "/v1/cameras").await.text()
        );
        assert_eq!(camera_state(addr, "gige").await.0, seq - 1);
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_video_camera_replays_a_file_written_by_opencv() {
    // Three frames of the demo scene, written as MJPEG AVI by OpenCV's VideoWriter.
    let dir = std::env::temp_dir().join(format!("workcell_plc_avi_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("scene.avi");
    let img = workcell::vision::decode_grey(&demo_png()).unwrap();
    workcell::vision::video::write_mjpeg_avi(&file, &[img.clone(), img.clone(), img], 20.0).unwrap();
    let cell = cell_with_cameras(
        "video",
        &format!(
            "[[cameras]]\nid = \"cam\"\nsource = \"video\"\nurl = \"{}\"\nloop = false\n",
            file.display()
        ),
    );
    let addr = serve(&cell, quiet()).await;
    within(10, "the video's three frames", || async {
        camera_state(addr, "cam").await.0 == 3
    })
    .await;
    let a = plc(addr, "/v1/plc/pick", r#"{"seq":1,"camera":"cam"}"#, "").await;
    assert_eq!(st(&a), 0, "{}", a.text());
    // Played once: the last frame stays, nothing more arrives.
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert_eq!(camera_state(addr, "cam").await, (3, true));
    std::fs::remove_dir_all(&dir).ok();
}

/// The Modbus map's offsets (README table; `workcell::modbus::map`).
mod reg {
    pub const TRIGGER: u16 = 0;
    pub const ECHO_SEQ: u16 = 20;
    pub const STATE: u16 = 21;
    pub const JOINTS: u16 = 30;
    pub const XYZ: u16 = 44;
    pub const GRIP_WIDTH: u16 = 60;
    pub const CANDIDATES: u16 = 67;
    pub const END: u16 = 68;
    pub const READY: u16 = 1;
    pub const BUSY: u16 = 2;
    pub const DONE: u16 = 4;
}

/// The test's own reading of a register pair (not the server's codec): float32 or int32 counts ×
/// `scale`, high word first unless `low_first`.
fn value(w: &[u16], low_first: bool, int_scale: Option<f64>) -> f64 {
    let (hi, lo) = if low_first { (w[1], w[0]) } else { (w[0], w[1]) };
    let bits = (u32::from(hi) << 16) | u32::from(lo);
    match int_scale {
        None => f64::from(f32::from_bits(bits)),
        Some(s) => f64::from(bits as i32) * s,
    }
}

/// The demo cell with a folder camera of the demo image and `[modbus]` set to `modbus` (TOML lines).
fn modbus_cell(tag: &str, modbus: &str) -> PathBuf {
    let frames = std::env::temp_dir().join(format!("workcell_modbus_frames_{tag}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&frames);
    std::fs::create_dir_all(&frames).unwrap();
    std::fs::write(frames.join("a.png"), demo_png()).unwrap();
    cell_with_cameras(
        &format!("modbus_{tag}"),
        &format!(
            "[[cameras]]\nid = \"table\"\nsource = \"folder\"\npath = \"{}\"\ninterval_ms = 50\n\n[[cameras]]\nid = \"station\"\nsource = \"push\"\n\n[modbus]\n{modbus}\n",
            frames.display()
        ),
    )
}

/// `modbus_cell` served over HTTP and Modbus TCP on loopback ports.
async fn serve_modbus(tag: &str, modbus: &str) -> (std::net::SocketAddr, std::net::SocketAddr) {
    let cell = modbus_cell(tag, modbus);
    let st = AppState::new(Cell::load(&cell).unwrap(), quiet()).unwrap();
    let http = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let mb = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addrs = (http.local_addr().unwrap(), mb.local_addr().unwrap());
    tokio::spawn(workcell::http::serve(http, st.clone()));
    tokio::spawn(workcell::modbus::serve(mb, st.service().clone()));
    addrs
}

/// (tag, `[modbus]` lines, register base, low word first, int32 scale of lengths and of angles).
type Case = (&'static str, &'static str, u16, bool, Option<(f64, f64)>);

async fn mb_read(
    ctx: &mut tokio_modbus::client::Context,
    addr: u16,
    n: u16,
) -> Result<Vec<u16>, tokio_modbus::ExceptionCode> {
    use tokio_modbus::client::Reader;
    ctx.read_holding_registers(addr, n).await.unwrap()
}

#[tokio::test]
async fn a_modbus_plc_triggers_waits_and_reads_the_pick_in_every_encoding() {
    use tokio_modbus::client::{tcp, Reader, Writer};
    use tokio_modbus::{ExceptionCode, Slave};
    let cases: [Case; 3] = [
        (
            "abcd",
            "encoding = \"float32\"\nword_order = \"ABCD\"",
            0,
            false,
            None,
        ),
        (
            "cdab",
            "word_order = \"CDAB\"\nregister_base = 100\nunit_id = 7",
            100,
            true,
            None,
        ),
        (
            "int32",
            "encoding = \"int32\"\nword_order = \"ABCD\"\nmm_per_count = 0.01\ndeg_per_count = 0.001",
            0,
            false,
            Some((0.01, 0.001)),
        ),
    ];
    let mut saw_busy = 0;
    for (tag, toml, base, low_first, int) in cases {
        let (http, mb) = serve_modbus(tag, toml).await;
        let unit = if tag == "cdab" { 7 } else { 1 };
        let mut ctx = tcp::connect_slave(mb, Slave(unit)).await.unwrap();
        // Ready once the folder camera has a frame.
        let mut state = 0;
        for _ in 0..100 {
            state = mb_read(&mut ctx, base + reg::STATE, 1).await.unwrap()[0];
            if state & reg::READY != 0 {
                break;
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        assert_eq!(state & reg::READY, reg::READY, "{tag}: ready");
        // Trigger seq 7 (best target, no current joints) in one write.
        ctx.write_multiple_registers(base + reg::TRIGGER, &[1, 7, 0, 0])
            .await
            .unwrap()
            .unwrap();
        // Busy until done; another seq meanwhile is refused with "server busy", nothing written.
        let early = mb_read(&mut ctx, base + reg::ECHO_SEQ, 4).await.unwrap();
        assert!(
            early[1] & reg::BUSY != 0 || early[1] & reg::DONE != 0,
            "{tag}: {early:?}"
        );
        if early[1] & reg::BUSY != 0 {
            saw_busy += 1;
            assert_eq!(early[3], 7, "{tag}: busy_seq");
            let other = ctx
                .write_multiple_registers(base + reg::TRIGGER, &[1, 8, 0, 0])
                .await
                .unwrap();
            assert_eq!(other, Err(ExceptionCode::ServerDeviceBusy), "{tag}");
        }
        let mut hs = early;
        for _ in 0..200 {
            hs = mb_read(&mut ctx, base + reg::ECHO_SEQ, 4).await.unwrap();
            if hs[1] & reg::DONE != 0 && hs[0] == 7 {
                break;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        assert_eq!(
            (hs[0], hs[1] & reg::DONE, hs[2]),
            (7, reg::DONE, 0),
            "{tag}: done, status 0: {hs:?}"
        );
        assert_eq!(hs[1] & reg::BUSY, 0, "{tag}: not busy when done");
        let result = mb_read(&mut ctx, base + reg::JOINTS, reg::END - reg::JOINTS)
            .await
            .unwrap();
        assert_eq!(
            mb_read(&mut ctx, base + reg::TRIGGER, 2).await.unwrap(),
            vec![0, 7],
            "{tag}: trigger cleared"
        );
        // A retried seq starts no second motion: the same registers, frame age included.
        ctx.write_multiple_registers(base + reg::TRIGGER, &[1, 7])
            .await
            .unwrap()
            .unwrap();
        tokio::time::sleep(Duration::from_millis(100)).await;
        assert_eq!(
            mb_read(&mut ctx, base + reg::JOINTS, reg::END - reg::JOINTS)
                .await
                .unwrap(),
            result,
            "{tag}: retry"
        );
        // The same image over /v1/plc/pick (a new seq): the same joints, to the register resolution.
        let a = plc(http, "/v1/plc/pick", r#"{"seq": 9}"#, "").await.json();
        assert_eq!(a["st"], 0, "{a}");
        let (len, ang) = match int {
            Some((l, d)) => (Some(l), Some(d)),
            None => (None, None),
        };
        for j in 0..6u16 {
            let at = usize::from(2 * j);
            let got = value(&result[at..at + 2], low_first, ang);
            let want = a[format!("j{}", j + 1)].as_f64().unwrap();
            // HTTP has 2 decimals; float32 keeps ~7 digits, int32 0.001°.
            assert!(
                (got - want).abs() <= 0.005 + 1e-4,
                "{tag}: j{} {got} vs {want}",
                j + 1
            );
        }
        let x = value(
            &result[usize::from(reg::XYZ - reg::JOINTS)..][..2],
            low_first,
            len,
        );
        assert!(
            (x - a["x"].as_f64().unwrap()).abs() <= 0.006,
            "{tag}: x {x} vs {}",
            a["x"]
        );
        let gw = value(
            &result[usize::from(reg::GRIP_WIDTH - reg::JOINTS)..][..2],
            low_first,
            len,
        );
        assert!(
            (gw - a["gw"].as_f64().unwrap()).abs() <= 0.06,
            "{tag}: gw {gw} vs {}",
            a["gw"]
        );
        assert_eq!(
            u64::from(result[usize::from(reg::CANDIDATES - reg::JOINTS)]),
            a["nc"].as_u64().unwrap()
        );
        // The HTTP pick's seq is in the same store: seq 9 over Modbus is that answer, not a motion.
        ctx.write_multiple_registers(base + reg::TRIGGER, &[1, 9])
            .await
            .unwrap()
            .unwrap();
        let hs9 = mb_read(&mut ctx, base + reg::ECHO_SEQ, 3).await.unwrap();
        assert_eq!((hs9[0], hs9[2]), (9, 0), "{tag}");
        // Standard exceptions.
        let past_end = ctx.read_holding_registers(base + reg::END, 1).await.unwrap();
        assert_eq!(past_end, Err(ExceptionCode::IllegalDataAddress), "{tag}");
        let into_result = ctx.write_single_register(base + reg::JOINTS, 1).await.unwrap();
        assert_eq!(into_result, Err(ExceptionCode::IllegalDataAddress), "{tag}");
        assert_eq!(
            ctx.read_coils(base, 1).await.unwrap(),
            Err(ExceptionCode::IllegalFunction),
            "{tag}"
        );
        let too_many = ctx.read_holding_registers(base, 126).await;
        assert!(
            matches!(too_many, Ok(Err(ExceptionCode::IllegalDataValue)) | Err(_)),
            "{tag}: {too_many:?}"
        );
        let seq0 = ctx
            .write_multiple_registers(base + reg::TRIGGER, &[1, 0])
            .await
            .unwrap();
        assert_eq!(seq0, Err(ExceptionCode::IllegalDataValue), "{tag}: seq 0");
        let no_part = ctx
            .write_multiple_registers(base + reg::TRIGGER, &[1, 11, 999])
            .await
            .unwrap();
        assert_eq!(no_part, Err(ExceptionCode::IllegalDataValue), "{tag}: part 999");
        let mut wrong_unit = tcp::connect_slave(mb, Slave(unit + 1)).await.unwrap();
        let w = wrong_unit
            .read_holding_registers(base + reg::STATE, 1)
            .await
            .unwrap();
        assert_eq!(w, Err(ExceptionCode::GatewayTargetDevice), "{tag}: unit");
        // A client sending garbage is dropped; the HTTP side and other Modbus clients keep serving.
        let mut junk = TcpStream::connect(mb).await.unwrap();
        junk.write_all(&[0xff; 300]).await.unwrap();
        let mut sink = [0u8; 16];
        let _ = tokio::time::timeout(Duration::from_secs(2), junk.read(&mut sink)).await;
        assert_eq!(get(http, "/healthz").await.status, 200);
        assert_eq!(
            mb_read(&mut ctx, base + reg::ECHO_SEQ, 1).await.unwrap(),
            vec![9],
            "{tag}: still serving"
        );
    }
    // A pick takes milliseconds and the read after the trigger well under one: busy was seen.
    assert!(saw_busy >= 1, "busy seen in {saw_busy} of 3 settings");
}

/// An MBAP frame: transaction `tid`, protocol 0, unit 1, `pdu`.
fn mbap(tid: u16, pdu: &[u8]) -> Vec<u8> {
    let mut f = tid.to_be_bytes().to_vec();
    f.extend([0, 0]);
    f.extend(u16::try_from(pdu.len() + 1).unwrap().to_be_bytes());
    f.push(1);
    f.extend_from_slice(pdu);
    f
}

/// A function-16 PDU: `count` registers at `addr`, the byte count `bytes`, the data `words`.
fn write_pdu(addr: u16, count: u16, bytes: u8, words: &[u16]) -> Vec<u8> {
    let mut p = vec![0x10];
    p.extend(addr.to_be_bytes());
    p.extend(count.to_be_bytes());
    p.push(bytes);
    p.extend(words.iter().flat_map(|w| w.to_be_bytes()));
    p
}

/// Sends `frame` on `s` and reads one answer: its PDU, once its header echoed the transaction id,
/// protocol 0 and the unit id.
async fn mb_raw(s: &mut TcpStream, frame: &[u8]) -> Vec<u8> {
    s.write_all(frame).await.unwrap();
    let mut head = [0u8; 7];
    tokio::time::timeout(Duration::from_secs(5), s.read_exact(&mut head))
        .await
        .expect("an answer")
        .unwrap();
    assert_eq!((&head[..4], head[6]), (&frame[..4], frame[6]), "{head:?}");
    let mut pdu = vec![0u8; usize::from(u16::from_be_bytes([head[4], head[5]])) - 1];
    s.read_exact(&mut pdu).await.unwrap();
    pdu
}

/// Whether the server closed `s` (end of stream or reset) within `ms`; an answer is a failure.
async fn closed_within<R: AsyncReadExt + Unpin>(s: &mut R, ms: u64) -> bool {
    let mut b = [0u8; 64];
    match tokio::time::timeout(Duration::from_millis(ms), s.read(&mut b)).await {
        Ok(Ok(0)) | Ok(Err(_)) => true,
        Ok(Ok(n)) => panic!("an answer instead of a close: {:?}", &b[..n]),
        Err(_) => false,
    }
}

/// A TCP connection to `to` from the loopback address 127.0.0.`host`.
async fn connect_from(host: u8, to: std::net::SocketAddr) -> TcpStream {
    let s = tokio::net::TcpSocket::new_v4().unwrap();
    s.bind(std::net::SocketAddr::from(([127, 0, 0, host], 0)))
        .unwrap();
    s.connect(to).await.unwrap()
}

#[tokio::test]
async fn idle_and_trickling_modbus_clients_are_evicted_and_closed_while_the_plc_is_served() {
    use tokio_modbus::client::{tcp, Writer};
    use tokio_modbus::Slave;
    // `MAX_CONNECTIONS` and `PER_CLIENT` of `src/http/modbus.rs` (README, Modbus TCP).
    const MAX_CONNECTIONS: usize = 16;
    const PER_CLIENT: usize = 4;
    let (_http, mb) = serve_modbus("lockout", "").await;
    // 16 idle connections (four from each of 127.0.0.2–5), then 16 that trickle a read request one
    // byte a second (from 127.0.0.6–9): twice the server's limit.
    let mut idle = Vec::new();
    for i in 0..16u8 {
        idle.push(connect_from(2 + i / 4, mb).await);
    }
    let mut trickling = Vec::new();
    for i in 0..16u8 {
        let (r, mut w) = connect_from(6 + i / 4, mb).await.into_split();
        let request = mbap(1, &[3, 0, 0, 0, 1]);
        tokio::spawn(async move {
            for b in request {
                if w.write_all(&[b]).await.is_err() {
                    break;
                }
                tokio::time::sleep(Duration::from_secs(1)).await;
            }
        });
        trickling.push(r);
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    // The PLC (127.0.0.1) connects and is served: its write reads back.
    let mut plc = tcp::connect_slave(mb, Slave(1)).await.unwrap();
    plc.write_single_register(1, 42).await.unwrap().unwrap();
    assert_eq!(mb_read(&mut plc, 0, 4).await.unwrap(), vec![0, 42, 0, 0]);
    // The oldest that never sent a request were evicted: every idle one and one trickling one.
    for (i, s) in idle.iter_mut().enumerate() {
        assert!(closed_within(s, 2000).await, "idle connection {i} evicted");
    }
    let mut open = Vec::new();
    for s in &mut trickling {
        if !closed_within(s, 100).await {
            open.push(s);
        }
    }
    // The PLC and the newest trickling ones hold the server's seats (15 unless they timed out).
    assert!(
        (1..MAX_CONNECTIONS).contains(&open.len()),
        "{} trickling ones open",
        open.len()
    );
    // Bytes are not requests: the trickling ones are closed 5 s after they opened, unanswered.
    for s in open {
        assert!(closed_within(s, 15_000).await, "a trickling connection closed");
    }
    // Connections from the PLC's own address that never send a request evict each other, not the PLC.
    let mut same_host = Vec::new();
    for _ in 0..PER_CLIENT + 2 {
        same_host.push(connect_from(1, mb).await);
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    let mut seated = 0;
    for s in &mut same_host {
        seated += usize::from(!closed_within(s, 100).await);
    }
    assert_eq!(seated, PER_CLIENT - 1, "the PLC keeps one of its address's seats");
    assert_eq!(mb_read(&mut plc, 0, 4).await.unwrap(), vec![0, 42, 0, 0]);
}

#[tokio::test]
async fn a_modbus_client_with_a_bad_mbap_header_is_closed_at_once() {
    use tokio_modbus::client::tcp;
    use tokio_modbus::Slave;
    let (_http, mb) = serve_modbus("badheader", "").await;
    let read = mbap(1, &[3, 0, 0, 0, 1]);
    let mut protocol_1 = read.clone();
    protocol_1[3] = 1;
    let cases: [(&str, Vec<u8>); 6] = [
        // A header only: tokio-modbus alone waits for the whole frame before it reads the protocol id.
        ("protocol id 1", protocol_1[..7].to_vec()),
        ("length 65535", vec![0, 1, 0, 0, 0xff, 0xff]),
        ("length 0", vec![0, 1, 0, 0, 0, 0, 1]),
        ("length 1", vec![0, 1, 0, 0, 0, 1, 1]),
        ("length 300", vec![0, 1, 0, 0, 0x01, 0x2c, 1]),
        ("length 255, function 3", vec![0, 1, 0, 0, 0, 0xff, 1, 3]),
    ];
    for (what, bytes) in cases {
        let mut s = TcpStream::connect(mb).await.unwrap();
        s.write_all(&bytes).await.unwrap();
        // At once: well within 2 s (the idle close would be 5 s away).
        assert!(closed_within(&mut s, 2000).await, "{what}: closed");
    }
    // A good header on its own connection is answered.
    let mut s = TcpStream::connect(mb).await.unwrap();
    assert_eq!(mb_raw(&mut s, &read).await, vec![3, 2, 0, 0]);
    let mut ctx = tcp::connect_slave(mb, Slave(1)).await.unwrap();
    assert_eq!(mb_read(&mut ctx, 0, 2).await.unwrap(), vec![0, 0]);
}

#[tokio::test]
async fn a_modbus_write_of_too_many_registers_is_exception_03_and_the_connection_stays_usable() {
    let (_http, mb) = serve_modbus("toomany", "").await;
    let mut s = TcpStream::connect(mb).await.unwrap();
    // seq 42 into the command block.
    let ok = mb_raw(&mut s, &mbap(1, &write_pdu(1, 1, 2, &[42]))).await;
    assert_eq!(ok, vec![0x10, 0, 1, 0, 1]);
    // Trigger seq 5 with 124 registers (a 255-byte MBAP length), 127 (the most a byte count can
    // carry), a count over 127 without its data, a count the byte count does not match, and 32768
    // registers: each is exception 03 and writes nothing (tokio-modbus alone closes the connection).
    let mut block = vec![0u16; 127];
    block[..2].copy_from_slice(&[1, 5]);
    let cases: [(&str, Vec<u8>); 5] = [
        ("124", write_pdu(0, 124, 248, &block[..124])),
        ("127", write_pdu(0, 127, 254, &block)),
        ("200 without data", write_pdu(0, 200, 0, &[])),
        ("2 with 3 bytes", [write_pdu(0, 2, 3, &[1, 5]), vec![0]].concat()),
        ("32768", write_pdu(0, 0x8000, 0, &[])),
    ];
    for (i, (what, pdu)) in cases.into_iter().enumerate() {
        let answer = mb_raw(&mut s, &mbap(10 + i as u16, &pdu)).await;
        assert_eq!(answer, vec![0x90, 0x03], "{what}");
    }
    // Functions 15 and 23 are not served, whatever their counts (65535 coils in no bytes, 32768
    // registers): exception 01.
    let coils = mb_raw(&mut s, &mbap(15, &[0x0f, 0, 0, 0xff, 0xff, 0])).await;
    assert_eq!(coils, vec![0x8f, 0x01]);
    let rw = mb_raw(&mut s, &mbap(16, &[0x17, 0, 0, 0, 1, 0, 0, 0x80, 0, 0])).await;
    assert_eq!(rw, vec![0x97, 0x01]);
    // The same connection reads: nothing was written or triggered.
    let regs = mb_raw(&mut s, &mbap(20, &[3, 0, 0, 0, 4])).await;
    assert_eq!(regs, vec![3, 8, 0, 0, 0, 42, 0, 0, 0, 0]);
    let handshake = mb_raw(&mut s, &mbap(21, &[3, 0, 20, 0, 1])).await;
    assert_eq!(handshake, vec![3, 2, 0, 0], "no answer yet: echo_seq 0");
    // The largest write in range (123) goes through to the service (02: past the command block).
    let max = mb_raw(&mut s, &mbap(22, &write_pdu(0, 123, 246, &block[..123]))).await;
    assert_eq!(max, vec![0x90, 0x02]);
}

#[test]
fn modbus_allow_entries_are_addresses_and_prefixes_and_a_bad_one_is_bad_config() {
    let m = |tag: &str, allow: &str| Cell::load(&modbus_cell(tag, allow)).map(|c| c.modbus.unwrap());
    let ip = |s: &str| s.parse::<std::net::IpAddr>().unwrap();
    let default = m("allow_default", "").unwrap();
    assert!(default.allows(ip("127.0.0.1")) && default.allows(ip("127.9.8.7")) && default.allows(ip("::1")));
    assert!(!default.allows(ip("10.0.0.1")) && !default.allows(ip("::2")));
    let some = m(
        "allow_some",
        r#"allow = ["10.0.0.0/8", "192.168.1.20", "fd00::/8", " 0.0.0.0/32 "]"#,
    )
    .unwrap();
    for (a, want) in [
        ("10.200.3.4", true),
        ("::ffff:10.1.2.3", true),
        ("11.0.0.1", false),
        ("192.168.1.20", true),
        ("192.168.1.21", false),
        ("fd12::1", true),
        ("fe80::1", false),
        ("127.0.0.1", false),
        ("0.0.0.0", true),
    ] {
        assert_eq!(some.allows(ip(a)), want, "{a}");
    }
    let every = m("allow_every", r#"allow = ["0.0.0.0/0", "::/0"]"#).unwrap();
    assert!(every.allows(ip("203.0.113.9")) && every.allows(ip("2001:db8::1")));
    for (i, bad) in [
        "[\"10.0.0.0/33\"]",
        "[\"localhost\"]",
        "[\"::1/129\"]",
        "[\"10.0.0.0/\"]",
        "[\"10.0.0.0/+8\"]",
        "[]",
    ]
    .into_iter()
    .enumerate()
    {
        let e = m(&format!("allow_bad{i}"), &format!("allow = {bad}")).unwrap_err();
        assert_eq!(e.code(), ErrorCode::BadConfig, "{bad}");
        assert!(e.to_string().contains("modbus.allow"), "{bad}: {e}");
    }
}

#[tokio::test]
async fn a_modbus_client_outside_the_allow_list_is_closed_at_once() {
    let (_http, mb) = serve_modbus("allow_remote", r#"allow = ["10.0.0.0/8", "127.0.0.2"]"#).await;
    // 127.0.0.1 is not listed: closed unanswered.
    let mut s = TcpStream::connect(mb).await.unwrap();
    let _ = s.write_all(&mbap(1, &[3, 0, 0, 0, 1])).await;
    assert!(closed_within(&mut s, 2000).await, "127.0.0.1 closed");
    // 127.0.0.2 is: served.
    let mut listed = connect_from(2, mb).await;
    assert_eq!(
        mb_raw(&mut listed, &mbap(2, &[3, 0, 0, 0, 2])).await,
        vec![3, 4, 0, 0, 0, 0]
    );
}

/// Polls the handshake until `seq` is done; returns [echo_seq, state, status, busy_seq].
async fn mb_done(ctx: &mut tokio_modbus::client::Context, seq: u16) -> Vec<u16> {
    let mut hs = Vec::new();
    for _ in 0..300 {
        hs = mb_read(ctx, reg::ECHO_SEQ, 4).await.unwrap();
        if hs[0] == seq && hs[1] & reg::DONE != 0 {
            return hs;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    panic!("seq {seq} not done: {hs:?}");
}

#[tokio::test]
async fn a_modbus_trigger_without_a_frame_gives_its_status_and_current_joints_rank_the_solutions() {
    use tokio_modbus::client::{tcp, Writer};
    use tokio_modbus::Slave;
    let (http, mb) = serve_modbus("noframe", "camera = \"station\"").await;
    let mut ctx = tcp::connect_slave(mb, Slave(1)).await.unwrap();
    // The push camera has no frame yet: not ready, and a trigger is answered NO_FRAME (62).
    assert_eq!(mb_read(&mut ctx, reg::STATE, 1).await.unwrap()[0] & reg::READY, 0);
    ctx.write_multiple_registers(reg::TRIGGER, &[1, 3, 0, 0])
        .await
        .unwrap()
        .unwrap();
    let hs = mb_done(&mut ctx, 3).await;
    assert_eq!(hs[2], ErrorCode::NoFrame.numeric() as u16, "{hs:?}");
    assert_eq!(hs[1] & 8, 8, "error bit");
    let result = mb_read(&mut ctx, reg::JOINTS, reg::END - reg::JOINTS)
        .await
        .unwrap();
    assert!(
        result.iter().all(|w| *w == 0),
        "a refusal has no values: {result:?}"
    );
    // A frame arrives: ready; a pick with the current joints (float32, ABCD) gives the joints the
    // HTTP route gives for the same current joints.
    push(http, "station", &demo_png()).await;
    assert_eq!(
        mb_read(&mut ctx, reg::STATE, 1).await.unwrap()[0] & reg::READY,
        reg::READY
    );
    let current = [0.0f32, 10.0, -20.0, 0.0, 60.0, 0.0];
    let mut block = vec![1u16, 4, 0, 1];
    for q in current {
        let b = q.to_bits();
        block.extend([(b >> 16) as u16, b as u16]);
    }
    ctx.write_multiple_registers(reg::TRIGGER, &block)
        .await
        .unwrap()
        .unwrap();
    let hs = mb_done(&mut ctx, 4).await;
    assert_eq!(hs[2], 0, "{hs:?}");
    let joints = mb_read(&mut ctx, reg::JOINTS, 12).await.unwrap();
    let a = plc(
        http,
        "/v1/plc/pick",
        r#"{"seq": 5, "camera": "station", "current_deg": [0, 10, -20, 0, 60, 0]}"#,
        "",
    )
    .await
    .json();
    assert_eq!(a["st"], 0, "{a}");
    for j in 0..6 {
        let got = value(&joints[2 * j..2 * j + 2], false, None);
        let want = a[format!("j{}", j + 1)].as_f64().unwrap();
        assert!((got - want).abs() <= 0.005 + 1e-4, "j{} {got} vs {want}", j + 1);
    }
}

/// Starts the real binary on a free loopback port with `args`; returns it and its address once it
/// answers.
fn spawn_serve(args: &[&str]) -> (std::process::Child, std::net::SocketAddr) {
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let addr: std::net::SocketAddr = format!("127.0.0.1:{port}").parse().unwrap();
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_workcell"))
        .arg("serve")
        .args(["--bind", &addr.to_string()])
        .args(args)
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    for _ in 0..200 {
        if std::net::TcpStream::connect(addr).is_ok() {
            return (child, addr);
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let _ = child.kill();
    let _ = child.wait();
    panic!("workcell serve did not come up on {addr}");
}

/// Issue 22: a PLC that retries its seq after the service was killed (-9) and restarted gets the
/// first answer's bytes from the journal — not a second motion — and a new seq is a new pick; the
/// journal holds one row per answer, readable over `GET /v1/journal`. With the SQLite file.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_plc_retry_after_kill_9_and_restart_gets_the_journaled_answer() {
    let cell = journal_cell("journal");
    // `--journal` alone: the file beside the cell file.
    retry_after_kill_9(&cell, &["--journal"]).await;
    assert!(cell.with_file_name("demo.journal.sqlite").is_file());
}

/// The same with the plant's PostgreSQL (a real server in a temporary data directory).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_plc_retry_after_kill_9_and_restart_gets_the_answer_journaled_in_postgresql() {
    let server = pg::PgServer::start("plc");
    let url = server.database("plant");
    let cell = journal_cell("journal_pg");
    retry_after_kill_9(&cell, &["--journal", &url]).await;
    // The rows name the cell (its file's name) and hold the flat answers.
    let rows = server.sql(
        "plant",
        "SELECT cell, route, seq FROM workcell.answers ORDER BY id",
    );
    let cell_name = cell.file_stem().unwrap().to_string_lossy().into_owned();
    let want: Vec<Vec<Option<String>>> = [41, 42]
        .iter()
        .map(|s| vec![Some(cell_name.clone()), Some("plc".into()), Some(s.to_string())])
        .collect();
    assert_eq!(rows, want);
}

/// A cell whose camera `table` is a folder holding the demo image.
fn journal_cell(tag: &str) -> std::path::PathBuf {
    let frames = std::env::temp_dir().join(format!("workcell_plc_{tag}_frames_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&frames);
    std::fs::create_dir_all(&frames).unwrap();
    std::fs::write(frames.join("a.png"), demo_png()).unwrap();
    cell_with_cameras(
        tag,
        &format!(
            "[[cameras]]\nid = \"table\"\nsource = \"folder\"\npath = \"{}\"\ninterval_ms = 50\n",
            frames.display()
        ),
    )
}

/// Pick seq 41, SIGKILL, restart on the same journal, retry 41: the same bytes; 42 is new.
async fn retry_after_kill_9(cell: &std::path::Path, journal: &[&str]) {
    let cell_s = cell.display().to_string();
    let mut args = vec!["--cell", cell_s.as_str()];
    args.extend_from_slice(journal);
    args.extend(["--plc-timeout-ms", "5000"]);
    let (mut first_run, addr) = spawn_serve(&args);
    let first = plc(addr, "/v1/plc/pick", r#"{"seq":41}"#, "").await;
    let v = first.json();
    assert_eq!(
        (v["st"].as_u64(), v["seq"].as_u64()),
        (Some(0), Some(41)),
        "{}",
        first.text()
    );
    // The same seq again on the same run: the same bytes (from memory).
    assert_eq!(
        plc(addr, "/v1/plc/pick", r#"{"seq":41}"#, "").await.body,
        first.body
    );
    first_run.kill().unwrap(); // SIGKILL: no shutdown, no flush
    first_run.wait().unwrap();

    let (mut second_run, addr) = spawn_serve(&args);
    let retry = plc(addr, "/v1/plc/pick", r#"{"seq":41}"#, "").await;
    assert_eq!(
        retry.text(),
        first.text(),
        "the retry after the restart is not the first answer"
    );
    let stored = get(addr, "/v1/plc/result?seq=41").await;
    assert_eq!(stored.text(), first.text());
    let next = plc(addr, "/v1/plc/pick", r#"{"seq":42}"#, "").await;
    assert_eq!(next.json()["seq"].as_u64(), Some(42));
    // Rows: seq 41 once (the retries answered from the store), seq 42 once.
    let rows = get(addr, "/v1/journal?route=plc").await;
    assert_eq!(rows.status, 200, "{}", rows.text());
    let rows = rows.json();
    let seqs: Vec<u64> = rows["rows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["seq"].as_u64().unwrap())
        .collect();
    assert_eq!(seqs, [41, 42], "{rows}");
    let r0 = &rows["rows"][0];
    assert_eq!(r0["status"], "OK");
    assert_eq!(r0["answer"], first.json());
    assert!(r0["image_hash"].as_str().is_some_and(|h| !h.is_empty()) && r0["camera"] == "table");
    // A time filter: nothing after the far future; RFC 3339 accepted.
    let none = get(addr, "/v1/journal?since=2999-01-01T00:00:00Z").await.json();
    assert_eq!(none["count"], 0);
    let bad = get(addr, "/v1/journal?since=yesterday").await;
    assert_eq!(
        (bad.status, bad.json()["error"]["code"].as_str()),
        (400, Some("BAD_ARGUMENT"))
    );
    second_run.kill().unwrap();
    second_run.wait().unwrap();
}

/// A journaled PLC answer counts as a retry's answer only while it is among the last 64 PLC answers
/// of the cell (as in memory): PLCs reuse seq numbers, and a reused seq must be a new pick.
#[test]
fn a_journaled_plc_answer_is_a_retry_answer_only_while_recent() {
    let dir = std::env::temp_dir().join(format!("workcell_plc_journal_recent_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    recent_window(&dir.join("j.sqlite"));
    std::fs::remove_dir_all(&dir).ok();
}

/// The same window in PostgreSQL, where another cell's rows in the same table do not count.
#[test]
fn a_plc_answer_journaled_in_postgresql_is_a_retry_answer_only_while_recent_and_of_its_cell() {
    // Messages name the database, never its password.
    assert_eq!(
        workcell::journal::postgres::redact(
            "postgres://cell:s3cret@db:5432/plant?password=x&sslmode=disable"
        ),
        "postgres://cell@db:5432/plant?sslmode=disable"
    );
    assert_eq!(
        workcell::journal::postgres::redact("postgresql://db/plant?password=x"),
        "postgresql://db/plant"
    );
    let server = pg::PgServer::start("recent");
    let url = server.database("plant");
    let other = workcell::journal::Journal::open(Path::new(&url), "other", Default::default()).unwrap();
    let mut r =
        workcell::journal::Record::new("plc", "OK", "{\"st\":0,\"seq\":500}".into(), "", &[], "{}".into());
    r.seq = Some(500);
    other.write_sync(r).unwrap();
    other.close();
    recent_window(Path::new(&url));
}

/// A journal file of schema version 1 (the first release) is migrated in place to the current one,
/// its rows kept and still answering a retry.
#[test]
fn a_version_1_journal_file_is_migrated_in_place() {
    let dir = std::env::temp_dir().join(format!("workcell_plc_journal_v1_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("v1.sqlite");
    {
        let c = rusqlite::Connection::open(&file).unwrap();
        c.execute_batch(workcell::journal::sqlite::MIGRATIONS[0]).unwrap();
        c.execute_batch(
            "CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
             INSERT INTO meta VALUES ('schema_version', '1');
             INSERT INTO answers (cell, time_ms, route, seq, request, config_hash, config_files, status, answer)
             VALUES ('demo', CAST(strftime('%s', 'now') AS INTEGER) * 1000, 'plc', 9, '{}', '', '[]', 'OK', 'nine');",
        )
        .unwrap();
    }
    let j = workcell::journal::Journal::open(&file, "demo", Default::default()).unwrap();
    assert_eq!(answer_of(&j, 9).as_deref(), Some("nine"));
    j.close();
    let c = rusqlite::Connection::open(&file).unwrap();
    let v: String = c
        .query_row("SELECT value FROM meta WHERE key = 'schema_version'", [], |r| {
            r.get(0)
        })
        .unwrap();
    assert_eq!(v, workcell::journal::sqlite::MIGRATIONS.len().to_string());
    let idx: i64 = c
        .query_row(
            "SELECT COUNT(*) FROM sqlite_master WHERE type = 'index' AND name = 'answers_cell_id'",
            [],
            |r| r.get(0),
        )
        .unwrap();
    assert_eq!((v.as_str(), idx), ("2", 1));
    std::fs::remove_dir_all(&dir).ok();
}

/// The answer of `seq` among the journal's last 64 PLC answers (what the service reads back at
/// start-up).
fn answer_of(j: &workcell::journal::Journal, seq: u64) -> Option<String> {
    let rows = j.plc_recent(64).unwrap();
    rows.into_iter().find(|r| r.seq == seq).map(|r| r.answer)
}

/// 70 PLC answers of cell `demo` and an HTTP row: the last 64 PLC answers answer a retry.
fn recent_window(at: &Path) {
    let j = workcell::journal::Journal::open(at, "demo", Default::default()).unwrap();
    let row = |seq: u64, route: &str| workcell::journal::Record {
        time_ms: workcell::journal::Journal::now_ms(),
        route: route.into(),
        seq: Some(seq),
        camera: None,
        frame_id: None,
        image_hash: None,
        image: None,
        request: "{}".into(),
        config_hash: String::new(),
        config_files: "[]".into(),
        status: "OK".into(),
        target: None,
        position_sigma_m: None,
        total_ms: None,
        answer: format!("{{\"st\":0,\"seq\":{seq}}}"),
    };
    for seq in 1..=70 {
        j.write_sync(row(seq, if seq % 2 == 0 { "plc" } else { "modbus" }))
            .unwrap();
    }
    // An HTTP pick row does not count as a PLC answer.
    j.write_sync(row(3, "pick")).unwrap();
    assert_eq!(answer_of(&j, 70).as_deref(), Some("{\"st\":0,\"seq\":70}"));
    assert_eq!(answer_of(&j, 7).as_deref(), Some("{\"st\":0,\"seq\":7}"));
    assert_eq!(answer_of(&j, 6), None, "seq 6 is the 65th newest PLC answer");
    assert_eq!(answer_of(&j, 3), None);
    assert_eq!(answer_of(&j, 500), None, "another cell's answer");
    let mine = workcell::journal::Query {
        cell: Some("demo".into()),
        limit: 1000,
        ..Default::default()
    };
    assert_eq!(j.query(&mine).unwrap().len(), 71);
    j.close();
}

// Tests of the library's internal helpers (moved from its `#[cfg(test)]` modules, so the library is
// built once for the suite, not a second time as its own unit-test binary).

mod plc_auth_units {
    use axum::http::{header, HeaderMap};
    use workcell::testing::{basic_password, plc_authorized};

    #[test]
    fn basic_auth_and_keys() {
        // "plc:s3cret"
        assert_eq!(
            basic_password(b"Basic cGxjOnMzY3JldA==").as_deref(),
            Some(&b"s3cret"[..])
        );
        assert_eq!(
            basic_password(b"basic cGxjOnMzY3JldA").as_deref(),
            Some(&b"s3cret"[..])
        );
        assert_eq!(basic_password(b"Bearer cGxjOnMzY3JldA=="), None);
        assert_eq!(basic_password(b"Basic !!!!"), None);
        let mut h = HeaderMap::new();
        assert!(plc_authorized(None, &h, None));
        assert!(!plc_authorized(Some("s3cret"), &h, None));
        assert!(plc_authorized(Some("s3cret"), &h, Some("seq=1&key=s3cret")));
        assert!(plc_authorized(Some("s 3"), &h, Some("key=s%203")));
        assert!(!plc_authorized(Some("s3cret"), &h, Some("key=s3cre")));
        h.insert("x-api-key", "s3cret".parse().unwrap());
        assert!(plc_authorized(Some("s3cret"), &h, None));
        let mut h = HeaderMap::new();
        h.insert(header::AUTHORIZATION, "Basic cGxjOnMzY3JldA==".parse().unwrap());
        assert!(plc_authorized(Some("s3cret"), &h, None));
        assert!(!plc_authorized(Some("other"), &h, None));
    }
}

mod modbus_codec_units {
    use workcell::config::modbus::Scale;
    use workcell::config::modbus::{Encoding, WordOrder};
    use workcell::modbus::map::{Codec, Quantity};

    #[test]
    fn both_word_orders_and_both_encodings_round_trip() {
        for order in [WordOrder::Abcd, WordOrder::Cdab] {
            let f = Codec {
                encoding: Encoding::Float32,
                order,
            };
            let w = f.encode(-7.353_f64, Quantity::Deg);
            assert_eq!(f.decode(w, Quantity::Deg), f64::from(-7.353_f32));
            let i = Codec {
                encoding: Encoding::Int32(Scale::default()),
                order,
            };
            let w = i.encode(310.004, Quantity::Mm);
            assert_eq!(i.decode(w, Quantity::Mm), 310.0);
            assert!((i.decode(i.encode(-44.9546, Quantity::Deg), Quantity::Deg) + 44.955).abs() < 1e-9);
        }
        // 1.0f32 = 0x3F80_0000: ABCD sends the high word first, CDAB the low word first.
        let abcd = Codec {
            encoding: Encoding::Float32,
            order: WordOrder::Abcd,
        };
        let cdab = Codec {
            order: WordOrder::Cdab,
            ..abcd
        };
        assert_eq!(abcd.encode(1.0, Quantity::Mm), [0x3F80, 0x0000]);
        assert_eq!(cdab.encode(1.0, Quantity::Mm), [0x0000, 0x3F80]);
        // -1 count = 0xFFFF_FFFF in int32; saturation instead of wrapping.
        let int = Codec {
            encoding: Encoding::Int32(Scale::default()),
            order: WordOrder::Abcd,
        };
        assert_eq!(int.encode(-0.01, Quantity::Mm), [0xFFFF, 0xFFFF]);
        assert_eq!(int.encode(1e12, Quantity::Mm), [0x7FFF, 0xFFFF]);
        assert_eq!(int.encode(f64::NAN, Quantity::Mm), [0, 0]);
    }
}

mod plc_text_units {
    use workcell::api::plc_request;
    use workcell::testing::fixed;

    #[test]
    fn fixed_never_writes_negative_zero() {
        assert_eq!(fixed(-0.0001, 2), "0.00");
        assert_eq!(fixed(-0.004, 2), "0.00");
        assert_eq!(fixed(-0.006, 2), "-0.01");
        assert_eq!(fixed(234.6, 0), "235");
    }

    #[test]
    fn requests_come_from_json_forms_or_the_query_and_must_agree() {
        let r = plc_request(vec![], br#"{"seq": 7, "camera": "demo", "fresh": 1}"#).unwrap();
        assert_eq!((r.seq, r.camera.as_deref(), r.fresh), (7, Some("demo"), true));
        let r = plc_request(vec![], b"seq=8&target=tag:5").unwrap();
        assert_eq!((r.seq, r.target.as_deref()), (8, Some("tag:5")));
        let r = plc_request(vec![("seq".into(), "9".into())], br#"{"seq":"9"}"#).unwrap();
        assert_eq!(r.seq, 9);
        for (q, body) in [
            (vec![("seq".to_string(), "9".to_string())], &br#"{"seq":10}"#[..]),
            (vec![], &b"{}"[..]),
            (vec![], &br#"{"seq":0}"#[..]),
            (vec![], &br#"{"seq":65536}"#[..]),
            (vec![], &br#"{"seq":1,"speed":3}"#[..]),
            (vec![], &br#"{"seq":1,"current_deg":[1e999]}"#[..]),
            (vec![], &b"[1,2]"[..]),
        ] {
            assert!(plc_request(q, body).is_err(), "{}", String::from_utf8_lossy(body));
        }
    }
}
