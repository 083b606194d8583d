//! Board views rendered through the demo camera with known poses (calibration tests, the console's
//! calibration page test).

use nalgebra::Vector3;
use workcell::geometry::camera::CameraModel;
use workcell::geometry::frames::{rx, ry, rz, Camera, Plane, Transform};
use workcell::geometry::rays::RayMap;
use workcell::sim::render::{render, Decal, Look, Rng, Stage};
use workcell::vision::GreyImage;

/// Named views, the plane pose of each, and the true camera.
pub type RenderedViews = (
    Vec<(String, GreyImage)>,
    Vec<Transform<Camera, Plane>>,
    CameraModel,
);

/// Renders `n` views of a board image through the demo camera; returns the views and the truth.
pub fn render_views(board_img: &GreyImage, side: [f64; 2], n: u64, seed: u64) -> RenderedViews {
    let root = crate::repo_root();
    let lib = workcell::parts::PartLibrary::load(&root.join("calibration/parts.toml")).unwrap();
    let truth = CameraModel::load_yaml(&root.join("calibration/cameras/demo_1280x720.yaml")).unwrap();
    let rays = RayMap::new(&truth).unwrap();
    let mut rng = Rng::new(seed);
    let (mut views, mut planes) = (Vec::new(), Vec::new());
    for k in 0..n {
        let r = rx(std::f64::consts::PI + rng.range(-0.6, 0.6))
            * ry(rng.range(-0.6, 0.6))
            * rz(rng.range(-0.4, 0.4));
        let p = Vector3::new(
            rng.range(-0.12, 0.12),
            rng.range(-0.08, 0.08),
            rng.range(0.45, 0.7),
        );
        let plane = Transform::<Camera, Plane>::from_parts_unchecked(r, p);
        let stage = Stage {
            camera: &truth,
            rays: &rays,
            camera_from_plane: plane,
            library: &lib,
        };
        let decal = Decal {
            image: board_img.clone(),
            x_m: 0.0,
            y_m: 0.0,
            theta_deg: 0.0,
            size_m: side,
            height_m: 0.0,
        };
        let (img, _) = render(
            &stage,
            &[],
            &[decal],
            &Look {
                gradient: 10.0,
                texture: 2.0,
                ..Look::default()
            },
            k,
        )
        .unwrap();
        views.push((format!("view{k}"), img));
        planes.push(plane);
    }
    (views, planes, truth)
}
