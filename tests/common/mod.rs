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

/// A new, empty directory under the system's temporary directory, unique to this process and
/// this call (`ibuvs_NAME_PID_NANOS`).
pub fn unique_dir(name: &str) -> PathBuf {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos();
    let dir = std::env::temp_dir().join(format!("ibuvs_{name}_{}_{nanos}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The shipped scenario `name` (under `scenarios/`), loaded.
pub fn loaded(name: &str) -> vs_scenario::LoadedScenario {
    let root = repo();
    let path = vs_scenario::resolve(name, &root).expect("a shipped scenario");
    vs_scenario::load(&path, &root).expect("a shipped scenario loads")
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

/// eth_cam2 for 0.2 s with `--rerun spawn` and `fallback` as the fallback `.rrd`; the summary
/// and the wall time of the run (the spawn tests).
pub fn run_with_spawn(fallback: &std::path::Path) -> (testbed::Summary, std::time::Duration) {
    let world = testbed::load_models("eth_cam2", &repo()).expect("eth_cam2 builds");
    let options = testbed::RunOptions {
        rerun: vs_recorder::RerunSink::Spawn,
        rerun_fallback: fallback.to_path_buf(),
        duration: Some(0.2),
        ..testbed::RunOptions::default()
    };
    let start = std::time::Instant::now();
    let result = testbed::run(world, &options).expect("the run completes without a viewer");
    (result.summary, start.elapsed())
}

/// Checks that a spawn run fell back to saving `fallback` (complete, non-empty, named in the
/// summary) and returns the note that says so.
pub fn fallback_notice(s: &testbed::Summary, fallback: &std::path::Path) -> String {
    let shown = fallback.display().to_string();
    assert_eq!(s.stopped_early, None);
    assert_eq!(s.rrd.as_deref(), Some(shown.as_str()));
    assert!(
        std::fs::metadata(fallback).unwrap().len() > 0,
        "{shown} is empty"
    );
    s.notes
        .iter()
        .find(|n| n.contains(&shown))
        .unwrap_or_else(|| panic!("no note names the fallback {shown}: {:?}", s.notes))
        .clone()
}
