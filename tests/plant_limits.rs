//! Issue 7: the URDF joint limits in the plant. Position limits are enforced by rapier's
//! multibody joint limits (`PlantConfig::enforce_position_limits`); position and velocity limits
//! are monitored after every step and reported (`Plant::limit_state`, `Plant::limit_report`).
//!
//! The MICO's limited joints are joint_2 ∈ [0.8727, 5.4105] rad and joint_3 ∈ [0.6109, 5.6723]
//! rad; joints 1, 4, 5, 6 are continuous. Velocity limits: 0.6283 rad/s (j1-j3), 0.8378 (j4-j6).

mod common;

use vs_plant::{Plant, PlantConfig, PlantError, PositionLimit};
use vs_robot::{JointKind, RobotModel};

/// The scenarios' armature (kg·m²).
const ARMATURE: [f64; 6] = [0.03, 0.03, 0.03, 0.01, 0.01, 0.01];
/// PD gains that hold the joints not under test where they started.
const KP: [f64; 6] = [20.0, 20.0, 20.0, 5.0, 5.0, 5.0];
const KD: [f64; 6] = [2.0, 2.0, 2.0, 0.5, 0.5, 0.5];

fn plant(model: &RobotModel, enforce: bool) -> Plant {
    plant_with_substeps(model, enforce, 4)
}

fn plant_with_substeps(model: &RobotModel, enforce: bool, substeps: usize) -> Plant {
    let mut c = PlantConfig::ideal(model.dof());
    c.armature = ARMATURE.to_vec();
    c.substeps = substeps;
    c.enforce_position_limits = enforce;
    Plant::new(model, &c).unwrap()
}

fn limits(model: &RobotModel, j: usize) -> (f64, f64) {
    match model.joints[j].kind {
        JointKind::Revolute { lower, upper } => (lower, upper),
        JointKind::Continuous => panic!("joint {j} has no position limits"),
    }
}

/// What a run recorded about the driven joint.
struct Run {
    q: Vec<f64>,
    dq: Vec<f64>,
}

/// Gravity compensation on every joint, a PD hold of the others at their start, and a constant
/// `push` (N·m) on `joint`, for `seconds`. Returns the driven joint's q and q̇ after every step.
fn push(
    p: &mut Plant,
    model: &RobotModel,
    q0: &[f64],
    joint: usize,
    push: f64,
    seconds: f64,
) -> Run {
    let theta = model.inertial_parameters();
    p.set_state(q0, &[0.0; 6]).unwrap();
    let mut run = Run {
        q: Vec::new(),
        dq: Vec::new(),
    };
    for _ in 0..(seconds / p.dt()).round() as usize {
        let (q, dq) = (p.q(), p.dq());
        let g = model.gravity_torques(&q, &theta).unwrap();
        let tau: Vec<f64> = (0..6)
            .map(|i| {
                g[i] + if i == joint {
                    push
                } else {
                    KP[i] * (q0[i] - q[i]) - KD[i] * dq[i]
                }
            })
            .collect();
        p.apply_torque(&tau).unwrap();
        p.step().unwrap();
        run.q.push(p.q()[joint]);
        run.dq.push(p.dq()[joint]);
    }
    run
}

