//! Issue 11: the square law, robust adaptation, frame-only adaptation, the residual's V̇ term
//! and the estimated image Jacobian, each checked for the property it claims.

mod common;

use common::{Rng, Step, base_config, controller, features, mico, project, sequence, true_m};
use nalgebra::{DMatrix, SVector};
use vs_control::regressor::{self, P1, depth_parameters, kinematic_parameters};
use vs_control::{
    AdaptOn, Controller, DesiredSample, Ibuvs, IbuvsConfig, ImageUnits, InitialEstimates, LawMode,
    RobustAdaptation, UnitSource, jacobian_angles, sig_scalar,
};
use vs_robot::{CameraMounting, RobotModel};

/// θ̂_k per feature from the flattened estimates.
fn theta_k(c: &Ibuvs) -> Vec<SVector<f64, P1>> {
    let (_, k, _) = c.estimates();
    k.chunks(P1)
        .map(SVector::<f64, P1>::from_column_slice)
        .collect()
}

#[test]
fn the_square_law_solves_33_exactly_where_the_stacked_one_does_not() {
    let model = mico();
    let steps = sequence(&model);
    // Undamped Q̂⁺ (the damping of sigma_threshold trades exactness for conditioning in both).
    let undamped = IbuvsConfig {
        sigma_threshold: 1e-9,
        ..base_config()
    };
    let square = IbuvsConfig {
        law: LawMode::Square,
        ..undamped.clone()
    };
    let mut sq = controller(&model, square);
    let mut st = controller(&model, undamped);
    let (mut sq_max, mut st_min) = (0.0_f64, f64::INFINITY);
    let mut substituted = false;
    // Up to the camera drop: a frame every 33 updates, feature 2 lost at 200..260.
    for s in &steps[..400] {
        sq.update(&s.input()).unwrap();
        st.update(&s.input()).unwrap();
        let (a, b) = (sq.telemetry(), st.telemetry());
        let rho_max = a.lsq_residual.iter().fold(0.0_f64, |m, r| m.max(r.abs()));
        sq_max = sq_max.max(rho_max);
        if s.pixels.iter().all(Option::is_some) {
            // Four features: 8 × 6, least squares (with three it is square too).
            st_min = st_min.min(b.residual);
        }
        assert_eq!(a.law_features.len(), 3);
        if s.pixels[1].is_none() {
            // Feature 2 (index 1) lost: the monitored feature 4 takes its place.
            assert_eq!(a.law_features, [0, 2, 3]);
            substituted = true;
        } else {
            assert_eq!(a.law_features, [0, 1, 2]);
            assert_eq!(
                a.lsq_residual[6..],
                [0.0, 0.0],
                "feature 4 is monitored only"
            );
            // Monitored, its error is still reported.
            assert!(a.image_error[6] != 0.0);
        }
        assert_eq!(
            b.law_features.len(),
            if s.pixels[1].is_none() { 3 } else { 4 }
        );
    }
    assert!(substituted);
    assert!(sq_max <= 1e-12, "square law: max |ρ| = {sq_max:e}");
    assert!(st_min > 1e-6, "stacked law: min ‖ρ‖ = {st_min:e}");
}

#[test]
fn law_features_choose_the_square_laws_features() {
    let model = mico();
    let steps = sequence(&model);
    let cfg = IbuvsConfig {
        law: LawMode::Square,
        law_features: vec![4, 2, 3],
        ..base_config()
    };
    let mut c = controller(&model, cfg);
    c.update(&steps[0].input()).unwrap();
    assert_eq!(c.telemetry().law_features, [1, 2, 3]);
    // Feature 2 lost: the first feature not listed (1) substitutes.
    c.update(&steps[231].input()).unwrap();
    assert!(steps[231].pixels[1].is_none());
    assert_eq!(c.telemetry().law_features, [0, 2, 3]);
    let bad = IbuvsConfig {
        law: LawMode::Square,
        law_features: vec![1, 2, 5],
        ..base_config()
    };
    let init = InitialEstimates {
        theta_d: model.inertial_parameters(),
        theta_k: vec![kinematic_parameters(&true_m(), &features(0.0)[0]); 4],
        theta_z: vec![depth_parameters(&true_m(), &features(0.0)[0]); 4],
    };
    let err = Ibuvs::new(model, CameraMounting::EyeToHand, bad, init)
        .err()
        .unwrap();
    assert!(err.to_string().contains("law_features[2]"), "{err}");
}

