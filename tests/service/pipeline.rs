//! The pick pipeline end to end on rendered scenes with exact calibration, through HTTP (`/v1/pick` on
//! the real router): hand pose and joint targets against the truth, eye-to-hand, eye-in-hand and
//! tagged objects; the ambiguous-pose refusal; and every failure status.

use axum::body::Body;
use axum::http::{Request, StatusCode};
use serde_json::Value;
use std::path::PathBuf;
use tower::ServiceExt;
use workcell::config::{Cell, Mounting, WorkPlane};
use workcell::geometry::frames::{Base, Camera, Flange, Object, Tcp, Transform};
use workcell::http::{router, AppState};
use workcell::kinematics::{fk, ik, IkOptions};
use workcell::pick::{plan_pick, PickRequest, Status};
use workcell::service::Settings;
use workcell::sim::render::{
    random_placements, render, render_with_tags, Look, Placement, Rng, Stage, TagPlacement,
};
use workcell::vision::{encode_png, TagDetector};

use crate::support::demo_cell as cell;

fn base_from_camera(c: &Cell, current: Option<&[f64]>) -> Transform<Base, Camera> {
    c.base_from_camera(current).unwrap()
}

/// POSTs a PNG to `/v1/pick?QUERY` on a service built from `cell`; returns the status and JSON.
fn http_pick(st: &AppState, png: Vec<u8>, query: &str) -> (StatusCode, Value) {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        let req = Request::post(format!("/v1/pick?{query}"))
            .header("content-type", "image/png")
            .body(Body::from(png))
            .unwrap();
        let resp = router(st.clone()).oneshot(req).await.unwrap();
        let status = resp.status();
        let bytes = axum::body::to_bytes(resp.into_body(), 64 << 20).await.unwrap();
        (status, serde_json::from_slice(&bytes).unwrap())
    })
}

fn matrix(v: &Value) -> [[f64; 4]; 4] {
    serde_json::from_value(v.clone()).unwrap()
}

fn query_of(current: Option<&[f64]>) -> String {
    current
        .map(|q| {
            let deg: Vec<String> = q.iter().map(|r| format!("{}", r.to_degrees())).collect();
            format!("current_deg={}", deg.join(","))
        })
        .unwrap_or_default()
}

/// End to end through HTTP: render scenes with exact calibration, post them to `/v1/pick`, and
/// compare the answer's hand pose and joint targets with the truth through the same chain.
fn check(make: impl Fn() -> Cell, current: Option<Vec<f64>>, seed: u64) {
    let c = make();
    let rc = c.robot.as_ref().unwrap();
    let st = AppState::new(make(), Settings::default()).unwrap();
    let mut rng = Rng::new(seed);
    let mut checked = 0;
    for k in 0..6 {
        let placements = random_placements(&c.parts, 3, [0.12, 0.07], 0.01, &mut rng);
        let (img, truth) = render(
            &Stage::at(&c, current.as_deref()).unwrap(),
            &placements,
            &[],
            &Look::default(),
            seed * 100 + k,
        )
        .unwrap();
        let png = encode_png(&img).unwrap();
        // The default target, then every part of the image by name.
        let mut queries = vec![query_of(current.as_deref())];
        let names: std::collections::BTreeSet<&str> = placements.iter().map(|p| p.part.as_str()).collect();
        for n in names {
            queries.push(format!("target={n}&{}", query_of(current.as_deref())));
        }
        for query in &queries {
            let (status, plan) = http_pick(&st, png.clone(), query);
            assert_eq!(status, StatusCode::OK, "{plan}");
            assert_eq!(plan["status"], "OK");
            let target = plan["target"]["name"].as_str().unwrap();
            let got_tcp =
                Transform::<Base, Tcp>::from_rows(&matrix(&plan["frames"]["base_from_tcp_grasp"]["matrix"]))
                    .unwrap();
            // The truth part nearest the planned TCP, through the same chain.
            let bfc = base_from_camera(&c, current.as_deref());
            let best = truth
                .parts
                .iter()
                .filter(|t| t.part == target)
                .map(|t| {
                    let cfo = Transform::<Camera, Object>::from_rows(&t.camera_from_object).unwrap();
                    let part = c.parts.get(&t.part).unwrap();
                    let tcp: Transform<Base, Tcp> =
                        (bfc * cfo * part.grasps[0].object_from_grasp).identify_src();
                    (tcp, part.direction_defined)
                })
                .min_by(|a, b| {
                    a.0.distance_to(&got_tcp)
                        .0
                        .total_cmp(&b.0.distance_to(&got_tcp).0)
                })
                .unwrap();
            let (dp, dr) = best.0.distance_to(&got_tcp);
            // Symmetric parts: the x direction is a convention, so compare rotation only when defined.
            assert!(dp * 1e3 <= 1.0, "hand position error {} mm", dp * 1e3);
            if best.1 {
                assert!(dr.to_degrees() <= 0.5, "hand rotation error {}°", dr.to_degrees());
                // Joint targets equal the IK of the true hand pose within 0.1°.
                let true_flange: Transform<Base, Flange> = best.0 * rc.flange_from_tcp.inverse();
                let res = ik(
                    &rc.robot,
                    &true_flange,
                    &IkOptions {
                        current: current.as_deref(),
                        force_numeric: false,
                    },
                )
                .unwrap();
                let got: Vec<f64> = serde_json::from_value(plan["grasp"]["joints_deg"].clone()).unwrap();
                for (a, b) in res.solutions[0].joints_deg.iter().zip(&got) {
                    assert!(
                        (a - b).abs() <= 0.1,
                        "{target}: joint {a} vs {b} (hand {:.4} mm, {:.4}°)",
                        dp * 1e3,
                        dr.to_degrees()
                    );
                }
                checked += 1;
            }
            assert!(plan["gripper"]["force_n"].as_f64().unwrap() > 0.0);
            assert_eq!(plan["pregrasp"]["joints_deg"].as_array().unwrap().len(), 6);
        }
    }
    assert!(checked >= 4, "too few asymmetric targets checked ({checked})");
}

