//! Dev-only fixtures shared by the property tests of vs-robot, vs-vision and vs-control
//! (`crates/*/tests/proptest_*.rs`): the MICO model, the proptest configuration, and the random
//! generators of joint configurations, rotations, poses, camera mountings and physical inertial
//! parameters θ_d.
//!
//! It depends on the robot model only, so that vs-control's tests, which use it, still see no
//! vision or plant crate; the camera generator of the vision tests stays with them.
#![warn(missing_docs)]

use std::path::PathBuf;
use std::sync::OnceLock;

use nalgebra::{DVector, Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, Vector3};
use proptest::prelude::*;
use proptest::test_runner::Config;
use vs_robot::{CameraMounting, JointKind, LinkInertial, PARAMS_PER_LINK, RobotModel};

/// The property tests' configuration: 256 cases per property unless `PROPTEST_CASES` says
/// otherwise, and no failure files (proptest prints the minimal failing input instead).
pub fn config() -> Config {
    let mut c = Config {
        failure_persistence: None,
        ..Config::default()
    };
    // `Config::default()` reads PROPTEST_CASES; without it, 256 keeps each file well under 10 s.
    if std::env::var_os("PROPTEST_CASES").is_none() {
        c.cases = 256;
    }
    c
}

/// A file of the repository's `assets/` folder (`relative` like `robots/mico/m1n6s200.urdf`).
pub fn asset(relative: &str) -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../assets")).join(relative)
}

/// The MICO of `assets/robots/mico/m1n6s200.urdf` (with its capsule sidecar), loaded once.
pub fn mico() -> &'static RobotModel {
    static M: OnceLock<RobotModel> = OnceLock::new();
    M.get_or_init(|| {
        RobotModel::from_urdf_file(asset("robots/mico/m1n6s200.urdf")).expect("MICO URDF loads")
    })
}

/// A configuration from fractions of each joint's range (continuous joints: [0, 2π)).
pub fn q_from(frac: [f64; 6]) -> Vec<f64> {
    mico()
        .joints
        .iter()
        .zip(frac)
        .map(|(j, f)| match j.kind {
            JointKind::Revolute { lower, upper } => lower + f * (upper - lower),
            JointKind::Continuous => f * std::f64::consts::TAU,
        })
        .collect()
}

/// Six fractions in [0, 1), one per joint.
pub fn joint_fractions() -> impl Strategy<Value = [f64; 6]> {
    prop::array::uniform6(0.0..1.0f64)
}

/// A random MICO configuration over its whole joint ranges: [`q_from`] of [`joint_fractions`].
pub fn q() -> impl Strategy<Value = Vec<f64>> {
    joint_fractions().prop_map(q_from)
}

/// Six values in (−s, s): a random velocity or acceleration.
pub fn vec6(s: f64) -> impl Strategy<Value = Vec<f64>> {
    prop::collection::vec(-s..s, 6)
}

/// q + h · dir.
pub fn add(q: &[f64], dir: &[f64], h: f64) -> Vec<f64> {
    q.iter().zip(dir).map(|(a, b)| a + h * b).collect()
}

/// A random rotation: scaled axes up to π per component cover every rotation.
pub fn rotation() -> impl Strategy<Value = UnitQuaternion<f64>> {
    prop::array::uniform3(-3.2..3.2f64)
        .prop_map(|a| UnitQuaternion::from_scaled_axis(Vector3::from(a)))
}

/// A random pose: translation in (−s, s)³, any [`rotation`].
pub fn isometry(s: f64) -> impl Strategy<Value = Isometry3<f64>> {
    (prop::array::uniform3(-s..s), rotation())
        .prop_map(|(t, r)| Isometry3::from_parts(Translation3::from(Vector3::from(t)), r))
}

/// Either camera mounting of Table 1.
pub fn mounting_kind() -> impl Strategy<Value = CameraMounting> {
    prop_oneof![
        Just(CameraMounting::EyeToHand),
        Just(CameraMounting::EyeInHand)
    ]
}

/// One link's inertial, physically valid: positive mass, centre of mass within 0.15 m of the
/// link origin, principal moments positive and obeying the triangle inequality, in random axes.
pub fn link_inertial() -> impl Strategy<Value = LinkInertial> {
    (
        0.05..3.0f64,
        prop::array::uniform3(-0.15..0.15f64),
        prop::array::uniform2(1e-4..0.05f64),
        0.0..1.0f64,
        rotation(),
    )
        .prop_map(|(mass, com, [a, b], t, rot)| {
            let lo = (a - b).abs();
            let c = lo + t * (a + b - lo);
            let r = rot.to_rotation_matrix();
            let d = Matrix3::from_diagonal(&Vector3::new(a, b, c));
            LinkInertial {
                mass,
                com: Point3::from(com),
                inertia_com: r.matrix() * d * r.matrix().transpose(),
            }
        })
}

/// θ_d of six random physical links (10 standard parameters each, inertia about the origin).
pub fn theta() -> impl Strategy<Value = DVector<f64>> {
    prop::collection::vec(link_inertial(), 6).prop_map(|links| {
        DVector::from_iterator(
            PARAMS_PER_LINK * 6,
            links.iter().flat_map(vs_robot::inertial_parameters_of),
        )
    })
}