#[test]
fn residual_power_is_sig_dy_k_y_rho() {
    let model = mico();
    let steps = sequence(&model);
    let cfg = base_config();
    let (s, a1, k_y) = (cfg.image_scale, cfg.alpha1, cfg.k_y);
    let mut c = controller(&model, cfg);
    let mut checked = 0;
    for st in &steps[..150] {
        c.update(&st.input()).unwrap();
        let t = c.telemetry();
        let want: f64 = t
            .image_error
            .iter()
            .zip(&t.lsq_residual)
            .map(|(e, r)| k_y * sig_scalar(e / s, a1) * r)
            .sum();
        assert!(
            (t.residual_power - want).abs() <= 1e-9 * want.abs().max(1e-300),
            "{} vs {want}",
            t.residual_power
        );
        assert!(t.residual_power != 0.0);
        assert!(t.image_dissipation > 0.0);
        checked += 1;
    }
    assert_eq!(checked, 150);
}

/// A long sequence of random inputs (encoders, pixels around the image centre, a moving
/// desired image), every update a frame: the adaptation is driven hard.
fn random_steps(model: &RobotModel, n: usize, seed: u64) -> Vec<Step> {
    let mut rng = Rng(seed);
    let q0 = [4.9, 2.6, 1.9, 4.4, 1.2, 2.6];
    let xs = features(0.0);
    let m = true_m();
    (0..n)
        .map(|k| {
            let q: Vec<f64> = q0.iter().map(|v| v + 0.3 * rng.next()).collect();
            let dq: Vec<f64> = (0..6).map(|_| 0.5 * rng.next()).collect();
            let pixels = xs
                .iter()
                .map(|x| {
                    let p = project(model, &m, &q, x);
                    Some([p[0] + 40.0 * rng.next(), p[1] + 40.0 * rng.next()])
                })
                .collect();
            let desired = DesiredSample {
                y: (0..4)
                    .map(|_| [320.0 + 100.0 * rng.next(), 240.0 + 100.0 * rng.next()])
                    .collect(),
                dy: (0..4)
                    .map(|_| [20.0 * rng.next(), 20.0 * rng.next()])
                    .collect(),
                ddy: vec![[0.0; 2]; 4],
            };
            Step {
                t: k as f64 * 1e-3,
                dt: 1e-3,
                q,
                dq,
                pixels,
                pixel_age: 0.0,
                new_frame: true,
                desired,
            }
        })
        .collect()
}

#[test]
fn projection_keeps_theta_k_in_its_ball_over_a_long_random_sequence() {
    let model = mico();
    let steps = random_steps(&model, 3000, 0x1234_5678_9abc_def1);
    let r = 0.05;
    let hard = IbuvsConfig {
        psi_k_inv: 50.0,
        predict_pixels: false,
        ..base_config()
    };
    let projected = IbuvsConfig {
        robust: RobustAdaptation {
            projection_k: Some(r),
            ..RobustAdaptation::default()
        },
        ..hard.clone()
    };
    let mut free = controller(&model, hard);
    let mut proj = controller(&model, projected);
    let k0 = theta_k(&proj);
    let mut free_max = 0.0_f64;
    let mut touched = false;
    for s in &steps {
        free.update(&s.input()).unwrap();
        proj.update(&s.input()).unwrap();
        for (i, (est, c)) in theta_k(&proj).iter().zip(&k0).enumerate() {
            let rel = (est - c).norm() / c.norm();
            assert!(
                rel <= r * (1.0 + 1e-12),
                "feature {i} at {rel} > {r} at t = {}",
                s.t
            );
            touched |= rel > r * (1.0 - 1e-9);
        }
        for (est, c) in theta_k(&free).iter().zip(&k0) {
            free_max = free_max.max((est - c).norm() / c.norm());
        }
    }
    assert!(touched, "the projection never acted");
    assert!(
        free_max > 2.0 * r,
        "without projection θ̂_k leaves the ball: {free_max}"
    );
}

