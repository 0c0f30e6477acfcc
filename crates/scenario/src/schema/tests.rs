//! Unit tests of the schema: serde defaults and the fault table's parsing.

use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// eth_cam2 with its `enforce_position_limits` line replaced by `line`.
fn parse_with(line: &str) -> Result<crate::LoadedScenario, crate::ScenarioError> {
    let path = root().join("scenarios/eth_cam2.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let key = text
        .lines()
        .find(|l| l.starts_with("enforce_position_limits"))
        .expect("eth_cam2 sets enforce_position_limits");
    crate::parse(&text.replace(key, line), &path, &root())
}

/// eth_cam2 with `extra` appended (tables after its last one).
fn parse_appended(extra: &str) -> Result<crate::LoadedScenario, crate::ScenarioError> {
    let path = root().join("scenarios/eth_cam2.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    crate::parse(&format!("{text}\n{extra}"), &path, &root())
}

#[test]
fn faults_and_watchdog_parse_with_defaults() {
    let l = parse_appended(
        "[[faults]]\nkind = \"occlusion\"\nfeature = 2\nstart = 3.0\nend = 3.5\n\n\
         [[faults]]\nkind = \"payload\"\nstart = 4.0\nmass_kg = 0.3\noffset_m = [0.0, 0.0, 0.05]\n\n\
         [[faults]]\nkind = \"encoder_bias\"\njoint = 6\nbias_rad = 0.02\nstart = 1.0\n\n\
         [watchdog]\nenergy_margin_j = 2.0\n",
    )
    .unwrap();
    let sc = &l.scenario;
    assert_eq!(sc.faults.len(), 3);
    assert_eq!(
        sc.faults[0],
        crate::FaultSpec::Occlusion {
            feature: 2,
            start: 3.0,
            end: 3.5
        }
    );
    assert!(sc.faults[1].active(10.0) && !sc.faults[1].active(3.9));
    assert!(sc.faults[0].active(3.0) && !sc.faults[0].active(3.5));
    assert_eq!(sc.watchdog.energy_margin_j, 2.0);
    assert_eq!(sc.watchdog.check_hz, 100.0);
    assert!(parse_appended("").unwrap().scenario.faults.is_empty());
}

#[test]
fn the_documented_fault_example_parses() {
    let page = std::fs::read_to_string(root().join("docs/guides/faults.md")).unwrap();
    let section = &page[page.find("# Faults and the watchdog").unwrap()..];
    let start = section.find("```toml\n").unwrap() + "```toml\n".len();
    let block = &section[start..start + section[start..].find("```").unwrap()];
    let l = parse_appended(block).unwrap();
    let kinds: Vec<&str> = l.scenario.faults.iter().map(|f| f.kind()).collect();
    assert_eq!(
        kinds,
        [
            "occlusion",
            "camera_freeze",
            "payload",
            "torque_disturbance",
            "encoder_bias"
        ]
    );
}

#[test]
fn fault_errors_name_the_field() {
    let cases = [
        (
            "[[faults]]\nkind = \"melt\"\nstart = 1.0\n",
            "faults[0].kind",
        ),
        (
            "[[faults]]\nkind = \"camera_drop\"\nstart = 1.0\nend = 2.0\nfeature = 1\n",
            "faults[0].feature",
        ),
        (
            "[[faults]]\nkind = \"camera_drop\"\nstart = 1.0\nend = 60.0\n",
            "faults[0].end",
        ),
        (
            "[[faults]]\nkind = \"camera_drop\"\nstart = 2.0\nend = 1.0\n",
            "faults[0].end",
        ),
        (
            "[[faults]]\nkind = \"camera_freeze\"\nstart = -1.0\nend = 1.0\n",
            "faults[0].start",
        ),
        (
            "[[faults]]\nkind = \"camera_freeze\"\nstart = 1.0\nend = 2.0\n\n\
             [[faults]]\nkind = \"torque_disturbance\"\njoint = 7\ntorque_nm = 1.0\nstart = 1.0\nend = 2.0\n",
            "faults[1].joint",
        ),
        (
            "[[faults]]\nkind = \"torque_disturbance\"\njoint = 2\ntorque_nm = nan\nstart = 1.0\nend = 2.0\n",
            "faults[0].torque_nm",
        ),
        (
            "[[faults]]\nkind = \"payload\"\nstart = 1.0\nmass_kg = 0.0\noffset_m = [0.0, 0.0, 0.0]\n",
            "faults[0].mass_kg",
        ),
        (
            "[[faults]]\nkind = \"encoder_bias\"\njoint = 0\nbias_rad = 0.1\nstart = 1.0\n",
            "faults[0].joint",
        ),
        ("[watchdog]\ncheck_hz = 0.0\n", "watchdog.check_hz"),
        (
            "[watchdog]\nestimate_growth_factor = 0.5\n",
            "watchdog.estimate_growth_factor",
        ),
        ("[watchdog]\nenergy_margin = 1.0\n", "energy_margin"),
    ];
    for (extra, field) in cases {
        let err = parse_appended(extra).unwrap_err().to_string();
        println!("{field}: {err}");
        assert!(err.contains(field), "{extra}: {err}");
    }
}

#[test]
fn enforce_position_limits_defaults_to_true_and_takes_a_bool() {
    let on = parse_with("").unwrap();
    assert!(on.scenario.plant.enforce_position_limits);
    let off = parse_with("enforce_position_limits = false").unwrap();
    assert!(!off.scenario.plant.enforce_position_limits);
    let err = parse_with("enforce_position_limits = 1").unwrap_err();
    assert!(err.to_string().contains("enforce_position_limits"), "{err}");
}
