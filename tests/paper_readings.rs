//! Issue 20, item 4: the readings of the paper's text as scenario options, each checked against
//! an identity it must satisfy, and the study options a search uses (the convergence criterion,
//! stopping at convergence, the per-cell cap). Short runs from Table 5's start.

mod common;

use testbed::study::{Criterion, Job, ParallelOptions, Table5, Table5Scheme, run_parallel};
use testbed::{Models, SimOptions, Simulation};
use vs_scenario::LoadedScenario;

/// Table 5's group 1 `scheme` under the paper's protocol, its scheme table edited by `edit`.
fn group1(scheme: Table5Scheme, edit: impl FnOnce(&mut toml::Table)) -> LoadedScenario {
    let t = Table5::load("table5", &common::repo()).unwrap();
    let mut s = t.scenario(0, scheme);
    edit(&mut s.scenario.controller.scheme.params);
    s
}

/// An edit setting one option of the scheme table.
fn option(key: &'static str, value: &'static str) -> impl Fn(&mut toml::Table) + Copy {
    move |t: &mut toml::Table| {
        t.insert(key.into(), value.into());
    }
}

/// The joint positions every step for `steps` steps.
fn joint_path(s: &LoadedScenario, steps: usize) -> Vec<Vec<f64>> {
    let models = Models::build(s).unwrap();
    let opts = SimOptions {
        lyapunov: false,
        ..SimOptions::default()
    };
    let mut sim = Simulation::new(models, opts).unwrap();
    (0..steps)
        .map(|_| {
            sim.step().unwrap();
            sim.state().signals.q.clone()
        })
        .collect()
}

fn largest_gap(a: &[Vec<f64>], b: &[Vec<f64>]) -> f64 {
    a.iter()
        .zip(b)
        .flat_map(|(x, y)| x.iter().zip(y).map(|(p, q)| (p - q).abs()))
        .fold(0.0, f64::max)
}

#[test]
fn the_fractional_reference_is_the_printed_one_for_alpha1_one_and_not_below() {
    let fractional = option("reference", "fractional");
    // α1 = 1 (IBUVS-A): sig(Δy)^1 = Δy, the same law bit for bit.
    let a = joint_path(&group1(Table5Scheme::A, |_| {}), 600);
    let a_frac = joint_path(&group1(Table5Scheme::A, fractional), 600);
    assert_eq!(a, a_frac);
    // α1 = 0.6 (IBUVS-F): another law.
    let f = joint_path(&group1(Table5Scheme::F, |_| {}), 600);
    let f_frac = joint_path(&group1(Table5Scheme::F, fractional), 600);
    let gap = largest_gap(&f, &f_frac);
    assert!(gap > 1e-6, "fractional ẏ_r changed nothing: {gap:e} rad");
}

#[test]
fn deg_per_s_with_k_s_rescaled_is_the_rad_per_s_law() {
    // K_s sig(c·s)^α2 = (K_s c^α2) sig(s)^α2, c = 180/π: the same torque up to rounding.
    let alpha1 = 0.6_f64;
    let a2 = 2.0 * alpha1 / (1.0 + alpha1);
    let c = 180.0 / std::f64::consts::PI;
    let rad = joint_path(&group1(Table5Scheme::F, |_| {}), 600);
    let deg = joint_path(
        &group1(Table5Scheme::F, |t| {
            let k_s: Vec<toml::Value> = t["k_s"]
                .as_array()
                .unwrap()
                .iter()
                .map(|k| (k.as_float().unwrap() / c.powf(a2)).into())
                .collect();
            t.insert("k_s".into(), k_s.into());
            t.insert("joint_speed_unit".into(), "deg/s".into());
        }),
        600,
    );
    let gap = largest_gap(&rad, &deg);
    assert!(gap < 1e-9, "deg/s with K_s/c^α2 differs by {gap:e} rad");
    // Without the rescale the unit changes the law (K_s effectively × c^α2 ≈ 20.9).
    let deg_plain = joint_path(
        &group1(Table5Scheme::F, option("joint_speed_unit", "deg/s")),
        600,
    );
    assert!(largest_gap(&rad, &deg_plain) > 1e-6);
}

