//! Issue 7: every fault kind of `[[faults]]` on eth_cam2 (below 10 px within 2 s, faults from
//! 3 s), 5 s runs: the run survives (reaches its end, no NaN), the fault acts as specified (frame
//! counts, trace columns, the plant's mass), and the summary reports how the controller coped
//! (peak error, recovery time). The faults are added to the loaded scenario programmatically, as
//! a `[[faults]]` entry in the file would add them. The figures depend on the scenario's gains;
//! the assertions on them are loose (recovery within a second or two, or no more than 10 px).

mod common;

use nalgebra::Point3;
use testbed::faults::FaultReport;
use testbed::{Models, RunOptions, RunResult, run};
use vs_plant::{Plant, PlantConfig};
use vs_scenario::FaultSpec;

/// Simulated seconds per run.
const SECONDS: f64 = 5.0;
/// Fault onset (s): eth_cam2 is below 10 px from about 1.6 s on.
const ONSET: f64 = 3.0;

fn world(faults: Vec<FaultSpec>) -> Models {
    let root = common::repo();
    let mut loaded = vs_scenario::load(&root.join("scenarios/eth_cam2.toml"), &root).unwrap();
    loaded.scenario.faults = faults;
    // The same checks a scenario file gets (times, joints, magnitudes).
    testbed::study::check(&loaded).unwrap();
    Models::build(&loaded).unwrap()
}

fn run_faults(faults: Vec<FaultSpec>, trace: Option<std::path::PathBuf>) -> RunResult {
    let r = run(
        world(faults),
        &RunOptions {
            duration: Some(SECONDS),
            trace,
            trace_every: 10,
            ..RunOptions::default()
        },
    )
    .unwrap();
    print!("{}", r.summary.render());
    r
}

/// The average error of the fault-free run at each control update (computed once).
fn baseline() -> &'static [f64] {
    static BASE: std::sync::OnceLock<Vec<f64>> = std::sync::OnceLock::new();
    BASE.get_or_init(|| {
        let r = run(
            world(Vec::new()),
            &RunOptions {
                duration: Some(SECONDS),
                ..RunOptions::default()
            },
        )
        .unwrap();
        assert!(r.summary.complete);
        r.samples.iter().map(|x| x.err_avg_px).collect()
    })
}

/// The run finished with finite numbers and reported its one fault as applied; the fault
/// changed the run (its error differs from the fault-free run's after the onset).
fn survived(r: &RunResult) -> FaultReport {
    let s = &r.summary;
    assert!(s.complete, "stopped early: {:?}", s.stopped_early);
    assert!(s.watchdog.is_none());
    assert!((s.simulated_s - SECONDS).abs() < 1e-9);
    assert!(
        r.samples
            .iter()
            .all(|x| x.err_avg_px.is_finite() && x.q.iter().all(|v| v.is_finite())),
        "a NaN in the samples"
    );
    assert!(s.final_error_px.is_finite() && s.rms_error_px.is_finite());
    assert_eq!(s.faults.len(), 1);
    let f = s.faults[0].clone();
    assert!(f.applied, "{f:?}");
    assert!(f.peak_error_during_px.is_some_and(f64::is_finite), "{f:?}");
    let base = baseline();
    assert_eq!(base.len(), r.samples.len());
    let (mut extra, mut at) = (0.0_f64, 0.0);
    for (x, b) in r.samples.iter().zip(base) {
        let d = x.err_avg_px - b;
        if x.t >= f.start_s && d.abs() > extra.abs() {
            (extra, at) = (d, x.t);
        }
    }
    println!(
        "FIGURES {}: error at onset {:.2} px, peak during {:.2} px, peak after {} px, recovery {:?} s, settled after {:?} s, final {:.2} px; largest difference from the fault-free run {extra:+.3} px at {at:.3} s",
        f.kind,
        f.error_at_onset_px.unwrap_or(f64::NAN),
        f.peak_error_during_px.unwrap(),
        f.peak_error_after_px
            .map_or("—".to_string(), |v| format!("{v:.2}")),
        f.recovery_time_s,
        f.settled_after_s,
        s.final_error_px
    );
    assert!(extra.abs() > 1e-6, "the fault changed nothing");
    f
}

/// Peak of the average error over [a, b) from the samples.
fn peak(r: &RunResult, a: f64, b: f64) -> f64 {
    r.samples
        .iter()
        .filter(|x| x.t >= a && x.t < b)
        .map(|x| x.err_avg_px)
        .fold(0.0, f64::max)
}

