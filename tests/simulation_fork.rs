//! Issue 12: the simulation as a library. A `SimState` cloned mid-run (a fork, a checkpoint)
//! and continued gives the same trace as the original continued, bit for bit; stepping in
//! pieces gives the run of `testbed::run`.

mod common;

use std::path::{Path, PathBuf};
use std::sync::Arc;

use testbed::observers::TraceObserver;
use testbed::{Models, RunOptions, SimOptions, Simulation, StepStatus, run};

/// eth_cam2 with pixel noise and dropped frames, so that the sensor's random stream is part of
/// what a fork must carry.
fn noisy_eth_cam2() -> Models {
    let root = common::repo();
    let mut l = vs_scenario::load(&root.join("scenarios/eth_cam2.toml"), &root).unwrap();
    l.scenario.sensor.noise_sigma_px = 0.5;
    l.scenario.sensor.drop_probability = 0.1;
    Models::build(&l).unwrap()
}

fn temp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ibuvs_fork_{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

fn options(duration: f64) -> SimOptions {
    SimOptions {
        duration: Some(duration),
        ..SimOptions::default()
    }
}

/// Data rows of a CSV trace (header dropped).
fn rows(path: &Path) -> Vec<String> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .skip(1)
        .map(str::to_owned)
        .collect()
}

#[test]
fn a_forked_state_continued_for_5_s_equals_the_original_continued() {
    let mut original = Simulation::new(noisy_eth_cam2(), options(7.0)).unwrap();
    assert_eq!(original.run_until(2.0).unwrap(), StepStatus::Running);
    let fork = original.state().clone();
    let models = original.models().clone();

    let (pa, pb) = (temp("original.csv"), temp("fork.csv"));
    original.observe(TraceObserver::create(&pa, 1, &models).unwrap());
    assert_eq!(original.run_to_end().unwrap(), StepStatus::Finished);
    let sa = original.finish().unwrap();

    let mut forked = Simulation::resume(Arc::clone(&models), fork, options(7.0));
    forked.observe(TraceObserver::create(&pb, 1, &models).unwrap());
    assert_eq!(forked.run_to_end().unwrap(), StepStatus::Finished);
    let sb = forked.finish().unwrap();

    let (a, b) = (std::fs::read(&pa).unwrap(), std::fs::read(&pb).unwrap());
    let n = rows(&pa).len();
    println!(
        "FIGURES fork at 2 s, continued 5 s: {n} rows, {} bytes each; identical: {}; final error {:.6} / {:.6} px, frames dropped {} / {}",
        a.len(),
        a == b,
        sa.final_error_px,
        sb.final_error_px,
        sa.frames_dropped,
        sb.frames_dropped
    );
    assert_eq!(n, 5000);
    assert!(sa.frames_dropped > 0, "the random stream was not exercised");
    assert!(a == b, "the fork's trace differs from the original's");
    assert_eq!(sa.final_error_px.to_bits(), sb.final_error_px.to_bits());
    assert_eq!(sa.rms_error_px.to_bits(), sb.rms_error_px.to_bits());
    assert_eq!(sa.lyapunov_start_end, sb.lyapunov_start_end);
    assert_eq!(sa.energy_balance, sb.energy_balance);
}

#[test]
fn a_checkpoint_resumed_gives_the_same_trace_as_the_uninterrupted_run() {
    // The uninterrupted run, through `testbed::run`.
    let full = temp("full.csv");
    let r = run(
        noisy_eth_cam2(),
        &RunOptions {
            duration: Some(6.0),
            trace: Some(full.clone()),
            ..RunOptions::default()
        },
    )
    .unwrap();
    assert!(r.summary.complete);

    // The same run stepped in pieces with a checkpoint taken at 3 s (the original goes on).
    let piecewise = temp("piecewise.csv");
    let mut sim = testbed::run::simulation(
        noisy_eth_cam2(),
        &RunOptions {
            duration: Some(6.0),
            trace: Some(piecewise.clone()),
            ..RunOptions::default()
        },
    )
    .unwrap();
    sim.run_until(1.234).unwrap();
    for _ in 0..17 {
        sim.step().unwrap();
    }
    sim.run_until(3.0).unwrap();
    let checkpoint = sim.state().clone();
    sim.run_to_end().unwrap();
    sim.finish().unwrap();

    let resumed_path = temp("resumed.csv");
    let models = sim.models().clone();
    let mut resumed = Simulation::resume(Arc::clone(&models), checkpoint, options(6.0));
    resumed.observe(TraceObserver::create(&resumed_path, 1, &models).unwrap());
    resumed.run_to_end().unwrap();
    let s = resumed.finish().unwrap();

    let (full_rows, piece_rows, resumed_rows) =
        (rows(&full), rows(&piecewise), rows(&resumed_path));
    let from_3s = &full_rows[3000..];
    println!(
        "FIGURES uninterrupted {} rows; stepped in pieces {} rows, identical: {}; resumed from the 3 s checkpoint {} rows, identical to the uninterrupted run's rows from 3 s: {}",
        full_rows.len(),
        piece_rows.len(),
        piece_rows == full_rows,
        resumed_rows.len(),
        resumed_rows == from_3s
    );
    assert!(s.complete);
    assert_eq!(full_rows.len(), 6000);
    assert!(
        piece_rows == full_rows,
        "stepping in pieces changed the run"
    );
    assert!(
        resumed_rows == from_3s,
        "the resumed checkpoint differs from the run"
    );
    // The summaries agree on everything the run measured.
    assert_eq!(
        s.final_error_px.to_bits(),
        r.summary.final_error_px.to_bits()
    );
    assert_eq!(s.convergent_time_s, r.summary.convergent_time_s);
    assert_eq!(s.peak_torque, r.summary.peak_torque);
}

#[test]
fn a_stopped_simulation_stays_stopped_and_says_why() {
    let opts = options(2.0);
    let stop = opts.stop.clone();
    let mut sim = Simulation::new(noisy_eth_cam2(), opts).unwrap();
    sim.run_until(0.5).unwrap();
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    assert_eq!(sim.step().unwrap(), StepStatus::Stopped);
    let t = sim.time();
    assert_eq!(sim.run_to_end().unwrap(), StepStatus::Stopped);
    assert_eq!(sim.time(), t, "a stopped run moved on");
    let s = sim.summary();
    assert!(s.interrupted && !s.complete);
    assert!(s.stopped_early.unwrap().contains("t = 0.500 s"));
}
