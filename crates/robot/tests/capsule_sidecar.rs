//! Issue 12: the MICO's URDF is standard (no `<capsule>`), its exact capsules live in
//! `assets/robots/mico/m1n6s200.capsules.toml`, and the model loaded from the URDF file has the
//! same capsules, float for float, as when the URDF held them.
//!
//! - The sidecar capsules are today's: the end points a, b and radii recorded (with `{:?}`, which
//!   round-trips) from the URDF as it was before the change, compared bit for bit.
//! - The URDF's standard shapes (a cylinder and two spheres per link) are those capsules.
//! - Without a sidecar the URDF's shapes are used, and `from_urdf_str` (which reads none) agrees.
//! - A bad sidecar is an error naming the file, the field and the reason, never a panic.

use std::path::PathBuf;

use nalgebra::Point3;
use vs_robot::{CollisionShape, RobotModel, RobotModelError};

fn urdf() -> PathBuf {
    PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../assets/robots/mico/m1n6s200.urdf"
    ))
}

/// The capsules of the MICO as the simulation used them before the URDF was made standard:
/// printed from `RobotModel::from_urdf_str` of the URDF with `<capsule>` elements (commit
/// b5fb48a's assets/robots/mico/m1n6s200.urdf). Link, a, b, radius.
#[allow(clippy::type_complexity)]
const TODAY: [(&str, [f64; 3], [f64; 3], f64); 7] = [
    ("link_base", [0.0, 0.0, 0.0], [0.0, 0.0, 0.15675], 0.04),
    (
        "link_1",
        [0.0, 0.0008, -0.118755],
        [0.0, 0.0008, 5.0000000000050004e-6],
        0.04,
    ),
    (
        "link_2",
        [0.0, 0.0, -2.7755575615628914e-17],
        [0.0, -0.29, 2.7755575615628914e-17],
        0.035,
    ),
    (
        "link_3",
        [0.0, 4.213488098009366e-8, 3.124074969464846e-7],
        [0.0, 0.12309995786511901, -0.008600312407496946],
        0.03,
    ),
    (
        "link_4",
        [0.0, -3.469446951953614e-18, -1.0792978622428673e-6],
        [0.0, -0.037029999999999993, -0.06413892070213775],
        0.03,
    ),
    (
        "link_5",
        [0.0, -3.469446951953614e-18, -1.0792978622428673e-6],
        [0.0, -0.037029999999999993, -0.06413892070213775],
        0.03,
    ),
    ("link_6", [0.0, 0.0, -0.1], [0.0, 0.0, 0.0], 0.03),
];

fn bits(p: &Point3<f64>) -> [u64; 3] {
    [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()]
}

#[test]
fn the_sidecar_capsules_are_todays_capsules_bit_for_bit() {
    let m = RobotModel::from_urdf_file(urdf()).expect("MICO loads");
    assert!(
        RobotModel::capsule_sidecar_path(urdf()).is_file(),
        "the sidecar is beside the URDF"
    );
    assert_eq!(m.links.len(), TODAY.len());
    for (link, (name, a, b, radius)) in m.links.iter().zip(TODAY) {
        assert_eq!(link.name, name);
        let want = CollisionShape::Capsule {
            a: Point3::from(a),
            b: Point3::from(b),
            radius,
        };
        println!("{name}: {:?}", link.collision);
        let [got] = link.collision.as_slice() else {
            panic!("{name}: one capsule expected, got {:?}", link.collision);
        };
        let CollisionShape::Capsule {
            a: ga,
            b: gb,
            radius: gr,
        } = *got
        else {
            panic!("{name}: a capsule expected, got {got:?}");
        };
        // Bit for bit (0.0 and −0.0 told apart), not only ==.
        assert_eq!(
            bits(&ga),
            bits(&Point3::from(a)),
            "{name}: a {ga} vs {want:?}"
        );
        assert_eq!(
            bits(&gb),
            bits(&Point3::from(b)),
            "{name}: b {gb} vs {want:?}"
        );
        assert_eq!(gr.to_bits(), radius.to_bits(), "{name}: radius");
    }
    assert!(m.skipped_collision_meshes.is_empty());
}

