//! Issue 7: Ctrl-C during a run of the real binary. SIGINT stops the loop at the end of its
//! step; the trace gets its final name with complete rows, the summary is printed and written to
//! --summary-json with `interrupted = true`, `complete = false`, and the process exits with 130
//! (128 + SIGINT, as a shell reports a command killed by it, so that a calling script stops too).
//!
//! In this crate, not the root package, because `CARGO_BIN_EXE_testbed` (and cargo building the
//! binary for the test) only exists for the binary's own package.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

#[cfg(unix)]
#[test]
fn sigint_finishes_the_trace_and_the_summary() {
    let dir = std::env::temp_dir().join(format!("ibuvs_sigint_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let trace = dir.join("t.csv");
    let partial = dir.join("t.csv.partial");
    let summary = dir.join("s.json");
    let duration = 49.5;
    let mut child = Command::new(env!("CARGO_BIN_EXE_testbed"))
        .current_dir(repo())
        .env("IBUVS_ROOT", repo())
        .args(["--scenario", "eth_cam2", "--rerun", "none"])
        .arg("--duration")
        .arg(duration.to_string())
        .arg("--trace")
        .arg(&trace)
        .arg("--summary-json")
        .arg(&summary)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the testbed binary starts");
    // Running: the partial trace has rows (then half a second more of them).
    let start = Instant::now();
    while std::fs::metadata(&partial).map_or(true, |m| m.len() < 100_000) {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "no trace rows after 60 s"
        );
        if let Some(status) = child.try_wait().unwrap() {
            panic!("the run ended before the signal: {status}");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_millis(500));
    let sent = Command::new("kill")
        .arg("-INT")
        .arg(child.id().to_string())
        .status()
        .unwrap();
    assert!(sent.success());
    let signalled = Instant::now();
    let out = loop {
        if child.try_wait().unwrap().is_some() {
            break child.wait_with_output().unwrap();
        }
        assert!(
            signalled.elapsed() < Duration::from_secs(30),
            "still running 30 s after SIGINT"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    let stdout = String::from_utf8_lossy(&out.stdout);
    print!("{stdout}");
    eprint!("{}", String::from_utf8_lossy(&out.stderr));
    let stop_s = signalled.elapsed().as_secs_f64();
    assert_eq!(out.status.code(), Some(130), "exit status {}", out.status);
    assert!(stdout.contains("interrupted: true"), "no summary on stdout");

    // The trace: final name, every row whole and numeric.
    assert!(!partial.exists(), "the trace stayed .partial");
    let text = std::fs::read_to_string(&trace).expect("the trace has its final name");
    assert!(text.ends_with('\n'));
    let mut lines = text.lines();
    let columns = lines.next().unwrap().split(',').count();
    let mut rows = 0usize;
    let mut last_t = f64::NAN;
    for (i, line) in lines.enumerate() {
        let cells: Vec<&str> = line.split(',').collect();
        assert_eq!(cells.len(), columns, "row {i}");
        for c in cells.iter().filter(|c| !c.is_empty()) {
            c.parse::<f64>()
                .unwrap_or_else(|_| panic!("row {i}: `{c}` is not a number"));
        }
        last_t = cells[0].parse().unwrap();
        rows += 1;
    }

    // The summary JSON.
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&summary).expect("summary JSON written"))
            .unwrap();
    let simulated = s["simulated_s"].as_f64().unwrap();
    println!(
        "FIGURES sigint: exit {:?} {stop_s:.2} s after the signal; simulated {simulated:.3} s of {duration}; trace {rows} rows × {columns} columns, last t = {last_t:.3} s",
        out.status.code()
    );
    assert_eq!(s["interrupted"], true);
    assert_eq!(s["complete"], false);
    assert!(
        s["stopped_early"]
            .as_str()
            .is_some_and(|m| m.contains("user"))
    );
    assert!(simulated > 0.0 && simulated < duration);
    assert_eq!(s["trace"].as_str(), trace.to_str());
    assert_eq!(
        rows as f64,
        (simulated / 1e-3).round(),
        "one row per step run"
    );
    assert!((last_t - (simulated - 1e-3)).abs() < 1e-9);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Issue 12: `--summary-json X.json` beside `--trace X.csv` would overwrite the trace's
/// resolved-scenario sidecar X.json: refused before the run, naming both files.
#[test]
fn summary_json_over_the_trace_sidecar_is_refused() {
    let dir = std::env::temp_dir().join(format!("ibuvs_sidecar_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_testbed"))
        .current_dir(repo())
        .env("IBUVS_ROOT", repo())
        .args([
            "--scenario",
            "eth_cam2",
            "--rerun",
            "none",
            "--duration",
            "0.01",
        ])
        .arg("--trace")
        .arg(dir.join("x.csv"))
        .arg("--summary-json")
        .arg(dir.join("x.json"))
        .output()
        .expect("the testbed binary starts");
    let err = String::from_utf8_lossy(&out.stderr);
    println!("exit {:?}: {err}", out.status.code());
    assert!(!out.status.success());
    assert!(
        err.contains("--summary-json") && err.contains("x.csv") && err.contains("x.json"),
        "{err}"
    );
    assert!(!dir.join("x.json").exists() && !dir.join("x.csv").exists());
}