#[test]
fn eye_to_hand_picks_match_the_truth() {
    check(cell, None, 1);
}

fn current_eih() -> Vec<f64> {
    [0.0f64, 10.0, -20.0, 0.0, 60.0, 0.0]
        .iter()
        .map(|d| d.to_radians())
        .collect()
}

/// The demo cell with its camera carried by the flange: the same camera pose at `current_eih()`, and
/// the demo table fixed in the robot base.
fn eye_in_hand_cell() -> Cell {
    let mut c = cell();
    let base_from_plane = c.base_from_camera(None).unwrap() * c.camera_from_plane(None).unwrap();
    let rc = c.robot.as_mut().unwrap();
    let base_from_camera = match rc.mounting {
        Mounting::EyeToHand { base_from_camera } => base_from_camera,
        _ => unreachable!(),
    };
    let flange_from_camera = fk(&rc.robot, &current_eih()).unwrap().inverse() * base_from_camera;
    rc.mounting = Mounting::EyeInHand { flange_from_camera };
    c.plane = WorkPlane::InBase(base_from_plane);
    c
}

#[test]
fn eye_in_hand_picks_match_the_truth() {
    let c = eye_in_hand_cell();
    let mut det = TagDetector::new(&c.tags.detector).unwrap();
    let img = workcell::vision::GreyImage::new(1280, 720, 60);
    assert!(matches!(
        plan_pick(&c, &mut det, &img, &PickRequest::default()),
        Err(workcell::pick::PipelineError::CurrentRequired)
    ));
    let st = AppState::new(eye_in_hand_cell(), Settings::default()).unwrap();
    let (s, v) = http_pick(&st, encode_png(&img).unwrap(), "");
    assert_eq!(s, StatusCode::BAD_REQUEST);
    assert_eq!(v["error"]["code"], "CURRENT_REQUIRED");
    check(eye_in_hand_cell, Some(current_eih()), 2);
}

/// Where the optical axis of the camera at `q` meets the work plane (plane x, y in m), the camera's
/// height above the plane (m) and the angle between the optical axis and the plane normal (deg).
fn view_of(c: &Cell, q: &[f64]) -> Option<([f64; 2], f64, f64)> {
    let plane_from_camera = c.camera_from_plane(Some(q)).ok()?.inverse();
    let o = *plane_from_camera.translation();
    let axis = plane_from_camera.rotation().column(2).into_owned();
    if axis.z >= -1e-6 {
        return None;
    }
    let t = -o.z / axis.z;
    let tilt = (-axis.z).clamp(-1.0, 1.0).acos().to_degrees();
    Some(([o.x + t * axis.x, o.y + t * axis.y], o.z, tilt))
}

/// Half extent (m) of the patch around the view's centre where parts are placed.
const PATCH_M: [f64; 2] = [0.1, 0.06];

/// Eight joint states around `current_eih()` spread over camera tilts up to 30° and heights ±0.1 m
/// from the calibration pose, each seeing the whole patch of table around its view centre.
fn capture_states(c: &Cell) -> Vec<Vec<f64>> {
    let rc = c.robot.as_ref().unwrap();
    let q1 = current_eih();
    let (_, h1, _) = view_of(c, &q1).unwrap();
    let mut rng = Rng::new(2121);
    // One state per (tilt 0–10, 10–20, 20–30°) × (height −, 0, +) bucket: in each, the most extreme
    // candidate (tilt / 30° + |height change| / 0.1 m), so the states span the envelope.
    let mut buckets: std::collections::BTreeMap<(usize, usize), (f64, Vec<f64>)> = Default::default();
    for _ in 0..20_000 {
        let q: Vec<f64> = q1
            .iter()
            .map(|&v| v + rng.range(-40.0, 40.0).to_radians())
            .collect();
        if rc.robot.limit_margin(&q) < 0.05 {
            continue;
        }
        let Some((centre, h, tilt)) = view_of(c, &q) else {
            continue;
        };
        let dh = h - h1;
        if tilt > 30.0 || dh.abs() > 0.1 || centre[0].abs() > 0.08 || centre[1].abs() > 0.08 {
            continue;
        }
        // The patch's corners in the image, 60 px inside the border.
        let cfp = c.camera_from_plane(Some(&q)).unwrap();
        let inside = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
            .iter()
            .all(|(sx, sy)| {
                let p = cfp.transform_point(&nalgebra::Vector3::new(
                    centre[0] + sx * (PATCH_M[0] + 0.03),
                    centre[1] + sy * (PATCH_M[1] + 0.03),
                    0.0,
                ));
                c.camera.project(&p).is_ok_and(|px| {
                    px.x > 60.0
                        && px.y > 60.0
                        && px.x < c.camera.width_px as f64 - 60.0
                        && px.y < c.camera.height_px as f64 - 60.0
                })
            });
        if !inside {
            continue;
        }
        let key = (
            (tilt / 10.0).min(2.0) as usize,
            if dh < -0.033 {
                0
            } else if dh > 0.033 {
                2
            } else {
                1
            },
        );
        let score = tilt / 30.0 + dh.abs() / 0.1;
        if buckets.get(&key).is_none_or(|b| b.0 < score) {
            buckets.insert(key, (score, q));
        }
    }
    buckets.into_values().map(|b| b.1).collect()
}