#[test]
fn visp_gain_argument_changes_aag_and_is_refused_on_a_constant_gain() {
    let joint = option("gain_argument", "joint_reference");
    let image = joint_path(&group1(Table5Scheme::Aag, |_| {}), 600);
    let visp = joint_path(&group1(Table5Scheme::Aag, joint), 600);
    assert!(largest_gap(&image, &visp) > 1e-6);
    // λ of (66) stays in [λ(∞), λ(0)] whatever x is.
    let s = group1(Table5Scheme::Aag, joint);
    let mut sim = Simulation::new(Models::build(&s).unwrap(), SimOptions::default()).unwrap();
    let gain = &s.scenario.controller.scheme.params["gain"];
    let (lo, hi) = (
        gain["lambda_inf"].as_float().unwrap(),
        gain["lambda_zero"].as_float().unwrap(),
    );
    for _ in 0..300 {
        sim.step().unwrap();
        let l = sim.state().controller.telemetry().lambda;
        assert!((lo..=hi).contains(&l), "λ = {l} outside [{lo}, {hi}]");
    }
    // A constant gain has no x: the option is refused, naming the field.
    let err = Models::build(&group1(Table5Scheme::A, joint))
        .err()
        .unwrap();
    let msg = format!("{err:#}");
    assert!(msg.contains("gain_argument"), "{msg}");
}

fn job(s: LoadedScenario, cap: Option<f64>) -> Job {
    Job {
        label: "group 1".into(),
        scenario: s,
        duration_cap: cap,
    }
}

#[test]
fn stopping_at_convergence_keeps_the_time_and_the_largest_error_criterion_is_later() {
    // IBUVS-A group 1 converges in about 4.3 s under the paper's protocol.
    let s = group1(Table5Scheme::A, |_| {});
    let opts = |criterion, stop| ParallelOptions {
        threads: Some(1),
        duration: Some(6.0),
        threshold_px: 10.0,
        criterion,
        stop_at_convergence: stop,
        ..ParallelOptions::default()
    };
    let run = |criterion, stop| {
        let b = run_parallel(vec![job(s.clone(), None)], &opts(criterion, stop)).unwrap();
        let r = b.outcomes[0].result.clone().unwrap();
        (r.convergent_time_s, r.summary.simulated_s)
    };
    let (full_t, full_sim) = run(Criterion::Average, false);
    let (stop_t, stop_sim) = run(Criterion::Average, true);
    let t = full_t.expect("group 1 IBUVS-A converges within 6 s");
    assert_eq!(stop_t, Some(t));
    assert!(
        stop_sim < t + 0.11 && stop_sim < full_sim,
        "{stop_sim} s simulated"
    );
    // The largest feature error is at least the average: it falls below 10 px no earlier.
    let (largest_t, _) = run(Criterion::Largest, false);
    assert!(largest_t.is_none_or(|l| l >= t), "{largest_t:?} < {t}");
}

#[test]
fn a_capped_job_stops_at_its_cap() {
    let s = group1(Table5Scheme::F, |_| {});
    let opts = ParallelOptions {
        threads: Some(1),
        threshold_px: 10.0,
        ..ParallelOptions::default()
    };
    let b = run_parallel(vec![job(s, Some(1.5))], &opts).unwrap();
    let r = b.outcomes[0].result.as_ref().unwrap();
    assert!(
        (r.summary.simulated_s - 1.5).abs() < 2e-3,
        "{}",
        r.summary.simulated_s
    );
    assert!(
        r.convergent_time_s.is_none(),
        "F does not converge in 1.5 s here"
    );
}
