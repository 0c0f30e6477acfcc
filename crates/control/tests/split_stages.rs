//! Issue 20, the split loop at the controller: `update` is the image stage then the joint stage
//! on one input, bit for bit; between image stages the joint stage holds q̇_r, q̈_r and the image
//! torque and follows only the encoders (and (44)); the regressor without gravity differs from
//! the one with it by g(q) of θ̂_d.

mod common;

use common::{base_config, controller, mico, sequence};
use vs_control::{Controller, IbuvsConfig};

#[test]
fn update_is_the_image_stage_then_the_joint_stage() {
    let model = mico();
    let steps = sequence(&model);
    let mut whole = controller(&model, base_config());
    let mut split = whole.clone();
    for s in &steps[..300] {
        let a = whole.update(&s.input()).unwrap();
        split.image_update(&s.input()).unwrap();
        let b = split.joint_update(&s.input()).unwrap();
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&a.tau), bits(&b.tau), "t = {}", s.t);
    }
    assert_eq!(whole.estimates(), split.estimates());
}

#[test]
fn the_joint_stage_holds_the_image_terms_and_follows_the_encoders() {
    let model = mico();
    let steps = sequence(&model);
    let mut c = controller(&model, base_config());
    let first = steps[0].input();
    c.image_update(&first).unwrap();
    // The telemetry's q̇_r and s_q are the joint stage's.
    c.joint_update(&first).unwrap();
    let held = c.telemetry().dq_r.clone();
    assert_eq!(held.len(), 6);
    let (_, k0, z0) = c.estimates();
    let mut last_tau: Option<Vec<f64>> = None;
    for s in &steps[1..33] {
        let input = s.input();
        let out = c.joint_update(&input).unwrap();
        let tel = c.telemetry();
        assert_eq!(tel.dq_r, held, "q̇_r moved without an image stage");
        for ((s, dq), r) in tel.s_q.iter().zip(input.dq).zip(&held) {
            assert_eq!(*s, dq - r);
        }
        let (_, k, z) = c.estimates();
        assert_eq!(
            (k, z),
            (k0.clone(), z0.clone()),
            "(45)-(46) ran in the joint stage"
        );
        assert_ne!(last_tau.as_ref(), Some(&out.tau), "τ did not follow q̇");
        last_tau = Some(out.tau);
    }
    // The next image stage moves q̇_r.
    c.image_update(&steps[33].input()).unwrap();
    c.joint_update(&steps[33].input()).unwrap();
    assert_ne!(c.telemetry().dq_r, held);
}

#[test]
fn without_gravity_the_torque_drops_g_of_the_estimate() {
    let model = mico();
    let steps = sequence(&model);
    let input = steps[0].input();
    let mut with = controller(&model, base_config());
    let mut without = controller(
        &model,
        IbuvsConfig {
            regressor_gravity: false,
            ..base_config()
        },
    );
    let g = model
        .gravity_torques(input.q, &(model.inertial_parameters() * 0.8))
        .unwrap();
    let a = with.update(&input).unwrap().tau;
    let b = without.update(&input).unwrap().tau;
    for j in 0..6 {
        assert!(
            (a[j] - b[j] - g[j]).abs() < 1e-9,
            "joint {j}: {} vs {}",
            a[j] - b[j],
            g[j]
        );
    }
}

#[test]
fn a_joint_stage_before_any_image_stage_is_refused() {
    let model = mico();
    let steps = sequence(&model);
    let mut c = controller(&model, base_config());
    assert!(c.joint_update(&steps[0].input()).is_err());
}
