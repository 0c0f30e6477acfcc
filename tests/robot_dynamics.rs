//! Issue 2: the Slotine-Li regressor identity (29)-(30), (37) and the skew-symmetry of Ḣ − 2C.

mod common;

use nalgebra::{DMatrix, DVector};

#[test]
fn regressor_times_true_parameters_equals_inverse_dynamics() {
    let model = common::mico();
    let theta = model.inertial_parameters();
    let mut rng = common::rng(10);
    let mut worst = 0.0_f64;
    for _ in 0..200 {
        let q = common::random_q(&model, &mut rng);
        let dq = common::random_vec(6, 2.0, &mut rng);
        let ddq = common::random_vec(6, 5.0, &mut rng);
        let y = model.dynamics_regressor(&q, &dq, &dq, &ddq).unwrap();
        let tau = model.inverse_dynamics(&q, &dq, &ddq, &theta).unwrap();
        worst = worst.max((&y * &theta - &tau).abs().max());
    }
    println!("max |Y_d(q,q̇,q̇,q̈)θ − RNEA| = {worst:.3e} N·m");
    assert!(worst < 1e-9, "regressor identity off by {worst}");
}

#[test]
fn regressor_with_reference_velocity_is_h_ddq_r_plus_c_dq_r_plus_g() {
    let model = common::mico();
    let theta = model.inertial_parameters();
    let mut rng = common::rng(11);
    let mut worst = 0.0_f64;
    for _ in 0..100 {
        let q = common::random_q(&model, &mut rng);
        let dq = common::random_vec(6, 2.0, &mut rng);
        let dq_r = common::random_vec(6, 2.0, &mut rng);
        let ddq_r = common::random_vec(6, 5.0, &mut rng);
        let y = model.dynamics_regressor(&q, &dq, &dq_r, &ddq_r).unwrap();
        let h = model.mass_matrix(&q, &theta).unwrap();
        let c = model.coriolis_matrix(&q, &dq, &theta).unwrap();
        let g = model.gravity_torques(&q, &theta).unwrap();
        let expect =
            &h * DVector::from_column_slice(&ddq_r) + &c * DVector::from_column_slice(&dq_r) + g;
        worst = worst.max((&y * &theta - expect).abs().max());
        // C(q, q̇) q̇ reproduces the velocity terms of Newton-Euler.
        let zero = [0.0; 6];
        let bias = model.inverse_dynamics(&q, &dq, &zero, &theta).unwrap()
            - model.gravity_torques(&q, &theta).unwrap();
        assert!((&c * DVector::from_column_slice(&dq) - bias).abs().max() < 1e-10);
    }
    println!("max |Y_d(q,q̇,q̇_r,q̈_r)θ − (Hq̈_r + Cq̇_r + g)| = {worst:.3e} N·m");
    assert!(worst < 1e-9);
}

#[test]
fn products_without_the_matrix_equal_the_regressor_products() {
    // What the controllers use for (36) and (44): Y_d θ̂ and Y_dᵀ s in O(n).
    let model = common::mico();
    let mut rng = common::rng(13);
    let (mut worst_tau, mut worst_grad) = (0.0_f64, 0.0_f64);
    for _ in 0..100 {
        let q = common::random_q(&model, &mut rng);
        let dq = common::random_vec(6, 2.0, &mut rng);
        let dq_r = common::random_vec(6, 2.0, &mut rng);
        let ddq_r = common::random_vec(6, 5.0, &mut rng);
        let s = common::random_vec(6, 1.0, &mut rng);
        // Any θ: the identities are linear in it, physical or not.
        let theta = DVector::from_vec(common::random_vec(60, 1.0, &mut rng));
        let y = model.dynamics_regressor(&q, &dq, &dq_r, &ddq_r).unwrap();
        let (tau, grad) = model
            .slotine_li_products(&q, &dq, &dq_r, &ddq_r, &theta, &s)
            .unwrap();
        let s = DVector::from_vec(s);
        worst_tau = worst_tau.max((&y * &theta - tau).abs().max());
        worst_grad = worst_grad.max((y.transpose() * &s - grad).abs().max());
    }
    println!("max |Y_d θ − product| = {worst_tau:.3e}, max |Y_dᵀ s − product| = {worst_grad:.3e}");
    // H v in one pass (the watchdog's kinetic energy) against the matrix.
    let theta = model.inertial_parameters();
    for _ in 0..20 {
        let q = common::random_q(&model, &mut rng);
        let v = common::random_vec(6, 2.0, &mut rng);
        let h = model.mass_matrix(&q, &theta).unwrap();
        let hv = model.mass_matrix_times(&q, &v, &theta).unwrap();
        assert!((h * DVector::from_vec(v) - hv).abs().max() < 1e-12);
    }
    assert!(worst_tau < 1e-10 && worst_grad < 1e-10);
}

#[test]
fn hdot_minus_two_c_is_skew_symmetric() {
    let model = common::mico();
    let theta = model.inertial_parameters();
    let mut rng = common::rng(12);
    let eps = 1e-6;
    let mut worst = 0.0_f64;
    for _ in 0..50 {
        let q = common::random_q(&model, &mut rng);
        let dq = common::random_vec(6, 2.0, &mut rng);
        let qp: Vec<f64> = q.iter().zip(&dq).map(|(a, b)| a + eps * b).collect();
        let qm: Vec<f64> = q.iter().zip(&dq).map(|(a, b)| a - eps * b).collect();
        // Ḣ along the motion, by a central difference (truncation error O(eps²)).
        let hdot: DMatrix<f64> = (model.mass_matrix(&qp, &theta).unwrap()
            - model.mass_matrix(&qm, &theta).unwrap())
            / (2.0 * eps);
        let n = hdot - 2.0 * model.coriolis_matrix(&q, &dq, &theta).unwrap();
        let sym = (&n + n.transpose()).abs().max();
        worst = worst.max(sym / n.abs().max().max(1e-12));
    }
    println!("max |N + Nᵀ| / max |N| for N = Ḣ − 2C: {worst:.3e}");
    assert!(
        worst < 1e-6,
        "Ḣ − 2C not skew: relative symmetric part {worst}"
    );
}

#[test]
fn mass_matrix_is_symmetric_positive_definite_and_forward_dynamics_inverts_rnea() {
    let model = common::mico();
    let theta = model.inertial_parameters();
    let mut rng = common::rng(13);
    for _ in 0..50 {
        let q = common::random_q(&model, &mut rng);
        let dq = common::random_vec(6, 2.0, &mut rng);
        let ddq = common::random_vec(6, 5.0, &mut rng);
        let h = model.mass_matrix(&q, &theta).unwrap();
        assert!(
            h.clone().cholesky().is_some(),
            "H(q) not positive definite at {q:?}"
        );
        let tau = model.inverse_dynamics(&q, &dq, &ddq, &theta).unwrap();
        let back = model
            .forward_dynamics(&q, &dq, tau.as_slice(), &theta)
            .unwrap()
            .unwrap();
        assert!((back - DVector::from_column_slice(&ddq)).abs().max() < 1e-8);
    }
}
