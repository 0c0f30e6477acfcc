//! Shared test helpers: paths, the MICO, the paper's set-ups, and the independent reference
//! projection (camera pose · board pose · point, pinhole), which uses none of the unified path.
#![allow(dead_code)]

use std::path::PathBuf;

use nalgebra::{Isometry3, Point2, Point3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;
use vs_robot::{CameraMounting, JointKind, RobotModel};
use vs_vision::{Camera, Rig, Setup};

/// The workspace root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// An asset path.
pub fn asset(rel: &str) -> PathBuf {
    root().join("assets").join(rel)
}

/// The MICO model.
pub fn mico() -> RobotModel {
    RobotModel::from_urdf_file(asset("robots/mico/m1n6s200.urdf")).expect("MICO URDF loads")
}

/// The paper's five set-ups.
pub fn paper_setups() -> Vec<Setup> {
    vs_vision::load_setups(asset("setups/paper_setups.toml")).expect("paper set-ups load")
}

/// A uniformly random configuration over the joint ranges (continuous: [0, 2π)).
pub fn random_q<R: Rng>(robot: &RobotModel, rng: &mut R) -> Vec<f64> {
    robot
        .joints
        .iter()
        .map(|j| match j.kind {
            JointKind::Revolute { lower, upper } => rng.random_range(lower..upper),
            JointKind::Continuous => rng.random_range(0.0..std::f64::consts::TAU),
        })
        .collect()
}

/// A random rigid transform with translation in [−s, s]³.
pub fn random_isometry<R: Rng>(rng: &mut R, s: f64) -> Isometry3<f64> {
    let axis = Vector3::new(
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
    );
    let angle = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
    let rot = UnitQuaternion::from_scaled_axis(axis.normalize() * angle);
    let t = Translation3::new(
        rng.random_range(-s..s),
        rng.random_range(-s..s),
        rng.random_range(-s..s),
    );
    Isometry3::from_parts(t, rot)
}

/// Reference camera pose in the base frame, from the robot's tool pose and the mounting,
/// written per configuration (not through Table 1).
pub fn reference_base_from_camera(rig: &Rig, q: &[f64]) -> Isometry3<f64> {
    let m = rig.mounting();
    match m.kind {
        CameraMounting::EyeToHand => m.fixed.inverse(),
        CameraMounting::EyeInHand => {
            let poses = rig.robot().link_poses(q).unwrap();
            let tool = poses[poses.len() - 1] * rig.robot().last_link_from_tool;
            tool * m.fixed.inverse()
        }
    }
}

/// Reference board pose in the base frame.
pub fn reference_base_from_board(rig: &Rig, q: &[f64]) -> Isometry3<f64> {
    let m = rig.mounting();
    match m.kind {
        CameraMounting::EyeToHand => {
            let poses = rig.robot().link_poses(q).unwrap();
            let tool = poses[poses.len() - 1] * rig.robot().last_link_from_tool;
            tool * m.board
        }
        CameraMounting::EyeInHand => m.board,
    }
}

/// Ideal pinhole Ω (R p + t)/depth, written out.
pub fn reference_pixel(camera: &Camera, p_in_camera: &Vector3<f64>) -> (Point2<f64>, f64) {
    let z = p_in_camera.z;
    let (x, y) = (p_in_camera.x / z, p_in_camera.y / z);
    (
        Point2::new(
            camera.fx * x + camera.skew * y + camera.u0,
            camera.fy * y + camera.v0,
        ),
        z,
    )
}

/// The reference projection of every board feature: camera pose · board pose · point.
pub fn reference_projection(rig: &Rig, q: &[f64]) -> Vec<(Point2<f64>, f64)> {
    let camera_from_board =
        reference_base_from_camera(rig, q).inverse() * reference_base_from_board(rig, q);
    rig.board()
        .features
        .iter()
        .map(|f| {
            let p: Point3<f64> = camera_from_board.transform_point(&f.position);
            reference_pixel(rig.camera(), &p.coords)
        })
        .collect()
}

/// A unique temporary file with the given contents; returns its path.
pub fn temp_file(name: &str, contents: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("vs-vision-tests-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, contents).unwrap();
    p
}
