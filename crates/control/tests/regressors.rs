//! Issue 4: the kinematic regressors reproduce D η, dᵀη and z ẏ_r with the true parameters, and
//! sig(ξ)^α behaves as (38)-(39) say.

use nalgebra::{Isometry3, Matrix3, Matrix3x4, Translation3, UnitQuaternion, Vector3};
use vs_control::regressor::{self, depth_parameters, kinematic_parameters};
use vs_control::{sig, sig_scalar};
use vs_robot::{CameraMounting, RobotModel};

fn mico() -> RobotModel {
    RobotModel::from_urdf_file(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../assets/robots/mico/m1n6s200.urdf"
    ))
    .unwrap()
}

/// A small deterministic generator (no RNG crate needed here).
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64) / ((1u64 << 53) as f64) * 2.0 - 1.0
    }
}

#[test]
fn regressors_with_true_parameters_reproduce_d_eta_d_eta_and_depth() {
    let model = mico();
    let mut rng = Lcg(7);
    let omega = Matrix3::new(816.07, 0.0, 310.75, 0.0, 815.97, 236.09, 0.0, 0.0, 1.0);
    let mut worst = 0.0_f64;
    for mounting in [CameraMounting::EyeToHand, CameraMounting::EyeInHand] {
        for _ in 0..200 {
            let q: Vec<f64> = (0..6).map(|_| 3.0 + 2.0 * rng.next()).collect();
            let eta: Vec<f64> = (0..6).map(|_| rng.next()).collect();
            let cam = Isometry3::from_parts(
                Translation3::new(rng.next(), rng.next(), 1.0 + rng.next()),
                UnitQuaternion::from_euler_angles(rng.next(), rng.next(), rng.next()),
            );
            let mut m_bar = Matrix3x4::zeros();
            m_bar
                .fixed_view_mut::<3, 3>(0, 0)
                .copy_from(&(omega * cam.rotation.to_rotation_matrix().matrix()));
            m_bar
                .fixed_view_mut::<3, 1>(0, 3)
                .copy_from(&(omega * cam.translation.vector));
            let x = Vector3::new(0.2 * rng.next(), 0.2 * rng.next(), 0.2 * rng.next());
            let (th_k, th_z) = (
                kinematic_parameters(&m_bar, &x),
                depth_parameters(&m_bar, &x),
            );
            let t = model.unified_transform(&q, mounting).unwrap();
            let p = t.r * x + t.p;
            let h = m_bar.fixed_view::<3, 3>(0, 0) * p + m_bar.column(3);
            let z = h[2];
            let (u, v) = (h[0] / z, h[1] / z);
            // Direct (23), (25): D = [m1ᵀ − u m3ᵀ; m2ᵀ − v m3ᵀ] ∂(Rx + P)/∂q, dᵀ = m3ᵀ ∂(Rx + P)/∂q.
            let jx = t.point_jacobian(&nalgebra::Point3::from(x));
            let m = m_bar.fixed_view::<3, 3>(0, 0).into_owned();
            let row = |r: usize| m.row(r).into_owned();
            let d_eta = nalgebra::Vector2::new(
                ((row(0) - row(2) * u) * &jx * nalgebra::DVector::from_column_slice(&eta))[0],
                ((row(1) - row(2) * v) * &jx * nalgebra::DVector::from_column_slice(&eta))[0],
            );
            let dt_eta = (row(2) * &jx * nalgebra::DVector::from_column_slice(&eta))[0];
            let (a, b) = regressor::directional(&t, &eta);
            let yk1 = regressor::y_k1([u, v], &a, &b) * th_k;
            let yk2 = (regressor::y_k2(&a, &b) * th_k)[0];
            let dy_r = [rng.next() * 50.0, rng.next() * 50.0];
            let yz = regressor::y_z(dy_r, &t.r, &t.p) * th_z;
            let scale = d_eta.norm().max(1.0);
            worst = worst.max((yk1 - d_eta).norm() / scale);
            worst = worst.max((yk2 - dt_eta).abs() / dt_eta.abs().max(1.0));
            worst =
                worst.max(((yz[0] - z * dy_r[0]).abs() + (yz[1] - z * dy_r[1]).abs()) / (z * 50.0));
            assert!(((regressor::depth_row(&t.r, &t.p) * th_z)[0] - z).abs() < 1e-12);
            // The D̂ columns used by the controller are the same identity at η = e_j.
            let (d, dv) = regressor::jacobians(&t, [u, v], &th_k);
            let d_direct = nalgebra::DMatrix::from_rows(&[
                (row(0) - row(2) * u) * &jx,
                (row(1) - row(2) * v) * &jx,
            ]);
            assert!((d - d_direct).norm() < 1e-9 * scale.max(1.0) * 10.0);
            assert!((dv.transpose() - row(2) * &jx).norm() < 1e-9);
        }
    }
    println!("worst relative regressor mismatch over both mountings: {worst:.3e}");
    assert!(worst < 1e-9, "{worst}");
}

