//! The browser console at `/`, driven in Debian's headless Chromium through the DevTools protocol
//! against the real `workcell serve` on a loopback port: each page loaded, the demo image uploaded,
//! the answer's target, joints and overlay asserted against the API's own answer, a refused pick, the
//! token prompt, no page errors. Screenshots go to `$CARGO_TARGET_TMPDIR/console-screenshots/`.

mod cdp;

use cdp::Browser;
use serde_json::Value;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

const WAIT: Duration = Duration::from_secs(60);

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn shots() -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join("console-screenshots");
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `workcell serve` with the demo cell on a free loopback port, stopped on drop.
struct Service {
    child: Child,
    port: u16,
}

impl Service {
    fn start(token: Option<&str>) -> Service {
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_workcell"));
        cmd.args(["serve", "--bind", &format!("127.0.0.1:{port}")])
            .current_dir(root())
            .stdout(Stdio::null())
            .stderr(Stdio::null());
        match token {
            Some(t) => cmd.env("WORKCELL_TOKEN", t),
            None => cmd.env_remove("WORKCELL_TOKEN"),
        };
        let svc = Service {
            child: cmd.spawn().unwrap(),
            port,
        };
        for _ in 0..200 {
            if svc.request("GET", "/healthz", "", &[], None).0 == 200 {
                return svc;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        panic!("workcell serve did not come up");
    }

    fn url(&self, path: &str) -> String {
        format!("http://127.0.0.1:{}{path}", self.port)
    }

    /// One HTTP/1.1 request: (status, body).
    fn request(
        &self,
        method: &str,
        path: &str,
        content_type: &str,
        body: &[u8],
        token: Option<&str>,
    ) -> (u16, Vec<u8>) {
        let Ok(mut s) = std::net::TcpStream::connect(("127.0.0.1", self.port)) else {
            return (0, Vec::new());
        };
        let auth = token
            .map(|t| format!("Authorization: Bearer {t}\r\n"))
            .unwrap_or_default();
        let ct = if content_type.is_empty() {
            String::new()
        } else {
            format!("Content-Type: {content_type}\r\n")
        };
        write!(s, "{method} {path} HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n{auth}{ct}Content-Length: {}\r\n\r\n", body.len()).unwrap();
        s.write_all(body).unwrap();
        let mut out = Vec::new();
        s.read_to_end(&mut out).unwrap();
        let split = out.windows(4).position(|w| w == b"\r\n\r\n").unwrap_or(out.len());
        let head = String::from_utf8_lossy(&out[..split]).to_string();
        let status = head.split(' ').nth(1).and_then(|c| c.parse().ok()).unwrap_or(0);
        // Chunked bodies are not used by the service's JSON answers (they carry a length).
        (status, out.get(split + 4..).unwrap_or(&[]).to_vec())
    }
}

impl Drop for Service {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn demo_image() -> PathBuf {
    root().join("images/demo/scene_1_0000.png")
}

/// The page's visible text of an element.
fn text(b: &mut Browser, selector: &str) -> String {
    b.eval(&format!(
        "(document.querySelector({selector:?}) || {{}}).innerText || ''"
    ))
    .as_str()
    .unwrap_or("")
    .to_string()
}

/// Waits until the banner in `status_id` is no longer the busy one and returns its text.
fn settled_banner(b: &mut Browser, status_id: &str) -> String {
    let expr = format!("(() => {{ const e = document.querySelector('#{status_id} .banner'); return e && !e.classList.contains('busy') ? e.parentElement.innerText : ''; }})()");
    b.wait_for(&expr, WAIT, status_id)
        .as_str()
        .unwrap_or("")
        .to_string()
}

/// Saves a screenshot and checks it is a picture, not a blank page: its grey levels spread.
fn screenshot(b: &mut Browser, name: &str) -> PathBuf {
    let png = b.screenshot();
    let path = shots().join(format!("{name}.png"));
    std::fs::write(&path, &png).unwrap();
    let img = workcell::vision::decode_grey(&png).unwrap();
    let n = img.data.len() as f64;
    let mean = img.data.iter().map(|&g| f64::from(g)).sum::<f64>() / n;
    let sd = (img
        .data
        .iter()
        .map(|&g| (f64::from(g) - mean).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    assert!(sd > 10.0, "{name}: screenshot looks blank (grey σ {sd:.1})");
    path
}

fn assert_no_page_errors(b: &Browser) {
    let errors: Vec<String> = b
        .page_errors()
        .iter()
        .map(|e| format!("{} {} {}: {}", e.kind, e.level, e.url, e.text))
        .collect();
    assert!(errors.is_empty(), "page errors: {errors:#?}");
}

/// A black 1280×720 PNG: nothing on the table.
fn empty_table(dir: &Path) -> PathBuf {
    let path = dir.join("empty.png");
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, 1280, 720);
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header().unwrap();
        w.write_image_data(&vec![12u8; 1280 * 720]).unwrap();
    }
    std::fs::write(&path, out).unwrap();
    path
}

fn scratch(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("workcell-console-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn console_pick_cell_and_metrics_pages_show_what_the_api_answers() {
    let svc = Service::start(None);
    // What the page must show: the API's own answer for the demo image.
    let image = std::fs::read(demo_image()).unwrap();
    let (status, body) = svc.request("POST", "/v1/pick?overlay=1", "image/png", &image, None);
    assert_eq!(status, 200);
    let want: Value = serde_json::from_slice(&body).unwrap();
    let target = want["target"]["name"].as_str().unwrap().to_string();
    let joints: Vec<String> = want["grasp"]["joints_deg"]
        .as_array()
        .unwrap()
        .iter()
        .map(|q| q.as_f64().unwrap())
        // The page shows what rounds to zero as 0.00 (no "-0.00").
        .map(|q| format!("{:.2}", if q.abs() < 0.005 { 0.0 } else { q }))
        .collect();
    let blobs = want["overlay"]["blobs"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|b| b["verdict"] != "tag")
        .count();
    assert!(blobs >= 3, "the demo image has parts: {blobs} blobs");

    let mut b = Browser::start(1280, 720);
    b.navigate(&svc.url("/#/pick"));
    assert_eq!(b.eval("document.title"), "workcell · pick");
    b.set_files("#pick-file", &[&demo_image()]);
    let banner = settled_banner(&mut b, "pick-status");
    assert!(banner.starts_with("OK"), "{banner}");
    assert!(banner.contains(&target), "{banner}");
    let panels = text(&mut b, "#pick-panels") + &text(&mut b, "#pick-wide");
    assert!(
        panels.contains("Target and alternatives") && panels.contains(&target),
        "{panels}"
    );
    for q in &joints {
        assert!(panels.contains(q.as_str()), "joint {q} not shown: {panels}");
    }
    assert!(panels.contains("Gripper") && panels.contains("Frames") && panels.contains("Timings"));
    // The overlay: every non-tag blob's contour, tag 5's outline, the grasp mark and the approach.
    let drawn = b.eval("document.querySelectorAll('#overlay polygon[data-blob]').length");
    assert_eq!(drawn.as_u64(), Some(blobs as u64));
    assert_eq!(
        b.eval("document.querySelectorAll('#overlay polygon[data-tag=\"5\"]').length"),
        1
    );
    assert_eq!(
        b.eval("!!document.getElementById('grasp-mark') && !!document.getElementById('approach')"),
        true
    );
    // The chosen blob is highlighted and the image is shown under the overlay.
    assert_eq!(
        b.eval("document.querySelectorAll('#overlay polygon[stroke=\"#ffe600\"]').length"),
        1
    );
    assert_eq!(
        b.eval("document.querySelector('#overlay').dataset.naturalWidth"),
        "1280"
    );
    assert!(b
        .eval("document.querySelector('#overlay image').getAttribute('href')")
        .as_str()
        .unwrap()
        .starts_with("blob:"));
    // Zoom to the parts and back.
    b.eval("document.getElementById('pick-zoom').click()");
    let zoomed = b.eval("document.getElementById('overlay').getAttribute('viewBox')");
    assert_ne!(zoomed, "0 0 1280 720", "zoomed in");
    screenshot(&mut b, "pick-zoomed");
    b.eval("document.getElementById('pick-zoom').click()");
    assert_eq!(
        b.eval("document.getElementById('overlay').getAttribute('viewBox')"),
        "0 0 1280 720"
    );
    screenshot(&mut b, "pick");

    // Keyboard: the first Tab reaches the page navigation.
    b.eval("document.activeElement && document.activeElement.blur()");
    b.press("Tab", 9);
    assert_eq!(b.eval("document.activeElement.textContent"), "Pick");

    // A refused pick: the status and its reason, and the image still shown.
    let dir = scratch("pick");
    b.set_files("#pick-file", &[&empty_table(&dir)]);
    let refused = settled_banner(&mut b, "pick-status");
    assert!(refused.starts_with("NO_TARGET (422)"), "{refused}");
    assert!(
        refused.len() > "NO_TARGET (422)".len() + 3,
        "a reason is shown: {refused}"
    );
    assert_eq!(b.eval("document.querySelectorAll('#overlay image').length"), 1);
    screenshot(&mut b, "pick-refused");

    // The latest frame of the demo camera (a folder source replaying the demo image).
    b.eval(
        "document.getElementById('pick-camera').value = 'demo'; document.getElementById('pick-run').click()",
    );
    let from_camera = settled_banner(&mut b, "pick-status");
    assert!(from_camera.starts_with("OK"), "{from_camera}");
    assert_eq!(
        b.eval("document.querySelector('#overlay').dataset.naturalWidth"),
        "1280",
        "the camera frame shown"
    );

    // Cell page: camera, robot, safety box, every part drawn, the file hashes.
    b.navigate(&svc.url("/#/cell"));
    let cell = settled_banner(&mut b, "cell-status");
    assert!(cell.starts_with("demo.toml"), "{cell}");
    let body = text(&mut b, "#cell-body");
    for want in ["irb120", "eye_to_hand", "workspace box min", "tag36h11"] {
        assert!(body.contains(want), "{want} missing: {body}");
    }
    let (_, summary) = svc.request("GET", "/v1/cell", "", &[], None);
    let summary: Value = serde_json::from_slice(&summary).unwrap();
    for f in summary["files"].as_array().unwrap() {
        assert!(
            body.contains(f["fnv1a64"].as_str().unwrap()),
            "hash of {} missing",
            f["file"]
        );
    }
    let parts = summary["parts"].as_array().unwrap().len() as u64;
    assert_eq!(
        b.eval("document.querySelectorAll('svg[aria-label^=\"Part \"]').length")
            .as_u64(),
        Some(parts)
    );
    screenshot(&mut b, "cell");

    // Metrics page: the pick route's latency histogram and the stage histograms.
    b.navigate(&svc.url("/#/metrics"));
    settled_banner(&mut b, "metrics-status");
    b.wait_for(
        "document.querySelector('[aria-label=\"Latency by route histogram of /v1/pick\"]') !== null",
        WAIT,
        "the pick latency histogram",
    );
    let stages = b.eval("['decode', 'tags', 'parts', 'tag_poses', 'plan'].every((k) => document.querySelector(`[aria-label=\"Pipeline stages histogram of ${k}\"]`) !== null)");
    assert_eq!(stages, true, "a histogram per pipeline stage");
    let metrics = text(&mut b, "#metrics-body");
    assert!(
        metrics.contains("/v1/pick") && metrics.contains("422"),
        "{metrics}"
    );
    b.wait_for(
        "document.querySelector('[aria-label=\"Request rate per route\"]') !== null",
        WAIT,
        "the rate plot (two samples)",
    );
    screenshot(&mut b, "metrics");

    // A tablet: the pick page fits its width.
    b.call(
        "Emulation.setDeviceMetricsOverride",
        serde_json::json!({"width": 820, "height": 1180, "deviceScaleFactor": 1, "mobile": false}),
    );
    b.navigate(&svc.url("/#/pick"));
    b.set_files("#pick-file", &[&demo_image()]);
    assert!(settled_banner(&mut b, "pick-status").starts_with("OK"));
    assert_eq!(
        b.eval("document.documentElement.scrollWidth <= 820"),
        true,
        "no sideways scrolling on a tablet"
    );
    screenshot(&mut b, "pick-tablet");
    assert_no_page_errors(&b);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn console_asks_for_the_token_once_and_keeps_it_for_the_tab() {
    let svc = Service::start(Some("s3cret-console"));
    let mut b = Browser::start(1280, 720);
    b.navigate(&svc.url("/#/pick"));
    b.set_files("#pick-file", &[&demo_image()]);
    // 401 → the token dialog; a wrong token is refused and asked again.
    b.wait_for(
        "document.getElementById('token-dialog').open",
        WAIT,
        "the token dialog",
    );
    assert_eq!(b.eval("document.activeElement.id"), "token-input");
    b.type_text("wrong");
    b.press("Enter", 13);
    b.wait_for("document.getElementById('token-dialog').open && document.getElementById('token-title').textContent.includes('refused')", WAIT, "the dialog again");
    screenshot(&mut b, "token-prompt");
    b.type_text("s3cret-console");
    b.press("Enter", 13);
    let banner = settled_banner(&mut b, "pick-status");
    assert!(banner.starts_with("OK"), "{banner}");
    assert_eq!(
        b.eval("sessionStorage.getItem('workcell.token')"),
        "s3cret-console"
    );
    // Other pages use the kept token: no second prompt.
    b.navigate(&svc.url("/#/cell"));
    assert!(settled_banner(&mut b, "cell-status").starts_with("demo.toml"));
    assert_eq!(b.eval("document.getElementById('token-dialog').open"), false);
    assert_no_page_errors(&b);
}

#[test]
fn console_calibration_page_shows_views_rejections_and_coverage() {
    use workcell::calibrate::camera::Board;
    let svc = Service::start(None);
    let board = Board::Chessboard {
        cols: 9,
        rows: 6,
        square_m: 0.03,
    };
    let (board_img, side) = workcell::calibrate::charuco::board_image(&board, 1333.0, 0.03).unwrap();
    let (views, _, _) = workcell_test_support::views::render_views(&board_img, side, 12, 7);
    let dir = scratch("calibration");
    let mut files: Vec<PathBuf> = views
        .iter()
        .map(|(name, img)| {
            let p = dir.join(format!("{name}.png"));
            std::fs::write(&p, workcell::vision::encode_png(img).unwrap()).unwrap();
            p
        })
        .collect();
    // One image without a board: listed with its reason.
    files.push(empty_table(&dir));
    let mut b = Browser::start(1280, 720);
    b.navigate(&svc.url("/#/calibration"));
    b.eval("document.getElementById('cal-cols').value = '9'; document.getElementById('cal-rows').value = '6'; document.getElementById('cal-square').value = '0.03'");
    let refs: Vec<&Path> = files.iter().map(PathBuf::as_path).collect();
    b.set_files("#cal-files", &refs);
    b.eval("document.getElementById('cal-run').click()");
    let banner = settled_banner(&mut b, "cal-status");
    assert!(banner.starts_with("RMS"), "{banner}");
    let body = text(&mut b, "#cal-body");
    assert!(
        body.contains("empty.png"),
        "the board-less image is listed: {body}"
    );
    let view_rows = b
        .eval("document.querySelectorAll('section[aria-label=\"Views\"] tbody tr').length")
        .as_u64()
        .unwrap();
    assert!((8..=12).contains(&view_rows), "{view_rows} views used of 12");
    assert_eq!(b.eval("document.querySelectorAll('#heatmap rect').length"), 48);
    // fx within 1 % of the demo camera's 1000 px, as the page shows it.
    let fx: f64 = body
        .split("fx, fy")
        .nth(1)
        .and_then(|r| r.trim().split(' ').next())
        .and_then(|v| v.parse().ok())
        .unwrap_or(0.0);
    assert!((fx - 1000.0).abs() < 10.0, "fx {fx}: {body}");
    screenshot(&mut b, "calibration");
    // Writing without a token is refused by the service, and the page says why.
    b.eval("document.getElementById('cal-write').click()");
    let refused = settled_banner(&mut b, "cal-status");
    assert!(refused.starts_with("WRITES_DISABLED (403)"), "{refused}");
    assert_no_page_errors(&b);
    std::fs::remove_dir_all(&dir).ok();
}
