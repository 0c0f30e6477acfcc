//! Times one physics step of the MICO plant (rapier's multibody, 1 ms, one substep, the shipped
//! scenarios' armature, limits enforced), holding the URDF gravity torque at eth_cam2's start:
//! the per-step cost that bounds the Gymnasium environments' throughput (issue 22). Profile it
//! with `perf record -g target/<profile>/examples/plant_step` to see where the time goes.
//!
//! Run: cargo run [--release] -p vs-plant --example plant_step [-- STEPS]

use std::time::Instant;

use vs_plant::{Plant, PlantConfig};
use vs_robot::RobotModel;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let steps: u64 = match std::env::args().nth(1) {
        Some(s) => s.parse().map_err(|e| format!("STEPS `{s}`: {e}"))?,
        None => 200_000,
    };
    let urdf = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../assets/robots/mico/m1n6s200.urdf"
    );
    let model = RobotModel::from_urdf_file(urdf)?;
    let config = PlantConfig {
        dt: 0.001,
        substeps: 1,
        armature: vec![0.03, 0.03, 0.03, 0.01, 0.01, 0.01],
        enforce_position_limits: true,
        ..PlantConfig::ideal(model.dof())
    };
    let q0 = [6.05, 2.20, 3.00, 2.95, 4.50, 4.00]; // eth_cam2's initial_q
    let tau: Vec<f64> = model
        .gravity_torques(&q0, &model.inertial_parameters())?
        .iter()
        .copied()
        .collect();
    let mut plant = Plant::new(&model, &config)?;
    let t = Instant::now();
    for k in 0..steps {
        // Back to the start every second of simulated time: the arm stays near q0.
        if k % 1000 == 0 {
            plant.set_state(&q0, &[0.0; 6])?;
            plant.apply_torque(&tau)?;
        }
        plant.step()?;
    }
    let us = t.elapsed().as_secs_f64() * 1e6 / steps as f64;
    println!("{us:.2} µs per physics step ({steps} steps)");
    Ok(())
}
