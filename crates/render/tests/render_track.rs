//! Renderer and tracker against the exact geometry (issue 14): centroid accuracy over random
//! poses, partial occlusion by a capsule, a square leaving and re-entering the image,
//! determinism, the lens distortion, and the timing helper. Figures are printed
//! (`cargo test -p vs-render -- --nocapture`).

mod common;

use common::*;
use image::RgbImage;
use nalgebra::{Isometry3, Point2, Point3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use vs_render::{
    CapsuleOccluder, LostReason, RenderConfig, RenderedSensor, RenderedSensorConfig, SceneState,
    TrackStatus, Tracker, TrackerConfig, square_reference, time_frames,
};
use vs_vision::{Camera, Distortion};

fn config(render: RenderConfig) -> RenderedSensorConfig {
    RenderedSensorConfig {
        render,
        tracker: TrackerConfig::default(),
    }
}

struct AccuracyFigures {
    worst_err: f64,
    mean_err: f64,
    worst_bias: f64,
    features: usize,
}

/// Renders `poses` random poses, tracks each from scratch, compares every centroid with the
/// analytic polygon centroid.
fn accuracy(
    camera: &Camera,
    render: RenderConfig,
    eye_in_hand: bool,
    poses: usize,
    seed: u64,
) -> AccuracyFigures {
    let board = board();
    let side = render.square_side_m;
    let mut sensor = RenderedSensor::new(&config(render), camera, &board, 7).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    // Eye-to-hand: the camera fixed in the world, the board moving; eye-in-hand: the board
    // fixed, the camera moving (the same relative poses either way).
    let fixed = Isometry3::from_parts(
        Translation3::new(1.4, 0.2, 0.55),
        UnitQuaternion::from_euler_angles(-1.7, 0.1, 1.6),
    );
    let (mut worst, mut sum, mut n, mut worst_bias) = (0.0f64, 0.0, 0, 0.0f64);
    for _ in 0..poses {
        let cam_from_board = random_pose(&mut rng, camera, &board, side, (0.3, 1.2));
        let scene = if eye_in_hand {
            let base_from_board = fixed;
            SceneState {
                base_from_camera: base_from_board * cam_from_board.inverse(),
                base_from_board,
                occluders: Vec::new(),
            }
        } else {
            scene(fixed, cam_from_board)
        };
        sensor.tracker_mut().reset();
        let (_, tracked) = sensor.measure(&scene);
        let cfb = scene.camera_from_board();
        for (k, f) in board.features.iter().enumerate() {
            let r = square_reference(camera, &cfb, &f.position, side).unwrap();
            let t = &tracked[k];
            assert_eq!(t.status, TrackStatus::Tracked, "feature {k}: {t:?}");
            let err = (t.centroid.unwrap() - r.centroid).norm();
            worst = worst.max(err);
            worst_bias = worst_bias.max(r.bias.norm());
            sum += err;
            n += 1;
        }
    }
    AccuracyFigures {
        worst_err: worst,
        mean_err: sum / n as f64,
        worst_bias,
        features: n,
    }
}

#[test]
fn a_tracked_centroid_matches_the_polygon_centroid() {
    for (name, camera, eih) in [
        ("eye-to-hand, C920", c920(), false),
        ("eye-in-hand, C310", c310(), true),
    ] {
        let exact = accuracy(&camera, RenderConfig::default(), eih, 200, 11);
        println!(
            "(a) {name}: 200 poses, {} features, exact coverage: worst |tracked − polygon \
             centroid| = {:.4} px, mean {:.4} px; largest perspective bias |centroid − projected \
             centre| = {:.3} px",
            exact.features, exact.worst_err, exact.mean_err, exact.worst_bias
        );
        assert!(
            exact.worst_err < 0.05,
            "{name}: worst {} px",
            exact.worst_err
        );
        for n in [4, 8] {
            let ss = accuracy(
                &camera,
                RenderConfig {
                    exact_coverage: false,
                    supersample: n,
                    ..RenderConfig::default()
                },
                eih,
                200,
                11,
            );
            println!(
                "(a) {name}: 200 poses, {n}×{n} supersampling: worst {:.4} px, mean {:.4} px",
                ss.worst_err, ss.mean_err
            );
            // 4×4 samples resolve an edge in 1/16 px steps: the worst centroid of 800 is
            // bounded by 0.1 px, not 0.05 (exact coverage and 8×8 are).
            let bound = if n >= 8 { 0.05 } else { 0.1 };
            assert!(
                ss.worst_err < bound,
                "{name} {n}×{n}: worst {} px",
                ss.worst_err
            );
        }
    }
}

/// The camera at the base origin looking along +z; the board facing it, features' centre at
/// `centre` (camera frame).
fn frontal(centre: Vector3<f64>) -> SceneState {
    scene(
        Isometry3::identity(),
        facing_pose(&board(), 0.0, 0.0, 0.0, centre),
    )
}

#[test]
fn b_a_capsule_over_a_square_is_reported() {
    let camera = c920();
    let board = board();
    let base = frontal(Vector3::new(0.0, 0.0, 0.6));
    let mut sensor =
        RenderedSensor::new(&config(RenderConfig::default()), &camera, &board, 1).unwrap();
    let clean_img = sensor.render(&base);
    let clean = sensor.track(&clean_img);
    assert!(clean.iter().all(|t| t.is_tracked()), "{clean:?}");
    let tracked_clean = sensor.tracker().clone();
    let mut lenient = Tracker::new(
        TrackerConfig {
            lose_on_occluder_contact: false,
            ..TrackerConfig::default()
        },
        &sensor.renderer().feature_appearance(),
        sensor.renderer().board_appearance(),
        camera.width,
        camera.height,
    )
    .unwrap();
    assert!(lenient.track(&clean_img).iter().all(|t| t.is_tracked()));
    // The red square (feature 0): a horizontal capsule (r = 1 cm) at 0.45 m depth slides down
    // over it from above.
    let red = base
        .camera_from_board()
        .transform_point(&board.features[0].position);
    let c0 = clean[0].centroid.unwrap();
    let a0 = clean[0].area_px;
    let (depth, radius) = (0.45, 0.01);
    println!(
        "(b) red square {:.1} px² clean at ({:.2}, {:.2}); capsule r = 1 cm at 0.45 m sliding \
         down over it",
        a0, c0.x, c0.y
    );
    println!("    offset(norm.)  area frac  default status        lenient status      shift (px)");
    let mut saw = (false, false, false, false);
    for step in 0..=16 {
        // Offset of the capsule's axis above the square's centre, normalised units.
        let off = 0.075 - 0.0047 * f64::from(step);
        let yc = (red.y / red.z - off) * depth;
        let occ = CapsuleOccluder {
            a: Point3::new(red.x / red.z * depth - 0.08, yc, depth),
            b: Point3::new(red.x / red.z * depth + 0.08, yc, depth),
            radius,
            link: None,
        };
        let scene = SceneState {
            occluders: vec![occ],
            ..base.clone()
        };
        let img = sensor.render(&scene);
        let mut strict = tracked_clean.clone();
        let s = strict.track(&img)[0];
        let mut len = lenient.clone();
        let l = len.track(&img)[0];
        let frac = l.area_px / a0;
        let shift = l.blob_centroid.map(|c| (c - c0).norm());
        println!(
            "    {off:>13.4}  {frac:>9.3}  {:<21} {:<19} {}",
            format!("{:?}", s.status)
                .chars()
                .take(21)
                .collect::<String>(),
            format!("{:?}", l.status)
                .chars()
                .take(19)
                .collect::<String>(),
            shift.map_or("-".into(), |v| format!("{v:.3}"))
        );
        // Clear of the square: nothing changes.
        if frac > 0.9999 && s.is_tracked() {
            assert!((s.centroid.unwrap() - c0).norm() < 1e-9);
            saw.0 = true;
            continue;
        }
        // The default tracker loses a square as soon as the capsule touches it.
        assert!(
            matches!(
                s.status,
                TrackStatus::Lost(LostReason::OccluderContact { .. })
            ),
            "offset {off}: {s:?}"
        );
        // Without the contact test: a shifted centroid down to 80 % of the area, then lost.
        if frac >= 0.8 {
            assert!(l.is_tracked(), "offset {off}: {l:?}");
            saw.1 = true;
            if shift.unwrap() > 0.1 {
                saw.2 = true;
            }
        } else {
            assert!(
                matches!(
                    l.status,
                    TrackStatus::Lost(
                        LostReason::AreaDrop { .. }
                            | LostReason::NotFound
                            | LostReason::OccluderContact { .. }
                    )
                ),
                "offset {off}: {l:?}"
            );
            assert!(l.centroid.is_none());
            saw.3 = true;
        }
    }
    assert!(
        saw.0 && saw.1 && saw.2 && saw.3,
        "sweep did not cover every case: {saw:?}"
    );
}

#[test]
fn c_a_square_leaving_the_image_is_lost_and_found_again() {
    let camera = c920();
    let board = board();
    let side = RenderConfig::default().square_side_m;
    let mut sensor =
        RenderedSensor::new(&config(RenderConfig::default()), &camera, &board, 1).unwrap();
    // The board slides right (camera +x) until the red square (feature 0, right-hand column)
    // is out of the image, then back; then it jumps so that red reappears far from where it
    // left.
    let mut xs: Vec<f64> = (0..=40).map(|i| -0.05 + 0.01 * f64::from(i)).collect();
    xs.extend((0..=40).rev().map(|i| -0.05 + 0.01 * f64::from(i)));
    let mut log = Vec::new();
    let mut phases = (false, false, false, false);
    let mut was_lost = false;
    for (i, &x) in xs.iter().enumerate() {
        let s = frontal(Vector3::new(x, 0.0, 0.6));
        let (_, t) = sensor.measure(&s);
        let red = t[0];
        let r = square_reference(
            &camera,
            &s.camera_from_board(),
            &board.features[0].position,
            side,
        )
        .unwrap();
        let right_edge = r.corners.iter().map(|p| p.x).fold(f64::MIN, f64::max);
        let left_edge = r.corners.iter().map(|p| p.x).fold(f64::MAX, f64::min);
        log.push(format!(
            "{i:>2} u_c {:>6.1} [{:>6.1}, {:>6.1}] {:?} whole={}",
            r.centroid.x, left_edge, right_edge, red.status, red.whole_image_search
        ));
        // Column 639 joins the mask when its coverage reaches 1/2: right edge at 639.0.
        if right_edge < 638.95 {
            assert!(red.is_tracked(), "frame {i}: {red:?}");
            let e = (red.centroid.unwrap() - r.centroid).norm();
            assert!(e < 0.05, "frame {i}: error {e}");
            if was_lost {
                phases.3 = true;
            }
        } else if right_edge > 639.05 && left_edge < 639.5 {
            // Partly outside.
            assert_eq!(
                red.status,
                TrackStatus::Lost(LostReason::LeftImage),
                "frame {i}"
            );
            phases.1 = true;
            was_lost = true;
        } else if left_edge >= 639.5 {
            assert_eq!(
                red.status,
                TrackStatus::Lost(LostReason::LeftImage),
                "frame {i}"
            );
            assert!(red.whole_image_search && red.centroid.is_none());
            phases.2 = true;
            was_lost = true;
        }
        phases.0 |= red.is_tracked() && !was_lost;
    }
    // Out again (a jump to where red is still inside, then sliding out), then a jump: red
    // reappears on the left half, far from where it left.
    for i in 0..=15 {
        let x = 0.2 + 0.01 * f64::from(i);
        sensor.measure(&frontal(Vector3::new(x, 0.0, 0.6)));
    }
    let gone = frontal(Vector3::new(0.35, 0.0, 0.6));
    let t = sensor.measure(&gone).1[0];
    assert_eq!(t.status, TrackStatus::Lost(LostReason::LeftImage));
    // Jumping out of the image from the middle is not seen leaving: NOT FOUND.
    let mut other =
        RenderedSensor::new(&config(RenderConfig::default()), &camera, &board, 1).unwrap();
    assert!(other.measure(&frontal(Vector3::new(0.0, 0.0, 0.6))).1[0].is_tracked());
    assert_eq!(
        other.measure(&gone).1[0].status,
        TrackStatus::Lost(LostReason::NotFound)
    );
    let back = frontal(Vector3::new(-0.2, 0.05, 0.6));
    let t = sensor.measure(&back).1[0];
    let r = square_reference(
        &camera,
        &back.camera_from_board(),
        &board.features[0].position,
        side,
    )
    .unwrap();
    log.push(format!(
        "jump: red at {:.1}, {:.1}: {:?} whole={}",
        r.centroid.x, r.centroid.y, t.status, t.whole_image_search
    ));
    assert!(t.is_tracked() && t.whole_image_search, "{t:?}");
    assert!((t.centroid.unwrap() - r.centroid).norm() < 0.05);
    println!(
        "(c) red square sliding out of the right border and back:\n{}",
        log.join("\n")
    );
    assert!(phases.0 && phases.1 && phases.2 && phases.3, "{phases:?}");
}

#[test]
fn d_same_seed_same_bytes() {
    let camera = c920();
    let board = board();
    let noisy = RenderConfig {
        blur_sigma_px: 0.8,
        gain: 1.1,
        read_noise_dn: 2.0,
        shot_noise_dn_per_electron: 0.05,
        ..RenderConfig::default()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let scenes: Vec<SceneState> = (0..3)
        .map(|_| {
            scene(
                Isometry3::identity(),
                random_pose(&mut rng, &camera, &board, 0.03, (0.4, 1.0)),
            )
        })
        .collect();
    let run = |seed: u64| {
        let mut s = RenderedSensor::new(&config(noisy.clone()), &camera, &board, seed).unwrap();
        scenes
            .iter()
            .map(|sc| s.render(sc).into_raw())
            .collect::<Vec<_>>()
    };
    let a = run(5);
    let b = run(5);
    let c = run(6);
    assert_eq!(a, b, "same seed, different bytes");
    assert_ne!(a, c, "different seeds, same bytes");
    assert_ne!(a[0], a[1]);
    // Noise-free frames are identical too, and the noise changes the centroid by little.
    let mut clean =
        RenderedSensor::new(&config(RenderConfig::default()), &camera, &board, 0).unwrap();
    let mut n = RenderedSensor::new(&config(noisy.clone()), &camera, &board, 9).unwrap();
    let mut worst = 0.0f64;
    for sc in &scenes {
        let side = noisy.square_side_m;
        clean.tracker_mut().reset();
        n.tracker_mut().reset();
        let (_, tn) = n.measure(sc);
        for (k, f) in board.features.iter().enumerate() {
            let r = square_reference(&camera, &sc.camera_from_board(), &f.position, side).unwrap();
            assert!(tn[k].is_tracked(), "{:?}", tn[k]);
            worst = worst.max((tn[k].centroid.unwrap() - r.centroid).norm());
        }
    }
    println!(
        "(d) same seed → identical bytes over 3 frames; with blur 0.8 px, gain 1.1, read noise \
         2 DN, shot 0.05 DN/e⁻: worst centroid error {worst:.4} px (3 poses × 4 features)"
    );
    assert!(worst < 0.3, "noisy centroid error {worst}");
}

#[test]
fn d2_the_loop_frames_are_the_whole_frames() {
    // The loop draws the frame only where the tracker reads it: the tracker must report the
    // same, and the replayed frame must be the whole render's, byte for byte, frame after
    // frame (the noise stream stays in step), with a capsule in view and with a feature lost
    // (the whole-image search draws everything). A frame drawn in random regions must match
    // the whole render in each of them.
    let camera = c920();
    let board = board();
    let noisy = RenderConfig {
        blur_sigma_px: 0.5,
        read_noise_dn: 2.0,
        shot_noise_dn_per_electron: 0.05,
        ..RenderConfig::default()
    };
    let centre = Vector3::new(0.0, 0.0, 0.7);
    let mut scenes = Vec::new();
    for k in 0..6 {
        let mut sc = frontal(centre + Vector3::new(0.01 * k as f64, 0.0, 0.0));
        let y = -0.03 + 0.012 * k as f64;
        sc.occluders.push(CapsuleOccluder {
            a: Point3::new(-0.08, y, 0.55),
            b: Point3::new(0.06 + 0.003 * k as f64, y + 0.05, 0.6),
            radius: 0.02,
            link: None,
        });
        scenes.push(sc);
    }
    let mut whole = RenderedSensor::new(&config(noisy.clone()), &camera, &board, 4).unwrap();
    let mut lazy = whole.clone();
    // The float path draws its noise in one sequential pass of the stream: an independent
    // check of where each value's uniform sits.
    let mut sequential = whole.clone();
    let mut patched = whole.renderer().clone();
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let mut patched_pixels = 0;
    let mut image = RgbImage::new(0, 0);
    let (mut lost, mut odd_edges) = (0usize, false);
    for sc in &scenes {
        let (img, tracked) = whole.measure(sc);
        let f = sequential.renderer_mut().render_linear(sc);
        let rounded: Vec<u8> = f.as_raw().iter().map(|&v| (v + 0.5) as u8).collect();
        assert!(
            rounded == *img.as_raw(),
            "the whole render is not the sequential stream's"
        );
        let (lazy_tracked, replay) = lazy.measure_into(sc, &mut image);
        let roi = lazy.renderer().last_roi().unwrap();
        odd_edges |= roi.u0 % 2 == 1 || roi.u1 % 2 == 1;
        assert_eq!(format!("{tracked:?}"), format!("{lazy_tracked:?}"));
        lost += tracked.iter().filter(|t| !t.is_tracked()).count();
        assert!(replay.render() == img, "the replayed frame differs");
        // Drawn region by region, in any order, overlapping or not: each region as the whole
        // render has it, and at the end the whole frame.
        let mut r = patched.clone();
        let mut part = RgbImage::new(0, 0);
        let fill = r.begin_frame(sc, &mut part);
        for _ in 0..12 {
            let (u, v) = (rng.random_range(0..640), rng.random_range(0..480));
            let rect = [
                u,
                u + rng.random_range(1..120),
                v,
                v + rng.random_range(1..90),
            ];
            r.finish_region(rect, &mut part);
            fill.fill(&mut part, rect);
            for y in rect[2]..rect[3].min(480) {
                for x in rect[0]..rect[1].min(640) {
                    assert_eq!(
                        part.get_pixel(x as u32, y as u32),
                        img.get_pixel(x as u32, y as u32),
                        "pixel ({x}, {y}) of region {rect:?}"
                    );
                }
            }
            patched_pixels += (rect[1].min(640) - rect[0]) * (rect[3].min(480) - rect[2]);
        }
        r.finish_region([0, 640, 0, 480], &mut part);
        fill.fill(&mut part, [0, 640, 0, 480]);
        assert!(part == img, "the frame drawn region by region differs");
        patched = r;
    }
    assert!(
        lost > 0,
        "no feature was lost: the whole-image search went untested"
    );
    assert!(
        odd_edges,
        "no drawn region with an odd edge: the stream's halves went untested"
    );
    println!(
        "(d2) 6 frames: drawn where the tracker reads = whole render, byte for byte ({lost} \
         losses); {patched_pixels} px drawn in 72 random regions = the whole render's"
    );
}

/// Area centroid of the square's outline mapped through the lens, sampled densely.
fn distorted_square_centroid(
    camera: &Camera,
    cam_from_board: &Isometry3<f64>,
    centre: &Point3<f64>,
    side: f64,
) -> Point2<f64> {
    let c = vs_render::square_corners_in_board(centre, side);
    let mut outline = Vec::new();
    for i in 0..4 {
        let (p, q) = (c[i], c[(i + 1) % 4]);
        for s in 0..400 {
            let f = f64::from(s) / 400.0;
            let b = p + (q - p) * f;
            let pc = cam_from_board.transform_point(&b);
            outline.push(camera.project_camera_point(&pc.coords).0);
        }
    }
    vs_render::polygon_area_centroid(&outline).unwrap().1
}

#[test]
fn e_lens_distortion_is_applied() {
    let mut camera = c310();
    camera.distortion = Some(Distortion {
        k1: -0.05,
        k2: 0.01,
        p1: 0.001,
        p2: -0.0005,
        k3: 0.0,
    });
    let board = board();
    let render = RenderConfig {
        supersample: 8,
        ..RenderConfig::default()
    };
    let side = render.square_side_m;
    let mut sensor = RenderedSensor::new(&config(render), &camera, &board, 1).unwrap();
    let resid = sensor.renderer().undistortion_residual_px();
    assert!(resid < 1e-6, "undistortion residual {resid}");
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let (mut worst, mut worst_ideal_gap) = (0.0f64, 0.0f64);
    for _ in 0..40 {
        let pose = random_pose(&mut rng, &camera, &board, side, (0.3, 1.0));
        let s = scene(Isometry3::identity(), pose);
        sensor.tracker_mut().reset();
        let (_, t) = sensor.measure(&s);
        for (k, f) in board.features.iter().enumerate() {
            let want = distorted_square_centroid(&camera, &pose, &f.position, side);
            let ideal = square_reference(&camera, &pose, &f.position, side).unwrap();
            assert!(t[k].is_tracked(), "{:?}", t[k]);
            let got = t[k].centroid.unwrap();
            worst = worst.max((got - want).norm());
            worst_ideal_gap = worst_ideal_gap.max((got - ideal.centroid).norm());
        }
    }
    println!(
        "(e) C310 with k1 = −0.05, k2 = 0.01, p1 = 0.001, p2 = −0.0005, 8×8 supersampling, 40 poses: \
         worst |tracked − centroid of the distorted outline| = {worst:.4} px (the undistorted \
         polygon centroid is up to {worst_ideal_gap:.2} px away); undistortion residual \
         {resid:.1e} px"
    );
    assert!(worst < 0.05, "distorted centroid error {worst}");
    assert!(
        worst_ideal_gap > 1.0,
        "distortion seems not applied: {worst_ideal_gap}"
    );
}

#[test]
fn f_the_paper_setups_render_and_track() {
    // Every set-up of assets/setups/paper_setups.toml at its fully visible configuration
    // (assets/setups_found.toml): rendered features where the rig projects them (within the
    // perspective bias), and the arm drawn.
    #[derive(serde::Deserialize)]
    struct Found {
        setup: String,
        q: Vec<f64>,
    }
    #[derive(serde::Deserialize)]
    struct FoundFile {
        found: Vec<Found>,
    }
    let robot = vs_robot::RobotModel::from_urdf_file(asset("robots/mico/m1n6s200.urdf")).unwrap();
    let setups = vs_vision::load_setups(asset("setups/paper_setups.toml")).unwrap();
    let found: FoundFile =
        toml::from_str(&std::fs::read_to_string(asset("setups_found.toml")).unwrap()).unwrap();
    let mut grey_total = 0;
    for f in &found.found {
        let setup = setups.iter().find(|s| s.name == f.setup).unwrap();
        let rig = setup.rig(robot.clone());
        let scene = SceneState::from_rig(&rig, &f.q).unwrap();
        assert!(!scene.occluders.is_empty());
        let mut sensor =
            RenderedSensor::from_rig(&RenderedSensorConfig::default(), &rig, 1).unwrap();
        let (img, t) = sensor.measure(&scene);
        let proj = rig.project(&f.q).unwrap();
        let cfb = scene.camera_from_board();
        let stats = sensor.renderer().last_stats();
        // Link pixels: the link colour, shaded (grey, R ≈ G ≈ B, darker than the background).
        let grey = img
            .pixels()
            .filter(|p| {
                let [r, g, b] = p.0;
                r.abs_diff(g) < 12 && g.abs_diff(b) < 12 && r < 70 && r > 20
            })
            .count();
        grey_total += grey;
        println!(
            "(f) {} at its found q: {stats:?}, {grey} link pixels",
            f.setup
        );
        for (k, feat) in rig.board().features.iter().enumerate() {
            let r = square_reference(rig.camera(), &cfb, &feat.position, 0.03).unwrap();
            println!(
                "    {}: {:?} centroid {:?}, rig projection ({:.2}, {:.2}), bias {:.3} px",
                feat.name,
                t[k].status,
                t[k].centroid.map(|c| (c.x, c.y)),
                proj[k].pixel.x,
                proj[k].pixel.y,
                r.bias.norm()
            );
            assert!((r.centre_projection - proj[k].pixel).norm() < 1e-9);
            if let Some(c) = t[k].centroid {
                let e = (c - r.centroid).norm();
                if e > 0.05 {
                    let mut ss = RenderedSensor::from_rig(
                        &config(RenderConfig {
                            exact_coverage: false,
                            supersample: 16,
                            ..RenderConfig::default()
                        }),
                        &rig,
                        1,
                    )
                    .unwrap();
                    let t2 = ss.measure(&scene).1;
                    println!(
                        "diagnostic: reference area {} corners {:?}; tracked area {}; 16x16: {:?} area {} err {}",
                        r.area_px,
                        r.corners,
                        t[k].area_px,
                        t2[k].centroid,
                        t2[k].area_px,
                        (t2[k].centroid.unwrap() - r.centroid).norm()
                    );
                }
                assert!(
                    e < 0.05,
                    "{} {}: error {e} px, {:?}",
                    f.setup,
                    feat.name,
                    t[k]
                );
            }
        }
    }
    assert!(grey_total > 100, "no link drawn in any set-up");
}

#[test]
fn g_timing() {
    let camera = c920();
    let board = board();
    // A servoing-like trajectory: 60 frames between two random poses (0.3-1.2 m, tilts up
    // to 40°), a few pixels per frame.
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let p0 = random_pose(&mut rng, &camera, &board, 0.03, (0.5, 1.0));
    let p1 = random_pose(&mut rng, &camera, &board, 0.03, (0.5, 1.0));
    let scenes: Vec<SceneState> = (0..60)
        .map(|i| {
            let f = f64::from(i) / 59.0;
            scene(Isometry3::identity(), p0.lerp_slerp(&p1, f))
        })
        .collect();
    let kind = if cfg!(debug_assertions) {
        "test profile (opt-level 1, deps 3)"
    } else {
        "release"
    };
    for (name, render) in [
        ("noise-free, exact coverage", RenderConfig::default()),
        (
            "4×4 supersampling, blur 0.8 px, read + shot noise",
            RenderConfig {
                exact_coverage: false,
                blur_sigma_px: 0.8,
                read_noise_dn: 2.0,
                shot_noise_dn_per_electron: 0.05,
                ..RenderConfig::default()
            },
        ),
    ] {
        let mut s = RenderedSensor::new(&config(render), &camera, &board, 1).unwrap();
        let t = time_frames(&mut s, &scenes, 60);
        // The whole-image search of all four features (the tracker reset every frame).
        let img = s.render(&scenes[0]);
        let mut whole = f64::INFINITY;
        for _ in 0..10 {
            s.tracker_mut().reset();
            let t0 = std::time::Instant::now();
            std::hint::black_box(s.track(&img));
            whole = whole.min(t0.elapsed().as_secs_f64() * 1e6);
        }
        println!(
            "(timing, {kind}) 640×480, 4 features, {name} ({} frames, mean region of interest \
             {:.0} px): render {:.0} µs/frame (fastest {:.0}), track {:.0} µs/step in the \
             regions of interest (fastest {:.0}), whole-image search of all four {whole:.0} µs \
             (fastest of 10)",
            t.frames, t.roi_pixels, t.render_us, t.render_us_min, t.track_us, t.track_us_min
        );
        assert!(t.render_us > 0.0 && t.track_us > 0.0);
    }
    // The paper's set-ups with the arm: 60 frames of a small joint motion about the fully
    // visible configuration.
    let robot = vs_robot::RobotModel::from_urdf_file(asset("robots/mico/m1n6s200.urdf")).unwrap();
    let setups = vs_vision::load_setups(asset("setups/paper_setups.toml")).unwrap();
    for (name, q0) in [
        (
            "eth_camera_pose_2",
            [6.1968, 2.0549, 3.1281, 2.8106, 4.6797, 3.8340],
        ),
        (
            "eih_board_pose_1",
            [2.6271, 2.3633, 3.0868, 1.9502, 3.9261, 1.7790],
        ),
    ] {
        let rig = setups
            .iter()
            .find(|s| s.name == name)
            .unwrap()
            .rig(robot.clone());
        let scenes: Vec<SceneState> = (0..60)
            .map(|i| {
                let ph = f64::from(i) / 60.0 * std::f64::consts::TAU;
                let q: Vec<f64> = q0
                    .iter()
                    .enumerate()
                    .map(|(j, q)| q + 0.03 * (ph + j as f64).sin())
                    .collect();
                SceneState::from_rig(&rig, &q).unwrap()
            })
            .collect();
        let mut s = RenderedSensor::from_rig(&RenderedSensorConfig::default(), &rig, 1).unwrap();
        let t = time_frames(&mut s, &scenes, 60);
        println!(
            "(timing, {kind}) {name} with the arm ({} frames, mean region of interest {:.0} px): \
             render {:.0} µs/frame (fastest {:.0}), track {:.0} µs/step (fastest {:.0})",
            t.frames, t.roi_pixels, t.render_us, t.render_us_min, t.track_us, t.track_us_min
        );
    }
    let b = vs_render::bench_trajectory(&camera, &board, 60).unwrap();
    println!(
        "(timing, {kind}) bench_trajectory (C920, 60 frames, mean region of interest {:.0} px): \
         render {:.0} µs/frame (fastest {:.0}), track {:.0} µs/step (fastest {:.0})",
        b.roi_pixels, b.render_us, b.render_us_min, b.track_us, b.track_us_min
    );
}

#[test]
fn h_ray_capsule_agrees_with_parry() {
    use parry3d_f64::math::Vector;
    use parry3d_f64::query::{PointQuery, Ray, RayCast};
    use parry3d_f64::shape::Capsule;
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let mut hits = 0;
    for _ in 0..2000 {
        let a = Vector3::new(
            rng.random_range(-0.3..0.3),
            rng.random_range(-0.3..0.3),
            rng.random_range(0.2..1.5),
        );
        let b = a + Vector3::new(
            rng.random_range(-0.3..0.3),
            rng.random_range(-0.3..0.3),
            rng.random_range(-0.3..0.3),
        );
        let r = rng.random_range(0.01..0.08);
        let d = Vector3::new(
            rng.random_range(-0.4..0.4),
            rng.random_range(-0.4..0.4),
            1.0,
        )
        .normalize();
        let cap = Capsule::new(Vector::new(a.x, a.y, a.z), Vector::new(b.x, b.y, b.z), r);
        if cap.contains_local_point(Vector::ZERO) {
            continue;
        }
        let ray = Ray::new(Vector::ZERO, Vector::new(d.x, d.y, d.z));
        let want = cap.cast_local_ray(&ray, 100.0, true);
        let got = vs_render::ray_capsule(&d, &a, &b, r).map(|x| x.0);
        match (want, got) {
            (Some(w), Some(g)) => {
                assert!((w - g).abs() < 1e-7, "parry {w}, ours {g}");
                hits += 1;
            }
            (None, None) => {}
            other => panic!("parry and ours disagree: {other:?} a {a:?} b {b:?} r {r} d {d:?}"),
        }
    }
    assert!(hits > 50, "only {hits} hits");
}

#[test]
fn i_merged_blobs_are_lost() {
    // A hand-made image: a red and a green patch touching on a white board.
    let board_c = [235.0, 235.0, 230.0];
    let colours = [[220.0, 30.0, 30.0], [30.0, 170.0, 60.0]];
    let mut img = image::RgbImage::from_pixel(64, 48, image::Rgb([235, 235, 230]));
    for v in 10..30 {
        for u in 10..20 {
            img.put_pixel(u, v, image::Rgb([220, 30, 30]));
        }
        for u in 20..30 {
            img.put_pixel(u, v, image::Rgb([30, 170, 60]));
        }
    }
    let mut t = Tracker::new(TrackerConfig::default(), &colours, board_c, 64, 48).unwrap();
    let r = t.track(&img);
    assert_eq!(
        r[0].status,
        TrackStatus::Lost(LostReason::Merged { with: 1 })
    );
    assert_eq!(
        r[1].status,
        TrackStatus::Lost(LostReason::Merged { with: 0 })
    );
    // Apart: both tracked at their centres.
    let mut img2 = image::RgbImage::from_pixel(64, 48, image::Rgb([235, 235, 230]));
    for v in 10..30 {
        for u in 10..20 {
            img2.put_pixel(u, v, image::Rgb([220, 30, 30]));
        }
        for u in 30..40 {
            img2.put_pixel(u, v, image::Rgb([30, 170, 60]));
        }
    }
    let r = t.track(&img2);
    assert!(r[0].is_tracked() && r[1].is_tracked(), "{r:?}");
    assert!((r[0].centroid.unwrap() - Point2::new(14.5, 19.5)).norm() < 1e-9);
    assert!((r[1].centroid.unwrap() - Point2::new(34.5, 19.5)).norm() < 1e-9);
    // A colour too close to the board's is refused, naming the feature.
    let e = Tracker::new(
        TrackerConfig::default(),
        &[[230.0, 230.0, 230.0]],
        board_c,
        64,
        48,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("features[0].colour"), "{e}");
}

#[test]
fn j_float_path_rounds_to_the_8_bit_image() {
    let camera = c920();
    let board = board();
    let mut r = vs_render::Renderer::new(&camera, &board, RenderConfig::default(), 0).unwrap();
    let s = frontal(Vector3::new(0.02, -0.01, 0.7));
    let f = r.render_linear(&s);
    let b = r.render(&s);
    assert_eq!((f.width(), f.height()), (camera.width, camera.height));
    let worst = f
        .as_raw()
        .iter()
        .zip(b.as_raw())
        .map(|(x, &y)| (x - f32::from(y)).abs())
        .fold(0.0f32, f32::max);
    assert!(worst <= 0.5 + 1e-4, "float and 8-bit differ by {worst}");
    // An invalid setting is refused with the field's name.
    let e = vs_render::Renderer::new(
        &camera,
        &board,
        RenderConfig {
            gain: -1.0,
            ..RenderConfig::default()
        },
        0,
    )
    .err()
    .unwrap()
    .to_string();
    assert!(e.contains("`gain`"), "{e}");
}