/// A standard URDF cannot hold a capsule; its exact equivalent is a cylinder (same origin, the
/// segment as its length) and a sphere at each end. The URDF read without its sidecar has that
/// for every link, matching the capsules: cylinder ends and radius to 1e-15, sphere centres to
/// the 1 nm they are written to.
#[test]
fn the_urdf_shapes_are_the_capsules_standard_equivalent() {
    let text = std::fs::read_to_string(urdf()).unwrap();
    assert!(!text.contains("<capsule"), "the URDF is standard");
    let standard = RobotModel::from_urdf_str(&text, "m1n6s200.urdf").unwrap();
    for (link, (name, a, b, radius)) in standard.links.iter().zip(TODAY) {
        let (a, b) = (Point3::from(a), Point3::from(b));
        let [cyl, end_a, end_b] = link.collision.as_slice() else {
            panic!(
                "{name}: cylinder and two spheres expected: {:?}",
                link.collision
            );
        };
        let CollisionShape::Cylinder {
            link_from_shape,
            half_height,
            radius: rc,
        } = *cyl
        else {
            panic!("{name}: {cyl:?}");
        };
        assert_eq!(rc, radius, "{name}: cylinder radius");
        let ca = link_from_shape.transform_point(&Point3::new(0.0, 0.0, -half_height));
        let cb = link_from_shape.transform_point(&Point3::new(0.0, 0.0, half_height));
        assert!(
            (ca - a).norm() < 1e-15 && (cb - b).norm() < 1e-15,
            "{name}: {ca} {cb}"
        );
        for (ball, end) in [(end_a, a), (end_b, b)] {
            let CollisionShape::Ball { center, radius: rb } = *ball else {
                panic!("{name}: {ball:?}");
            };
            assert_eq!(rb, radius, "{name}: sphere radius");
            assert!(
                (center - end).norm() <= 1e-9,
                "{name}: sphere at {center}, end {end}"
            );
        }
    }
}

/// A temporary folder holding a copy of the MICO URDF as `robot.urdf` and, if given, a sidecar.
struct Dir(PathBuf);

