//! The pick pipeline end to end on rendered scenes with exact calibration: hand pose and joint targets
//! against the truth, eye-to-hand and eye-in-hand, and the failure statuses.

use std::path::PathBuf;
use workcell::cell::{Cell, Mounting};
use workcell::frames::{Base, Camera, Flange, Object, Tcp, Transform};
use workcell::kinematics::{fk, ik, IkOptions};
use workcell::pipeline::{plan_pick, PickRequest, Status};
use workcell::render::{random_placements, render, Look, Rng, Stage};
use workcell::vision::TagDetector;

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

fn check(c: &Cell, current: Option<Vec<f64>>, seed: u64) {
    let rc = c.robot.as_ref().unwrap();
    let mut rng = Rng::new(seed);
    let mut det = TagDetector::new(&c.tags.detector).unwrap();
    let mut checked = 0;
    for k in 0..6 {
        let placements = random_placements(&c.parts, 3, [0.12, 0.07], 0.01, &mut rng);
        let (img, truth) = render(
            &Stage::of(c).unwrap(),
            &placements,
            &[],
            &Look::default(),
            seed * 100 + k,
        )
        .unwrap();
        let plan = plan_pick(
            c,
            &mut det,
            &img,
            &PickRequest {
                current: current.clone(),
                target: None,
            },
        )
        .unwrap();
        assert_eq!(plan.status, Status::Ok, "{:?}", plan.warnings);
        let target = plan.target.as_ref().unwrap();
        let frames = plan.frames.as_ref().unwrap();
        let got_tcp = Transform::<Base, Tcp>::from_rows(&frames.base_from_tcp_grasp.matrix).unwrap();
        // The truth part nearest the planned TCP, through the same chain.
        let bfc = base_from_camera(c, current.as_deref());
        let best = truth
            .parts
            .iter()
            .filter(|t| t.part == target.name)
            .map(|t| {
                let cfo = Transform::<Camera, Object>::from_rows(&t.camera_from_object).unwrap();
                let part = c.parts.get(&t.part).unwrap();
                let tcp: Transform<Base, Tcp> = (bfc * cfo * part.grasps[0].object_from_grasp).identify_src();
                (tcp, part.direction_defined, part.axis_defined)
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
            let got = &plan.grasp.as_ref().unwrap().joints_deg;
            for (a, b) in res.solutions[0].joints_deg.iter().zip(got) {
                assert!((a - b).abs() <= 0.1, "joint {a} vs {b}");
            }
            checked += 1;
        }
        assert!(plan.gripper.is_some() && plan.pregrasp.is_some());
    }
    assert!(checked >= 2, "too few asymmetric targets checked ({checked})");
}

#[test]
fn eye_to_hand_picks_match_the_truth() {
    check(&cell(), None, 1);
}

#[test]
fn eye_in_hand_picks_match_the_truth() {
    let mut c = cell();
    let rc = c.robot.as_mut().unwrap();
    let current: Vec<f64> = [0.0f64, 10.0, -20.0, 0.0, 60.0, 0.0]
        .iter()
        .map(|d| d.to_radians())
        .collect();
    let base_from_camera = match rc.mounting {
        Mounting::EyeToHand { base_from_camera } => base_from_camera,
        _ => unreachable!(),
    };
    // The same camera pose, but carried by the flange at `current`.
    let flange_from_camera = fk(&rc.robot, &current).unwrap().inverse() * base_from_camera;
    rc.mounting = Mounting::EyeInHand { flange_from_camera };
    let mut det = TagDetector::new(&c.tags.detector).unwrap();
    let img = workcell::vision::GreyImage::new(1280, 720, 60);
    assert!(matches!(
        plan_pick(&c, &mut det, &img, &PickRequest::default()),
        Err(workcell::pipeline::PipelineError::CurrentRequired)
    ));
    check(&c, Some(current), 2);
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
    let placements = vec![workcell::render::Placement {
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
