//! Occlusion: robot links, the board seen from behind, obstacles, features behind the camera
//! or outside the image. Each case checked against an independent geometric computation.

mod common;

use common::*;
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use vs_robot::CollisionShape;
use vs_vision::{
    BoxObstacle, CameraSensor, FrontNormal, Mounting, Occluder, OcclusionScene, Rig, SearchOptions,
    SensorConfig, Setup, VisibilityStatus, find_visible_configuration,
};

fn found_q(scene: &OcclusionScene) -> Vec<f64> {
    find_visible_configuration(scene, &SearchOptions::default(), 1)
        .unwrap()
        .expect("a fully visible configuration")
        .q
}

fn setup(name: &str) -> Setup {
    paper_setups().into_iter().find(|s| s.name == name).unwrap()
}

/// Distance from point p to segment [a, b].
fn point_segment(p: &Point3<f64>, a: &Point3<f64>, b: &Point3<f64>) -> f64 {
    let ab = b - a;
    let t = ((p - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0);
    (p - (a + ab * t)).norm()
}

/// Smallest distance between the sight segment [c, f] and the axis of link `link`'s capsule,
/// sampled at 0.1 mm along the segment; with the capsule's radius. Independent of parry.
fn sight_to_capsule(
    rig: &Rig,
    q: &[f64],
    link: usize,
    c: &Point3<f64>,
    f: &Point3<f64>,
) -> (f64, f64) {
    let pose = rig.robot().link_poses(q).unwrap()[link];
    let CollisionShape::Capsule { a, b, radius } = rig.robot().links[link].collision[0] else {
        panic!("MICO links are capsules");
    };
    let (a, b) = (pose.transform_point(&a), pose.transform_point(&b));
    let n = ((f - c).norm() / 1e-4) as usize;
    let d = (0..=n)
        .map(|i| point_segment(&(c + (f - c) * (i as f64 / n as f64)), &a, &b))
        .fold(f64::INFINITY, f64::min);
    (d, radius)
}

#[test]
fn a_link_between_camera_and_feature_hides_it_and_moving_its_joint_reveals_it() {
    let robot = mico();
    let mut cases = 0;
    for name in ["eth_camera_pose_1", "eih_board_pose_1"] {
        let scene = setup(name).scene(robot.clone());
        let rig = scene.rig();
        let q0 = found_q(&scene);
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let noise = Normal::new(0.0, 0.6).unwrap();
        'search: for _ in 0..50_000 {
            let q: Vec<f64> = q0.iter().map(|v| v + noise.sample(&mut rng)).collect();
            let vis = scene.visibility(&q).unwrap();
            for (k, v) in vis.iter().enumerate() {
                let VisibilityStatus::Occluded(Occluder::Link(link)) = v.status else {
                    continue;
                };
                if link == 0 {
                    continue;
                }
                let c = Point3::from(rig.base_from_camera(&q).unwrap().translation.vector);
                let f = rig.features_in_base(&q).unwrap()[k];
                let (d, r) = sight_to_capsule(rig, &q, link, &c, &f);
                assert!(
                    d < r + 1e-4,
                    "{name}: parry says link {link} hides feature {k}, but the sight line passes {d:.4} m from its axis (radius {r})"
                );
                // Move the joint that carries that link until the feature is seen again.
                let joint = link - 1;
                for step in 1..=150 {
                    for sign in [1.0, -1.0] {
                        let mut q2 = q.clone();
                        q2[joint] += sign * 0.01 * step as f64;
                        let v2 = scene.visibility(&q2).unwrap()[k];
                        if v2.visible {
                            let c2 =
                                Point3::from(rig.base_from_camera(&q2).unwrap().translation.vector);
                            let f2 = rig.features_in_base(&q2).unwrap()[k];
                            for l in 1..robot.links.len() {
                                let (d2, r2) = sight_to_capsule(rig, &q2, l, &c2, &f2);
                                assert!(
                                    d2 > r2 - 1e-4,
                                    "{name}: visible but the sight line crosses link {l}"
                                );
                            }
                            println!(
                                "{name}: feature {k} hidden by link {link} ({}) at q = {:?}, sight line {:.4} m from its axis \
                                 (radius {r}); visible after moving joint {} by {:+.2} rad",
                                scene.occluder_name(Occluder::Link(link)),
                                q.iter()
                                    .map(|v| (v * 1e3).round() / 1e3)
                                    .collect::<Vec<_>>(),
                                d,
                                joint + 1,
                                sign * 0.01 * step as f64
                            );
                            cases += 1;
                            break 'search;
                        }
                    }
                }
            }
        }
    }
    assert_eq!(
        cases, 2,
        "found a link-occlusion case in {cases} of 2 set-ups"
    );
}

