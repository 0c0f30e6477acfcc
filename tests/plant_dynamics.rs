//! Issue 2: the rapier multibody against the robot model's own dynamics.

mod common;

use nalgebra::{DMatrix, DVector};
use vs_plant::{Plant, PlantConfig};
use vs_robot::RobotModel;

fn plant(model: &RobotModel, dt: f64, substeps: usize) -> Plant {
    let mut c = PlantConfig::ideal(model.dof());
    c.dt = dt;
    c.substeps = substeps;
    c.clamp_to_effort_limits = false;
    Plant::new(model, &c).unwrap()
}

/// Forward dynamics of the model with a diagonal armature added to H.
fn model_acceleration(
    model: &RobotModel,
    q: &[f64],
    dq: &[f64],
    tau: &[f64],
    armature: &[f64],
) -> DVector<f64> {
    let theta = model.inertial_parameters();
    let h = model.mass_matrix(q, &theta).unwrap()
        + DMatrix::from_diagonal(&DVector::from_column_slice(armature));
    let bias = model.inverse_dynamics(q, dq, &[0.0; 6], &theta).unwrap();
    h.cholesky()
        .unwrap()
        .solve(&(DVector::from_column_slice(tau) - bias))
}

fn accel_after_one_step(p: &mut Plant, q: &[f64], dq: &[f64], tau: &[f64]) -> DVector<f64> {
    p.set_state(q, dq).unwrap();
    p.apply_torque(tau).unwrap();
    p.step().unwrap();
    (DVector::from_vec(p.dq()) - DVector::from_column_slice(dq)) / p.dt()
}

#[test]
fn plant_starts_where_it_is_put_and_links_follow_the_model() {
    let model = common::mico();
    let mut p = plant(&model, 1e-3, 4);
    let mut rng = common::rng(20);
    for _ in 0..20 {
        let q = common::random_q(&model, &mut rng);
        let dq = common::random_vec(6, 1.0, &mut rng);
        p.set_state(&q, &dq).unwrap();
        let got_q = p.q();
        for j in 0..6 {
            assert!(
                (got_q[j] - q[j]).abs() < 1e-12,
                "q{j}: set {} read {}",
                q[j],
                got_q[j]
            );
        }
        assert_eq!(p.dq(), dq);
        for (a, b) in p.link_poses().iter().zip(model.link_poses(&q).unwrap()) {
            assert!((a.translation.vector - b.translation.vector).norm() < 1e-9);
            assert!((a.rotation.inverse() * b.rotation).angle() < 1e-9);
        }
    }
}

#[test]
fn rapier_acceleration_equals_model_forward_dynamics_at_rest() {
    let model = common::mico();
    let mut rng = common::rng(21);
    let mut worst = 0.0_f64;
    for armature in [vec![0.0; 6], vec![0.02, 0.02, 0.02, 0.005, 0.005, 0.005]] {
        let mut c = PlantConfig::ideal(6);
        c.substeps = 1;
        c.armature = armature.clone();
        c.clamp_to_effort_limits = false;
        let mut p = Plant::new(&model, &c).unwrap();
        for _ in 0..100 {
            let q = common::random_q(&model, &mut rng);
            let tau = common::random_vec(6, 3.0, &mut rng);
            let zero = [0.0; 6];
            // At q̇ = 0 one symplectic-Euler step gives Δq̇/dt = q̈(q, 0, τ) exactly: no Coriolis term,
            // and the implicit Coriolis linearisation vanishes at zero velocity.
            let a = accel_after_one_step(&mut p, &q, &zero, &tau);
            let m = model_acceleration(&model, &q, &zero, &tau, &armature);
            worst = worst.max((&a - &m).norm() / m.norm());
        }
    }
    println!("at q̇ = 0: max relative error of rapier's q̈ against H⁻¹(τ − g) = {worst:.3e}");
    assert!(worst < 1e-6, "relative error {worst}");
}

