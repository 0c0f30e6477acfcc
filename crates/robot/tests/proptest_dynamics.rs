//! Issue 7: property tests of the MICO's dynamics (29)-(30) and the unified T(q) of Table 1, for
//! random configurations, velocities and physically valid inertial parameters θ_d.
//!
//! Besides the Slotine-Li identity, the mass matrix, the gravity torques and the Coriolis matrix
//! are checked against quantities computed without the Newton-Euler code: the kinetic and
//! potential energies from the link poses alone (finite differences in q), and Ḣ = C + Cᵀ.
//!
//! Default: 256 cases per property; `PROPTEST_CASES=N` runs N. Failures are not persisted to
//! files (proptest prints the minimal failing input instead). The MICO, the configuration and the
//! generators are vs-test-support's.

use nalgebra::{DVector, Matrix3, Vector3};
use proptest::prelude::*;
use vs_robot::{CameraMounting, PARAMS_PER_LINK};
use vs_test_support::{add, config, mico, q, theta, vec6};

fn dv(v: &[f64]) -> DVector<f64> {
    DVector::from_column_slice(v)
}

/// Potential energy U(q) = −Σ gᵀ (m p_l + R_l (m c)_l) from the link poses and θ alone.
fn potential(q: &[f64], theta: &DVector<f64>) -> f64 {
    let m = mico();
    let poses = m.link_poses(q).unwrap();
    poses[1..]
        .iter()
        .enumerate()
        .map(|(l, t)| {
            let th = theta.fixed_rows::<PARAMS_PER_LINK>(PARAMS_PER_LINK * l);
            let mc = t.rotation * Vector3::new(th[1], th[2], th[3]);
            -m.gravity.dot(&(t.translation.vector * th[0] + mc))
        })
        .sum()
}

/// Kinetic energy at (q, q̇) from the link poses alone: each link's origin velocity v and angular
/// velocity ω by central differences along q̇, then
/// T_l = ½ m |v|² + v · (ω × R (m c)) + ½ ω_lᵀ I_o ω_l with ω_l = Rᵀ ω.
fn kinetic(q: &[f64], dq: &[f64], theta: &DVector<f64>) -> f64 {
    let h = 1e-6;
    let m = mico();
    let (now, plus, minus) = (
        m.link_poses(q).unwrap(),
        m.link_poses(&add(q, dq, h)).unwrap(),
        m.link_poses(&add(q, dq, -h)).unwrap(),
    );
    (1..now.len())
        .map(|i| {
            let th = theta.fixed_rows::<PARAMS_PER_LINK>(PARAMS_PER_LINK * (i - 1));
            let v = (plus[i].translation.vector - minus[i].translation.vector) / (2.0 * h);
            let r = *now[i].rotation.to_rotation_matrix().matrix();
            let dr = (plus[i].rotation.to_rotation_matrix().matrix()
                - minus[i].rotation.to_rotation_matrix().matrix())
                / (2.0 * h);
            let w_skew = dr * r.transpose();
            let w = Vector3::new(
                0.5 * (w_skew[(2, 1)] - w_skew[(1, 2)]),
                0.5 * (w_skew[(0, 2)] - w_skew[(2, 0)]),
                0.5 * (w_skew[(1, 0)] - w_skew[(0, 1)]),
            );
            let io = Matrix3::new(
                th[4], th[5], th[6], th[5], th[7], th[8], th[6], th[8], th[9],
            );
            let wl = r.transpose() * w;
            let mc = r * Vector3::new(th[1], th[2], th[3]);
            0.5 * th[0] * v.norm_squared() + v.dot(&w.cross(&mc)) + 0.5 * wl.dot(&(io * wl))
        })
        .sum()
}

