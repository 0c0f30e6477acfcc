//! Issue 2: every file of the bad-URDF corpus gives a clear error naming the file; none panics.

mod common;

use std::collections::BTreeMap;

use vs_robot::RobotModel;

#[test]
fn every_bad_urdf_gives_a_clear_error() {
    let dir = common::repo().join("tests/data/bad_urdf");
    let expected: BTreeMap<String, String> =
        serde_json::from_str(&std::fs::read_to_string(dir.join("expected.json")).unwrap()).unwrap();
    assert!(expected.len() >= 10);
    for (file, needle) in &expected {
        let path = dir.join(file);
        let result = std::panic::catch_unwind(|| RobotModel::from_urdf_file(&path));
        let err = match result {
            Ok(Ok(_)) => panic!("{file}: loaded, but it should be rejected ({needle})"),
            Ok(Err(e)) => e.to_string(),
            Err(_) => panic!("{file}: the loader panicked"),
        };
        println!("{file}: {err}");
        assert!(
            err.contains(file.as_str()),
            "{file}: the error does not name the file: {err}"
        );
        assert!(
            err.contains(needle.as_str()),
            "{file}: expected `{needle}` in: {err}"
        );
    }
}

#[test]
fn a_missing_file_names_the_path() {
    let err = RobotModel::from_urdf_file("/nonexistent/robot.urdf")
        .unwrap_err()
        .to_string();
    assert!(err.contains("/nonexistent/robot.urdf"), "{err}");
}
