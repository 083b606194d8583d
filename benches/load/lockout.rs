//! Section 6 of the load bench (issue 33): a pick by a client with the token — on a new connection
//! each time, as a client whose keep-alive connection may be closed would — alone, and while the
//! lock-out cases run: eight connections declaring 32 MiB bodies and sending a byte a second (on
//! the open `/v1/fk` and, without the token, on `/v1/pick`), 256 sockets holding half a request
//! head (reopened as they are closed), and a PLC client looping `fresh=1` on the push camera.
//! Bounded: 100 picks each side, the attackers stop with the picks.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

const TOKEN: &str = "bench-token-0123456789abcdef";
const PICKS: usize = 100;

/// Starts the demo cell behind `workcell::http::serve` (the connection registry included) with
/// the token; returns its address and the runtime.
fn start() -> (SocketAddr, tokio::runtime::Runtime) {
    let cell =
        workcell::config::Cell::load(&super::root().join("calibration/cells/demo.toml")).expect("demo cell");
    let settings = workcell::service::Settings {
        workers: 2,
        access_log: false,
        token: Some(TOKEN.into()),
        ..Default::default()
    };
    let st = workcell::http::AppState::new(cell, settings).expect("state");
    super::serve_on_loopback(|listener| async move {
        let _ = workcell::http::serve(listener, st).await;
    })
}

