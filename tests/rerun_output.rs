//! The reference scenario (eth_cam2) run for a few seconds with `RerunSink::Save`, and the `.rrd`
//! read back with the Rerun Python SDK (`crates/recorder/tests/read_rrd.py`): the file verifies, the 3D scene,
//! the image plane and the time series are there, at the scenario's `[recording]` rates.
//!
//! The read-back needs `python3 -m pip install rerun-sdk==0.36.3` (CI installs it); without it
//! the test fails and says so. Set `VS_PYTHON` to pick the interpreter (default `python3`).

mod common;

use std::path::Path;
use std::process::Command;

use serde_json::Value;
use testbed::RunOptions;
use vs_recorder::{RerunSink, entity};

/// Simulated seconds of the test run.
const SECONDS: f64 = 3.0;
/// Duration of the full reference run the file size is extrapolated to (s).
const FULL_RUN_S: f64 = 49.5;
/// Row counts may differ from rate × duration by this much (the t = 0 row, rounding of the
/// logging period to whole physics steps).
const ROW_TOLERANCE: i64 = 2;

/// Runs `crates/recorder/tests/read_rrd.py`, failing with the install command when the SDK is missing.
fn read_back(rrd: &Path) -> Value {
    let python = std::env::var("VS_PYTHON").unwrap_or_else(|_| "python3".to_owned());
    let install = "python3 -m pip install rerun-sdk==0.36.3";
    let probe = Command::new(&python)
        .args(["-c", "import rerun; print(rerun.__version__)"])
        .output();
    let version = match probe {
        Ok(out) if out.status.success() => String::from_utf8_lossy(&out.stdout).trim().to_owned(),
        Ok(out) => panic!(
            "the Rerun Python SDK is not importable by `{python}` ({}); reading the .rrd back \
             needs it: install it with `{install}` (CI does), or point VS_PYTHON at an \
             interpreter that has it",
            String::from_utf8_lossy(&out.stderr).trim()
        ),
        Err(err) => panic!(
            "cannot run `{python}` ({err}); reading the .rrd back needs Python with the Rerun \
             SDK: `{install}` (CI installs it), or set VS_PYTHON"
        ),
    };
    assert_eq!(
        version, "0.36.3",
        "the Python Rerun SDK must match the Rust crate: `{install}`"
    );
    let script = common::repo().join("crates/recorder/tests/read_rrd.py");
    let out = Command::new(&python)
        .arg(&script)
        .arg(rrd)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{} failed ({}):\n{}",
        script.display(),
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("read_rrd.py printed invalid JSON")
}