/// The pick of `target` at capture state `q`: the hand pose and joint targets against the truth.
/// Returns (position error m, Some(max joint difference deg) when the part's direction is defined),
/// or the refusal's answer.
fn pick_error(
    st: &AppState,
    truth_cell: &Cell,
    q: &[f64],
    png: &[u8],
    truth: &workcell::sim::render::Truth,
    target: &str,
) -> Result<(f64, Option<f64>), Value> {
    let rc = truth_cell.robot.as_ref().unwrap();
    let query = format!("target={target}&{}", query_of(Some(q)));
    let (status, plan) = http_pick(st, png.to_vec(), &query);
    if status != StatusCode::OK {
        return Err(plan);
    }
    // The answer says which joint state it placed the camera and plane with.
    let echoed: Vec<f64> = serde_json::from_value(plan["capture_joints_deg"].clone()).unwrap_or_default();
    if st.cell().needs_capture_joints() {
        assert_eq!(echoed.len(), q.len(), "{plan}");
        for (e, v) in echoed.iter().zip(q) {
            assert!((e - v.to_degrees()).abs() < 1e-9);
        }
    }
    let got =
        Transform::<Base, Tcp>::from_rows(&matrix(&plan["frames"]["base_from_tcp_grasp"]["matrix"])).unwrap();
    let bfc = truth_cell.base_from_camera(Some(q)).unwrap();
    let part = truth_cell.parts.get(target).unwrap();
    let want = truth
        .parts
        .iter()
        .filter(|t| t.part == target)
        .map(|t| {
            let cfo = Transform::<Camera, Object>::from_rows(&t.camera_from_object).unwrap();
            let tcp: Transform<Base, Tcp> = (bfc * cfo * part.grasps[0].object_from_grasp).identify_src();
            tcp
        })
        .min_by(|a, b| a.distance_to(&got).0.total_cmp(&b.distance_to(&got).0))
        .unwrap();
    let (dp, _) = want.distance_to(&got);
    if !part.direction_defined {
        return Ok((dp, None));
    }
    let true_flange: Transform<Base, Flange> = want * rc.flange_from_tcp.inverse();
    let res = ik(
        &rc.robot,
        &true_flange,
        &IkOptions {
            current: Some(q),
            force_numeric: false,
        },
    )
    .unwrap();
    let joints: Vec<f64> = serde_json::from_value(plan["grasp"]["joints_deg"].clone()).unwrap();
    let dq = res.solutions[0]
        .joints_deg
        .iter()
        .zip(&joints)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    Ok((dp, Some(dq)))
}

/// Eye-in-hand picks from joint states away from the one the plane was measured at: the work plane is
/// fixed in the base, so every capture pose sees it through its own FK. The plane held fixed in the
/// camera frame (the model before `base_from_plane`) is checked on the same images and is millimetres
/// off, which is what this test exists to catch.
#[test]
fn eye_in_hand_picks_from_many_joint_states_match_the_truth() {
    let c = eye_in_hand_cell();
    let states = capture_states(&c);
    let views: Vec<_> = states.iter().map(|q| view_of(&c, q).unwrap()).collect();
    let (_, h1, _) = view_of(&c, &current_eih()).unwrap();
    let tilt_max = views.iter().map(|v| v.2).fold(0.0, f64::max);
    let dh: Vec<f64> = views.iter().map(|v| v.1 - h1).collect();
    let (dh_lo, dh_hi) = (
        dh.iter().copied().fold(0.0, f64::min),
        dh.iter().copied().fold(0.0, f64::max),
    );
    println!(
        "{} capture states: tilt up to {tilt_max:.1}°, height {:+.3} … {:+.3} m",
        states.len(),
        dh_lo,
        dh_hi
    );
    assert!(states.len() >= 8, "only {} capture states", states.len());
    assert!(
        tilt_max >= 25.0 && dh_hi - dh_lo >= 0.15,
        "states not spread: tilt {tilt_max}, heights {dh:?}"
    );
    let st = AppState::new(eye_in_hand_cell(), Settings::default()).unwrap();
    // The old model: the plane as seen from current_eih(), held fixed in the camera frame.
    let mut old = eye_in_hand_cell();
    old.plane = WorkPlane::InCamera(old.camera_from_plane(Some(&current_eih())).unwrap());
    let st_old = AppState::new(old, Settings::default()).unwrap();
    let mut rng = Rng::new(77);
    let mut joint_checks = 0;
    let (mut worst_mm, mut worst_deg, mut worst_old_mm, mut old_refused, mut checked) =
        (0.0f64, 0.0f64, 0.0f64, 0, 0);
    for (k, q) in states.iter().enumerate() {
        let (centre, _, _) = view_of(&c, q).unwrap();
        // Three different parts, so each is picked by name.
        let mut placements = loop {
            let p = random_placements(&c.parts, 3, PATCH_M, 0.01, &mut rng);
            let distinct: std::collections::BTreeSet<&str> = p.iter().map(|p| p.part.as_str()).collect();
            if distinct.len() == 3 {
                break p;
            }
        };
        for p in &mut placements {
            p.x_m += centre[0];
            p.y_m += centre[1];
        }
        let (img, truth) = render(
            &Stage::at(&c, Some(q)).unwrap(),
            &placements,
            &[],
            &Look::default(),
            2100 + k as u64,
        )
        .unwrap();
        let png = encode_png(&img).unwrap();
        let names: std::collections::BTreeSet<&str> = placements.iter().map(|p| p.part.as_str()).collect();
        for name in names {
            let (dp, dq) = pick_error(&st, &c, q, &png, &truth, name).unwrap_or_else(|v| panic!("{v}"));
            worst_mm = worst_mm.max(dp * 1e3);
            if let Some(d) = dq {
                worst_deg = worst_deg.max(d);
                joint_checks += 1;
            }
            // The old model misplaces the plane: parts come out at the wrong scale (not recognised)
            // or in the wrong place.
            match pick_error(&st_old, &c, q, &png, &truth, name) {
                Ok((dp_old, _)) => worst_old_mm = worst_old_mm.max(dp_old * 1e3),
                Err(_) => old_refused += 1,
            }
            checked += 1;
        }
    }
    println!("eye-in-hand over {checked} picks: worst hand position {worst_mm:.4} mm, worst joint {worst_deg:.4}° ({joint_checks} parts with a direction); plane fixed in the camera: worst {worst_old_mm:.2} mm, {old_refused} not recognised");
    assert_eq!(checked, 3 * states.len());
    assert!(
        joint_checks >= 6,
        "only {joint_checks} parts with a defined direction"
    );
    assert!(worst_mm <= 0.1, "hand position {worst_mm} mm");
    assert!(worst_deg <= 0.05, "joint targets {worst_deg}°");
    assert!(
        worst_old_mm > 1.0 || old_refused > 0,
        "the old model should be off by millimetres here: {worst_old_mm} mm"
    );
}