#[test]
fn occluded_feature() {
    let end = ONSET + 1.0;
    let r = run_faults(
        vec![FaultSpec::Occlusion {
            feature: 2,
            start: ONSET,
            end,
        }],
        None,
    );
    let f = survived(&r);
    // 30 frames at 30 Hz with feature 2 reported not visible.
    let lost = r.summary.features_lost;
    println!("FIGURES occlusion: feature-frames not visible {lost}");
    assert!((29..=31).contains(&lost), "{lost} feature-frames lost");
    assert_eq!(f.peak_error_during_px.unwrap(), peak(&r, ONSET, end));
    assert!(
        f.recovery_time_s.is_some_and(|t| t < 1.0),
        "no recovery within 1 s: {f:?}"
    );
}

/// The trace's rows as (t, cells by column name).
fn read_trace(path: &std::path::Path) -> Vec<std::collections::HashMap<String, f64>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .unwrap()
        .split(',')
        .map(str::to_owned)
        .collect();
    lines
        .map(|l| {
            header
                .iter()
                .zip(l.split(','))
                .filter(|(_, c)| !c.is_empty())
                .map(|(h, c)| (h.clone(), c.parse().unwrap()))
                .collect()
        })
        .collect()
}

/// A trace path in a fresh directory of its own (removed with [`remove_trace`]).
fn trace_path(name: &str) -> std::path::PathBuf {
    std::env::temp_dir()
        .join(format!("ibuvs_faults_{}_{name}", std::process::id()))
        .join("t.csv")
}

fn remove_trace(path: &std::path::Path) {
    let _ = std::fs::remove_dir_all(path.parent().unwrap());
}

#[test]
fn frozen_camera() {
    let end = ONSET + 0.5;
    let trace = trace_path("freeze");
    let r = run_faults(
        vec![FaultSpec::CameraFreeze { start: ONSET, end }],
        Some(trace.clone()),
    );
    let f = survived(&r);
    let s = &r.summary;
    // Frames keep arriving (all 150 of 5 s), 15 of them frozen.
    assert_eq!(s.frames, 150);
    assert!((14..=16).contains(&s.frames_frozen), "{}", s.frames_frozen);
    // The trace: while frozen, the measured pixels are those of the last frame before the
    // freeze (taken at 2.967 s), while the true image moves on.
    let rows = read_trace(&trace);
    let before = rows
        .iter()
        .rfind(|r| r["t"] < ONSET)
        .expect("a row before the freeze");
    let during: Vec<_> = rows
        .iter()
        .filter(|r| (ONSET..end).contains(&r["t"]))
        .collect();
    let moved = during
        .iter()
        .map(|r| (r["u1_true"] - before["u1_true"]).abs())
        .fold(0.0, f64::max);
    println!(
        "FIGURES camera_freeze: {} frames frozen, {} delivered; {} trace rows frozen at u1 = {:.3} px while u1_true moved {moved:.3} px",
        s.frames_frozen,
        s.frames,
        during.len(),
        before["u1"]
    );
    assert_eq!(during.len(), 50);
    for r in &during {
        for c in ["u1", "v1", "u4", "v4"] {
            assert_eq!(r[c], before[c], "{c} at t = {}", r["t"]);
        }
    }
    assert!(moved > 0.1, "the true image did not move ({moved} px)");
    let after = rows.iter().find(|r| r["t"] >= end + 0.05).unwrap();
    assert_ne!(after["u1"], before["u1"], "still frozen after the end");
    assert!(f.recovery_time_s.is_some_and(|t| t < 1.0), "{f:?}");
    remove_trace(&trace);
}

#[test]
fn camera_drop_out() {
    // Half a second: 15 frames. (A 0.8 s drop-out made IBUVS-F's θ̂_k diverge with the
    // pixel-unit gains eth_cam2 had before; the watchdog stopped that run at the estimates stage.)
    let end = ONSET + 0.5;
    let r = run_faults(vec![FaultSpec::CameraDrop { start: ONSET, end }], None);
    let f = survived(&r);
    let s = &r.summary;
    println!(
        "FIGURES camera_drop: {} frames withheld, {} delivered",
        s.frames_withheld, s.frames
    );
    assert!(
        (14..=16).contains(&s.frames_withheld),
        "{}",
        s.frames_withheld
    );
    assert_eq!(s.frames + s.frames_withheld, 150);
    assert!(f.recovery_time_s.is_some_and(|t| t < 1.0), "{f:?}");
}