#[test]
fn y_k_is_q_hat_times_eta() {
    let model = mico();
    let mut rng = Lcg(9);
    let m_bar = Matrix3x4::new(
        600.0, 10.0, 300.0, 20.0, 5.0, 650.0, 250.0, 30.0, 0.1, 0.05, 0.9, 1.1,
    );
    let x = Vector3::new(0.1, -0.05, 0.02);
    let th = kinematic_parameters(&m_bar, &x);
    for _ in 0..50 {
        let q: Vec<f64> = (0..6).map(|_| 3.0 + 2.0 * rng.next()).collect();
        let eta: Vec<f64> = (0..6).map(|_| rng.next()).collect();
        let t = model
            .unified_transform(&q, CameraMounting::EyeToHand)
            .unwrap();
        let (y, e, alpha1) = ([300.0, 200.0], [12.0, -7.0], 0.6);
        let (d, dv) = regressor::jacobians(&t, y, &th);
        let eta_v = nalgebra::DVector::from_column_slice(&eta);
        let q_eta = &d * &eta_v
            + nalgebra::DVector::from_column_slice(&e) * (dv.dot(&eta_v) / (1.0 + alpha1));
        let (a, b) = regressor::directional(&t, &eta);
        let yk = regressor::y_k(y, e, alpha1, &a, &b) * th;
        assert!((yk[0] - q_eta[0]).abs() + (yk[1] - q_eta[1]).abs() < 1e-9 * q_eta.norm().max(1.0));
        // The laws (45)-(46) use Y_kᵀw and Y_zᵀw without forming Y_k, Y_z.
        let w = [rng.next(), rng.next()];
        let full = regressor::y_k(y, e, alpha1, &a, &b).transpose() * nalgebra::Vector2::from(w);
        let direct = regressor::y_k_transpose_times(y, e, alpha1, &a, &b, w);
        assert!((full - direct).norm() < 1e-12 * full.norm().max(1.0));
        let full_z = regressor::y_z(e, &t.r, &t.p).transpose() * nalgebra::Vector2::from(w);
        let direct_z = regressor::y_z_transpose_times(e, &t.r, &t.p, w);
        assert!((full_z - direct_z).norm() < 1e-12 * full_z.norm().max(1.0));
    }
}

#[test]
fn sig_is_the_signed_fractional_power_with_its_limits() {
    assert_eq!(sig_scalar(0.0, 0.5), 0.0);
    assert!((sig_scalar(4.0, 0.5) - 2.0).abs() < 1e-15);
    assert!((sig_scalar(-4.0, 0.5) + 2.0).abs() < 1e-15);
    assert_eq!(sig(&[1.5, -2.0, 0.0], 1.0), vec![1.5, -2.0, 0.0]);
    // α → 1 converges to the identity.
    for xi in [-3.0, -0.2, 0.7, 5.0_f64] {
        let errs: Vec<f64> = [0.9, 0.99, 0.999, 0.9999]
            .iter()
            .map(|&a| (sig_scalar(xi, a) - xi).abs())
            .collect();
        assert!(errs.windows(2).all(|w| w[1] < w[0]), "{errs:?}");
        assert!(errs[3] < 1e-3 * xi.abs().max(1.0) * 2.0);
    }
    // (39): ξᵀ sig(ξ)^α ≥ ξᵀξ when every |ξ_i| ∈ (0, 1]; it fails outside, which is why (39) says so.
    let mut rng = Lcg(3);
    for _ in 0..1000 {
        let alpha = 0.05 + 0.9 * (rng.next() + 1.0) / 2.0;
        let xi: Vec<f64> = (0..6).map(|_| rng.next()).filter(|v| *v != 0.0).collect();
        let lhs: f64 = xi.iter().zip(sig(&xi, alpha)).map(|(a, b)| a * b).sum();
        let rhs: f64 = xi.iter().map(|a| a * a).sum();
        assert!(lhs >= rhs - 1e-15, "α {alpha}: {lhs} < {rhs}");
    }
    assert!(2.0 * sig_scalar(2.0, 0.5) < 4.0);
}