/// `PICKS` picks with the token, each on a new connection: their latencies (ms), sorted.
fn picks(addr: SocketAddr, png: &[u8]) -> Vec<f64> {
    let head = format!("POST /v1/pick HTTP/1.1\r\nHost: 127.0.0.1\r\nAuthorization: Bearer {TOKEN}\r\nContent-Type: image/png");
    let mut ms: Vec<f64> = (0..PICKS)
        .map(|_| {
            let t = Instant::now();
            assert_eq!(
                super::status_of_request(addr, &head, png),
                200,
                "a pick with the token is answered"
            );
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    ms.sort_by(f64::total_cmp);
    ms
}

/// The attackers, until `stop`.
fn attackers(addr: SocketAddr, stop: &Arc<AtomicBool>) -> Vec<std::thread::JoinHandle<()>> {
    let mut out = Vec::new();
    for k in 0..8 {
        let stop = stop.clone();
        out.push(std::thread::spawn(move || {
            let path = if k % 2 == 0 { "/v1/fk" } else { "/v1/pick" };
            let Ok(mut s) = TcpStream::connect(addr) else { return };
            let head = format!("POST {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: image/png\r\nContent-Length: 33554432\r\n\r\n");
            let _ = s.write_all(head.as_bytes());
            while !stop.load(Ordering::Relaxed) && s.write_all(b"x").is_ok() {
                std::thread::sleep(Duration::from_secs(1));
            }
        }));
    }
    let stop2 = stop.clone();
    out.push(std::thread::spawn(move || {
        let mut held = std::collections::VecDeque::new();
        while !stop2.load(Ordering::Relaxed) {
            if let Ok(mut s) = TcpStream::connect(addr) {
                let _ = s.write_all(b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\n");
                held.push_back(s);
            }
            if held.len() >= 256 {
                held.pop_front();
                std::thread::sleep(Duration::from_millis(2));
            }
        }
    }));
    let stop3 = stop.clone();
    out.push(std::thread::spawn(move || {
        let head = format!("POST /v1/plc/pick HTTP/1.0\r\nX-API-Key: {TOKEN}\r\nContent-Type: text/html");
        let mut seq = 0u64;
        while !stop3.load(Ordering::Relaxed) {
            seq = seq % 60_000 + 1;
            super::status_of_request(
                addr,
                &head,
                format!(r#"{{"seq":{seq},"camera":"station","fresh":1}}"#).as_bytes(),
            );
        }
    }));
    out
}

/// (p50 alone, p50 during, p99 during) of two sorted latency lists.
fn summary(alone: &[f64], during: &[f64]) -> (f64, f64, f64) {
    (
        super::percentile(alone, 0.5),
        super::percentile(during, 0.5),
        super::percentile(during, 0.99),
    )
}

/// Section 6: (p50 alone, p50 during, p99 during), printed.
pub fn under_lockout(png: &[u8]) -> (f64, f64, f64) {
    let (addr, rt) = start();
    for _ in 0..super::WARMUP {
        super::status_of_request(
            addr,
            &format!("POST /v1/pick HTTP/1.1\r\nHost: 127.0.0.1\r\nAuthorization: Bearer {TOKEN}\r\nContent-Type: image/png"),
            png,
        );
    }
    let alone = picks(addr, png);
    let stop = Arc::new(AtomicBool::new(false));
    let threads = attackers(addr, &stop);
    std::thread::sleep(Duration::from_millis(500));
    let during = picks(addr, png);
    stop.store(true, Ordering::Relaxed);
    for t in threads {
        let _ = t.join();
    }
    rt.shutdown_background();
    let (a, d, d99) = summary(&alone, &during);
    println!(
        "/v1/pick with the token, a new connection each, under the lock-out cases (8 slow 32 MiB bodies, 256 half heads reopened, a fresh=1 PLC loop; 2 workers): p50 alone {a:.1} ms, during {d:.1} ms ({:.2}×), p99 during {d99:.1} ms, {PICKS} picks each",
        d / a
    );
    (a, d, d99)
}

/// A Modbus read of the handshake block (function 03, 4 registers) on `s`; its latency (ms).
fn modbus_read(s: &mut TcpStream, tid: u16) -> f64 {
    let t = Instant::now();
    let mut frame = Vec::from(tid.to_be_bytes());
    frame.extend_from_slice(&[0, 0, 0, 6, 1, 3, 0, 0, 0, 4]);
    s.write_all(&frame).expect("modbus write");
    let mut answer = [0u8; 9 + 8];
    s.read_exact(&mut answer).expect("modbus answer");
    assert_eq!(
        (answer[7], u16::from_be_bytes([answer[0], answer[1]])),
        (3, tid),
        "a read answer"
    );
    t.elapsed().as_secs_f64() * 1e3
}

/// `PICKS` Modbus reads by the PLC, each on a new connection (an evicted one reconnects), sorted.
fn modbus_reads(addr: SocketAddr) -> Vec<f64> {
    let mut ms: Vec<f64> = (0..PICKS as u16)
        .map(|k| {
            let mut s = TcpStream::connect(addr).expect("modbus connect");
            s.set_read_timeout(Some(Duration::from_secs(10))).ok();
            s.set_nodelay(true).ok();
            modbus_read(&mut s, k + 1)
        })
        .collect();
    ms.sort_by(f64::total_cmp);
    ms
}

/// Section 6, Modbus: the PLC's register reads alone and while 16 clients sit idle and 16 send a
/// request one byte a second (issue 33: 16 idle ones locked the PLC out for 60 s): (p50 alone,
/// p50 during, p99 during), printed.
pub fn modbus_under_lockout() -> (f64, f64, f64) {
    let dir = std::env::temp_dir().join(format!("workcell_bench_modbus_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    super::scratch::copy_tree(&super::root().join("calibration"), &dir);
    let cell_file = dir.join("cells/demo.toml");
    let text = std::fs::read_to_string(&cell_file).expect("cell");
    std::fs::write(&cell_file, format!("{text}\n[modbus]\ncamera = \"station\"\n")).expect("cell");
    let cell = workcell::config::Cell::load(&cell_file).expect("modbus cell");
    let settings = workcell::service::Settings {
        workers: 2,
        access_log: false,
        ..Default::default()
    };
    let st = workcell::http::AppState::new(cell, settings).expect("state");
    let (addr, rt) = super::serve_on_loopback(|listener| async move {
        let _ = workcell::modbus::serve(listener, st.service().clone()).await;
    });
    let alone = modbus_reads(addr);
    let stop = Arc::new(AtomicBool::new(false));
    let mut threads = Vec::new();
    for k in 0..32 {
        let stop = stop.clone();
        threads.push(std::thread::spawn(move || {
            let request = [0u8, 1, 0, 0, 0, 6, 1, 3, 0, 0, 0, 4];
            while !stop.load(Ordering::Relaxed) {
                let Ok(mut s) = TcpStream::connect(addr) else {
                    return;
                };
                for b in request.iter().take(if k % 2 == 0 { 0 } else { request.len() }) {
                    if stop.load(Ordering::Relaxed) || s.write_all(&[*b]).is_err() {
                        break;
                    }
                    std::thread::sleep(Duration::from_secs(1));
                }
                while !stop.load(Ordering::Relaxed) && s.peer_addr().is_ok() && k % 2 == 0 {
                    std::thread::sleep(Duration::from_millis(50));
                    let mut b = [0u8; 1];
                    s.set_read_timeout(Some(Duration::from_millis(1))).ok();
                    if matches!(s.read(&mut b), Ok(0)) {
                        break;
                    }
                }
            }
        }));
    }
    std::thread::sleep(Duration::from_millis(500));
    let during = modbus_reads(addr);
    stop.store(true, Ordering::Relaxed);
    for t in threads {
        let _ = t.join();
    }
    rt.shutdown_background();
    let _ = std::fs::remove_dir_all(&dir);
    let (a, d, d99) = summary(&alone, &during);
    println!(
        "Modbus read by the PLC, a new connection each, while 16 clients sit idle and 16 trickle a request a byte a second (reconnecting when closed): p50 alone {a:.2} ms, during {d:.2} ms ({:.2}×), p99 during {d99:.2} ms, {PICKS} reads each",
        d / a
    );
    (a, d, d99)
}
