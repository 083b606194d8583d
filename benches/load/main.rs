//! Load generator on loopback, bounded in count (300 + 10 × 480 requests) and time: `/v1/pick` on
//! the 1280×720 demo PNG (1 tag, 3 parts) against the real server (axum on 127.0.0.1, an ephemeral
//! port).
//!
//! 1. Latency: one client, sequential keep-alive requests, the default 2 workers → p50, p90, p99.
//! 2. Throughput: 1 and 2 workers, 4 clients each (enough to keep the pool busy), 5 rounds in
//!    alternating order → requests/s and the median ratio.
//! 3. The same pipeline in-process on 1 and 2 threads: the machine's own ceiling for the ratio.
//! 4. `/v1/pick` latency alone and while the adversarial corpus (`tests/support/adversarial.rs`)
//!    replays on other connections, 5 passes (`LOAD_ONLY=adversarial` runs this part alone).
//! 5. The journal's cost: 10,000 journaled picks against 10,000 without, in alternating blocks, in a
//!    SQLite file and in a PostgreSQL server started for it (`LOAD_ONLY=journal` runs this part
//!    alone, `LOAD_JOURNAL=sqlite|postgres` one backend).
//! 6. A pick with the token, alone and under issue 33's lock-out cases: slow 32 MiB bodies, 256
//!    half request heads reopened as they are closed, a `fresh=1` PLC loop (`load/lockout.rs`;
//!    `LOAD_ONLY=lockout` runs this part alone); and a PLC's Modbus reads alone and while 16
//!    clients sit idle and 16 trickle a request.
//!
//! Run with `cargo bench --bench load` (or `make bench`). Prints a table and one JSON line.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::path::PathBuf;
use std::time::{Duration, Instant};
use workcell::config::Cell;
use workcell::http::{router, AppState};
use workcell::service::Settings;

use workcell_test_support::{adversarial, postgres as pg, scratch};

mod lockout;

/// Passes over the adversarial corpus in section 4 (each about 45 requests).
const CORPUS_PASSES: usize = 5;

const WARMUP: usize = 10;
const LATENCY_REQUESTS: usize = 300;
const THROUGHPUT_REQUESTS: usize = 480;
const ROUNDS: usize = 5;
/// The `timings_ms` fields the throughput run averages.
const STAGES: [&str; 4] = ["total", "decode", "tags", "parts"];
const TIME_CAP: Duration = Duration::from_secs(60);

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Starts the service with `workers` on a background runtime; returns its address and the runtime.
fn start(workers: usize) -> (SocketAddr, tokio::runtime::Runtime) {
    start_with(workers, None)
}

/// As [`start`], journaling every answer into `journal` when given.
fn start_with(workers: usize, journal: Option<PathBuf>) -> (SocketAddr, tokio::runtime::Runtime) {
    let cell = Cell::load(&root().join("calibration/cells/demo.toml")).expect("demo cell");
    let st = AppState::new(
        cell,
        Settings {
            workers,
            // The generator measures the service, not its stderr.
            access_log: false,
            journal,
            ..Settings::default()
        },
    )
    .expect("state");
    serve_on_loopback(|listener| async move {
        let _ = axum::serve(listener, router(st)).await;
    })
}

/// A one-thread runtime serving `serve` on an ephemeral loopback port: the address and the runtime.
fn serve_on_loopback<F, Fut>(serve: F) -> (SocketAddr, tokio::runtime::Runtime)
where
    F: FnOnce(tokio::net::TcpListener) -> Fut,
    Fut: std::future::Future<Output = ()> + Send + 'static,
{
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .expect("runtime");
    let listener = rt
        .block_on(tokio::net::TcpListener::bind("127.0.0.1:0"))
        .expect("bind");
    let addr = listener.local_addr().expect("addr");
    rt.spawn(serve(listener));
    (addr, rt)
}

/// A minimal HTTP/1.1 keep-alive client for one route.
struct Client {
    reader: BufReader<TcpStream>,
    writer: TcpStream,
}

