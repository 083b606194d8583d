//! The pick pipeline end to end on rendered scenes with exact calibration, through HTTP (`/v1/pick` on
//! the real router): hand pose and joint targets against the truth, eye-to-hand, eye-in-hand and
//! tagged objects; the ambiguous-pose refusal; and every failure status.

use axum::body::Body;
use axum::http::{Request, StatusCode};
use serde_json::Value;
use std::path::PathBuf;
use tower::ServiceExt;
use workcell::config::{Cell, Mounting};
use workcell::geometry::frames::{Base, Camera, Flange, Object, Tcp, Transform};
use workcell::http::{router, AppState, Settings};
use workcell::kinematics::{fk, ik, IkOptions};
use workcell::pick::{plan_pick, PickRequest, Status};
use workcell::sim::render::{
    random_placements, render, render_with_tags, Look, Placement, Rng, Stage, TagPlacement,
};
use workcell::vision::{encode_png, TagDetector};

fn cell() -> Cell {
    Cell::load(&PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("calibration/cells/demo.toml")).unwrap()
}

fn base_from_camera(c: &Cell, current: Option<&[f64]>) -> Transform<Base, Camera> {
    let rc = c.robot.as_ref().unwrap();
    match rc.mounting {
        Mounting::EyeToHand { base_from_camera } => base_from_camera,
        Mounting::EyeInHand { flange_from_camera } => {
            fk(&rc.robot, current.unwrap()).unwrap() * flange_from_camera
        }
    }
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
            &Stage::of(&c).unwrap(),
            &placements,
            &[],
            &Look::default(),
            seed * 100 + k,
        )
        .unwrap();
        let (status, plan) = http_pick(&st, encode_png(&img).unwrap(), &query_of(current.as_deref()));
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
                let tcp: Transform<Base, Tcp> = (bfc * cfo * part.grasps[0].object_from_grasp).identify_src();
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
                assert!((a - b).abs() <= 0.1, "joint {a} vs {b}");
            }
            checked += 1;
        }
        assert!(plan["gripper"]["force_n"].as_f64().unwrap() > 0.0);
        assert_eq!(plan["pregrasp"]["joints_deg"].as_array().unwrap().len(), 6);
    }
    assert!(checked >= 2, "too few asymmetric targets checked ({checked})");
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

/// The demo cell with its camera carried by the flange: the same camera pose at `current_eih()`.
fn eye_in_hand_cell() -> Cell {
    let mut c = cell();
    let rc = c.robot.as_mut().unwrap();
    let base_from_camera = match rc.mounting {
        Mounting::EyeToHand { base_from_camera } => base_from_camera,
        _ => unreachable!(),
    };
    let flange_from_camera = fk(&rc.robot, &current_eih()).unwrap().inverse() * base_from_camera;
    rc.mounting = Mounting::EyeInHand { flange_from_camera };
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
        c.camera_from_plane = fronto;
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
            target: Some("washer".into()),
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
