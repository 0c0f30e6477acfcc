//! Issue 5: every paper scenario file converges under its controller, and its Cartesian path is
//! the circle the paper's Figs. 5 and 9 show. Shortened to 20 s of the 49.5 s for CI; the full
//! runs are `cargo run --release --bin testbed -- --scenario NAME --rerun none`.

mod common;

use nalgebra::{Matrix3, Point3, Vector3};
use testbed::{Models, RunOptions, run};

const SECONDS: f64 = 20.0;

struct Circle {
    centre: Point3<f64>,
    radius: f64,
    out_of_plane_rms: f64,
    radius_rms: f64,
}

/// Least-squares plane (smallest principal axis), then an algebraic circle fit in that plane.
fn fit_circle(points: &[Point3<f64>]) -> Circle {
    let n = points.len() as f64;
    let mean = points.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / n;
    let cov = points.iter().fold(Matrix3::zeros(), |a, p| {
        let d = p.coords - mean;
        a + d * d.transpose()
    });
    let eig = cov.symmetric_eigen();
    let mut idx = [0, 1, 2];
    idx.sort_by(|a, b| eig.eigenvalues[*a].total_cmp(&eig.eigenvalues[*b]));
    let normal = eig.eigenvectors.column(idx[0]).into_owned();
    let (e1, e2) = (
        eig.eigenvectors.column(idx[2]).into_owned(),
        eig.eigenvectors.column(idx[1]).into_owned(),
    );
    // Kåsa fit: x² + y² + D x + E y + F = 0.
    let mut a = nalgebra::DMatrix::zeros(points.len(), 3);
    let mut b = nalgebra::DVector::zeros(points.len());
    for (i, p) in points.iter().enumerate() {
        let d = p.coords - mean;
        let (x, y) = (d.dot(&e1), d.dot(&e2));
        a[(i, 0)] = x;
        a[(i, 1)] = y;
        a[(i, 2)] = 1.0;
        b[i] = -(x * x + y * y);
    }
    let sol = a.clone().svd(true, true).solve(&b, 1e-12).unwrap();
    let (cx, cy) = (-sol[0] / 2.0, -sol[1] / 2.0);
    let radius = (cx * cx + cy * cy - sol[2]).sqrt();
    let centre = Point3::from(mean + e1 * cx + e2 * cy);
    let out_of_plane_rms = (points
        .iter()
        .map(|p| (p.coords - mean).dot(&normal).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    let radius_rms = (points
        .iter()
        .map(|p| ((p - centre).norm() - radius).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    Circle {
        centre,
        radius,
        out_of_plane_rms,
        radius_rms,
    }
}

fn check(name: &str, eye_in_hand: bool) -> Point3<f64> {
    let loaded = common::loaded(name);
    let radius = loaded.scenario.trajectory.radius;
    let world = testbed::Models::build(&loaded).unwrap();
    let r = run(
        world,
        &RunOptions {
            duration: Some(SECONDS),
            ..RunOptions::default()
        },
    )
    .unwrap();
    let s = &r.summary;
    print!("{}", s.render());
    assert!(s.stopped_early.is_none(), "{name}: {:?}", s.stopped_early);
    let t_conv = s
        .convergent_time_s
        .unwrap_or_else(|| panic!("{name}: never below 10 px"));
    assert!(
        t_conv < SECONDS / 2.0,
        "{name}: converged only at {t_conv} s"
    );
    // After the transient the average error stays below the paper's 10 px.
    let late: Vec<f64> = r
        .samples
        .iter()
        .filter(|x| x.t > 5.0)
        .map(|x| x.err_avg_px)
        .collect();
    let worst_late = late.iter().copied().fold(0.0, f64::max);
    println!("{name}: worst average error after 5 s: {worst_late:.2} px");
    assert!(
        worst_late < 10.0,
        "{name}: error back above 10 px after 5 s ({worst_late:.2} px)"
    );
    // The Cartesian path of the camera (eye-in-hand) or end-effector (eye-to-hand) after 5 s:
    // 15 s of a 20 s period, a 270° arc.
    let path: Vec<Point3<f64>> = r
        .samples
        .iter()
        .filter(|x| x.t > 5.0)
        .step_by(10)
        .map(|x| {
            if eye_in_hand {
                x.camera_position
            } else {
                x.tool_position
            }
        })
        .collect();
    let c = fit_circle(&path);
    println!(
        "{name}: {} path circle: centre ({:.3}, {:.3}, {:.3}) m, radius {:.4} m (desired {radius}), out-of-plane RMS {:.2} mm, radial RMS {:.2} mm",
        if eye_in_hand {
            "camera"
        } else {
            "end-effector"
        },
        c.centre.x,
        c.centre.y,
        c.centre.z,
        c.radius,
        1e3 * c.out_of_plane_rms,
        1e3 * c.radius_rms
    );
    assert!(
        c.out_of_plane_rms < 0.005,
        "{name}: not planar ({} m)",
        c.out_of_plane_rms
    );
    // The desired circle has radius `radius`; eye-in-hand the camera reproduces it less exactly
    // (a 10 × 16 cm board at 0.7 m: camera translation and rotation move the four points almost
    // alike), measured 3.2 / 4.4 / 4.5 cm for 4 cm with the scenarios' gains.
    assert!(
        (c.radius - radius).abs() < 0.25 * radius,
        "{name}: radius {} vs {radius}",
        c.radius
    );
    let round = if eye_in_hand { 0.2 * radius } else { 0.005 };
    assert!(
        c.radius_rms < round,
        "{name}: not round ({} m of {} m)",
        c.radius_rms,
        c.radius
    );
    c.centre
}

#[test]
fn experiment_1_eye_in_hand_camera_circles_differ_between_board_poses() {
    let centres: Vec<Point3<f64>> = ["eih_pose1", "eih_pose2", "eih_pose3"]
        .iter()
        .map(|n| check(n, true))
        .collect();
    for i in 0..3 {
        for j in i + 1..3 {
            let d = (centres[i] - centres[j]).norm();
            println!(
                "camera circle centres of poses {} and {}: {d:.3} m apart",
                i + 1,
                j + 1
            );
            assert!(
                d > 0.05,
                "poses {} and {} give the same camera circle",
                i + 1,
                j + 1
            );
        }
    }
}

#[test]
fn experiment_2_eye_to_hand_end_effector_circles() {
    for n in ["eth_cam1", "eth_cam2"] {
        check(n, false);
    }
}

#[test]
fn summary_does_not_depend_on_keeping_samples() {
    // The CLI keeps no samples; the summary's tail RMS must not come from them.
    let root = common::repo();
    let run_with = |keep_samples: bool| {
        let loaded = vs_scenario::load(&root.join("scenarios/eth_cam2.toml"), &root).unwrap();
        let opts = RunOptions {
            duration: Some(12.0),
            keep_samples,
            ..RunOptions::default()
        };
        run(Models::build(&loaded).unwrap(), &opts).unwrap().summary
    };
    let (with, without) = (run_with(true), run_with(false));
    println!(
        "RMS last 10 s: {} px with samples, {} px without",
        with.rms_error_last_10s_px, without.rms_error_last_10s_px
    );
    assert!(with.rms_error_last_10s_px.is_finite());
    assert_eq!(with.rms_error_last_10s_px, without.rms_error_last_10s_px);
    assert_eq!(with.convergent_time_s, without.convergent_time_s);
}

#[test]
fn paper_scenarios_use_the_calibration_free_frame_adapted_robust_law() {
    // Issue 11: units from the controller's prior, (45)-(46) on measured frames only, and the
    // stacked law with σ-modification and projection of θ̂_k (tests/long_run.rs measures why).
    use vs_control::{AdaptOn, LawMode, UnitSource};
    let root = common::repo();
    let load =
        |n: &str| vs_scenario::load(&root.join(format!("scenarios/{n}.toml")), &root).unwrap();
    for n in [
        "eth_cam1",
        "eth_cam2",
        "eth_cam2_long",
        "eih_pose1",
        "eih_pose2",
        "eih_pose3",
    ] {
        let l = load(n);
        let c = testbed::controllers::IbuvsScheme::of(&l).unwrap().config;
        assert_eq!(c.units.image_scale, UnitSource::Prior, "{n}: image_scale");
        assert_eq!(c.adapt_on, AdaptOn::Frames, "{n}: adapt_on");
        assert_eq!(c.law, LawMode::Stacked, "{n}: law");
        assert!(c.robust.sigma_k > 0.0, "{n}: σ-modification of (45)");
        assert!(c.robust.projection_k.is_some(), "{n}: projection of θ̂_k");
    }
    // The long-run copy runs eth_cam2's controller and set-up, only longer.
    let (short, long) = (load("eth_cam2").scenario, load("eth_cam2_long").scenario);
    assert_eq!(short.controller, long.controller);
    assert_eq!(short.plant, long.plant);
    assert_eq!(short.trajectory, long.trajectory);
    assert_eq!(short.robot, long.robot);
    assert_eq!(short.mounting, long.mounting);
}