proptest! {
    #![proptest_config(config())]

    /// The Slotine-Li regressor (30)/(37): Y_d(q, q̇, q̇_r, q̈_r) θ = H q̈_r + C(q, q̇) q̇_r + g for
    /// random physical θ, to 1e-9 relative; with q̇_r = q̇ and q̈_r = q̈ it is the inverse
    /// dynamics (29).
    #[test]
    fn slotine_li_regressor_times_theta_is_h_ddq_r_plus_c_dq_r_plus_g(
        q in q(), dq in vec6(2.0), dq_r in vec6(2.0), ddq_r in vec6(5.0), th in theta(),
    ) {
        let m = mico();
        let y = m.dynamics_regressor(&q, &dq, &dq_r, &ddq_r).unwrap();
        prop_assert_eq!(y.shape(), (6, 60));
        let h = m.mass_matrix(&q, &th).unwrap();
        let c = m.coriolis_matrix(&q, &dq, &th).unwrap();
        let g = m.gravity_torques(&q, &th).unwrap();
        let (a, b) = (&h * dv(&ddq_r), &c * dv(&dq_r));
        let want = &a + &b + &g;
        let got = &y * &th;
        let scale = a.norm() + b.norm() + g.norm();
        prop_assert!((&got - &want).norm() <= 1e-9 * scale, "{got} vs {want}");

        let y = m.dynamics_regressor(&q, &dq, &dq, &ddq_r).unwrap();
        let tau = m.inverse_dynamics(&q, &dq, &ddq_r, &th).unwrap();
        prop_assert!((&y * &th - &tau).norm() <= 1e-9 * (tau.norm() + scale));
    }

    /// H(q) is symmetric positive definite for physical θ, and ½ q̇ᵀ H q̇ is the kinetic energy
    /// of the links computed from their poses alone (finite differences: 1e-6 relative).
    #[test]
    fn mass_matrix_is_spd_and_gives_the_kinetic_energy(
        q in q(), dq in vec6(2.0), th in theta(),
    ) {
        let h = mico().mass_matrix(&q, &th).unwrap();
        prop_assert!((&h - h.transpose()).norm() <= 1e-12 * h.norm());
        let eig = h.clone().symmetric_eigenvalues();
        prop_assert!(eig.min() > 0.0, "eigenvalues {eig}");
        let dq_v = dv(&dq);
        let t_h = 0.5 * dq_v.dot(&(&h * &dq_v));
        let t_links = kinetic(&q, &dq, &th);
        prop_assert!((t_h - t_links).abs() <= 1e-6 * t_h.abs().max(1e-9), "{t_h} vs {t_links}");
    }

    /// g(q) is the gradient of the potential energy computed from the link poses alone.
    #[test]
    fn gravity_torques_are_the_gradient_of_the_potential(q in q(), th in theta()) {
        let g = mico().gravity_torques(&q, &th).unwrap();
        let h = 1e-6;
        let grad = DVector::from_iterator(6, (0..6).map(|j| {
            let mut e = vec![0.0; 6];
            e[j] = 1.0;
            (potential(&add(&q, &e, h), &th) - potential(&add(&q, &e, -h), &th)) / (2.0 * h)
        }));
        prop_assert!((&g - &grad).norm() <= 1e-6 * g.norm().max(1e-6), "{g} vs {grad}");
    }

    /// The Christoffel Coriolis matrix satisfies Ḣ = C + Cᵀ (so Ḣ − 2C is skew-symmetric, the
    /// property the Lyapunov proof of (57) uses), with Ḣ by central differences along q̇.
    #[test]
    fn h_dot_is_c_plus_c_transpose(q in q(), dq in vec6(2.0), th in theta()) {
        let m = mico();
        let eps = 1e-5;
        let h_dot = (m.mass_matrix(&add(&q, &dq, eps), &th).unwrap()
            - m.mass_matrix(&add(&q, &dq, -eps), &th).unwrap())
            / (2.0 * eps);
        let c = m.coriolis_matrix(&q, &dq, &th).unwrap();
        let sym = &c + c.transpose();
        let scale = c.norm() + m.mass_matrix(&q, &th).unwrap().norm();
        prop_assert!((&h_dot - &sym).norm() <= 1e-6 * scale, "Ḣ {h_dot} vs C + Cᵀ {sym}");
        // And C(q, q̇) q̇ is the velocity-product term of the inverse dynamics.
        let z = vec![0.0; 6];
        let bias = m.inverse_dynamics(&q, &dq, &z, &th).unwrap() - m.gravity_torques(&q, &th).unwrap();
        prop_assert!((&c * dv(&dq) - &bias).norm() <= 1e-9 * scale.max(bias.norm()));
    }

    /// T(q) of Table 1: for eye-to-hand it is the tool pose T_e^b, for eye-in-hand its inverse
    /// T_b^e; both are rigid, and ∂R/∂q_j, ∂P/∂q_j match central differences of R and P.
    #[test]
    fn unified_transform_is_tool_pose_or_its_inverse_with_consistent_derivatives(q in q()) {
        let m = mico();
        let tool = m.tool_pose(&q).unwrap();
        let eth = m.unified_transform(&q, CameraMounting::EyeToHand).unwrap();
        let eih = m.unified_transform(&q, CameraMounting::EyeInHand).unwrap();
        prop_assert!((eth.r - tool.rotation.to_rotation_matrix().matrix()).abs().max() < 1e-12);
        prop_assert!((eth.p - tool.translation.vector).norm() < 1e-12);
        // T_b^e · T_e^b = I.
        prop_assert!((eih.r * eth.r - Matrix3::identity()).abs().max() < 1e-12);
        prop_assert!((eih.r * eth.p + eih.p).norm() < 1e-12);
        let h = 1e-6;
        for kind in [CameraMounting::EyeToHand, CameraMounting::EyeInHand] {
            let t = m.unified_transform(&q, kind).unwrap();
            prop_assert!((t.r.transpose() * t.r - Matrix3::identity()).abs().max() < 1e-12);
            for j in 0..6 {
                let mut e = vec![0.0; 6];
                e[j] = 1.0;
                let tp = m.unified_transform(&add(&q, &e, h), kind).unwrap();
                let tm = m.unified_transform(&add(&q, &e, -h), kind).unwrap();
                let dr: Matrix3<f64> = (tp.r - tm.r) / (2.0 * h);
                let dp = (tp.p - tm.p) / (2.0 * h);
                prop_assert!((dr - t.dr[j]).abs().max() < 1e-7, "{kind:?} ∂R/∂q{j}");
                prop_assert!((dp - t.dp[j]).norm() < 1e-7, "{kind:?} ∂P/∂q{j}");
            }
        }
    }
}