/// A plate at (x, y, θ) on the cell's plane with tag 5 (the cell's size for it) printed centred on its
/// top face, its top toward the plate's +y.
fn tagged_plate(
    c: &Cell,
    x: f64,
    y: f64,
    th: f64,
    seed: u64,
) -> (workcell::vision::GreyImage, workcell::sim::render::Truth) {
    let plate = c.parts.get("plate").unwrap();
    let placements = [Placement {
        part: "plate".into(),
        x_m: x,
        y_m: y,
        theta_deg: th,
    }];
    let tag = TagPlacement {
        id: 5,
        x_m: x,
        y_m: y,
        theta_deg: th,
        size_m: c.tags.size_of(5).unwrap(),
        height_m: plate.thickness_m,
    };
    render_with_tags(
        &Stage::of(c).unwrap(),
        &placements,
        &[tag],
        workcell::vision::TagFamily::Tag36h11,
        &Look::default(),
        seed,
    )
    .unwrap()
}

/// A tag printed on the plate's top face (the demo cell's tagged object 5): the pick by `tag:5`
/// lands on the plate's truth.
#[test]
fn tagged_object_picks_match_the_truth() {
    let c = cell();
    let rc = c.robot.as_ref().unwrap();
    let st = AppState::new(cell(), Settings::default()).unwrap();
    let plate = c.parts.get("plate").unwrap();
    let mut rng = Rng::new(7);
    let (mut worst_mm, mut worst_deg) = (0.0f64, 0.0f64);
    for k in 0..6 {
        let (x, y, th) = (
            rng.range(-0.1, 0.1),
            rng.range(-0.06, 0.06),
            rng.range(-180.0, 180.0),
        );
        let (img, truth) = tagged_plate(&c, x, y, th, 700 + k);
        let (s, plan) = http_pick(&st, encode_png(&img).unwrap(), "target=tag:5");
        assert_eq!(s, StatusCode::OK, "{plan}");
        assert_eq!(plan["target"]["kind"], "tag");
        // The tag names the object and its direction; the plate's silhouette gives the pose.
        assert_eq!(plan["target"]["method"], "tag_and_silhouette");
        assert_eq!(plan["target"]["name"], "plate");
        let got =
            Transform::<Base, Tcp>::from_rows(&matrix(&plan["frames"]["base_from_tcp_grasp"]["matrix"]))
                .unwrap();
        let bfc = base_from_camera(&c, None);
        let cfo = Transform::<Camera, Object>::from_rows(&truth.parts[0].camera_from_object).unwrap();
        let want: Transform<Base, Tcp> = (bfc * cfo * plate.grasps[0].object_from_grasp).identify_src();
        // The tag's frame is the plate's (object_from_tag = identity in the cell).
        let cft = Transform::<Camera, Object>::from_rows(&truth.tags[0].camera_from_tag).unwrap();
        assert!(cft.distance_to(&cfo).0 < 1e-12 && cft.distance_to(&cfo).1 < 1e-12);
        let (dp, dr) = want.distance_to(&got);
        worst_mm = worst_mm.max(dp * 1e3);
        worst_deg = worst_deg.max(dr.to_degrees());
        // Joint targets: the IK of the true hand pose within 0.1°.
        let true_flange: Transform<Base, Flange> = want * rc.flange_from_tcp.inverse();
        let res = ik(&rc.robot, &true_flange, &IkOptions::default()).unwrap();
        let joints: Vec<f64> = serde_json::from_value(plan["grasp"]["joints_deg"].clone()).unwrap();
        for (a, b) in res.solutions[0].joints_deg.iter().zip(&joints) {
            assert!((a - b).abs() <= 0.1, "joint {a} vs {b}");
        }
    }
    println!("tag picks: worst {worst_mm:.3} mm, {worst_deg:.3}°");
    // Within the acceptance's 1 mm and 0.5°.
    assert!(worst_mm <= 1.0, "tag pick position error {worst_mm} mm");
    assert!(worst_deg <= 0.5, "tag pick rotation error {worst_deg}°");
    // Without a silhouette (blob analysis off: no blob is large enough) the tag's corners on the plane
    // alone give the pose, still within 1 mm and 0.5°.
    let mut no_blobs = cell();
    no_blobs.vision.min_area_px = u32::MAX;
    let st = AppState::new(no_blobs, Settings::default()).unwrap();
    let (img, truth) = tagged_plate(&c, 0.03, -0.02, 37.0, 799);
    let (s, plan) = http_pick(&st, encode_png(&img).unwrap(), "target=tag:5");
    assert_eq!(s, StatusCode::OK, "{plan}");
    assert_eq!(plan["target"]["method"], "tag_on_plane");
    let got =
        Transform::<Base, Tcp>::from_rows(&matrix(&plan["frames"]["base_from_tcp_grasp"]["matrix"])).unwrap();
    let cfo = Transform::<Camera, Object>::from_rows(&truth.parts[0].camera_from_object).unwrap();
    let want: Transform<Base, Tcp> =
        (base_from_camera(&c, None) * cfo * plate.grasps[0].object_from_grasp).identify_src();
    let (dp, dr) = want.distance_to(&got);
    println!("tag corners alone: {:.3} mm, {:.3}°", dp * 1e3, dr.to_degrees());
    assert!(dp <= 1e-3 && dr.to_degrees() <= 0.5);
}