#[test]
fn a_joint_pushed_into_its_limit_stops_there_and_is_counted() {
    let model = common::mico();
    // (joint, start, push): joint_2 up into 5.4105 rad, joint_3 down into 0.6109 rad; at the
    // scenarios' 4 substeps and at 1 (where the limit constraint is built once per 1 ms step).
    for (joint, start, torque, substeps) in [
        (1, 5.0, 2.0, 4),
        (2, 1.0, -1.0, 4),
        (1, 5.0, 2.0, 1),
        (2, 1.0, -1.0, 1),
    ] {
        let (lower, upper) = limits(&model, joint);
        let limit = if torque > 0.0 { upper } else { lower };
        let mut q0 = [0.0, 3.0, 3.0, 0.0, 0.0, 0.0];
        q0[joint] = start;
        let seconds = 2.0;

        let mut p = plant_with_substeps(&model, true, substeps);
        let run = push(&mut p, &model, &q0, joint, torque, seconds);
        let excess: Vec<f64> = run
            .q
            .iter()
            .map(|q| (q - limit) * torque.signum())
            .collect();
        let overshoot = excess.iter().cloned().fold(f64::MIN, f64::max);
        let hit = excess
            .iter()
            .position(|&e| e >= -vs_plant::POSITION_LIMIT_TOLERANCE)
            .expect("the joint reaches its limit");
        let t_hit = (hit + 1) as f64 * p.dt();
        let speed_at_hit = run.dq[hit.saturating_sub(1)].abs();
        let after = &excess[hit..];
        let (lo_after, hi_after) = after
            .iter()
            .fold((f64::MAX, f64::MIN), |(a, b), &e| (a.min(e), b.max(e)));
        let r = &p.limit_report().joints[joint];
        println!(
            "substeps {substeps}: {} pushed by {torque} N·m toward {limit} rad from {start}: reaches it at t = {t_hit:.3} s \
             at {speed_at_hit:.3} rad/s; overshoot {overshoot:.3e} rad; afterwards q − limit in \
             [{lo_after:.2e}, {hi_after:.2e}] rad (sign toward the limit); report: {} steps at \
             the limit of {} after the hit, first at {:?} s, max excess {:.3e} rad",
            r.name,
            r.steps_at_position_limit,
            excess.len() - hit,
            r.first_at_position_limit,
            r.max_position_excess,
        );
        println!("  {}", p.limit_report());
        assert!(overshoot < 0.01, "overshoot {overshoot} rad");
        assert!(
            overshoot > 0.0,
            "the constraint acts only once past the limit"
        );
        // Held on the limit while the push lasts.
        assert!(lo_after > -1e-3, "left the limit by {lo_after} rad");
        assert_eq!(r.first_at_position_limit, Some(t_hit));
        assert!((r.max_position_excess - overshoot).abs() < 1e-12);
        let held = excess.len() - hit;
        assert!(
            r.steps_at_position_limit as f64 > 0.95 * held as f64
                && r.steps_at_position_limit as usize <= held,
            "{} of {held} steps counted",
            r.steps_at_position_limit
        );
        let side = if torque > 0.0 {
            PositionLimit::Upper
        } else {
            PositionLimit::Lower
        };
        assert_eq!(p.limit_state()[joint].position, side);
        assert_eq!(
            p.limit_state()[joint].position.sign(),
            torque.signum() as i8
        );
        assert!(p.limit_report().position_limits_enforced);
        assert_eq!(p.limit_report().steps, (seconds / p.dt()).round() as u64);
        // The held joints stay inside their limits.
        for (k, other) in p.limit_report().joints.iter().enumerate() {
            if k != joint {
                assert_eq!(other.steps_at_position_limit, 0, "{}", other.name);
            }
        }

        // The same push without enforcement goes through the limit; the monitor still sees it.
        let mut free = plant_with_substeps(&model, false, substeps);
        let run = push(&mut free, &model, &q0, joint, torque, seconds);
        let past = run
            .q
            .iter()
            .map(|q| (q - limit) * torque.signum())
            .fold(f64::MIN, f64::max);
        let r = &free.limit_report().joints[joint];
        println!(
            "  enforcement off: goes {past:.3} rad past the limit; report: {} steps at or past it, \
             max excess {:.3} rad",
            r.steps_at_position_limit, r.max_position_excess
        );
        assert!(
            past > 0.1,
            "only {past} rad past the limit without enforcement"
        );
        assert!(!free.limit_report().position_limits_enforced);
        assert!(r.steps_at_position_limit > 0);
        assert!((r.max_position_excess - past).abs() < 1e-12);
    }
}

