//! Criterion bench of rapier's multibody step on the MICO (issue 32): one `Plant::step` (1 ms,
//! one substep, the shipped armature, limits enforced) under gravity compensation at eth_cam2's
//! start, as `examples/plant_step.rs`. After the patch (the workspace's vendored rapier):
//!     cargo bench -p vs-plant --bench multibody_step
//! before it (the published rapier3d-f64 0.36.1 from the cargo registry, same bench):
//!     cargo bench -p vs-plant --bench multibody_step --config \
//!         "patch.crates-io.rapier3d-f64.path=\"$(ls -d ~/.cargo/registry/src/*/rapier3d-f64-0.36.1)\""
//! Criterion compares the second run with the first (its saved baseline) and prints the change.

use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use vs_plant::{Plant, PlantConfig};
use vs_robot::RobotModel;

fn multibody_step(c: &mut Criterion) {
    let urdf = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../assets/robots/mico/m1n6s200.urdf"
    );
    let model = RobotModel::from_urdf_file(urdf).expect("the MICO's URDF");
    let config = PlantConfig {
        dt: 0.001,
        substeps: 1,
        armature: vec![0.03, 0.03, 0.03, 0.01, 0.01, 0.01],
        enforce_position_limits: true,
        ..PlantConfig::ideal(model.dof())
    };
    let q0 = [6.05, 2.20, 3.00, 2.95, 4.50, 4.00]; // eth_cam2's initial_q
    let tau: Vec<f64> = model
        .gravity_torques(&q0, &model.inertial_parameters())
        .expect("gravity torques")
        .iter()
        .copied()
        .collect();
    let mut plant = Plant::new(&model, &config).expect("the plant");
    let mut k = 0u64;
    let mut g = c.benchmark_group("multibody_step");
    g.warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(3))
        .sample_size(50);
    g.bench_function("mico_1ms_1_substep", |b| {
        b.iter(|| {
            // Back to the start every simulated second: the arm stays near q0.
            if k.is_multiple_of(1000) {
                plant.set_state(&q0, &[0.0; 6]).expect("q0");
                plant.apply_torque(&tau).expect("tau");
            }
            k += 1;
            plant.step().expect("plant step")
        })
    });
    g.finish();
}

criterion_group!(benches, multibody_step);
criterion_main!(benches);