/// A small tag seen nearly face-on without the plane prior: its pose is ambiguous, and the pick
/// says so (422 AMBIGUOUS_POSE) instead of answering joint targets. With the prior (tags on the
/// plane) the same image is planned.
#[test]
fn ambiguous_tag_pose_is_refused_unless_the_plane_resolves_it() {
    let fronto: Transform<Camera, workcell::geometry::frames::Plane> = Transform::from_parts_unchecked(
        workcell::geometry::frames::rx(std::f64::consts::PI),
        nalgebra::Vector3::new(0.0, 0.0, 0.5),
    );
    let make = |on_plane: bool| {
        let mut c = cell();
        c.plane = WorkPlane::InCamera(fronto);
        c.tags.on_plane = on_plane;
        c
    };
    let c = make(false);
    let mut flagged = 0;
    let mut resolved = 0;
    for k in 0..4 {
        let th = 30.0 + 70.0 * k as f64;
        let (img, _) = tagged_plate(&c, 0.01 * k as f64, 0.0, th, 900 + k);
        let png = encode_png(&img).unwrap();
        let (s, v) = http_pick(
            &AppState::new(make(false), Settings::default()).unwrap(),
            png.clone(),
            "target=tag:5",
        );
        if s == StatusCode::UNPROCESSABLE_ENTITY {
            assert_eq!(v["error"]["code"], "AMBIGUOUS_POSE", "{v}");
            assert_eq!(v["error"]["numeric_code"], 56);
            assert!(
                v["error"]["details"]["grasp"].is_null(),
                "no joint target for an ambiguous pose"
            );
            flagged += 1;
        }
        let (s, v) = http_pick(
            &AppState::new(make(true), Settings::default()).unwrap(),
            png,
            "target=tag:5",
        );
        if s == StatusCode::OK {
            assert_eq!(v["target"]["kind"], "tag");
            resolved += 1;
        }
    }
    assert_eq!(flagged, 4, "every face-on 20 mm tag is flagged without the prior");
    assert_eq!(resolved, 4, "the plane prior resolves every one");
}

#[test]
fn failure_statuses() {
    let c = cell();
    let mut det = TagDetector::new(&c.tags.detector).unwrap();
    let stage = Stage::of(&c).unwrap();
    // Empty table: no target.
    let (img, _) = render(&stage, &[], &[], &Look::default(), 1).unwrap();
    assert_eq!(
        plan_pick(&c, &mut det, &img, &PickRequest::default())
            .unwrap()
            .status,
        Status::NoTarget
    );
    // A part the image does not show.
    let placements = vec![workcell::sim::render::Placement {
        part: "bracket".into(),
        x_m: 0.0,
        y_m: 0.0,
        theta_deg: 20.0,
    }];
    let (img, _) = render(&stage, &placements, &[], &Look::default(), 2).unwrap();
    let plan = plan_pick(
        &c,
        &mut det,
        &img,
        &PickRequest {
            current: None,
            target: Some(workcell::pick::Target::Part("washer".into())),
        },
    )
    .unwrap();
    assert_eq!(plan.status, Status::UnknownTarget);
    // Outside the workspace box: shrink the box below the part.
    let mut small = cell();
    small.robot.as_mut().unwrap().safety.workspace_max_m[2] = -0.005;
    assert_eq!(
        plan_pick(&small, &mut det, &img, &PickRequest::default())
            .unwrap()
            .status,
        Status::OutsideWorkspace
    );
    // Too uncertain: a σ limit below the part's σ.
    let mut strict = cell();
    strict.robot.as_mut().unwrap().safety.max_position_sigma_m = 1e-7;
    assert_eq!(
        plan_pick(&strict, &mut det, &img, &PickRequest::default())
            .unwrap()
            .status,
        Status::TooUncertain
    );
    // Outside joint limits: clamp joint 1 to a sliver that excludes every solution.
    let mut limited = cell();
    let j = &mut limited.robot.as_mut().unwrap().robot.joints[0];
    j.min = 1.0;
    j.max = 1.1;
    assert_eq!(
        plan_pick(&limited, &mut det, &img, &PickRequest::default())
            .unwrap()
            .status,
        Status::OutsideJointLimits
    );
    // Unreachable: move the base 2 m away from the table.
    let mut far = cell();
    if let Mounting::EyeToHand { base_from_camera } = &mut far.robot.as_mut().unwrap().mounting {
        let p = *base_from_camera.translation() + nalgebra::Vector3::new(2.0, 0.0, 0.0);
        *base_from_camera = Transform::from_parts_unchecked(*base_from_camera.rotation(), p);
    }
    far.robot.as_mut().unwrap().safety.workspace_max_m = [10.0, 10.0, 10.0];
    assert_eq!(
        plan_pick(&far, &mut det, &img, &PickRequest::default())
            .unwrap()
            .status,
        Status::Unreachable
    );
    // Deterministic apart from timings.
    let a = plan_pick(&c, &mut det, &img, &PickRequest::default()).unwrap();
    let b = plan_pick(&c, &mut det, &img, &PickRequest::default()).unwrap();
    assert_eq!(a.grasp.unwrap().joints_rad, b.grasp.unwrap().joints_rad);
    assert_eq!(a.config_hash, b.config_hash);
}

