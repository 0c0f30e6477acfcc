//! Issue 12: a standard URDF parser reads the MICO's URDF whole.
//!
//! The parser is urdfdom, the reference URDF implementation of ROS (used by robot_state_publisher,
//! MoveIt, RViz and Pinocchio), through its command-line tools from the Debian package
//! `liburdfdom-tools`: `check_urdf` (parses the file and prints the link tree) and
//! `urdf_to_graphviz` (writes the link/joint graph). `scripts/test.sh` installs the package
//! (`apt-get install liburdfdom-tools`); without it these tests fail and say so. Set
//! `VS_URDFDOM_BIN` to the folder holding the tools to use another build.
//!
//! urdfdom reports some errors, such as an unknown `<capsule>` geometry, on stderr and still
//! exits 0 (it drops that link's collisions), so the tests require an empty error log as well as
//! success, and check that urdfdom does report a capsule (so that "no error" means something).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use vs_robot::RobotModel;

fn urdf() -> PathBuf {
    PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../assets/robots/mico/m1n6s200.urdf"
    ))
}

/// Links and joints of the file, base to tool (each joint's parent is the link before it).
const LINKS: [&str; 8] = [
    "link_base",
    "link_1",
    "link_2",
    "link_3",
    "link_4",
    "link_5",
    "link_6",
    "end_effector",
];
const JOINTS: [&str; 7] = [
    "joint_1",
    "joint_2",
    "joint_3",
    "joint_4",
    "joint_5",
    "joint_6",
    "end_effector_joint",
];

fn tool(name: &str) -> PathBuf {
    match std::env::var_os("VS_URDFDOM_BIN") {
        Some(dir) => Path::new(&dir).join(name),
        None => PathBuf::from(name),
    }
}

fn run(name: &str, args: &[&Path], cwd: &Path) -> Output {
    Command::new(tool(name))
        .args(args)
        .current_dir(cwd)
        .output()
        .unwrap_or_else(|e| {
            panic!(
                "cannot run urdfdom's `{name}` ({e}): install it with `apt-get install \
                 liburdfdom-tools` (scripts/test.sh does), or set VS_URDFDOM_BIN to the folder \
                 holding it"
            )
        })
}

/// urdfdom's error log lines (console_bridge prints `Error:` on stderr).
fn errors(out: &Output) -> Vec<String> {
    let all = format!(
        "{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    all.lines()
        .filter(|l| l.trim_start().starts_with("Error"))
        .map(str::to_owned)
        .collect()
}

fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("vs-robot-urdfdom-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The file has exactly these links and joints, and vs-robot reads the same chain.
#[test]
fn the_expected_links_and_joints_are_those_of_the_file_and_the_model() {
    let text = std::fs::read_to_string(urdf()).unwrap();
    assert_eq!(text.matches("<link name=").count(), LINKS.len());
    assert_eq!(text.matches("<joint name=").count(), JOINTS.len());
    for l in LINKS {
        assert!(text.contains(&format!("<link name=\"{l}\"")), "{l}");
    }
    for j in JOINTS {
        assert!(text.contains(&format!("<joint name=\"{j}\"")), "{j}");
    }
    let m = RobotModel::from_urdf_file(urdf()).unwrap();
    let links: Vec<&str> = m.links.iter().map(|l| l.name.as_str()).collect();
    assert_eq!(links, LINKS[..7]);
    assert_eq!(m.tool_name, LINKS[7]);
    let joints: Vec<&str> = m.joints.iter().map(|j| j.name.as_str()).collect();
    assert_eq!(joints, JOINTS[..6], "the moving joints (the last is fixed)");
}

/// `check_urdf` parses the file without any error and prints the whole chain: every link, each
/// the only child of the one before it, from the root `link_base` to `end_effector`.
#[test]
fn urdfdom_check_urdf_reads_the_mico_urdf_without_error() {
    let out = run("check_urdf", &[&urdf()], &std::env::temp_dir());
    let stdout = String::from_utf8_lossy(&out.stdout);
    println!("{stdout}{}", String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "check_urdf failed: {:?}", out.status);
    assert_eq!(errors(&out), Vec::<String>::new(), "urdfdom logged errors");
    assert!(stdout.contains("robot name is: m1n6s200"), "{stdout}");
    assert!(stdout.contains("Successfully Parsed XML"), "{stdout}");
    assert!(
        stdout.contains("root Link: link_base has 1 child(ren)"),
        "{stdout}"
    );
    // The tree: `child(1):  <name>`, each one level deeper than the last.
    let tree: Vec<(usize, &str)> = stdout
        .lines()
        .filter_map(|l| {
            let indent = l.len() - l.trim_start().len();
            l.trim_start()
                .strip_prefix("child(1):")
                .map(|n| (indent, n.trim()))
        })
        .collect();
    let names: Vec<&str> = tree.iter().map(|(_, n)| *n).collect();
    assert_eq!(names, LINKS[1..], "{stdout}");
    assert!(
        tree.windows(2).all(|w| w[1].0 > w[0].0),
        "each link a child of the one before: {tree:?}"
    );
}

/// `urdf_to_graphviz` lists every joint, each between its parent and child link.
#[test]
fn urdfdom_graph_has_every_joint_between_its_links() {
    let dir = temp_dir("graph");
    let prefix = dir.join("mico");
    let out = run("urdf_to_graphviz", &[&urdf(), &prefix], &dir);
    // It then calls graphviz's `dot` for a PDF, absent or not: only the .gv file matters.
    assert!(out.status.success(), "urdf_to_graphviz failed: {out:?}");
    assert_eq!(errors(&out), Vec::<String>::new(), "urdfdom logged errors");
    let gv = std::fs::read_to_string(dir.join("mico.gv")).expect("mico.gv written");
    let _ = std::fs::remove_dir_all(&dir);
    println!("{gv}");
    for l in LINKS {
        assert!(gv.contains(&format!("\"{l}\" [label=\"{l}\"]")), "link {l}");
    }
    let edges: Vec<(&str, &str)> = gv
        .lines()
        .filter_map(|l| {
            let (from, rest) = l.split_once(" -> ")?;
            let to = rest.split('"').nth(1)?;
            Some((from.trim().trim_matches('"'), to))
        })
        .collect();
    let mut want = Vec::new();
    for (i, j) in JOINTS.iter().enumerate() {
        want.push((LINKS[i], *j));
        want.push((*j, LINKS[i + 1]));
    }
    assert_eq!(edges, want);
}

/// The check above is not vacuous: urdfdom reports a `<capsule>` collision (the geometry the
/// file used to have) as an error, although it exits 0.
#[test]
fn urdfdom_reports_a_capsule_as_an_error() {
    let text = std::fs::read_to_string(urdf()).unwrap();
    let first = "<cylinder radius=\"0.04\" length=\"0.15675\"/>";
    assert!(text.contains(first));
    let dir = temp_dir("capsule");
    let bad = dir.join("capsule.urdf");
    std::fs::write(
        &bad,
        text.replacen(first, "<capsule radius=\"0.04\" length=\"0.15675\"/>", 1),
    )
    .unwrap();
    let out = run("check_urdf", &[&bad], &dir);
    let _ = std::fs::remove_dir_all(&dir);
    let errs = errors(&out);
    println!("{errs:#?}");
    assert!(
        errs.iter()
            .any(|e| e.contains("Unknown geometry type 'capsule'")),
        "{out:?}"
    );
}