#[test]
fn rapier_acceleration_with_velocity_is_first_order_accurate() {
    // With q̇ ≠ 0 rapier solves (H + dt·∂c/∂q̇)Δq̇ = dt(τ − c − g) (linearly implicit Coriolis), so
    // Δq̇/dt = q̈ − dt·H⁻¹(∂c/∂q̇)q̈ + O(dt²): the error is first order in dt. The test measures it
    // at dt and dt/10 and requires (a) the error to fall by at least 5× (first order gives 10×) and
    // (b) at dt = 1e-4 s a relative error below 1e-3 (|dt·H⁻¹∂c/∂q̇| ≈ dt·|q̇|·O(10) for this arm).
    let model = common::mico();
    let mut rng = common::rng(22);
    let (mut coarse, mut fine) = (0.0_f64, 0.0_f64);
    for _ in 0..50 {
        let q = common::random_q(&model, &mut rng);
        let dq = common::random_vec(6, 1.0, &mut rng);
        let tau = common::random_vec(6, 3.0, &mut rng);
        let m = model_acceleration(&model, &q, &dq, &tau, &[0.0; 6]);
        let a1 = accel_after_one_step(&mut plant(&model, 1e-3, 1), &q, &dq, &tau);
        let a2 = accel_after_one_step(&mut plant(&model, 1e-4, 1), &q, &dq, &tau);
        coarse = coarse.max((&a1 - &m).norm() / m.norm());
        fine = fine.max((&a2 - &m).norm() / m.norm());
    }
    println!(
        "|q̇| ≤ 1 rad/s: max relative q̈ error {coarse:.3e} at dt = 1e-3 s, {fine:.3e} at dt = 1e-4 s"
    );
    assert!(fine < 1e-3, "relative error {fine} at dt = 1e-4");
    assert!(
        coarse / fine > 5.0,
        "error does not shrink first-order: {coarse} → {fine}"
    );
}

/// Kinetic (with armature) plus potential energy of the model at (q, q̇).
fn energy(model: &RobotModel, q: &[f64], dq: &[f64], armature: f64) -> f64 {
    let theta = model.inertial_parameters();
    let h = model.mass_matrix(q, &theta).unwrap();
    let v = DVector::from_column_slice(dq);
    let kinetic = 0.5 * v.dot(&(&h * &v)) + 0.5 * armature * v.norm_squared();
    let poses = model.link_poses(q).unwrap();
    let potential: f64 = model
        .links
        .iter()
        .zip(&poses)
        .skip(1)
        .map(|(l, t)| {
            -l.inertial.mass
                * model
                    .gravity
                    .dot(&t.transform_point(&l.inertial.com).coords)
        })
        .sum();
    kinetic + potential
}

const Q0: [f64; 6] = [0.3, 2.2, 1.5, 0.4, 1.0, 0.2];
const DQ0: [f64; 6] = [0.2, -0.1, 0.3, 0.5, -0.4, 0.6];

/// Largest |E − E0| over `seconds` of unforced motion from (Q0, DQ0), for each substep count.
fn energy_drift(model: &RobotModel, armature: f64, seconds: f64) -> Vec<(f64, f64)> {
    let e0 = energy(model, &Q0, &DQ0, armature);
    [1, 2, 4]
        .iter()
        .map(|&substeps| {
            let mut c = PlantConfig::ideal(6);
            c.substeps = substeps;
            c.armature = vec![armature; 6];
            // The free fall from Q0 under gravity drives joint 2 into its URDF limit within
            // 5 s (tests/plant_limits.rs); rapier's limit stops it inelastically, which takes
            // energy out. This test measures the integrator, so the limits are off.
            c.enforce_position_limits = false;
            let mut p = Plant::new(model, &c).unwrap();
            p.set_state(&Q0, &DQ0).unwrap();
            let mut worst = 0.0_f64;
            for _ in 0..(seconds / c.dt).round() as usize {
                p.step().unwrap();
                worst = worst.max((energy(model, &p.q(), &p.dq(), armature) - e0).abs());
            }
            (worst, e0)
        })
        .collect()
}