/// A 9×6 chessboard (inner corners) of `square_m` squares with a one-square white margin, as a decal
/// at the plane origin.
fn board_decal(square_m: f64) -> workcell::sim::render::Decal {
    let (cols, rows, px) = (9usize, 6usize, 12usize);
    let (w, h) = ((cols + 3) * px, (rows + 3) * px);
    let mut img = workcell::vision::GreyImage::new(w, h, 235);
    for y in 0..h {
        for x in 0..w {
            let (sx, sy) = (x / px, y / px);
            if (1..=cols + 1).contains(&sx) && (1..=rows + 1).contains(&sy) && (sx + sy) % 2 == 0 {
                img.set(x, y, 20);
            }
        }
    }
    workcell::sim::render::Decal {
        image: img,
        x_m: 0.0,
        y_m: 0.0,
        theta_deg: 0.0,
        size_m: [(cols + 3) as f64 * square_m, (rows + 3) as f64 * square_m],
        height_m: 0.0,
    }
}

/// `calibrate plane` on an eye-in-hand cell: the same board on the table, seen from two capture
/// states, gives one `base_from_plane` (the board's plane in the base), while the camera sees it from
/// different places; without the capture state it is refused.
#[test]
fn eye_in_hand_plane_calibration_lands_in_the_base_frame() {
    let c = eye_in_hand_cell();
    let square = 0.015;
    let spec = workcell::calibrate::board::BoardSpec {
        kind: "chessboard".into(),
        cols: 9,
        rows: 6,
        square_m: Some(square),
        ..Default::default()
    };
    let WorkPlane::InBase(truth_plane) = c.plane else {
        panic!("the eye-in-hand cell's plane is fixed in the base")
    };
    // The calibration pose and the capture state looking nearest the table's origin.
    let q1 = current_eih();
    let q2 = capture_states(&c)
        .into_iter()
        .min_by(|a, b| {
            let d = |q: &Vec<f64>| {
                view_of(&c, q)
                    .map(|v| v.0[0].hypot(v.0[1]))
                    .unwrap_or(f64::INFINITY)
            };
            d(a).total_cmp(&d(b))
        })
        .unwrap();
    let mut found = Vec::new();
    for (k, q) in [q1, q2].iter().enumerate() {
        let (img, _) = render(
            &Stage::at(&c, Some(q)).unwrap(),
            &[],
            &[board_decal(square)],
            &Look::default(),
            40 + k as u64,
        )
        .unwrap();
        let png = encode_png(&img).unwrap();
        let a = workcell::api::calibrate_plane(&c, &spec, &png, Some(q)).unwrap();
        let base =
            Transform::<Base, workcell::geometry::frames::Plane>::from_rows(&a.base_from_plane.unwrap())
                .unwrap();
        let cam =
            Transform::<Camera, workcell::geometry::frames::Plane>::from_rows(&a.camera_from_plane).unwrap();
        // The board's plane is the table: normals parallel, origin on it.
        let n_truth = truth_plane.rotation().column(2).into_owned();
        let tilt = base
            .rotation()
            .column(2)
            .dot(&n_truth)
            .clamp(-1.0, 1.0)
            .acos()
            .to_degrees();
        let off = (base.translation() - truth_plane.translation()).dot(&n_truth);
        // Bounds: what one view of this 9×6 board gives (PnP from 54 corners; 0.02–0.12° and
        // 0.02–0.13 mm on these renders), far below the 33 mm the camera moves between the states.
        assert!(
            tilt < 0.25 && off.abs() < 3e-4,
            "state {k}: normal {tilt}°, off the plane {off} m (rms {} px)",
            a.reprojection_px
        );
        let cov = a.covariance.expect("a board view states the plane's covariance");
        eprintln!(
            "plane state {k}: tilt {tilt:.4}° offset {:.4} mm; stated σ tilt {:.4}° {:.4}°, offset {:.4} mm",
            off * 1e3,
            cov[0][0].sqrt().to_degrees(),
            cov[1][1].sqrt().to_degrees(),
            cov[2][2].sqrt() * 1e3
        );
        // The stated σ is of the size of the real error (one fixed render each: within 3σ).
        let tilt_sigma = cov[0][0].max(cov[1][1]).sqrt().to_degrees() * std::f64::consts::SQRT_2;
        assert!(
            off.abs() <= 3.0 * cov[2][2].sqrt() && tilt <= 3.0 * tilt_sigma,
            "state {k}: {cov:?}"
        );
        found.push((base, cam));
    }
    let (dp, dr) = found[0].0.distance_to(&found[1].0);
    let (moved, _) = found[0].1.distance_to(&found[1].1);
    println!(
        "base_from_plane from two capture states: {:.3} mm, {:.4}° apart; the camera moved {:.0} mm",
        dp * 1e3,
        dr.to_degrees(),
        moved * 1e3
    );
    assert!(dp < 3e-4 && dr.to_degrees() < 0.25, "{dp} m, {dr} rad");
    assert!(moved > 0.02);
    // Without the capture state an eye-in-hand plane cannot be placed.
    let (img, _) = render(
        &Stage::at(&c, Some(&current_eih())).unwrap(),
        &[],
        &[board_decal(square)],
        &Look::default(),
        1,
    )
    .unwrap();
    let e = workcell::api::calibrate_plane(&c, &spec, &encode_png(&img).unwrap(), None).unwrap_err();
    assert_eq!(e.code, workcell::error::ErrorCode::CurrentRequired);
}

