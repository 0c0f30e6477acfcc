//! The patched rapier (issue 32, vendor/README.md) against the published one: the MICO driven
//! for 1 s by gravity compensation and a PD hold of its start pose plus a sine torque on every
//! joint (joint speeds over 1 rad/s, where rapier's energy guard runs) must follow the trajectory recorded with the
//! published rapier3d-f64 0.36.1, `tests/data/unpatched_trajectory_*.txt`, to rounding: joint
//! positions within 1e-9 rad, velocities within 1e-6 rad/s. The mass matrix is summed in another
//! order than the published crate's (which runs part of it through matrixmultiply's FMA kernels),
//! so the last bits differ and the difference grows with simulated time; the bounds hold it to
//! that size.
//!
//! The files were recorded with the vendored crate unpatched (commit aa3762c):
//! `RECORD_UNPATCHED=1 cargo test -p vs-plant --test unpatched_trajectory`.

use std::f64::consts::TAU;
use std::fmt::Write as _;
use std::path::PathBuf;

use vs_plant::{Plant, PlantConfig};
use vs_robot::RobotModel;

const Q0: [f64; 6] = [6.05, 2.20, 3.00, 2.95, 4.50, 4.00]; // eth_cam2's initial_q
const STEPS: usize = 1000;
const EVERY: usize = 10;
const Q_TOL: f64 = 1e-9;
const DQ_TOL: f64 = 1e-6;

fn model() -> RobotModel {
    let urdf = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../assets/robots/mico/m1n6s200.urdf"
    );
    RobotModel::from_urdf_file(urdf).unwrap()
}

/// q and dq every `EVERY` steps, one row per sample.
fn trajectory(config: &PlantConfig) -> Vec<Vec<f64>> {
    let model = model();
    let params = model.inertial_parameters();
    let mut plant = Plant::new(&model, config).unwrap();
    plant.set_state(&Q0, &[0.0; 6]).unwrap();
    let amp = [3.0, 3.0, 1.5, 0.3, 0.3, 0.3];
    let freq = [0.7, 1.1, 1.3, 1.7, 1.9, 2.3];
    let kp = [20.0, 20.0, 10.0, 2.0, 2.0, 2.0];
    let kd = [2.0, 2.0, 1.0, 0.2, 0.2, 0.2];
    let mut rows = Vec::new();
    for k in 0..STEPS {
        let t = k as f64 * config.dt;
        let (q, dq) = (plant.q(), plant.dq());
        let g = model.gravity_torques(&q, &params).unwrap();
        let tau: Vec<f64> = (0..6)
            .map(|j| {
                g[j] + kp[j] * (Q0[j] - q[j]) - kd[j] * dq[j] + amp[j] * (TAU * freq[j] * t).sin()
            })
            .collect();
        plant.apply_torque(&tau).unwrap();
        plant.step().unwrap();
        if (k + 1) % EVERY == 0 {
            rows.push(plant.q().into_iter().chain(plant.dq()).collect());
        }
    }
    rows
}

fn configs() -> Vec<(&'static str, PlantConfig)> {
    let shipped = PlantConfig {
        dt: 0.001,
        substeps: 1,
        armature: vec![0.03, 0.03, 0.03, 0.01, 0.01, 0.01],
        enforce_position_limits: true,
        ..PlantConfig::ideal(6)
    };
    let urdf_terms = PlantConfig {
        substeps: 4,
        damping: None,
        friction: None,
        ..shipped.clone()
    };
    vec![("shipped", shipped), ("urdf_terms_4_substeps", urdf_terms)]
}

fn path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(format!("unpatched_trajectory_{name}.txt"))
}

#[test]
fn patched_rapier_follows_the_unpatched_trajectory() {
    let record = std::env::var_os("RECORD_UNPATCHED").is_some();
    for (name, config) in configs() {
        let rows = trajectory(&config);
        if record {
            let mut text = String::new();
            for r in &rows {
                let cells: Vec<String> = r.iter().map(|x| format!("{x:.17e}")).collect();
                writeln!(text, "{}", cells.join(" ")).unwrap();
            }
            std::fs::create_dir_all(path(name).parent().unwrap()).unwrap();
            std::fs::write(path(name), text).unwrap();
            continue;
        }
        let text = std::fs::read_to_string(path(name)).unwrap();
        let reference: Vec<Vec<f64>> = text
            .lines()
            .map(|l| l.split(' ').map(|c| c.parse().unwrap()).collect())
            .collect();
        assert_eq!(reference.len(), rows.len(), "{name}: sample count");
        let (mut dq_max, mut q_max, mut moved, mut speed) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        for (r, s) in rows.iter().zip(&reference) {
            for j in 0..6 {
                q_max = q_max.max((r[j] - s[j]).abs());
                dq_max = dq_max.max((r[6 + j] - s[6 + j]).abs());
                moved = moved.max((s[j] - Q0[j]).abs());
                speed = speed.max(s[6 + j].abs());
            }
        }
        println!(
            "{name}: |Δq| ≤ {q_max:.2e} rad, |Δdq| ≤ {dq_max:.2e} rad/s \
             (arm moved up to {moved:.3} rad, {speed:.2} rad/s)"
        );
        // The reference must be a real motion, not the arm at rest.
        assert!(
            moved > 0.05 && speed > 1.0,
            "{name}: {moved} rad, {speed} rad/s"
        );
        assert!(q_max <= Q_TOL, "{name}: |Δq| = {q_max:e} rad > {Q_TOL:e}");
        assert!(
            dq_max <= DQ_TOL,
            "{name}: |Δdq| = {dq_max:e} rad/s > {DQ_TOL:e}"
        );
    }
}
