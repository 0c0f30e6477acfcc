//! The Gram-eigen damped least squares the controllers use against the SVD pseudo-inverse.

use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use vs_control::{damped_least_squares, damped_pseudo_inverse};

/// A random m × n matrix with singular values spread over `decades` decades.
fn conditioned(m: usize, n: usize, decades: f64, rng: &mut ChaCha8Rng) -> DMatrix<f64> {
    let g = DMatrix::from_fn(m, n, |_, _| rng.random_range(-1.0..1.0));
    let svd = g.svd(true, true);
    let k = m.min(n);
    let s = DVector::from_fn(k, |i, _| {
        300.0 * 10f64.powf(-decades * i as f64 / (k - 1) as f64)
    });
    svd.u.unwrap() * DMatrix::from_diagonal(&s) * svd.v_t.unwrap()
}

#[test]
fn gram_solution_matches_the_svd_pseudo_inverse() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut worst = 0.0_f64;
    for &(m, n) in &[(8, 6), (6, 6), (2, 6), (4, 6), (12, 6)] {
        for decades in [0.5, 2.0, 3.0, 5.0] {
            for (thr, mu) in [(1e-3, 0.0), (5.0, 20.0), (50.0, 20.0)] {
                let a = conditioned(m, n, decades, &mut rng);
                let b = DVector::from_fn(m, |_, _| rng.random_range(-1.0..1.0));
                let p = damped_pseudo_inverse(&a, thr, mu).unwrap();
                let s = damped_least_squares(&a, &b, thr, mu).unwrap();
                let x = &p.inverse * &b;
                let rel = (&x - &s.x).norm() / x.norm().max(1e-300);
                worst = worst.max(rel);
                // Squaring σ costs ε·cond² of relative accuracy (cond = 10^decades, undamped).
                let bound = (10.0 * f64::EPSILON * 10f64.powf(2.0 * decades)).max(1e-10);
                assert!(
                    rel < bound,
                    "{m}×{n}, {decades} decades, threshold {thr}: relative difference {rel:.3e}"
                );
                assert!((p.damping - s.damping).abs() <= 1e-6 * p.damping.max(1.0));
                let smin = *p.singular_values.last().unwrap();
                match s.sigma_min {
                    // The Cholesky test established σ_min ≥ threshold.
                    None => assert!(smin >= thr * (1.0 - 1e-9), "σ_min {smin} < {thr}"),
                    Some(v) => assert!((v - smin).abs() <= 1e-6 * p.singular_values[0]),
                }
                let sv = vs_control::singular_values_via_gram(&a).unwrap();
                for (u, v) in p.singular_values.iter().zip(&sv) {
                    assert!((u - v).abs() <= 1e-6 * p.singular_values[0]);
                }
            }
        }
    }
    println!("worst relative difference Gram vs SVD: {worst:.3e}");
}

#[test]
fn non_finite_input_is_refused() {
    let mut a = DMatrix::from_element(8, 6, 1.0);
    a[(3, 2)] = f64::NAN;
    assert!(damped_least_squares(&a, &DVector::zeros(8), 1.0, 1.0).is_none());
}

#[test]
fn the_solver_with_memory_matches_fresh_decompositions_along_a_sequence() {
    // As in the control loop: Q̂ drifts a little per update; the solver carries its eigenvectors.
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let base = conditioned(8, 6, 2.5, &mut rng);
    let drift = DMatrix::from_fn(8, 6, |_, _| rng.random_range(-1.0..1.0));
    let b = DVector::from_fn(8, |_, _| rng.random_range(-1.0..1.0));
    let mut solver = vs_control::DampedSolver::default();
    let mut worst = 0.0_f64;
    // Slow drift (the control loop's case: inverse iteration from the last eigenvector) and fast
    // drift (full decompositions); thresholds above σ_min (damped) and below it.
    for k in 0..4000 {
        let step = if k < 2000 { 1e-3 } else { 0.05 };
        let a = &base + &drift * (step * k as f64);
        for (thr, mu) in [(5.0, 20.0), (1e-3, 0.0)] {
            let cold = damped_least_squares(&a, &b, thr, mu).unwrap();
            let warm = solver.solve(&a, &b, thr, mu).unwrap();
            let rel = (&cold.x - &warm.x).norm() / cold.x.norm();
            worst = worst.max(rel);
            assert!(rel < 1e-9, "step {k}: {rel:.3e}");
            assert!(
                (cold.damping - warm.damping).abs() <= 1e-9 * cold.damping.max(1.0),
                "step {k}: μ² {} vs {}",
                cold.damping,
                warm.damping
            );
        }
    }
    println!(
        "solver with memory vs fresh decomposition over 4000 updates: worst relative {worst:.3e}"
    );
}