/// The plane rules at load: eye-in-hand refuses a plane fixed in the camera; eye-to-hand accepts the
/// plane in the base alone, and refuses two that disagree.
#[test]
fn work_plane_rules_at_load() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("calibration");
    let demo_text = std::fs::read_to_string(root.join("cells/demo.toml")).unwrap();
    let demo = cell();
    let rows = |m: [[f64; 4]; 4]| format!("{:?}", m.map(|r| r.to_vec()));
    let base_from_plane = demo.base_from_camera(None).unwrap() * demo.camera_from_plane(None).unwrap();
    let check = |text: String| Cell::check_text(&text, &root.join("cells/x.toml"), &root);
    let plane_line = demo_text
        .lines()
        .find(|l| l.starts_with("camera_from_plane"))
        .unwrap()
        .to_string();
    // Eye-to-hand with the plane in the base only: the same plane in the camera.
    let only_base = demo_text.replace(
        &plane_line,
        &format!("base_from_plane = {}", rows(base_from_plane.to_rows())),
    );
    let c = check(only_base).unwrap();
    let (dp, dr) = c
        .camera_from_plane(None)
        .unwrap()
        .distance_to(&demo.camera_from_plane(None).unwrap());
    assert!(dp < 1e-9 && dr < 1e-9);
    // Both, disagreeing by 1 mm.
    let mut shifted = base_from_plane.to_rows();
    shifted[2][3] += 1e-3;
    let both = demo_text.replace(
        &plane_line,
        &format!("{plane_line}\nbase_from_plane = {}", rows(shifted)),
    );
    let Err(e) = check(both) else {
        panic!("disagreeing planes accepted")
    };
    assert!(
        e.to_string().contains("base_from_plane") && e.to_string().contains("disagrees"),
        "{e}"
    );
    // Eye-in-hand with only camera_from_plane: refused with the reason.
    let flange_from_camera = {
        let rc = demo.robot.as_ref().unwrap();
        fk(&rc.robot, &current_eih()).unwrap().inverse() * demo.base_from_camera(None).unwrap()
    };
    let mounting_start = demo_text.find("[mounting]").unwrap();
    let mounting_end = mounting_start + demo_text[mounting_start..].find("\n\n").unwrap();
    let eih_mounting = format!(
        "[mounting]\nkind = \"eye_in_hand\"\nflange_from_camera = {}",
        rows(flange_from_camera.to_rows())
    );
    let eih = format!(
        "{}{}{}",
        &demo_text[..mounting_start],
        eih_mounting,
        &demo_text[mounting_end..]
    );
    let Err(e) = check(eih.clone()) else {
        panic!("eye-in-hand camera_from_plane accepted")
    };
    assert!(
        e.to_string().contains("camera_from_plane") && e.to_string().contains("eye-in-hand"),
        "{e}"
    );
    // … and accepted with base_from_plane, needing the capture state.
    let eih_ok = eih.replace(
        &plane_line,
        &format!("base_from_plane = {}", rows(base_from_plane.to_rows())),
    );
    // The plane's covariance key follows where the plane is fixed.
    let Err(e) = check(eih_ok.clone()) else {
        panic!("camera_from_plane_covariance accepted for a plane in the base")
    };
    assert!(e.to_string().contains("base_from_plane_covariance"), "{e}");
    let c = check(eih_ok.replace("camera_from_plane_covariance", "base_from_plane_covariance")).unwrap();
    assert!(c.needs_capture_joints());
    assert!(c.camera_from_plane(None).is_err());
    let (dp, _) = c
        .camera_from_plane(Some(&current_eih()))
        .unwrap()
        .distance_to(&demo.camera_from_plane(None).unwrap());
    assert!(dp < 1e-9);
}

/// Issue 20: the calibrations' covariance keys are read and checked; a wrong one names its key.
#[test]
fn calibration_covariance_keys_are_checked() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("calibration");
    let demo_text = std::fs::read_to_string(root.join("cells/demo.toml")).unwrap();
    let check = |text: String| Cell::check_text(&text, &root.join("cells/x.toml"), &root);
    let c = check(demo_text.clone()).unwrap();
    let u = &c.uncertainty;
    assert_eq!(u.intrinsics_sigma.unwrap()[2], 0.418);
    assert_eq!(u.mounting.unwrap()[(3, 3)], 6.25e-8);
    assert_eq!(u.plane.unwrap()[(2, 2)], 1.0e-8);
    let line = |key: &str| {
        demo_text
            .lines()
            .find(|l| l.starts_with(key))
            .unwrap()
            .to_string()
    };
    let mount = line("base_from_camera_covariance");
    let refused = |text: String, key: &str, why: &str| {
        let e = check(text).err().expect("refused").to_string();
        assert!(e.contains(key) && e.contains(why), "{e}");
    };
    // Not symmetric.
    refused(
        demo_text.replacen(&mount, &mount.replacen("[4.0e-8, 0.0,", "[4.0e-8, 1.0e-8,", 1), 1),
        "base_from_camera_covariance",
        "symmetric",
    );
    // A negative variance.
    refused(
        demo_text.replacen(&mount, &mount.replacen("[4.0e-8, 0.0,", "[-4.0e-8, 0.0,", 1), 1),
        "base_from_camera_covariance",
        "positive semi-definite",
    );
    // Millimetres where metres belong.
    refused(
        demo_text.replacen(&mount, &mount.replace("6.25e-8", "0.0625"), 1),
        "base_from_camera_covariance",
        "exceeds",
    );
    // The key of the other mounting kind.
    refused(
        demo_text.replacen("base_from_camera_covariance", "flange_from_camera_covariance", 1),
        "flange_from_camera_covariance",
        "does not match",
    );
    // A plane covariance of the wrong size.
    let plane = line("camera_from_plane_covariance");
    refused(
        demo_text.replacen(&plane, "camera_from_plane_covariance = [[1.0e-8]]", 1),
        "camera_from_plane_covariance",
        "3×3",
    );
    // Without the keys, the terms are not stated and contribute nothing.
    let bare = demo_text.replacen(&mount, "", 1).replacen(&plane, "", 1);
    let c = check(bare).unwrap();
    assert!(c.uncertainty.mounting.is_none() && c.uncertainty.plane.is_none());
}

