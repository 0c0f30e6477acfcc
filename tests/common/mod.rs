//! Shared helpers for the top-level headless tests.
#![allow(dead_code)]

use std::path::PathBuf;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use vs_robot::{JointKind, RobotModel};

/// Repository root (the root package's manifest directory).
pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The MICO model from `assets/`.
pub fn mico() -> RobotModel {
    RobotModel::from_urdf_file(repo().join("assets/robots/mico/m1n6s200.urdf"))
        .expect("the MICO URDF loads")
}

/// A seeded RNG, so every test is reproducible.
pub fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// A random configuration inside the joint limits (continuous joints in [−π, π]).
pub fn random_q(model: &RobotModel, rng: &mut ChaCha8Rng) -> Vec<f64> {
    model
        .joints
        .iter()
        .map(|j| match j.kind {
            JointKind::Revolute { lower, upper } => rng.random_range(lower..upper),
            JointKind::Continuous => rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
        })
        .collect()
}

/// A random vector with entries in [−scale, scale].
pub fn random_vec(n: usize, scale: f64, rng: &mut ChaCha8Rng) -> Vec<f64> {
    (0..n).map(|_| rng.random_range(-scale..scale)).collect()
}
