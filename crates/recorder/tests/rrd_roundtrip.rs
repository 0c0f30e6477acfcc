//! A synthetic run saved to `.rrd` and read back with the Rerun Python SDK (`read_rrd.py`),
//! plus the Disabled and unreachable-Connect sinks.
//!
//! The read-back needs `pip install rerun-sdk==0.36.3` (CI installs it); without it the test
//! fails and says so. Set `VS_PYTHON` to pick the interpreter (default `python3`).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use nalgebra::{Isometry3, Point2, Point3, Translation3, UnitQuaternion, Vector2, Vector3};
use serde_json::Value;
use vs_recorder::{
    BoardGeometry, CameraGeometry, FeatureView, LinkMesh, LinkShapes, Primitive, RerunRecorder,
    RerunSink, SceneFrame, SeriesFrame, StaticScene, entity,
};

const SCENE_FRAMES: usize = 50;
const SERIES_FRAMES: usize = 200;
const LINKS: usize = 6;
const FEATURES: usize = 4;
/// Feature 3 is hidden (not visible, not measured) in these scene frames.
const HIDDEN_FRAMES: std::ops::Range<usize> = 20..30;

fn unique_dir(name: &str) -> PathBuf {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos();
    let dir =
        std::env::temp_dir().join(format!("vs_recorder_{name}_{}_{nanos}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn link_names() -> Vec<String> {
    (0..LINKS).map(|i| format!("link_{i}")).collect()
}

fn static_scene() -> StaticScene {
    let link_shapes = link_names()
        .into_iter()
        .enumerate()
        .map(|(i, name)| {
            let mut primitives = vec![Primitive::Capsule {
                a: Point3::origin(),
                b: Point3::new(0.0, 0.0, 0.2),
                radius: 0.04,
            }];
            if i == 0 {
                primitives.push(Primitive::Box {
                    half_extents: Vector3::new(0.05, 0.05, 0.02),
                    pose: Isometry3::translation(0.0, 0.0, -0.02),
                });
            }
            if i == LINKS - 1 {
                primitives.push(Primitive::Sphere {
                    center: Point3::new(0.0, 0.0, 0.2),
                    radius: 0.03,
                });
            }
            LinkShapes {
                name,
                primitives,
                meshes: Vec::new(),
            }
        })
        .collect();
    let colors = [[255, 0, 0], [0, 255, 0], [0, 0, 255], [255, 255, 0]];
    let board = BoardGeometry {
        half_extents: Vector3::new(0.08, 0.05, 0.005),
        box_pose_in_board: Isometry3::identity(),
        features: (0..FEATURES)
            .map(|i| {
                let (sx, sy) = ([-1.0, 1.0, 1.0, -1.0][i], [-1.0, -1.0, 1.0, 1.0][i]);
                (Point3::new(0.05 * sx, 0.03 * sy, 0.005), colors[i])
            })
            .collect(),
    };
    let desired_image_paths = (0..FEATURES)
        .map(|i| {
            let c = Point2::new(200.0 + 80.0 * i as f64, 240.0);
            (0..64)
                .map(|k| {
                    let a = k as f64 / 64.0 * std::f64::consts::TAU;
                    c + Vector2::new(30.0 * a.cos(), 30.0 * a.sin())
                })
                .collect()
        })
        .collect();
    StaticScene {
        link_shapes,
        board,
        camera: CameraGeometry::default(),
        desired_image_paths,
        obstacles: vec![(
            Isometry3::translation(0.4, 0.0, 0.1),
            Vector3::new(0.05, 0.2, 0.1),
        )],
    }
}

fn scene_frame(k: usize) -> SceneFrame {
    let t = k as f64 / 30.0;
    let link_poses = (0..LINKS)
        .map(|i| {
            Isometry3::from_parts(
                Translation3::new(0.0, 0.0, 0.2 * i as f64),
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.3 * t + i as f64),
            )
        })
        .collect();
    let features = (0..FEATURES)
        .map(|i| {
            let hidden = i == 3 && HIDDEN_FRAMES.contains(&k);
            let px = Point2::new(150.0 + 90.0 * i as f64 + 40.0 * t, 200.0 + 10.0 * t);
            FeatureView {
                measured_px: (!hidden).then_some(px + Vector2::new(0.3, -0.2)),
                true_px: Some(px),
                desired_px: Point2::new(200.0 + 80.0 * i as f64 + 30.0 * t.cos(), 240.0),
                visible: !hidden,
                p_in_world: Point3::new(0.6, -0.05 + 0.03 * i as f64, 0.3),
            }
        })
        .collect();
    SceneFrame {
        t,
        link_poses,
        world_from_camera: Isometry3::translation(0.0, 0.0, 1.0 + 0.01 * t),
        world_from_board: Isometry3::translation(0.6, 0.0, 0.3),
        features,
    }
}

fn series_frame(k: usize) -> SeriesFrame {
    let t = k as f64 / 100.0;
    let e: Vec<f64> = (0..FEATURES)
        .map(|i| 100.0 * (-t).exp() + i as f64)
        .collect();
    let avg = e.iter().sum::<f64>() / e.len() as f64;
    let with_estimates = k.is_multiple_of(2);
    SeriesFrame {
        t,
        feature_error_px: e,
        avg_error_px: Some(avg),
        q: [t, 2.0 * t, 0.1, 0.2, 0.3, 0.4],
        dq: [1.0, 2.0, 0.0, 0.0, 0.0, 0.0],
        tau: [0.5; 6],
        depth_true: vec![1.0; FEATURES],
        depth_estimated: if with_estimates {
            vec![1.1; FEATURES]
        } else {
            Vec::new()
        },
        theta_d_norm: with_estimates.then_some(3.0),
        theta_k_norm: with_estimates.then_some(4.0),
        theta_z_norm: with_estimates.then_some(5.0),
        lyapunov: Some(avg * avg),
        extra: vec![("residual".to_owned(), t.sin())],
    }
}

/// Runs `read_rrd.py`, failing with an install hint when the SDK is missing.
fn read_back(rrd: &Path) -> Value {
    let python = std::env::var("VS_PYTHON").unwrap_or_else(|_| "python3".to_owned());
    let probe = Command::new(&python)
        .args(["-c", "import rerun; print(rerun.__version__)"])
        .output();
    let version = match probe {
        Ok(out) if out.status.success() => String::from_utf8_lossy(&out.stdout).trim().to_owned(),
        Ok(out) => panic!(
            "the Rerun Python SDK is not importable by `{python}` ({}); the .rrd read-back \
             needs it: install it with `pip install rerun-sdk==0.36.3` (CI does), or point \
             VS_PYTHON at an interpreter that has it",
            String::from_utf8_lossy(&out.stderr).trim()
        ),
        Err(err) => panic!(
            "cannot run `{python}` ({err}); the .rrd read-back needs Python with \
             `pip install rerun-sdk==0.36.3` (CI installs it), or set VS_PYTHON"
        ),
    };
    assert_eq!(
        version, "0.36.3",
        "the Python Rerun SDK must match the Rust crate: `pip install rerun-sdk==0.36.3`"
    );
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/read_rrd.py");
    let out = Command::new(&python)
        .arg(&script)
        .arg(rrd)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "read_rrd.py failed ({}):\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("read_rrd.py printed invalid JSON")
}

/// Expected `(static_rows, temporal_rows)` per entity path; `None` temporal = "1..=SCENE_FRAMES".
fn expected_entities() -> BTreeMap<String, (u64, Option<u64>)> {
    let s = SCENE_FRAMES as u64;
    let n = SERIES_FRAMES as u64;
    let mut m = BTreeMap::new();
    let mut add = |path: &str, st: u64, tm: Option<u64>| {
        m.insert(format!("/{path}"), (st, tm));
    };
    add(entity::WORLD, 1, Some(0));
    for (i, name) in link_names().iter().enumerate() {
        let link = format!("{}/{name}", entity::ROBOT);
        add(&link, 0, Some(s));
        add(&format!("{link}/capsules"), 1, Some(0));
        if i == 0 {
            add(&format!("{link}/boxes"), 1, Some(0));
        }
        if i == LINKS - 1 {
            add(&format!("{link}/spheres"), 1, Some(0));
        }
    }
    add(entity::BOARD, 0, Some(s));
    add(entity::BOARD_BOX, 1, Some(0));
    add(entity::BOARD_FEATURES, 1, Some(0));
    add(entity::OBSTACLES, 1, Some(0));
    add(entity::CAMERA, 0, Some(s));
    add(entity::IMAGE, 1, Some(0));
    add(entity::DESIRED, 1, Some(0));
    add(entity::BORDER, 1, Some(0));
    for path in [
        entity::TARGET,
        entity::MEASURED,
        entity::TRUE_PX,
        entity::HIDDEN,
        entity::RAYS,
    ] {
        add(path, 0, Some(s));
    }
    add(entity::TRAILS, 0, None);
    for path in [
        entity::ERROR_FEATURE,
        entity::ERROR_AVG,
        entity::Q,
        entity::DQ,
        entity::TAU,
        entity::DEPTH_TRUE,
        entity::LYAPUNOV,
        "series/extra/residual",
    ] {
        add(path, 1, Some(n));
    }
    for path in [
        entity::DEPTH_EST,
        entity::THETA_D,
        entity::THETA_K,
        entity::THETA_Z,
    ] {
        add(path, 1, Some(n / 2));
    }
    m
}

#[test]
fn saved_rrd_reads_back_with_expected_entities_and_rows() {
    let dir = unique_dir("rrd");
    let rrd = dir.join("sub/run.rrd"); // The recorder creates the missing directory.
    let (mut rec, notice) = RerunRecorder::new(
        RerunSink::Save { path: rrd.clone() },
        "vs_recorder_test",
        &dir.join("fallback.rrd"),
    )
    .unwrap();
    assert!(notice.is_none());
    assert_eq!(rec.rrd_path(), Some(rrd.as_path()));
    rec.log_static(&static_scene()).unwrap();
    let mut next_scene = 0;
    for k in 0..SERIES_FRAMES {
        rec.log_series(&series_frame(k)).unwrap();
        // Scene at 30 Hz interleaved with series at 100 Hz, as in a real run.
        while next_scene < SCENE_FRAMES && next_scene as f64 / 30.0 <= k as f64 / 100.0 {
            rec.log_scene(&scene_frame(next_scene)).unwrap();
            next_scene += 1;
        }
    }
    while next_scene < SCENE_FRAMES {
        rec.log_scene(&scene_frame(next_scene)).unwrap();
        next_scene += 1;
    }
    rec.finish().unwrap();
    assert!(!dir.join("fallback.rrd").exists());

    let size = std::fs::metadata(&rrd).unwrap().len();
    let summary = read_back(&rrd);
    assert_eq!(summary["verified"], true);
    assert_eq!(summary["recordings"], 1);
    assert!(
        summary["blueprints"].as_u64().unwrap() >= 1,
        "the default blueprint must be in the file"
    );

    let entities = summary["entities"].as_object().unwrap();
    let expected = expected_entities();
    let mut report = String::new();
    for (path, e) in entities {
        report.push_str(&format!(
            "{path}: static {} temporal {}\n",
            e["static_rows"], e["temporal_rows"]
        ));
    }
    eprintln!("{} bytes, {} entities\n{report}", size, entities.len());

    for (path, &(st, tm)) in &expected {
        let e = entities
            .get(path)
            .unwrap_or_else(|| panic!("entity {path} missing; got:\n{report}"));
        assert_eq!(e["static_rows"].as_u64().unwrap(), st, "{path} static rows");
        let got = e["temporal_rows"].as_u64().unwrap();
        match tm {
            Some(tm) => assert_eq!(got, tm, "{path} temporal rows"),
            None => assert!(
                (1..=SCENE_FRAMES as u64).contains(&got),
                "{path}: {got} temporal rows"
            ),
        }
        if tm != Some(0) {
            let timelines = e["timelines"].as_array().unwrap();
            assert!(
                timelines.iter().any(|t| t == entity::SIM_TIME),
                "{path} not on sim_time: {timelines:?}"
            );
        }
    }
    for path in entities.keys() {
        assert!(
            expected.contains_key(path) || path.starts_with("/__"),
            "unexpected entity {path}"
        );
    }

    // Time range on sim_time (nanoseconds).
    let range = |path: &str| -> (i64, i64) {
        let r = &entities[&format!("/{path}")]["sim_time_ns"];
        (r[0].as_i64().unwrap(), r[1].as_i64().unwrap())
    };
    let (lo, hi) = range(entity::CAMERA);
    assert_eq!(lo, 0);
    assert!((hi - 1_633_333_333).abs() < 10, "{hi}");
    let (lo, hi) = range(entity::Q);
    assert_eq!(lo, 0);
    assert!((hi - 1_990_000_000).abs() < 10, "{hi}");

    // Line names, logged statically once.
    let names = |path: &str| entities[&format!("/{path}")]["series_names"].clone();
    assert_eq!(
        names(entity::Q),
        serde_json::json!(["q1", "q2", "q3", "q4", "q5", "q6"])
    );
    assert_eq!(
        names(entity::ERROR_FEATURE),
        serde_json::json!(["f1", "f2", "f3", "f4"])
    );
    assert_eq!(
        names(entity::DEPTH_EST),
        serde_json::json!(["z1 est", "z2 est", "z3 est", "z4 est"])
    );

    // Archetypes where they belong.
    let has = |path: &str, component: &str| {
        entities[&format!("/{path}")]["components"]
            .as_array()
            .unwrap()
            .iter()
            .any(|c| c == component)
    };
    assert!(has(entity::IMAGE, "Pinhole:image_from_camera"));
    assert!(has(entity::IMAGE, "Pinhole:image_plane_distance"));
    assert!(has(entity::DESIRED, "LineStrips2D:strips"));
    assert!(has(entity::TRAILS, "LineStrips2D:strips"));
    assert!(has(entity::RAYS, "LineStrips3D:strips"));
    assert!(has(entity::MEASURED, "Points2D:positions"));
    assert!(has(entity::HIDDEN, "Points2D:labels"));
    assert!(has(entity::CAMERA, "Transform3D:translation"));
    assert!(has("world/robot/link_0/capsules", "Capsules3D:lengths"));
    assert!(has("world/robot/link_0/boxes", "Boxes3D:half_sizes"));
    assert!(has("world/robot/link_5/spheres", "Ellipsoids3D:half_sizes"));
    assert!(has(entity::Q, "Scalars:scalars"));
    assert!(has(entity::Q, "SeriesLines:names"));

    // `VS_RECORDER_KEEP_RRD=1` keeps the file, to look at it in the viewer.
    if std::env::var_os("VS_RECORDER_KEEP_RRD").is_some() {
        eprintln!("kept {}", rrd.display());
    } else {
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

#[test]
fn disabled_sink_does_nothing_and_creates_no_file() {
    let dir = unique_dir("disabled");
    let fallback = dir.join("fallback.rrd");
    let (mut rec, notice) = RerunRecorder::new(RerunSink::Disabled, "x", &fallback).unwrap();
    assert!(notice.is_none());
    assert!(!rec.is_enabled());
    assert_eq!(rec.rrd_path(), None);
    rec.log_static(&static_scene()).unwrap();
    let scene = scene_frame(0);
    let series = series_frame(0);
    let start = std::time::Instant::now();
    for _ in 0..100_000 {
        rec.log_scene(&scene).unwrap();
        rec.log_series(&series).unwrap();
    }
    // 200k calls that each return at once: well under a second even unoptimised.
    assert!(start.elapsed().as_secs_f64() < 1.0, "{:?}", start.elapsed());
    rec.finish().unwrap();
    assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 0);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn unreachable_viewer_falls_back_to_saving() {
    let dir = unique_dir("connect");
    let fallback = dir.join("fallback.rrd");
    // A port that was free a moment ago: nothing listens there.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let url = format!("rerun+http://127.0.0.1:{port}/proxy");
    let (mut rec, notice) = RerunRecorder::new(RerunSink::Connect { url }, "x", &fallback).unwrap();
    let notice = notice.expect("a notice about the fallback");
    assert!(notice.contains(&fallback.display().to_string()), "{notice}");
    assert_eq!(rec.rrd_path(), Some(fallback.as_path()));
    rec.log_static(&static_scene()).unwrap();
    rec.log_scene(&scene_frame(0)).unwrap();
    rec.finish().unwrap();
    assert!(std::fs::metadata(&fallback).unwrap().len() > 0);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A binary STL of a tetrahedron (its four faces).
fn tetrahedron_stl() -> Vec<u8> {
    let v = [
        [0.0f32, 0.0, 0.0],
        [0.1, 0.0, 0.0],
        [0.0, 0.1, 0.0],
        [0.0, 0.0, 0.1],
    ];
    let faces = [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]];
    let mut out = vec![0u8; 80];
    out.extend_from_slice(&(faces.len() as u32).to_le_bytes());
    for f in faces {
        out.extend(std::iter::repeat_n(0u8, 12)); // normal: computed by the reader
        for i in f {
            for c in v[i] {
                out.extend_from_slice(&c.to_le_bytes());
            }
        }
        out.extend_from_slice(&[0, 0]);
    }
    out
}

#[test]
fn link_meshes_are_assets_under_their_links_beside_the_capsules() {
    let dir = unique_dir("mesh");
    let stl = dir.join("link.stl");
    std::fs::write(&stl, tetrahedron_stl()).unwrap();
    let mut scene = static_scene();
    scene.link_shapes[1].meshes.push(LinkMesh {
        path: stl.clone(),
        link_from_mesh: Isometry3::translation(0.0, 0.0, 0.05),
        scale: Vector3::repeat(1.0),
        rgba: Some([202, 209, 238, 255]),
    });
    let rrd = dir.join("mesh.rrd");
    let (mut rec, _) = RerunRecorder::new(
        RerunSink::Save { path: rrd.clone() },
        "vs_recorder_test",
        &dir.join("fallback.rrd"),
    )
    .unwrap();
    rec.log_static(&scene).unwrap();
    rec.finish().unwrap();
    let summary = read_back(&rrd);
    let entities = summary["entities"].as_object().unwrap();
    let components = |path: &str| -> Vec<String> {
        entities[&format!("/{path}")]["components"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| c.as_str().unwrap().to_owned())
            .collect()
    };
    let mesh = components("world/robot/link_1/meshes/0");
    for c in [
        "Asset3D:blob",
        "Asset3D:media_type",
        "Asset3D:albedo_factor",
        "Transform3D:translation",
    ] {
        assert!(mesh.iter().any(|m| m == c), "{c} missing: {mesh:?}");
    }
    // The capsules stay, a separate entity (hidden or shown on its own in the viewer).
    assert!(
        components("world/robot/link_1/capsules")
            .iter()
            .any(|c| c == "Capsules3D:lengths")
    );
    assert!(!entities.contains_key("/world/robot/link_0/meshes/0"));

    // A mesh file that cannot be read: an error naming it.
    let mut scene = static_scene();
    scene.link_shapes[0].meshes.push(LinkMesh {
        path: dir.join("missing.stl"),
        link_from_mesh: Isometry3::identity(),
        scale: Vector3::repeat(1.0),
        rgba: None,
    });
    let (mut rec, _) = RerunRecorder::new(
        RerunSink::Save {
            path: dir.join("missing.rrd"),
        },
        "vs_recorder_test",
        &dir.join("fallback.rrd"),
    )
    .unwrap();
    let err = rec.log_static(&scene).unwrap_err().to_string();
    assert!(err.contains("missing.stl"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}