#[test]
fn sigma_modification_pulls_the_estimates_to_the_prior_at_zero_error() {
    let model = mico();
    let drive = random_steps(&model, 300, 7);
    let cfg = IbuvsConfig {
        psi_k_inv: 50.0,
        psi_z_inv: 0.5,
        predict_pixels: false,
        ..base_config()
    };
    let with_sigma = IbuvsConfig {
        robust: RobustAdaptation {
            sigma_k: 2.0,
            sigma_z: 2.0,
            ..RobustAdaptation::default()
        },
        ..cfg.clone()
    };
    let with_e_mod = IbuvsConfig {
        robust: RobustAdaptation {
            e_mod_k: 50.0,
            e_mod_z: 50.0,
            ..RobustAdaptation::default()
        },
        ..cfg.clone()
    };
    let mut emod = controller(&model, with_e_mod);
    let (mut plain, mut leaky) = (controller(&model, cfg), controller(&model, with_sigma));
    let (_, k0, z0) = plain.estimates();
    let dist = |c: &Ibuvs| {
        let (_, k, z) = c.estimates();
        let dk: f64 = k.iter().zip(&k0).map(|(a, b)| (a - b).powi(2)).sum();
        let dz: f64 = z.iter().zip(&z0).map(|(a, b)| (a - b).powi(2)).sum();
        (dk.sqrt(), dz.sqrt())
    };
    for s in &drive {
        plain.update(&s.input()).unwrap();
        leaky.update(&s.input()).unwrap();
        emod.update(&s.input()).unwrap();
    }
    let (pk, pz) = dist(&plain);
    let (ek, ez) = dist(&emod);
    assert!(
        ek < pk,
        "e-modification leaks while the error is not zero: {ek} vs {pk}"
    );
    let (lk, lz) = dist(&leaky);
    assert!(pk > 0.0 && lk > 0.0 && pz > 0.0 && lz > 0.0);
    // Zero image error: the pixels are the desired ones, so (45)-(46) are zero.
    let last = drive.last().unwrap();
    let zero = Step {
        desired: DesiredSample {
            y: last.pixels.iter().map(|p| p.unwrap()).collect(),
            dy: vec![[0.0; 2]; 4],
            ddy: vec![[0.0; 2]; 4],
        },
        ..random_steps(&model, 1, 7).pop().unwrap()
    };
    let zero = Step {
        pixels: last.pixels.clone(),
        q: last.q.clone(),
        ..zero
    };
    for _ in 0..500 {
        plain.update(&zero.input()).unwrap();
        leaky.update(&zero.input()).unwrap();
        emod.update(&zero.input()).unwrap();
        assert!(plain.telemetry().image_error.iter().all(|e| *e == 0.0));
    }
    let (pk2, pz2) = dist(&plain);
    let (lk2, lz2) = dist(&leaky);
    assert_eq!(
        (pk2, pz2),
        (pk, pz),
        "without σ nothing moves at zero error"
    );
    assert_eq!(
        dist(&emod),
        (ek, ez),
        "e-modification vanishes with the error"
    );
    // 0.5 s at σ = 2: a factor e^-1 ≈ 0.37.
    let factor = (1.0_f64 - 2.0 * 1e-3).powi(500);
    assert!((lk2 / lk - factor).abs() < 1e-6, "{} vs {factor}", lk2 / lk);
    assert!(lz2 < lz * 0.4, "{lz2} vs {lz}");
}

#[test]
fn adapt_on_frames_integrates_the_image_laws_only_at_frames() {
    let model = mico();
    let steps = sequence(&model);
    let cfg = IbuvsConfig {
        adapt_on: AdaptOn::Frames,
        ..base_config()
    };
    let mut frames = controller(&model, cfg);
    let mut every = controller(&model, base_config());
    let mut moved_between = 0;
    for s in &steps[..200] {
        let (_, k_before, z_before) = frames.estimates();
        let (_, e_before, _) = every.estimates();
        frames.update(&s.input()).unwrap();
        every.update(&s.input()).unwrap();
        let (_, k_after, z_after) = frames.estimates();
        let (_, e_after, _) = every.estimates();
        if s.new_frame {
            assert_ne!(k_after, k_before, "a frame integrates (45) at t = {}", s.t);
        } else {
            assert_eq!(
                k_after, k_before,
                "no frame, no step of (45) at t = {}",
                s.t
            );
            assert_eq!(
                z_after, z_before,
                "no frame, no step of (46) at t = {}",
                s.t
            );
            if e_after != e_before {
                moved_between += 1;
            }
        }
    }
    assert!(
        moved_between > 100,
        "every-update adaptation moves between frames"
    );
    // Over the same time the frame law integrates about as far as the every-update one.
    let (_, k0, _) = controller(&model, base_config()).estimates();
    let d = |k: &[f64]| {
        k.iter()
            .zip(&k0)
            .map(|(a, b)| (a - b).powi(2))
            .sum::<f64>()
            .sqrt()
    };
    let (df, de) = (d(&frames.estimates().1), d(&every.estimates().1));
    assert!(df > 0.3 * de && df < 3.0 * de, "{df} vs {de}");
}

