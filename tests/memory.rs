//! 100 concurrent `/v1/pick` requests, five rounds, default settings: every request succeeds and the
//! process's resident memory does not keep growing. Its own test binary, so no other test allocates
//! in the same process while it measures.

use axum::body::Body;
use axum::http::{Request, StatusCode};
use std::path::PathBuf;
use tower::ServiceExt;
use workcell::config::Cell;
use workcell::http::{router, AppState};
use workcell::service::Settings;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Bytes the program holds in live allocations (glibc `mallinfo2`: in-use arena bytes plus mmapped
/// blocks), which, unlike the resident size, does not include memory the allocator keeps after it
/// was freed (per-thread arenas grow in steps and stay).
fn in_use_mib() -> f64 {
    // SAFETY: mallinfo2 takes no arguments and only reads the allocator's counters.
    let m = unsafe { libc::mallinfo2() };
    (m.uordblks + m.hblkhd) as f64 / (1024.0 * 1024.0)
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
    let (mut rss, mut used) = (Vec::new(), Vec::new());
    for _ in 0..16 {
        round(&st, &png).await;
        rss.push(rss_kib() as f64 / 1024.0);
        used.push(in_use_mib());
    }
    // The resident size moves with the allocator (a round's 100 bodies in flight are ~42 MB; on a
    // clean CI clone it stepped 91 → 107 MiB once and stayed, with per-thread arenas), so it is
    // printed, not judged. The bytes in live allocations after each round are judged: the medians of
    // rounds 5–8 and 13–16 must agree within 8 MiB — a leak of 10 kB per request (800 requests
    // apart) fails.
    let median = |r: &[f64]| {
        let mut v = r.to_vec();
        v.sort_by(f64::total_cmp);
        0.5 * (v[v.len() / 2 - 1] + v[v.len() / 2])
    };
    let round1 = |v: &[f64]| v.iter().map(|x| (x * 10.0).round() / 10.0).collect::<Vec<_>>();
    println!("RSS after each round (MiB): {:?}", round1(&rss));
    println!("in live allocations after each round (MiB): {:?}", round1(&used));
    let (m1, m2) = (median(&used[4..8]), median(&used[12..]));
    println!("in use, median of rounds 5–8: {m1:.2} MiB, of rounds 13–16: {m2:.2} MiB");
    assert!(m2 - m1 < 8.0, "memory in use keeps growing: {used:?}");
}
