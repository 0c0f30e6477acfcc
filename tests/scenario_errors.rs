//! The bad-scenario corpus (`tests/bad_scenarios/`): every file is `scenarios/eth_cam2.toml`
//! with one thing broken, and `expected.json` says which field the error must name and a
//! substring of the reason. Each file must be rejected, by `vs_scenario::load` (stage "load") or,
//! where it parses and validates but cannot be built, by `testbed::Models::build` (stage "build":
//! the assets, and `[controller.scheme]`, which the scheme's registered parser checks), with an
//! error that names the file and the field, and without a panic.

mod common;

use std::collections::BTreeMap;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::Path;

use serde_json::Value;
use vs_scenario::ScenarioError;

/// One corpus entry of `expected.json`.
struct Case {
    field: String,
    reason: String,
    build: bool,
}

fn corpus_dir() -> std::path::PathBuf {
    common::repo().join("tests/bad_scenarios")
}

fn cases() -> BTreeMap<String, Case> {
    let text = std::fs::read_to_string(corpus_dir().join("expected.json")).unwrap();
    let v: BTreeMap<String, Value> = serde_json::from_str(&text).unwrap();
    v.into_iter()
        .map(|(file, e)| {
            let s = |k: &str| e[k].as_str().unwrap_or_else(|| panic!("{file}: no `{k}`"));
            let stage = s("stage");
            assert!(
                stage == "load" || stage == "build",
                "{file}: stage `{stage}`"
            );
            let case = Case {
                field: s("field").to_owned(),
                reason: s("reason").to_owned(),
                build: stage == "build",
            };
            (file, case)
        })
        .collect()
}

/// What rejecting `path` looked like.
enum Outcome {
    /// `vs_scenario::load` failed.
    Load(ScenarioError),
    /// Loading succeeded, `Models::build` failed (its full context chain).
    Build(String),
    /// Both succeeded.
    Accepted,
}

fn try_scenario(path: &Path, root: &Path) -> Outcome {
    match vs_scenario::load(path, root) {
        Err(e) => Outcome::Load(e),
        Ok(loaded) => match testbed::Models::build(&loaded) {
            Err(e) => Outcome::Build(format!("{e:#}")),
            Ok(_) => Outcome::Accepted,
        },
    }
}

#[test]
fn every_bad_scenario_gives_an_error_naming_file_and_field() {
    let dir = corpus_dir();
    let root = common::repo();
    let cases = cases();
    assert!(cases.len() >= 30, "only {} cases", cases.len());
    let mut failures = Vec::new();
    for (file, case) in &cases {
        let path = dir.join(file);
        let shown = path.display().to_string();
        let outcome = match catch_unwind(AssertUnwindSafe(|| try_scenario(&path, &root))) {
            Ok(o) => o,
            Err(_) => {
                failures.push(format!("{file}: PANICKED"));
                continue;
            }
        };
        let (text, stage_ok, is_parse) = match &outcome {
            Outcome::Load(e) => (
                e.to_string(),
                !case.build,
                matches!(e, ScenarioError::Parse { .. }),
            ),
            Outcome::Build(e) => (e.clone(), case.build, false),
            Outcome::Accepted => {
                failures.push(format!("{file}: accepted, but it should be rejected"));
                continue;
            }
        };
        println!("--- {file}\n{text}\n");
        let mut problems = Vec::new();
        if !stage_ok {
            problems.push(format!(
                "rejected at the wrong stage (expected {})",
                if case.build { "build" } else { "load" }
            ));
        }
        if !text.contains(&shown) {
            problems.push(format!("does not name the file {shown}"));
        }
        // The field must be in the message itself, not just in the file's name.
        if !text.replace(&shown, "").contains(&case.field) {
            problems.push(format!("does not name the field `{}`", case.field));
        }
        if !text.contains(&case.reason) {
            problems.push(format!("does not say `{}`", case.reason));
        }
        // The TOML parser points at the offending line.
        if is_parse && !text.contains("line ") {
            problems.push("a parse error without a line number".to_owned());
        }
        if !problems.is_empty() {
            failures.push(format!("{file}: {}:\n{text}", problems.join("; ")));
        }
    }
    assert!(
        failures.is_empty(),
        "{} of {} cases wrong:\n{}",
        failures.len(),
        cases.len(),
        failures.join("\n\n")
    );
}

#[test]
fn every_corpus_file_is_listed_and_every_listed_file_exists() {
    let cases = cases();
    let mut on_disk: Vec<String> = std::fs::read_dir(corpus_dir())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".toml"))
        .collect();
    on_disk.sort();
    let listed: Vec<String> = cases.keys().cloned().collect();
    assert_eq!(
        on_disk, listed,
        "tests/bad_scenarios/*.toml vs expected.json"
    );
}

/// The corpus is derived from the reference scenario, which must itself load and build: the
/// errors above come from the one thing each file breaks.
#[test]
fn the_reference_scenario_loads_and_builds() {
    let root = common::repo();
    let path = root.join("scenarios/eth_cam2.toml");
    match catch_unwind(AssertUnwindSafe(|| try_scenario(&path, &root))) {
        Ok(Outcome::Accepted) => {}
        Ok(Outcome::Load(e)) => panic!("eth_cam2 does not load: {e}"),
        Ok(Outcome::Build(e)) => panic!("eth_cam2 does not build: {e}"),
        Err(_) => panic!("eth_cam2 panicked"),
    }
}

/// A missing scenario file names the path it tried.
#[test]
fn a_missing_scenario_file_names_the_path() {
    let root = common::repo();
    let path = root.join("tests/bad_scenarios/does_not_exist.toml");
    let err = vs_scenario::load(&path, &root).unwrap_err().to_string();
    assert!(err.contains(&path.display().to_string()), "{err}");
    let err = vs_scenario::resolve("no_such_scenario", &root)
        .unwrap_err()
        .to_string();
    assert!(err.contains("no_such_scenario"), "{err}");
}
