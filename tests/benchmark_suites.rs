//! The benchmark's suites (issue 21): the same suite file gives the same tasks byte for byte,
//! the shipped suites' tasks match their locks (a generator change that changes a task fails
//! here until the suite's version is raised and the lock re-recorded), every drawn task keeps
//! the draw rules, bad suite files name their field, and a failed task always names why.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use testbed::benchmark::{Contender, Failure, Lock, Suite, score_task};

const SUITES: [&str; 4] = ["smoke", "standard", "hard", "tune"];

fn root() -> std::path::PathBuf {
    testbed::repo_root()
}

fn texts(suite: &Suite) -> Vec<String> {
    suite
        .tasks(None)
        .unwrap()
        .iter()
        .map(|t| t.scenario_text(suite).unwrap())
        .collect()
}

#[test]
fn shipped_suites_draw_the_same_tasks_and_match_their_locks() {
    for name in SUITES {
        let suite = Suite::load(name, &root()).unwrap();
        let (a, b) = (texts(&suite), texts(&suite));
        assert_eq!(a.len(), suite.file.suite.tasks, "{name}");
        assert!(a == b, "{name}: two draws of the same suite differ");
        let tasks = suite.tasks(None).unwrap();
        let recorded = Lock::read(&suite)
            .unwrap()
            .unwrap_or_else(|| panic!("{name}: no lock; record it with --record-lock"));
        Lock::of(&suite, &tasks)
            .unwrap()
            .verify(&recorded)
            .unwrap_or_else(|e| panic!("{e:#}"));
        // Distinct tasks: the streams differ.
        let mut unique = a.clone();
        unique.sort();
        unique.dedup();
        assert_eq!(unique.len(), a.len(), "{name}: two tasks are the same");
    }
}

/// The tuning suite shares no task with the suites contenders are scored on: no fingerprint of
/// `tune`'s lock is one of `standard`'s or `hard`'s, and its seed is none of theirs (so its task
/// streams are its own), with the drawn tasks checked against the locks above.
#[test]
fn the_tuning_suite_shares_no_task_with_standard_or_hard() {
    let lock = |name: &str| {
        let suite = Suite::load(name, &root()).unwrap();
        let lock = Lock::read(&suite).unwrap().unwrap();
        (suite, lock)
    };
    let (tune, tune_lock) = lock("tune");
    assert_eq!(tune_lock.task_sha256.len(), tune.file.suite.tasks);
    for scored in ["standard", "hard"] {
        let (suite, scored_lock) = lock(scored);
        assert_ne!(
            tune.file.suite.seed, suite.file.suite.seed,
            "tune and {scored} share a seed"
        );
        let shared: Vec<&String> = tune_lock
            .task_sha256
            .iter()
            .filter(|d| scored_lock.task_sha256.contains(d))
            .collect();
        assert!(
            shared.is_empty(),
            "tune shares {} task(s) with {scored}: {shared:?}",
            shared.len()
        );
    }
}

/// A copy of the smoke suite in a temporary directory with `edit` applied to its text.
fn edited_smoke(dir: &std::path::Path, edit: impl Fn(&str) -> String) -> Suite {
    let smoke = Suite::load("smoke", &root()).unwrap();
    let path = dir.join("smoke.toml");
    std::fs::write(&path, edit(&smoke.text)).unwrap();
    std::fs::copy(Lock::path(&smoke), dir.join("smoke.lock")).unwrap();
    Suite::load(path.to_str().unwrap(), &root()).unwrap()
}

