//! The fixture of `golden_tau.rs`, shared with the tests of the options of issue 11: the MICO,
//! a true ETH camera and a prior that approximates it, and an open-loop input sequence.
#![allow(dead_code)]

use nalgebra::{Matrix3, Matrix3x4, Vector3};
use vs_control::regressor::{depth_parameters, kinematic_parameters};
use vs_control::{Controller, DesiredSample, GainSchedule, Ibuvs, IbuvsConfig, InitialEstimates};
use vs_robot::{CameraMounting, RobotModel};

pub fn mico() -> RobotModel {
    RobotModel::from_urdf_file(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/m1n6s200.urdf"
    ))
    .unwrap()
}

pub fn m_bar(intr: [f64; 4], r: Matrix3<f64>, t: Vector3<f64>) -> Matrix3x4<f64> {
    let omega = Matrix3::new(intr[0], 0.0, intr[2], 0.0, intr[1], intr[3], 0.0, 0.0, 1.0);
    // Re-orthonormalise the two-decimal rotation.
    let svd = r.svd(true, true);
    let r = svd.u.unwrap() * svd.v_t.unwrap();
    let mut m = Matrix3x4::zeros();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(&(omega * r));
    m.fixed_view_mut::<3, 1>(0, 3).copy_from(&(omega * t));
    m
}

/// The true ETH camera (C920 at T_b^c[2]) and the prior (nominal intrinsics, pose a little off).
pub fn true_m() -> Matrix3x4<f64> {
    m_bar(
        [629.78, 631.53, 304.01, 241.27],
        Matrix3::new(0.34, 0.94, 0.0, 0.0, 0.0, -1.0, -0.94, 0.34, 0.0),
        Vector3::new(-0.12, 0.55, 1.4),
    )
}

pub fn prior_m() -> Matrix3x4<f64> {
    m_bar(
        [700.0, 700.0, 320.0, 240.0],
        Matrix3::new(0.40, 0.92, 0.0, 0.0, 0.0, -1.0, -0.92, 0.40, 0.0),
        Vector3::new(-0.07, 0.50, 1.45),
    )
}

/// Board features in the tool frame (board_from_tool applied to the paper's squares), true and
/// believed.
pub fn features(shift: f64) -> Vec<Vector3<f64>> {
    [
        (0.125, 0.185),
        (0.125, 0.025),
        (0.025, 0.025),
        (0.025, 0.185),
    ]
    .iter()
    .map(|&(x, z)| Vector3::new(x - 0.06 + shift, 0.0, -z + 0.02))
    .collect()
}