#[test]
fn free_motion_energy_drift_is_bounded_and_shrinks_with_substeps() {
    // (a) The ideal plant (no damping, no armature) without gravity: pure inertial motion, whose
    // kinetic energy the integrator must keep. Bound at 4 substeps, dt = 1 ms: 0.1 % of E0.
    let mut free = common::mico();
    free.gravity = nalgebra::Vector3::zeros();
    let a = energy_drift(&free, 0.0, 5.0);
    // (b) Free fall under gravity with a 0.01 kg·m² armature per joint (the scenarios' plant). Bound
    // at 4 substeps: 5 % of E0. Without armature the wrist links (≈1e-4 kg·m² about their axes)
    // whip to hundreds of rad/s in a free fall and the drift is of the order of E0 itself; that
    // case is printed, not bounded, and is why the scenarios model the actuators' rotor inertia.
    let gravity = common::mico();
    let b = energy_drift(&gravity, 0.01, 5.0);
    let c = energy_drift(&gravity, 0.0, 5.0);
    for (label, d) in [
        ("no gravity, no armature", &a),
        ("gravity, armature 0.01", &b),
        ("gravity, no armature (not bounded)", &c),
    ] {
        for (s, (w, e0)) in [1, 2, 4].iter().zip(d.iter()) {
            println!(
                "{label}: substeps {s}: max |E − E0| over 5 s = {w:.4e} J ({:.3e} of E0 = {e0:.4} J)",
                w / e0
            );
        }
    }
    assert!(a[2].0 < 1e-3 * a[2].1, "ideal zero-g drift {} J", a[2].0);
    assert!(
        b[2].0 < 0.05 * b[2].1,
        "gravity + armature drift {} J",
        b[2].0
    );
    for d in [&a, &b] {
        assert!(
            d[1].0 < d[0].0 && d[2].0 < d[1].0,
            "drift does not shrink with substeps: {d:?}"
        );
    }
}

#[test]
fn gravity_compensation_holds_the_arm_in_three_configurations() {
    let model = common::mico();
    let theta = model.inertial_parameters();
    for q0 in [
        [0.0, 3.0, 3.3, 0.0, 0.0, 0.0],
        [0.5, 2.4, 1.2, 0.3, 1.2, -0.4],
        [-1.0, 3.8, 4.5, 2.0, -0.8, 1.0],
    ] {
        let mut p = plant(&model, 1e-3, 4);
        p.set_state(&q0, &[0.0; 6]).unwrap();
        let mut worst = 0.0_f64;
        for _ in 0..2000 {
            let g = model.gravity_torques(&p.q(), &theta).unwrap();
            p.apply_torque(g.as_slice()).unwrap();
            p.step().unwrap();
            for (a, b) in p.q().iter().zip(&q0) {
                worst = worst.max((a - b).abs());
            }
        }
        println!("τ = g(q) at {q0:?}: max joint motion over 2 s = {worst:.3e} rad");
        assert!(worst < 1e-4, "arm moved {worst} rad");
    }
}

#[test]
fn torques_above_the_effort_limit_are_clamped_and_counted() {
    let model = common::mico();
    let mut p = Plant::new(&model, &PlantConfig::ideal(6)).unwrap();
    let limits = model.effort_limits();
    let request = [100.0, -100.0, 1.0, 25.0, -1.0, 0.0];
    let report = p.apply_torque(&request).unwrap();
    assert_eq!(report.clamped_joints, vec![0, 1, 3]);
    assert_eq!(
        report.applied,
        vec![limits[0], -limits[1], 1.0, limits[3], -1.0, 0.0]
    );
    p.step().unwrap();
    p.step().unwrap();
    assert_eq!(p.clamp_events(), 6);
    assert_eq!(p.applied_torque(), report.applied.as_slice());
}

#[test]
fn non_finite_or_misshaped_inputs_are_refused() {
    let model = common::mico();
    let mut p = Plant::new(&model, &PlantConfig::ideal(6)).unwrap();
    assert!(
        p.apply_torque(&[f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0])
            .is_err()
    );
    assert!(p.apply_torque(&[0.0; 5]).is_err());
    assert!(
        p.set_state(&[0.0; 6], &[f64::INFINITY, 0.0, 0.0, 0.0, 0.0, 0.0])
            .is_err()
    );
    let mut bad = PlantConfig::ideal(6);
    bad.dt = -1.0;
    assert!(
        Plant::new(&model, &bad)
            .unwrap_err()
            .to_string()
            .contains("dt")
    );
    let mut bad = PlantConfig::ideal(6);
    bad.armature = vec![-1.0; 6];
    assert!(
        Plant::new(&model, &bad)
            .unwrap_err()
            .to_string()
            .contains("armature")
    );
}

