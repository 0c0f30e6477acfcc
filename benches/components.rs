//! Criterion benches of the loop's parts on eth_cam2: plant step (substeps 1/2/4), one camera
//! frame with occlusion rays, one controller update with four features (IBUVS-F, IBUVS-A and
//! the two baselines). Fixtures: `testbed::bench`. Short measurement times so that
//! `cargo bench` finishes in a few minutes.

use std::sync::Arc;
use std::time::{Duration, Instant};

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use testbed::bench::{
    BenchController, CameraBench, ControllerBench, PlantBench, RecordedInput, base_scenario,
    record_inputs,
};
use vs_scenario::LoadedScenario;

fn fixtures() -> (LoadedScenario, Arc<Vec<RecordedInput>>) {
    let base = base_scenario(&testbed::repo_root()).expect("loading scenarios/eth_cam2.toml");
    let inputs = record_inputs(&base, 1.0).expect("recording 1 s of closed-loop inputs");
    (base, Arc::new(inputs))
}

fn short<'a>(
    c: &'a mut Criterion,
    name: &str,
) -> criterion::BenchmarkGroup<'a, criterion::measurement::WallTime> {
    let mut g = c.benchmark_group(name);
    g.warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2))
        .sample_size(30);
    g
}

fn plant_step(c: &mut Criterion) {
    let (base, _) = fixtures();
    let mut g = short(c, "plant_step");
    for substeps in [1usize, 2, 4] {
        let mut b = PlantBench::new(&base, substeps).expect("building the plant");
        g.bench_with_input(BenchmarkId::from_parameter(substeps), &substeps, |bn, _| {
            bn.iter(|| b.step().expect("plant step"))
        });
    }
    g.finish();
}

fn camera_frame(c: &mut Criterion) {
    let (base, inputs) = fixtures();
    let mut cam = CameraBench::new(&base, &inputs).expect("building the camera");
    let mut g = short(c, "camera_frame");
    g.bench_function("occlusion_rays_4_features", |bn| {
        bn.iter(|| cam.frame().expect("camera frame"))
    });
    g.finish();
}

fn controller_update(c: &mut Criterion) {
    let (base, inputs) = fixtures();
    let mut g = short(c, "controller_update_4_features");
    for kind in BenchController::ALL {
        let mut b = ControllerBench::new(&base, kind, inputs.clone()).expect("building");
        g.bench_function(kind.name(), |bn| {
            // Timed: the updates only; a fresh controller when the recording wraps is not.
            bn.iter_custom(|iters| {
                let mut total = Duration::ZERO;
                for _ in 0..iters {
                    if b.needs_restart() {
                        b.restart().expect("restarting the controller");
                    }
                    let t0 = Instant::now();
                    b.update().expect("controller update");
                    total += t0.elapsed();
                }
                total
            })
        });
    }
    g.finish();
}

criterion_group!(components, plant_step, camera_frame, controller_update);
criterion_main!(components);
