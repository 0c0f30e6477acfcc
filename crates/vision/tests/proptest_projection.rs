//! Issue 7: property tests of the pinhole camera (6) and the unified projection (20) of Table 1.
//!
//! Each property is checked against a reference written independently of the unified path:
//! camera_from_board is composed per configuration from the robot's tool pose and the two
//! mounting transforms, and the pinhole is applied to the camera-frame point.
//!
//! Default: 256 cases per property; `PROPTEST_CASES=N` runs N. Failures are not persisted to
//! files (proptest prints the minimal failing input instead). The MICO, the configuration and the
//! generators of q, rotations, poses and mountings are vs-test-support's; the camera's is here.

use std::sync::OnceLock;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector2, Vector3};
use proptest::prelude::*;
use vs_robot::CameraMounting;
use vs_test_support::{asset, config, isometry, mico, mounting_kind, q, rotation};
use vs_vision::{Board, Camera, Distortion, Mounting, NEAR_PLANE, Rig};

fn colour_board() -> &'static Board {
    static B: OnceLock<Board> = OnceLock::new();
    B.get_or_init(|| Board::from_toml_file(asset("boards/colour_board.toml")).expect("board loads"))
}

/// A physically plausible pinhole: focal lengths 100-3000 px, principal point inside the image,
/// small skew, and (half the time) a mild lens distortion.
fn camera() -> impl Strategy<Value = Camera> {
    let distortion = prop_oneof![
        Just(None),
        (
            prop::array::uniform3(-0.2..0.2f64),
            prop::array::uniform2(-0.01..0.01f64)
        )
            .prop_map(|(k, p)| Some(Distortion {
                k1: k[0],
                k2: k[1],
                k3: k[2],
                p1: p[0],
                p2: p[1],
            })),
    ];
    (
        64u32..4096,
        64u32..4096,
        100.0..3000.0f64,
        0.8..1.25f64,
        0.0..1.0f64,
        0.0..1.0f64,
        -5.0..5.0f64,
        distortion,
    )
        .prop_map(|(w, h, fx, ratio, fu, fv, skew, distortion)| Camera {
            name: "random".into(),
            width: w,
            height: h,
            fx,
            fy: fx * ratio,
            u0: fu * f64::from(w),
            v0: fv * f64::from(h),
            skew,
            distortion,
        })
}

/// The board with its features moved to random points (the rig takes them as data).
fn board_with(points: &[[f64; 3]; 4]) -> Board {
    let mut b = colour_board().clone();
    for (f, p) in b.features.iter_mut().zip(points) {
        f.position = Point3::from(*p);
    }
    b
}

fn feature_points() -> impl Strategy<Value = [[f64; 3]; 4]> {
    prop::array::uniform4(prop::array::uniform3(-0.2..0.2f64))
}

fn tool(q: &[f64]) -> Isometry3<f64> {
    let m = mico();
    let poses = m.link_poses(q).unwrap();
    poses[poses.len() - 1] * m.last_link_from_tool
}

/// camera_from_feature_frame of Table 1, composed per configuration from the tool pose alone.
fn reference_camera_from_feature(
    kind: CameraMounting,
    fixed: &Isometry3<f64>,
    q: &[f64],
) -> Isometry3<f64> {
    match kind {
        // Camera fixed in the base, features on the tool: camera ← base ← tool.
        CameraMounting::EyeToHand => fixed * tool(q),
        // Camera on the tool, features in the base: camera ← tool ← base.
        CameraMounting::EyeInHand => fixed * tool(q).inverse(),
    }
}

/// (base_from_camera, base_from_board) at q, written per configuration.
fn reference_frames(m: &Mounting, q: &[f64]) -> (Isometry3<f64>, Isometry3<f64>) {
    match m.kind {
        CameraMounting::EyeToHand => (m.fixed.inverse(), tool(q) * m.board),
        CameraMounting::EyeInHand => (tool(q) * m.fixed.inverse(), m.board),
    }
}

/// A mounting whose camera sees the board origin at camera-frame point `target` (depth > 0), so
/// that every feature within 0.35 m of it is in front: `fixed` = Translation(target − R o) R with
/// o the board origin in the mount frame.
fn mounting_looking_at(
    kind: CameraMounting,
    q: &[f64],
    cam_rot: UnitQuaternion<f64>,
    board: Isometry3<f64>,
    target: Vector3<f64>,
) -> Mounting {
    // The board origin in the frame `fixed` maps from (ETH: base, EIH: tool).
    let origin_in_feature = board.translation.vector;
    let mount_from_feature = match kind {
        CameraMounting::EyeToHand => tool(q),
        CameraMounting::EyeInHand => tool(q).inverse(),
    };
    let o = mount_from_feature.transform_point(&Point3::from(origin_in_feature));
    let fixed = Isometry3::from_parts(Translation3::from(target - cam_rot * o.coords), cam_rot);
    Mounting { kind, fixed, board }
}

