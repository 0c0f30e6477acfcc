//! The implicit (backward-Euler) discretization of the fractional terms of (36)
//! ([`vs_control::sig_implicit`]): the root of its scalar equation, its sign, monotonicity and
//! bounds over random inputs, and the nominal sampled loop it gives against the explicit one.

mod common;

use common::{base_config, controller, features, mico, prior_m, sequence};
use proptest::prelude::*;
use vs_control::regressor::{depth_parameters, kinematic_parameters};
use vs_control::{
    Controller, Discretization, Ibuvs, InitialEstimates, WarningKind, sig_implicit, sig_scalar,
};

/// x of x + c·sig(x)^α = ξ from the returned sig(x)^α.
fn root(term: f64, alpha: f64) -> f64 {
    term.abs().powf(1.0 / alpha).copysign(term)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    /// The returned sig(x)^α solves x + c·sig(x)^α = ξ to rounding (relative to |ξ|).
    #[test]
    fn the_root_satisfies_its_equation(
        xi in -1e3f64..1e3,
        log_c in -6f64..6.0,
        alpha in 0.05f64..1.0,
    ) {
        let c = 10f64.powf(log_c);
        let term = sig_implicit(xi, c, alpha);
        let x = root(term, alpha);
        let lhs = x + c * term;
        prop_assert!((lhs - xi).abs() <= 1e-12 * xi.abs().max(1e-300) + 1e-300,
            "ξ {xi}, c {c}, α {alpha}: x {x}, x + c·sig(x)^α = {lhs}");
    }

    /// Odd, of ξ's sign, below the explicit value and ξ/c, increasing in ξ, decreasing in c.
    #[test]
    fn sign_bounds_and_monotonicity(
        xi in -50f64..50.0,
        d in 1e-9f64..10.0,
        log_c in -4f64..4.0,
        alpha in 0.1f64..1.0,
    ) {
        let c = 10f64.powf(log_c);
        let f = sig_implicit(xi, c, alpha);
        prop_assert_eq!(sig_implicit(-xi, c, alpha), -f);
        if xi != 0.0 {
            prop_assert_eq!(f.signum(), xi.signum());
        }
        prop_assert!(f.abs() <= sig_scalar(xi, alpha).abs() * (1.0 + 1e-12));
        prop_assert!(f.abs() <= xi.abs() / c * (1.0 + 1e-12));
        prop_assert!(sig_implicit(xi + d, c, alpha) >= f);
        prop_assert!(sig_implicit(xi, 2.0 * c, alpha).abs() <= f.abs() * (1.0 + 1e-12));
    }
}

/// s = 0 gives exactly zero; c = 0 is the explicit value; α = 1 is ξ/(1 + c).
#[test]
fn zero_explicit_and_linear_cases_are_exact() {
    for alpha in [0.3, 0.6, 0.75, 0.999] {
        for c in [0.0, 1e-6, 1.0, 1e6] {
            assert_eq!(sig_implicit(0.0, c, alpha), 0.0);
            assert_eq!(sig_implicit(-0.0, c, alpha), 0.0);
        }
        assert_eq!(sig_implicit(0.37, 0.0, alpha), sig_scalar(0.37, alpha));
    }
    assert_eq!(sig_implicit(3.0, 2.0, 1.0), 1.0);
}

/// The nominal joint loop m·ṡ = −k·sig(s)^α sampled every h with the term held. Implicit: s
/// decays monotonically without changing sign, and near zero
/// s_{k+1} ≈ (s_k / (h·k/m))^(1/α), faster than any geometric rate. Explicit: it overshoots
/// and settles into a period-2 cycle of amplitude ≈ (h·k / (2m))^(1/(1−α)).
#[test]
fn the_nominal_sampled_loop_converges_as_the_continuous_law_where_the_explicit_one_cycles() {
    let (m, k, h, alpha) = (0.04, 30.0, 1e-3, 0.75);
    let c = h * k / m;
    let mut s = 0.5_f64;
    let mut ratios = Vec::new();
    for step in 0..60 {
        let next = s - c * sig_implicit(s, c, alpha);
        assert!(
            next.abs() < s.abs() || s == 0.0,
            "step {step}: {s} → {next}"
        );
        assert!(
            next == 0.0 || next.signum() == s.signum(),
            "step {step}: sign changed"
        );
        // (s/c)^(1/α) is the root's leading term where x ≪ c·x^α (x + c·x^α = s): its relative
        // error is about x^(1−α) / (α c).
        let predicted = (s / c).powf(1.0 / alpha);
        if next != 0.0 && predicted.powf(1.0 - alpha) / c < 0.01 {
            assert!(
                (next / predicted - 1.0).abs() < 0.02,
                "{next} vs {predicted}"
            );
            ratios.push(next / s);
        }
        s = next;
        if s.abs() < 1e-300 {
            break;
        }
    }
    assert!(s.abs() < 1e-100, "did not converge: {s}");
    // Super-geometric: each step's contraction ratio is smaller than the previous one's.
    assert!(ratios.len() >= 3, "{ratios:?}");
    assert!(ratios.windows(2).all(|w| w[1] < w[0]), "{ratios:?}");

    // The explicit law from the same start.
    let mut s = 0.5_f64;
    let mut signs = 0;
    let mut tail = Vec::new();
    for step in 0..4000 {
        let next = s - c * sig_scalar(s, alpha);
        if next.signum() != s.signum() {
            signs += 1;
        }
        if step >= 3900 {
            tail.push(next.abs());
        }
        s = next;
    }
    assert!(
        signs > 1000,
        "the explicit loop should alternate, changed sign {signs} times"
    );
    let amplitude = tail.iter().copied().fold(0.0, f64::max);
    let predicted = (c / 2.0).powf(1.0 / (1.0 - alpha));
    assert!(
        (amplitude / predicted - 1.0).abs() < 0.05,
        "cycle amplitude {amplitude:.3e}, predicted {predicted:.3e}"
    );
}

