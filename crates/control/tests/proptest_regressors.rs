//! Issue 7: property tests of the kinematic and depth regressors (26)-(28), (40)-(43) against a
//! direct computation with the true camera parameters, for random q, both mountings of Table 1,
//! random intrinsics, extrinsics and feature positions.
//!
//! "Direct" is twice independent of the regressors: the closed form (23)/(25) of D and dᵀ from
//! M̄ and ∂(R x + P)/∂q, and central differences of the projected pixel and depth along η
//! (ẏ = D q̇ / z (22), ż = dᵀ q̇ (24)), with the pose taken from the tool pose rather than T(q).
//!
//! Default: 256 cases per property; `PROPTEST_CASES=N` runs N. Failures are not persisted to
//! files (proptest prints the minimal failing input instead). The MICO, the configuration and the
//! generators of q, rotations and mountings are vs-test-support's.

use nalgebra::{
    DVector, Isometry3, Matrix3, Matrix3x4, Point3, RowVector3, SVector, Vector2, Vector3,
};
use proptest::prelude::*;
use vs_control::regressor::{self, P1, P2, depth_parameters, kinematic_parameters};
use vs_robot::CameraMounting;
use vs_test_support::{add, config, mico, mounting_kind, q, rotation};

/// The unified feature frame → mount frame transform, from the tool pose, per configuration.
fn mount_from_feature(kind: CameraMounting, q: &[f64]) -> Isometry3<f64> {
    let tool = mico().tool_pose(q).unwrap();
    match kind {
        CameraMounting::EyeToHand => tool,
        CameraMounting::EyeInHand => tool.inverse(),
    }
}

/// One random true set-up: mounting, q, M̄ = Ω[R_c | P_c] and the feature x (in the frame T(q)
/// acts on). The camera translation is chosen so that x is seen at camera-frame point
/// `target` (depth 0.3-3 m): every rotation and intrinsics are possible, and z > 0.
#[derive(Clone, Debug)]
struct Setup {
    kind: CameraMounting,
    q: Vec<f64>,
    m_bar: Matrix3x4<f64>,
    x: Vector3<f64>,
    fx: f64,
}

fn setup() -> impl Strategy<Value = Setup> {
    (
        mounting_kind(),
        q(),
        // fx, fy, u0, v0, skew.
        (
            100.0..3000.0f64,
            100.0..3000.0f64,
            0.0..2000.0f64,
            0.0..2000.0f64,
            -5.0..5.0f64,
        ),
        rotation(),
        prop::array::uniform3(-0.3..0.3f64),
        (prop::array::uniform2(-1.0..1.0f64), 0.3..3.0f64),
    )
        .prop_map(|(kind, q, (fx, fy, u0, v0, skew), rot, x, (ab, d))| {
            let x = Vector3::from(x);
            let omega = Matrix3::new(fx, skew, u0, 0.0, fy, v0, 0.0, 0.0, 1.0);
            let p = mount_from_feature(kind, &q).transform_point(&Point3::from(x));
            let target = Vector3::new(ab[0] * d, ab[1] * d, d);
            let t = target - rot * p.coords;
            let mut m_bar = Matrix3x4::zeros();
            m_bar
                .fixed_view_mut::<3, 3>(0, 0)
                .copy_from(&(omega * rot.to_rotation_matrix().matrix()));
            m_bar.fixed_view_mut::<3, 1>(0, 3).copy_from(&(omega * t));
            Setup {
                kind,
                q,
                m_bar,
                x,
                fx,
            }
        })
}

/// Pixel and depth of the feature at q by (20), from the tool pose (not through T(q)).
fn project(s: &Setup, q: &[f64]) -> (Vector2<f64>, f64) {
    let p = mount_from_feature(s.kind, q).transform_point(&Point3::from(s.x));
    let h = s.m_bar * p.coords.push(1.0);
    (Vector2::new(h.x / h.z, h.y / h.z), h.z)
}