impl Client {
    fn connect(addr: SocketAddr) -> Client {
        let s = TcpStream::connect(addr).expect("connect");
        s.set_nodelay(true).ok();
        s.set_read_timeout(Some(Duration::from_secs(30))).ok();
        Client {
            reader: BufReader::new(s.try_clone().expect("clone")),
            writer: s,
        }
    }

    /// Posts `body` and returns the status and the response body's length.
    fn post(&mut self, path: &str, body: &[u8]) -> (u16, usize) {
        let (s, b) = self.post_body(path, body);
        (s, b.len())
    }

    /// Posts `body` and returns the status and the response body.
    fn post_body(&mut self, path: &str, body: &[u8]) -> (u16, Vec<u8>) {
        let head = format!(
            "POST {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: image/png\r\nContent-Length: {}\r\n\r\n",
            body.len()
        );
        self.writer.write_all(head.as_bytes()).expect("write");
        self.writer.write_all(body).expect("write");
        let mut line = String::new();
        self.reader.read_line(&mut line).expect("status line");
        let status: u16 = line
            .split_whitespace()
            .nth(1)
            .and_then(|s| s.parse().ok())
            .expect("status");
        let mut len = 0usize;
        loop {
            line.clear();
            self.reader.read_line(&mut line).expect("header");
            let l = line.trim_end();
            if l.is_empty() {
                break;
            }
            if let Some((k, v)) = l.split_once(':') {
                if k.eq_ignore_ascii_case("content-length") {
                    len = v.trim().parse().expect("content-length");
                }
            }
        }
        let mut buf = vec![0u8; len];
        self.reader.read_exact(&mut buf).expect("body");
        (status, buf)
    }
}

/// A `timings_ms` field of a pick answer, found without parsing the whole JSON (the generator shares
/// the machine's two cores with the service, so it keeps its own work small).
fn stage_ms(body: &[u8], stage: &str) -> f64 {
    let key = format!("\"{stage}\":");
    let key = key.as_bytes();
    body.windows(key.len())
        .rposition(|w| w == key)
        .and_then(|i| {
            let rest = &body[i + key.len()..];
            let end = rest.iter().position(|c| *c == b',' || *c == b'}')?;
            std::str::from_utf8(&rest[..end]).ok()?.trim().parse().ok()
        })
        .unwrap_or(0.0)
}

/// Sends one corpus case on its own connection; returns the status.
fn send_case(addr: SocketAddr, c: &adversarial::Case) -> u16 {
    let host = c
        .headers
        .iter()
        .find(|(k, _)| *k == "host")
        .map_or("127.0.0.1", |(_, v)| v.as_str());
    let mut head = format!("{} {} HTTP/1.1\r\nHost: {host}", c.method, c.uri);
    for (k, v) in c.headers.iter().filter(|(k, _)| *k != "host") {
        head += &format!("\r\n{k}: {v}");
    }
    if !c.content_type.is_empty() {
        head += &format!("\r\nContent-Type: {}", c.content_type);
    }
    status_of_request(addr, &head, &c.body)
}

/// One request on its own connection — `head` is its request line and headers without the last
/// line break; `Content-Length` and `Connection: close` are added — and its status (0 when no
/// answer came).
fn status_of_request(addr: SocketAddr, head: &str, body: &[u8]) -> u16 {
    let Ok(mut s) = TcpStream::connect(addr) else {
        return 0;
    };
    s.set_read_timeout(Some(Duration::from_secs(30))).ok();
    let req = format!(
        "{head}\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
        body.len()
    );
    // A refusal may come before the body is read (and the write then fail): read it all the same.
    let _ = s.write_all(req.as_bytes()).and_then(|_| s.write_all(body));
    let mut answer = Vec::new();
    let _ = s.read_to_end(&mut answer);
    String::from_utf8_lossy(&answer)
        .split_whitespace()
        .nth(1)
        .and_then(|v| v.parse().ok())
        .unwrap_or(0)
}