#[test]
fn the_estimated_image_jacobian_is_in_pixels_and_matches_the_truth_when_the_prior_is_exact() {
    let model = mico();
    let m = true_m();
    let xs = features(0.0);
    let cfg = IbuvsConfig {
        predict_pixels: false,
        psi_k_inv: 0.0,
        psi_z_inv: 0.0,
        ..base_config()
    };
    let init = InitialEstimates {
        theta_d: model.inertial_parameters(),
        theta_k: xs.iter().map(|x| kinematic_parameters(&m, x)).collect(),
        theta_z: xs.iter().map(|x| depth_parameters(&m, x)).collect(),
    };
    let mut c = Ibuvs::new(model.clone(), CameraMounting::EyeToHand, cfg, init.clone()).unwrap();
    assert!(c.image_jacobian().is_none(), "nothing seen yet");
    let steps = sequence(&model);
    let s = &steps[0];
    c.update(&s.input()).unwrap();
    let est = c.image_jacobian().unwrap();
    let t = model
        .unified_transform(&s.q, CameraMounting::EyeToHand)
        .unwrap();
    let pixels: Vec<[f64; 2]> = s.pixels.iter().map(|p| p.unwrap()).collect();
    let truth = regressor::image_jacobian(&t, &pixels, &init.theta_k, &init.theta_z);
    assert_eq!(est.shape(), (8, 6));
    assert!(
        (&est - &truth).norm() <= 1e-9 * truth.norm(),
        "{est} vs {truth}"
    );
    // Against a finite difference of the true projection: pixels per radian.
    let h = 1e-6;
    for j in 0..6 {
        let mut qp = s.q.clone();
        qp[j] += h;
        let mut qm = s.q.clone();
        qm[j] -= h;
        for (i, x) in xs.iter().enumerate() {
            let (a, b) = (project(&model, &m, &qp, x), project(&model, &m, &qm, x));
            let pix = project(&model, &m, &s.q, x);
            // The Jacobian at the true pixel: compare the estimate evaluated there.
            let tr =
                regressor::image_jacobian(&t, &[pix], &init.theta_k[i..=i], &init.theta_z[i..=i]);
            for r in 0..2 {
                let fd = (a[r] - b[r]) / (2.0 * h);
                assert!(
                    (tr[(r, j)] - fd).abs() <= 1e-4 * fd.abs().max(1.0),
                    "{} vs {fd}",
                    tr[(r, j)]
                );
            }
        }
    }
    let g = jacobian_angles(&est, &truth).unwrap();
    assert!(
        g.matrix_angle < 1e-6 && g.largest_principal_angle < 1e-6,
        "{g:?}"
    );
    // The prior of the fixture (nominal intrinsics, pose a few degrees and cm off) points
    // elsewhere, by a measurable angle.
    let mut p = controller(&model, base_config());
    p.update(&s.input()).unwrap();
    let g = jacobian_angles(&p.image_jacobian().unwrap(), &truth).unwrap();
    assert!(g.matrix_angle > 1e-3, "{g:?}");
    let _: DMatrix<f64> = truth;
}

#[test]
fn an_unresolved_prior_unit_is_refused_and_off_limits_never_bind() {
    let model = mico();
    let cfg = IbuvsConfig {
        image_scale: 0.0,
        units: ImageUnits {
            image_scale: UnitSource::Prior,
            ..ImageUnits::default()
        },
        ..base_config()
    };
    let m = true_m();
    let xs = features(0.0);
    let init = InitialEstimates {
        theta_d: model.inertial_parameters(),
        theta_k: xs.iter().map(|x| kinematic_parameters(&m, x)).collect(),
        theta_z: xs.iter().map(|x| depth_parameters(&m, x)).collect(),
    };
    let err = Ibuvs::new(
        model.clone(),
        CameraMounting::EyeToHand,
        cfg.clone(),
        init.clone(),
    )
    .err()
    .unwrap()
    .to_string();
    assert!(
        err.contains("image_scale") && err.contains("prior"),
        "{err}"
    );
    let resolved = cfg.resolve_prior_units(700.0).unwrap();
    assert_eq!(resolved.image_scale, 700.0);
    Ibuvs::new(model.clone(), CameraMounting::EyeToHand, resolved, init).unwrap();
    // max_pixel_age "off": the 120 ms camera drop of the sequence leaves the pixels in use.
    let steps = sequence(&model);
    let off = IbuvsConfig {
        max_pixel_age: f64::INFINITY,
        depth_max: f64::INFINITY,
        ..base_config()
    };
    let (mut c_off, mut c_on) = (controller(&model, off), controller(&model, base_config()));
    let (mut stale_off, mut stale_on) = (0, 0);
    for s in &steps {
        let stale = |o: &vs_control::ControlOutput| {
            o.warnings
                .iter()
                .any(|w| w.kind == vs_control::WarningKind::StalePixels)
        };
        stale_off += stale(&c_off.update(&s.input()).unwrap()) as usize;
        stale_on += stale(&c_on.update(&s.input()).unwrap()) as usize;
    }
    assert_eq!(stale_off, 0);
    assert!(stale_on > 0);
}