/// D η (23) and dᵀη (25) in closed form: D = [m₁ᵀ − u m₃ᵀ; m₂ᵀ − v m₃ᵀ] ∂(R x + P)/∂q,
/// dᵀ = m₃ᵀ ∂(R x + P)/∂q, with ∂(R x + P)/∂q from the robot's pose derivatives.
fn closed_form(s: &Setup, eta: &[f64], pixel: Vector2<f64>) -> (Vector2<f64>, f64) {
    let t = mico().unified_transform(&s.q, s.kind).unwrap();
    let jx = t.point_jacobian(&Point3::from(s.x)) * DVector::from_column_slice(eta);
    let jx = Vector3::new(jx[0], jx[1], jx[2]);
    let row = |r: usize| -> RowVector3<f64> { s.m_bar.fixed_view::<1, 3>(r, 0).into_owned() };
    let d_eta = Vector2::new(
        ((row(0) - row(2) * pixel.x) * jx)[0],
        ((row(1) - row(2) * pixel.y) * jx)[0],
    );
    (d_eta, (row(2) * jx)[0])
}

proptest! {
    #![proptest_config(config())]

    /// With the true θ_k, θ_z: Y_k1 θ_k = D η (26), Y_k2 θ_k = dᵀη (27), Y_z(q) θ_z = z (28),
    /// Y_z(ẏ_r, q) θ_z = z ẏ_r (42), and the controller's D̂, d̂ columns (η = e_j) are D, dᵀ,
    /// all to 1e-9 relative against the closed form (23)/(25); the closed form itself matches
    /// central differences of the projection (ẏ = D q̇ / z, ż = dᵀ q̇) to 1e-6 relative.
    #[test]
    fn true_parameter_regressors_reproduce_d_eta_d_eta_and_depth(
        s in setup(),
        eta in prop::array::uniform6(-1.0..1.0f64),
        dy_r in prop::array::uniform2(-50.0..50.0f64),
    ) {
        let (th_k, th_z) = (kinematic_parameters(&s.m_bar, &s.x), depth_parameters(&s.m_bar, &s.x));
        let (pixel, z) = project(&s, &s.q);
        prop_assert!(z > 0.29, "construction puts the feature in front, z = {z}");
        let (d_eta, dt_eta) = closed_form(&s, &eta, pixel);
        let scale = d_eta.norm() + s.fx * 1e-3;

        // Independent of (23): finite differences of the projection along η.
        let h = 1e-6;
        let (yp, zp) = project(&s, &add(&s.q, &eta, h));
        let (ym, zm) = project(&s, &add(&s.q, &eta, -h));
        let fd_d_eta = (yp - ym) / (2.0 * h) * z;
        let fd_dt_eta = (zp - zm) / (2.0 * h);
        prop_assert!((fd_d_eta - d_eta).norm() <= 1e-6 * (scale + s.fx), "FD {fd_d_eta} vs (23) {d_eta}");
        prop_assert!((fd_dt_eta - dt_eta).abs() <= 1e-6 * (dt_eta.abs() + 1.0), "FD {fd_dt_eta} vs (25) {dt_eta}");

        let t = mico().unified_transform(&s.q, s.kind).unwrap();
        let (a, b) = regressor::directional(&t, &eta);
        let yk1 = regressor::y_k1([pixel.x, pixel.y], &a, &b) * th_k;
        prop_assert!((yk1 - d_eta).norm() <= 1e-9 * scale, "(26) {yk1} vs {d_eta}");
        let yk2 = (regressor::y_k2(&a, &b) * th_k)[0];
        prop_assert!((yk2 - dt_eta).abs() <= 1e-9 * (dt_eta.abs() + 1.0), "(27) {yk2} vs {dt_eta}");
        let z_reg = (regressor::depth_row(&t.r, &t.p) * th_z)[0];
        prop_assert!((z_reg - z).abs() <= 1e-12 * z.max(1.0), "(28) {z_reg} vs {z}");
        let yz = regressor::y_z(dy_r, &t.r, &t.p) * th_z;
        let want = Vector2::from(dy_r) * z;
        prop_assert!((yz - want).norm() <= 1e-9 * (want.norm() + 1.0), "(42) {yz} vs {want}");

        let (d, dt) = regressor::jacobians(&t, [pixel.x, pixel.y], &th_k);
        for j in 0..6 {
            let mut e = [0.0; 6];
            e[j] = 1.0;
            let (dj, dtj) = closed_form(&s, &e, pixel);
            let col = Vector2::new(d[(0, j)], d[(1, j)]);
            prop_assert!((col - dj).norm() <= 1e-9 * (dj.norm() + s.fx * 1e-3), "D column {j}");
            prop_assert!((dt[j] - dtj).abs() <= 1e-9 * (dtj.abs() + 1.0), "dᵀ entry {j}");
        }
    }

    /// (40)-(41): for any estimate θ̂_k (not only the true one), Y_k(y, Δy, η) θ̂_k = Q̂ η with
    /// Q̂ = D̂ + Δy d̂ᵀ/(1 + α1) (32) built from the controller's D̂, d̂ of θ̂_k, so that
    /// (Q̂ − Q) η = Y_k Δθ_k; and (43): (ẑ − z) ẏ_r = Y_z Δθ_z for any θ̂_z.
    #[test]
    fn estimated_regressors_are_linear_in_the_parameter_error(
        s in setup(),
        eta in prop::array::uniform6(-1.0..1.0f64),
        err in prop::array::uniform2(-200.0..200.0f64),
        alpha1 in 0.05..=1.0f64,
        dy_r in prop::array::uniform2(-50.0..50.0f64),
        noise_k in prop::collection::vec(-1.0..1.0f64, P1),
        noise_z in prop::collection::vec(-1.0..1.0f64, P2),
    ) {
        let (th_k, th_z) = (kinematic_parameters(&s.m_bar, &s.x), depth_parameters(&s.m_bar, &s.x));
        // θ̂ = θ + Δθ with Δθ of the size of θ's own entries.
        let dk = SVector::<f64, P1>::from_iterator(noise_k.iter().zip(th_k.iter()).map(|(n, t)| n * (t.abs() + 1.0)));
        let dz = SVector::<f64, P2>::from_iterator(noise_z.iter().zip(th_z.iter()).map(|(n, t)| n * (t.abs() + 0.1)));
        let (th_k_hat, th_z_hat) = (th_k + dk, th_z + dz);
        let (pixel, z) = project(&s, &s.q);
        let t = mico().unified_transform(&s.q, s.kind).unwrap();
        let y = [pixel.x, pixel.y];
        let eta_v = DVector::from_column_slice(&eta);
        let q_eta = |th: &SVector<f64, P1>| {
            let (d, dt) = regressor::jacobians(&t, y, th);
            let v = &d * &eta_v + DVector::from_column_slice(&err) * (dt.dot(&eta_v) / (1.0 + alpha1));
            Vector2::new(v[0], v[1])
        };
        let (a, b) = regressor::directional(&t, &eta);
        let yk = regressor::y_k(y, err, alpha1, &a, &b);
        let (q_hat_eta, q_true_eta) = (q_eta(&th_k_hat), q_eta(&th_k));
        let scale = q_hat_eta.norm() + q_true_eta.norm() + 1.0;
        prop_assert!((yk * th_k_hat - q_hat_eta).norm() <= 1e-9 * scale, "(40)");
        prop_assert!((yk * dk - (q_hat_eta - q_true_eta)).norm() <= 1e-9 * scale, "(41)");

        let z_hat = (regressor::depth_row(&t.r, &t.p) * th_z_hat)[0];
        let yz_dz = regressor::y_z(dy_r, &t.r, &t.p) * dz;
        let want = Vector2::from(dy_r) * (z_hat - z);
        prop_assert!((yz_dz - want).norm() <= 1e-9 * (Vector2::from(dy_r).norm() * (z_hat.abs() + z) + 1.0), "(43) {yz_dz} vs {want}");
    }
}
