//! Issue 4: a near-singular Q̂, a feature that disappears and an estimate driven toward zero
//! depth each leave the controller running (finite torques) with a logged warning.

use nalgebra::{DVector, Matrix3, Matrix3x4, Vector3};
use vs_control::regressor::{depth_parameters, kinematic_parameters};
use vs_control::{
    ControlInput, Controller, DesiredSample, GainSchedule, Ibuvs, IbuvsConfig, InitialEstimates,
    WarningKind,
};
use vs_robot::{CameraMounting, RobotModel};

fn mico() -> RobotModel {
    RobotModel::from_urdf_file(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../assets/robots/mico/m1n6s200.urdf"
    ))
    .unwrap()
}

fn config() -> IbuvsConfig {
    IbuvsConfig {
        name: "IBUVS-F".into(),
        gain: GainSchedule::Constant { lambda: 0.1 },
        alpha1: 0.6,
        k_y: 3e-3,
        k_s: vec![3.0, 3.0, 3.0, 1.0, 1.0, 1.0],
        psi_d_inv: 0.02,
        psi_k_inv: 10.0,
        psi_z_inv: 0.002,
        image_scale: 1.0,
        depth_min: 0.2,
        depth_max: 3.0,
        sigma_threshold: 5.0,
        mu_max: 20.0,
        ddq_r_filter_tau: 0.02,
        predict_pixels: true,
        residual_warning: 0.5,
        max_pixel_age: 0.1,
        law: vs_control::LawMode::Stacked,
        law_features: Vec::new(),
        robust: vs_control::RobustAdaptation::default(),
        adapt_on: vs_control::AdaptOn::EveryUpdate,
        pixel_filter: None,
        units: vs_control::ImageUnits::default(),
        regressor_gravity: true,
        reference: Default::default(),
        joint_speed_unit: Default::default(),
        gain_argument: Default::default(),
        discretization: Default::default(),
        prior_armature: Vec::new(),
    }
}

/// The ETH camera pose 2 of the paper, roughly, and features beside the hand.
fn m_bar() -> Matrix3x4<f64> {
    let omega = Matrix3::new(629.78, 0.0, 304.01, 0.0, 631.53, 241.27, 0.0, 0.0, 1.0);
    let r = Matrix3::new(0.34, 0.94, 0.0, 0.0, 0.0, -1.0, -0.94, 0.34, 0.0);
    let mut m = Matrix3x4::zeros();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(&(omega * r));
    m.fixed_view_mut::<3, 1>(0, 3)
        .copy_from(&(omega * Vector3::new(-0.12, 0.55, 1.4)));
    m
}

fn features() -> Vec<Vector3<f64>> {
    vec![
        Vector3::new(0.065, 0.0, -0.165),
        Vector3::new(0.065, 0.0, -0.005),
        Vector3::new(-0.035, 0.0, -0.005),
        Vector3::new(-0.035, 0.0, -0.165),
    ]
}

fn controller(xs: &[Vector3<f64>], depth_offset: f64) -> Ibuvs {
    let model = mico();
    let m = m_bar();
    let theta_z = xs
        .iter()
        .map(|x| {
            let mut t = depth_parameters(&m, x);
            t[12] += depth_offset;
            t
        })
        .collect();
    let init = InitialEstimates {
        theta_d: model.inertial_parameters(),
        theta_k: xs.iter().map(|x| kinematic_parameters(&m, x)).collect(),
        theta_z,
    };
    Ibuvs::new(model, CameraMounting::EyeToHand, config(), init).unwrap()
}

const Q: [f64; 6] = [6.1968, 2.0549, 3.1281, 2.8106, 4.6797, 3.8340];

fn step(c: &mut Ibuvs, pixels: &[Option<[f64; 2]>]) -> vs_control::ControlOutput {
    let desired = DesiredSample {
        y: vec![[300.0, 240.0]; pixels.len()],
        dy: vec![[0.0, 0.0]; pixels.len()],
        ddy: vec![[0.0, 0.0]; pixels.len()],
    };
    let input = ControlInput {
        t: 0.0,
        dt: 1e-3,
        q: &Q,
        dq: &[0.01; 6],
        pixels,
        pixel_age: 0.0,
        new_frame: true,
        desired: &desired,
    };
    let out = c.update(&input).expect("the controller keeps running");
    assert!(
        out.tau.iter().all(|t| t.is_finite()),
        "torque not finite: {:?}",
        out.tau
    );
    out
}

