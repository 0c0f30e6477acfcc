//! Issue 12: what rapier's substeps buy on a closed-loop run. eth_cam2 (eye-to-hand) and
//! eih_pose1 (eye-in-hand) for 10 s each with 1, 2 and 4 substeps; along each run's own trajectory, every 10th physics step is checked against an
//! RK4 integration (4 × 0.25 ms) of the URDF's dynamics plus the armature from the same state
//! with the same held torque: the one-step error in q̇ is the plant's dynamics error where the
//! controller actually drives it. The closed-loop figures (final and RMS error) are printed
//! beside it. The substeps a scenario uses are chosen from these numbers (scenario comments).

mod common;

use anyhow::Result;
use nalgebra::{DMatrix, DVector};
use testbed::sim::{Models, Observer, SimState, StepEvent};
use testbed::{SimOptions, Simulation};
use vs_robot::RobotModel;

/// (q, q̇, τ held + disturbance) at every physics step.
#[derive(Default)]
struct States(Vec<(Vec<f64>, Vec<f64>, Vec<f64>)>);

impl Observer for States {
    fn observe(&mut self, _: &Models, state: &SimState, _: &StepEvent) -> Result<()> {
        let p = &state.plant;
        let tau = p
            .applied_torque()
            .iter()
            .zip(p.disturbance())
            .map(|(a, b)| a + b)
            .collect();
        self.0
            .push((state.signals.q.clone(), state.signals.dq.clone(), tau));
        Ok(())
    }
}

fn acceleration(
    model: &RobotModel,
    q: &[f64],
    dq: &[f64],
    tau: &[f64],
    arm: &[f64],
) -> DVector<f64> {
    let theta = model.inertial_parameters();
    let h = model.mass_matrix(q, &theta).unwrap()
        + DMatrix::from_diagonal(&DVector::from_column_slice(arm));
    let bias = model.inverse_dynamics(q, dq, &[0.0; 6], &theta).unwrap();
    h.cholesky()
        .unwrap()
        .solve(&(DVector::from_column_slice(tau) - bias))
}

/// RK4 of the model over `dt` in `k` steps with τ held.
fn rk4(
    model: &RobotModel,
    q: &[f64],
    dq: &[f64],
    tau: &[f64],
    arm: &[f64],
    dt: f64,
    k: usize,
) -> Vec<f64> {
    let (mut q, mut v) = (
        DVector::from_column_slice(q),
        DVector::from_column_slice(dq),
    );
    let h = dt / k as f64;
    let f = |q: &DVector<f64>, v: &DVector<f64>| {
        acceleration(model, q.as_slice(), v.as_slice(), tau, arm)
    };
    for _ in 0..k {
        let a1 = f(&q, &v);
        let (q2, v2) = (&q + &v * (h / 2.0), &v + &a1 * (h / 2.0));
        let a2 = f(&q2, &v2);
        let (q3, v3) = (&q + &v2 * (h / 2.0), &v + &a2 * (h / 2.0));
        let a3 = f(&q3, &v3);
        let (q4, v4) = (&q + &v3 * h, &v + &a3 * h);
        let a4 = f(&q4, &v4);
        q += (&v + 2.0 * &v2 + 2.0 * &v3 + &v4) * (h / 6.0);
        v += (a1 + 2.0 * a2 + 2.0 * a3 + a4) * (h / 6.0);
    }
    v.as_slice().to_vec()
}

fn substeps_against_rk4(scenario: &str) {
    let root = common::repo();
    let mut rows = Vec::new();
    for substeps in [1usize, 2, 4] {
        let mut l =
            vs_scenario::load(&root.join(format!("scenarios/{scenario}.toml")), &root).unwrap();
        l.scenario.plant.substeps = substeps;
        let arm = l.scenario.plant.armature.clone();
        let dt = l.scenario.plant.dt;
        let world = Models::build(&l).unwrap();
        // The reference is the plant's true model: the URDF as built.
        let model = world.model.clone();
        let mut sim = Simulation::new(
            world,
            SimOptions {
                duration: Some(10.0),
                lyapunov: false,
                ..SimOptions::default()
            },
        )
        .unwrap();
        sim.observe(States::default());
        sim.run_to_end().unwrap();
        let s = sim.finish().unwrap();
        let states = sim.take_observer::<States>().unwrap().0;
        let (mut max_err, mut sum_sq, mut n, mut max_step) = (0.0f64, 0.0, 0usize, 0.0f64);
        for k in (0..states.len() - 1).step_by(10) {
            let (q, dq, tau) = &states[k];
            let v_ref = rk4(&model, q, dq, tau, &arm, dt, 4);
            let v_plant = &states[k + 1].1;
            for j in 0..6 {
                let e = (v_plant[j] - v_ref[j]).abs();
                max_err = max_err.max(e);
                sum_sq += e * e;
                n += 1;
                max_step = max_step.max((v_ref[j] - dq[j]).abs());
            }
        }
        let rms = (sum_sq / n as f64).sqrt();
        println!(
            "FIGURES {scenario}, substeps {substeps}: one-step |Δq̇ − Δq̇_RK4| max {max_err:.3e} rad/s, RMS {rms:.3e} rad/s (largest |Δq̇| in a step {max_step:.3e} rad/s); closed loop: final {:.4} px, RMS {:.4} px, RMS last 10 s {:.4} px, convergent {:?} s",
            s.final_error_px, s.rms_error_px, s.rms_error_last_10s_px, s.convergent_time_s
        );
        assert!(s.complete);
        rows.push((substeps, max_err, rms, s.final_error_px));
    }
    // More substeps track the model better along the same task (a first-order integrator).
    assert!(
        rows[2].2 < rows[0].2,
        "{scenario}: 4 substeps should be closer to RK4 than 1: {rows:?}"
    );
    // And the closed-loop outcome does not depend on them beyond what a camera could resolve
    // (0.05 px, a twentieth of the pixel quantum; the scenarios run 1 substep).
    let spread = rows.iter().map(|r| r.3).fold(f64::NEG_INFINITY, f64::max)
        - rows.iter().map(|r| r.3).fold(f64::INFINITY, f64::min);
    println!("FIGURES {scenario}: final error spread over substeps 1/2/4: {spread:.2e} px");
    assert!(
        spread < 0.05,
        "{scenario}: the final error depends on the substeps by {spread} px"
    );
}

#[test]
fn eye_to_hand_substeps_against_rk4_along_the_closed_loop() {
    substeps_against_rk4("eth_cam2");
}

#[test]
fn eye_in_hand_substeps_against_rk4_along_the_closed_loop() {
    substeps_against_rk4("eih_pose1");
}
