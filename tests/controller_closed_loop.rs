//! Issue 4: closed loop with ideal sensing (a camera sample at every control update, no noise,
//! 0.5 ms steps) on the rapier plant. One feature, as in the paper's proof: Q̂ is 2 × 6 and (34)
//! is exact, so Q̂q̇_r = ẑẏ_r holds and the Lyapunov function (52) must not increase.

mod common;

use testbed::{RunOptions, World, run};
use vs_control::GainSchedule;
use vs_scenario::SchemeSpec;

/// eth_cam2 reduced to the proof's setting: one feature, regulation to a fixed image point.
fn world(alpha1: f64, lambda: f64) -> World {
    let root = common::repo();
    let mut loaded = vs_scenario::load(&root.join("scenarios/eth_cam2.toml"), &root).unwrap();
    let sc = &mut loaded.scenario;
    sc.board.file = root.join("tests/data/one_feature_board.toml").display().to_string();
    sc.sensor.continuous = true;
    sc.plant.dt = 5e-4;
    sc.controller.rate_hz = 2000.0;
    sc.trajectory.radius = 0.0;
    if let SchemeSpec::Ibuvs(cfg) = &mut sc.controller.scheme {
        cfg.alpha1 = alpha1;
        cfg.name = if alpha1 < 1.0 { "IBUVS-F".into() } else { "IBUVS-A".into() };
        cfg.gain = GainSchedule::Constant { lambda };
        cfg.sigma_threshold = 1e-6;
        cfg.k_y = 1e-3;
    }
    World::build(loaded).unwrap()
}

fn run_for(world: World, seconds: f64) -> testbed::RunResult {
    let opts = RunOptions {
        duration: Some(seconds),
        ..RunOptions::default()
    };
    run(world, &opts).unwrap()
}

#[test]
fn lyapunov_function_does_not_increase_and_the_error_converges() {
    for (alpha1, label) in [(0.6, "IBUVS-F"), (1.0, "IBUVS-A")] {
        let r = run_for(world(alpha1, 0.5), 8.0);
        let s = &r.summary;
        let v: Vec<f64> = r.samples.iter().filter_map(|x| x.lyapunov).collect();
        let v0 = v[0];
        let worst = v.windows(2).map(|w| w[1] - w[0]).fold(f64::NEG_INFINITY, f64::max);
        let ups = v.windows(2).filter(|w| w[1] > w[0]).count();
        println!(
            "{label}: V {:.4e} → {:.4e}; largest step increase {worst:.3e} ({:.2e} of V0), {ups} of {} steps up; error {:.2} → {:.4} px",
            v0,
            v[v.len() - 1],
            worst / v0,
            v.len() - 1,
            s.initial_error_px,
            s.final_error_px
        );
        assert!(s.stopped_early.is_none(), "{:?}", s.stopped_early);
        assert!(s.final_error_px < 0.5, "{label}: final error {} px", s.final_error_px);
        assert!(v[v.len() - 1] < 0.05 * v0, "{label}: V did not decay");
        assert!(worst < 1e-3 * v0, "{label}: V rose by {worst} in one step");
    }
}

/// Time at which the error first falls below `level` (px).
fn first_below(r: &testbed::RunResult, level: f64) -> Option<f64> {
    r.samples.iter().find(|s| s.err_avg_px < level).map(|s| s.t)
}

#[test]
fn finite_time_versus_exponential_decay() {
    // Criterion: the time from 1 px to 0.01 px (two decades) over the time from 10 px to 1 px
    // (one decade). Exponential decay gives 2; a finite-time law, whose rate grows as the error
    // shrinks, gives less than 1.
    let f = run_for(world(0.6, 0.5), 8.0);
    let a = run_for(world(1.0, 0.5), 8.0);
    let mut ratios = Vec::new();
    for (label, r) in [("IBUVS-F", &f), ("IBUVS-A", &a)] {
        let t10 = first_below(r, 10.0).expect("reaches 10 px");
        let t1 = first_below(r, 1.0).expect("reaches 1 px");
        let t001 = first_below(r, 0.01).expect("reaches 0.01 px");
        let ratio = (t001 - t1) / (t1 - t10);
        // Log-linear fit of the error between 1 and 0.01 px: the decay rate (1/s).
        let pts: Vec<(f64, f64)> = r.samples.iter().filter(|s| s.t >= t1 && s.t <= t001).map(|s| (s.t, s.err_avg_px.ln())).collect();
        let n = pts.len() as f64;
        let (mx, my) = (pts.iter().map(|p| p.0).sum::<f64>() / n, pts.iter().map(|p| p.1).sum::<f64>() / n);
        let slope = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum::<f64>() / pts.iter().map(|p| (p.0 - mx).powi(2)).sum::<f64>();
        println!(
            "{label}: 10 px at {t10:.3} s, 1 px at {t1:.3} s, 0.01 px at {t001:.3} s; (t_0.01 − t_1)/(t_1 − t_10) = {ratio:.3}; log-slope below 1 px {slope:.3} 1/s"
        );
        ratios.push((ratio, -slope));
    }
    assert!(ratios[0].0 < 1.0, "IBUVS-F decays no faster than exponentially: ratio {}", ratios[0].0);
    assert!((1.5..=2.6).contains(&ratios[1].0), "IBUVS-A is not exponential: ratio {}", ratios[1].0);
    assert!(ratios[1].1 >= 0.5 * 0.9, "IBUVS-A's rate {} is below λ = 0.5", ratios[1].1);
}