#[test]
fn a_joint_spun_above_its_velocity_limit_is_reported_with_the_time() {
    let model = common::mico();
    let theta = model.inertial_parameters();
    let q0 = [0.0, 3.0, 3.0, 0.0, 0.0, 0.0];
    let torque = 0.5;
    let mut p = plant(&model, true);
    let run = push(&mut p, &model, &q0, 0, torque, 3.0);
    let v_lim = model.joints[0].velocity_limit;
    let first = run
        .dq
        .iter()
        .position(|v| v.abs() > v_lim)
        .expect("spun up");
    let t_seen = (first + 1) as f64 * p.dt();
    // Were the other joints held rigidly the arm would turn as one body about axis 1, reaching
    // v_lim at t = v_lim·(H₁₁ + a₁)/τ; were they free, at v_lim / ((H + A)⁻¹)₁₁τ. The PD hold is
    // in between.
    let mut h = model.mass_matrix(&q0, &theta).unwrap();
    for (i, a) in ARMATURE.iter().enumerate() {
        h[(i, i)] += a;
    }
    let t_rigid = v_lim * h[(0, 0)] / torque;
    let t_free = v_lim / (h.try_inverse().unwrap()[(0, 0)] * torque);
    let r = &p.limit_report().joints[0];
    println!(
        "{} under {torque} N·m from rest: |q̇| passes {v_lim} rad/s at t = {t_seen:.3} s (rigid arm \
         {t_rigid:.3} s, free joints {t_free:.3} s); report: first at {:?} s, {} of {} steps over, peak {:.3} rad/s",
        r.name,
        r.first_over_velocity_limit,
        r.steps_over_velocity_limit,
        run.dq.len(),
        r.max_abs_velocity
    );
    println!("  {}", p.limit_report());
    assert_eq!(r.first_over_velocity_limit, Some(t_seen));
    assert!(
        t_free - 2e-3 <= t_seen && t_seen <= t_rigid + 2e-3,
        "crossed at {t_seen} s, expected in [{t_free}, {t_rigid}] s"
    );
    assert_eq!(r.steps_over_velocity_limit as usize, run.dq.len() - first);
    assert!(p.limit_state()[0].over_velocity);
    assert!(p.limit_state()[0].any());
    // A continuous joint has no position limit to reach.
    assert_eq!(r.position_limits, None);
    assert_eq!(r.steps_at_position_limit, 0);
    assert_eq!(p.limit_state()[0].position, PositionLimit::Inside);
}

/// A slow PD-tracked motion about `q0` (0.2 rad, 0.25 Hz on every joint) for `seconds`.
fn slow_motion(p: &mut Plant, model: &RobotModel, q0: &[f64], seconds: f64) -> Vec<Vec<f64>> {
    let theta = model.inertial_parameters();
    p.set_state(q0, &[0.0; 6]).unwrap();
    let w = 2.0 * std::f64::consts::PI * 0.25;
    let mut qs = Vec::new();
    for _ in 0..(seconds / p.dt()).round() as usize {
        let t = p.time();
        let (q, dq) = (p.q(), p.dq());
        let g = model.gravity_torques(&q, &theta).unwrap();
        let tau: Vec<f64> = (0..6)
            .map(|i| {
                let (qd, dqd) = (q0[i] + 0.2 * (w * t).sin(), 0.2 * w * (w * t).cos());
                g[i] + 5.0 * KP[i] * (qd - q[i]) + KD[i] * (dqd - dq[i])
            })
            .collect();
        p.apply_torque(&tau).unwrap();
        p.step().unwrap();
        assert!(p.limit_state().iter().all(|s| !s.any()));
        qs.push(p.q());
    }
    qs
}

#[test]
fn a_motion_inside_the_limits_reports_nothing_and_is_unchanged_by_them() {
    let model = common::mico();
    // eth_cam2's initial configuration.
    let q0 = [6.05, 2.20, 3.00, 2.95, 4.50, 4.00];
    let mut on = plant(&model, true);
    let mut off = plant(&model, false);
    let a = slow_motion(&mut on, &model, &q0, 4.0);
    let b = slow_motion(&mut off, &model, &q0, 4.0);
    let r = on.limit_report();
    let worst_ratio = r
        .joints
        .iter()
        .map(|j| j.max_abs_velocity / j.velocity_limit)
        .fold(0.0, f64::max);
    let diff = a
        .iter()
        .zip(&b)
        .flat_map(|(x, y)| x.iter().zip(y).map(|(u, v)| (u - v).abs()))
        .fold(0.0, f64::max);
    println!(
        "slow motion about eth_cam2's q(0) for 4 s: {r}; peak |q̇| / limit = {worst_ratio:.2}; \
         max |q_enforced − q_free| = {diff:.1e} rad"
    );
    assert!(!r.any());
    assert_eq!(r.steps, 4000);
    assert_eq!(r.steps_at_position_limit(), 0);
    assert_eq!(r.steps_over_velocity_limit(), 0);
    assert!(worst_ratio > 0.3, "the motion should be a real one");
    // Inside the limits rapier's limit constraints have zero impulse bounds: no effect at all.
    assert_eq!(diff, 0.0);
}