/// The θ generator (vs_test_support::theta) really is physical: its θ rebuilds positive masses and inertias that
/// pass the URDF loader's own triangle-inequality test, checked once on fixed samples so that a
/// broken generator cannot make the properties vacuous.
#[test]
fn generated_theta_is_physical() {
    use proptest::strategy::ValueTree;
    let mut runner = proptest::test_runner::TestRunner::deterministic();
    for _ in 0..200 {
        let th = theta().new_tree(&mut runner).unwrap().current();
        for l in 0..6 {
            let t = th.fixed_rows::<PARAMS_PER_LINK>(PARAMS_PER_LINK * l);
            let mass = t[0];
            assert!(mass > 0.0);
            let c = Vector3::new(t[1], t[2], t[3]) / mass;
            let io = Matrix3::new(t[4], t[5], t[6], t[5], t[7], t[8], t[6], t[8], t[9]);
            // Back to the centre of mass: I_c = I_o − m (|c|² I − c cᵀ).
            let ic = io - (Matrix3::identity() * c.norm_squared() - c * c.transpose()) * mass;
            let e = ic.symmetric_eigenvalues();
            let tol = 1e-12 * e.abs().sum();
            assert!(e.min() > -tol, "{e}");
            for k in 0..3 {
                assert!(e[k] <= e[(k + 1) % 3] + e[(k + 2) % 3] + tol, "{e}");
            }
        }
    }
}
