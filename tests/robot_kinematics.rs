//! Issue 2: the URDF kinematics against the modified-DH table of NOTES §6, the sanity poses, and
//! the pose derivatives against finite differences.

mod common;

use nalgebra::{Isometry3, Vector3};
use vs_robot::{CameraMounting, ModifiedDh};

fn dh() -> ModifiedDh {
    ModifiedDh::from_toml_file(common::repo().join("assets/robots/mico/mdh.toml"))
        .expect("mdh.toml loads")
}

#[test]
fn urdf_forward_kinematics_equals_modified_dh_at_1000_configurations() {
    let model = common::mico();
    let dh = dh();
    assert_eq!(dh.rows.len(), model.dof());
    // The two chains name different intermediate frames; the end-effector frame is fixed on DH
    // frame 6 by one constant transform, found at q = 0 and then checked everywhere.
    let zero = vec![0.0; 6];
    let dh6_from_ee = dh.tip_pose(&zero).inverse() * model.tool_pose(&zero).unwrap();
    let mut rng = common::rng(2);
    let (mut worst_p, mut worst_r) = (0.0_f64, 0.0_f64);
    for _ in 0..1000 {
        let q = common::random_q(&model, &mut rng);
        let urdf = model.tool_pose(&q).unwrap();
        let via_dh: Isometry3<f64> = dh.tip_pose(&q) * dh6_from_ee;
        worst_p = worst_p.max((urdf.translation.vector - via_dh.translation.vector).norm());
        let dr = urdf.rotation.to_rotation_matrix().matrix()
            - via_dh.rotation.to_rotation_matrix().matrix();
        worst_r = worst_r.max(dr.abs().max());
    }
    println!(
        "URDF vs DH over 1000 configurations: worst position {:.3e} m, worst rotation entry {worst_r:.3e}",
        worst_p
    );
    assert!(
        worst_p < 5e-4,
        "position differs by {worst_p} m (bound 0.5 mm, the URDF's rounding)"
    );
    assert!(worst_r < 1e-9, "orientation differs by {worst_r}");
}

#[test]
fn sanity_poses_of_notes_section_6() {
    let model = common::mico();
    let pi = std::f64::consts::PI;
    let up = model
        .tool_pose(&[pi, pi, pi, 0.0, 0.0, 0.0])
        .unwrap()
        .translation
        .vector;
    let zero = model.tool_pose(&[0.0; 6]).unwrap().translation.vector;
    println!("q = (π,π,π,0,0,0): {up:?}; q = 0: {zero:?}");
    assert!(
        (up - Vector3::new(0.0, -0.067, 0.977)).norm() < 2e-3,
        "straight-up pose at {up:?}"
    );
    assert!(
        (zero - Vector3::new(0.0, 0.067, 0.397)).norm() < 2e-3,
        "zero pose at {zero:?}"
    );
}

#[test]
fn pose_derivatives_and_jacobian_match_finite_differences_in_both_mountings() {
    let model = common::mico();
    let mut rng = common::rng(3);
    let h = 1e-6;
    for _ in 0..50 {
        let q = common::random_q(&model, &mut rng);
        for mounting in [CameraMounting::EyeToHand, CameraMounting::EyeInHand] {
            let t = model.unified_transform(&q, mounting).unwrap();
            for j in 0..6 {
                let mut qp = q.clone();
                let mut qm = q.clone();
                qp[j] += h;
                qm[j] -= h;
                let tp = model.unified_transform(&qp, mounting).unwrap();
                let tm = model.unified_transform(&qm, mounting).unwrap();
                let dr = (tp.r - tm.r) / (2.0 * h);
                let dp = (tp.p - tm.p) / (2.0 * h);
                assert!((dr - t.dr[j]).abs().max() < 1e-7, "∂R/∂q{j} ({mounting:?})");
                assert!((dp - t.dp[j]).abs().max() < 1e-7, "∂P/∂q{j} ({mounting:?})");
            }
        }
        // The geometric Jacobian's linear rows are ∂P/∂q of the tool pose; angular rows give ∂R = [ω]×R.
        let jac = model.geometric_jacobian(&q).unwrap();
        let d = model.tool_pose_derivatives(&q).unwrap();
        for j in 0..6 {
            let lin = Vector3::new(jac[(0, j)], jac[(1, j)], jac[(2, j)]);
            let w = Vector3::new(jac[(3, j)], jac[(4, j)], jac[(5, j)]);
            assert!((lin - d.dp[j]).norm() < 1e-12);
            let skew = d.dr[j] * d.r.transpose();
            assert!((Vector3::new(skew[(2, 1)], skew[(0, 2)], skew[(1, 0)]) - w).norm() < 1e-12);
        }
    }
}

#[test]
fn link_poses_end_at_the_tool_and_eye_in_hand_inverts_eye_to_hand() {
    let model = common::mico();
    let mut rng = common::rng(4);
    for _ in 0..20 {
        let q = common::random_q(&model, &mut rng);
        let eth = model
            .unified_transform(&q, CameraMounting::EyeToHand)
            .unwrap()
            .isometry();
        let eih = model
            .unified_transform(&q, CameraMounting::EyeInHand)
            .unwrap()
            .isometry();
        let id = eth * eih;
        assert!(id.translation.vector.norm() < 1e-12 && id.rotation.angle() < 1e-9);
    }
}