impl Dir {
    fn new(tag: &str, sidecar: Option<&str>) -> Self {
        let dir =
            std::env::temp_dir().join(format!("vs-robot-sidecar-{}-{tag}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::copy(urdf(), dir.join("robot.urdf")).unwrap();
        if let Some(s) = sidecar {
            std::fs::write(dir.join("robot.capsules.toml"), s).unwrap();
        }
        Dir(dir)
    }
    fn urdf(&self) -> PathBuf {
        self.0.join("robot.urdf")
    }
}

impl Drop for Dir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

#[test]
fn without_a_sidecar_the_urdf_shapes_are_used() {
    let d = Dir::new("none", None);
    assert_eq!(
        RobotModel::capsule_sidecar_path(d.urdf()),
        d.0.join("robot.capsules.toml")
    );
    let from_file = RobotModel::from_urdf_file(d.urdf()).unwrap();
    let text = std::fs::read_to_string(d.urdf()).unwrap();
    let from_text = RobotModel::from_urdf_str(&text, "robot.urdf").unwrap();
    for (f, t) in from_file.links.iter().zip(&from_text.links) {
        assert_eq!(f.collision, t.collision, "{}", f.name);
        assert_eq!(f.collision.len(), 3, "{}: cylinder and two spheres", f.name);
    }
    // The sidecar changes the collision shapes only.
    let with = RobotModel::from_urdf_file(urdf()).unwrap();
    assert_eq!(with.joints.len(), from_file.joints.len());
    for (a, b) in with.joints.iter().zip(&from_file.joints) {
        assert_eq!(a.parent_from_joint, b.parent_from_joint);
        assert_eq!((a.axis, a.kind), (b.axis, b.kind));
    }
    for (a, b) in with.links.iter().zip(&from_file.links) {
        assert_eq!(a.inertial, b.inertial);
    }
    assert_eq!(with.last_link_from_tool, from_file.last_link_from_tool);
}

#[test]
fn a_sidecar_replaces_only_the_links_it_names() {
    let d = Dir::new(
        "partial",
        Some(
            "[[capsule]]\nlink = \"link_2\"\nxyz = [0, -0.145, 0]\nrpy = [1.5707963267948966, 0, 0]\nlength = 0.29\nradius = 0.035\n\
             [[capsule]]\nlink = \"link_2\"\nxyz = [0.0, 0.0, 0.0]\nrpy = [0.0, 0.0, 0.0]\nlength = 0.01\nradius = 0.01\n",
        ),
    );
    let m = RobotModel::from_urdf_file(d.urdf()).unwrap();
    for l in &m.links {
        let n = if l.name == "link_2" { 2 } else { 3 };
        assert_eq!(l.collision.len(), n, "{}: {:?}", l.name, l.collision);
    }
    // Integers are accepted as numbers, and give the same capsule as the MICO's own sidecar.
    let (_, a, b, r) = TODAY[2];
    assert_eq!(
        m.links[2].collision[0],
        CollisionShape::Capsule {
            a: Point3::from(a),
            b: Point3::from(b),
            radius: r
        }
    );
}

fn sidecar_error(tag: &str, sidecar: &str) -> (PathBuf, String) {
    let d = Dir::new(tag, Some(sidecar));
    let path = d.0.join("robot.capsules.toml");
    let urdf = d.urdf();
    let result = std::panic::catch_unwind(|| RobotModel::from_urdf_file(&urdf));
    match result {
        Err(_) => panic!("{tag}: the loader panicked"),
        Ok(Ok(_)) => panic!("{tag}: loaded, but the sidecar is bad:\n{sidecar}"),
        Ok(Err(e)) => {
            assert!(
                matches!(e, RobotModelError::Sidecar { .. }),
                "{tag}: not a sidecar error: {e:?}"
            );
            (path, e.to_string())
        }
    }
}

const GOOD: &str = "[[capsule]]\nlink = \"link_6\"\nxyz = [0.0, 0.0, -0.05]\nrpy = [0.0, 0.0, 0.0]\nlength = 0.1\nradius = 0.03\n";

#[test]
fn sidecar_errors_name_the_file_the_field_and_the_reason() {
    // (tag, sidecar text, field, part of the reason)
    let cases: Vec<(&str, String, &str, &str)> = vec![
        (
            "syntax",
            "[[capsule]\n".into(),
            "(syntax)",
            "not valid TOML",
        ),
        ("empty", String::new(), "capsule", "no [[capsule]] table"),
        (
            "unknown_top",
            format!("extra = 1\n{GOOD}"),
            "extra",
            "unknown key",
        ),
        (
            "not_array",
            "capsule = 3\n".into(),
            "capsule",
            "array of tables",
        ),
        (
            "unknown_key",
            GOOD.replace("radius", "radius = 0.03\nradiu"),
            "capsule[0].radiu",
            "unknown key",
        ),
        (
            "missing",
            GOOD.replace("radius = 0.03\n", ""),
            "capsule[0].radius",
            "missing",
        ),
        (
            "negative",
            GOOD.replace("radius = 0.03", "radius = -0.03"),
            "capsule[0].radius",
            "positive",
        ),
        (
            "zero_length",
            GOOD.replace("length = 0.1", "length = 0.0"),
            "capsule[0].length",
            "positive",
        ),
        (
            "subnormal",
            GOOD.replace("length = 0.1", "length = 1e-310"),
            "capsule[0].length",
            "positive",
        ),
        (
            "nan",
            GOOD.replace("xyz = [0.0, 0.0, -0.05]", "xyz = [0.0, nan, -0.05]"),
            "capsule[0].xyz",
            "not a finite number",
        ),
        (
            "huge",
            GOOD.replace("rpy = [0.0, 0.0, 0.0]", "rpy = [0.0, 1e300, 0.0]"),
            "capsule[0].rpy",
            "out of range",
        ),
        (
            "two_numbers",
            GOOD.replace("xyz = [0.0, 0.0, -0.05]", "xyz = [0.0, 0.0]"),
            "capsule[0].xyz",
            "3 numbers",
        ),
        (
            "string_number",
            GOOD.replace("radius = 0.03", "radius = \"0.03\""),
            "capsule[0].radius",
            "must be a number",
        ),
        (
            "unknown_link",
            format!("{GOOD}{}", GOOD.replace("link_6", "link_7")),
            "capsule[1].link",
            "no link `link_7`",
        ),
        (
            "link_not_string",
            GOOD.replace("\"link_6\"", "6"),
            "capsule[0].link",
            "must be a string",
        ),
    ];
    for (tag, text, field, reason) in &cases {
        let (path, msg) = sidecar_error(tag, text);
        println!("{tag}: {msg}");
        assert!(
            msg.contains(&path.display().to_string()),
            "{tag}: no file in: {msg}"
        );
        assert!(
            msg.contains(&format!("field `{field}`")),
            "{tag}: no field `{field}` in: {msg}"
        );
        assert!(msg.contains(reason), "{tag}: no `{reason}` in: {msg}");
    }
}

#[test]
fn an_unreadable_sidecar_is_an_error_not_a_silent_fallback() {
    let d = Dir::new("dir", None);
    let sidecar = d.0.join("robot.capsules.toml");
    std::fs::create_dir(&sidecar).unwrap();
    let e = RobotModel::from_urdf_file(d.urdf())
        .unwrap_err()
        .to_string();
    println!("{e}");
    assert!(
        e.contains(&sidecar.display().to_string()) && e.contains("cannot read"),
        "{e}"
    );
}
