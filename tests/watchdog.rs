//! Issue 7: the run loop's numerical watchdog stops a run cleanly, naming the stage and the
//! time, and the trace up to that point is complete (final name, every row with every column).
//! eth_cam2 with a sabotaged controller, from t = 0.5 s: a NaN torque (stage controller), an
//! exploding estimate (stage estimates), and a sampled velocity feedback on the wrist faster
//! than the 1 ms step allows, which looks dissipative to the sampled work while it pumps energy
//! into the arm (stage energy).

mod common;

use std::path::{Path, PathBuf};

use testbed::watchdog::Stage;
use testbed::{Models, RunOptions, RunResult, run, run_with_controller};
use vs_control::{ControlError, ControlInput, ControlOutput, Controller, Telemetry};

/// Sabotage starts here (s).
const FROM: f64 = 0.5;
/// Runs are this long unless stopped (s).
const SECONDS: f64 = 1.5;

#[derive(Clone, Copy)]
enum Sabotage {
    /// τ3 = NaN.
    NanTorque,
    /// θ̂_k reported × 1e6.
    ExplodingEstimate,
    /// τ6 −= k·q̇6 with k·dt / I6 = 2.5: each step flips and multiplies q̇6 by 1.5.
    PumpWrist { k: f64 },
}

#[derive(Clone)]
struct Saboteur {
    inner: Box<dyn Controller>,
    what: Sabotage,
    t: f64,
}

impl Controller for Saboteur {
    fn name(&self) -> &str {
        self.inner.name()
    }
    fn update(&mut self, input: &ControlInput<'_>) -> Result<ControlOutput, ControlError> {
        self.t = input.t;
        let mut out = self.inner.update(input)?;
        if input.t >= FROM {
            match self.what {
                Sabotage::NanTorque => out.tau[2] = f64::NAN,
                Sabotage::ExplodingEstimate => {}
                Sabotage::PumpWrist { k } => out.tau[5] -= k * input.dq[5],
            }
        }
        Ok(out)
    }
    fn telemetry(&self) -> Telemetry {
        self.inner.telemetry()
    }
    fn estimates(&self) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let (d, mut k, z) = self.inner.estimates();
        if matches!(self.what, Sabotage::ExplodingEstimate) && self.t >= FROM {
            k.iter_mut().for_each(|x| *x *= 1e6);
        }
        (d, k, z)
    }
    fn lyapunov(&self, truth: &vs_control::LyapunovTruth<'_>) -> Option<f64> {
        self.inner.lyapunov(truth)
    }
}