#[test]
fn a_changed_task_fails_until_the_version_is_raised_and_the_lock_rerecorded() {
    let dir = std::env::temp_dir().join(format!("ibuvs_lock_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // The same suite (a comment changed): the same tasks.
    let same = edited_smoke(&dir, |t| format!("# a comment\n{t}"));
    let lock = Lock::of(&same, &same.tasks(None).unwrap()).unwrap();
    lock.verify(&Lock::read(&same).unwrap().unwrap()).unwrap();
    // A change to a distribution changes tasks: refused at the same version ...
    let changed = edited_smoke(&dir, |t| {
        t.replace("start_spread_rad = 0.2 ", "start_spread_rad = 0.21 ")
    });
    let lock = Lock::of(&changed, &changed.tasks(None).unwrap()).unwrap();
    let err = lock
        .verify(&Lock::read(&changed).unwrap().unwrap())
        .unwrap_err()
        .to_string();
    assert!(err.contains("raise `suite.version`"), "{err}");
    let err = lock.record(&changed).unwrap_err().to_string();
    assert!(err.contains("raise `suite.version`"), "{err}");
    // ... and at a raised version it must be re-recorded, after which it verifies.
    let raised = edited_smoke(&dir, |t| {
        t.replace("start_spread_rad = 0.2 ", "start_spread_rad = 0.21 ")
            .replace("version = 1", "version = 2")
    });
    let lock = Lock::of(&raised, &raised.tasks(None).unwrap()).unwrap();
    let err = lock
        .verify(&Lock::read(&raised).unwrap().unwrap())
        .unwrap_err()
        .to_string();
    assert!(err.contains("re-record"), "{err}");
    lock.record(&raised).unwrap();
    lock.verify(&Lock::read(&raised).unwrap().unwrap()).unwrap();
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn drawn_tasks_keep_the_draw_rules() {
    let suite = Suite::load("standard", &root()).unwrap();
    let tasks = suite.tasks(Some(60)).unwrap();
    let [lo, hi] = suite.file.draw.initial_error_px;
    let mut setups = std::collections::BTreeSet::new();
    for t in &tasks {
        let f = &t.factors;
        assert!((lo..=hi).contains(&f.initial_error_px), "task {}", t.index);
        setups.insert(format!("{:?}", f.setup));
        let models = testbed::Models::build(&t.scenario).unwrap();
        let goal = &t.scenario.scenario.trajectory.center_q;
        let start = &t.scenario.scenario.robot.initial_q;
        for q in [start, goal] {
            let vis = models.scene.visibility(q).unwrap();
            assert!(vis.iter().all(|v| v.visible), "task {}: {vis:?}", t.index);
            for (j, &qj) in models.model.joints.iter().zip(q.iter()) {
                if let vs_robot::JointKind::Revolute { lower, upper } = j.kind {
                    assert!(qj > lower + 0.19 && qj < upper - 0.19, "task {}", t.index);
                }
            }
        }
        // The calibration-free rule: the controller's prior is not the truth.
        let prior = &t.scenario.scenario.controller.prior;
        if f.calibration_level > 0.0 {
            let cam = &models.rig().camera();
            assert_ne!(prior.intrinsics[0], cam.fx, "task {}", t.index);
        }
    }
    assert_eq!(setups.len(), 2, "both set-ups drawn: {setups:?}");
    assert!(tasks.iter().any(|t| t.factors.occluder));
    assert!(tasks.iter().any(|t| t.factors.payload_kg > 0.0));
}

#[test]
fn bad_suite_files_name_the_field() {
    let smoke = Suite::load("smoke", &root()).unwrap();
    let path = std::path::Path::new("benchmarks/bad.toml");
    let cases = [
        ("tasks = 20", "tasks = 0", "suite.tasks"),
        (
            "threshold_px = 5.0",
            "threshold_px = -1.0",
            "suite.threshold_px",
        ),
        (
            "level = { uniform = [0.25, 1.0] }",
            "level = { uniform = [1.0, 0.25] }",
            "calibration.level",
        ),
        (
            "base = \"eth_cam2\"",
            "base = \"eih_pose1\"",
            "setup[0].base",
        ),
        ("min_margin_px = 30.0", "min_margin = 30.0", "min_margin"),
    ];
    for (from, to, field) in cases {
        assert!(smoke.text.contains(from), "{from}");
        let text = smoke.text.replacen(from, to, 1);
        let err = Suite::parse(&text, path, &root())
            .and_then(|s| s.tasks(Some(1)).map(|_| ()))
            .unwrap_err();
        let msg = format!("{err:#}");
        assert!(msg.contains(field), "{to}: {msg}");
        assert!(msg.contains("bad.toml"), "{to}: {msg}");
    }
}

#[test]
fn a_task_scores_the_same_twice_and_a_failure_names_its_reason() {
    let suite = Suite::load("smoke", &root()).unwrap();
    let tasks = suite.tasks(Some(2)).unwrap();
    let f = Contender::load("ibuvs_f", &root()).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let key = |s: &testbed::benchmark::Scored| {
        let m = &s.metrics;
        (
            m.success,
            m.failure,
            m.convergent_time_s.map(f64::to_bits),
            m.final_error_px.to_bits(),
            m.effort.to_bits(),
        )
    };
    let a = score_task(&suite, &tasks[1], &f, None, stop.clone());
    let b = score_task(&suite, &tasks[1], &f, None, stop.clone());
    assert_eq!(key(&a), key(&b));
    assert!(a.metrics.success, "{:?}", a.metrics);
    // A controller too weak to move the arm in time: the task fails and says why.
    let dir = std::env::temp_dir().join(format!("ibuvs_weak_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let weak = dir.join("weak.toml");
    let text = std::fs::read_to_string(Contender::resolve("ibuvs_f", &root())).unwrap();
    std::fs::write(
        &weak,
        text.replace("lambda = 1.0 ", "lambda = 0.01 ")
            .replace("lambda = 1.0 }", "lambda = 0.01 }")
            .replace("k_y = 14.0 ", "k_y = 0.001 ")
            .replace("k_y = 4.0 ", "k_y = 0.001 "),
    )
    .unwrap();
    let w = Contender::load(weak.to_str().unwrap(), &root()).unwrap();
    let s = score_task(&suite, &tasks[1], &w, None, stop);
    assert!(!s.metrics.success);
    assert_eq!(
        s.metrics.failure,
        Some(Failure::DidNotConverge),
        "{:?}",
        s.metrics
    );
    assert!(s.metrics.final_error_px > suite.file.suite.threshold_px);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn an_exported_task_reruns_the_benchmarks_run() {
    let suite = Suite::load("smoke", &root()).unwrap();
    let tasks = suite.tasks(Some(3)).unwrap();
    let c = Contender::load("broyden", &root()).unwrap();
    let dir = std::env::temp_dir().join(format!("ibuvs_export_{}", std::process::id()));
    let paths = c.export(&suite, &tasks, &dir).unwrap();
    let scored = score_task(
        &suite,
        &tasks[2],
        &c,
        None,
        Arc::new(AtomicBool::new(false)),
    );
    // The file as a user runs it: loaded, compiled, run to its end.
    let models = testbed::Models::load(paths[2].to_str().unwrap(), &root()).unwrap();
    let mut sim = testbed::Simulation::new(models, testbed::SimOptions::default()).unwrap();
    sim.run_to_end().unwrap();
    let s = sim.summary();
    assert_eq!(s.controller, "IBVS-Broyden");
    assert_eq!(
        s.final_error_px.to_bits(),
        scored.metrics.final_error_px.to_bits()
    );
    assert_eq!(
        s.rms_error_px.to_bits(),
        scored.metrics.rms_error_px.to_bits()
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// A task's fingerprint leaves out what every contender replaces (the controller scheme, rate
/// and trigger: a base scenario's own controller is not the task's) and keeps the rest, the
/// drawn controller prior included.
#[test]
fn a_tasks_fingerprint_covers_the_task_not_the_base_scenarios_controller() {
    let suite = Suite::load("smoke", &root()).unwrap();
    let task = suite.tasks(Some(1)).unwrap().remove(0);
    let digest = |t: &testbed::benchmark::Task| testbed::benchmark::task_digest(&suite, t).unwrap();
    let base = digest(&task);
    let mut other_controller = task.clone();
    let ctl = &mut other_controller.scenario.scenario.controller;
    ctl.scheme
        .params
        .insert("k_y".into(), toml::Value::Float(123.0));
    ctl.scheme.kind = "broyden".into();
    ctl.rate_hz = 30.0;
    assert_eq!(digest(&other_controller), base);
    let mut other_prior = task.clone();
    other_prior
        .scenario
        .scenario
        .controller
        .prior
        .dynamics_scale += 0.01;
    assert_ne!(digest(&other_prior), base);
    let mut other_start = task;
    other_start.scenario.scenario.robot.initial_q[0] += 1e-6;
    assert_ne!(digest(&other_start), base);
}

/// The leaderboard's paired tests, on the shipped leaderboard runs (docs/benchmark): one row per
/// pair of contenders on each suite, the higher success rate first, and the discordant counts
/// equal to those counted here from the per-run CSVs, task by task.
#[test]
fn the_paired_tests_count_each_pairs_discordant_tasks() {
    use testbed::benchmark::{SuiteReport, mcnemar_exact, paired_tests_markdown};
    let dir = root().join("docs").join("benchmark");
    let mut reports: Vec<SuiteReport> = Vec::new();
    for suite in ["standard", "hard"] {
        for c in ["ibuvs_a", "ibuvs_f"] {
            let text = std::fs::read_to_string(dir.join(format!("{suite}_{c}.json"))).unwrap();
            reports.push(serde_json::from_str(&text).unwrap());
        }
    }
    let table = paired_tests_markdown(&dir, &reports);
    let rows: Vec<&str> = table.lines().skip(2).collect();
    assert_eq!(rows.len(), 2, "{table}");
    let success = |suite: &str, c: &str| -> Vec<bool> {
        std::fs::read_to_string(dir.join(format!("{suite}_{c}.csv")))
            .unwrap()
            .lines()
            .skip(1)
            .map(|l| l.split(',').nth(4).unwrap() == "true")
            .collect()
    };
    for (row, suite) in rows.iter().zip(["standard", "hard"]) {
        let (a, f) = (success(suite, "ibuvs_a"), success(suite, "ibuvs_f"));
        let rate = |v: &[bool]| v.iter().filter(|x| **x).count();
        let (hi, lo) = if rate(&f) >= rate(&a) {
            (&f, &a)
        } else {
            (&a, &f)
        };
        let only_hi = hi.iter().zip(lo).filter(|(h, l)| **h && !**l).count();
        let only_lo = hi.iter().zip(lo).filter(|(h, l)| !**h && **l).count();
        let cells: Vec<&str> = row.split('|').map(str::trim).collect();
        assert_eq!(cells[4], a.len().to_string(), "{row}");
        assert_eq!(cells[5], only_hi.to_string(), "{row}");
        assert_eq!(cells[6], only_lo.to_string(), "{row}");
        let p: f64 = cells[7].parse().unwrap();
        assert!(
            (p - mcnemar_exact(only_hi, only_lo)).abs() <= 1e-3 * p.max(1e-300),
            "{row}"
        );
    }
}