#[test]
fn long_camera_drop_out_holds_then_recovers() {
    // 1.5 s without frames: past max_pixel_age the controller holds (q̇_r = 0, no adaptation)
    // instead of extrapolating stale pixels (which drove ‖θ̂_k‖ to 2500× its start with a 2 s drop).
    let end = ONSET + 1.5;
    let r = run_faults(vec![FaultSpec::CameraDrop { start: ONSET, end }], None);
    let f = survived(&r);
    let s = &r.summary;
    let stale = s.warnings.get("StalePixels").copied().unwrap_or(0);
    println!(
        "FIGURES long camera_drop: {} frames withheld, {stale} updates held on stale pixels, recovery {:?} s",
        s.frames_withheld, f.recovery_time_s
    );
    // Held for the drop minus max_pixel_age (0.1 s), to within a frame.
    assert!((1300..=1450).contains(&stale), "{stale}");
    assert!(f.recovery_time_s.is_some_and(|t| t < 1.0), "{f:?}");
}

#[test]
fn payload_picked_up() {
    // The plant side first: after add_payload, the gravity torques of the model with the same
    // payload hold the arm still, the old ones do not.
    let model = common::mico();
    let q = vec![6.1968, 2.0549, 3.1281, 2.8106, 4.6797, 3.834];
    let (mass, com) = (1.0, Point3::new(0.0, 0.0, 0.05));
    let loaded = model.with_tool_payload(mass, com, nalgebra::Matrix3::zeros());
    let drift = |theta: &nalgebra::DVector<f64>| {
        let mut plant = Plant::new(&model, &PlantConfig::ideal(6)).unwrap();
        plant.set_state(&q, &[0.0; 6]).unwrap();
        plant.add_payload(mass, com).unwrap();
        let g = model.gravity_torques(&q, theta).unwrap();
        plant.apply_torque(g.as_slice()).unwrap();
        for _ in 0..200 {
            plant.step().unwrap();
        }
        plant.dq().iter().map(|v| v.abs()).fold(0.0, f64::max)
    };
    let held = drift(&loaded.inertial_parameters());
    let unheld = drift(&model.inertial_parameters());
    println!(
        "FIGURES payload plant: max |q̇| after 0.2 s held by the loaded model's g(q) {held:.2e} rad/s, by the unloaded one's {unheld:.2e} rad/s"
    );
    assert!(held < 1e-3 && unheld > 20.0 * held, "{held} {unheld}");

    let r = run_faults(
        vec![FaultSpec::Payload {
            start: ONSET,
            mass_kg: mass,
            offset_m: [0.0, 0.0, 0.05],
        }],
        None,
    );
    let f = survived(&r);
    assert!(f.end_s.is_none() && f.peak_error_after_px.is_none());
    assert_eq!(
        f.peak_error_during_px.unwrap(),
        peak(&r, ONSET, SECONDS + 1.0)
    );
    // The controller is not told: its θ̂_d adapts slowly (Ψ_d⁻¹), so 1 kg held 5 cm out may
    // leave an error above 10 px; then the recovery is "never" or after the error came back.
    if f.exceeded_threshold {
        let back = r
            .samples
            .iter()
            .skip_while(|x| x.t < ONSET || x.err_avg_px < 10.0)
            .find(|x| x.err_avg_px < 10.0)
            .map(|x| x.t - ONSET);
        assert_eq!(
            f.recovery_time_s.map(|t| (t * 1e6).round()),
            back.map(|t| (t * 1e6).round())
        );
    } else {
        assert_eq!(f.recovery_time_s, Some(0.0));
    }
}

#[test]
fn torque_disturbance() {
    let trace = trace_path("disturbance");
    let end = ONSET + 0.5;
    let r = run_faults(
        vec![FaultSpec::TorqueDisturbance {
            joint: 2,
            torque_nm: 5.0,
            start: ONSET,
            end,
        }],
        Some(trace.clone()),
    );
    let f = survived(&r);
    assert!(f.recovery_time_s.is_some_and(|t| t < 1.5), "{f:?}");
    // The trace: tau_dist2 is 5 N·m inside the window, 0 outside and on the other joints; the
    // tau columns stay the motor torque.
    let rows = read_trace(&trace);
    let mut inside = 0;
    for r in &rows {
        let expected = if (ONSET..end).contains(&r["t"]) {
            5.0
        } else {
            0.0
        };
        assert_eq!(r["tau_dist2"], expected, "tau_dist2 at t = {}", r["t"]);
        assert_eq!(r["tau_dist1"], 0.0);
        inside += usize::from(r["tau_dist2"] != 0.0);
    }
    println!(
        "FIGURES torque_disturbance: {inside} trace rows (every 10th step) with tau_dist2 = 5 N·m"
    );
    assert_eq!(inside, 50);
    remove_trace(&trace);
}

#[test]
fn encoder_bias() {
    let r = run_faults(
        vec![FaultSpec::EncoderBias {
            joint: 1,
            bias_rad: 0.05,
            start: ONSET,
        }],
        None,
    );
    let f = survived(&r);
    // An image-based loop: the bias changes the controller's kinematics, not its target.
    assert!(f.settled_after_s.is_some(), "{f:?}");
}