#[test]
fn a_board_seen_from_behind_hides_its_features() {
    let robot = mico();
    for name in [
        "eih_board_pose_1",
        "eih_board_pose_3",
        "eth_camera_pose_1",
        "eth_camera_pose_2",
    ] {
        let s = setup(name);
        let scene = s.scene(robot.clone());
        let q = found_q(&scene);
        assert!(scene.visibility(&q).unwrap().iter().all(|v| v.visible));
        // Same geometry, printed on the other side: the camera now looks at the back.
        let mut back = s.board.clone();
        back.body.front = match back.body.front {
            FrontNormal::MinusY => FrontNormal::PlusY,
            FrontNormal::PlusY => FrontNormal::MinusY,
        };
        let flipped = OcclusionScene::new(
            Rig::new(robot.clone(), s.camera.clone(), back, s.mounting),
            vec![],
        );
        let vis = flipped.visibility(&q).unwrap();
        for v in &vis {
            assert!(
                v.projection.in_image,
                "{name}: projection itself is unchanged"
            );
            assert_eq!(
                v.status,
                VisibilityStatus::Occluded(Occluder::Board),
                "{name}"
            );
        }
        // The board turned about its vertical axis (x ↦ 0.15 − x, y ↦ −y): its back faces the
        // camera; features still project into the image.
        let turn = Isometry3::from_parts(
            Translation3::new(0.15, 0.0, 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI),
        );
        let m = Mounting {
            board: s.mounting.board * turn,
            ..s.mounting
        };
        let turned = OcclusionScene::new(
            Rig::new(robot.clone(), s.camera.clone(), s.board.clone(), m),
            vec![],
        );
        let vis = turned.visibility(&q).unwrap();
        let hidden = vis
            .iter()
            .filter(|v| v.status == VisibilityStatus::Occluded(Occluder::Board))
            .count();
        let in_image = vis.iter().filter(|v| v.projection.in_image).count();
        println!(
            "{name}: board turned round: {in_image} of 4 project into the image, {hidden} hidden by the board"
        );
        assert!(in_image >= 1);
        assert!(
            vis.iter().all(|v| !v.visible),
            "{name}: a feature on the back face was seen"
        );
        assert_eq!(
            hidden, in_image,
            "{name}: every feature in the image is hidden by the board itself"
        );
    }
}

#[test]
fn a_static_obstacle_hides_and_a_collider_around_the_camera_is_ignored() {
    let robot = mico();
    for name in ["eih_board_pose_2", "eth_camera_pose_2"] {
        let s = setup(name);
        let scene = s.scene(robot.clone());
        let q = found_q(&scene);
        let rig = scene.rig();
        let c = rig.base_from_camera(&q).unwrap().translation.vector;
        let board_centre = rig
            .features_in_base(&q)
            .unwrap()
            .iter()
            .fold(Vector3::zeros(), |a, p| a + p.coords)
            / 4.0;
        let mid = 0.5 * (c + board_centre);
        let wall = BoxObstacle {
            name: "wall".into(),
            base_from_box: Isometry3::translation(mid.x, mid.y, mid.z),
            half_extents: Vector3::new(0.12, 0.12, 0.12),
        };
        let blocked = OcclusionScene::new(rig.clone(), vec![wall]);
        for v in blocked.visibility(&q).unwrap() {
            assert_eq!(
                v.status,
                VisibilityStatus::Occluded(Occluder::Obstacle(0)),
                "{name}"
            );
        }
        let shell = BoxObstacle {
            name: "camera housing".into(),
            base_from_box: Isometry3::translation(c.x, c.y, c.z),
            half_extents: Vector3::new(0.03, 0.03, 0.03),
        };
        let housed = OcclusionScene::new(rig.clone(), vec![shell]);
        assert_eq!(
            housed.colliders_containing_camera(&q).unwrap(),
            vec![Occluder::Obstacle(0)]
        );
        assert!(
            housed.visibility(&q).unwrap().iter().all(|v| v.visible),
            "{name}: the housing hid a feature"
        );
    }
}

#[test]
fn features_behind_the_camera_or_outside_the_image_are_not_visible_and_get_no_pixel() {
    let robot = mico();
    let s = setup("eih_board_pose_1");
    let scene = s.scene(robot.clone());
    let q = found_q(&scene);
    let rig = scene.rig();
    let turn = |axis: nalgebra::Unit<Vector3<f64>>, angle: f64| {
        let m = Mounting {
            fixed: Isometry3::from_parts(
                Translation3::identity(),
                UnitQuaternion::from_axis_angle(&axis, angle),
            ) * rig.mounting().fixed,
            ..*rig.mounting()
        };
        OcclusionScene::new(
            Rig::new(robot.clone(), s.camera.clone(), s.board.clone(), m),
            vec![],
        )
    };
    let mut sensor = CameraSensor::new(SensorConfig::default(), 5).unwrap();
    // Camera turned half round about its x axis: every feature behind it.
    let behind = turn(Vector3::x_axis(), std::f64::consts::PI);
    let vis = behind.visibility(&q).unwrap();
    for v in &vis {
        assert!(v.projection.depth < 0.0 && !v.projection.in_front && !v.projection.in_image);
        assert_eq!(v.status, VisibilityStatus::BehindCamera);
    }
    sensor.capture(0.0, &s.camera, &vis);
    let frame = sensor.poll(0.0).unwrap();
    assert!(
        frame.pixels.iter().all(Option::is_none),
        "behind the camera but got {:?}",
        frame.pixels
    );
    // Camera panned 0.8 rad about its y axis: in front, but beyond the image's side.
    let aside = turn(Vector3::y_axis(), 0.8);
    let vis = aside.visibility(&q).unwrap();
    for v in &vis {
        assert!(v.projection.in_front && !v.projection.in_image);
        assert!(!s.camera.contains_pixel(&v.projection.pixel));
        assert_eq!(v.status, VisibilityStatus::OutsideImage);
    }
    sensor.capture(1.0 / 30.0, &s.camera, &vis);
    let frame = sensor.poll(1.0 / 30.0).unwrap();
    assert!(
        frame.pixels.iter().all(Option::is_none),
        "outside the image but got {:?}",
        frame.pixels
    );
    println!(
        "behind: depths {:?}; aside: pixels {:?}",
        behind
            .visibility(&q)
            .unwrap()
            .iter()
            .map(|v| (v.projection.depth * 1e3).round() / 1e3)
            .collect::<Vec<_>>(),
        vis.iter()
            .map(|v| [v.projection.pixel.x.round(), v.projection.pixel.y.round()])
            .collect::<Vec<_>>()
    );
}