fn sabotaged(what: Sabotage) -> (Models, Box<dyn Controller>) {
    let root = common::repo();
    let mut loaded = vs_scenario::load(&root.join("scenarios/eth_cam2.toml"), &root).unwrap();
    // Unclamped, so that the pumped wrist is not held back by its 20 N·m effort limit.
    loaded.scenario.plant.clamp_to_effort_limits = false;
    let world = Models::build(&loaded).unwrap();
    let what = match what {
        Sabotage::PumpWrist { .. } => {
            // I6 = H66(q0) + armature6 of the true arm.
            let q0 = world.plant.q();
            let h = world.model.mass_matrix(&q0, &world.truth.theta_d).unwrap();
            let i6 = h[(5, 5)] + world.armature[5];
            let k = 2.5 * i6 / world.rates.dt;
            println!("wrist: I6 = {i6:.5} kg·m², sampled feedback gain k = {k:.2} N·m·s/rad");
            Sabotage::PumpWrist { k }
        }
        w => w,
    };
    let inner = world.controller();
    let saboteur = Box::new(Saboteur {
        inner,
        what,
        t: 0.0,
    });
    (world, saboteur)
}

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ibuvs_watchdog_{name}_{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Every row of a finished trace has the header's column count and numbers (or empty cells);
/// returns (columns, rows, last t).
fn check_trace(path: &Path) -> (usize, usize, f64) {
    let mut partial = path.as_os_str().to_owned();
    partial.push(".partial");
    assert!(
        !Path::new(&partial).exists(),
        "the trace was left as .partial"
    );
    let text = std::fs::read_to_string(path).expect("the trace has its final name");
    assert!(text.ends_with('\n'), "the last row is cut");
    let mut lines = text.lines();
    let columns = lines.next().unwrap().split(',').count();
    let (mut rows, mut last_t) = (0, f64::NAN);
    for (i, line) in lines.enumerate() {
        let cells: Vec<&str> = line.split(',').collect();
        assert_eq!(cells.len(), columns, "row {i} has {} cells", cells.len());
        for c in &cells {
            if !c.is_empty() {
                c.parse::<f64>()
                    .unwrap_or_else(|_| panic!("row {i}: `{c}` is not a number"));
            }
        }
        last_t = cells[0].parse().unwrap();
        rows += 1;
    }
    (columns, rows, last_t)
}

fn run_sabotaged(what: Sabotage, name: &str) -> (RunResult, (usize, usize, f64)) {
    let dir = temp_dir(name);
    let trace = dir.join("t.csv");
    let (models, controller) = sabotaged(what);
    let r = run_with_controller(
        models,
        controller,
        &RunOptions {
            duration: Some(SECONDS),
            trace: Some(trace.clone()),
            ..RunOptions::default()
        },
    )
    .unwrap();
    print!("{}", r.summary.render());
    let shape = check_trace(&trace);
    let _ = std::fs::remove_dir_all(&dir);
    (r, shape)
}

/// The run stopped early, by the watchdog, at `stage`, and the trace ends one step before.
fn stopped_at(r: &RunResult, shape: (usize, usize, f64), stage: Stage) -> f64 {
    let s = &r.summary;
    let trip = s.watchdog.as_ref().expect("the watchdog stopped the run");
    println!(
        "FIGURES {}: stopped at t = {:.4} s ({}); trace {} rows × {} columns, last row t = {:.4} s",
        stage.name(),
        trip.t,
        trip.message,
        shape.1,
        shape.0,
        shape.2
    );
    assert_eq!(trip.stage, stage, "{trip}");
    assert!(!s.complete && !s.interrupted);
    assert!(
        s.stopped_early
            .as_deref()
            .is_some_and(|m| m.contains(stage.name())),
        "{:?}",
        s.stopped_early
    );
    // The trace holds the rows of every step before the one the watchdog stopped in.
    let dt = 1e-3;
    assert_eq!(shape.1 as f64, (trip.t / dt).round(), "rows");
    assert!(
        (shape.2 - (trip.t - dt)).abs() < 1e-9,
        "last row at {}",
        shape.2
    );
    assert!((s.simulated_s - trip.t).abs() < 1e-9);
    trip.t
}

#[test]
fn nan_torque_stops_at_the_controller_stage() {
    let (r, shape) = run_sabotaged(Sabotage::NanTorque, "nan");
    let t = stopped_at(&r, shape, Stage::Controller);
    assert!((t - FROM).abs() < 1e-9, "stopped at {t}");
    assert!(r.summary.watchdog.as_ref().unwrap().message.contains("τ3"));
}

#[test]
fn exploding_estimate_stops_at_the_estimates_stage() {
    let (r, shape) = run_sabotaged(Sabotage::ExplodingEstimate, "estimate");
    let t = stopped_at(&r, shape, Stage::Estimates);
    // Checked at 100 Hz: within 10 ms of the blow-up.
    assert!((FROM..FROM + 0.0105).contains(&t), "stopped at {t}");
    assert!(r.summary.watchdog.as_ref().unwrap().message.contains("θ̂_k"));
}

#[test]
fn energy_pumping_wrist_feedback_stops_at_the_energy_stage() {
    let (r, shape) = run_sabotaged(Sabotage::PumpWrist { k: 0.0 }, "energy");
    let t = stopped_at(&r, shape, Stage::Energy);
    // Energy grows by 2.25× a step; checked at 100 Hz, from the 1 J margin: within 30 ms.
    assert!((FROM..FROM + 0.03).contains(&t), "stopped at {t}");
}

#[test]
fn unsabotaged_run_keeps_its_energy_balance() {
    let root = common::repo();
    let world = testbed::load_models("eth_cam2", &root).unwrap();
    let r = run(
        world,
        &RunOptions {
            duration: Some(SECONDS),
            ..RunOptions::default()
        },
    )
    .unwrap();
    let s = &r.summary;
    let e = s.energy_balance.expect("the energy was checked");
    println!(
        "FIGURES no sabotage: E(0) {:.3} J, largest E − E(0) − W⁺ {:.3e} J at {:.3} s, {:.2} J put in, {} checks",
        e.initial_j, e.max_excess_j, e.max_excess_t, e.energy_in_j, e.checks
    );
    assert!(s.complete && s.watchdog.is_none(), "{:?}", s.stopped_early);
    assert_eq!(e.checks, 150);
    assert!(e.max_excess_j < 1.0);
}

#[test]
fn mechanical_energy_is_conserved_by_the_free_plant() {
    // The watchdog's E(q, q̇) against the rapier plant: the arm falls freely under gravity for
    // 0.5 s (no torque, damping, friction or limits in the way), E stays put while ½q̇ᵀHq̇ and
    // P trade places; a wrong sign or a missing term would show at once.
    use testbed::watchdog::mechanical_energy;
    let model = common::mico();
    let mut cfg = vs_plant::PlantConfig::ideal(6);
    cfg.armature = vec![0.03, 0.03, 0.03, 0.01, 0.01, 0.01];
    cfg.enforce_position_limits = false;
    let mut plant = vs_plant::Plant::new(&model, &cfg).unwrap();
    let q0 = [6.1968, 2.0549, 3.1281, 2.8106, 4.6797, 3.834];
    plant.set_state(&q0, &[0.0; 6]).unwrap();
    let theta = model.inertial_parameters();
    let e = |p: &vs_plant::Plant| {
        let (k, u) = mechanical_energy(&model, &theta, &cfg.armature, &p.q(), &p.dq()).unwrap();
        (k, k + u)
    };
    let (_, e0) = e(&plant);
    let (mut worst, mut kmax) = (0.0_f64, 0.0_f64);
    for _ in 0..500 {
        plant.step().unwrap();
        let (k, total) = e(&plant);
        if (total - e0).abs() > worst.abs() {
            worst = total - e0;
        }
        kmax = kmax.max(k);
    }
    println!(
        "FIGURES free fall: E(0) = {e0:.4} J, kinetic up to {kmax:.4} J, largest E − E(0) {worst:.2e} J"
    );
    assert!(kmax > 0.5, "the arm did not fall ({kmax} J)");
    assert!(worst.abs() < 0.01 * kmax, "E drifts by {worst} J");
}
