//! The unified projection (20) against an independent reference, both configurations.

mod common;

use common::*;
use nalgebra::Isometry3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use vs_robot::CameraMounting;
use vs_vision::{Board, Camera, Distortion, Mounting, Projection, Rig};

fn cameras() -> (Camera, Camera) {
    (
        Camera::from_toml_file(asset("cameras/c310.toml")).unwrap(),
        Camera::from_toml_file(asset("cameras/c920.toml")).unwrap(),
    )
}

fn board() -> Board {
    Board::from_toml_file(asset("boards/colour_board.toml")).unwrap()
}

/// Projects with whichever configuration the rig holds: the switch is data, the output type is
/// the same (`Vec<Projection>`) for both.
fn project_any(rig: &Rig, q: &[f64]) -> Vec<Projection> {
    rig.project(q).unwrap()
}

#[test]
fn unified_projection_matches_reference_for_random_q_and_mountings() {
    let robot = mico();
    let (c310, c920) = cameras();
    let mut rng = ChaCha8Rng::seed_from_u64(20200511);
    let mut compared = [0usize; 2];
    let mut worst_px = [0.0f64; 2];
    let mut worst_depth = [0.0f64; 2];
    for trial in 0..400 {
        let kind = if trial % 2 == 0 {
            CameraMounting::EyeToHand
        } else {
            CameraMounting::EyeInHand
        };
        let mounting = Mounting {
            kind,
            fixed: random_isometry(&mut rng, 1.5),
            board: random_isometry(&mut rng, 0.8),
        };
        let camera = if trial % 4 < 2 {
            c310.clone()
        } else {
            c920.clone()
        };
        let rig = Rig::new(robot.clone(), camera, board(), mounting);
        let q = random_q(&robot, &mut rng);
        let unified = project_any(&rig, &q);
        let reference = reference_projection(&rig, &q);
        assert_eq!(unified.len(), 4);
        let k = trial % 2;
        for (u, (px, depth)) in unified.iter().zip(&reference) {
            let ddepth = (u.depth - depth).abs();
            assert!(
                ddepth < 1e-12,
                "trial {trial} {kind:?}: depth {} vs reference {depth}",
                u.depth
            );
            worst_depth[k] = worst_depth[k].max(ddepth);
            assert_eq!(u.in_front, *depth > vs_vision::NEAR_PLANE);
            // Pixels are compared where the point is at least 5 cm from the camera plane
            // (closer, the pixel scales as 1/z and leaves the image by thousands of pixels).
            if depth.abs() > 0.05 {
                let d = (u.pixel - px).norm();
                assert!(
                    d < 1e-9,
                    "trial {trial} {kind:?}: pixel {} vs reference {px} ({d:e} px)",
                    u.pixel
                );
                worst_px[k] = worst_px[k].max(d);
                compared[k] += 1;
            }
        }
        // The rig's frames agree with the reference too.
        let dc = rig.base_from_camera(&q).unwrap().inverse() * reference_base_from_camera(&rig, &q);
        let db = rig.base_from_board(&q).unwrap().inverse() * reference_base_from_board(&rig, &q);
        for d in [dc, db] {
            assert!(d.translation.vector.norm() < 1e-12 && d.rotation.angle() < 1e-12);
        }
    }
    println!(
        "ETH: {} pixels compared, worst |Δpixel| = {:.2e} px, worst |Δdepth| = {:.2e} m",
        compared[0], worst_px[0], worst_depth[0]
    );
    println!(
        "EIH: {} pixels compared, worst |Δpixel| = {:.2e} px, worst |Δdepth| = {:.2e} m",
        compared[1], worst_px[1], worst_depth[1]
    );
    assert!(
        compared[0] > 500 && compared[1] > 500,
        "too few comparisons: {compared:?}"
    );
}

