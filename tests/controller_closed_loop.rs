//! Issue 4: closed loop with ideal sensing (a camera sample at every control update, no noise,
//! 0.5 ms steps) on the rapier plant. One feature, as in the paper's proof: Q̂ is 2 × 6 and (34)
//! is exact, so Q̂q̇_r = ẑẏ_r holds and the Lyapunov function (52) must not increase.

mod common;

use testbed::{Models, RunOptions, run};
use vs_control::GainSchedule;

/// eth_cam2 reduced to the proof's setting: one feature, regulation to a fixed image point.
fn world(alpha1: f64, lambda: f64) -> Models {
    let root = common::repo();
    let mut loaded = vs_scenario::load(&root.join("scenarios/eth_cam2.toml"), &root).unwrap();
    let sc = &mut loaded.scenario;
    sc.board.file = root
        .join("tests/data/one_feature_board.toml")
        .display()
        .to_string();
    sc.sensor.continuous = true;
    sc.plant.dt = 5e-4;
    sc.controller.rate_hz = 2000.0;
    sc.trajectory.radius = 0.0;
    // A correct prior: the law, not the prior's error, is under test. V (52) then starts from its
    // image and velocity terms alone and the adaptation (44)-(46) runs from the true parameters.
    let cam = vs_vision::Camera::from_toml_file(root.join(&sc.camera.file)).unwrap();
    sc.controller.prior.intrinsics = [cam.fx, cam.fy, cam.u0, cam.v0];
    sc.controller.prior.placement = sc.mounting.placement();
    sc.controller.prior.dynamics_scale = 1.0;
    // The plant is the URDF (no arm as built) and the prior's feature is the true one.
    sc.plant.as_built = None;
    let board = vs_vision::Board::from_toml_file(root.join(&sc.board.file)).unwrap();
    sc.controller.prior.features = Some(
        board
            .features
            .iter()
            .map(|f| f.position.coords.into())
            .collect(),
    );
    testbed::controllers::edit_ibuvs(&mut loaded, |cfg| {
        cfg.alpha1 = alpha1;
        cfg.name = if alpha1 < 1.0 {
            "IBUVS-F".into()
        } else {
            "IBUVS-A".into()
        };
        cfg.gain = GainSchedule::Constant { lambda };
        // The proof's setting in pixel units, independent of eth_cam2's tuning.
        cfg.set_image_scale(1.0);
        cfg.sigma_threshold = 1e-6;
        cfg.k_y = 1e-3;
        cfg.k_s = vec![3.0, 3.0, 3.0, 1.0, 1.0, 1.0];
        // (44) off: with θ̂_d adapting, its integral of s_q absorbs the slowly varying image torque
        // Q̂ᵀK_y sig(Δy)^α1 (NOTES §2) and the K_y term, the finite-time one, fades.
        cfg.psi_d_inv = 0.0;
    })
    .unwrap();
    Models::build(&loaded).unwrap()
}

fn run_for(world: Models, seconds: f64) -> testbed::RunResult {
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
        let worst = v
            .windows(2)
            .map(|w| w[1] - w[0])
            .fold(f64::NEG_INFINITY, f64::max);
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
        assert!(
            s.final_error_px < 0.5,
            "{label}: final error {} px",
            s.final_error_px
        );
        // V may settle above zero (the estimates need not converge to the truth), but it must
        // not rise: the bound is rounding (1e-9 of V0), far below one step's decrease.
        assert!(v[v.len() - 1] < 0.5 * v0, "{label}: V did not decrease");
        assert!(worst < 1e-9 * v0, "{label}: V rose by {worst} in one step");
    }
}

/// Time at which the error first falls below `level` (px).
fn first_below(r: &testbed::RunResult, level: f64) -> Option<f64> {
    r.samples.iter().find(|s| s.err_avg_px < level).map(|s| s.t)
}

#[test]
fn finite_time_versus_exponential_decay() {
    // Criterion: the decay rate per decade of error, r_d = ln 10 / (time from 10^-d+1 to 10^-d
    // px). Exponential decay has a constant rate; a finite-time law's rate grows as the error
    // shrinks (|e|^α1 with α1 < 1 has an unbounded gain at 0). IBUVS-F must speed up by at least
    // 1.5× from the 10 → 1 px decade to the 0.1 → 0.01 px decade; IBUVS-A's decade rates must stay
    // within a factor 1.6 of each other and at or above λ (the λ term of (31) alone gives λ; the
    // K_y term of (36) adds to it).
    let lambda = 0.5;
    let f = run_for(world(0.6, lambda), 8.0);
    let a = run_for(world(1.0, lambda), 8.0);
    let mut rates = Vec::new();
    for (label, r) in [("IBUVS-F", &f), ("IBUVS-A", &a)] {
        let levels = [10.0, 1.0, 0.1, 0.01];
        let times: Vec<f64> = levels
            .iter()
            .map(|l| first_below(r, *l).unwrap_or_else(|| panic!("{label} reaches {l} px")))
            .collect();
        let r_d: Vec<f64> = times
            .windows(2)
            .map(|w| std::f64::consts::LN_10 / (w[1] - w[0]))
            .collect();
        println!(
            "{label}: below 10/1/0.1/0.01 px at {:.3}/{:.3}/{:.3}/{:.3} s; decade rates {:.2}, {:.2}, {:.2} 1/s",
            times[0], times[1], times[2], times[3], r_d[0], r_d[1], r_d[2]
        );
        rates.push(r_d);
    }
    let (fr, ar) = (&rates[0], &rates[1]);
    assert!(
        fr[2] / fr[0] > 1.5,
        "IBUVS-F does not speed up near the equilibrium: {fr:?}"
    );
    let (amax, amin) = (
        ar.iter().copied().fold(0.0, f64::max),
        ar.iter().copied().fold(f64::INFINITY, f64::min),
    );
    assert!(amax / amin < 1.6, "IBUVS-A's rate is not constant: {ar:?}");
    assert!(
        amin >= lambda,
        "IBUVS-A decays slower than λ = {lambda}: {ar:?}"
    );
}