fn close(a: f64, b: f64, scale: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * scale.max(1e-300)
}

proptest! {
    #![proptest_config(config())]

    /// Projecting a camera-frame point and back-projecting its pixel at its depth returns the
    /// point (ideal pinhole: Ω⁻¹ undoes Ω), to 1e-9 relative.
    #[test]
    fn back_projection_at_depth_returns_the_point(
        cam in camera(),
        n in prop::array::uniform2(-3.0..3.0f64),
        z in 1e-3..100.0f64,
    ) {
        let cam = Camera { distortion: None, ..cam };
        let p = Vector3::new(n[0] * z, n[1] * z, z);
        let (pixel, depth) = cam.project_camera_point(&p);
        prop_assert_eq!(depth, z);
        let back = cam.normalised_from_pixel(pixel) * depth;
        let p_back = Vector3::new(back.x, back.y, depth);
        prop_assert!((p_back - p).norm() <= 1e-9 * p.norm(), "{p} -> {pixel} -> {p_back}");
    }

    /// Pixels scale linearly with the focal length about the principal point: with fx, fy and
    /// the skew multiplied by s, y − (u0, v0) is multiplied by s, distortion or not, both for the
    /// camera alone and through the rig.
    #[test]
    fn pixels_scale_with_focal_length_about_the_principal_point(
        cam in camera(),
        s in 0.1..10.0f64,
        n in prop::array::uniform2(-1.5..1.5f64),
        z in 0.01..50.0f64,
        kind in mounting_kind(),
        q in q(),
        cam_rot in rotation(),
        board_pose in isometry(0.8),
        target in (prop::array::uniform2(-0.5..0.5f64), 0.5..3.0f64),
        pts in feature_points(),
    ) {
        let scaled = Camera { fx: cam.fx * s, fy: cam.fy * s, skew: cam.skew * s, ..cam.clone() };
        let pp = Vector2::new(cam.u0, cam.v0);
        let p = Vector3::new(n[0] * z, n[1] * z, z);
        let (a, _) = cam.project_camera_point(&p);
        let (b, _) = scaled.project_camera_point(&p);
        let (da, db) = (a.coords - pp, b.coords - pp);
        prop_assert!((db - da * s).norm() <= 1e-9 * (db.norm() + scaled.fx), "{da} · {s} vs {db}");

        let target = Vector3::new(target.0[0], target.0[1], target.1);
        let m = mounting_looking_at(kind, &q, cam_rot, board_pose, target);
        let board = board_with(&pts);
        let ra = Rig::new(mico().clone(), cam, board.clone(), m).project(&q).unwrap();
        let rb = Rig::new(mico().clone(), scaled.clone(), board, m).project(&q).unwrap();
        for (x, y) in ra.iter().zip(&rb) {
            prop_assert!(x.in_front && y.in_front);
            prop_assert_eq!(x.depth, y.depth);
            let (dx, dy) = (x.pixel.coords - pp, y.pixel.coords - pp);
            prop_assert!((dy - dx * s).norm() <= 1e-9 * (dy.norm() + scaled.fx), "{dx} · {s} vs {dy}");
        }
    }

    /// Projecting through the rig (20) equals transforming each feature by the camera pose,
    /// composed per configuration, and applying the pinhole: same depth and pixel to 1e-9
    /// relative; `in_front` and `in_image` follow from them.
    #[test]
    fn rig_projection_equals_transform_then_pinhole(
        kind in mounting_kind(),
        q in q(),
        cam in camera(),
        cam_rot in rotation(),
        board_pose in isometry(0.8),
        target in (prop::array::uniform2(-1.0..1.0f64), 0.5..3.0f64),
        pts in feature_points(),
    ) {
        let target = Vector3::new(target.0[0], target.0[1], target.1);
        let m = mounting_looking_at(kind, &q, cam_rot, board_pose, target);
        let board = board_with(&pts);
        let rig = Rig::new(mico().clone(), cam.clone(), board.clone(), m);
        let got = rig.project(&q).unwrap();
        prop_assert_eq!(got.len(), 4);
        let camera_from_board = reference_camera_from_feature(kind, &m.fixed, &q) * m.board;
        for (g, f) in got.iter().zip(&board.features) {
            let pc = camera_from_board.transform_point(&f.position).coords;
            // By construction every feature is at least 0.15 m in front.
            prop_assert!(pc.z > 0.1, "{pc}");
            let (pixel, depth) = cam.project_camera_point(&pc);
            prop_assert!(close(g.depth, depth, pc.norm(), 1e-9), "depth {} vs {depth}", g.depth);
            let scale = pixel.coords.norm() + cam.fx;
            prop_assert!((g.pixel - pixel).norm() <= 1e-9 * scale, "{} vs {pixel}", g.pixel);
            prop_assert!(g.in_front);
            prop_assert_eq!(g.in_image, cam.contains_pixel(&g.pixel));
        }
    }

    /// Points behind the camera, or nearer than NEAR_PLANE, are reported as not in front and not
    /// in the image, even where the mirror point −p, which projects to the same pixel, would be
    /// visible; points beyond the near plane are in front.
    #[test]
    fn points_behind_the_camera_are_not_in_front(
        kind in mounting_kind(),
        q in q(),
        cam in camera(),
        fixed in isometry(1.5),
        board_rot in rotation(),
        n in prop::array::uniform2(-0.3..0.3f64),
        depth in prop_oneof![-5.0..-1e-6f64, 1e-6..9.9e-4f64, 2e-3..5.0f64],
        pts in feature_points(),
    ) {
        let cam = Camera { distortion: None, ..cam };
        // Place feature 0 at camera-frame point pc: x_0 = camera_from_feature⁻¹ pc, and the
        // board so that board · p_0 = x_0.
        let pc = Vector3::new(n[0] * depth.abs(), n[1] * depth.abs(), depth);
        let x0 = reference_camera_from_feature(kind, &fixed, &q).inverse_transform_point(&Point3::from(pc));
        let p0 = Vector3::from(pts[0]);
        let board_pose = Isometry3::from_parts(Translation3::from(x0.coords - board_rot * p0), board_rot);
        let m = Mounting { kind, fixed, board: board_pose };
        let rig = Rig::new(mico().clone(), cam.clone(), board_with(&pts), m);
        let got = rig.project(&q).unwrap()[0];
        prop_assert!(close(got.depth, depth, 1.0 + pc.norm(), 1e-9), "{} vs {depth}", got.depth);
        if depth < NEAR_PLANE {
            prop_assert!(!got.in_front && !got.in_image, "behind at {depth}: {got:?}");
        } else {
            prop_assert!(got.in_front, "in front at {depth}: {got:?}");
            prop_assert_eq!(got.in_image, cam.contains_pixel(&got.pixel));
        }
        if depth < 0.0 {
            // The mirror point −pc is in front and projects to the same pixel: only the depth
            // tells them apart.
            let (mirror, _) = cam.project_camera_point(&(-pc));
            prop_assert!((mirror - got.pixel).norm() <= 1e-6 * (mirror.coords.norm() + cam.fx));
        }
        prop_assert_eq!(got.in_front, got.depth > NEAR_PLANE);
    }

    /// The unified model (Table 1): fixed · T(q) maps the unified features x_i to the camera
    /// frame exactly as base_from_camera⁻¹ · base_from_board composed per configuration does;
    /// M̄ [T x; 1] is Ω times that camera-frame point; T(q) is a rotation and a translation; the
    /// rig's own base_from_camera and base_from_board agree with the reference.
    #[test]
    fn unified_transform_matches_direct_composition(
        kind in mounting_kind(),
        q in q(),
        fixed in isometry(1.5),
        board_pose in isometry(0.8),
        pts in feature_points(),
    ) {
        let m = Mounting { kind, fixed, board: board_pose };
        let board = board_with(&pts);
        let cam = Camera::from_toml_file(asset("cameras/c920.toml")).unwrap();
        let rig = Rig::new(mico().clone(), cam.clone(), board.clone(), m);
        let t = rig.unified_transform(&q).unwrap();
        let rtr = t.r.transpose() * t.r - nalgebra::Matrix3::identity();
        prop_assert!(rtr.abs().max() < 1e-12 && (t.r.determinant() - 1.0).abs() < 1e-12);
        let (base_from_camera, base_from_board) = reference_frames(&m, &q);
        let camera_from_board = base_from_camera.inverse() * base_from_board;
        for (x, f) in rig.unified_features().iter().zip(&board.features) {
            let via_unified = fixed.transform_point(&Point3::from(t.apply(x)));
            let direct = camera_from_board.transform_point(&f.position);
            let scale = 1.0 + direct.coords.norm();
            prop_assert!((via_unified - direct).norm() <= 1e-9 * scale, "{via_unified} vs {direct}");
            let h = rig.projection_matrix() * t.apply(x).push(1.0);
            let omega_p = cam.intrinsics() * direct.coords;
            prop_assert!((h - omega_p).norm() <= 1e-9 * (omega_p.norm() + cam.fx * scale));
        }
        for (got, want) in [
            (rig.base_from_camera(&q).unwrap(), base_from_camera),
            (rig.base_from_board(&q).unwrap(), base_from_board),
        ] {
            let d = got.inverse() * want;
            prop_assert!(d.translation.vector.norm() < 1e-9 && d.rotation.angle() < 1e-9);
        }
    }
}
