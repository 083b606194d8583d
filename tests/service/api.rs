//! The HTTP service through `router(state).oneshot(..)`: routes, the error shape and codes for a corpus
//! of bad requests, a pick on a rendered image, the contract with openapi.yaml, and concurrency.

use axum::body::Body;
use axum::http::{Request, StatusCode};
use serde_json::Value;
use std::path::PathBuf;
use tower::ServiceExt;
use workcell::config::Cell;
use workcell::error::ErrorCode;
use workcell::http::{router, routes, AppState};
use workcell::service::Settings;

use crate::support::{demo_png, root};
use workcell_test_support::{adversarial, postgres as pg, scratch};

/// The demo cell served with `settings`.
fn state_with(settings: Settings) -> AppState {
    AppState::new(
        Cell::load(&root().join("calibration/cells/demo.toml")).unwrap(),
        settings,
    )
    .unwrap()
}

fn state() -> AppState {
    AppState::new(
        Cell::load(&root().join("calibration/cells/demo.toml")).unwrap(),
        Settings::default(),
    )
    .unwrap()
}

async fn call(st: &AppState, req: Request<Body>) -> (StatusCode, Value) {
    let resp = router(st.clone()).oneshot(req).await.unwrap();
    let status = resp.status();
    let bytes = axum::body::to_bytes(resp.into_body(), 64 << 20).await.unwrap();
    let v =
        serde_json::from_slice(&bytes).unwrap_or(Value::String(String::from_utf8_lossy(&bytes).into_owned()));
    (status, v)
}

fn post(uri: &str, ct: &str, body: impl Into<Body>) -> Request<Body> {
    Request::post(uri)
        .header("content-type", ct)
        .body(body.into())
        .unwrap()
}

#[tokio::test]
async fn liveness_readiness_cell_and_metrics() {
    let st = state();
    let (s, v) = call(&st, Request::get("/healthz").body(Body::empty()).unwrap()).await;
    assert_eq!((s, v["status"].as_str()), (StatusCode::OK, Some("ok")));
    let (s, v) = call(&st, Request::get("/readyz").body(Body::empty()).unwrap()).await;
    assert_eq!((s, v["status"].as_str()), (StatusCode::OK, Some("ready")));
    let (s, v) = call(&st, Request::get("/v1/cell").body(Body::empty()).unwrap()).await;
    assert_eq!(s, StatusCode::OK);
    assert_eq!(v["robot"], "irb120");
    assert!(v["files"].as_array().unwrap().len() >= 3);
    let (s, v) = call(&st, Request::get("/metrics").body(Body::empty()).unwrap()).await;
    assert_eq!(s, StatusCode::OK);
    assert!(v
        .as_str()
        .unwrap()
        .contains("workcell_requests_total{route=\"/v1/cell\",status=\"200\"} 1"));
    let (s, v) = call(&st, Request::get("/nope").body(Body::empty()).unwrap()).await;
    assert_eq!(s, StatusCode::NOT_FOUND);
    assert_eq!(v["error"]["code"], "NOT_FOUND");
}

#[tokio::test]
async fn pick_on_the_demo_image() {
    let st = state();
    let (s, v) = call(&st, post("/v1/pick", "image/png", demo_png())).await;
    assert_eq!(s, StatusCode::OK, "{v}");
    assert_eq!(v["status"], "OK");
    assert_eq!(v["grasp"]["joints_deg"].as_array().unwrap().len(), 6);
    assert!(v["gripper"]["force_n"].as_f64().unwrap() > 0.0);
    assert_eq!(v["frames"]["base_from_flange_grasp"]["vendor"]["format"], "abb");
    // A requested target by name, through the query string.
    let (s, v) = call(
        &st,
        post(
            "/v1/pick?target=bracket&current_deg=0,0,0,0,30,0",
            "image/png",
            demo_png(),
        ),
    )
    .await;
    assert_eq!(s, StatusCode::OK, "{v}");
    assert_eq!(v["target"]["name"], "bracket");
    // Multipart with a request part.
    let boundary = "XBOUNDARYX";
    let mut body = Vec::new();
    body.extend_from_slice(format!("--{boundary}\r\nContent-Disposition: form-data; name=\"request\"\r\nContent-Type: application/json\r\n\r\n{{\"target\": \"washer\"}}\r\n").as_bytes());
    body.extend_from_slice(format!("--{boundary}\r\nContent-Disposition: form-data; name=\"image\"; filename=\"a.png\"\r\nContent-Type: image/png\r\n\r\n").as_bytes());
    body.extend_from_slice(&demo_png());
    body.extend_from_slice(format!("\r\n--{boundary}--\r\n").as_bytes());
    let (s, v) = call(
        &st,
        post(
            "/v1/pick",
            &format!("multipart/form-data; boundary={boundary}"),
            body,
        ),
    )
    .await;
    assert_eq!(s, StatusCode::OK, "{v}");
    assert_eq!(v["target"]["name"], "washer");
    // No plan: 422 with the plan in the details.
    let (s, v) = call(&st, post("/v1/pick?target=tag:99", "image/png", demo_png())).await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(v["error"]["code"], "UNKNOWN_TARGET");
    assert_eq!(v["error"]["numeric_code"], 52);
}

#[tokio::test]
async fn the_pick_overlay_projects_the_grasp_and_marks_what_was_seen() {
    use workcell::geometry::frames::{Base, Camera, Transform};
    let st = state();
    let (s, v) = call(&st, post("/v1/pick?overlay=1", "image/png", demo_png())).await;
    assert_eq!(s, StatusCode::OK, "{v}");
    let ov = &v["overlay"];
    assert_eq!(
        (ov["width_px"].as_u64(), ov["height_px"].as_u64()),
        (Some(1280), Some(720))
    );
    // Without the flag the answer has no overlay (the golden answers pin that).
    let (_, plain) = call(&st, post("/v1/pick", "image/png", demo_png())).await;
    assert!(plain.get("overlay").is_none());
    // Tags: the same corners as /v1/locate, to the overlay's 0.01 px.
    let (_, loc) = call(&st, post("/v1/locate", "image/png", demo_png())).await;
    let tag = &ov["tags"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["id"] == 5)
        .unwrap()
        .clone();
    let want = loc["tags"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["id"] == 5)
        .unwrap();
    for (a, b) in tag["corners_px"]
        .as_array()
        .unwrap()
        .iter()
        .zip(want["corners_px"].as_array().unwrap())
    {
        for k in 0..2 {
            assert!((a[k].as_f64().unwrap() - b[k].as_f64().unwrap()).abs() <= 0.005 + 1e-9);
        }
    }
    // Blobs: the recognised ones named as /v1/locate (the same analysis) recognises them.
    let blobs = ov["blobs"].as_array().unwrap();
    let mut named: Vec<&str> = blobs.iter().filter_map(|b| b["part"].as_str()).collect();
    let mut located: Vec<&str> = loc["parts"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|p| p["recognition"]["part"].as_str())
        .collect();
    named.sort_unstable();
    located.sort_unstable();
    assert_eq!(named, located);
    assert_eq!(named, ["bracket", "plate", "washer"]);
    for b in blobs {
        let n = b["contour_px"].as_array().unwrap().len();
        assert!(
            (8..=workcell::perception::MAX_OUTLINE_POINTS).contains(&n),
            "{n} contour points"
        );
    }
    // The target's blob is the plate.
    let t = &ov["target"];
    let i = t["blob"].as_u64().expect("the target's blob") as usize;
    assert_eq!(blobs[i]["part"], "plate");
    assert_eq!(t["tag_id"], 5);
    // The grasp point is the TCP's position projected through the camera model: computed here from
    // the answer's base_from_tcp_grasp and the cell's mounting.
    let cell = Cell::load(&root().join("calibration/cells/demo.toml")).unwrap();
    let workcell::config::Mounting::EyeToHand { base_from_camera } = cell.robot.as_ref().unwrap().mounting
    else {
        panic!("the demo cell is eye-to-hand")
    };
    let camera_from_base: Transform<Camera, Base> = base_from_camera.inverse();
    let project = |p: &Value| {
        let p = nalgebra::Vector3::new(
            p[0].as_f64().unwrap(),
            p[1].as_f64().unwrap(),
            p[2].as_f64().unwrap(),
        );
        cell.camera
            .project(&camera_from_base.transform_point(&p))
            .unwrap()
    };
    let grasp = project(&v["frames"]["base_from_tcp_grasp"]["position_m"]);
    assert!(
        (t["grasp_px"][0].as_f64().unwrap() - grasp.x).abs() < 0.006,
        "{} vs {}",
        t["grasp_px"],
        grasp
    );
    assert!((t["grasp_px"][1].as_f64().unwrap() - grasp.y).abs() < 0.006);
    // The pre-grasp TCP is `approach_m` (50 mm) above: straight toward the camera side of the plate,
    // so its image point differs from the grasp's, and the flange pre-grasp is 120 mm (the tool) beyond.
    let pre = (
        t["pregrasp_px"][0].as_f64().unwrap(),
        t["pregrasp_px"][1].as_f64().unwrap(),
    );
    assert!(
        (pre.0 - grasp.x).hypot(pre.1 - grasp.y) > 5.0,
        "the approach has a length in the image"
    );
    // A bad flag value is a 400 in the error shape.
    let (s, v) = call(&st, post("/v1/pick?overlay=2", "image/png", demo_png())).await;
    assert_eq!(s, StatusCode::BAD_REQUEST, "{v}");
    assert_eq!(v["error"]["code"], "BAD_ARGUMENT");
}

