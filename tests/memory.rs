//! 100 concurrent `/v1/pick` requests, five rounds, default settings: every request succeeds and the
//! process's resident memory does not keep growing. Its own test binary, so no other test allocates
//! in the same process while it measures.

use axum::body::Body;
use axum::http::{Request, StatusCode};
use std::path::PathBuf;
use tower::ServiceExt;
use workcell::cell::Cell;
use workcell::http::{router, AppState, Settings};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Resident set size (KiB) from /proc/self/status.
fn rss_kib() -> u64 {
    let s = std::fs::read_to_string("/proc/self/status").unwrap();
    s.lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .unwrap()
}

async fn round(st: &AppState, png: &[u8]) {
    let mut hs = Vec::new();
    for k in 0..100 {
        let st = st.clone();
        let body = png.to_vec();
        // Half ask for a named part, half for the best target.
        let uri = if k % 2 == 0 { "/v1/pick" } else { "/v1/pick?target=washer" };
        hs.push(tokio::spawn(async move {
            let req = Request::post(uri)
                .header("content-type", "image/png")
                .body(Body::from(body))
                .unwrap();
            let resp = router(st).oneshot(req).await.unwrap();
            let status = resp.status();
            let bytes = axum::body::to_bytes(resp.into_body(), 16 << 20).await.unwrap();
            (status, bytes.len())
        }));
    }
    for h in hs {
        let (status, len) = h.await.unwrap();
        assert_eq!(status, StatusCode::OK);
        assert!(len > 1000);
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn hundred_concurrent_picks_complete_without_memory_growth() {
    let st = AppState::new(
        Cell::load(&root().join("calibration/cells/demo.toml")).unwrap(),
        Settings::default(),
    )
    .unwrap();
    let png = std::fs::read(root().join("images/demo/scene_1_0000.png")).unwrap();
    // Round 1 warms the allocator, the detectors and the worker threads.
    round(&st, &png).await;
    let after_first = rss_kib();
    let mut samples = vec![after_first];
    for _ in 0..4 {
        round(&st, &png).await;
        samples.push(rss_kib());
    }
    let growth_mib = (samples[4] as f64 - after_first as f64) / 1024.0;
    println!("RSS after rounds 1–5 (MiB): {:?}; growth {growth_mib:.1} MiB", samples.iter().map(|k| k / 1024).collect::<Vec<_>>());
    // 400 more requests: a leak of even one decoded image per request (0.9 MB) would add ~350 MiB.
    assert!(growth_mib < 24.0, "RSS grew {growth_mib:.1} MiB over 400 requests: {samples:?}");
}
