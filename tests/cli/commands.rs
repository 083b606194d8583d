//! The `workcell` binary: JSON on stdout, exit codes (0 ok, 1 no answer, 2 bad input), and the
//! HTTP liveness route through the router and a real listener.

use std::io::{Read, Write};
use std::process::{Command, Output};
use workcell_test_support::scratch;

fn workcell(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_workcell"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("binary runs")
}

fn json(out: &Output) -> serde_json::Value {
    serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&out.stdout)))
}

#[test]
fn fk_prints_matrix_position_rpy_quat() {
    let out = workcell(&["fk", "--robot", "niku6", "--joints-deg", "0,90,0,90,0,45"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v = json(&out);
    let m = v["matrix"].as_array().unwrap();
    assert_eq!(m.len(), 4);
    // EX2.26 in metres: p = (−5, 0, 30) in → (−0.127, 0, 0.762) m.
    let p = v["position_m"].as_array().unwrap();
    assert!((p[0].as_f64().unwrap() + 0.127).abs() < 1e-12 && (p[2].as_f64().unwrap() - 0.762).abs() < 1e-12);
    assert_eq!(v["quat_xyzw"].as_array().unwrap().len(), 4);
    assert_eq!(v["rpy_deg"].as_array().unwrap().len(), 3);
}

#[test]
fn ik_round_trips_fk_through_the_cli() {
    let fk = json(&workcell(&[
        "fk",
        "--robot",
        "puma560",
        "--joints-deg",
        "10,40,-60,30,45,-20",
    ]));
    let matrix = serde_json::to_string(&fk["matrix"]).unwrap();
    let out = workcell(&[
        "ik",
        "--robot",
        "puma560",
        "--matrix",
        &matrix,
        "--current-deg",
        "10,40,-60,30,45,-20",
    ]);
    assert!(out.status.success());
    let v = json(&out);
    assert_eq!(v["solver"], "closed_form");
    let best: Vec<f64> = v["solutions"][0]["joints_deg"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    for (a, b) in best.iter().zip([10.0, 40.0, -60.0, 30.0, 45.0, -20.0]) {
        assert!((a - b).abs() < 1e-6, "{best:?}");
    }
    assert!(v["solutions"][0]["within_limits"].as_bool().unwrap());
    // A path to a robot file works like a name.
    let out = workcell(&[
        "ik",
        "--robot",
        "calibration/robots/puma560.toml",
        "--matrix",
        &matrix,
    ]);
    assert!(out.status.success());
}

#[test]
fn bad_input_exits_2_with_one_line_error() {
    let cases: [&[&str]; 6] = [
        &["ik", "--robot", "puma560", "--matrix", "[[1,0,0],[0,1,0]]"],
        &[
            "ik",
            "--robot",
            "puma560",
            "--matrix",
            "[[2,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]",
        ],
        &["ik", "--robot", "puma560", "--matrix", "not json"],
        &[
            "ik",
            "--robot",
            "no_such_robot",
            "--matrix",
            "[[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]",
        ],
        &["fk", "--robot", "puma560", "--joints-deg", "1,2,3"],
        &["fk", "--robot", "puma560", "--joints-deg", "1,2,3,4,5,nan"],
    ];
    for args in cases {
        let out = workcell(args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
        assert!(err.starts_with("error: "), "{err}");
    }
}

#[test]
fn unreachable_exits_1_with_reason_and_numbers() {
    let out = workcell(&[
        "ik",
        "--robot",
        "puma560",
        "--matrix",
        "[[1,0,0,3],[0,1,0,0],[0,0,1,0],[0,0,0,1]]",
    ]);
    assert_eq!(out.status.code(), Some(1));
    let v = json(&out);
    assert_eq!(v["error"]["code"], "UNREACHABLE");
    assert!(
        v["error"]["details"]["wrist_distance_m"].as_f64().unwrap()
            > v["error"]["details"]["reach_max_m"].as_f64().unwrap()
    );
}

#[test]
fn serve_answers_healthz_on_a_real_port() {
    // Pick a free port, start the server, poll /healthz, then stop it.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let bind = format!("127.0.0.1:{port}");
    let mut child = Command::new(env!("CARGO_BIN_EXE_workcell"))
        .args(["serve", "--bind", &bind])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let mut body = String::new();
    for _ in 0..100 {
        if let Ok(mut s) = std::net::TcpStream::connect(&bind) {
            s.write_all(b"GET /healthz HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n\r\n")
                .unwrap();
            s.read_to_string(&mut body).unwrap();
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let _ = child.kill();
    let _ = child.wait();
    assert!(body.starts_with("HTTP/1.1 200"), "{body}");
    assert!(body.contains("\"status\":\"ok\""), "{body}");
}

#[test]
fn fuzzy_and_grip_commands() {
    let out = workcell(&[
        "fuzzy",
        "--rules",
        "tests/fuzzy/ex12_1.toml",
        "--input",
        "distance=4.3",
        "--input",
        "speed=2.75",
        "--explain",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v = json(&out);
    assert!((v["outputs"]["resistance"].as_f64().unwrap() - 45.294_117_647).abs() < 1e-6);
    assert_eq!(v["explanation"]["rules"].as_array().unwrap().len(), 12);
    let out = workcell(&[
        "fuzzy",
        "--rules",
        "tests/fuzzy/tipper.fis",
        "--input",
        "service=5",
        "--input",
        "food=5",
    ]);
    assert!((json(&out)["outputs"]["tip"].as_f64().unwrap() - 15.0).abs() < 1e-9);
    let out = workcell(&[
        "fuzzy",
        "--rules",
        "tests/fuzzy/ex12_1.toml",
        "--input",
        "distance=4.3",
    ]);
    assert_eq!(out.status.code(), Some(2), "missing input");
    let out = workcell(&[
        "grip",
        "--width-m",
        "0.03",
        "--mass-kg",
        "0.5",
        "--fragility",
        "0.1",
        "--confidence",
        "0.9",
    ]);
    assert!(out.status.success());
    let v = json(&out);
    assert!(v["opening_m"].as_f64().unwrap() > 0.03 && v["force_n"].as_f64().unwrap() > 0.0);
    let out = workcell(&[
        "grip",
        "--width-m",
        "0.5",
        "--mass-kg",
        "0.5",
        "--fragility",
        "0.1",
        "--confidence",
        "0.9",
    ]);
    assert_eq!(out.status.code(), Some(1));
    assert_eq!(json(&out)["error"]["code"], "PART_TOO_WIDE");
}

#[test]
fn unknown_family_board_robot_and_bad_cell_keys_exit_2_with_their_codes() {
    let img = "images/demo/scene_1_0000.png";
    // A cell with one bad key, beside the shipped ones so its relative paths still resolve.
    let cells = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("calibration/cells");
    let demo = std::fs::read_to_string(cells.join("demo.toml")).unwrap();
    let bad_cell = cells.join(format!("bad-key-{}.toml", std::process::id()));
    std::fs::write(
        &bad_cell,
        demo.replace("threshold = ", "threshold = \"fancy\"\n# was "),
    )
    .unwrap();
    let bad = bad_cell.to_str().unwrap();
    let cases: [(&[&str], &str); 5] = [
        (&["locate", img, "--family", "tag99h99"], "UNKNOWN_TAG_FAMILY"),
        (
            &["calibrate", "plane", img, "--board", "aruco_grid"],
            "UNKNOWN_BOARD",
        ),
        (
            &[
                "calibrate",
                "plane",
                img,
                "--board",
                "apriltag_grid",
                "--family",
                "tag99h99",
            ],
            "UNKNOWN_TAG_FAMILY",
        ),
        (
            &["fk", "--robot", "nosuchbot", "--joints-deg", "0,0,0,0,0,0"],
            "UNKNOWN_ROBOT",
        ),
        (&["pick", img, "--cell", bad], "BAD_CONFIG"),
    ];
    for (args, code) in cases {
        let out = workcell(args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.starts_with(&format!("error: {code}: ")), "{args:?}: {err}");
    }
    let out = workcell(&["pick", img, "--cell", bad]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("vision.threshold"));
    let _ = std::fs::remove_file(&bad_cell);
}

/// A scratch directory for test `tag`.
fn scratch(tag: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("workcell_cli_{tag}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn the_regression_set_meets_the_accuracy_targets_whatever_the_jobs_and_shards() {
    // images/regression: 51 rendered images with truth (two random-placement looks, the tagged
    // plate), three requests that must be refused with their status.
    let d = scratch("batch");
    let p = |n: &str| d.join(n).display().to_string();
    let one = workcell(&[
        "batch",
        "images/regression",
        "--jobs",
        "1",
        "--no-timings",
        "--out",
        &p("j1.jsonl"),
    ]);
    assert!(
        one.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&one.stdout),
        String::from_utf8_lossy(&one.stderr)
    );
    let s = json(&one);
    assert!(s["images"].as_u64().unwrap() >= 50);
    assert_eq!(s["failed"], 0, "{s}");
    assert!(s["position_error_mm"]["max"].as_f64().unwrap() <= 1.0);
    assert!(s["rotation_error_deg"]["max"].as_f64().unwrap() <= 0.5);
    assert!(s["rotation_error_deg"]["n"].as_u64().unwrap() >= 5);
    assert_eq!(s["recognition_accuracy"], 1.0);
    assert_eq!(s["by_status"]["UNKNOWN_TARGET"], 2);
    assert_eq!(s["by_status"]["BAD_JOINTS"], 1);
    // Two jobs: the same bytes.
    let two = workcell(&[
        "batch",
        "images/regression",
        "--jobs",
        "2",
        "--no-timings",
        "--out",
        &p("j2.jsonl"),
    ]);
    assert!(two.status.success());
    let j1 = std::fs::read(p("j1.jsonl")).unwrap();
    assert_eq!(
        j1,
        std::fs::read(p("j2.jsonl")).unwrap(),
        "--jobs changed the lines"
    );
    // Three shards merged: the single run, byte for byte.
    for k in 0..3 {
        let out = workcell(&[
            "batch",
            "images/regression",
            "--jobs",
            "1",
            "--no-timings",
            "--shard",
            &format!("{k}/3"),
            "--out",
            &p(&format!("s{k}.jsonl")),
        ]);
        assert!(out.status.success());
    }
    let merged = workcell(&[
        "batch",
        "--merge",
        &p("s0.jsonl"),
        &p("s1.jsonl"),
        &p("s2.jsonl"),
        "--out",
        &p("m.jsonl"),
    ]);
    assert!(
        merged.status.success(),
        "{}",
        String::from_utf8_lossy(&merged.stderr)
    );
    assert!(
        std::fs::read(p("m.jsonl")).unwrap() == j1,
        "merged shards differ from the single run"
    );
    let mut single = s.clone();
    for k in ["jobs", "stopped"] {
        single.as_object_mut().unwrap().remove(k);
    }
    assert_eq!(json(&merged), single, "the merged summary is the single run's");
    // A run compared with itself: nothing changed; with an image made to fail: a regression, exit 1.
    let same = workcell(&["batch", "--compare", &p("j1.jsonl"), &p("j2.jsonl")]);
    assert!(same.status.success());
    assert_eq!(json(&same)["changes"].as_array().unwrap().len(), 0);
    let text = String::from_utf8(j1).unwrap();
    let first = text
        .lines()
        .next()
        .unwrap()
        .replacen("\"pass\":true", "\"pass\":false", 1);
    let worse: String = std::iter::once(first.as_str())
        .chain(text.lines().skip(1))
        .map(|l| format!("{l}\n"))
        .collect();
    std::fs::write(p("worse.jsonl"), worse).unwrap();
    let reg = workcell(&["batch", "--compare", &p("j1.jsonl"), &p("worse.jsonl")]);
    assert_eq!(reg.status.code(), Some(1));
    assert_eq!(json(&reg)["regressions"], 1);
    // The eye-in-hand part: 16 images from two capture poses (the sidecars' capture joints).
    let eih = workcell(&[
        "batch",
        "images/regression/eye_in_hand",
        "--jobs",
        "2",
        "--no-timings",
    ]);
    assert!(eih.status.success(), "{}", String::from_utf8_lossy(&eih.stdout));
    let e = json(&eih);
    assert!(e["images"].as_u64().unwrap() >= 16);
    assert_eq!(e["failed"], 0);
    assert!(e["position_error_mm"]["max"].as_f64().unwrap() <= 1.0);
    assert!(e["rotation_error_deg"]["max"].as_f64().unwrap_or(0.0) <= 0.5);
    assert_eq!(e["recognition_accuracy"], 1.0);
    assert_eq!(e["by_status"]["BAD_JOINTS"], 1);
    // A bad set is exit 2.
    let bad = workcell(&["batch", &p("nothing-here")]);
    assert_eq!(bad.status.code(), Some(2));
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn a_batch_line_fails_on_a_wrong_expectation_and_the_run_exits_1() {
    let d = scratch("expect");
    for f in ["scene_11_0000.jpg", "scene_11_0000.json"] {
        std::fs::copy(format!("images/regression/{f}"), d.join(f)).unwrap();
    }
    let cell = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("calibration/cells/demo.toml");
    std::fs::write(
        d.join("set.toml"),
        format!(
            "cell = \"{}\"\n[[images]]\nname = \"scene_11_0000.jpg\"\nexpect = \"NO_TARGET\"\n",
            cell.display()
        ),
    )
    .unwrap();
    let out = workcell(&[
        "batch",
        d.to_str().unwrap(),
        "--out",
        d.join("r.jsonl").to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(1));
    let line: serde_json::Value = serde_json::from_str(
        std::fs::read_to_string(d.join("r.jsonl"))
            .unwrap()
            .lines()
            .next()
            .unwrap(),
    )
    .unwrap();
    assert_eq!(line["pass"], false);
    assert_eq!(line["failures"][0], "status OK (expected NO_TARGET)");
    // With timings: each stage's time per image, and in the summary.
    assert!(line["timings_ms"]["total"].as_f64().unwrap() > 0.0);
    assert!(json(&out)["time_ms"]["total"]["median"].as_f64().is_some());
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn the_batch_report_opens_in_headless_chromium_with_its_plots_drawn() {
    // A small set with one failure (a wrong expectation) so the report has every section.
    let d = scratch("report");
    for f in ["scene_11_0000", "scene_11_0006", "scene_12_0003"] {
        for ext in ["jpg", "json"] {
            std::fs::copy(
                format!("images/regression/{f}.{ext}"),
                d.join(format!("{f}.{ext}")),
            )
            .unwrap();
        }
    }
    let cell = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("calibration/cells/demo.toml");
    std::fs::write(
        d.join("set.toml"),
        format!(
            "cell = \"{}\"\n[[images]]\nname = \"scene_11_0006.jpg\"\nexpect = \"NO_TARGET\"\n",
            cell.display()
        ),
    )
    .unwrap();
    let report = d.join("report.html");
    let out = workcell(&["batch", d.to_str().unwrap(), "--report", report.to_str().unwrap()]);
    assert_eq!(
        out.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let html = std::fs::read_to_string(&report).unwrap();
    // Self-contained: no script, nothing fetched.
    for needle in ["<script", "http://", "https://", "src=\"/", "url("] {
        assert!(!html.contains(needle), "the report has `{needle}`");
    }
    assert_eq!(
        html.matches("<svg").count(),
        3,
        "position and rotation histograms, stage times"
    );
    assert!(
        html.matches("data:image/png;base64,").count() >= 3,
        "thumbnails of the failure and the largest errors"
    );
    assert!(html.contains("status OK (expected NO_TARGET)"));
    // Headless Chromium (Debian's): no console errors, and the plots are drawn: the screenshot has
    // far more pixels of the bar fill than the same page with its SVGs cut out.
    let with = bar_pixels(&report, &d.join("shot.png"));
    let mut bare = html.clone();
    while let (Some(a), Some(b)) = (bare.find("<svg"), bare.find("</svg>")) {
        bare.replace_range(a..b + 6, "");
    }
    let bare_path = d.join("bare.html");
    std::fs::write(&bare_path, bare).unwrap();
    let without = bar_pixels(&bare_path, &d.join("bare.png"));
    assert!(
        with > without + 2000,
        "plots blank: {with} bar pixels with them, {without} without"
    );
    std::fs::remove_dir_all(&d).ok();
}

/// Pixels of the report's bar fill (#1f5fa8, grey ≈ 84 by the BT.601 weights) on a headless Chromium
/// screenshot of `page`; fails on console output.
fn bar_pixels(page: &std::path::Path, shot: &std::path::Path) -> usize {
    let run = Command::new("chromium")
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--enable-logging=stderr",
            "--v=0",
            "--hide-scrollbars",
            "--window-size=1200,1400",
            &format!("--screenshot={}", shot.display()),
            &format!("file://{}", page.display()),
        ])
        .output()
        .expect("chromium (Debian's; scripts/install-deps.sh installs it)");
    let log = String::from_utf8_lossy(&run.stderr);
    assert!(
        !log.contains("CONSOLE") && !log.contains("Uncaught"),
        "console output: {log}"
    );
    let png = std::fs::read(shot).unwrap_or_else(|e| panic!("no screenshot ({e}): {log}"));
    let img = workcell::vision::decode_grey(&png).unwrap();
    assert_eq!((img.width, img.height), (1200, 1400));
    img.data.iter().filter(|&&g| (82..=86).contains(&g)).count()
}

#[test]
fn a_reference_of_the_empty_table_makes_difference_segmentation_and_the_overlay_shows_it() {
    // Frames of the empty table under uneven light → `calibrate background` → a cell with
    // `threshold = "difference"` → `analyze --overlay`: every part recognised, the method named, the
    // mask tinted in the overlay.
    use workcell::sim::render::{render, Look, Placement, Stage};
    let d = scratch("background");
    let cal = d.join("calibration");
    scratch::copy_tree(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("calibration"),
        &cal,
    );
    let demo = cal.join("cells/demo.toml");
    let cell = workcell::config::Cell::load(&demo).unwrap();
    let stage = Stage::of(&cell).unwrap();
    let look = Look {
        gradient: 0.0,
        light_gradient: 110.0,
        vignetting: 20.0,
        plane_grey: 85.0,
        part_contrast: Some(30.0),
        ..Look::default()
    };
    let mut frames = Vec::new();
    for k in 0..3u64 {
        let (img, _) = render(&stage, &[], &[], &look, 500 + k).unwrap();
        let p = d.join(format!("empty_{k}.png"));
        std::fs::write(&p, workcell::vision::encode_png(&img).unwrap()).unwrap();
        frames.push(p.display().to_string());
    }
    let bg = cal.join("cells/background.png");
    let mut args = vec!["calibrate", "background"];
    args.extend(frames.iter().map(String::as_str));
    let bg_s = bg.display().to_string();
    args.extend(["--out", &bg_s]);
    let out = workcell(&args);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v = json(&out);
    assert_eq!(
        (v["frames"].as_u64(), v["width_px"].as_u64()),
        (Some(3), Some(1280))
    );
    // The renderer's noise is σ = 2 grey levels (quantised, then blurred by 0.7 px).
    let sigma = v["frame_noise_sigma"].as_f64().unwrap();
    assert!((0.5..2.5).contains(&sigma), "frame noise {sigma}");
    assert!(bg.exists());
    let text = std::fs::read_to_string(&demo).unwrap().replace(
        "threshold = \"otsu\"",
        "threshold = \"difference\"\nbackground = \"background.png\"",
    );
    let diff_cell = cal.join("cells/difference.toml");
    std::fs::write(&diff_cell, text).unwrap();
    let p = |part: &str, x: f64, y: f64, th: f64| Placement {
        part: part.into(),
        x_m: x,
        y_m: y,
        theta_deg: th,
    };
    let placements = [
        p("bracket", -0.05, 0.02, 20.0),
        p("washer", 0.04, -0.02, 0.0),
        p("wedge", 0.0, -0.04, 75.0),
    ];
    let (img, _) = render(&stage, &placements, &[], &look, 600).unwrap();
    let image = d.join("scene.png");
    std::fs::write(&image, workcell::vision::encode_png(&img).unwrap()).unwrap();
    let overlay = d.join("overlay.png");
    let out = workcell(&[
        "analyze",
        &image.display().to_string(),
        "--cell",
        &diff_cell.display().to_string(),
        "--overlay",
        &overlay.display().to_string(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v = json(&out);
    assert_eq!(v["segmentation"], "difference");
    let mut names: Vec<&str> = v["parts"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|p| p["recognition"]["part"].as_str())
        .collect();
    names.sort();
    assert_eq!(names, ["bracket", "washer", "wedge"], "{v}");
    assert!(
        v["blobs"]
            .as_array()
            .unwrap()
            .iter()
            .all(|b| b["verdict"] == "part"),
        "{v}"
    );
    // The overlay tints the mask orange (B < G < R): about the parts' area in pixels.
    let png = std::fs::read(&overlay).unwrap();
    let mut reader = png::Decoder::new(&png[..]).read_info().unwrap();
    let mut rgb = vec![0u8; reader.output_buffer_size()];
    reader.next_frame(&mut rgb).unwrap();
    assert_eq!(reader.info().color_type, png::ColorType::Rgb);
    assert_eq!(rgb.len(), 1280 * 720 * 3, "an RGB overlay");
    let tinted = rgb
        .chunks_exact(3)
        .filter(|p| p[0] as i32 > p[1] as i32 + 15 && p[1] as i32 > p[2] as i32 + 15)
        .count();
    let area: f64 = v["blobs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|b| b["area_px"].as_f64().unwrap())
        .sum();
    assert!(
        (tinted as f64) > 0.8 * area && (tinted as f64) < 1.3 * area,
        "{tinted} tinted pixels for {area} px of blobs"
    );
    // A reference of another size, and `difference` without one, are configuration errors.
    std::fs::write(
        &bg,
        workcell::vision::encode_png(&workcell::vision::GreyImage::new(64, 48, 80)).unwrap(),
    )
    .unwrap();
    let refused = |needle: &str| {
        let out = workcell(&[
            "analyze",
            &image.display().to_string(),
            "--cell",
            &diff_cell.display().to_string(),
        ]);
        let err = String::from_utf8_lossy(&out.stderr).into_owned();
        assert_eq!(out.status.code(), Some(2), "{err}");
        assert!(err.contains(needle), "{err}");
    };
    refused("vision.background");
    let text = std::fs::read_to_string(&diff_cell)
        .unwrap()
        .replace("background = \"background.png\"\n", "");
    std::fs::write(&diff_cell, text).unwrap();
    refused("BAD_CONFIG");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn tune_reports_the_fastest_detector_settings_that_still_find_every_tag() {
    // The demo image: one 20 mm tag on a plate, on a dark textured table.
    let out = workcell(&[
        "tune",
        "images/demo/scene_1_0000.png",
        "--cell",
        "calibration/cells/demo.toml",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v = json(&out);
    assert_eq!(v["reference_tags"], 1);
    let cands = v["candidates"].as_array().unwrap();
    // 5 decimations × 4 contrasts × (image, foreground, and two passes with a coarse pass at 4, 6
    // or 8 where that is at least twice the decimation: 3, 3, 3, 2, 1).
    assert_eq!(cands.len(), 4 * (5 * 2 + 3 + 3 + 3 + 2 + 1));
    let two_pass: Vec<_> = cands.iter().filter(|c| c["search"] == "candidates").collect();
    assert_eq!(two_pass.len(), 4 * 12);
    assert!(two_pass
        .iter()
        .all(|c| c["coarse_decimate"].as_f64().unwrap() >= 2.0 * c["decimate"].as_f64().unwrap()));
    assert!(cands
        .iter()
        .filter(|c| c["search"] != "candidates")
        .all(|c| c["coarse_decimate"].is_null()));
    let ms: Vec<f64> = cands.iter().map(|c| c["tags_ms"].as_f64().unwrap()).collect();
    assert!(ms.windows(2).all(|w| w[0] <= w[1]), "fastest first: {ms:?}");
    let rec = &v["recommended"];
    assert_eq!(rec["finds_every_tag"], true, "{v}");
    assert!(rec["max_corner_diff_px"].as_f64().unwrap() <= 0.1);
    // The first candidate that finds every tag is the recommendation; the demo cell's own settings
    // find the tag too, and the recommendation is no slower than them.
    let first_ok = cands.iter().find(|c| c["finds_every_tag"] == true).unwrap();
    assert_eq!(first_ok, rec);
    assert_eq!(v["current"]["finds_every_tag"], true);
    assert_eq!(v["current"]["search"], "foreground");
    assert!(rec["tags_ms"].as_f64().unwrap() <= v["reference"]["tags_ms"].as_f64().unwrap());
    // Bad input: no images is a usage error; a tolerance of 0 is BAD_ARGUMENT.
    let out = workcell(&[
        "tune",
        "images/demo/scene_1_0000.png",
        "--corner-tolerance-px",
        "0",
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("BAD_ARGUMENT"));
}

#[test]
fn a_tag_only_cell_is_a_camera_and_tags_and_cell_check_prints_it_resolved() {
    let cell = "calibration/cells/tags_only.toml";
    let text = std::fs::read_to_string(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(cell)).unwrap();
    let keys: Vec<&str> = text
        .lines()
        .filter(|l| !l.trim().is_empty() && !l.starts_with('#'))
        .collect();
    assert_eq!(
        keys,
        [
            "camera = \"../cameras/demo_1280x720.yaml\"",
            "[tags]",
            "default_size_m = 0.02"
        ]
    );
    let out = workcell(&["cell", "check", cell]);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r = json(&out);
    assert_eq!(r["plane"], serde_json::Value::Null);
    assert_eq!(r["part_analysis"], false);
    assert_eq!(r["robot"], serde_json::Value::Null);
    assert_eq!(r["camera"]["fx_px"], 1000.0);
    assert_eq!(r["tags"]["family"], "tag36h11");
    assert_eq!(r["tags"]["default_size_m"], 0.02);
    assert_eq!(r["tags"]["search"], "image");
    assert_eq!(r["vision"]["threshold"], "Otsu", "[vision] defaults filled in");
    // locate: the demo scene's tag, with a pose, and no part analysis at all.
    let out = workcell(&["locate", "images/demo/scene_1_0000.png", "--cell", cell]);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let l = json(&out);
    let ids: Vec<u64> = l["tags"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["id"].as_u64().unwrap())
        .collect();
    assert_eq!(ids, [5]);
    assert!(
        l["tags"][0]["pose"]["camera_from_tag"].is_array(),
        "{}",
        l["tags"][0]
    );
    assert_eq!(l["parts"].as_array().unwrap().len(), 0);
    assert_eq!(l["timings_ms"]["parts"], 0.0);
    // The demo cell places the same tag at the same point (same camera, same size; its plane prior
    // may pick the other IPPE rotation, which shares the translation to well under a millimetre).
    let demo = json(&workcell(&[
        "locate",
        "images/demo/scene_1_0000.png",
        "--cell",
        "calibration/cells/demo.toml",
    ]));
    let t5 = demo["tags"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["id"] == 5)
        .unwrap();
    for r in 0..3 {
        let (a, b) = (
            t5["pose"]["camera_from_tag"][r][3].as_f64().unwrap(),
            l["tags"][0]["pose"]["camera_from_tag"][r][3].as_f64().unwrap(),
        );
        assert!((a - b).abs() < 1e-3, "row {r}: {a} vs {b}");
    }
    // Parts without a plane cannot be measured: refused at load, with the key.
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("calibration/cells");
    let bad = dir.join(format!("parts-no-plane-{}.toml", std::process::id()));
    std::fs::write(
        &bad,
        format!("{text}parts = \"../parts.toml\"\n")
            .replace("[tags]\n", "")
            .replace("default_size_m = 0.02\n", ""),
    )
    .unwrap();
    let out = workcell(&["cell", "check", bad.to_str().unwrap()]);
    let _ = std::fs::remove_file(&bad);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.starts_with("error: BAD_CONFIG: ") && err.contains("camera_from_plane"),
        "{err}"
    );
}

#[test]
fn a_cell_stored_anywhere_finds_shipped_files_then_workcell_data() {
    let root = std::env::temp_dir().join(format!("workcell-search-{}", std::process::id()));
    let (cells, data) = (root.join("cells"), root.join("data"));
    std::fs::create_dir_all(&cells).unwrap();
    std::fs::create_dir_all(data.join("cameras")).unwrap();
    let shipped = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("calibration");
    // Only in $WORKCELL_DATA: a camera of its own name.
    std::fs::copy(
        shipped.join("cameras/demo_1280x720.yaml"),
        data.join("cameras/plant_cam.yaml"),
    )
    .unwrap();
    let cell = cells.join("line3.toml");
    let check = |text: &str, with_data: bool| {
        std::fs::write(&cell, text).unwrap();
        let mut c = Command::new(env!("CARGO_BIN_EXE_workcell"));
        c.args(["cell", "check", cell.to_str().unwrap()])
            .env_remove("WORKCELL_DATA");
        if with_data {
            c.env("WORKCELL_DATA", &data);
        }
        c.output().unwrap()
    };
    // Shipped files by their place in calibration/: camera, parts, the gripper and a shipped robot.
    let out = check(
        "camera = \"cameras/demo_1280x720.yaml\"\nparts = \"parts.toml\"\ncamera_from_plane = [[1,0,0,0],[0,1,0,0],[0,0,1,0.5],[0,0,0,1]]\n",
        false,
    );
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(json(&out)["parts"].as_array().unwrap().len() >= 2);
    // The data folder's camera: found with WORKCELL_DATA, a BAD_CONFIG naming the key without it.
    let text = "camera = \"cameras/plant_cam.yaml\"\n[tags]\ndefault_size_m = 0.03\n";
    assert_eq!(check(text, true).status.code(), Some(0));
    let out = check(text, false);
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(
        out.status.code() == Some(2) && err.contains("key `camera`"),
        "{err}"
    );
    // Beside the cell wins over both.
    std::fs::create_dir_all(cells.join("cameras")).unwrap();
    let mut yaml = std::fs::read_to_string(data.join("cameras/plant_cam.yaml")).unwrap();
    yaml = yaml.replacen("data: [ 1000.", "data: [ 1100.", 1);
    std::fs::write(cells.join("cameras/plant_cam.yaml"), yaml).unwrap();
    let out = check(text, true);
    assert_eq!(
        json(&out)["camera"]["fx_px"],
        1100.0,
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let _ = std::fs::remove_dir_all(&root);
}

// Tests of the library's internal helpers (moved from its `#[cfg(test)]` modules, so the library is
// built once for the suite, not a second time as its own unit-test binary).

mod batch_units {
    use std::path::PathBuf;
    use workcell::api::batch::{shard, ImageSpec, Item, Spread};

    #[test]
    fn spreads_use_the_nearest_rank() {
        let s = Spread::of((1..=20).map(f64::from).collect());
        assert_eq!(
            (s.n, s.median, s.p95, s.max),
            (20, Some(10.0), Some(19.0), Some(20.0))
        );
        assert_eq!(Spread::of(vec![]).median, None);
    }

    #[test]
    fn shards_partition_the_items_in_order() {
        let items: Vec<Item> = (0..7)
            .map(|i| Item {
                name: format!("{i}.png"),
                image: PathBuf::from(format!("{i}.png")),
                sidecar: None,
                spec: ImageSpec::default(),
            })
            .collect();
        let names = |v: Vec<Item>| v.into_iter().map(|i| i.name).collect::<Vec<_>>();
        assert_eq!(names(shard(items.clone(), 0, 3)), ["0.png", "3.png", "6.png"]);
        assert_eq!(names(shard(items.clone(), 2, 3)), ["2.png", "5.png"]);
    }
}

mod batch_report_units {
    use workcell::api::batch_report::{base64, esc};

    #[test]
    fn base64_matches_rfc_4648() {
        assert_eq!(base64(b""), "");
        assert_eq!(base64(b"f"), "Zg==");
        assert_eq!(base64(b"fo"), "Zm8=");
        assert_eq!(base64(b"foo"), "Zm9v");
        assert_eq!(base64(b"foobar"), "Zm9vYmFy");
    }

    #[test]
    fn text_is_escaped() {
        assert_eq!(
            esc("<a href=\"x\">&</a>"),
            "&lt;a href=&quot;x&quot;&gt;&amp;&lt;/a&gt;"
        );
    }
}
