//! Issue 7: reproducibility. The same scenario and seed give byte-identical traces (eth_cam2 with
//! pixel noise and dropped frames on, so that the seeded random stream matters), and a small
//! sweep gives the same per-run results on one worker thread as on two.

mod common;

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use testbed::study::{GridParam, MonteCarlo, ParallelOptions, SweepSpec, run_parallel, sweep_csv};
use testbed::{Models, RunOptions, run};

fn noisy_eth_cam2() -> vs_scenario::LoadedScenario {
    let root = common::repo();
    let mut l = vs_scenario::load(&root.join("scenarios/eth_cam2.toml"), &root).unwrap();
    l.scenario.sensor.noise_sigma_px = 0.5;
    l.scenario.sensor.drop_probability = 0.1;
    l.scenario.sensor.quantise = true;
    l
}

fn temp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ibuvs_determinism_{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

#[test]
fn same_seed_gives_byte_identical_traces() {
    let paths = [temp("a.csv"), temp("b.csv")];
    let mut summaries = Vec::new();
    for p in &paths {
        let r = run(
            Models::build(&noisy_eth_cam2()).unwrap(),
            &RunOptions {
                duration: Some(2.0),
                trace: Some(p.clone()),
                trace_every: 1,
                ..RunOptions::default()
            },
        )
        .unwrap();
        assert!(r.summary.complete, "{:?}", r.summary.stopped_early);
        summaries.push(r.summary);
    }
    let a = std::fs::read(&paths[0]).unwrap();
    let b = std::fs::read(&paths[1]).unwrap();
    let rows = a.iter().filter(|&&c| c == b'\n').count() - 1;
    println!(
        "FIGURES traces: {} bytes, {rows} rows each; {} frames delivered, {} dropped; identical: {}",
        a.len(),
        summaries[0].frames,
        summaries[0].frames_dropped,
        a == b
    );
    assert_eq!(rows, 2000);
    assert!(summaries[0].frames_dropped > 0, "no frame dropped");
    assert!(a == b, "the two traces differ");
    // Everything but the wall-clock figures and the trace path is the same in the summaries.
    let strip = |s: &testbed::Summary| testbed::Summary {
        wall_s: 0.0,
        real_time_factor: 0.0,
        trace: None,
        ..s.clone()
    };
    assert_eq!(strip(&summaries[0]), strip(&summaries[1]));
    // A different seed gives a different trace.
    let mut other = noisy_eth_cam2();
    other.scenario.seed += 1;
    let p = temp("c.csv");
    run(
        Models::build(&other).unwrap(),
        &RunOptions {
            duration: Some(2.0),
            trace: Some(p.clone()),
            ..RunOptions::default()
        },
    )
    .unwrap();
    assert!(std::fs::read(&p).unwrap() != a, "the seed changes nothing");
    let _ = std::fs::remove_dir_all(paths[0].parent().unwrap());
}

/// The sweep's CSV without its wall-clock columns.
fn sweep_rows(threads: usize) -> Vec<String> {
    let spec = SweepSpec {
        grid: vec![GridParam::parse("noise_px=0.0,1.0").unwrap()],
        monte_carlo: Some(MonteCarlo {
            runs: 2,
            camera_sigma_m: 0.01,
            camera_sigma_rad: 0.01,
        }),
        noise_px: None,
        prior_scale: None,
    };
    let (runs, jobs) = spec.prepare(&noisy_eth_cam2()).unwrap();
    let batch = run_parallel(
        jobs,
        &ParallelOptions {
            threads: Some(threads),
            duration: Some(1.5),
            threshold_px: testbed::run::CONVERGENCE_PX,
            progress: false,
            stop: Arc::new(AtomicBool::new(false)),
            run_timeout: None,
            ..ParallelOptions::default()
        },
    )
    .unwrap();
    assert_eq!(batch.threads, threads);
    let csv = sweep_csv(&spec, &runs, &batch.outcomes);
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let keep: Vec<usize> = (0..header.len())
        .filter(|&i| !["wall_s", "real_time_factor"].contains(&header[i]))
        .collect();
    assert!(keep.len() == header.len() - 2, "{header:?}");
    std::iter::once(header.join(","))
        .chain(lines.map(|l| {
            let cells: Vec<&str> = l.split(',').collect();
            keep.iter().map(|&i| cells[i]).collect::<Vec<_>>().join(",")
        }))
        .collect()
}

#[test]
fn sweep_results_do_not_depend_on_the_thread_count() {
    let one = sweep_rows(1);
    let two = sweep_rows(2);
    println!("FIGURES sweep: {} runs; jobs 1:", one.len() - 1);
    for l in &one {
        println!("  {l}");
    }
    assert_eq!(one.len(), 5);
    assert_eq!(one, two, "jobs 1 and jobs 2 disagree");
}