pub fn base_config() -> IbuvsConfig {
    IbuvsConfig {
        name: "IBUVS-F".into(),
        gain: GainSchedule::Constant { lambda: 0.5 },
        alpha1: 0.6,
        k_y: 12.0,
        k_s: vec![30.0, 30.0, 30.0, 3.0, 3.0, 3.0],
        psi_d_inv: 0.02,
        psi_k_inv: 0.1,
        psi_z_inv: 0.002,
        image_scale: 630.0,
        depth_min: 0.2,
        depth_max: 3.0,
        sigma_threshold: 0.0016,
        mu_max: 0.008,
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

/// The three configurations of the fixture.
pub fn configs() -> Vec<IbuvsConfig> {
    let f = base_config();
    let aag = IbuvsConfig {
        name: "IBUVS-AAG".into(),
        alpha1: 1.0,
        gain: GainSchedule::Adaptive {
            lambda_inf: 0.6,
            lambda_zero: 1.0,
            slope_zero: 1.0,
            error_unit_px: 630.0,
        },
        predict_pixels: false,
        ddq_r_filter_tau: 0.0,
        psi_k_inv: 1.0,
        psi_z_inv: 0.05,
        ..f.clone()
    };
    let damped = IbuvsConfig {
        name: "damped".into(),
        alpha1: 0.5,
        sigma_threshold: 0.05,
        mu_max: 0.05,
        depth_min: 1.3,
        depth_max: 1.35,
        psi_z_inv: 5.0,
        image_scale: 1.0,
        k_y: 3e-5,
        ..f.clone()
    };
    vec![f, aag, damped]
}

/// A small deterministic generator (xorshift64*), so that the sequence does not depend on a
/// crate's version.
pub struct Rng(pub u64);
impl Rng {
    pub fn next(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    }
}

pub const UPDATES: usize = 600;

/// One update's input, owned.
pub type Step = vs_control::OwnedControlInput;

pub fn project(model: &RobotModel, m: &Matrix3x4<f64>, q: &[f64], x: &Vector3<f64>) -> [f64; 2] {
    let t = model
        .unified_transform(q, CameraMounting::EyeToHand)
        .unwrap();
    let p = t.r * x + t.p;
    let h = m.fixed_view::<3, 3>(0, 0) * p + m.column(3);
    [h[0] / h[2], h[1] / h[2]]
}

/// The open-loop input sequence.
pub fn sequence(model: &RobotModel) -> Vec<Step> {
    let dt = 1e-3;
    let q0 = [4.9, 2.6, 1.9, 4.4, 1.2, 2.6];
    let m = true_m();
    let xs = features(0.0);
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
    let mut q = q0.to_vec();
    let mut held: Vec<Option<[f64; 2]>> = vec![None; 4];
    let mut captured = 0.0;
    let start: Vec<[f64; 2]> = xs.iter().map(|x| project(model, &m, &q0, x)).collect();
    let mut out = Vec::with_capacity(UPDATES);
    for k in 0..UPDATES {
        let t = k as f64 * dt;
        let dq: Vec<f64> = (0..6)
            .map(|j| 0.08 * (2.0 * t + j as f64).sin() + 0.002 * rng.next())
            .collect();
        let frame_due = k % 33 == 0;
        let dropped = (400..520).contains(&k);
        let new_frame = frame_due && !dropped;
        if new_frame {
            captured = t;
            held = xs
                .iter()
                .enumerate()
                .map(|(i, x)| {
                    if i == 1 && (200..260).contains(&k) {
                        None
                    } else {
                        let p = project(model, &m, &q, x);
                        Some([p[0] + 0.3 * rng.next(), p[1] + 0.3 * rng.next()])
                    }
                })
                .collect();
        }
        let w = 2.0 * std::f64::consts::PI / 4.0;
        let r = 15.0;
        let desired = DesiredSample {
            y: start
                .iter()
                .map(|s| {
                    [
                        s[0] + 20.0 + r * (w * t).cos(),
                        s[1] - 10.0 + r * (w * t).sin(),
                    ]
                })
                .collect(),
            dy: start
                .iter()
                .map(|_| [-r * w * (w * t).sin(), r * w * (w * t).cos()])
                .collect(),
            ddy: start
                .iter()
                .map(|_| [-r * w * w * (w * t).cos(), -r * w * w * (w * t).sin()])
                .collect(),
        };
        out.push(Step {
            t,
            dt,
            q: q.clone(),
            dq: dq.clone(),
            pixels: held.clone(),
            pixel_age: t - captured,
            new_frame,
            desired,
        });
        for (qj, dqj) in q.iter_mut().zip(&dq) {
            *qj += dqj * dt;
        }
    }
    out
}

pub fn controller(model: &RobotModel, cfg: IbuvsConfig) -> Ibuvs {
    let m = prior_m();
    let xs = features(0.01);
    let init = InitialEstimates {
        theta_d: model.inertial_parameters() * 0.8,
        theta_k: xs.iter().map(|x| kinematic_parameters(&m, x)).collect(),
        theta_z: xs.iter().map(|x| depth_parameters(&m, x)).collect(),
    };
    Ibuvs::new(model.clone(), CameraMounting::EyeToHand, cfg, init).unwrap()
}

/// Every torque and the final estimates of `cfg` on the sequence, as hex bits, one line each;
/// the warning kinds raised on the way.
pub fn run(
    model: &RobotModel,
    steps: &[Step],
    cfg: IbuvsConfig,
) -> (Vec<String>, std::collections::BTreeSet<String>) {
    let mut c = controller(model, cfg);
    let mut lines = Vec::new();
    let mut kinds = std::collections::BTreeSet::new();
    for s in steps {
        let out = c.update(&s.input()).unwrap();
        kinds.extend(out.warnings.iter().map(|w| format!("{:?}", w.kind)));
        let tau: Vec<String> = out
            .tau
            .iter()
            .map(|v| format!("{:016x}", v.to_bits()))
            .collect();
        let tel = c.telemetry();
        lines.push(format!(
            "{} {} r={:016x}",
            c.name(),
            tau.join(" "),
            tel.residual.to_bits()
        ));
    }
    let (d, k, z) = c.estimates();
    for (label, v) in [("theta_d", d), ("theta_k", k), ("theta_z", z)] {
        let bits: Vec<String> = v.iter().map(|x| format!("{:016x}", x.to_bits())).collect();
        lines.push(format!("{label} {}", bits.join(" ")));
    }
    (lines, kinds)
}