/// On the fixture's sequence the implicit controller gives finite torques that differ from the
/// explicit one's (the fractional terms are sampled elsewhere), never warns of a fallback, and
/// with IBUVS-A's α1 = 1 (no fractional term) it is the explicit law bit for bit.
#[test]
fn the_implicit_controller_changes_only_the_fractional_terms() {
    let model = mico();
    let steps = sequence(&model);
    let implicit = vs_control::IbuvsConfig {
        discretization: Discretization::Implicit,
        prior_armature: vec![0.02, 0.02, 0.02, 0.005, 0.005, 0.005],
        ..base_config()
    };
    let (mut e, mut i) = (
        controller(&model, base_config()),
        controller(&model, implicit.clone()),
    );
    let mut differ = 0;
    for s in &steps {
        let (te, ti) = (e.update(&s.input()).unwrap(), i.update(&s.input()).unwrap());
        assert!(ti.tau.iter().all(|v| v.is_finite()));
        assert!(
            !ti.warnings
                .iter()
                .any(|w| w.kind == WarningKind::ImplicitFallback)
        );
        differ += usize::from(te.tau != ti.tau);
    }
    assert!(
        differ > steps.len() / 2,
        "{differ} of {} updates differ",
        steps.len()
    );

    let a = |d| vs_control::IbuvsConfig {
        name: "IBUVS-A".into(),
        alpha1: 1.0,
        discretization: d,
        ..implicit.clone()
    };
    let (mut e, mut i) = (
        controller(&model, a(Discretization::Explicit)),
        controller(&model, a(Discretization::Implicit)),
    );
    for s in &steps {
        let bits = |t: Vec<f64>| t.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(
            bits(e.update(&s.input()).unwrap().tau),
            bits(i.update(&s.input()).unwrap().tau)
        );
    }
}

/// A prior inertia that is not positive definite (θ̂_d(0) = 0, no armature): every update warns
/// and falls back to the explicit law, bit for bit.
#[test]
fn an_invalid_prior_inertia_falls_back_to_the_explicit_law_and_says_so() {
    let model = mico();
    let steps = sequence(&model);
    let build = |d| {
        let cfg = vs_control::IbuvsConfig {
            discretization: d,
            ..base_config()
        };
        let (m, xs) = (prior_m(), features(0.01));
        let init = InitialEstimates {
            theta_d: nalgebra::DVector::zeros(model.inertial_parameters().len()),
            theta_k: xs.iter().map(|x| kinematic_parameters(&m, x)).collect(),
            theta_z: xs.iter().map(|x| depth_parameters(&m, x)).collect(),
        };
        Ibuvs::new(
            model.clone(),
            vs_robot::CameraMounting::EyeToHand,
            cfg,
            init,
        )
        .unwrap()
    };
    let (mut e, mut i) = (
        build(Discretization::Explicit),
        build(Discretization::Implicit),
    );
    for s in steps.iter().take(50) {
        let (te, ti) = (e.update(&s.input()).unwrap(), i.update(&s.input()).unwrap());
        assert!(
            ti.warnings
                .iter()
                .any(|w| w.kind == WarningKind::ImplicitFallback)
        );
        assert!(
            !te.warnings
                .iter()
                .any(|w| w.kind == WarningKind::ImplicitFallback)
        );
        let bits = |t: &[f64]| t.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&te.tau), bits(&ti.tau));
    }
}
