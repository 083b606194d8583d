//! Issue 33's findings against a real listener (a module of `tests/service/plc.rs`, whose raw client
//! it uses): a seq that cannot replay another request's motion, lock-outs by slow bodies and slow
//! headers that a client with the token gets through, flat PLC errors, requests a browser was
//! tricked into sending, `nosniff`, pushed frames, exported PLC rows, a deleted journal.

use super::{cell_with_cameras, demo_png, push, quiet, read_answer, serve};
use serde_json::Value;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;
use tokio::io::AsyncWriteExt;
use tokio::net::TcpStream;
use workcell::config::Cell;
use workcell::error::ErrorCode;
use workcell::{http::AppState, service::Settings};

/// The demo image with its left half blanked: another scene, so another answer.
fn other_png() -> Vec<u8> {
    let mut img = workcell::vision::decode_grey(&demo_png()).unwrap();
    for r in 0..img.height {
        for c in 0..img.width / 2 {
            img.set(c, r, 255);
        }
    }
    workcell::vision::encode_png(&img).unwrap()
}

/// The demo cell with two push cameras, `demo` and `station`.
fn two_camera_cell(tag: &str) -> PathBuf {
    let cams =
        "[[cameras]]\nid = \"demo\"\nsource = \"push\"\n\n[[cameras]]\nid = \"station\"\nsource = \"push\"\n";
    cell_with_cameras(&format!("hardening_{tag}"), cams)
}

/// Status, headers (lower-case names) and body of one answer on `s`.
async fn answer(s: &mut TcpStream) -> (u16, Vec<(String, String)>, Vec<u8>) {
    let a = read_answer(s).await;
    (a.status, a.headers, a.body)
}

/// One request on a new connection: `head` lines (without the blank line) and `body`.
async fn request(addr: SocketAddr, head: &str, body: &[u8]) -> (u16, Vec<(String, String)>, Vec<u8>) {
    let mut s = TcpStream::connect(addr).await.unwrap();
    let mut req = format!(
        "{head}\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
        body.len()
    )
    .into_bytes();
    req.extend_from_slice(body);
    s.write_all(&req).await.unwrap();
    answer(&mut s).await
}

/// A PLC pick as a PLC sends it (HTTP/1.0, no Host, text/html); the flat answer.
async fn flat_pick(addr: SocketAddr, body: &str) -> Value {
    let (status, _, b) = request(
        addr,
        "POST /v1/plc/pick HTTP/1.0\r\nContent-Type: text/html",
        body.as_bytes(),
    )
    .await;
    assert_eq!(status, 200);
    serde_json::from_slice(&b).unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&b)))
}

fn xy(v: &Value) -> (f64, f64) {
    (v["x"].as_f64().unwrap(), v["y"].as_f64().unwrap())
}

