//! The `workcell` binary: JSON on stdout, exit codes (0 ok, 1 no answer, 2 bad input), and the
//! HTTP liveness route through the router and a real listener.

use std::io::{Read, Write};
use std::process::{Command, Output};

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
            &["calibrate", "plane", img, "--board", "charuco"],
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