#[test]
fn paper_setups_match_reference_and_unified_features_live_in_table1_frames() {
    let robot = mico();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for setup in paper_setups() {
        let rig = setup.rig(robot.clone());
        // x_i of Table 1: ETH tool frame = board · p_board with board = tool_from_board; EIH base.
        for (x, f) in rig.unified_features().iter().zip(&rig.board().features) {
            let expect = rig.mounting().board.transform_point(&f.position);
            assert!((x - expect).norm() < 1e-15);
        }
        // M̄ = Ω [R | P].
        let m = rig.projection_matrix();
        let r = rig.mounting().fixed.rotation.to_rotation_matrix();
        let omega = rig.camera().intrinsics();
        assert!((m.fixed_view::<3, 3>(0, 0) - omega * r.matrix()).norm() < 1e-12);
        assert!((m.column(3) - omega * rig.mounting().fixed.translation.vector).norm() < 1e-12);
        for _ in 0..50 {
            let q = random_q(&robot, &mut rng);
            for (u, (px, depth)) in rig
                .project(&q)
                .unwrap()
                .iter()
                .zip(reference_projection(&rig, &q))
            {
                assert!((u.depth - depth).abs() < 1e-12);
                if depth.abs() > 0.05 {
                    assert!(
                        (u.pixel - px).norm() < 1e-9,
                        "{}: {} vs {px}",
                        setup.name,
                        u.pixel
                    );
                }
            }
        }
    }
}

#[test]
fn distortion_is_applied_on_normalised_coordinates_in_both_paths() {
    let robot = mico();
    let (mut cam, _) = cameras();
    let d = Distortion {
        k1: -0.12,
        k2: 0.03,
        p1: 0.001,
        p2: -0.0005,
        k3: 0.0,
    };
    cam.distortion = Some(d);
    let setup = &paper_setups()[0];
    let rig = Rig::new(
        robot.clone(),
        cam.clone(),
        setup.board.clone(),
        setup.mounting,
    );
    let ideal = setup.rig(robot.clone());
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut moved = 0.0f64;
    for _ in 0..100 {
        let q = random_q(&robot, &mut rng);
        let camera_from_board =
            reference_base_from_camera(&rig, &q).inverse() * reference_base_from_board(&rig, &q);
        for ((u, i), f) in rig
            .project(&q)
            .unwrap()
            .iter()
            .zip(ideal.project(&q).unwrap())
            .zip(&rig.board().features)
        {
            let p = camera_from_board.transform_point(&f.position);
            if p.z < 0.05 {
                continue;
            }
            let n = nalgebra::Vector2::new(p.x / p.z, p.y / p.z);
            let nd = d.apply(n);
            let px = nalgebra::Point2::new(cam.fx * nd.x + cam.u0, cam.fy * nd.y + cam.v0);
            assert!((u.pixel - px).norm() < 1e-9 * (1.0 + px.coords.norm()));
            moved = moved.max((u.pixel - i.pixel).norm());
        }
    }
    assert!(moved > 1.0, "distortion changed nothing ({moved} px)");
}

#[test]
fn configuration_switch_keeps_types_and_feature_count() {
    let robot = mico();
    let setups = paper_setups();
    // One Vec<Rig> holds both kinds; the same call gives the same type for both.
    let rigs: Vec<Rig> = setups.iter().map(|s| s.rig(robot.clone())).collect();
    let kinds: Vec<_> = rigs.iter().map(|r| r.mounting().kind).collect();
    assert!(
        kinds.contains(&CameraMounting::EyeToHand) && kinds.contains(&CameraMounting::EyeInHand)
    );
    let q = [4.8, 2.9, 1.0, 4.2, 1.4, 1.3];
    let outputs: Vec<Vec<Projection>> = rigs.iter().map(|r| project_any(r, &q)).collect();
    assert!(outputs.iter().all(|o| o.len() == 4));
    // Swapping only the kind (same transforms) changes the numbers, not the interface.
    let m = rigs[0].mounting();
    let swapped = Mounting {
        kind: CameraMounting::EyeToHand,
        ..*m
    };
    let other = Rig::new(
        robot,
        rigs[0].camera().clone(),
        rigs[0].board().clone(),
        swapped,
    );
    let a = project_any(&rigs[0], &q);
    let b = project_any(&other, &q);
    assert_eq!(a.len(), b.len());
    assert!(
        a.iter()
            .zip(&b)
            .any(|(x, y)| (x.depth - y.depth).abs() > 1e-6)
    );
    let _: Isometry3<f64> = other.base_from_camera(&q).unwrap();
}

#[test]
fn wrong_q_length_is_an_error_not_a_panic() {
    let rig = paper_setups()[0].rig(mico());
    let err = rig.project(&[0.0; 5]).unwrap_err();
    assert!(
        err.to_string().contains('6') && err.to_string().contains('5'),
        "{err}"
    );
}