fn has(out: &vs_control::ControlOutput, kind: WarningKind) -> bool {
    out.warnings.iter().any(|w| w.kind == kind)
}

#[test]
fn a_feature_that_disappears_is_left_out_with_a_warning() {
    let mut c = controller(&features(), 0.0);
    let px = vec![
        Some([310.0, 250.0]),
        Some([330.0, 250.0]),
        Some([330.0, 270.0]),
        Some([310.0, 270.0]),
    ];
    let out = step(&mut c, &px);
    assert!(!has(&out, WarningKind::FeatureLost));
    let mut lost = px.clone();
    lost[2] = None;
    let out = step(&mut c, &lost);
    let w: Vec<_> = out
        .warnings
        .iter()
        .filter(|w| w.kind == WarningKind::FeatureLost)
        .collect();
    println!("warnings with feature 2 hidden: {:?}", out.warnings);
    assert_eq!(w.len(), 1);
    assert_eq!(w[0].feature, Some(2));
    let out = step(&mut c, &[None, None, None, None]);
    assert!(has(&out, WarningKind::NoFeatures), "{:?}", out.warnings);
    // Back to all visible: no loss warning.
    let out = step(&mut c, &px);
    assert!(!has(&out, WarningKind::FeatureLost));
}

#[test]
fn a_near_singular_q_hat_is_damped_with_a_warning() {
    // All four believed features at one point: the stacked Q̂ has rank ≤ 2.
    let xs = vec![Vector3::new(0.0, 0.0, -0.1); 4];
    let mut c = controller(&xs, 0.0);
    let px = vec![Some([310.0, 250.0]); 4];
    let out = step(&mut c, &px);
    println!(
        "warnings: {:?}; 1/cond = {:.3e}",
        out.warnings,
        c.telemetry().jacobian_inverse_condition
    );
    assert!(has(&out, WarningKind::NearSingularJacobian));
    assert!(c.telemetry().dq_r.iter().all(|v| v.is_finite()));
}

#[test]
fn a_depth_estimate_driven_below_its_bound_is_projected_with_a_warning() {
    // θ̂_z offset so that ẑ is about −1 m: projected onto depth_min.
    let mut c = controller(&features(), -2.0);
    let px = vec![
        Some([310.0, 250.0]),
        Some([330.0, 250.0]),
        Some([330.0, 270.0]),
        Some([310.0, 270.0]),
    ];
    let out = step(&mut c, &px);
    assert!(has(&out, WarningKind::DepthAtBound), "{:?}", out.warnings);
    let depths = c.telemetry().depth_estimates;
    println!("depth estimates after projection: {depths:?}");
    assert!(depths.iter().all(|z| (*z - 0.2).abs() < 1e-9), "{depths:?}");
    // The projection moved θ̂_z: the next update sees ẑ at the bound without a new projection.
    let out = step(&mut c, &px);
    assert!(
        c.telemetry()
            .depth_estimates
            .iter()
            .all(|z| *z >= 0.2 - 1e-9)
    );
    let _ = out;
    let _ = DVector::<f64>::zeros(1);
}

#[test]
fn bad_gains_and_estimates_are_refused_with_the_field_named() {
    let model = mico();
    let m = m_bar();
    let xs = features();
    let init = InitialEstimates {
        theta_d: model.inertial_parameters(),
        theta_k: xs.iter().map(|x| kinematic_parameters(&m, x)).collect(),
        theta_z: xs.iter().map(|x| depth_parameters(&m, x)).collect(),
    };
    for (field, cfg) in [
        (
            "alpha1",
            IbuvsConfig {
                alpha1: 1.5,
                ..config()
            },
        ),
        (
            "k_y",
            IbuvsConfig {
                k_y: f64::NAN,
                ..config()
            },
        ),
        (
            "k_s",
            IbuvsConfig {
                k_s: vec![1.0; 5],
                ..config()
            },
        ),
        (
            "lambda",
            IbuvsConfig {
                gain: GainSchedule::Constant { lambda: -1.0 },
                ..config()
            },
        ),
    ] {
        let err = Ibuvs::new(model.clone(), CameraMounting::EyeToHand, cfg, init.clone())
            .err()
            .expect("refused")
            .to_string();
        assert!(err.contains(field), "{field}: {err}");
    }
}