/// The replay of issue 33: anyone pre-answers seq 200 on `station` (another frame); the PLC's own
/// `{"seq":200,"camera":"demo"}` gets its own camera's pick, and the same seq with another request
/// on the same camera is SEQ_REUSED — never the other answer. A retry still gets its bytes.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_seq_answers_only_the_same_request_and_never_another_cameras_motion() {
    let addr = serve(&two_camera_cell("replay"), quiet()).await;
    push(addr, "demo", &demo_png()).await;
    push(addr, "station", &other_png()).await;
    let attacker = flat_pick(addr, r#"{"seq":200,"camera":"station"}"#).await;
    let own = flat_pick(addr, r#"{"seq":200,"camera":"demo"}"#).await;
    assert_eq!(own["st"], 0, "{own}");
    let reference = flat_pick(addr, r#"{"seq":201,"camera":"demo"}"#).await;
    assert_eq!(xy(&own), xy(&reference), "the PLC's own camera's answer");
    assert_ne!(
        (attacker["st"].clone(), xy_or_none(&attacker)),
        (own["st"].clone(), Some(xy(&own))),
        "the two cameras' scenes differ, so must their answers"
    );
    // The same seq on the same camera with another target: refused, not the old answer.
    let reused = flat_pick(addr, r#"{"seq":200,"camera":"demo","target":"tag:3"}"#).await;
    assert_eq!(reused["st"], ErrorCode::SeqReused.numeric(), "{reused}");
    assert_eq!(
        (reused["m"].as_str(), reused["x"].as_f64()),
        (Some("SEQ_REUSED"), Some(0.0))
    );
    // …and the first request again is its retry: the same answer.
    let retry = flat_pick(addr, r#"{"seq":200,"camera":"demo"}"#).await;
    assert_eq!(retry, own);
    // The result of a seq is per camera.
    let (_, _, b) = request(addr, "GET /v1/plc/result?seq=200&camera=station HTTP/1.0", b"").await;
    assert_eq!(serde_json::from_slice::<Value>(&b).unwrap(), attacker);
}

fn xy_or_none(v: &Value) -> Option<(f64, f64)> {
    (v["st"] == 0).then(|| xy(v))
}

/// The two-camera cell served with a 300 ms replay window, a frame pushed to `demo`.
async fn with_short_replay_window(tag: &str) -> SocketAddr {
    let settings = Settings {
        plc_replay_max_age: Duration::from_millis(300),
        ..quiet()
    };
    let addr = serve(&two_camera_cell(tag), settings).await;
    push(addr, "demo", &demo_png()).await;
    addr
}

/// Older than `--plc-replay-s`, a seq is a new pick (a PLC whose counter restarted).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_seq_older_than_the_replay_window_starts_a_new_pick() {
    let addr = with_short_replay_window("window").await;
    let first = flat_pick(addr, r#"{"seq":9}"#).await;
    assert_eq!(first["st"], 0, "{first}");
    let reused = flat_pick(addr, r#"{"seq":9,"target":"tag:3"}"#).await;
    assert_eq!(reused["st"], ErrorCode::SeqReused.numeric());
    tokio::time::sleep(Duration::from_millis(400)).await;
    push(addr, "demo", &demo_png()).await;
    let again = flat_pick(addr, r#"{"seq":9,"target":"tag:3"}"#).await;
    assert_ne!(again["st"], ErrorCode::SeqReused.numeric(), "{again}");
    assert_ne!(again["m"], "SEQ_REUSED");
}

/// PLC body errors are flat answers: too large, a repeated key, a cross-site POST.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn plc_route_errors_are_flat_answers() {
    let addr = serve(&two_camera_cell("flat"), quiet()).await;
    let big = format!("{{\"seq\":1,\"target\":\"{}\"}}", "x".repeat(20_000));
    let v = flat_pick(addr, &big).await;
    assert_eq!(v["st"], ErrorCode::BodyTooLarge.numeric(), "{v}");
    let v = flat_pick(addr, r#"{"seq":1,"seq":2}"#).await;
    assert_eq!(
        (v["st"].as_u64(), v["m"].as_str()),
        (Some(14), Some("BAD_ARGUMENT"))
    );
    let (status, _, b) = request(
        addr,
        "POST /v1/plc/pick HTTP/1.1\r\nHost: 127.0.0.1\r\nOrigin: http://evil.example\r\nContent-Type: text/plain",
        br#"{"seq":5}"#,
    )
    .await;
    let v: Value = serde_json::from_slice(&b).unwrap();
    assert_eq!((status, v["m"].as_str()), (200, Some("FORBIDDEN_ORIGIN")));
}

/// A `Host` that is not this service's (DNS rebinding) and a POST from another origin (CSRF) are
/// 403 FORBIDDEN_ORIGIN; the console's own origin, no Host, IP literals and localhost pass; every
/// answer says nosniff.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rebinding_and_cross_site_requests_are_refused_and_answers_say_nosniff() {
    let addr = serve(&two_camera_cell("origin"), quiet()).await;
    let code = |b: &[u8]| serde_json::from_slice::<Value>(b).unwrap()["error"]["code"].clone();
    let (s, h, b) = request(addr, "GET /v1/cell HTTP/1.1\r\nHost: evil.example:8080", b"").await;
    assert_eq!((s, code(&b)), (403, "FORBIDDEN_ORIGIN".into()));
    assert!(h.contains(&("x-content-type-options".into(), "nosniff".into())));
    for host in ["127.0.0.1:8080", "localhost:8080", "[::1]:8080"] {
        let (s, h, _) = request(addr, &format!("GET /v1/cell HTTP/1.1\r\nHost: {host}"), b"").await;
        assert_eq!(s, 200, "{host}");
        assert!(h.contains(&("x-content-type-options".into(), "nosniff".into())));
    }
    let reload = |origin: &str| {
        format!("POST /v1/cell/reload HTTP/1.1\r\nHost: 127.0.0.1:8080\r\nContent-Type: text/plain{origin}")
    };
    let (s, _, b) = request(addr, &reload("\r\nOrigin: http://evil.example"), b"").await;
    assert_eq!((s, code(&b)), (403, "FORBIDDEN_ORIGIN".into()));
    let (s, _, b) = request(addr, &reload("\r\nSec-Fetch-Site: cross-site"), b"").await;
    assert_eq!((s, code(&b)), (403, "FORBIDDEN_ORIGIN".into()));
    let (s, _, _) = request(addr, &reload("\r\nOrigin: http://127.0.0.1:8080"), b"").await;
    assert_eq!(s, 200);
    let (s, _, _) = request(addr, &reload(""), b"").await;
    assert_eq!(s, 200);
    // A page the browser says is this service's own passes, whatever its Origin (a proxy's name).
    let own = reload("\r\nOrigin: https://cell.example\r\nSec-Fetch-Site: same-origin");
    assert_eq!(request(addr, &own, b"").await.0, 200);
}

/// A pick with the token, on a new connection each time.
async fn token_pick(addr: SocketAddr) -> u16 {
    let head = "POST /v1/pick HTTP/1.1\r\nHost: 127.0.0.1\r\nAuthorization: Bearer s3cret\r\nContent-Type: image/png";
    request(addr, head, &demo_png()).await.0
}

/// Eight connections declare 32 MiB bodies and send a byte every second, on an open route and on a
/// protected one without the token; 256 sockets send half a request head and stay (reopened when
/// closed). A client with the token gets every answer meanwhile.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn slow_bodies_and_slow_headers_do_not_lock_out_a_client_with_the_token() {
    let settings = Settings {
        token: Some("s3cret".into()),
        max_inflight_body_bytes: 64 << 20,
        header_read_timeout: Duration::from_secs(30),
        body_idle_timeout: Duration::from_secs(30),
        ..quiet()
    };
    let addr = serve(&two_camera_cell("lockout"), settings).await;
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let mut tasks = Vec::new();
    for k in 0..8 {
        let stop = stop.clone();
        tasks.push(tokio::spawn(async move {
            let path = if k % 2 == 0 { "/v1/fk" } else { "/v1/pick" };
            let Ok(mut s) = TcpStream::connect(addr).await else { return };
            let head = format!("POST {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: image/png\r\nContent-Length: 33554432\r\n\r\n");
            let _ = s.write_all(head.as_bytes()).await;
            while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                if s.write_all(b"x").await.is_err() {
                    return;
                }
                tokio::time::sleep(Duration::from_secs(1)).await;
            }
        }));
    }
    // The open route's limit is small: its slow body is refused at once.
    let mut s = TcpStream::connect(addr).await.unwrap();
    let head = "POST /v1/fk HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\nContent-Length: 33554432\r\n\r\n{";
    s.write_all(head.as_bytes()).await.unwrap();
    let (status, _, b) = answer(&mut s).await;
    let v: Value = serde_json::from_slice(&b).unwrap();
    assert_eq!(
        (status, v["error"]["code"].as_str()),
        (413, Some("BODY_TOO_LARGE"))
    );
    for _ in 0..3 {
        assert_eq!(token_pick(addr).await, 200);
    }
    // 256 half heads, reopened as they are closed.
    for _ in 0..4 {
        let stop = stop.clone();
        tasks.push(tokio::spawn(async move {
            let mut held = Vec::new();
            while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                if held.len() < 64 {
                    if let Ok(mut s) = TcpStream::connect(addr).await {
                        let _ = s.write_all(b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\n").await;
                        held.push(s);
                    }
                } else {
                    // Drop what the server closed, keep the rest.
                    held.retain(|s| s.peer_addr().is_ok());
                    tokio::time::sleep(Duration::from_millis(5)).await;
                    held.remove(0);
                }
            }
        }));
    }
    tokio::time::sleep(Duration::from_millis(500)).await;
    for _ in 0..5 {
        assert_eq!(token_pick(addr).await, 200);
    }
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    for t in tasks {
        let _ = t.await;
    }
    let (s, _, b) = request(addr, "GET /metrics HTTP/1.1\r\nHost: 127.0.0.1", b"").await;
    let text = String::from_utf8_lossy(&b).into_owned();
    assert_eq!(s, 200);
    let evicted: u64 = text
        .lines()
        .find(|l| l.starts_with("workcell_connections_closed_total{reason=\"evicted_idle\"}"))
        .and_then(|l| l.split(' ').nth(1))
        .and_then(|v| v.parse().ok())
        .unwrap();
    assert!(
        evicted > 0,
        "idle half-head connections were closed to make room: {text}"
    );
}

/// A pushed frame must be one the camera could have taken: another size (a 1×1 frame, a header of
/// 60000×60000) or bytes that do not decode are refused, and the camera keeps its last good frame,
/// so the next PLC pick is answered from it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_bad_pushed_frame_is_refused_and_the_camera_keeps_its_last_good_one() {
    let addr = serve(&two_camera_cell("push"), quiet()).await;
    push(addr, "demo", &demo_png()).await;
    let tiny = workcell::vision::encode_png(&workcell::vision::GreyImage::new(1, 1, 0)).unwrap();
    let mut huge = demo_png();
    huge[16..24].copy_from_slice(&[0, 0, 0xEA, 0x60, 0, 0, 0xEA, 0x60]);
    let zeros = vec![0u8; 1 << 20];
    let head = "PUT /v1/cameras/demo/frame HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: image/png";
    for (body, status, code) in [
        (tiny, 400, "IMAGE_SIZE_MISMATCH"),
        (huge, 413, "IMAGE_TOO_LARGE"),
        (zeros, 415, "UNSUPPORTED_IMAGE"),
    ] {
        let (s, _, b) = request(addr, head, &body).await;
        let v: Value = serde_json::from_slice(&b).unwrap();
        assert_eq!((s, v["error"]["code"].as_str()), (status, Some(code)), "{v}");
    }
    let v = flat_pick(addr, r#"{"seq":1}"#).await;
    assert_eq!(v["st"], 0, "{v}");
}

/// PLC rows of the journal export and replay green (issue 33: every one failed on "answer changed:
/// target None → Some(..)" although they are compared on status only).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn exported_plc_rows_replay_green() {
    let dir = std::env::temp_dir().join(format!("workcell_hardening_export_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let journal = dir.join("j.sqlite");
    let cell_file = two_camera_cell("export");
    let settings = Settings {
        journal: Some(journal.clone()),
        record_dir: Some(dir.join("rec")),
        ..quiet()
    };
    let st = AppState::new(Cell::load(&cell_file).unwrap(), settings).unwrap();
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    tokio::spawn(workcell::http::serve(listener, st.clone()));
    push(addr, "demo", &demo_png()).await;
    let mut statuses = Vec::new();
    for body in [
        r#"{"seq":1}"#,
        r#"{"seq":2,"target":"washer"}"#,
        r#"{"seq":3,"target":"tag:99"}"#,
    ] {
        statuses.push(flat_pick(addr, body).await["m"].as_str().unwrap().to_string());
    }
    assert_eq!(statuses, ["", "", "UNKNOWN_TARGET"]);
    let j = st.journal().unwrap().clone();
    for _ in 0..100 {
        if j.health.written.load(std::sync::atomic::Ordering::Relaxed) == 3 {
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let set_dir = dir.join("set");
    let q = workcell::journal::Query::default();
    let e = workcell::api::export_journal(&journal, &q, &set_dir, &cell_file).unwrap();
    assert_eq!((e.rows, e.exported), (3, 3));
    let set = workcell::api::batch::load_set(&set_dir, None).unwrap();
    let cell = Cell::load(&set.cell_file).unwrap();
    let stop = std::sync::atomic::AtomicBool::new(false);
    let lines =
        workcell::api::batch::run(&cell, &set.items, &set.tolerances, 1, false, &stop, |_| {}).unwrap();
    assert_eq!(lines.len(), 3);
    assert!(lines.iter().all(|l| l.pass), "{lines:?}");
    std::fs::remove_dir_all(&dir).ok();
}

/// A journal file deleted under the running service is noticed: `/readyz` warns and the metric says
/// so (a retry after a restart could not be answered from the lost rows).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_journal_deleted_under_the_service_is_noticed() {
    let dir = std::env::temp_dir().join(format!("workcell_hardening_gone_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let settings = Settings {
        journal: Some(dir.join("j.sqlite")),
        ..quiet()
    };
    let addr = serve(&two_camera_cell("gone"), settings).await;
    let readyz = || request(addr, "GET /readyz HTTP/1.1\r\nHost: 127.0.0.1", b"");
    let (_, _, b) = readyz().await;
    assert!(!String::from_utf8_lossy(&b).contains("deleted or replaced"));
    std::fs::remove_file(dir.join("j.sqlite")).unwrap();
    let (_, _, b) = readyz().await;
    let text = String::from_utf8_lossy(&b).into_owned();
    assert!(text.contains("deleted or replaced"), "{text}");
    let (_, _, b) = request(addr, "GET /metrics HTTP/1.1\r\nHost: 127.0.0.1", b"").await;
    assert!(String::from_utf8_lossy(&b).contains("workcell_journal_file_replaced 1\n"));
    std::fs::remove_dir_all(&dir).ok();
}

/// A client looping `{"camera":"station","fresh":1}` (each waits for a frame that never comes)
/// holds only that camera's slot (issue 33: it kept the one PLC slot, 30/30 picks BUSY): picks on
/// the other camera are answered meanwhile.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_fresh_loop_on_one_camera_does_not_hold_the_others() {
    let addr = serve(&two_camera_cell("fresh"), quiet()).await;
    push(addr, "demo", &demo_png()).await;
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let looping = {
        let stop = stop.clone();
        tokio::spawn(async move {
            let mut seq = 1000;
            while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                seq += 1;
                flat_pick(addr, &format!(r#"{{"seq":{seq},"camera":"station","fresh":1}}"#)).await;
            }
        })
    };
    tokio::time::sleep(Duration::from_millis(100)).await;
    for seq in 1..=5 {
        let v = flat_pick(addr, &format!(r#"{{"seq":{seq},"camera":"demo"}}"#)).await;
        assert_eq!(v["st"], 0, "{v}");
    }
    let busy = flat_pick(addr, r#"{"seq":1,"camera":"station","fresh":1}"#).await;
    assert_eq!(busy["m"], "BUSY", "the station's own slot is taken: {busy}");
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    looping.await.unwrap();
}

/// An answer older than the replay window is never the answer to the same request sent again (a
/// PLC whose counter restarted sends exactly the fields it sent before): a new pick runs on the new
/// frame, and the result of the seq is the new answer.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_same_request_after_the_replay_window_gets_a_new_pick_not_the_old_answer() {
    let addr = with_short_replay_window("stale").await;
    let first = flat_pick(addr, r#"{"seq":7,"camera":"demo"}"#).await;
    assert_eq!(first["st"], 0, "{first}");
    tokio::time::sleep(Duration::from_millis(400)).await;
    push(addr, "demo", &other_png()).await;
    let again = flat_pick(addr, r#"{"seq":7,"camera":"demo"}"#).await;
    let fresh = flat_pick(addr, r#"{"seq":8,"camera":"demo"}"#).await;
    assert_eq!(
        (again["st"].clone(), again["x"].clone()),
        (fresh["st"].clone(), fresh["x"].clone())
    );
    assert_ne!(again, first, "the old answer came back");
    let (_, _, b) = request(addr, "GET /v1/plc/result?seq=7 HTTP/1.0", b"").await;
    assert_eq!(serde_json::from_slice::<Value>(&b).unwrap(), again);
}

/// One client address may hold at most half the in-flight body budget (here 2.5 MiB of 5, a body
/// at most 2 MiB): with two unfinished uploads from 127.0.0.2 holding 2.5 MiB less 1,000 bytes,
/// 2,000 more bytes from that address are 503 OVERLOADED while the same from 127.0.0.1 are read
/// (and judged: not an image).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn one_client_holds_at_most_half_the_body_budget() {
    let settings = Settings {
        max_inflight_body_bytes: 5 << 20,
        body_limit_bytes: 2 << 20,
        body_idle_timeout: Duration::from_secs(5),
        ..quiet()
    };
    let addr = serve(&two_camera_cell("share"), settings).await;
    let head = |n: usize| {
        format!("POST /v1/pick HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: image/png\r\nContent-Length: {n}\r\n\r\n")
    };
    let mut held = Vec::new();
    for n in [1_500_000, (5 << 20) / 2 - 1_500_000 - 1000] {
        let mut s = super::connect_from(2, addr).await;
        s.write_all(head(2_000_000).as_bytes()).await.unwrap();
        s.write_all(&vec![0u8; n]).await.unwrap();
        held.push(s);
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    let small = [head(2000).into_bytes(), vec![0u8; 2000]].concat();
    let mut same = super::connect_from(2, addr).await;
    same.write_all(&small).await.unwrap();
    let (status, _, b) = answer(&mut same).await;
    let code = |b: &[u8]| serde_json::from_slice::<Value>(b).unwrap()["error"]["code"].clone();
    assert_eq!((status, code(&b)), (503, "OVERLOADED".into()));
    let mut other = super::connect_from(1, addr).await;
    other.write_all(&small).await.unwrap();
    let (status, _, b) = answer(&mut other).await;
    assert_eq!((status, code(&b)), (415, "UNSUPPORTED_IMAGE".into()));
    drop(held);
}

/// Wrong keys are limited by address: the eleventh within 10 s shuts the address out (429
/// TOO_MANY_ATTEMPTS, the PLC routes `st` 68), a correct key from it included; another address with
/// the correct key is served, and a request without a key is a plain 401, not counted.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn wrong_keys_shut_their_address_out_and_no_other() {
    let settings = Settings {
        token: Some("s3cret-key".into()),
        ..quiet()
    };
    let addr = serve(&two_camera_cell("guess"), settings).await;
    async fn get_cameras(addr: SocketAddr, from: u8, key: Option<&str>) -> u16 {
        let mut s = super::connect_from(from, addr).await;
        let auth = key
            .map(|k| format!("Authorization: Bearer {k}\r\n"))
            .unwrap_or_default();
        let req = format!("GET /v1/cameras HTTP/1.1\r\nHost: 127.0.0.1\r\n{auth}Connection: close\r\n\r\n");
        s.write_all(req.as_bytes()).await.unwrap();
        answer(&mut s).await.0
    }
    for _ in 0..20 {
        assert_eq!(get_cameras(addr, 3, None).await, 401, "no key: not a guess");
    }
    for k in 0..10 {
        assert_eq!(get_cameras(addr, 3, Some(&format!("guess{k}"))).await, 401);
    }
    assert_eq!(
        get_cameras(addr, 3, Some("guess10")).await,
        401,
        "the eleventh: it shuts the address out"
    );
    assert_eq!(get_cameras(addr, 3, Some("guess11")).await, 429);
    assert_eq!(
        get_cameras(addr, 3, Some("s3cret-key")).await,
        429,
        "not compared while shut out"
    );
    assert_eq!(get_cameras(addr, 4, Some("s3cret-key")).await, 200);
    let mut s = super::connect_from(3, addr).await;
    s.write_all(b"POST /v1/plc/pick?key=s3cret-key HTTP/1.0\r\nContent-Length: 9\r\n\r\n{\"seq\":1}")
        .await
        .unwrap();
    let (status, _, b) = answer(&mut s).await;
    let v: Value = serde_json::from_slice(&b).unwrap();
    assert_eq!(
        (status, v["st"].as_u64(), v["m"].as_str()),
        (200, Some(68), Some("TOO_MANY_ATTEMPTS"))
    );
}