/// Issue 20: `TOO_UNCERTAIN` gates on the total σ, not on the image's alone. A limit between the
/// vision term and the total refuses the pick and names the dominant term.
#[test]
fn too_uncertain_gates_on_the_total_sigma() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let img =
        workcell::vision::decode_grey(&std::fs::read(root.join("images/demo/scene_1_0000.png")).unwrap())
            .unwrap();
    let mut c = cell();
    let mut det = TagDetector::new(&c.tags.detector).unwrap();
    let plan = plan_pick(&c, &mut det, &img, &PickRequest::default()).unwrap();
    assert_eq!(plan.status, Status::Ok);
    let b = plan.budget.unwrap();
    let (vision, total) = (b.vision.position_sigma_m(), plan.position_sigma_m.unwrap());
    // The terms are independent: their variances add to the total's.
    let sum = b.vision.position_sigma_m().powi(2)
        + b.intrinsics.position_sigma_m().powi(2)
        + b.extrinsics.position_sigma_m().powi(2);
    assert!(
        (sum.sqrt() / total - 1.0).abs() < 1e-9,
        "{} vs {total}",
        sum.sqrt()
    );
    assert!(b.intrinsics.stated && b.extrinsics.stated);
    assert!(
        vision < total && b.dominant() == "extrinsics",
        "vision {vision}, total {total}"
    );
    c.robot.as_mut().unwrap().safety.max_position_sigma_m = (vision + total) / 2.0;
    let refused = plan_pick(&c, &mut det, &img, &PickRequest::default()).unwrap();
    assert_eq!(refused.status, Status::TooUncertain);
    let why = refused.target.and_then(|t| t.reason).unwrap_or_default();
    assert!(why.contains("mostly extrinsics"), "{why}");
}

/// Every real image in the repository (the demo scene, AprilTag's own photos, OpenCV's chessboard
/// views) through `analyze`, `locate` and `pick` under every threshold mode, with the demo cell's
/// parts and robot and a camera of the image's size: an answer or a documented refusal, never a
/// panic or `INTERNAL` (issue 33: AprilTag's photo 34085369442 panicked the blob splitter).
#[test]
fn every_real_image_is_analysed_located_and_picked_under_every_threshold_mode() {
    use workcell::vision::threshold::Method;
    let modes = [
        Method::Fixed(128),
        Method::Otsu,
        Method::Valley,
        Method::AdaptiveMean { block: 31, c: 5.0 },
        Method::AdaptiveGaussian { block: 31, c: 5.0 },
        Method::Flatten { radius_px: 40 },
        Method::Auto { radius_px: 40 },
        Method::Difference,
        Method::Edges { radius_px: 40 },
    ];
    let mut images: Vec<PathBuf> = [
        "images/demo",
        "images/reference/apriltag_photos",
        "images/reference/opencv_chessboard",
    ]
    .iter()
    .flat_map(|d| std::fs::read_dir(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(d)).unwrap())
    .map(|e| e.unwrap().path())
    .filter(|p| p.extension().is_some_and(|x| x == "png" || x == "jpg"))
    .collect();
    images.sort();
    assert!(images.len() >= 17, "{images:?}");
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let load = || Cell::load(&root.join("calibration/cells/demo.toml")).unwrap();
    let base = load();
    let mut det = workcell::vision::TagDetector::new(&base.tags.detector).unwrap();
    let (mut answered, mut refused) = (0, std::collections::BTreeMap::<String, usize>::new());
    for path in &images {
        let bytes = std::fs::read(path).unwrap();
        let img = workcell::vision::decode_grey(&bytes).unwrap();
        let mut cell = load();
        let s = img.width as f64 / 1280.0;
        cell.camera.width_px = img.width as u32;
        cell.camera.height_px = img.height as u32;
        (cell.camera.fx_px, cell.camera.fy_px) = (base.camera.fx_px * s, base.camera.fy_px * s);
        (cell.camera.cx_px, cell.camera.cy_px) = (img.width as f64 / 2.0, img.height as f64 / 2.0);
        let plane = cell.camera_from_plane(None).unwrap();
        for mode in modes {
            cell.vision.threshold = mode;
            let what = format!("{} {mode:?}", path.display());
            let mut note = |code: Option<workcell::error::ErrorCode>| {
                assert_ne!(code, Some(workcell::error::ErrorCode::Internal), "{what}");
                match code {
                    None => answered += 1,
                    Some(c) => *refused.entry(c.as_str().to_string()).or_default() += 1,
                }
            };
            note(
                workcell::perception::analyze(&cell, &img, &plane)
                    .err()
                    .map(|e| e.code()),
            );
            note(
                workcell::perception::locate(&cell, &mut det, &img, &plane)
                    .err()
                    .map(|e| e.code()),
            );
            let plan = workcell::pick::plan_encoded(&cell, &mut det, &bytes, &PickRequest::default());
            note(plan.err().map(|e| e.code()));
        }
    }
    eprintln!(
        "{} images × {} modes × 3: {answered} answered, refused {refused:?}",
        images.len(),
        modes.len()
    );
    assert!(answered > 0);
}
