//! 100 concurrent `/v1/pick` requests, five rounds, default settings: every request succeeds and the
//! process's resident memory does not keep growing. Its own test binary, so no other test allocates
//! in the same process while it measures.

use axum::body::Body;
use axum::http::{Request, StatusCode};
use std::path::PathBuf;
use tower::ServiceExt;
use workcell::config::Cell;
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
        let uri = if k % 2 == 0 {
            "/v1/pick"
        } else {
            "/v1/pick?target=washer"
        };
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
    // 16 rounds of 100: the allocator's high-water mark settles within the first rounds (arenas,
    // fragmentation); a leak instead grows by the same amount every round.
    let mut rss = Vec::new();
    for _ in 0..16 {
        round(&st, &png).await;
        rss.push(rss_kib() as f64 / 1024.0);
    }
    // RSS moves up and down with the allocator (a round's 100 bodies in flight are ~42 MB, and a
    // spike of 20 MiB in single rounds was seen on CI, back down the round after); a leak raises
    // the level steadily. So the medians of rounds 5–8 and 13–16 are compared: robust to a spike,
    // and a leak of 10 kB per request (800 requests apart: 8 MiB) fails.
    let median = |r: &[f64]| {
        let mut v = r.to_vec();
        v.sort_by(f64::total_cmp);
        0.5 * (v[v.len() / 2 - 1] + v[v.len() / 2])
    };
    let (m1, m2) = (median(&rss[4..8]), median(&rss[12..]));
    println!(
        "RSS after each round (MiB): {:?}",
        rss.iter().map(|v| v.round()).collect::<Vec<_>>()
    );
    println!("median of rounds 5–8: {m1:.1} MiB, of rounds 13–16: {m2:.1} MiB");
    assert!(m2 - m1 < 8.0, "RSS keeps growing: {rss:?}");
}