/// One RK4 step of the model's own dynamics (with a diagonal armature).
fn rk4_step(
    model: &RobotModel,
    q: &[f64],
    dq: &[f64],
    dt: f64,
    armature: &[f64],
) -> (Vec<f64>, Vec<f64>) {
    let f = |q: &[f64], v: &[f64]| model_acceleration(model, q, v, &[0.0; 6], armature);
    let add = |a: &[f64], b: &DVector<f64>, s: f64| -> Vec<f64> {
        a.iter().zip(b.iter()).map(|(x, y)| x + s * y).collect()
    };
    let v0 = DVector::from_column_slice(dq);
    let a1 = f(q, dq);
    let (q2, v2) = (add(q, &v0, dt / 2.0), add(dq, &a1, dt / 2.0));
    let a2 = f(&q2, &v2);
    let v2d = DVector::from_column_slice(&v2);
    let (q3, v3) = (add(q, &v2d, dt / 2.0), add(dq, &a2, dt / 2.0));
    let a3 = f(&q3, &v3);
    let v3d = DVector::from_column_slice(&v3);
    let (q4, v4) = (add(q, &v3d, dt), add(dq, &a3, dt));
    let a4 = f(&q4, &v4);
    let v4d = DVector::from_column_slice(&v4);
    let dqsum = (&v0 + 2.0 * v2d + 2.0 * v3d + v4d) / 6.0;
    let ddqsum = (a1 + 2.0 * a2 + 2.0 * a3 + a4) / 6.0;
    (add(q, &dqsum, dt), add(dq, &ddqsum, dt))
}

#[test]
fn trajectory_error_against_rk4_shrinks_with_substeps() {
    // Reference: RK4 of the model at 0.25 ms (its own error is orders below rapier's). Two cases:
    // the ideal plant without gravity over 2 s, and a free fall under gravity with the scenarios'
    // armature over 0.5 s: a falling six-link chain is chaotic, so after about a second any two
    // integrators (RK4 at two step sizes included) part ways and a pointwise comparison over 2 s
    // measures the chaos, not the integrator.
    for (label, gravity, armature, seconds) in [
        ("no gravity, no armature", false, 0.0, 2.0),
        ("gravity, armature 0.01", true, 0.01, 0.5),
    ] {
        let mut model = common::mico();
        if !gravity {
            model.gravity = nalgebra::Vector3::zeros();
        }
        let arm = vec![armature; 6];
        let (mut q, mut dq) = (Q0.to_vec(), DQ0.to_vec());
        for _ in 0..(seconds / 2.5e-4_f64).round() as usize {
            (q, dq) = rk4_step(&model, &q, &dq, 2.5e-4, &arm);
        }
        let mut errors = Vec::new();
        for substeps in [1, 2, 4] {
            let mut c = PlantConfig::ideal(6);
            c.substeps = substeps;
            c.armature = arm.clone();
            // The RK4 reference knows no joint limits, and the free fall from Q0 reaches one
            // (tests/plant_limits.rs): compare the integrators without them.
            c.enforce_position_limits = false;
            let mut p = Plant::new(&model, &c).unwrap();
            p.set_state(&Q0, &DQ0).unwrap();
            for _ in 0..(seconds / c.dt).round() as usize {
                p.step().unwrap();
            }
            let err = p
                .q()
                .iter()
                .zip(&q)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            println!(
                "{label}: dt 1 ms, substeps {substeps}: max |q − q_RK4| after {seconds} s = {err:.4e} rad"
            );
            errors.push(err);
        }
        assert!(
            errors[1] < errors[0] && errors[2] < errors[1],
            "{label}: more substeps should track RK4 better: {errors:?}"
        );
        assert!(
            errors[2] < 0.05,
            "{label}: 4 substeps off by {} rad after 2 s",
            errors[2]
        );
    }
}
