//! Shared fixtures: the real camera and board files, random board poses in front of a camera.
#![allow(dead_code)]

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;
use vs_render::{SceneState, square_corners_in_board};
use vs_vision::{Board, Camera};

pub fn asset(rel: &str) -> String {
    format!("{}/../../assets/{rel}", env!("CARGO_MANIFEST_DIR"))
}

pub fn c920() -> Camera {
    Camera::from_toml_file(asset("cameras/c920.toml")).unwrap()
}

pub fn c310() -> Camera {
    Camera::from_toml_file(asset("cameras/c310.toml")).unwrap()
}

pub fn board() -> Board {
    Board::from_toml_file(asset("boards/colour_board.toml")).unwrap()
}

/// Centre of the four features (board frame).
pub fn features_centre(board: &Board) -> Point3<f64> {
    let pts = board.feature_points();
    Point3::from(pts.iter().map(|p| p.coords).sum::<Vector3<f64>>() / pts.len() as f64)
}

/// camera_from_board with the board facing the camera (printed side −y_board towards it),
/// board x along camera x, board z along camera −y, then tilted by `tilt` (rad) about an
/// in-plane axis at angle `axis_angle`, turned by `roll` about its normal, its features'
/// centre at `centre` (camera frame).
pub fn facing_pose(
    board: &Board,
    tilt: f64,
    axis_angle: f64,
    roll: f64,
    centre: Vector3<f64>,
) -> Isometry3<f64> {
    // Columns: board x, y, z in the camera frame; y_board = +z_cam (the front −y faces the
    // camera).
    let r0 = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[
        Vector3::x(),
        Vector3::z(),
        -Vector3::y(),
    ]));
    let roll_q = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), roll);
    let axis = Vector3::new(axis_angle.cos(), 0.0, axis_angle.sin());
    let tilt_q = UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(axis), tilt);
    let rot = UnitQuaternion::from_rotation_matrix(&r0) * tilt_q * roll_q;
    let c_b = features_centre(board).coords;
    let t = centre - rot * c_b;
    Isometry3::from_parts(Translation3::from(t), rot)
}

/// Whether every square corner projects inside the image with `margin` px to spare.
pub fn squares_inside(
    camera: &Camera,
    board: &Board,
    cam_from_board: &Isometry3<f64>,
    side: f64,
    margin: f64,
) -> bool {
    board.feature_points().iter().all(|c| {
        square_corners_in_board(c, side).iter().all(|p| {
            let q = cam_from_board.transform_point(p);
            if q.z <= 0.05 {
                return false;
            }
            let px = camera.project_camera_point(&q.coords).0;
            camera.border_margin(&px) >= margin
        })
    })
}

/// A random pose: features' centre 0.3-1.2 m deep in a random direction inside the field of
/// view, tilted up to 40°, any roll; retried until every square is inside the image.
pub fn random_pose(
    rng: &mut impl Rng,
    camera: &Camera,
    board: &Board,
    side: f64,
    depth: (f64, f64),
) -> Isometry3<f64> {
    loop {
        let z = rng.random_range(depth.0..depth.1);
        let u = rng.random_range(0.0..f64::from(camera.width));
        let v = rng.random_range(0.0..f64::from(camera.height));
        let n = camera.normalised_from_pixel(nalgebra::Point2::new(u, v));
        let centre = Vector3::new(n.x * z, n.y * z, z);
        let tilt = rng.random_range(0.0..40f64.to_radians());
        let axis = rng.random_range(0.0..std::f64::consts::TAU);
        let roll = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
        let pose = facing_pose(board, tilt, axis, roll, centre);
        if squares_inside(camera, board, &pose, side, 4.0) {
            return pose;
        }
    }
}

/// Scene with the camera at `base_from_camera` and the board at camera_from_board.
pub fn scene(base_from_camera: Isometry3<f64>, cam_from_board: Isometry3<f64>) -> SceneState {
    SceneState {
        base_from_camera,
        base_from_board: base_from_camera * cam_from_board,
        occluders: Vec::new(),
    }
}
