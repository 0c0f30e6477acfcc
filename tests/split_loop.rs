//! Issue 20, the arm as the paper ran it (`scenarios/table5_split_base.toml`): the split loop's
//! image stage runs once per camera frame and its outputs are held while the joint stage runs
//! every physics step; the base's gravity compensation adds the PRIOR's g(q), not the plant's;
//! the driver's command timeout drops the command (not the compensation) 0.25 s after the last
//! one. Short runs (a fraction of a second each).

mod common;

use testbed::{Models, SimOptions, Simulation};
use vs_control::{ControlError, ControlInput, ControlOutput, Controller, Telemetry};
use vs_scenario::{BaseGravity, FaultSpec, LoadedScenario, UpdateOn};

fn loaded() -> LoadedScenario {
    let root = common::repo();
    vs_scenario::load(&root.join("scenarios/table5_split_base.toml"), &root).unwrap()
}

fn options() -> SimOptions {
    SimOptions {
        lyapunov: false,
        ..SimOptions::default()
    }
}

#[test]
fn the_image_stage_is_held_between_frames_and_the_joint_stage_runs_every_step() {
    let models = Models::build(&loaded()).unwrap();
    assert!(models.rates.split_loop);
    let mut sim = Simulation::new(models, options()).unwrap();
    let (mut image_steps, mut changed_at_frames) = (0, 0);
    let mut prev_dq_r: Option<Vec<f64>> = None;
    let mut prev_s_q: Option<Vec<f64>> = None;
    let mut s_q_changes = 0;
    for _ in 0..400 {
        sim.step().unwrap();
        let st = sim.state();
        let tel = st.controller.telemetry();
        let image_due = st.signals.image_due;
        if let Some(prev) = &prev_dq_r {
            if image_due {
                changed_at_frames += usize::from(*prev != tel.dq_r);
            } else {
                // Held: bit for bit the image stage's q̇_r between frames.
                assert_eq!(
                    *prev, tel.dq_r,
                    "q̇_r moved between frames at t = {}",
                    st.signals.t
                );
            }
        }
        image_steps += usize::from(image_due);
        // The joint stage ran on this step's encoders: s_q = q̇ − q̇_r now.
        for j in 0..6 {
            let s = st.signals.dq[j] - tel.dq_r[j];
            assert_eq!(tel.s_q[j], s, "joint {j} at t = {}", st.signals.t);
        }
        if prev_s_q.as_ref().is_some_and(|p| *p != tel.s_q) {
            s_q_changes += 1;
        }
        prev_dq_r = Some(tel.dq_r.clone());
        prev_s_q = Some(tel.s_q.clone());
    }
    // 0.4 s: the image stage at t = 0 and at each of the 12 frames delivered since.
    assert!(
        (12..=14).contains(&image_steps),
        "{image_steps} image stages"
    );
    assert!(changed_at_frames >= image_steps - 2, "{changed_at_frames}");
    assert!(
        s_q_changes >= 390,
        "s_q changed on {s_q_changes} of 399 steps"
    );
}

/// A user controller that commands the same torque at every update.
#[derive(Clone)]
struct Constant(Vec<f64>);

impl Controller for Constant {
    fn name(&self) -> &str {
        "constant"
    }
    fn update(&mut self, _: &ControlInput<'_>) -> Result<ControlOutput, ControlError> {
        Ok(ControlOutput {
            tau: self.0.clone(),
            warnings: vec![],
        })
    }
    fn telemetry(&self) -> Telemetry {
        Telemetry::default()
    }
}

/// table5_split_base with the frame-triggered loop (a user controller has no split), a 20 % low
/// dynamics prior (so that the prior's g is not the plant's) and `faults`.
fn frame_world(faults: Vec<FaultSpec>) -> Models {
    let mut l = loaded();
    l.scenario.controller.update_on = UpdateOn::Frame;
    l.scenario.controller.prior.dynamics_scale = 0.8;
    l.scenario.faults = faults;
    testbed::study::check(&l).unwrap();
    Models::build(&l).unwrap()
}

#[test]
fn the_base_compensates_gravity_with_the_prior_not_the_plant() {
    let models = frame_world(vec![]);
    assert_eq!(models.driver.gravity_compensation, BaseGravity::Prior);
    let q0 = models.initial_q.clone();
    let prior_g = models.prior.gravity(&q0).unwrap();
    let true_g = models
        .model
        .gravity_torques(&q0, &models.truth.theta_d)
        .unwrap();
    let mut sim =
        Simulation::with_controller(models, Box::new(Constant(vec![0.0; 6])), options()).unwrap();
    sim.step().unwrap();
    // At rest, zero command: the joints hold g(q0) of θ̂_d(0) = 0.8 θ_d, exactly.
    let applied = sim.state().plant.applied_torque().to_vec();
    for j in 0..6 {
        assert_eq!(applied[j], prior_g[j], "joint {j}");
    }
    let gap = (0..6)
        .map(|j| (applied[j] - true_g[j]).abs())
        .fold(0.0, f64::max);
    assert!(
        gap > 0.5,
        "the plant's g is 25 % above the prior's: gap {gap}"
    );
}

#[test]
fn the_command_drops_to_zero_after_the_timeout_but_the_compensation_stays() {
    // Frames stop at 0.1 s: the last command comes with the frame of t ≈ 0.1 s.
    let models = frame_world(vec![FaultSpec::CameraDrop {
        start: 0.1,
        end: 1.0,
    }]);
    assert_eq!(models.driver.command_timeout, Some(0.25));
    let prior = models.prior.clone();
    let c = vec![0.05, -0.05, 0.05, 0.01, -0.01, 0.01];
    let mut sim =
        Simulation::with_controller(models, Box::new(Constant(c.clone())), options()).unwrap();
    let mut last_command_t = None;
    let mut first_zero_t = None;
    while sim.time() < 0.6 {
        sim.step().unwrap();
        let st = sim.state();
        if st.signals.last_update_t != last_command_t && first_zero_t.is_none() {
            last_command_t = st.signals.last_update_t;
        }
        let g = prior.gravity(&st.signals.reported_q).unwrap();
        let applied = st.plant.applied_torque();
        let command: Vec<f64> = (0..6).map(|j| applied[j] - g[j]).collect();
        let zero = command.iter().all(|v| v.abs() < 1e-12);
        let held = command.iter().zip(&c).all(|(a, b)| (a - b).abs() < 1e-12);
        assert!(zero || held, "t = {}: {command:?}", st.signals.t);
        if zero && first_zero_t.is_none() {
            first_zero_t = Some(st.signals.t);
        }
        if first_zero_t.is_some() {
            assert!(zero, "the command came back at t = {}", st.signals.t);
        }
    }
    let (t0, t1) = (last_command_t.unwrap(), first_zero_t.unwrap());
    assert!((0.06..0.11).contains(&t0), "last command at {t0}");
    assert!(
        (t1 - t0 - 0.25).abs() < 1.5e-3,
        "dropped {} s after the last command",
        t1 - t0
    );
    assert!(sim.summary().command_timeout_steps > 0);
}

#[test]
fn the_split_loop_refuses_a_controller_without_the_two_stages() {
    let models = Models::build(&loaded()).unwrap();
    let e = Simulation::with_controller(models, Box::new(Constant(vec![0.0; 6])), options())
        .err()
        .expect("a controller without a joint stage");
    let text = format!("{e:#}");
    assert!(
        text.contains("table5_split_base.toml") && text.contains("controller.update_on"),
        "{text}"
    );
}
