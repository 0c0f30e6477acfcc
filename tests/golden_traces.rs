//! Golden traces: every shipped scenario, run for its whole duration with a trace row every
//! physics step (every 10th for the 10-minute one), must give the trace recorded in `tests/data/golden_traces.json` byte for byte.
//!
//! The file holds, per scenario, the row count and a 64-bit FNV-1a hash of every block of 1000
//! rows and of the whole file, so a mismatch names the first simulated second that differs.
//! It was recorded before the run loop was refactored (issue 12) and is re-recorded only by a
//! commit that changes behaviour on purpose and says so:
//! `GOLDEN_RECORD=1 cargo test --test golden_traces -- --nocapture`.

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde_json::{Value, json};
use testbed::{Models, RunOptions, run};

const BLOCK_ROWS: usize = 1000;

fn fnv1a(bytes: &[u8], mut h: u64) -> u64 {
    for b in bytes {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;

/// (rows, whole-file hash, per-block hashes) of a trace.
type Digest = (usize, String, Vec<String>);

/// The [`Digest`] of a trace: the header is hashed into the whole file only.
fn digest(text: &[u8]) -> Digest {
    let whole = fnv1a(text, FNV_OFFSET);
    let mut lines = text.split_inclusive(|&c| c == b'\n');
    lines.next();
    let mut blocks = Vec::new();
    let mut rows = 0;
    let mut h = FNV_OFFSET;
    for line in lines {
        h = fnv1a(line, h);
        rows += 1;
        if rows % BLOCK_ROWS == 0 {
            blocks.push(format!("{h:016x}"));
            h = FNV_OFFSET;
        }
    }
    if rows % BLOCK_ROWS != 0 {
        blocks.push(format!("{h:016x}"));
    }
    (rows, format!("{whole:016x}"), blocks)
}

fn scenarios(root: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(root.join("scenarios"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        // Study files (`study = "…"`) describe many runs, not one scenario.
        .filter(|p| !std::fs::read_to_string(p).unwrap().contains("\nstudy = "))
        .collect();
    v.sort();
    v
}

/// Rows every physics step, or every 10th for the 10-minute scenario (600 000 rows of 1 kB
/// would be 0.6 GB of trace).
fn trace_every(duration: f64) -> usize {
    if duration > 100.0 { 10 } else { 1 }
}

fn trace_of(path: &Path, root: &Path, out: &Path) -> Vec<u8> {
    let loaded = vs_scenario::load(path, root).unwrap();
    let every = trace_every(loaded.scenario.duration);
    let r = run(
        Models::build(&loaded).unwrap(),
        &RunOptions {
            trace: Some(out.to_path_buf()),
            trace_every: every,
            ..RunOptions::default()
        },
    )
    .unwrap();
    assert!(
        r.summary.complete,
        "{}: {:?}",
        path.display(),
        r.summary.stopped_early
    );
    std::fs::read(out).unwrap()
}

#[test]
fn shipped_scenarios_give_the_golden_traces() {
    let root = common::repo();
    let dir = std::env::temp_dir().join(format!("ibuvs_golden_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let files = scenarios(&root);
    assert!(
        files.len() >= 7,
        "expected the shipped scenarios, found {files:?}"
    );
    // Two at a time: the machine has two cores.
    let results: Vec<(String, Digest)> = std::thread::scope(|s| {
        let chunks: Vec<Vec<PathBuf>> = files
            .chunks(files.len().div_ceil(2))
            .map(|c| c.to_vec())
            .collect();
        let handles: Vec<_> = chunks
            .into_iter()
            .map(|chunk| {
                let (root, dir) = (&root, &dir);
                s.spawn(move || {
                    chunk
                        .iter()
                        .map(|p| {
                            let name = p.file_stem().unwrap().to_string_lossy().into_owned();
                            let out = dir.join(format!("{name}.csv"));
                            let d = digest(&trace_of(p, root, &out));
                            let _ = std::fs::remove_file(&out);
                            (name, d)
                        })
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().unwrap())
            .collect()
    });
    let golden_path = root.join("tests/data/golden_traces.json");
    if std::env::var_os("GOLDEN_RECORD").is_some() {
        let mut m = BTreeMap::new();
        for (name, (rows, whole, blocks)) in &results {
            m.insert(
                name.clone(),
                json!({"rows": rows, "fnv1a64": whole, "blocks_of_1000_rows": blocks}),
            );
        }
        let text = serde_json::to_string_pretty(&json!({
            "about": "Traces of the shipped scenarios (trace row every physics step, whole duration): row count, FNV-1a-64 of the file and of every block of 1000 rows. Recorded by GOLDEN_RECORD=1 cargo test --test golden_traces.",
            "scenarios": m,
        }))
        .unwrap();
        std::fs::write(&golden_path, text + "\n").unwrap();
        println!("recorded {}", golden_path.display());
        return;
    }
    let golden: Value =
        serde_json::from_str(&std::fs::read_to_string(&golden_path).unwrap()).unwrap();
    let mut failures = Vec::new();
    for (name, (rows, whole, blocks)) in &results {
        let g = &golden["scenarios"][name];
        assert!(!g.is_null(), "{name}: no golden trace recorded");
        let g_blocks: Vec<&str> = g["blocks_of_1000_rows"]
            .as_array()
            .unwrap()
            .iter()
            .map(|b| b.as_str().unwrap())
            .collect();
        let first_diff = blocks
            .iter()
            .zip(&g_blocks)
            .position(|(a, b)| a != b)
            .map(|k| format!("rows {}..{}", k * BLOCK_ROWS, (k + 1) * BLOCK_ROWS));
        println!(
            "{name}: {rows} rows, {whole} (golden {} rows, {}){}",
            g["rows"],
            g["fnv1a64"].as_str().unwrap(),
            first_diff
                .as_ref()
                .map_or(String::new(), |d| format!(", first difference in {d}"))
        );
        if g["rows"].as_u64() != Some(*rows as u64) || g["fnv1a64"].as_str() != Some(whole) {
            failures.push(format!(
                "{name}: differs ({})",
                first_diff.unwrap_or("header or row count".into())
            ));
        }
    }
    assert!(failures.is_empty(), "traces changed: {failures:?}");
}