#[tokio::test]
async fn bad_request_corpus_gets_documented_codes_and_the_server_keeps_serving() {
    let st = state();
    let png = demo_png();
    let mut huge = png.clone();
    huge[16..20].copy_from_slice(&90_000u32.to_be_bytes());
    huge[20..24].copy_from_slice(&90_000u32.to_be_bytes());
    let mut corrupt = png.clone();
    for b in corrupt[60..png.len() - 30].iter_mut() {
        *b ^= 0x33;
    }
    let cases: Vec<(Request<Body>, StatusCode, &str)> = vec![
        (
            post("/v1/pick", "image/png", Vec::<u8>::new()),
            StatusCode::BAD_REQUEST,
            "EMPTY_IMAGE",
        ),
        (
            post("/v1/pick", "image/png", png[..png.len() / 2].to_vec()),
            StatusCode::BAD_REQUEST,
            "TRUNCATED_IMAGE",
        ),
        (
            post("/v1/pick", "image/png", corrupt),
            StatusCode::BAD_REQUEST,
            "CORRUPT_IMAGE",
        ),
        (
            post("/v1/pick", "image/png", huge),
            StatusCode::PAYLOAD_TOO_LARGE,
            "IMAGE_TOO_LARGE",
        ),
        (
            post("/v1/pick", "image/gif", b"GIF89a....".to_vec()),
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
            "UNSUPPORTED_IMAGE",
        ),
        (
            post("/v1/pick", "text/plain", b"hello".to_vec()),
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
            "UNSUPPORTED_MEDIA_TYPE",
        ),
        (
            post("/v1/pick?current_deg=1,2,3", "image/png", png.clone()),
            StatusCode::BAD_REQUEST,
            "BAD_JOINTS",
        ),
        (
            post("/v1/pick?current_deg=1,2,3,4,5,nan", "image/png", png.clone()),
            StatusCode::BAD_REQUEST,
            "NOT_FINITE",
        ),
        (
            post("/v1/pick?target=unicorn", "image/png", png.clone()),
            StatusCode::UNPROCESSABLE_ENTITY,
            "UNKNOWN_TARGET",
        ),
        (
            post(
                "/v1/fk",
                "application/json",
                r#"{"joints_deg": [0, 0, 0, 0, 0, NaN]}"#,
            ),
            StatusCode::BAD_REQUEST,
            "BAD_JSON",
        ),
        (
            post(
                "/v1/fk",
                "application/json",
                r#"{"joints_deg": [0, 0, 1e999, 0, 0, 0]}"#,
            ),
            StatusCode::BAD_REQUEST,
            "BAD_JSON",
        ),
        (
            post("/v1/fk", "application/json", r#"{"joints_deg": [0, 0, 0]}"#),
            StatusCode::BAD_REQUEST,
            "BAD_JOINTS",
        ),
        (
            post(
                "/v1/ik",
                "application/json",
                r#"{"matrix": [[2,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}"#,
            ),
            StatusCode::BAD_REQUEST,
            "BAD_MATRIX",
        ),
        (
            post(
                "/v1/ik",
                "application/json",
                r#"{"matrix": [[1,0,0,3],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}"#,
            ),
            StatusCode::UNPROCESSABLE_ENTITY,
            "UNREACHABLE",
        ),
        (
            post(
                "/v1/gripper",
                "application/json",
                r#"{"width_m": 0.5, "mass_kg": 0.1, "fragility": 0.1, "confidence": 0.9}"#,
            ),
            StatusCode::UNPROCESSABLE_ENTITY,
            "PART_TOO_WIDE",
        ),
        (
            post("/v1/gripper", "application/json", r#"{"width_m": "wide"}"#),
            StatusCode::BAD_REQUEST,
            "BAD_JSON",
        ),
    ];
    for (req, want_status, want_code) in cases {
        let uri = req.uri().to_string();
        let (s, v) = call(&st, req).await;
        assert_eq!(s, want_status, "{uri}: {v}");
        assert_eq!(v["error"]["code"], want_code, "{uri}: {v}");
        assert!(v["error"]["numeric_code"].as_u64().is_some() && v["error"]["message"].is_string());
    }
    // Still serving.
    let (s, _) = call(&st, Request::get("/healthz").body(Body::empty()).unwrap()).await;
    assert_eq!(s, StatusCode::OK);
    // Body limit.
    let small = state_with(Settings {
        body_limit_bytes: 1000,
        ..Settings::default()
    });
    let (s, v) = call(&small, post("/v1/pick", "image/png", png)).await;
    assert_eq!(s, StatusCode::PAYLOAD_TOO_LARGE, "{v}");
}

#[derive(serde::Deserialize)]
struct Case {
    file: String,
    route: String,
    content_type: String,
    status: u16,
    code: String,
}

#[derive(serde::Deserialize)]
struct Manifest {
    case: Vec<Case>,
}

#[tokio::test]
async fn corpus_files_get_their_documented_codes() {
    let st = state();
    let dir = root().join("tests/corpus");
    let m: Manifest = toml::from_str(&std::fs::read_to_string(dir.join("manifest.toml")).unwrap()).unwrap();
    assert!(m.case.len() >= 20);
    for c in &m.case {
        let body = std::fs::read(dir.join(&c.file)).unwrap();
        let (s, v) = call(&st, post(&c.route, &c.content_type, body)).await;
        assert_eq!(s.as_u16(), c.status, "{} {}: {v}", c.file, c.route);
        assert_eq!(v["error"]["code"], c.code.as_str(), "{} {}: {v}", c.file, c.route);
        // Every code used is in the error table.
        assert_eq!(ErrorCode::parse(&c.code).map(|e| e.http_status()), Some(c.status));
    }
    let (s, _) = call(&st, Request::get("/healthz").body(Body::empty()).unwrap()).await;
    assert_eq!(s, StatusCode::OK);
}

#[tokio::test]
async fn fk_ik_gripper_routes() {
    let st = state();
    let (s, fk) = call(
        &st,
        post(
            "/v1/fk",
            "application/json",
            r#"{"joints_deg": [10, 20, -30, 40, 50, 60]}"#,
        ),
    )
    .await;
    assert_eq!(s, StatusCode::OK);
    let m = serde_json::to_string(&fk["matrix"]).unwrap();
    let (s, v) = call(
        &st,
        post(
            "/v1/ik",
            "application/json",
            format!(r#"{{"matrix": {m}, "current_deg": [10, 20, -30, 40, 50, 60]}}"#),
        ),
    )
    .await;
    assert_eq!(s, StatusCode::OK, "{v}");
    let q: Vec<f64> = v["solutions"][0]["joints_deg"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    for (a, b) in q.iter().zip([10.0, 20.0, -30.0, 40.0, 50.0, 60.0]) {
        assert!((a - b).abs() < 1e-6);
    }
    let (s, v) = call(
        &st,
        post(
            "/v1/gripper",
            "application/json",
            r#"{"width_m": 0.03, "mass_kg": 0.5, "fragility": 0.1, "confidence": 0.9}"#,
        ),
    )
    .await;
    assert_eq!(s, StatusCode::OK);
    assert!(v["opening_m"].as_f64().unwrap() > 0.03);
}

#[test]
fn routes_and_errors_match_openapi() {
    let spec = std::fs::read_to_string(root().join("openapi.yaml")).unwrap();
    // Documented paths: lines "  /path:" under `paths:`.
    let documented: std::collections::BTreeSet<String> = spec
        .lines()
        .filter(|l| l.starts_with("  /") && l.trim_end().ends_with(':'))
        .map(|l| l.trim().trim_end_matches(':').to_string())
        .collect();
    let routed: std::collections::BTreeSet<String> = routes().iter().map(|(_, p)| p.to_string()).collect();
    assert_eq!(documented, routed, "openapi.yaml paths and the router differ");
    for (method, path) in routes() {
        let block = spec.split(&format!("  {path}:\n")).nth(1).unwrap();
        let next = block.find("\n  /").unwrap_or(block.len());
        assert!(
            block[..next].contains(&format!("    {method}:")),
            "{method} {path} not documented"
        );
        assert!(block[..next].contains("example"), "{path} has no example");
    }
    // The error table: every code with its status and number, in openapi.yaml's list and enum and
    // in the README's table, and nothing else there.
    let readme = std::fs::read_to_string(root().join("README.md")).unwrap();
    let enum_line = spec
        .lines()
        .find(|l| l.trim_start().starts_with("code: {type: string, enum: ["))
        .unwrap();
    let listed: Vec<&str> = enum_line
        .split('[')
        .nth(1)
        .unwrap()
        .trim_end_matches([']', '}'])
        .split(',')
        .map(str::trim)
        .collect();
    assert_eq!(listed.len(), ErrorCode::ALL.len(), "openapi.yaml error enum");
    for c in ErrorCode::ALL {
        let (code, status, numeric) = (c.as_str(), c.http_status(), c.numeric());
        assert!(
            spec.contains(&format!("{code} ({status}, {numeric})")),
            "error {code} missing from openapi.yaml"
        );
        assert!(
            listed.contains(&code),
            "{code} missing from the openapi.yaml enum"
        );
        let row = readme
            .lines()
            .find(|l| l.starts_with(&format!("| {status} |")))
            .unwrap_or_else(|| panic!("README has no row for {status}"));
        assert!(
            row.contains(&format!("{code} {numeric}")),
            "README: {code} {numeric} not in the {status} row"
        );
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn hundred_concurrent_requests() {
    // Default settings: 100 at once fit the default queue (128).
    let st = state();
    let png = demo_png();
    let mut handles = Vec::new();
    for k in 0..100 {
        let st = st.clone();
        let body = png.clone();
        handles.push(tokio::spawn(async move {
            let req = if k % 2 == 0 {
                post("/v1/analyze", "image/png", body)
            } else {
                post(
                    "/v1/fk",
                    "application/json",
                    r#"{"joints_deg": [0, 10, 20, 0, 30, 0]}"#,
                )
            };
            router(st).oneshot(req).await.unwrap().status()
        }));
    }
    for h in handles {
        assert_eq!(h.await.unwrap(), StatusCode::OK);
    }
    // And with a tiny queue the excess is told to come back: 503, never a crash.
    let tiny = state_with(Settings {
        workers: 1,
        queue: 0,
        ..Settings::default()
    });
    let mut hs = Vec::new();
    for _ in 0..8 {
        let st = tiny.clone();
        let body = png.clone();
        hs.push(tokio::spawn(async move {
            router(st)
                .oneshot(post("/v1/analyze", "image/png", body))
                .await
                .unwrap()
                .status()
        }));
    }
    let codes: Vec<StatusCode> = futures_join(hs).await;
    assert!(codes
        .iter()
        .all(|c| *c == StatusCode::OK || *c == StatusCode::SERVICE_UNAVAILABLE));
    assert!(codes.contains(&StatusCode::SERVICE_UNAVAILABLE));
}

async fn futures_join(hs: Vec<tokio::task::JoinHandle<StatusCode>>) -> Vec<StatusCode> {
    let mut out = Vec::new();
    for h in hs {
        out.push(h.await.unwrap());
    }
    out
}

#[tokio::test]
async fn hand_eye_route_with_token_and_degenerate_sets() {
    let cell = Cell::load(&root().join("calibration/cells/demo.toml")).unwrap();
    let st = AppState::new(
        cell,
        Settings {
            token: Some("s3cret".into()),
            ..Settings::default()
        },
    )
    .unwrap();
    // Pure translations of the flange: refused with a code, after the token check.
    let samples: Vec<Value> = (0..4)
        .map(|k| {
            serde_json::json!({
                "base_from_flange": [[1.0, 0.0, 0.0, 0.3 + 0.05 * k as f64], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.4], [0.0, 0.0, 0.0, 1.0]],
                "camera_from_target": [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.4], [0.0, 0.0, 0.0, 1.0]]
            })
        })
        .collect();
    let body = serde_json::json!({"mode": "eye-in-hand", "samples": samples}).to_string();
    let (s, v) = call(
        &st,
        post("/v1/calibrate/hand-eye", "application/json", body.clone()),
    )
    .await;
    assert_eq!(
        (s, v["error"]["code"].as_str()),
        (StatusCode::UNAUTHORIZED, Some("UNAUTHORIZED"))
    );
    let req = Request::post("/v1/calibrate/hand-eye")
        .header("content-type", "application/json")
        .header("authorization", "Bearer s3cret")
        .body(Body::from(body))
        .unwrap();
    let (s, v) = call(&st, req).await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{v}");
    assert_eq!(v["error"]["code"], "DEGENERATE_SAMPLES");
    assert_eq!(v["error"]["details"]["reason"], "PURE_TRANSLATION");
    // Joints through the cell's robot: a sample with the wrong joint count is bad input.
    let bad = serde_json::json!({"mode": "eye-to-hand", "samples": [{"joints_deg": [1, 2], "camera_from_target": [[1,0,0,0],[0,1,0,0],[0,0,1,0.4],[0,0,0,1]]}]}).to_string();
    let req = Request::post("/v1/calibrate/hand-eye")
        .header("content-type", "application/json")
        .header("authorization", "Bearer s3cret")
        .body(Body::from(bad))
        .unwrap();
    let (s, v) = call(&st, req).await;
    assert_eq!(
        (s, v["error"]["code"].as_str()),
        (StatusCode::BAD_REQUEST, Some("BAD_INPUT")),
        "{v}"
    );
}

/// A multipart body from (part name, file name, content type, bytes).
fn multipart(parts: &[(&str, Option<&str>, &str, Vec<u8>)]) -> (String, Vec<u8>) {
    adversarial::form(parts, true)
}

/// calibration/ copied for test `tag` (a calibration write or an edited file cannot touch the
/// repository).
fn scratch_copy(tag: &str) -> PathBuf {
    scratch::calibration_copy("api", tag)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn calibrate_camera_over_http_with_the_opencv_samples() {
    let dir = scratch_copy("cal");
    let st = AppState::new(
        Cell::load(&dir.join("cells/demo.toml")).unwrap(),
        Settings {
            token: Some("s3cret".into()),
            ..Settings::default()
        },
    )
    .unwrap();
    let views = root().join("images/reference/opencv_chessboard");
    let request = |write: bool| {
        let mut parts = vec![(
            "request",
            None,
            "application/json",
            format!(r#"{{"board": "chessboard", "size": [9, 6], "square_m": 0.025, "fix_aspect_ratio": true, "write": {write}}}"#)
                .into_bytes(),
        )];
        for k in [1, 2, 3, 4, 5, 6, 7, 8, 9, 11, 12, 13, 14] {
            let name: &'static str = Box::leak(format!("left{k:02}.jpg").into_boxed_str());
            parts.push((
                "image",
                Some(name),
                "image/jpeg",
                std::fs::read(views.join(name)).unwrap(),
            ));
        }
        // One unreadable upload is reported, not fatal.
        parts.push((
            "image",
            Some("broken.png"),
            "image/png",
            b"\x89PNG\r\n\x1a\nnot really".to_vec(),
        ));
        multipart(&parts)
    };
    let send = |auth: bool, write: bool| {
        let (ct, body) = request(write);
        let mut b = Request::post("/v1/calibrate/camera").header("content-type", ct);
        if auth {
            b = b.header("authorization", "Bearer s3cret");
        }
        b.body(Body::from(body)).unwrap()
    };
    // The token guards calibration.
    let (s, v) = call(&st, send(false, false)).await;
    assert_eq!(s, StatusCode::UNAUTHORIZED, "{v}");
    assert_eq!(v["error"]["code"], "UNAUTHORIZED");
    // The published result (OpenCV's sample calibration), not written.
    let (s, v) = call(&st, send(true, false)).await;
    assert_eq!(s, StatusCode::OK, "{v}");
    let k = &v["camera_matrix"];
    let fx = k[0][0].as_f64().unwrap();
    assert!((fx - 535.916).abs() <= 1.0, "fx {fx}");
    assert!((k[0][2].as_f64().unwrap() - 342.283).abs() <= 1.0);
    assert!((k[1][2].as_f64().unwrap() - 235.571).abs() <= 1.0);
    assert!(v["rms_px"].as_f64().unwrap() < 0.5);
    assert_eq!(v["per_view"].as_array().unwrap().len(), 13);
    assert_eq!(v["unreadable"][0]["name"], "broken.png");
    assert!(v["written"].is_null());
    // The write sequence that once replaced a cell's camera with a wrong one. 1: these 640×480 views
    // are not the demo cell's 1280×720 camera: refused, the file untouched.
    let demo_camera = std::fs::canonicalize(dir.join("cameras/demo_1280x720.yaml")).unwrap();
    let demo_before = std::fs::read_to_string(&demo_camera).unwrap();
    let (s, v) = call(&st, send(true, true)).await;
    assert_eq!(
        (s, v["error"]["code"].as_str()),
        (StatusCode::CONFLICT, Some("CALIBRATION_NOT_WRITTEN")),
        "{v}"
    );
    assert!(v["error"]["message"].as_str().unwrap().contains("640×480"), "{v}");
    assert_eq!(std::fs::read_to_string(&demo_camera).unwrap(), demo_before);
    // 2: without a configured token no write is taken at all (403), unless the operator allows it.
    let open = AppState::new(
        Cell::load(&dir.join("cells/demo.toml")).unwrap(),
        Settings::default(),
    )
    .unwrap();
    let (s, v) = call(&open, send(false, true)).await;
    assert_eq!(
        (s.as_u16(), v["error"]["code"].as_str()),
        (403, Some("WRITES_DISABLED")),
        "{v}"
    );
    assert_eq!(std::fs::read_to_string(&demo_camera).unwrap(), demo_before);
    // A cell whose camera is 640×480: the write goes through (atomically, old file kept as .bak).
    let mut vga = workcell::geometry::camera::CameraModel::load_yaml(&demo_camera).unwrap();
    (vga.width_px, vga.height_px, vga.cx_px, vga.cy_px) = (640, 480, 320.0, 240.0);
    std::fs::write(dir.join("cameras/vga_640x480.yaml"), vga.to_yaml()).unwrap();
    let cell_text = std::fs::read_to_string(dir.join("cells/demo.toml")).unwrap();
    std::fs::write(
        dir.join("cells/vga.toml"),
        cell_text.replace("demo_1280x720.yaml", "vga_640x480.yaml"),
    )
    .unwrap();
    let st = AppState::new(
        Cell::load(&dir.join("cells/vga.toml")).unwrap(),
        Settings {
            token: Some("s3cret".into()),
            ..Settings::default()
        },
    )
    .unwrap();
    let camera_file = std::fs::canonicalize(dir.join("cameras/vga_640x480.yaml")).unwrap();
    let before = std::fs::read_to_string(&camera_file).unwrap();
    let (s, v) = call(&st, send(true, true)).await;
    assert_eq!(s, StatusCode::OK, "{v}");
    // Named as the cell names it, not by an absolute path.
    assert_eq!(v["written"], "../cameras/vga_640x480.yaml");
    // In effect at once: the service's camera is the new one, without a restart.
    let (_, cell) = call(
        &st,
        Request::get("/v1/cell")
            .header("authorization", "Bearer s3cret")
            .body(Body::empty())
            .unwrap(),
    )
    .await;
    let fx_now = cell["camera"]["fx_px"].as_f64().unwrap();
    assert!(
        (fx_now - v["camera_matrix"][0][0].as_f64().unwrap()).abs() < 1e-9 && fx_now != vga.fx_px,
        "{cell}"
    );
    let after = std::fs::read_to_string(&camera_file).unwrap();
    assert!(after.contains("avg_reprojection_error") && after != before);
    // The replaced file is kept as a version, listed with what it holds.
    let get = |uri: &str| {
        Request::get(uri)
            .header("authorization", "Bearer s3cret")
            .body(Body::empty())
            .unwrap()
    };
    let (s, list) = call(&st, get("/v1/calibrations")).await;
    assert_eq!(s, StatusCode::OK, "{list}");
    assert_eq!(list["current"]["file"], "../cameras/vga_640x480.yaml");
    assert!(
        (list["current"]["fx_px"].as_f64().unwrap() - 535.9).abs() < 1.0,
        "{list}"
    );
    assert_eq!(list["versions"].as_array().unwrap().len(), 1, "{list}");
    let kept = &list["versions"][0];
    let name = kept["version"].as_str().unwrap().to_string();
    assert!(
        name.starts_with("vga_640x480.2") && name.ends_with(".yaml"),
        "{name}"
    );
    assert_eq!(kept["file"], format!("../cameras/{name}"));
    assert_eq!(
        (kept["fits_cell"].as_bool(), kept["fx_px"].as_f64()),
        (Some(true), Some(vga.fx_px))
    );
    assert_eq!(
        std::fs::read_to_string(camera_file.with_file_name(&name)).unwrap(),
        before
    );
    assert!(!list.to_string().contains(&*dir.display().to_string()), "{list}");
    // 3: the same views again are not better than what the file now holds: refused, file unchanged.
    let (s, v) = call(&st, send(true, true)).await;
    assert_eq!(s, StatusCode::CONFLICT, "{v}");
    assert_eq!(v["error"]["code"], "CALIBRATION_NOT_WRITTEN");
    assert!(
        !v["error"]["message"]
            .as_str()
            .unwrap()
            .contains(&*dir.display().to_string()),
        "{v}"
    );
    assert_eq!(std::fs::read_to_string(&camera_file).unwrap(), after);
    // 4: one view five times fits itself well (a low RMS) but says nothing: refused by the quality
    // gates even with `force`, file unchanged.
    let one = std::fs::read(views.join("left01.jpg")).unwrap();
    let mut parts = vec![(
        "request",
        None,
        "application/json",
        br#"{"board": "chessboard", "size": [9, 6], "square_m": 0.025, "write": true, "force": true}"#
            .to_vec(),
    )];
    for name in ["a.jpg", "b.jpg", "c.jpg", "d.jpg", "e.jpg"] {
        parts.push(("image", Some(name), "image/jpeg", one.clone()));
    }
    let (ct, body) = multipart(&parts);
    let req = Request::post("/v1/calibrate/camera")
        .header("content-type", ct)
        .header("authorization", "Bearer s3cret")
        .body(Body::from(body))
        .unwrap();
    let (s, v) = call(&st, req).await;
    assert_eq!(
        (s, v["error"]["code"].as_str()),
        (StatusCode::CONFLICT, Some("CALIBRATION_NOT_WRITTEN")),
        "{v}"
    );
    assert!(
        v["error"]["message"].as_str().unwrap().contains("distinct view"),
        "{v}"
    );
    assert_eq!(std::fs::read_to_string(&camera_file).unwrap(), after);
    // Restore: an unknown or path-like version is 404, a version is put back and the file it
    // replaces is kept in turn; restoring needs the token like every write.
    let restore = |version: &str, auth: bool| {
        let mut b = Request::post("/v1/calibrations/restore").header("content-type", "application/json");
        if auth {
            b = b.header("authorization", "Bearer s3cret");
        }
        b.body(Body::from(serde_json::json!({ "version": version }).to_string()))
            .unwrap()
    };
    for bad in ["nope.yaml", "../cameras/vga_640x480.yaml", "vga_640x480.yaml"] {
        let (s, v) = call(&st, restore(bad, true)).await;
        assert_eq!(
            (s, v["error"]["code"].as_str()),
            (StatusCode::NOT_FOUND, Some("NOT_FOUND")),
            "{bad}: {v}"
        );
    }
    let (s, _) = call(&st, restore(&name, false)).await;
    assert_eq!(s, StatusCode::UNAUTHORIZED);
    assert_eq!(std::fs::read_to_string(&camera_file).unwrap(), after);
    let (s, list) = call(&st, restore(&name, true)).await;
    assert_eq!(s, StatusCode::OK, "{list}");
    assert_eq!(std::fs::read_to_string(&camera_file).unwrap(), before);
    assert_eq!(list["versions"].as_array().unwrap().len(), 2, "{list}");
    let newest = list["versions"][0]["version"].as_str().unwrap();
    assert_eq!(
        std::fs::read_to_string(camera_file.with_file_name(newest)).unwrap(),
        after
    );
    // A version of another image size is not restored into this cell.
    let mut hd = vga.clone();
    (hd.width_px, hd.height_px) = (1280, 720);
    let hd_name = "vga_640x480.20200101T000000.yaml";
    std::fs::write(camera_file.with_file_name(hd_name), hd.to_yaml()).unwrap();
    let (s, v) = call(&st, restore(hd_name, true)).await;
    assert_eq!(
        (s, v["error"]["code"].as_str()),
        (StatusCode::CONFLICT, Some("CALIBRATION_NOT_WRITTEN")),
        "{v}"
    );
    assert_eq!(std::fs::read_to_string(&camera_file).unwrap(), before);
    // Too few usable views: 422 with the reason.
    let (ct, body) = multipart(&[(
        "request",
        None,
        "application/json",
        br#"{"board": "chessboard", "size": [9, 6], "square_m": 0.025}"#.to_vec(),
    )]);
    let req = Request::post("/v1/calibrate/camera")
        .header("content-type", ct)
        .header("authorization", "Bearer s3cret")
        .body(Body::from(body))
        .unwrap();
    let (s, v) = call(&st, req).await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{v}");
    assert_eq!(v["error"]["code"], "TOO_FEW_VIEWS");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The kept versions of `camera` (`STEM.*.EXT` beside it), by name, with their text.
fn kept_versions(camera: &std::path::Path) -> std::collections::BTreeMap<String, String> {
    let name = camera.file_name().unwrap().to_string_lossy().into_owned();
    let (stem, ext) = name.rsplit_once('.').unwrap();
    std::fs::read_dir(camera.parent().unwrap())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n != &name && n.starts_with(&format!("{stem}.")) && n.ends_with(&format!(".{ext}")))
        .map(|n| {
            let text = std::fs::read_to_string(camera.with_file_name(&n)).unwrap();
            (n, text)
        })
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn concurrent_restores_install_whole_files_and_answer_what_they_did() {
    // Two concurrent restores once shared `NAME.yaml.tmp`: 46 of 120 answered 409 although their bytes
    // were installed, and a reader saw the camera file empty. Now writes are serialised, each through
    // a temporary file of its own: 3 rounds of 8 concurrent restores of two versions (8 new versions
    // per round, so none of the two is pruned: 10 are kept) while a thread reads the camera file.
    let dir = scratch_copy("restore_race");
    let st = AppState::new(
        Cell::load(&dir.join("cells/demo.toml")).unwrap(),
        Settings {
            token: Some("s3cret".into()),
            workers: 4,
            ..Settings::default()
        },
    )
    .unwrap();
    let camera = std::fs::canonicalize(dir.join("cameras/demo_1280x720.yaml")).unwrap();
    let base = workcell::geometry::camera::CameraModel::load_yaml(&camera).unwrap();
    let (mut a, mut b) = (base.clone(), base.clone());
    (a.fx_px, b.fx_px) = (base.fx_px + 11.0, base.fx_px + 22.0);
    let names = [
        "demo_1280x720.20200101T000000.yaml",
        "demo_1280x720.20200102T000000.yaml",
    ];
    let texts = [a.to_yaml(), b.to_yaml()];
    for (n, t) in names.iter().zip(&texts) {
        std::fs::write(camera.with_file_name(n), t).unwrap();
    }
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let reader = {
        let (stop, camera) = (stop.clone(), camera.clone());
        let fxs = [base.fx_px, a.fx_px, b.fx_px];
        std::thread::spawn(move || {
            let (mut reads, mut bad) = (0u64, Vec::new());
            while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                let text = std::fs::read_to_string(&camera).unwrap_or_else(|e| e.to_string());
                match workcell::geometry::camera::CameraModel::from_yaml_str(&text, "camera") {
                    Ok(c) if fxs.contains(&c.fx_px) => {}
                    other => bad.push(format!("{} bytes: {other:?}", text.len())),
                }
                reads += 1;
            }
            (reads, bad)
        })
    };
    let restore = |version: &str| {
        Request::post("/v1/calibrations/restore")
            .header("content-type", "application/json")
            .header("authorization", "Bearer s3cret")
            .body(Body::from(serde_json::json!({ "version": version }).to_string()))
            .unwrap()
    };
    for round in 0..3 {
        let before = kept_versions(&camera);
        let current = std::fs::read_to_string(&camera).unwrap();
        let hs: Vec<_> = (0..8)
            .map(|k| {
                let (st, req) = (st.clone(), restore(names[k % 2]));
                tokio::spawn(async move { call(&st, req).await })
            })
            .collect();
        for h in hs {
            let (s, v) = h.await.unwrap();
            assert_eq!(s, StatusCode::OK, "round {round}: {v}");
        }
        // Every restore put its own bytes in place exactly once: the versions the round kept and the
        // file now are the file before it plus four copies of each restored version.
        let after = kept_versions(&camera);
        let new: Vec<&String> = after.keys().filter(|n| !before.contains_key(*n)).collect();
        assert_eq!((new.len(), after.len()), (8, 10), "round {round}: {after:?}");
        let mut got: Vec<String> = new.iter().map(|n| after[*n].clone()).collect();
        got.push(std::fs::read_to_string(&camera).unwrap());
        let mut want = vec![current];
        want.extend(
            texts
                .iter()
                .flat_map(|t| [t.clone(), t.clone(), t.clone(), t.clone()]),
        );
        got.sort();
        want.sort();
        assert!(
            got == want,
            "round {round}: the installed bytes differ from the answers"
        );
        for n in new {
            std::fs::remove_file(camera.with_file_name(n)).unwrap();
        }
    }
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let (reads, bad) = reader.join().unwrap();
    assert!(reads > 0);
    assert_eq!(bad, Vec::<String>::new(), "of {reads} reads");
    // No temporary file is left behind.
    let temps: Vec<String> = std::fs::read_dir(camera.parent().unwrap())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".tmp"))
        .collect();
    assert_eq!(temps, Vec::<String>::new());
    let _ = std::fs::remove_dir_all(&dir);
}

/// Makes a FIFO at `p` (with the system's `mkfifo`).
fn mkfifo(p: &std::path::Path) {
    let ok = std::process::Command::new("mkfifo").arg(p).status().unwrap();
    assert!(ok.success());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn config_files_must_be_regular_files_under_a_cap() {
    // `robot = "/dev/zero"` once made a reload read until memory ran out, and a FIFO named in
    // `/v1/cell/check` blocked a worker forever: each is 400 BAD_CONFIG naming the file and key, at
    // once, and the running cell stays.
    let dir = scratch_copy("config_files");
    let st = AppState::new(
        Cell::load(&dir.join("cells/demo.toml")).unwrap(),
        Settings::default(),
    )
    .unwrap();
    let cell_file = dir.join("cells/demo.toml");
    let demo = std::fs::read_to_string(&cell_file).unwrap();
    let within = |req| tokio::time::timeout(std::time::Duration::from_secs(20), call(&st, req));
    let reload = || Request::post("/v1/cell/reload").body(Body::empty()).unwrap();
    let refused = |v: &Value, key: &str, what: &str| {
        let msg = v["error"]["message"].as_str().unwrap_or_default().to_string();
        assert_eq!(v["error"]["code"], "BAD_CONFIG", "{v}");
        assert_eq!(v["error"]["details"]["key"], key, "{v}");
        assert!(msg.contains(what), "{msg}");
        assert!(!msg.contains(&*dir.display().to_string()), "{msg}");
    };
    // A device as the robot file.
    std::fs::write(
        &cell_file,
        demo.replace("robot = \"irb120\"", "robot = \"/dev/zero\""),
    )
    .unwrap();
    let (s, v) = within(reload()).await.expect("the reload did not block");
    assert_eq!(s.as_u16(), 400, "{v}");
    refused(&v, "robot", "/dev/zero: not a regular file (a character device)");
    // A FIFO as the gripper file.
    mkfifo(&dir.join("fifo.toml"));
    std::fs::write(&cell_file, demo.replace("../gripper.toml", "../fifo.toml")).unwrap();
    let (s, v) = within(reload()).await.expect("the reload did not block");
    assert_eq!(s.as_u16(), 400, "{v}");
    refused(&v, "gripper", "../fifo.toml: not a regular file (a FIFO)");
    // A parts library one byte over the cap (sparse: nothing is written or read).
    std::fs::write(&cell_file, &demo).unwrap();
    let parts = dir.join("parts.toml");
    let parts_text = std::fs::read_to_string(&parts).unwrap();
    let cap = workcell::config::file::MAX_TEXT_BYTES;
    std::fs::File::options()
        .write(true)
        .open(&parts)
        .unwrap()
        .set_len(cap + 1)
        .unwrap();
    let (s, v) = within(reload()).await.expect("the reload did not block");
    assert_eq!(s.as_u16(), 400, "{v}");
    refused(&v, "parts", &format!("../parts.toml: larger than {cap} bytes"));
    std::fs::write(&parts, parts_text).unwrap();
    // The running cell stayed and answers.
    let (s, v) = call(&st, Request::get("/v1/cell").body(Body::empty()).unwrap()).await;
    assert_eq!((s, v["robot"].as_str()), (StatusCode::OK, Some("irb120")), "{v}");
    // /v1/cell/check: a FIFO (inside the calibration folder) as the camera file, twice — neither
    // blocks a worker, and a pick still answers.
    mkfifo(&dir.join("cameras/fifo.yaml"));
    for _ in 0..2 {
        let text = demo.replace("../cameras/demo_1280x720.yaml", "../cameras/fifo.yaml");
        let (s, v) = within(post("/v1/cell/check", "text/plain", text))
            .await
            .expect("check blocked");
        assert_eq!(s.as_u16(), 400, "{v}");
        refused(&v, "camera", "../cameras/fifo.yaml: not a regular file (a FIFO)");
    }
    let (s, v) = within(post("/v1/pick", "image/png", demo_png()))
        .await
        .expect("pick");
    assert_eq!((s, v["status"].as_str()), (StatusCode::OK, Some("OK")), "{v}");
    // A FIFO named like a calibration version: listed as unreadable at once, and not restored.
    mkfifo(&dir.join("cameras/demo_1280x720.20200101T000000.yaml"));
    let get = Request::get("/v1/calibrations").body(Body::empty()).unwrap();
    let (s, v) = within(get).await.expect("the listing blocked");
    assert_eq!(s, StatusCode::OK, "{v}");
    let unreadable = v["versions"][0]["unreadable"].as_str().unwrap_or_default();
    assert!(
        unreadable.contains("../cameras/demo_1280x720.20200101T000000.yaml: not a regular file (a FIFO)"),
        "{v}"
    );
    assert!(!unreadable.contains(&*dir.display().to_string()), "{v}");
    // A hand-eye request names a robot, never a file to read.
    let body = r#"{"mode": "eye-in-hand", "robot": "/dev/zero", "samples": []}"#;
    let req = post("/v1/calibrate/hand-eye", "application/json", body);
    let (s, v) = within(req).await.expect("hand-eye blocked");
    assert_eq!(
        (s.as_u16(), v["error"]["code"].as_str()),
        (400, Some("UNKNOWN_ROBOT")),
        "{v}"
    );
    assert!(
        v["error"]["message"].as_str().unwrap().contains("not a path"),
        "{v}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[tokio::test]
async fn cell_check_bounds_approach_and_camera_source_paths() {
    // `/v1/cell/check` once took `approach_m = 1e308`, a video at `/dev/zero` and a folder camera at
    // a file, and named files by absolute paths.
    let dir = scratch_copy("check_paths");
    let st = AppState::new(
        Cell::load(&dir.join("cells/demo.toml")).unwrap(),
        Settings::default(),
    )
    .unwrap();
    let demo = std::fs::read_to_string(dir.join("cells/demo.toml")).unwrap();
    let approach = "approach_m = 0.05 ";
    assert!(demo.contains(approach));
    let cases = [
        (
            demo.replace(approach, "approach_m = 1e308 "),
            "safety.approach_m",
            "must be 0–1 m (the pre-grasp back-off), got 1e308",
        ),
        (
            demo.replace(approach, "approach_m = 1.5 "),
            "safety.approach_m",
            "got 1.5",
        ),
        (
            demo.replace(approach, "approach_m = -0.01 "),
            "safety.approach_m",
            "got -0.01",
        ),
        (
            format!("{demo}\n[[cameras]]\nid = \"video\"\nsource = \"video\"\nurl = \"/dev/zero\"\n"),
            "cameras[2].url",
            "/dev/zero: not a regular file (a character device)",
        ),
        (
            demo.replace("path = \"../../images/demo\"", "path = \"demo.toml\""),
            "cameras[0].path",
            "demo.toml: not a directory (a regular file)",
        ),
        // Not a camera file: named as the cell names it.
        (
            demo.replace("../cameras/demo_1280x720.yaml", "../parts.toml"),
            "camera",
            "key `camera`: ../parts.toml",
        ),
    ];
    for (text, key, what) in cases {
        let (s, v) = call(&st, post("/v1/cell/check", "text/plain", text)).await;
        let msg = v["error"]["message"].as_str().unwrap_or_default();
        assert_eq!(
            (
                s.as_u16(),
                v["error"]["code"].as_str(),
                v["error"]["details"]["key"].as_str()
            ),
            (400, Some("BAD_CONFIG"), Some(key)),
            "{v}"
        );
        assert!(msg.contains(what), "{msg}");
        assert!(!msg.contains(&*dir.display().to_string()), "{msg}");
    }
    // The bound is inclusive; a physical back-off passes.
    let (s, v) = call(
        &st,
        post(
            "/v1/cell/check",
            "text/plain",
            demo.replace(approach, "approach_m = 1.0 "),
        ),
    )
    .await;
    assert_eq!(s, StatusCode::OK, "{v}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn slow_answers_time_out_and_the_pool_keeps_serving() {
    // A 1 ms limit: a pick takes longer, so the caller gets 504 TIMEOUT with the error shape, and the
    // service keeps answering.
    let st = state_with(Settings {
        timeout: std::time::Duration::from_millis(1),
        workers: 1,
        ..Settings::default()
    });
    let (s, v) = call(&st, post("/v1/pick", "image/png", demo_png())).await;
    assert_eq!(s, StatusCode::GATEWAY_TIMEOUT, "{v}");
    assert_eq!(v["error"]["code"], "TIMEOUT");
    assert_eq!(v["error"]["numeric_code"], 61);
    let (s, _) = call(&st, Request::get("/healthz").body(Body::empty()).unwrap()).await;
    assert_eq!(s, StatusCode::OK);
}

/// Raw answer bytes of a request.
async fn call_raw(st: &AppState, req: Request<Body>) -> (StatusCode, String) {
    let resp = router(st.clone()).oneshot(req).await.unwrap();
    let status = resp.status();
    let bytes = axum::body::to_bytes(resp.into_body(), 64 << 20).await.unwrap();
    (status, String::from_utf8(bytes.to_vec()).unwrap())
}

/// Equal JSON up to float rounding (relative 1e-9, absolute 1e-12), with `timings_ms` left out.
fn same_json(a: &Value, b: &Value, at: &str) {
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            let keys = |m: &serde_json::Map<String, Value>| {
                m.keys()
                    .filter(|k| *k != "timings_ms")
                    .cloned()
                    .collect::<Vec<_>>()
            };
            assert_eq!(keys(x), keys(y), "keys at {at}");
            for k in keys(x) {
                same_json(&x[&k], &y[&k], &format!("{at}.{k}"));
            }
        }
        (Value::Array(x), Value::Array(y)) => {
            assert_eq!(x.len(), y.len(), "length at {at}");
            for (i, (p, q)) in x.iter().zip(y).enumerate() {
                same_json(p, q, &format!("{at}[{i}]"));
            }
        }
        (Value::Number(p), Value::Number(q)) => {
            let (p, q) = (p.as_f64().unwrap(), q.as_f64().unwrap());
            assert!(
                (p - q).abs() <= 1e-12 + 1e-9 * p.abs().max(q.abs()),
                "{at}: {p} vs {q}"
            );
        }
        _ => assert_eq!(a, b, "at {at}"),
    }
}

/// The object keys of a JSON text in the order they appear, `timings_ms`'s own keys left out.
fn key_order(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut rest = text;
    while let Some(i) = rest.find("\":") {
        let head = &rest[..i];
        if let Some(j) = head.rfind('"') {
            out.push(head[j + 1..].to_string());
        }
        rest = &rest[i + 2..];
    }
    let timing = ["decode", "tags", "parts", "tag_poses", "plan", "total"];
    out.retain(|k| !timing.contains(&k.as_str()));
    out
}

#[tokio::test]
async fn demo_answers_equal_the_recorded_contract() {
    // tests/golden/ holds recorded answers of the demo requests (first recorded with curl against
    // `workcell serve` before the reshaping into layers, at commit 1355a8d): the wire types must
    // reproduce them, keys in the same order, numbers to float rounding, timings aside.
    let st = state();
    let png = demo_png();
    let fk_body = r#"{"joints_deg":[10,20,30,40,50,60]}"#.to_string();
    let fk_golden: Value =
        serde_json::from_str(&std::fs::read_to_string(root().join("tests/golden/http_fk.json")).unwrap())
            .unwrap();
    let ik_body = format!(
        r#"{{"matrix": {}, "current_deg": [0,0,0,0,30,0]}}"#,
        serde_json::to_string(&fk_golden["matrix"]).unwrap()
    );
    let cases: Vec<(&str, Request<Body>)> = vec![
        ("http_pick.json", post("/v1/pick", "image/png", png.clone())),
        (
            "http_pick_bracket.json",
            post(
                "/v1/pick?target=bracket&current_deg=0,0,0,0,30,0",
                "image/png",
                png.clone(),
            ),
        ),
        (
            "http_pick_unknown.json",
            post("/v1/pick?target=tag:77", "image/png", png.clone()),
        ),
        ("http_locate.json", post("/v1/locate", "image/png", png.clone())),
        ("http_analyze.json", post("/v1/analyze", "image/png", png.clone())),
        ("http_fk.json", post("/v1/fk", "application/json", fk_body)),
        ("http_ik.json", post("/v1/ik", "application/json", ik_body)),
        (
            "http_grip.json",
            post(
                "/v1/gripper",
                "application/json",
                r#"{"width_m":0.04,"mass_kg":0.3,"fragility":0.2,"confidence":0.9}"#,
            ),
        ),
    ];
    // WORKCELL_BLESS=1 records the current answers instead (for a deliberate change of an answer;
    // the diff of tests/golden/ then shows what changed).
    let bless = std::env::var_os("WORKCELL_BLESS").is_some();
    for (file, req) in cases {
        let path = root().join("tests/golden").join(file);
        let (_, got) = call_raw(&st, req).await;
        if bless {
            std::fs::write(&path, &got).unwrap();
            continue;
        }
        let golden = std::fs::read_to_string(&path).unwrap();
        assert_eq!(key_order(&got), key_order(&golden), "{file}: key order");
        let (g, e): (Value, Value) = (
            serde_json::from_str(&got).unwrap(),
            serde_json::from_str(&golden).unwrap(),
        );
        same_json(&g, &e, file);
    }
}

#[tokio::test]
async fn unknown_board_family_robot_and_bad_cell_keys_are_4xx_with_their_codes() {
    let st = state();
    let camera = |request: &str| {
        let (ct, body) = multipart(&[("request", None, "application/json", request.as_bytes().to_vec())]);
        post("/v1/calibrate/camera", &ct, body)
    };
    // Unknown board kind.
    let (s, v) = call(
        &st,
        camera(r#"{"board": "aruco_grid", "size": [9, 6], "square_m": 0.025}"#),
    )
    .await;
    assert_eq!(
        (s.as_u16(), v["error"]["code"].as_str()),
        (400, Some("UNKNOWN_BOARD")),
        "{v}"
    );
    // A ChArUco board without its marker size.
    let (s, v) = call(
        &st,
        camera(r#"{"board": "charuco", "size": [9, 6], "square_m": 0.025}"#),
    )
    .await;
    assert_eq!(
        (s.as_u16(), v["error"]["code"].as_str()),
        (400, Some("BAD_INPUT")),
        "{v}"
    );
    assert!(
        v["error"]["message"].as_str().unwrap().contains("marker_m"),
        "{v}"
    );
    // Unknown tag family of a grid (was 500 BAD_CONFIG).
    let req = r#"{"board": "apriltag_grid", "size": [6, 4], "tag_size_m": 0.04, "pitch_m": 0.05, "family": "tag99h99"}"#;
    let (s, v) = call(&st, camera(req)).await;
    assert_eq!(
        (s.as_u16(), v["error"]["code"].as_str()),
        (400, Some("UNKNOWN_TAG_FAMILY")),
        "{v}"
    );
    assert_eq!(v["error"]["numeric_code"], 24);
    // The CLI's spelling of the grid is the same board.
    let req = r#"{"board": "apriltag-grid", "size": [6, 4], "tag_size_m": 0.04, "pitch_m": 0.05, "family": "tag99h99"}"#;
    let (_, v) = call(&st, camera(req)).await;
    assert_eq!(v["error"]["code"], "UNKNOWN_TAG_FAMILY", "{v}");
    // Unknown robot for hand-eye samples given as joints.
    let body = r#"{"mode": "eye-in-hand", "robot": "nosuchbot", "samples": []}"#;
    let (s, v) = call(&st, post("/v1/calibrate/hand-eye", "application/json", body)).await;
    assert_eq!(
        (s.as_u16(), v["error"]["code"].as_str()),
        (400, Some("UNKNOWN_ROBOT")),
        "{v}"
    );
    // A cell file checked before deployment: the demo cell's own text passes…
    let demo = std::fs::read_to_string(root().join("calibration/cells/demo.toml")).unwrap();
    let (s, v) = call(&st, post("/v1/cell/check", "text/plain", demo.clone())).await;
    assert_eq!(s, StatusCode::OK, "{v}");
    assert_eq!(
        (v["robot"].as_str(), v["tag_family"].as_str()),
        (Some("irb120"), Some("tag36h11"))
    );
    // … a bad key is 400 BAD_CONFIG naming the key …
    let bad = demo.replace("[vision]", "[vision]\nthresold = 3");
    let (s, v) = call(&st, post("/v1/cell/check", "text/plain", bad)).await;
    assert_eq!(
        (s.as_u16(), v["error"]["code"].as_str()),
        (400, Some("BAD_CONFIG")),
        "{v}"
    );
    assert!(
        v["error"]["message"].as_str().unwrap().contains("thresold"),
        "{v}"
    );
    let bad = format!("{demo}\n[safety]\n");
    let (_, v) = call(&st, post("/v1/cell/check", "text/plain", bad)).await;
    assert_eq!(v["error"]["code"], "BAD_CONFIG", "{v}");
    // … and files outside the calibration folder are refused, whether they exist or not.
    for camera in ["/etc/hostname", "../../Cargo.toml"] {
        let escape = demo.replace("../cameras/demo_1280x720.yaml", camera);
        assert_ne!(escape, demo);
        let (s, v) = call(&st, post("/v1/cell/check", "text/plain", escape)).await;
        assert_eq!(
            (s.as_u16(), v["error"]["details"]["key"].as_str()),
            (400, Some("camera")),
            "{v}"
        );
    }
}

#[tokio::test]
async fn wrong_methods_get_405_in_the_error_shape_with_allow() {
    let st = state();
    let resp = router(st.clone())
        .oneshot(Request::get("/v1/pick").body(Body::empty()).unwrap())
        .await
        .unwrap();
    assert_eq!(resp.status(), StatusCode::METHOD_NOT_ALLOWED);
    let allow = resp
        .headers()
        .get("allow")
        .map(|v| v.to_str().unwrap().to_string());
    assert!(allow.as_deref().is_some_and(|a| a.contains("POST")), "{allow:?}");
    let bytes = axum::body::to_bytes(resp.into_body(), 1 << 20).await.unwrap();
    let v: Value = serde_json::from_slice(&bytes).unwrap();
    assert_eq!(
        (v["error"]["code"].as_str(), v["error"]["numeric_code"].as_u64()),
        (Some("METHOD_NOT_ALLOWED"), Some(73))
    );
    let (s, v) = call(&st, post("/healthz", "application/json", "{}")).await;
    assert_eq!(
        (s.as_u16(), v["error"]["code"].as_str()),
        (405, Some("METHOD_NOT_ALLOWED"))
    );
}

#[tokio::test]
async fn tag_targets_are_exact_ids() {
    // A tag target is `tag:` and a u32, nothing around it; anything else is refused instead of
    // silently picking an untagged part.
    let st = state();
    for bad in [
        "tag:abc",
        "tag:-5",
        "tag:",
        "tag:5%20",
        "tag:%205",
        "tag:99999999999",
        "tag:+5",
        "%20bracket",
    ] {
        let (s, v) = call(
            &st,
            post(&format!("/v1/pick?target={bad}"), "image/png", demo_png()),
        )
        .await;
        assert_eq!(
            (s.as_u16(), v["error"]["code"].as_str()),
            (400, Some("BAD_ARGUMENT")),
            "{bad}: {v}"
        );
    }
    let (s, v) = call(&st, post("/v1/pick?target=tag:5", "image/png", demo_png())).await;
    assert_eq!(s, StatusCode::OK, "{v}");
    assert_eq!(
        (v["target"]["tag_id"].as_u64(), v["target"]["name"].as_str()),
        (Some(5), Some("plate"))
    );
}

/// A 1280×720 PNG from a pixel function (generated, not stored).
fn png_of(f: impl Fn(usize, usize) -> u8) -> Vec<u8> {
    adversarial::png(1280, 720, f)
}

#[tokio::test]
async fn texture_and_noise_frames_are_refused_before_the_expensive_work() {
    // A one-pixel checkerboard (1.7 KB as PNG) once cost 30 s of worker time: one blob with a hole per
    // dark pixel. Noise cost 1–10 s. Both are refused as texture (422 UNANALYSABLE_IMAGE) on every
    // image route; a sieve (a blob with a thousand holes in a plain frame) is analysed within the
    // budget, its holes counted but not traced, and recognised as nothing.
    let st = state();
    let mut seed = 12345u64;
    let mut noise = move || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (seed >> 56) as u8
    };
    let noise_px: Vec<u8> = (0..1280 * 720).map(|_| noise()).collect();
    let frames = [
        (
            "checkerboard",
            png_of(|x, y| if (x + y) % 2 == 0 { 230 } else { 30 }),
        ),
        ("noise", png_of(|x, y| noise_px[y * 1280 + x])),
    ];
    for (name, png) in &frames {
        for route in ["/v1/pick", "/v1/locate", "/v1/analyze"] {
            let (s, v) = call(&st, post(route, "image/png", png.clone())).await;
            assert_eq!(
                (s.as_u16(), v["error"]["code"].as_str()),
                (422, Some("UNANALYSABLE_IMAGE")),
                "{name} {route}: {v}"
            );
        }
    }
    let sieve = png_of(|x, y| {
        let inside = (200..1000).contains(&x) && (100..600).contains(&y);
        // 6×6 px holes: larger than `vision.min_hole_area_px`, so they count.
        let hole = (8..14).contains(&(x % 20)) && (8..14).contains(&(y % 20));
        if inside && !hole {
            230
        } else {
            30
        }
    });
    let (s, v) = call(&st, post("/v1/analyze", "image/png", sieve.clone())).await;
    assert_eq!(s, StatusCode::OK, "{v}");
    assert_eq!(v["blobs"][0]["holes"], 1000);
    assert!(v["parts"][0]["recognition"]["part"].is_null(), "{v}");
    let (s, v) = call(&st, post("/v1/pick", "image/png", sieve)).await;
    assert_eq!(
        (s.as_u16(), v["error"]["code"].as_str()),
        (422, Some("NO_TARGET")),
        "{v}"
    );
    // The demo image is far below every limit.
    let (s, _) = call(&st, post("/v1/pick", "image/png", demo_png())).await;
    assert_eq!(s, StatusCode::OK);
}

#[tokio::test]
async fn hand_eye_sample_sets_are_bounded() {
    // The solvers use every pair of motions (5,000 samples once pinned a worker for 17 CPU-minutes):
    // more than hand_eye::MAX_SAMPLES is refused before any work, as are kilometre translations.
    let st = state();
    let sample = |x: f64| {
        serde_json::json!({
            "base_from_flange": [[1.0, 0.0, 0.0, x], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.4], [0.0, 0.0, 0.0, 1.0]],
            "camera_from_target": [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.4], [0.0, 0.0, 0.0, 1.0]]
        })
    };
    let n = workcell::calibrate::hand_eye::MAX_SAMPLES + 1;
    let many: Vec<Value> = (0..n).map(|k| sample(0.3 + 1e-3 * k as f64)).collect();
    let body = serde_json::json!({"mode": "eye-in-hand", "samples": many}).to_string();
    let (s, v) = call(&st, post("/v1/calibrate/hand-eye", "application/json", body)).await;
    assert_eq!(
        (s.as_u16(), v["error"]["code"].as_str()),
        (400, Some("BAD_INPUT")),
        "{v}"
    );
    assert!(v["error"]["message"]
        .as_str()
        .unwrap()
        .contains(&format!("at most {}", n - 1)));
    let far: Vec<Value> = [0.3, 0.4, 1e200, 0.5].iter().map(|&x| sample(x)).collect();
    let body = serde_json::json!({"mode": "eye-in-hand", "samples": far}).to_string();
    let (s, v) = call(&st, post("/v1/calibrate/hand-eye", "application/json", body)).await;
    assert_eq!(
        (s.as_u16(), v["error"]["code"].as_str()),
        (400, Some("BAD_INPUT")),
        "{v}"
    );
}

#[tokio::test]
async fn requests_are_parsed_exactly() {
    let st = state();
    let code = |v: &Value| v["error"]["code"].as_str().map(str::to_string);
    // Bodies are JSON objects with known fields only.
    let grip = r#"{"width_m": 0.03, "mass_kg": 0.5, "fragility": 0.1, "confidence": 0.9}"#;
    let (s, _) = call(&st, post("/v1/gripper", "application/json", grip)).await;
    assert_eq!(s, StatusCode::OK);
    for bad in [
        r#"[0.03, 0.5, 0.1, 0.9]"#,
        r#"{"width_m": 0.03, "mass_kg": 0.5, "fragility": 0.1, "confidence": 0.9, "colour": "red"}"#,
    ] {
        let (s, v) = call(&st, post("/v1/gripper", "application/json", bad)).await;
        assert_eq!(
            (s.as_u16(), code(&v).as_deref()),
            (400, Some("BAD_JSON")),
            "{bad}: {v}"
        );
    }
    let (s, v) = call(
        &st,
        post("/v1/fk", "application/json", "[[10, 20, 30, 40, 50, 60], null]"),
    )
    .await;
    assert_eq!((s.as_u16(), code(&v).as_deref()), (400, Some("BAD_JSON")), "{v}");
    // Current joints outside the robot's limits are refused with the joint named (a unit mistake,
    // not a state the robot can be in); |q| of 1e308 likewise.
    for q in ["0,0,0,0,30,1e308", "0,0,0,0,200,0"] {
        let (s, v) = call(
            &st,
            post(&format!("/v1/pick?current_deg={q}"), "image/png", demo_png()),
        )
        .await;
        assert_eq!(
            (s.as_u16(), code(&v).as_deref()),
            (400, Some("BAD_JOINTS")),
            "{q}: {v}"
        );
        assert!(v["error"]["message"].as_str().unwrap().contains("joint "), "{v}");
    }
    // A multipart request part and a query that disagree, and parts given twice.
    let part = br#"{"target": "washer"}"#.to_vec();
    let (ct, body) = multipart(&[
        ("image", Some("a.png"), "image/png", demo_png()),
        ("request", None, "application/json", part.clone()),
    ]);
    let (s, v) = call(&st, post("/v1/pick?target=bracket", &ct, body.clone())).await;
    assert_eq!(
        (s.as_u16(), code(&v).as_deref()),
        (400, Some("BAD_ARGUMENT")),
        "{v}"
    );
    let (s, v) = call(&st, post("/v1/pick?target=washer", &ct, body.clone())).await;
    assert_eq!(
        (s, v["target"]["name"].as_str()),
        (StatusCode::OK, Some("washer")),
        "{v}"
    );
    let (s, v) = call(&st, post("/v1/pick", &ct, body)).await;
    assert_eq!(
        (s, v["target"]["name"].as_str()),
        (StatusCode::OK, Some("washer")),
        "{v}"
    );
    let (ct, body) = multipart(&[
        ("image", Some("a.png"), "image/png", demo_png()),
        ("image", Some("b.png"), "image/png", demo_png()),
    ]);
    let (s, v) = call(&st, post("/v1/pick", &ct, body)).await;
    assert_eq!(
        (s.as_u16(), code(&v).as_deref()),
        (400, Some("BAD_ARGUMENT")),
        "{v}"
    );
    // Answers name files relative to the cell, never absolutely.
    let (_, v) = call(&st, Request::get("/readyz").body(Body::empty()).unwrap()).await;
    assert_eq!(v["cell"], "demo.toml");
    assert!(v["warnings"].as_array().unwrap().is_empty());
    let (_, v) = call(&st, Request::get("/v1/cell").body(Body::empty()).unwrap()).await;
    assert!(!v.to_string().contains(env!("CARGO_MANIFEST_DIR")), "{v}");
    assert_eq!(v["files"][1]["file"], "../cameras/demo_1280x720.yaml");
}

#[tokio::test]
async fn a_form_that_ends_early_is_a_bad_request_not_too_large() {
    let st = state();
    let (ct, body) = multipart(&[("image", Some("a.png"), "image/png", demo_png())]);
    // Cut before the closing boundary.
    let cut = body[..body.len() - 40].to_vec();
    let (s, v) = call(&st, post("/v1/pick", &ct, cut)).await;
    assert_eq!(
        (s.as_u16(), v["error"]["code"].as_str()),
        (400, Some("BAD_ARGUMENT")),
        "{v}"
    );
    // Over the body limit is still 413.
    let small = state_with(Settings {
        body_limit_bytes: 1000,
        ..Settings::default()
    });
    let (s, v) = call(&small, post("/v1/pick", &ct, body)).await;
    assert_eq!(
        (s.as_u16(), v["error"]["code"].as_str()),
        (413, Some("BODY_TOO_LARGE")),
        "{v}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn slow_clients_are_dropped_and_connections_are_capped() {
    // On a real listener: clients that never finish their headers lose their connection after
    // `header_read_timeout`; a connection beyond `max_connections` closes the longest-idle one (a
    // half head is idle) instead of being shut out, and capacity is back afterwards (50 slow-header
    // connections once held the service for 75 s; 256 reopened ones once kept 29 of 30 requests out).
    use std::time::Duration;
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    use tokio::net::TcpStream;
    let st = state_with(Settings {
        max_connections: 2,
        header_read_timeout: Duration::from_millis(500),
        access_log: false,
        ..Settings::default()
    });
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    tokio::spawn(workcell::http::serve(listener, st));
    async fn read_all(s: &mut TcpStream) -> String {
        let mut b = Vec::new();
        match tokio::time::timeout(Duration::from_secs(5), s.read_to_end(&mut b)).await {
            Ok(_) => String::from_utf8_lossy(&b).into_owned(),
            Err(_) => panic!("the server kept the connection open"),
        }
    }
    let mut slow = Vec::new();
    for _ in 0..2 {
        let mut s = TcpStream::connect(addr).await.unwrap();
        s.write_all(b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\n")
            .await
            .unwrap();
        slow.push(s);
    }
    tokio::time::sleep(Duration::from_millis(100)).await;
    // A third connection closes the one idle the longest (the first half head) and is served.
    let mut third = TcpStream::connect(addr).await.unwrap();
    let _ = third
        .write_all(b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n")
        .await;
    let answer = read_all(&mut third).await;
    assert!(answer.starts_with("HTTP/1.1 200 OK"), "{answer}");
    for mut s in slow {
        assert!(!read_all(&mut s).await.contains("200 OK"));
    }
    let mut s = TcpStream::connect(addr).await.unwrap();
    s.write_all(b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n")
        .await
        .unwrap();
    let answer = read_all(&mut s).await;
    assert!(
        answer.starts_with("HTTP/1.1 200 OK") && answer.contains("\"status\":\"ok\""),
        "{answer}"
    );
}

#[tokio::test]
async fn damaged_images_are_refused_or_analysed_without_a_plan_and_trailing_bytes_pass() {
    let st = state();
    let img = workcell::vision::decode_grey(&demo_png()).unwrap();
    let jpg = workcell::vision::encode_jpeg(&img, 92).unwrap();
    let (s, v) = call(&st, post("/v1/pick", "image/jpeg", jpg.clone())).await;
    assert_eq!((s, v["status"].as_str()), (StatusCode::OK, Some("OK")), "{v}");
    // Cut to 70 % with an end marker appended (the decoder would paint the rest grey).
    let cut = [&jpg[..jpg.len() * 7 / 10], &[0xFF, 0xD9]].concat();
    for route in ["/v1/pick", "/v1/locate", "/v1/analyze"] {
        let (s, v) = call(&st, post(route, "image/jpeg", cut.clone())).await;
        assert_eq!(
            (s, v["error"]["code"].as_str()),
            (StatusCode::BAD_REQUEST, Some("TRUNCATED_IMAGE")),
            "{route}"
        );
    }
    // A complete image with bytes after its end: answered, with a note (PNG and JPEG).
    let png_tail = [demo_png().as_slice(), &[7u8; 500]].concat();
    let (s, v) = call(&st, post("/v1/pick", "image/png", png_tail)).await;
    assert_eq!((s, v["status"].as_str()), (StatusCode::OK, Some("OK")), "{v}");
    assert_eq!(
        v["warnings"][0],
        "500 bytes after the end of the image data ignored"
    );
    let jpg_tail = [jpg.as_slice(), &[7u8; 80]].concat();
    let (s, v) = call(&st, post("/v1/locate", "image/jpeg", jpg_tail)).await;
    assert_eq!(s, StatusCode::OK, "{v}");
    assert_eq!(
        v["warnings"][0],
        "80 bytes after the end of the image data ignored"
    );
    // `vision.damaged_images = "warn"`: analysed with the damage named, and no motion planned.
    let mut cell = Cell::load(&root().join("calibration/cells/demo.toml")).unwrap();
    cell.vision.damaged_images = workcell::vision::image::DamagedImages::Warn;
    let warn = AppState::new(cell, Settings::default()).unwrap();
    let (s, v) = call(&warn, post("/v1/pick", "image/jpeg", cut.clone())).await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{v}");
    assert_eq!(v["error"]["code"], "DAMAGED_IMAGE");
    let d = &v["error"]["details"];
    assert!(d["grasp"].is_null() && d["pregrasp"].is_null(), "{d}");
    assert!(
        d["warnings"][0]
            .as_str()
            .unwrap()
            .starts_with("damaged image: JPEG data ends before"),
        "{d}"
    );
    let (s, v) = call(&warn, post("/v1/analyze", "image/jpeg", cut)).await;
    assert_eq!(s, StatusCode::OK, "{v}");
    assert!(
        v["warnings"][0].as_str().unwrap().starts_with("damaged image"),
        "{v}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_timed_out_job_gives_its_worker_back() {
    // One worker, a 1 s limit, and a calibration of 200 views (several seconds of board detection):
    // the client gets 504, and the job stops at its next view instead of holding the only worker,
    // so a pick sent right after is answered (it would wait out the whole calibration otherwise).
    let st = state_with(Settings {
        timeout: std::time::Duration::from_secs(1),
        workers: 1,
        ..Settings::default()
    });
    let dir = root().join("images/reference/opencv_chessboard");
    let views: Vec<Vec<u8>> = [1, 2, 3, 4, 5, 6, 7, 8, 9, 11, 12, 13, 14]
        .iter()
        .map(|k| std::fs::read(dir.join(format!("left{k:02}.jpg"))).unwrap())
        .collect();
    let mut parts = vec![(
        "request",
        None,
        "application/json",
        br#"{"board": "chessboard", "size": [9, 6], "square_m": 0.025}"#.to_vec(),
    )];
    for k in 0..200 {
        parts.push((
            "image",
            Some("v.jpg"),
            "image/jpeg",
            views[k % views.len()].clone(),
        ));
    }
    let (ct, body) = multipart(&parts);
    let t = std::time::Instant::now();
    let (s, v) = call(&st, post("/v1/calibrate/camera", &ct, body)).await;
    assert_eq!(
        (s, v["error"]["code"].as_str()),
        (StatusCode::GATEWAY_TIMEOUT, Some("TIMEOUT")),
        "{v}"
    );
    let (s, v) = call(&st, post("/v1/pick", "image/png", demo_png())).await;
    assert_eq!((s, v["status"].as_str()), (StatusCode::OK, Some("OK")), "{v}");
    eprintln!("calibration 504 then pick 200 after {:?}", t.elapsed());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bodies_are_bounded_in_idle_time_memory_and_framing() {
    // On a real listener: a body that stops arriving (fixed length or chunked without its end) is
    // abandoned after `body_idle_timeout` with 408; bodies in flight share one byte budget (503 at
    // once when a declared length does not fit, the budget back when the request is done); a bad
    // chunk is 400 and a chunked body over the limit 413 — every one in the JSON error shape.
    use std::time::Duration;
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    use tokio::net::TcpStream;
    let st = state_with(Settings {
        body_idle_timeout: Duration::from_millis(300),
        // One client may hold half of it: the 2 MB body below fits.
        max_inflight_body_bytes: 5 << 20,
        body_limit_bytes: 2 << 20,
        access_log: false,
        ..Settings::default()
    });
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    tokio::spawn(workcell::http::serve(listener, st));
    async fn answer(s: &mut TcpStream) -> (u16, Value) {
        let mut b = Vec::new();
        let mut buf = [0u8; 4096];
        // Read until the JSON body is complete (the connection may stay open).
        loop {
            let n = match tokio::time::timeout(Duration::from_secs(5), s.read(&mut buf)).await {
                Ok(Ok(n)) => n,
                Ok(Err(_)) => 0,
                Err(_) => panic!("no answer: {}", String::from_utf8_lossy(&b)),
            };
            b.extend_from_slice(&buf[..n]);
            let text = String::from_utf8_lossy(&b).into_owned();
            if let Some((head, body)) = text.split_once("\r\n\r\n") {
                let len: usize = head
                    .lines()
                    .find_map(|l| {
                        l.to_ascii_lowercase()
                            .strip_prefix("content-length:")
                            .map(|v| v.trim().parse().unwrap())
                    })
                    .unwrap_or(0);
                if body.len() >= len || n == 0 {
                    let status = head[9..12].parse().unwrap();
                    return (
                        status,
                        serde_json::from_str(&body[..len.min(body.len())]).unwrap_or(Value::Null),
                    );
                }
            }
            assert!(n > 0, "connection closed without an answer: {text}");
        }
    }
    let code = |v: &Value| v["error"]["code"].as_str().unwrap_or("").to_string();
    // One request on a new connection, written at once, and its answer.
    let exchange = |bytes: &'static [u8]| async move {
        let mut s = TcpStream::connect(addr).await.unwrap();
        s.write_all(bytes).await.unwrap();
        answer(&mut s).await
    };
    // 1. A declared body that stops after 10 bytes.
    let (status, v) = exchange(b"POST /v1/pick HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: image/png\r\nContent-Length: 100000\r\n\r\n0123456789").await;
    assert_eq!((status, code(&v).as_str()), (408, "BODY_TIMEOUT"), "{v}");
    // 2. A chunked body that never ends.
    let (status, v) = exchange(b"POST /v1/fk HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\nTransfer-Encoding: chunked\r\n\r\n5\r\n{\"joi\r\n").await;
    assert_eq!((status, code(&v).as_str()), (408, "BODY_TIMEOUT"), "{v}");
    // 3. A bad chunk size: the client's framing error, 400.
    let (status, v) = exchange(b"POST /v1/fk HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\nTransfer-Encoding: chunked\r\n\r\nzz\r\nabc\r\n0\r\n\r\n").await;
    assert_eq!((status, code(&v).as_str()), (400, "BAD_ARGUMENT"), "{v}");
    // 4. A chunked body over the 2 MiB limit: 413.
    let mut s = TcpStream::connect(addr).await.unwrap();
    s.write_all(
        b"POST /v1/pick HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: image/png\r\nTransfer-Encoding: chunked\r\n\r\n",
    )
    .await
    .unwrap();
    let chunk = [
        format!("{:x}\r\n", 1 << 20).into_bytes(),
        vec![b'a'; 1 << 20],
        b"\r\n".to_vec(),
    ]
    .concat();
    for _ in 0..3 {
        if s.write_all(&chunk).await.is_err() {
            break;
        }
    }
    let (status, v) = answer(&mut s).await;
    assert_eq!((status, code(&v).as_str()), (413, "BODY_TOO_LARGE"), "{v}");
    // 5. The in-flight budget (5 MiB) is taken by bytes received, not declared: an unfinished
    // upload that declares 2 MB and has sent 4 bytes holds 4 bytes (issue 33: eight such held
    // 256 MiB), so a whole 2 MB body still fits the budget; the held one is abandoned when idle.
    let mut held = TcpStream::connect(addr).await.unwrap();
    held.write_all(b"POST /v1/pick HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: image/png\r\nContent-Length: 2000000\r\n\r\n\x89PNG")
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(100)).await;
    let mut s = TcpStream::connect(addr).await.unwrap();
    let mut big = b"POST /v1/pick HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: image/png\r\nContent-Length: 2000000\r\n\r\n".to_vec();
    big.extend(std::iter::repeat_n(0u8, 2_000_000));
    s.write_all(&big).await.unwrap();
    let (status, v) = answer(&mut s).await;
    assert_eq!(
        (status, code(&v).as_str()),
        (415, "UNSUPPORTED_IMAGE"),
        "read whole, then judged: {v}"
    );
    let (status, v) = answer(&mut held).await;
    assert_eq!((status, code(&v).as_str()), (408, "BODY_TIMEOUT"), "{v}");
    let png = demo_png();
    let mut s = TcpStream::connect(addr).await.unwrap();
    s.write_all(
        format!(
            "POST /v1/pick HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: image/png\r\nContent-Length: {}\r\n\r\n",
            png.len()
        )
        .as_bytes(),
    )
    .await
    .unwrap();
    s.write_all(&png).await.unwrap();
    let (status, v) = answer(&mut s).await;
    assert_eq!((status, v["status"].as_str()), (200, Some("OK")), "{v}");
    let mut s = TcpStream::connect(addr).await.unwrap();
    s.write_all(b"GET /metrics HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n")
        .await
        .unwrap();
    let mut text = String::new();
    tokio::time::timeout(Duration::from_secs(5), s.read_to_string(&mut text))
        .await
        .unwrap()
        .unwrap();
    assert!(text.contains("workcell_inflight_body_bytes 0\n"), "{text}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn requests_hyper_cannot_parse_get_the_json_error_shape() {
    // hyper answers these itself, before any handler; the connection layer gives them the shape.
    // (hyper checks its 256 KiB head buffer between reads, so a head up to about twice that can
    // still be read whole: the oversized one here is 2 MB.)
    use std::time::Duration;
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let st = state_with(Settings {
        access_log: false,
        ..Settings::default()
    });
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    tokio::spawn(workcell::http::serve(listener, st));
    let long_uri = format!(
        "GET /healthz?{} HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n",
        "a".repeat(70_000)
    );
    let big_header = format!(
        "GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Big: {}\r\n\r\n",
        "b".repeat(2_000_000)
    );
    let many_headers = format!(
        "GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\n{}\r\n",
        (0..150).map(|k| format!("X-H{k}: v\r\n")).collect::<String>()
    );
    let cases: Vec<(Vec<u8>, u16, &str)> = vec![
        (b"GARBAGE\r\n\r\n".to_vec(), 400, "MALFORMED_REQUEST"),
        (
            b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\nBad Header\r\n\r\n".to_vec(),
            400,
            "MALFORMED_REQUEST",
        ),
        (long_uri.into_bytes(), 414, "URI_TOO_LONG"),
        (big_header.into_bytes(), 431, "HEADERS_TOO_LARGE"),
        (many_headers.into_bytes(), 431, "HEADERS_TOO_LARGE"),
    ];
    for (req, status, code) in cases {
        let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
        let _ = s.write_all(&req).await;
        let mut b = Vec::new();
        tokio::time::timeout(Duration::from_secs(5), s.read_to_end(&mut b))
            .await
            .unwrap_or_else(|_| panic!("{code}: not answered and closed"))
            .ok();
        let text = String::from_utf8_lossy(&b).into_owned();
        let (head, body) = text.split_once("\r\n\r\n").unwrap_or((&text, ""));
        assert!(head.starts_with(&format!("HTTP/1.1 {status} ")), "{code}: {text}");
        let v: Value = serde_json::from_str(body).unwrap_or_else(|e| panic!("{code}: {e}: {text}"));
        assert_eq!(v["error"]["code"], code, "{text}");
        assert!(
            head.to_ascii_lowercase()
                .contains("content-type: application/json"),
            "{head}"
        );
    }
    // A well-formed request on a fresh connection is unaffected.
    let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
    s.write_all(b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n")
        .await
        .unwrap();
    let mut text = String::new();
    s.read_to_string(&mut text).await.unwrap();
    assert!(
        text.starts_with("HTTP/1.1 200 OK") && text.contains("\"ok\""),
        "{text}"
    );
}

#[tokio::test]
async fn a_tag_id_seen_twice_is_named_in_the_warnings() {
    // The demo scene's tag, copied (with its white border) to an empty corner of the table.
    let st = state();
    let mut img = workcell::vision::decode_grey(&demo_png()).unwrap();
    let (s, v) = call(&st, post("/v1/locate", "image/png", demo_png())).await;
    assert_eq!(s, StatusCode::OK, "{v}");
    assert_eq!(v["tags"].as_array().unwrap().len(), 1, "{v}");
    let id = v["tags"][0]["id"].as_u64().unwrap();
    let corners: Vec<[f64; 2]> = serde_json::from_value(v["tags"][0]["corners_px"].clone()).unwrap();
    let (x0, x1) = (
        corners.iter().map(|c| c[0]).fold(f64::MAX, f64::min),
        corners.iter().map(|c| c[0]).fold(0.0, f64::max),
    );
    let (y0, y1) = (
        corners.iter().map(|c| c[1]).fold(f64::MAX, f64::min),
        corners.iter().map(|c| c[1]).fold(0.0, f64::max),
    );
    let m = 0.4 * (x1 - x0);
    let (bx, by, bw, bh) = (
        (x0 - m) as usize,
        (y0 - m) as usize,
        (x1 - x0 + 2.0 * m) as usize,
        (y1 - y0 + 2.0 * m) as usize,
    );
    // Paste it at the far side of the image, away from the original.
    let dx = if bx > img.width / 2 {
        20
    } else {
        img.width - bw - 20
    };
    let dy = if by > img.height / 2 {
        20
    } else {
        img.height - bh - 20
    };
    let src = img.clone();
    for r in 0..bh {
        for c in 0..bw {
            img.set(dx + c, dy + r, src.get(bx + c, by + r));
        }
    }
    let png = workcell::vision::encode_png(&img).unwrap();
    let (s, v) = call(&st, post("/v1/locate", "image/png", png)).await;
    assert_eq!(s, StatusCode::OK, "{v}");
    assert_eq!(v["tags"].as_array().unwrap().len(), 2, "{v}");
    let w: Vec<&str> = v["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(Value::as_str)
        .collect();
    assert!(
        w.iter().any(|w| w.starts_with(&format!("tag {id} seen 2 times"))),
        "{w:?}"
    );
}

fn case_request(c: &adversarial::Case) -> Request<Body> {
    let mut b = Request::builder().method(c.method).uri(&c.uri);
    if !c.content_type.is_empty() {
        b = b.header("content-type", &c.content_type);
    }
    for (k, v) in &c.headers {
        b = b.header(*k, v);
    }
    b.body(Body::from(c.body.clone())).unwrap()
}

fn median_ms(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_adversarial_corpus_gets_its_codes_while_picks_keep_answering() {
    // Every case of issue 12 (tests/support/adversarial.rs, generated by code) is replayed while a
    // client sends well-formed picks; every case must get its status and code and every pick 200.
    // The latency ratio is printed, not asserted (a timing; `make bench` measures it: README).
    let st = state_with(Settings {
        workers: 2,
        access_log: false,
        ..Settings::default()
    });
    let pick = || post("/v1/pick", "image/png", demo_png());
    let mut alone = Vec::new();
    for _ in 0..8 {
        let t = std::time::Instant::now();
        let (s, _) = call(&st, pick()).await;
        assert_eq!(s, StatusCode::OK);
        alone.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let picker = {
        let (st, stop) = (st.clone(), stop.clone());
        tokio::spawn(async move {
            let mut out = Vec::new();
            while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                let t = std::time::Instant::now();
                let (s, v) = call(&st, post("/v1/pick", "image/png", demo_png())).await;
                out.push((
                    s,
                    v["status"].as_str().map(str::to_string),
                    t.elapsed().as_secs_f64() * 1e3,
                ));
            }
            out
        })
    };
    let cases = adversarial::cases(&root());
    assert!(cases.len() >= 40, "{} cases", cases.len());
    for c in &cases {
        let (s, v) = call(&st, case_request(c)).await;
        assert_eq!(s.as_u16(), c.status, "{}: {v}", c.name);
        assert_eq!(v["error"]["code"].as_str(), c.code, "{}: {v}", c.name);
        if c.code.is_some() {
            assert!(
                v["error"]["message"].is_string() && v["error"]["numeric_code"].is_u64(),
                "{}: {v}",
                c.name
            );
        }
    }
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let picks = picker.await.unwrap();
    assert!(!picks.is_empty());
    for (s, status, _) in &picks {
        assert_eq!((*s, status.as_deref()), (StatusCode::OK, Some("OK")));
    }
    let during: Vec<f64> = picks.iter().map(|p| p.2).collect();
    eprintln!(
        "{} cases; pick p50 alone {:.1} ms, during the corpus {:.1} ms over {} picks (ratio {:.2})",
        cases.len(),
        median_ms(alone.clone()),
        median_ms(during.clone()),
        during.len(),
        median_ms(during) / median_ms(alone)
    );
    // Ten pathological frames at once (more than the two workers) and a pick: the frames are each
    // refused in milliseconds, so the pick is answered within the time limit.
    let mut hs = Vec::new();
    for k in 0..10 {
        let st = st.clone();
        let body = if k % 2 == 0 {
            adversarial::checkerboard()
        } else {
            adversarial::noise()
        };
        hs.push(tokio::spawn(async move {
            call(&st, post("/v1/pick", "image/png", body)).await
        }));
    }
    let (s, v) = call(&st, pick()).await;
    assert_eq!((s, v["status"].as_str()), (StatusCode::OK, Some("OK")), "{v}");
    for h in hs {
        let (s, v) = h.await.unwrap();
        assert_eq!(
            (s.as_u16(), v["error"]["code"].as_str()),
            (422, Some("UNANALYSABLE_IMAGE")),
            "{v}"
        );
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn reload_puts_new_files_in_effect_and_keeps_the_cell_when_one_is_broken() {
    // A private copy of the calibration folder (the calibration test has its own).
    let dir = scratch_copy("reload");
    let st = AppState::new(
        Cell::load(&dir.join("cells/demo.toml")).unwrap(),
        Settings::default(),
    )
    .unwrap();
    let get = |u: &str| Request::get(u).body(Body::empty()).unwrap();
    let reload = || Request::post("/v1/cell/reload").body(Body::empty()).unwrap();
    let fx = |v: &Value| v["camera"]["fx_px"].as_f64().unwrap();
    let (_, before) = call(&st, get("/v1/cell")).await;
    // Nothing changed: reloaded, nothing listed.
    let (s, v) = call(&st, reload()).await;
    assert_eq!(s, StatusCode::OK, "{v}");
    assert_eq!(v["changed"], serde_json::json!([]));
    // A new camera file: in effect for the next request, and named as changed.
    let camera = dir.join("cameras/demo_1280x720.yaml");
    let original = std::fs::read_to_string(&camera).unwrap();
    let mut cam = workcell::geometry::camera::CameraModel::load_yaml(&camera).unwrap();
    cam.fx_px += 7.0;
    std::fs::write(&camera, cam.to_yaml()).unwrap();
    let (s, v) = call(&st, reload()).await;
    assert_eq!(s, StatusCode::OK, "{v}");
    assert_eq!(v["changed"], serde_json::json!(["../cameras/demo_1280x720.yaml"]));
    let (_, now) = call(&st, get("/v1/cell")).await;
    assert_eq!(fx(&now), fx(&before) + 7.0);
    // A broken camera file: refused with the file and key named (no absolute path), the cell in
    // effect stays and keeps answering picks.
    std::fs::write(&camera, &original[..original.len() / 3]).unwrap();
    let (s, v) = call(&st, reload()).await;
    assert_eq!(
        (s.as_u16(), v["error"]["code"].as_str()),
        (400, Some("BAD_CONFIG")),
        "{v}"
    );
    let msg = v["error"]["message"].as_str().unwrap();
    assert!(
        msg.contains("demo_1280x720.yaml") && !msg.contains(&*dir.display().to_string()),
        "{msg}"
    );
    let (_, still) = call(&st, get("/v1/cell")).await;
    assert_eq!(fx(&still), fx(&before) + 7.0);
    let (s, v) = call(&st, post("/v1/pick", "image/png", demo_png())).await;
    assert_eq!((s, v["status"].as_str()), (StatusCode::OK, Some("OK")), "{v}");
    // Restored: back to the original.
    std::fs::write(&camera, &original).unwrap();
    let (s, _) = call(&st, reload()).await;
    assert_eq!(s, StatusCode::OK);
    let (_, back) = call(&st, get("/v1/cell")).await;
    assert_eq!(fx(&back), fx(&before));
    // `serve --watch-s`: a changed file is picked up without a request.
    let watcher = tokio::spawn(workcell::http::watch(
        st.clone(),
        std::time::Duration::from_millis(50),
    ));
    cam.fx_px += 3.0;
    std::fs::write(&camera, cam.to_yaml()).unwrap();
    let t = std::time::Instant::now();
    let mut seen = fx(&back);
    while seen == fx(&before) && t.elapsed() < std::time::Duration::from_secs(10) {
        tokio::time::sleep(std::time::Duration::from_millis(20)).await;
        seen = fx(&call(&st, get("/v1/cell")).await.1);
    }
    assert_eq!(seen, fx(&before) + 10.0);
    watcher.abort();
    let _ = std::fs::remove_dir_all(&dir);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn camera_sources_folder_and_push() {
    let st = state();
    let get = |u: &str| Request::get(u).body(Body::empty()).unwrap();
    let put = |u: &str, ct: &str, b: Vec<u8>| {
        Request::put(u)
            .header("content-type", ct)
            .body(Body::from(b))
            .unwrap()
    };
    // The demo cell's folder camera replays images/demo: its first frame arrives at once.
    let mut v = Value::Null;
    for _ in 0..50 {
        v = call(&st, get("/v1/cameras")).await.1;
        if v["cameras"][0]["frames_total"].as_u64() >= Some(1) {
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    }
    let cams = v["cameras"].as_array().unwrap();
    assert_eq!(cams.len(), 2, "{v}");
    assert_eq!(
        (cams[0]["id"].as_str(), cams[0]["source"].as_str()),
        (Some("demo"), Some("folder"))
    );
    assert_eq!(
        (cams[0]["connected"].as_bool(), cams[0]["last_error"].is_null()),
        (Some(true), true),
        "{v}"
    );
    assert_eq!(
        (cams[1]["id"].as_str(), cams[1]["source"].as_str()),
        (Some("station"), Some("push"))
    );
    assert_eq!(cams[1]["max_frame_age_ms"], 5000);
    // What the folder camera sees: its latest frame as PNG.
    let resp = router(st.clone())
        .oneshot(get("/v1/cameras/demo/frame"))
        .await
        .unwrap();
    assert_eq!(resp.status(), StatusCode::OK);
    assert_eq!(resp.headers()["content-type"], "image/png");
    assert!(
        resp.headers()["x-frame-seq"]
            .to_str()
            .unwrap()
            .parse::<u64>()
            .unwrap()
            >= 1
    );
    let png = axum::body::to_bytes(resp.into_body(), 64 << 20).await.unwrap();
    let img = workcell::vision::decode_grey(&png).unwrap();
    assert_eq!((img.width, img.height), (1280, 720));
    // The push camera: no frame yet, a refused non-image, a stored frame, then served.
    let code = |v: &Value| v["error"]["code"].as_str().map(str::to_string);
    let (s, v) = call(&st, get("/v1/cameras/station/frame")).await;
    assert_eq!((s.as_u16(), code(&v).as_deref()), (503, Some("NO_FRAME")), "{v}");
    let (s, v) = call(
        &st,
        put("/v1/cameras/station/frame", "image/png", b"not an image".to_vec()),
    )
    .await;
    // Refused before it reaches the camera (issue 33): the camera's own counters do not move.
    assert_eq!(
        (s.as_u16(), code(&v).as_deref()),
        (415, Some("UNSUPPORTED_IMAGE")),
        "{v}"
    );
    let (s, v) = call(&st, put("/v1/cameras/station/frame", "image/png", demo_png())).await;
    assert_eq!(s, StatusCode::OK, "{v}");
    assert_eq!(
        (v["seq"].as_u64(), v["width_px"].as_u64()),
        (Some(1), Some(1280)),
        "{v}"
    );
    let (s, _) = call(&st, get("/v1/cameras/station/frame")).await;
    assert_eq!(s, StatusCode::OK);
    let (_, v) = call(&st, get("/v1/cameras")).await;
    assert_eq!(
        (
            v["cameras"][1]["frames_total"].as_u64(),
            v["cameras"][1]["errors_total"].as_u64()
        ),
        (Some(1), Some(0)),
        "{v}"
    );
    // Frames go to push cameras only; unknown ids are 404.
    let (s, v) = call(&st, put("/v1/cameras/demo/frame", "image/png", demo_png())).await;
    assert_eq!(
        (s.as_u16(), code(&v).as_deref()),
        (400, Some("BAD_ARGUMENT")),
        "{v}"
    );
    let (s, v) = call(&st, get("/v1/cameras/nope/frame")).await;
    assert_eq!(
        (s.as_u16(), code(&v).as_deref()),
        (404, Some("UNKNOWN_CAMERA")),
        "{v}"
    );
    // Picks (and locate) on a camera's frame instead of a posted image; the frame is named in the
    // answer's headers.
    let empty = |u: &str| Request::post(u).body(Body::empty()).unwrap();
    let resp = router(st.clone())
        .oneshot(empty("/v1/pick?camera=demo"))
        .await
        .unwrap();
    assert_eq!(resp.status(), StatusCode::OK);
    assert_eq!(resp.headers()["x-frame-camera"], "demo");
    let resp = router(st.clone())
        .oneshot(empty("/v1/pick?camera=station&target=washer"))
        .await
        .unwrap();
    assert_eq!(
        (resp.status(), resp.headers()["x-frame-seq"].to_str().unwrap()),
        (StatusCode::OK, "1")
    );
    let body = axum::body::to_bytes(resp.into_body(), 64 << 20).await.unwrap();
    let v: Value = serde_json::from_slice(&body).unwrap();
    assert_eq!(v["target"]["name"], "washer", "{v}");
    let (s, v) = call(&st, empty("/v1/locate?camera=demo")).await;
    assert_eq!(s, StatusCode::OK, "{v}");
    let (s, v) = call(&st, post("/v1/pick?camera=demo", "image/png", demo_png())).await;
    assert_eq!(
        (s.as_u16(), code(&v).as_deref()),
        (400, Some("BAD_ARGUMENT")),
        "{v}"
    );
    let (s, v) = call(&st, empty("/v1/pick?camera=nope")).await;
    assert_eq!(
        (s.as_u16(), code(&v).as_deref()),
        (404, Some("UNKNOWN_CAMERA")),
        "{v}"
    );
    // Readiness and metrics carry the cameras.
    let (_, v) = call(&st, get("/readyz")).await;
    assert_eq!(v["cameras"][1]["connected"], true, "{v}");
    let (_, v) = call(&st, get("/metrics")).await;
    assert!(
        v.as_str()
            .unwrap()
            .contains("workcell_camera_frames_total{camera=\"station\"} 1"),
        "{v}"
    );
}

#[test]
fn camera_sources_go_stale_down_and_recover() {
    use workcell::cameras::Sources;
    use workcell::config::cameras::{CameraSource, SourceKind};
    let dir = std::env::temp_dir().join(format!("workcell_folder_cam_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let cams = [
        CameraSource {
            id: "push".into(),
            kind: SourceKind::Push,
            keep: 2,
            max_frame_age: Some(std::time::Duration::from_millis(50)),
        },
        CameraSource {
            id: "dir".into(),
            kind: SourceKind::Folder {
                path: dir.clone(),
                interval: std::time::Duration::from_millis(20),
                looping: true,
            },
            keep: 2,
            max_frame_age: None,
        },
    ];
    let sources = Sources::start(&cams);
    let push = sources.get("push").unwrap();
    assert_eq!(push.fresh().unwrap_err().code(), "NO_FRAME");
    for _ in 0..3 {
        push.push(demo_png()).unwrap();
    }
    let f = push.fresh().unwrap();
    assert_eq!(f.seq, 3);
    assert_eq!(push.status().frames_total, 3);
    std::thread::sleep(std::time::Duration::from_millis(80));
    assert_eq!(push.fresh().unwrap_err().code(), "STALE_FRAME");
    // Over HTTP: a pick on a stale frame is 503 STALE_FRAME, never an old answer.
    let mut cell = Cell::load(&root().join("calibration/cells/demo.toml")).unwrap();
    cell.cameras = vec![cams[0].clone()];
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let st = AppState::new(cell, Settings::default()).unwrap();
    st.cameras().get("push").unwrap().push(demo_png()).unwrap();
    std::thread::sleep(std::time::Duration::from_millis(80));
    let (s, v) = rt.block_on(call(
        &st,
        Request::post("/v1/pick?camera=push").body(Body::empty()).unwrap(),
    ));
    assert_eq!(
        (s.as_u16(), v["error"]["code"].as_str()),
        (503, Some("STALE_FRAME")),
        "{v}"
    );
    assert_eq!(v["error"]["numeric_code"], 63);
    // An empty folder is a camera that is down; it comes up when images appear.
    let folder = sources.get("dir").unwrap();
    std::thread::sleep(std::time::Duration::from_millis(50));
    let e = folder.fresh().unwrap_err();
    assert_eq!(e.code(), "CAMERA_DOWN", "{e}");
    assert!(e.to_string().contains("no images"), "{e}");
    std::fs::write(dir.join("b.png"), demo_png()).unwrap();
    std::fs::write(dir.join("a.png"), demo_png()).unwrap();
    let t = std::time::Instant::now();
    while folder.fresh().is_err() && t.elapsed() < std::time::Duration::from_secs(10) {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let f = folder.fresh().unwrap();
    assert!(
        f.name.as_deref() == Some("a.png") || f.name.as_deref() == Some("b.png"),
        "{:?}",
        f.name
    );
    drop(sources);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_push_camera_keeps_bounded_bytes() {
    use workcell::config::cameras::{CameraSource, SourceKind};
    // keep = 64 frames of 3 MB would be 192 MB: the store keeps at most KEPT_BYTES (64 MiB).
    let sources = workcell::cameras::Sources::start(&[CameraSource {
        id: "big".into(),
        kind: SourceKind::Push,
        keep: 64,
        max_frame_age: None,
    }]);
    let src = sources.get("big").unwrap();
    let mut frame = demo_png();
    frame.resize(3_000_000, 0);
    for _ in 0..64 {
        src.push(frame.clone()).unwrap();
    }
    let kept = workcell::cameras::KEPT_BYTES / 3_000_000;
    assert_eq!(src.status().frames_total, 64);
    assert_eq!(src.latest().unwrap().seq, 64);
    // What is kept: the newest frames that fit.
    let s = src.status();
    assert_eq!((s.frames_kept, s.bytes_kept), (kept, kept * 3_000_000), "{s:?}");
    assert!(s.bytes_kept <= workcell::cameras::KEPT_BYTES);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_recorded_service_replays_to_the_same_answers_and_stays_under_its_size() {
    use std::sync::atomic::AtomicBool;
    let dir = std::env::temp_dir().join(format!("workcell_api_record_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let st = state_with(Settings {
        record_dir: Some(dir.clone()),
        access_log: false,
        ..Settings::default()
    });
    let png = demo_png();
    for q in ["", "?target=tag:5", "?target=washer", "?target=tag:99"] {
        let (status, _) = call(&st, post(&format!("/v1/pick{q}"), "image/png", png.clone())).await;
        assert!(status == StatusCode::OK || status == StatusCode::UNPROCESSABLE_ENTITY);
    }
    let count = |d: &std::path::Path, ext: &str| {
        std::fs::read_dir(d)
            .unwrap()
            .filter(|e| e.as_ref().unwrap().path().extension().is_some_and(|x| x == ext))
            .count()
    };
    for _ in 0..100 {
        if count(&dir, "json") == 4 {
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    }
    assert_eq!((count(&dir, "png"), count(&dir, "json")), (4, 4));
    // Replayed by the batch runner: every answer the same (the refusal included).
    let set = workcell::api::batch::load_set(&dir, None).unwrap();
    let cell = Cell::load(&set.cell_file).unwrap();
    let stop = AtomicBool::new(false);
    let lines =
        workcell::api::batch::run(&cell, &set.items, &set.tolerances, 2, false, &stop, |_| {}).unwrap();
    assert_eq!(lines.len(), 4);
    for l in &lines {
        assert!(l.pass, "{l:?}");
    }
    assert_eq!(lines.iter().filter(|l| l.status == "UNKNOWN_TARGET").count(), 1);
    // A recorded answer that differs is reported.
    let side = set.items[0].sidecar.clone().unwrap();
    let mut v: Value = serde_json::from_str(&std::fs::read_to_string(&side).unwrap()).unwrap();
    v["recorded"]["joints_deg"][0] =
        serde_json::json!(v["recorded"]["joints_deg"][0].as_f64().unwrap() + 0.5);
    std::fs::write(&side, v.to_string()).unwrap();
    let lines =
        workcell::api::batch::run(&cell, &set.items, &set.tolerances, 1, false, &stop, |_| {}).unwrap();
    assert!(
        !lines[0].pass && lines[0].failures[0].starts_with("answer changed"),
        "{:?}",
        lines[0]
    );
    std::fs::remove_dir_all(&dir).ok();

    // Bounded: a folder of at most 600 kB keeps only the newest record of these 420 kB images.
    let small = std::env::temp_dir().join(format!("workcell_api_record_small_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&small);
    let st = state_with(Settings {
        record_dir: Some(small.clone()),
        record_max_bytes: 600_000,
        access_log: false,
        ..Settings::default()
    });
    for _ in 0..3 {
        call(&st, post("/v1/pick", "image/png", png.clone())).await;
    }
    tokio::time::sleep(std::time::Duration::from_millis(500)).await;
    assert_eq!(count(&small, "png"), 1);
    let (_, m) = call(&st, Request::get("/metrics").body(Body::empty()).unwrap()).await;
    assert!(
        m.as_str()
            .unwrap()
            .contains("workcell_record_total{result=\"written\"} 3"),
        "{m}"
    );
    std::fs::remove_dir_all(&small).ok();
}

/// Issue 22: every HTTP pick is journaled (the refusal too); the journal exported as a batch set
/// replays to the journaled answers; a journal at its size limit (a 1 MiB quota for 424 kB images)
/// fails its writes as on a full disk — a warning in `/readyz` and a metric — and the picks go on.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn http_picks_are_journaled_exported_and_replayed_and_a_full_journal_only_warns() {
    use std::sync::atomic::{AtomicBool, Ordering};
    let dir = std::env::temp_dir().join(format!("workcell_api_journal_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let journal = dir.join("journal.sqlite");
    let st = state_with(Settings {
        record_dir: Some(dir.join("rec")),
        journal: Some(journal.clone()),
        access_log: false,
        ..Settings::default()
    });
    let png = demo_png();
    for q in ["", "?target=tag:5", "?target=washer", "?target=tag:99"] {
        let (status, _) = call(&st, post(&format!("/v1/pick{q}"), "image/png", png.clone())).await;
        assert!(status == StatusCode::OK || status == StatusCode::UNPROCESSABLE_ENTITY);
    }
    let j = st.journal().unwrap().clone();
    for _ in 0..100 {
        if j.health.written.load(Ordering::Relaxed) == 4 {
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    }
    let (s, v) = call(
        &st,
        Request::get("/v1/journal?route=pick&limit=10")
            .body(Body::empty())
            .unwrap(),
    )
    .await;
    assert_eq!(s, StatusCode::OK, "{v}");
    assert_eq!(v["count"], 4, "{v}");
    let rows = v["rows"].as_array().unwrap();
    let statuses: Vec<&str> = rows.iter().map(|r| r["status"].as_str().unwrap()).collect();
    assert_eq!(statuses, ["OK", "OK", "OK", "UNKNOWN_TARGET"]);
    assert_eq!(rows[1]["request"]["target"], "tag:5");
    assert!(rows
        .iter()
        .all(|r| r["has_image"] == true && r["answer"]["config_hash"] == r["config_hash"]));
    assert_eq!(rows[0]["image_hash"], workcell::journal::image_hash(&png));
    let (_, v) = call(
        &st,
        Request::get("/v1/journal?status=UNKNOWN_TARGET")
            .body(Body::empty())
            .unwrap(),
    )
    .await;
    assert_eq!(v["count"], 1);
    // Export → batch: every replayed answer is the journaled one.
    let set_dir = dir.join("set");
    let cell_file = root().join("calibration/cells/demo.toml");
    let q = workcell::journal::Query::default();
    let e = workcell::api::export_journal(&journal, &q, &set_dir, &cell_file).unwrap();
    assert_eq!((e.rows, e.exported, e.without_image), (4, 4, 0));
    let set = workcell::api::batch::load_set(&set_dir, None).unwrap();
    let cell = Cell::load(&set.cell_file).unwrap();
    let lines = workcell::api::batch::run(
        &cell,
        &set.items,
        &set.tolerances,
        2,
        false,
        &AtomicBool::new(false),
        |_| {},
    )
    .unwrap();
    assert_eq!(lines.len(), 4);
    assert!(lines.iter().all(|l| l.pass), "{lines:?}");
    assert_eq!(lines.iter().filter(|l| l.status == "UNKNOWN_TARGET").count(), 1);

    // A full journal: writes fail, picks do not.
    let full = state_with(Settings {
        record_dir: Some(dir.join("rec_full")),
        journal: Some(dir.join("full.sqlite")),
        journal_retention: workcell::journal::Retention {
            max_mib: 1,
            ..Default::default()
        },
        access_log: false,
        ..Settings::default()
    });
    for _ in 0..4 {
        let (status, _) = call(&full, post("/v1/pick", "image/png", png.clone())).await;
        assert_eq!(status, StatusCode::OK);
    }
    let h = full.journal().unwrap().health.clone();
    for _ in 0..100 {
        if h.written.load(Ordering::Relaxed) + h.failed.load(Ordering::Relaxed) == 4 {
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    }
    assert!(
        h.failed.load(Ordering::Relaxed) >= 1,
        "no write failed at the limit"
    );
    let (_, v) = call(&full, Request::get("/readyz").body(Body::empty()).unwrap()).await;
    let w = v["warnings"].to_string();
    assert!(
        w.contains("journal") && w.contains("failed to write") && w.contains("full"),
        "{w}"
    );
    let (_, m) = call(&full, Request::get("/metrics").body(Body::empty()).unwrap()).await;
    assert!(m
        .as_str()
        .unwrap()
        .contains("workcell_journal_total{result=\"failed\"}"));
    // Without a journal the route says so.
    let (s, v) = call(&state(), Request::get("/v1/journal").body(Body::empty()).unwrap()).await;
    assert_eq!(
        (s, v["error"]["code"].as_str()),
        (StatusCode::NOT_FOUND, Some("NOT_FOUND")),
        "{v}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// Waits until `st`'s journal has written or failed `n` rows (at most 10 s).
async fn journal_settles(st: &AppState, n: u64) {
    use std::sync::atomic::Ordering;
    let h = st.journal().unwrap().health.clone();
    for _ in 0..200 {
        if h.written.load(Ordering::Relaxed)
            + h.failed.load(Ordering::Relaxed)
            + h.dropped.load(Ordering::Relaxed)
            >= n
        {
            return;
        }
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    }
    panic!("the journal did not settle at {n} rows");
}

/// Issue 22, a plant of many cells: two cells journal into one real PostgreSQL database (Debian's
/// server in a temporary data directory on a loopback port). Cells starting together migrate once;
/// each row names its cell; `GET /v1/journal` filters by cell; an export of one cell replays to its
/// journaled answers; retention prunes only the cell's own rows; the database going away and
/// coming back costs rows (counted, a warning), never a pick, and the writer reconnects; a schema
/// newer than the service is refused.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cells_share_one_postgresql_journal_and_survive_it_going_away() {
    use std::sync::atomic::Ordering;
    let mut server = pg::PgServer::start("api");
    let url = server.database("plant");
    let dir = std::env::temp_dir().join(format!("workcell_api_pg_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    // Four cells open the fresh database at once: one migration, every open succeeds.
    let opens: Vec<_> = (0..4)
        .map(|i| {
            let u = url.clone();
            std::thread::spawn(move || {
                workcell::journal::Journal::open(
                    std::path::Path::new(&u),
                    &format!("starter-{i}"),
                    Default::default(),
                )
                .map(|j| j.close())
            })
        })
        .collect();
    for o in opens {
        assert!(o.join().unwrap().is_ok());
    }
    assert_eq!(
        server.sql(
            "plant",
            "SELECT value FROM workcell.meta WHERE key = 'schema_version'"
        ),
        [[Some("1".to_string())]]
    );
    let cell_state = |name: &str| {
        state_with(Settings {
            record_dir: Some(dir.join(format!("rec_{name}"))),
            journal: Some(PathBuf::from(&url)),
            cell_name: Some(name.into()),
            access_log: false,
            ..Settings::default()
        })
    };
    let (a, b) = (cell_state("cell-a"), cell_state("cell-b"));
    let png = demo_png();
    for q in ["", "?target=tag:99"] {
        call(&a, post(&format!("/v1/pick{q}"), "image/png", png.clone())).await;
    }
    // Two writers: cell-a's rows are committed before cell-b picks, so the ids are in this order.
    journal_settles(&a, 2).await;
    let (s, _) = call(&b, post("/v1/pick?target=washer", "image/png", png.clone())).await;
    assert_eq!(s, StatusCode::OK);
    journal_settles(&b, 1).await;
    let get = |q: &str| {
        Request::get(format!("/v1/journal{q}"))
            .body(Body::empty())
            .unwrap()
    };
    let (s, all) = call(&a, get("")).await;
    assert_eq!((s, all["count"].as_u64()), (StatusCode::OK, Some(3)), "{all}");
    let cells: Vec<&str> = all["rows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["cell"].as_str().unwrap())
        .collect();
    assert_eq!(cells, ["cell-a", "cell-a", "cell-b"]);
    let (_, mine) = call(&a, get("?cell=cell-a")).await;
    let statuses: Vec<&str> = mine["rows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["status"].as_str().unwrap())
        .collect();
    assert_eq!(statuses, ["OK", "UNKNOWN_TARGET"]);
    assert!(mine["rows"][0]["answer"]["config_hash"] == mine["rows"][0]["config_hash"]);
    // The time column plant SQL reads: the row's time_ms as a timestamp.
    let t = server.sql(
        "plant",
        "SELECT (extract(epoch FROM time) * 1000)::bigint = time_ms FROM workcell.answers",
    );
    assert!(t.iter().all(|r| r[0].as_deref() == Some("t")), "{t:?}");

    // One cell's rows exported and replayed: its answers come back.
    let cell_file = root().join("calibration/cells/demo.toml");
    let q = workcell::journal::Query {
        cell: Some("cell-a".into()),
        ..Default::default()
    };
    let set_dir = dir.join("set_a");
    let e = workcell::api::export_journal(std::path::Path::new(&url), &q, &set_dir, &cell_file).unwrap();
    assert_eq!((e.rows, e.exported), (2, 2));
    let set = workcell::api::batch::load_set(&set_dir, None).unwrap();
    let lines = workcell::api::batch::run(
        &Cell::load(&set.cell_file).unwrap(),
        &set.items,
        &set.tolerances,
        2,
        false,
        &std::sync::atomic::AtomicBool::new(false),
        |_| {},
    )
    .unwrap();
    assert_eq!(lines.len(), 2);
    assert!(lines.iter().all(|l| l.pass), "{lines:?}");

    // The database goes away: picks go on, the rows fail (counted, a warning), and once it is back
    // the writer reconnects.
    server.stop();
    for _ in 0..2 {
        let (s, _) = call(&a, post("/v1/pick", "image/png", png.clone())).await;
        assert_eq!(s, StatusCode::OK);
    }
    journal_settles(&a, 4).await;
    let h = a.journal().unwrap().health.clone();
    assert_eq!(h.failed.load(Ordering::Relaxed), 2);
    let (_, v) = call(&a, Request::get("/readyz").body(Body::empty()).unwrap()).await;
    let w = v["warnings"].to_string();
    assert!(
        w.contains("journal postgres://workcell@127.0.0.1") && w.contains("2 failed to write"),
        "{w}"
    );
    let (s, v) = call(&a, get("")).await;
    assert_eq!(
        (s, v["error"]["code"].as_str()),
        (StatusCode::SERVICE_UNAVAILABLE, Some("JOURNAL_DOWN")),
        "{v}"
    );
    server.run();
    tokio::time::sleep(workcell::journal::postgres::RECONNECT_EVERY).await;
    let (s, _) = call(&a, post("/v1/pick?target=tag:5", "image/png", png.clone())).await;
    assert_eq!(s, StatusCode::OK);
    journal_settles(&a, 5).await;
    assert_eq!(
        h.written.load(Ordering::Relaxed),
        3,
        "no reconnect: {:?}",
        h.last_error.lock().unwrap()
    );
    let (_, mine) = call(&a, get("?cell=cell-a")).await;
    assert_eq!(mine["count"], 3, "{mine}");
    assert_eq!(mine["rows"][2]["request"]["target"], "tag:5");

    // Retention prunes the cell's own rows only: cell-a keeps 1, cell-b's row stays.
    let keep_one = workcell::journal::Retention {
        max_rows: 1,
        ..Default::default()
    };
    let pruned = workcell::journal::Journal::open(std::path::Path::new(&url), "cell-a", keep_one).unwrap();
    let rows = pruned
        .query(&workcell::journal::Query {
            limit: 100,
            ..Default::default()
        })
        .unwrap();
    let left: Vec<(&str, &str)> = rows
        .iter()
        .map(|r| (r.cell.as_str(), r.record.status.as_str()))
        .collect();
    assert_eq!(left, [("cell-b", "OK"), ("cell-a", "OK")]);
    assert!(
        rows[1].record.request.contains("tag:5"),
        "{}",
        rows[1].record.request
    );
    pruned.close();
    // An up-to-date schema needs only row rights: a role with USAGE and SELECT/INSERT/DELETE works.
    server.sql(
        "plant",
        "CREATE ROLE cellrole LOGIN; GRANT USAGE ON SCHEMA workcell TO cellrole;
         GRANT SELECT, INSERT, DELETE ON ALL TABLES IN SCHEMA workcell TO cellrole;",
    );
    let restricted = url.replace("workcell@", "cellrole@");
    let j = workcell::journal::Journal::open(
        std::path::Path::new(&restricted),
        "restricted",
        Default::default(),
    )
    .unwrap();
    let mut r = workcell::journal::Record::new("plc", "OK", "{\"st\":0}".into(), "", &[], "{}".into());
    r.seq = Some(7);
    j.write_sync(r).unwrap();
    let recent = j.plc_recent(64).unwrap();
    assert_eq!(
        (recent.len(), recent[0].seq, recent[0].answer.as_str()),
        (1, 7, "{\"st\":0}")
    );
    j.close();
    // A size limit is the database's, not the service's; a newer schema is refused.
    let sized = workcell::journal::Retention {
        max_mib: 1,
        ..Default::default()
    };
    let e = workcell::journal::Journal::open(std::path::Path::new(&url), "x", sized)
        .err()
        .unwrap();
    assert!(e.to_string().contains("--journal-max-mib"), "{e}");
    server.sql(
        "plant",
        "UPDATE workcell.meta SET value = '99' WHERE key = 'schema_version'",
    );
    let e = workcell::journal::Journal::open(std::path::Path::new(&url), "x", Default::default())
        .err()
        .unwrap();
    assert_eq!(e.code(), ErrorCode::BadConfig);
    assert!(e.to_string().contains("99"), "{e}");
    // A database without a journal cannot be exported from; an unreachable one says where it was.
    let empty = server.database("empty");
    let e = workcell::api::export_journal(std::path::Path::new(&empty), &q, &dir.join("x"), &cell_file)
        .unwrap_err();
    assert!(e.message.contains("no workcell journal"), "{}", e.message);
    drop(server);
    let e = workcell::journal::Journal::open(std::path::Path::new(&url), "x", Default::default())
        .err()
        .unwrap();
    assert_eq!(e.code(), ErrorCode::BadConfig);
    std::fs::remove_dir_all(&dir).ok();
}

// Tests of the library's internal helpers (moved from its `#[cfg(test)]` modules, so the library is
// built once for the suite, not a second time as its own unit-test binary).

mod auth_units {
    use axum::http::{header, HeaderMap};
    use workcell::http::authorized;

    fn headers(v: &str) -> HeaderMap {
        let mut h = HeaderMap::new();
        h.insert(header::AUTHORIZATION, v.parse().unwrap());
        h
    }

    #[test]
    fn scheme_is_case_insensitive_and_the_token_exact() {
        assert!(authorized(None, &HeaderMap::new()));
        assert!(authorized(Some("s3cret"), &headers("Bearer s3cret")));
        assert!(authorized(Some("s3cret"), &headers("bearer s3cret")));
        assert!(authorized(Some("s3cret"), &headers("BEARER  s3cret ")));
        assert!(!authorized(Some("s3cret"), &headers("Bearer s3cre")));
        assert!(!authorized(Some("s3cret"), &headers("Bearer s3cretx")));
        assert!(!authorized(Some("s3cret"), &headers("Basic s3cret")));
        assert!(!authorized(Some("s3cret"), &HeaderMap::new()));
    }
}

mod overlay_units {
    use workcell::testing::inside;

    #[test]
    fn inside_follows_the_even_odd_rule() {
        let square = [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]];
        assert!(inside(&square, [5.0, 5.0]));
        assert!(!inside(&square, [15.0, 5.0]));
        assert!(!inside(&square, [5.0, -1.0]));
        assert!(!inside(&[], [0.0, 0.0]));
    }
}

mod error_units {
    use workcell::error::ErrorCode;

    #[test]
    fn names_and_numbers_are_unique_and_statuses_are_errors() {
        let mut names: Vec<&str> = ErrorCode::ALL.iter().map(|c| c.as_str()).collect();
        let mut nums: Vec<u32> = ErrorCode::ALL.iter().map(|c| c.numeric()).collect();
        names.sort_unstable();
        nums.sort_unstable();
        let n = ErrorCode::ALL.len();
        names.dedup();
        nums.dedup();
        assert_eq!((names.len(), nums.len()), (n, n));
        for c in ErrorCode::ALL {
            assert!((400..600).contains(&c.http_status()), "{c}");
            assert_eq!(ErrorCode::parse(c.as_str()), Some(*c));
        }
    }
}

/// The journal's query times: unix ms or RFC 3339 UTC, checked against values computed by hand
/// (and `date -u -d … +%s`); malformed, non-UTC, impossible or out-of-range dates are refused,
/// never wrapped or panicking (a year of 14 digits once overflowed the day arithmetic).
#[test]
fn journal_times_are_unix_ms_or_rfc_3339_utc() {
    use workcell::journal::parse_time_ms as t;
    assert_eq!(t("1734444180000"), Some(1_734_444_180_000));
    assert_eq!(t("-5"), Some(-5));
    assert_eq!(t("1970-01-01T00:00:00Z"), Some(0));
    // 2026-12-17T14:03:00Z = 1797516180 s.
    assert_eq!(t("2026-12-17T14:03:00Z"), Some(1_797_516_180_000));
    assert_eq!(t(" 2026-12-17t14:03:00.25z "), Some(1_797_516_180_250));
    assert_eq!(t("2026-12-17T14:03:00.123999+00:00"), Some(1_797_516_180_123));
    // 2024-02-29 exists (leap year), 2000-02-29 too (divisible by 400); 1900 was not a leap year.
    assert_eq!(t("2024-02-29T00:00:00Z"), Some(1_709_164_800_000));
    assert_eq!(t("2000-02-29T00:00:00Z"), Some(951_782_400_000));
    // Before 1970 and at the range's ends.
    assert_eq!(t("1969-12-31T23:59:59.999Z"), Some(-1));
    assert_eq!(t("0000-01-01T00:00:00Z"), Some(-62_167_219_200_000));
    assert_eq!(t("9999-12-31T23:59:59Z"), Some(253_402_300_799_000));
    // A leap second is the next second's start, as unix time counts it.
    assert_eq!(t("2016-12-31T23:59:60Z"), t("2017-01-01T00:00:00Z"));
    for bad in [
        "",
        "yesterday",
        "2026-12-17",
        "2026-12-17T14:03:00",
        "2026-12-17T14:03:00+01:00",
        "2026-02-30T00:00:00Z",
        "1900-02-29T00:00:00Z",
        "2026-13-01T00:00:00Z",
        "2026-12-17T24:00:00Z",
        "2026-12-17T14:60:00Z",
        "2026-12-17T14:03:61Z",
        "2026-1-7T14:03:00Z",
        "+2026-12-17T14:03:00Z",
        "99999999999999-01-01T00:00:00Z",
        "2026-12-17T14:03:00.-5Z",
        "2026-12-17T14:03:00.Z",
        "2026-12-17T14:03:00.Z5",
        "2026-12-17T14:03:00.1234567890Z",
        "2026-12-17T14:03:+0Z",
        "99999999999999999999",
    ] {
        assert_eq!(t(bad), None, "{bad:?}");
    }
}

/// A rule nested 4,000 parentheses deep in the gripper file (issue 33: the reload overflowed the
/// stack and aborted the service, and `serve` crash-looped at start-up): the reload is 400
/// `BAD_CONFIG` with the running cell kept and picks answered; `serve` exits 2 naming the rule.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_deeply_nested_rule_is_bad_config_on_reload_and_at_start_up() {
    let dir = scratch_copy("deep_rule");
    let cell_file = dir.join("cells/demo.toml");
    let settings = Settings {
        access_log: false,
        ..Settings::default()
    };
    let st = AppState::new(Cell::load(&cell_file).unwrap(), settings).unwrap();
    let gripper = dir.join("gripper.toml");
    let text = std::fs::read_to_string(&gripper).unwrap();
    let plain = "width_m is narrow and mass_kg is light";
    let deep = format!("{}{plain}{}", "(".repeat(4000), ")".repeat(4000));
    std::fs::write(&gripper, text.replacen(plain, &deep, 1)).unwrap();
    let (s, v) = call(&st, Request::post("/v1/cell/reload").body(Body::empty()).unwrap()).await;
    assert_eq!(
        (s.as_u16(), v["error"]["code"].as_str()),
        (400, Some("BAD_CONFIG")),
        "{v}"
    );
    assert!(
        v["error"]["message"]
            .as_str()
            .unwrap()
            .contains("nested deeper than 64"),
        "{v}"
    );
    let (s, v) = call(&st, post("/v1/pick", "image/png", demo_png())).await;
    assert_eq!((s, v["status"].as_str()), (StatusCode::OK, Some("OK")), "{v}");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_workcell"))
        .args([
            "serve",
            "--cell",
            cell_file.to_str().unwrap(),
            "--bind",
            "127.0.0.1:0",
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("BAD_CONFIG") && err.contains("nested deeper"),
        "{err}"
    );
}