#[test]
fn the_free_fall_of_the_dynamics_tests_reaches_a_limit() {
    // tests/plant_dynamics.rs turns the limits off for its free falls from (Q0, Q̇0); this is why.
    let model = common::mico();
    let q0 = [0.3, 2.2, 1.5, 0.4, 1.0, 0.2];
    let dq0 = [0.2, -0.1, 0.3, 0.5, -0.4, 0.6];
    let mut c = PlantConfig::ideal(6);
    c.armature = vec![0.01; 6];
    let mut p = Plant::new(&model, &c).unwrap();
    p.set_state(&q0, &dq0).unwrap();
    let mut first_half_second = false;
    for _ in 0..5000 {
        p.step().unwrap();
        if p.time() <= 0.5 + 1e-9
            && p.limit_state()
                .iter()
                .any(|s| s.position != PositionLimit::Inside)
        {
            first_half_second = true;
        }
    }
    let r = p.limit_report();
    println!("free fall from Q0 over 5 s, armature 0.01, limits enforced:\n  {r}");
    println!("  a position limit reached within the first 0.5 s: {first_half_second}");
    assert!(r.steps_at_position_limit() > 0);
}

#[test]
fn set_state_refuses_a_joint_outside_enforced_limits() {
    let model = common::mico();
    let (lower, upper) = limits(&model, 1);
    let mut q = [0.0, 3.0, 3.0, 0.0, 0.0, 0.0];
    let mut p = plant(&model, true);
    q[1] = upper + 0.1;
    match p.set_state(&q, &[0.0; 6]) {
        Err(PlantError::OutsidePositionLimits { joint: 1, .. }) => {}
        other => panic!("expected OutsidePositionLimits, got {other:?}"),
    }
    // On the limit is allowed and shows in the state (not in the counts: no step taken).
    q[1] = lower;
    p.set_state(&q, &[0.0; 6]).unwrap();
    assert_eq!(p.limit_state()[1].position, PositionLimit::Lower);
    assert_eq!(p.limit_report().steps_at_position_limit(), 0);
    // Without enforcement any finite q goes, and the monitor says where it is.
    let mut free = plant(&model, false);
    q[1] = upper + 0.1;
    free.set_state(&q, &[0.0; 6]).unwrap();
    assert_eq!(free.limit_state()[1].position, PositionLimit::Upper);
}

#[test]
fn the_five_scenarios_start_and_track_inside_the_urdf_limits() {
    let root = common::repo();
    for name in [
        "eih_pose1",
        "eih_pose2",
        "eih_pose3",
        "eth_cam1",
        "eth_cam2",
    ] {
        let loaded =
            vs_scenario::load(&root.join(format!("scenarios/{name}.toml")), &root).unwrap();
        let sc = &loaded.scenario;
        let model = RobotModel::from_urdf_file(loaded.asset(&sc.robot.urdf)).unwrap();
        assert!(sc.plant.enforce_position_limits, "{name}");
        let mut margin = f64::MAX;
        for (what, q) in [
            ("initial_q", &sc.robot.initial_q),
            ("center_q", &sc.trajectory.center_q),
        ] {
            for (j, joint) in model.joints.iter().enumerate() {
                if let JointKind::Revolute { lower, upper } = joint.kind {
                    let m = (q[j] - lower).min(upper - q[j]);
                    assert!(
                        m > 0.0,
                        "{name}: {what}[{j}] = {} outside [{lower}, {upper}]",
                        q[j]
                    );
                    margin = margin.min(m);
                }
            }
        }
        println!("{name}: initial_q and center_q inside the URDF limits, closest {margin:.3} rad");
    }
}
