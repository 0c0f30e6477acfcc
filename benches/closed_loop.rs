//! Criterion benches of the closed loop on eth_cam2: one simulated second through
//! `testbed::run` (Rerun off), with the CSV trace off and on (one row per physics step), and
//! the cost of one trace row. Fixtures: `testbed::bench`.

use std::time::Duration;

use criterion::{BatchSize, Criterion, criterion_group, criterion_main};
use testbed::Models;
use testbed::bench::{TraceBench, base_scenario, closed_loop, remove_trace_files, temp_trace_path};

fn closed_loop_second(c: &mut Criterion) {
    let base = base_scenario(&testbed::repo_root()).expect("loading scenarios/eth_cam2.toml");
    let mut g = c.benchmark_group("closed_loop_second");
    g.warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(3))
        .sample_size(10);
    for (name, trace, lyapunov) in [
        ("trace_off", false, true),
        ("trace_off_no_lyapunov", false, false),
        ("trace_on", true, true),
    ] {
        g.bench_function(name, |bn| {
            bn.iter_batched(
                || Models::build(&base.clone()).expect("building the world"),
                |world| {
                    let path = trace.then(temp_trace_path);
                    let s = closed_loop(world, 1.0, path.clone(), lyapunov).expect("run");
                    if let Some(p) = &path {
                        remove_trace_files(p);
                    }
                    s
                },
                BatchSize::PerIteration,
            )
        });
    }
    g.finish();
}

fn trace_row(c: &mut Criterion) {
    let base = base_scenario(&testbed::repo_root()).expect("loading scenarios/eth_cam2.toml");
    let mut tb = TraceBench::new(&base).expect("creating the trace");
    let mut g = c.benchmark_group("recorder");
    g.warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2));
    g.bench_function("trace_row", |bn| bn.iter(|| tb.row().expect("trace row")));
    g.finish();
}

criterion_group!(closed, closed_loop_second, trace_row);
criterion_main!(closed);