#[test]
fn eth_cam2_rrd_has_the_scene_image_plane_and_series_at_the_recording_rates() {
    let root = common::repo();
    let world = testbed::load_models("eth_cam2", &root).expect("eth_cam2 builds");
    let recording = world.recording.clone();
    let links: Vec<String> = world.model.links.iter().map(|l| l.name.clone()).collect();
    assert!(!links.is_empty());

    let dir = common::unique_dir("rerun_output");
    let rrd = dir.join("eth_cam2.rrd");
    let fallback = dir.join("fallback.rrd");
    let options = RunOptions {
        rerun: RerunSink::Save { path: rrd.clone() },
        rerun_fallback: fallback.clone(),
        duration: Some(SECONDS),
        ..RunOptions::default()
    };
    let result = testbed::run(world, &options).expect("the run completes");
    let s = &result.summary;
    assert_eq!(s.stopped_early, None, "the run stopped early");
    assert!((s.simulated_s - SECONDS).abs() < 1e-9, "{}", s.simulated_s);
    assert_eq!(s.rrd.as_deref(), Some(rrd.to_str().unwrap()));
    assert!(!fallback.exists(), "saved to the fallback instead");

    let bytes = std::fs::metadata(&rrd).unwrap().len();
    let summary = read_back(&rrd);
    assert_eq!(summary["verified"], true);
    assert_eq!(summary["recordings"], 1);
    assert!(summary["blueprints"].as_u64().unwrap() >= 1, "no blueprint");
    let entities = summary["entities"].as_object().unwrap();

    let rows = |path: &str| -> Option<i64> {
        entities
            .get(&format!("/{path}"))
            .map(|e| e["temporal_rows"].as_i64().unwrap())
    };
    let mut table = String::new();
    for (path, e) in entities {
        table += &format!(
            "  {path}: static {} temporal {}\n",
            e["static_rows"], e["temporal_rows"]
        );
    }
    let per_s = bytes as f64 / SECONDS;
    println!(
        "{}: {bytes} bytes for {SECONDS} s simulated ({:.1} kB/s of simulated time) -> about \
         {:.1} MB for a {FULL_RUN_S} s run (linear extrapolation); scene {} Hz, series {} Hz; \
         {} entities; verify: {}\n{table}",
        rrd.display(),
        per_s / 1e3,
        per_s * FULL_RUN_S / 1e6,
        recording.scene_hz,
        recording.series_hz,
        entities.len(),
        summary["verify_output"].as_str().unwrap_or(""),
    );

    let scene_rows = (SECONDS * recording.scene_hz).round() as i64;
    let series_rows = (SECONDS * recording.series_hz).round() as i64;
    let mut scene: Vec<String> = links
        .iter()
        .map(|l| format!("{}/{l}", entity::ROBOT))
        .collect();
    scene.extend(
        [
            entity::BOARD,
            entity::CAMERA,
            entity::RAYS,
            entity::TARGET,
            entity::MEASURED,
            entity::TRUE_PX,
        ]
        .map(String::from),
    );
    let series = [
        entity::ERROR_FEATURE,
        entity::ERROR_AVG,
        entity::Q,
        entity::DQ,
        entity::TAU,
        entity::DEPTH_TRUE,
    ];
    let mut problems = Vec::new();
    let mut check = |path: &str, expected: i64| match rows(path) {
        None => problems.push(format!("/{path} missing")),
        Some(got) if (got - expected).abs() > ROW_TOLERANCE => problems.push(format!(
            "/{path}: {got} rows, expected {expected} ± {ROW_TOLERANCE}"
        )),
        Some(_) => {}
    };
    for path in &scene {
        check(path, scene_rows);
    }
    for path in series {
        check(path, series_rows);
    }
    // Static parts of the scene: link shapes, board, image plane (pinhole, border, desired paths).
    for path in [
        entity::BOARD_BOX,
        entity::BOARD_FEATURES,
        entity::IMAGE,
        entity::BORDER,
        entity::DESIRED,
    ] {
        match entities.get(&format!("/{path}")) {
            Some(e) if e["static_rows"].as_i64().unwrap() >= 1 => {}
            _ => problems.push(format!("/{path}: no static data")),
        }
    }
    for link in &links {
        let prefix = format!("/{}/{link}/", entity::ROBOT);
        if !entities
            .iter()
            .any(|(p, e)| p.starts_with(&prefix) && e["static_rows"].as_i64().unwrap_or(0) >= 1)
        {
            problems.push(format!("no static shape under {prefix}"));
        }
    }
    // Everything under world/ and series/ is on the simulation timeline and inside the run.
    let last_ns = (SECONDS * 1e9) as i64;
    for (path, e) in entities {
        if e["temporal_rows"].as_i64().unwrap() == 0 {
            continue;
        }
        if !e["timelines"]
            .as_array()
            .unwrap()
            .iter()
            .any(|t| t == entity::SIM_TIME)
        {
            problems.push(format!("{path} is not on {}", entity::SIM_TIME));
        } else if let Some(r) = e["sim_time_ns"].as_array() {
            let (lo, hi) = (r[0].as_i64().unwrap(), r[1].as_i64().unwrap());
            if lo < 0 || hi >= last_ns {
                problems.push(format!("{path}: sim_time {lo}..{hi} ns outside the run"));
            }
        }
    }
    assert!(
        problems.is_empty(),
        "{}\nentities:\n{table}",
        problems.join("\n")
    );
    // A full run stays a file one can open: far below the ~19 MB a minute of logging every
    // 1 kHz step (NOTES §8) times the number of entities.
    assert!(
        per_s * FULL_RUN_S < 200e6,
        "{:.0} MB extrapolated for {FULL_RUN_S} s",
        per_s * FULL_RUN_S / 1e6
    );

    if std::env::var_os("IBUVS_KEEP_RRD").is_some() {
        println!("kept {}", rrd.display());
    } else {
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