/// Section 4: `/v1/pick` latency alone and while the adversarial corpus replays on other connections (the
/// issue-12 goal: within 2× of its latency alone). Returns (p50 alone, p50 during, p99 during).
fn under_adversarial_load(png: &[u8]) -> (f64, f64, f64) {
    let (addr, rt) = start(2);
    let cases = adversarial::cases(&root());
    let mut c = Client::connect(addr);
    for _ in 0..WARMUP {
        c.post("/v1/pick", png);
    }
    let mut alone = Vec::new();
    for _ in 0..100 {
        let t = Instant::now();
        assert_eq!(c.post("/v1/pick", png).0, 200);
        alone.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let done = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let attacker = {
        let done = done.clone();
        std::thread::spawn(move || {
            for _ in 0..CORPUS_PASSES {
                for case in &cases {
                    let s = send_case(addr, case);
                    assert_eq!(s, case.status, "{}", case.name);
                }
            }
            done.store(true, std::sync::atomic::Ordering::Relaxed);
        })
    };
    let mut during = Vec::new();
    while !done.load(std::sync::atomic::Ordering::Relaxed) {
        let t = Instant::now();
        assert_eq!(c.post("/v1/pick", png).0, 200, "picks keep answering");
        during.push(t.elapsed().as_secs_f64() * 1e3);
    }
    attacker.join().expect("corpus");
    drop(c);
    rt.shutdown_background();
    alone.sort_by(f64::total_cmp);
    during.sort_by(f64::total_cmp);
    let (a, d, d99) = (
        percentile(&alone, 0.5),
        percentile(&during, 0.5),
        percentile(&during, 0.99),
    );
    println!(
        "/v1/pick under the adversarial corpus ({} cases × {CORPUS_PASSES}, 2 workers): p50 alone {a:.1} ms, during {d:.1} ms ({:.2}×), p99 during {d99:.1} ms over {} picks",
        adversarial::cases(&root()).len(),
        d / a,
        during.len()
    );
    (a, d, d99)
}

/// Requests per side of the journal comparison (each journaled: 10,000 writes).
const JOURNAL_REQUESTS: usize = 10_000;
/// Requests per block: the two servers take turns, so a drift of the host's speed hits both.
const JOURNAL_BLOCK: usize = 250;

/// CPU seconds each live thread named `journal` (a journal's writer) has used, by thread id.
fn journal_writer_cpu_s() -> std::collections::HashMap<String, f64> {
    let tick = 100.0; // USER_HZ on Linux
    let mut out = std::collections::HashMap::new();
    for t in std::fs::read_dir("/proc/self/task")
        .into_iter()
        .flatten()
        .flatten()
    {
        let comm = std::fs::read_to_string(t.path().join("comm")).unwrap_or_default();
        if comm.trim() != "journal" {
            continue;
        }
        let stat = std::fs::read_to_string(t.path().join("stat")).unwrap_or_default();
        // Fields after the `(comm)`: state is the 3rd field, utime the 14th, stime the 15th.
        let rest = stat.rsplit_once(')').map(|(_, r)| r).unwrap_or("");
        let f: Vec<f64> = rest
            .split_whitespace()
            .map(|v| v.parse().unwrap_or(0.0))
            .collect();
        if f.len() > 12 {
            out.insert(
                t.file_name().to_string_lossy().into_owned(),
                (f[11] + f[12]) / tick,
            );
        }
    }
    out
}

/// Section 5 for the backends `LOAD_JOURNAL` names (`sqlite`, `postgres`; unset: both).
fn journal_sections(png: &[u8]) {
    let only = std::env::var("LOAD_JOURNAL").ok();
    for backend in ["sqlite", "postgres"] {
        if only.as_deref().is_none_or(|o| o == backend) {
            with_and_without_journal(png, backend);
        }
    }
}

/// Section 5, the journal's cost: two servers (2 workers each), one journaling every answer into a fresh
/// SQLite file or a fresh database of a PostgreSQL server started for it (`backend`), one not; one
/// sequential client alternates blocks between them until each has answered `JOURNAL_REQUESTS`;
/// latency p50 / p99 of each, and the rows in the journal afterwards.
fn with_and_without_journal(png: &[u8], backend: &str) {
    let file = std::env::temp_dir().join(format!("workcell_load_journal_{}.sqlite", std::process::id()));
    for ext in ["", "-wal", "-shm"] {
        let _ = std::fs::remove_file(format!("{}{ext}", file.display()));
    }
    let server = (backend == "postgres").then(|| pg::PgServer::start("load"));
    let at = match &server {
        Some(s) => PathBuf::from(s.database("plant")),
        None => file.clone(),
    };
    let cpu_before = journal_writer_cpu_s();
    let (with_addr, with_rt) = start_with(2, Some(at.clone()));
    let (without_addr, without_rt) = start(2);
    let (mut cw, mut co) = (Client::connect(with_addr), Client::connect(without_addr));
    for _ in 0..WARMUP {
        co.post("/v1/pick", png);
    }
    let (mut lw, mut lo) = (
        Vec::with_capacity(JOURNAL_REQUESTS),
        Vec::with_capacity(JOURNAL_REQUESTS),
    );
    let mut block = 0;
    while lw.len() < JOURNAL_REQUESTS || lo.len() < JOURNAL_REQUESTS {
        let (c, lat) = if block % 2 == 0 {
            (&mut cw, &mut lw)
        } else {
            (&mut co, &mut lo)
        };
        for _ in 0..JOURNAL_BLOCK {
            let t = Instant::now();
            assert_eq!(c.post("/v1/pick", png).0, 200, "demo pick must succeed");
            lat.push(t.elapsed().as_secs_f64() * 1e3);
        }
        block += 1;
    }
    drop((cw, co));
    // Let the writer drain its queue (at most a minute), then count the rows.
    let reader = workcell::journal::Journal::open_read(&at).expect("journal");
    let mut rows = 0;
    for _ in 0..600 {
        rows = reader.count().expect("journal count");
        if rows >= lw.len() as u64 {
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let writer_cpu_s: f64 = journal_writer_cpu_s()
        .iter()
        .map(|(tid, s)| s - cpu_before.get(tid).copied().unwrap_or(0.0))
        .sum();
    with_rt.shutdown_background();
    without_rt.shutdown_background();
    for l in [&mut lw, &mut lo] {
        l.sort_by(f64::total_cmp);
    }
    let (w50, w99, o50, o99) = (
        percentile(&lw, 0.5),
        percentile(&lw, 0.99),
        percentile(&lo, 0.5),
        percentile(&lo, 0.99),
    );
    let size = match &server {
        Some(s) => s.sql("plant", "SELECT pg_total_relation_size('workcell.answers')")[0][0]
            .as_deref()
            .and_then(|v| v.parse::<u64>().ok())
            .unwrap_or(0),
        None => {
            std::fs::metadata(&file).map(|m| m.len()).unwrap_or(0)
                + std::fs::metadata(format!("{}-wal", file.display()))
                    .map(|m| m.len())
                    .unwrap_or(0)
        }
    };
    println!(
        "/v1/pick with the {backend} journal, {} requests: p50 {w50:.2} ms, p99 {w99:.2} ms; without: p50 {o50:.2} ms, p99 {o99:.2} ms; p99 ratio {:.3}; {rows} rows in the journal ({:.1} MB); the writer thread's CPU {:.0} µs a row",
        lw.len(),
        w99 / o99,
        size as f64 / 1e6,
        writer_cpu_s * 1e6 / rows.max(1) as f64
    );
    for ext in ["", "-wal", "-shm"] {
        let _ = std::fs::remove_file(format!("{}{ext}", file.display()));
    }
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    let i = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

fn main() {
    // `cargo bench` passes `--bench`; a name filter that is not ours skips this bench.
    if std::env::args()
        .skip(1)
        .any(|a| !a.starts_with('-') && !"load".contains(a.as_str()))
    {
        return;
    }
    let png = std::fs::read(root().join("images/demo/scene_1_0000.png")).expect("demo image");
    // Under `cargo test --all-targets` (no `--bench`): check the generator against the server once.
    if !std::env::args().any(|a| a == "--bench") {
        let (addr, rt) = start(1);
        let (status, len) = Client::connect(addr).post("/v1/pick", &png);
        rt.shutdown_background();
        assert!(status == 200 && len > 0, "pick answered {status}");
        println!("load: smoke run only (use `cargo bench --bench load`)");
        return;
    }
    let started = Instant::now();
    // `LOAD_ONLY=adversarial` runs section 4 alone, `LOAD_ONLY=journal` section 5.
    if std::env::var("LOAD_ONLY").as_deref() == Ok("adversarial") {
        under_adversarial_load(&png);
        return;
    }
    if std::env::var("LOAD_ONLY").as_deref() == Ok("journal") {
        journal_sections(&png);
        return;
    }
    if std::env::var("LOAD_ONLY").as_deref() == Ok("lockout") {
        lockout::under_lockout(&png);
        lockout::modbus_under_lockout();
        return;
    }

    // 1. Latency, sequential.
    let (addr, rt) = start(2);
    let mut c = Client::connect(addr);
    for _ in 0..WARMUP {
        assert_eq!(c.post("/v1/pick", &png).0, 200, "demo pick must succeed");
    }
    let mut lat = Vec::with_capacity(LATENCY_REQUESTS);
    for _ in 0..LATENCY_REQUESTS {
        let t = Instant::now();
        let (s, _) = c.post("/v1/pick", &png);
        lat.push(t.elapsed().as_secs_f64() * 1e3);
        assert_eq!(s, 200);
        if started.elapsed() > TIME_CAP {
            break;
        }
    }
    drop(c);
    rt.shutdown_background();
    lat.sort_by(f64::total_cmp);
    let (p50, p90, p99) = (
        percentile(&lat, 0.5),
        percentile(&lat, 0.9),
        percentile(&lat, 0.99),
    );
    println!(
        "/v1/pick latency, 1 client, {} requests: p50 {p50:.1} ms, p90 {p90:.1} ms, p99 {p99:.1} ms, max {:.1} ms",
        lat.len(),
        lat[lat.len() - 1]
    );

    // 2. Throughput with 1 and 2 workers.
    // ROUNDS rounds of (1 worker, 2 workers), the order alternating so that a drift of the shared
    // host's speed does not favour one side; the ratio reported is the median of the rounds' ratios.
    let mut rounds: Vec<[f64; 2]> = Vec::new();
    for round in 0..ROUNDS {
        let mut rps = [0.0f64; 2];
        let order = if round % 2 == 0 { [1usize, 2] } else { [2, 1] };
        for workers in order {
            let (addr, rt) = start(workers);
            let clients = 4;
            let per = THROUGHPUT_REQUESTS / clients;
            // Warm every worker's detector and allocator.
            let mut w = Client::connect(addr);
            for _ in 0..WARMUP {
                w.post("/v1/pick", &png);
            }
            drop(w);
            let t = Instant::now();
            let handles: Vec<_> = (0..clients)
                .map(|_| {
                    let png = png.clone();
                    std::thread::spawn(move || {
                        let mut c = Client::connect(addr);
                        let (mut ok, mut worker_ms) = (0, [0.0; 4]);
                        for _ in 0..per {
                            let (s, b) = c.post_body("/v1/pick", &png);
                            if s == 200 {
                                ok += 1;
                                for (acc, stage) in worker_ms.iter_mut().zip(STAGES) {
                                    *acc += stage_ms(&b, stage);
                                }
                            }
                        }
                        (ok, worker_ms)
                    })
                })
                .collect();
            let (ok, worker_ms) =
                handles
                    .into_iter()
                    .map(|h| h.join().expect("client"))
                    .fold((0usize, [0.0f64; 4]), |a, b| {
                        (
                            a.0 + b.0,
                            [a.1[0] + b.1[0], a.1[1] + b.1[1], a.1[2] + b.1[2], a.1[3] + b.1[3]],
                        )
                    });
            let secs = t.elapsed().as_secs_f64();
            rt.shutdown_background();
            assert_eq!(ok, per * clients, "every request must succeed");
            let r = ok as f64 / secs;
            println!(
            "/v1/pick throughput, {workers} worker(s), {clients} clients, {ok} requests: {r:.1} req/s (per request: pipeline {:.1} ms = decode {:.1} + tags {:.1} + parts {:.1} + …)",
            worker_ms[0] / ok as f64,
            worker_ms[1] / ok as f64,
            worker_ms[2] / ok as f64,
            worker_ms[3] / ok as f64,
        );
            rps[workers - 1] = r;
        }
        rounds.push(rps);
    }
    // 3. The machine's own ceiling: the same pipeline in-process (no HTTP, no generator) on 1 and 2
    // threads. The service's ratio can only approach this one.
    let cell = Cell::load(&root().join("calibration/cells/demo.toml")).expect("demo cell");
    let per_thread = 60;
    let mut inproc = Vec::new();
    for threads in [1usize, 2] {
        let t = Instant::now();
        std::thread::scope(|sc| {
            for _ in 0..threads {
                sc.spawn(|| {
                    let mut det = workcell::vision::TagDetector::new(&cell.tags.detector).expect("detector");
                    for _ in 0..per_thread {
                        let img = workcell::vision::image::decode_checked(&png, cell.vision.max_pixels)
                            .expect("png");
                        let plan = workcell::pick::plan_pick(&cell, &mut det, &img, &Default::default())
                            .expect("plan");
                        assert_eq!(plan.status, workcell::pick::Status::Ok);
                    }
                });
            }
        });
        inproc.push((threads * per_thread) as f64 / t.elapsed().as_secs_f64());
    }
    println!(
        "in-process pipeline (no HTTP): 1 thread {:.1}/s, 2 threads {:.1}/s: {:.2}×",
        inproc[0],
        inproc[1],
        inproc[1] / inproc[0]
    );
    let mut ratios: Vec<f64> = rounds.iter().map(|r| r[1] / r[0]).collect();
    ratios.sort_by(f64::total_cmp);
    let ratio = ratios[ROUNDS / 2];
    let rps = rounds
        .iter()
        .find(|r| r[1] / r[0] == ratio)
        .copied()
        .unwrap_or(rounds[0]);
    println!("throughput ratio 2 workers / 1 worker, per round: {ratios:.2?}; median {ratio:.2}×");
    let (alone, during, during99) = under_adversarial_load(&png);
    let (lock_alone, lock_during, lock_99) = lockout::under_lockout(&png);
    let (mb_alone, mb_during, mb_99) = lockout::modbus_under_lockout();
    println!(
        "{}",
        serde_json::json!({"inprocess_ratio": inproc[1] / inproc[0], "p50_ms": p50, "p90_ms": p90, "p99_ms": p99, "rps_1_worker": rps[0], "rps_2_workers": rps[1], "ratio": ratio, "adversarial_p50_alone_ms": alone, "adversarial_p50_during_ms": during, "adversarial_p99_during_ms": during99, "lockout_p50_alone_ms": lock_alone, "lockout_p50_during_ms": lock_during, "lockout_p99_during_ms": lock_99, "modbus_lockout_p50_alone_ms": mb_alone, "modbus_lockout_p50_during_ms": mb_during, "modbus_lockout_p99_during_ms": mb_99})
    );
    journal_sections(&png);
}
