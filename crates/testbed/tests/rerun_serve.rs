//! Issue 22, watching a run from a laptop: `testbed --rerun serve` hosts Rerun's gRPC server in
//! the run's process, prints the SSH tunnel and `rerun --connect` lines naming its port before
//! the run starts, and with `--serve-linger` keeps serving after the run, so that a viewer that
//! connects late still gets everything. The late viewer here is the Rerun CLI saving what it
//! receives (`rerun --connect URL --save FILE.rrd`, the pip package's, run as `python3 -m rerun`),
//! and the file is read back with `crates/recorder/tests/read_rrd.py`.
//!
//! Needs the Rerun Python SDK (`python3 -m pip install rerun-sdk==0.36.3`, as
//! `tests/rerun_output.rs`); `VS_PYTHON` picks the interpreter. In this crate, not the root
//! package, for `CARGO_BIN_EXE_testbed`.

use std::io::{BufRead as _, BufReader};
use std::net::{TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{Receiver, RecvTimeoutError, channel};
use std::time::{Duration, Instant};

use serde_json::Value;

/// Simulated seconds of the served run.
const SECONDS: f64 = 0.3;
/// Wall-clock bound on any one wait (a cold debug build of the scenario takes a few seconds).
const WAIT: Duration = Duration::from_secs(120);

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn python() -> String {
    std::env::var("VS_PYTHON").unwrap_or_else(|_| "python3".to_owned())
}

/// A port nothing listens on now (the OS's pick).
fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn listening(port: u16) -> bool {
    TcpStream::connect_timeout(&([127, 0, 0, 1], port).into(), Duration::from_millis(500)).is_ok()
}

fn testbed(args: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_testbed"));
    c.current_dir(repo())
        .env("IBUVS_ROOT", repo())
        .args(["--scenario", "eth_cam2"])
        .arg("--duration")
        .arg(SECONDS.to_string())
        .args(args);
    c
}

/// The child's stderr, line by line, on a channel (read on a thread, so a wait can time out).
fn stderr_lines(child: &mut Child) -> Receiver<String> {
    let (tx, rx) = channel();
    let err = child.stderr.take().unwrap();
    std::thread::spawn(move || {
        for line in BufReader::new(err).lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    rx
}

/// Reads lines into `seen` until one contains `needle`; panics after [`WAIT`] or at the end of
/// the stream.
fn wait_for_line(rx: &Receiver<String>, seen: &mut Vec<String>, needle: &str) {
    let start = Instant::now();
    loop {
        match rx.recv_timeout(Duration::from_millis(200)) {
            Ok(line) => {
                let found = line.contains(needle);
                seen.push(line);
                if found {
                    return;
                }
            }
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => {
                panic!(
                    "stderr ended before a line with {needle:?}:\n{}",
                    seen.join("\n")
                )
            }
        }
        assert!(
            start.elapsed() < WAIT,
            "no line with {needle:?} after {WAIT:?}:\n{}",
            seen.join("\n")
        );
    }
}

/// Waits for `child` to exit, killing it after `limit`.
fn wait_exit(child: &mut Child, limit: Duration, what: &str) -> std::process::ExitStatus {
    let start = Instant::now();
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return status;
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            panic!("{what} still running after {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn read_back(rrd: &Path) -> Value {
    let script = repo().join("crates/recorder/tests/read_rrd.py");
    let out = Command::new(python())
        .arg(&script)
        .arg(rrd)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {}: {e}", python()));
    assert!(
        out.status.success(),
        "{} failed ({}); it needs `python3 -m pip install rerun-sdk==0.36.3`:\n{}",
        script.display(),
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("read_rrd.py printed invalid JSON")
}

#[cfg(unix)]
#[test]
fn a_served_run_prints_the_commands_and_a_late_viewer_gets_the_whole_run() {
    let dir = std::env::temp_dir().join(format!("ibuvs_rerun_serve_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let port = free_port();
    let p = port.to_string();
    let mut run = testbed(&[
        "--rerun",
        "serve",
        "--serve-port",
        &p,
        "--serve-linger",
        "120",
    ])
    .stdout(Stdio::piped())
    .stderr(Stdio::piped())
    .spawn()
    .expect("the testbed binary starts");
    let lines = stderr_lines(&mut run);
    let mut seen = Vec::new();

    // Before the run: where it is served and the guide's two commands, naming the port.
    wait_for_line(&lines, &mut seen, "rerun --connect");
    let banner = seen.len();
    let ssh = format!("  ssh -L {port}:localhost:{port} user@server");
    let connect = format!("  rerun --connect rerun+http://127.0.0.1:{port}/proxy");
    assert!(
        seen.contains(&ssh) && seen.last() == Some(&connect),
        "expected the lines\n{ssh}\n{connect}\nin:\n{}",
        seen.join("\n")
    );
    assert!(
        seen.iter().any(|l| l.contains(&format!(
            "serving the recording over gRPC on 0.0.0.0:{port}"
        )) && l.contains("1GiB")),
        "{}",
        seen.join("\n")
    );

    // After the run: it lingers, and the port listens.
    wait_for_line(&lines, &mut seen, "the run is over");
    assert!(seen.len() > banner, "the commands came after the run");
    assert!(
        seen.last().unwrap().ends_with(&connect[2..]),
        "{}",
        seen.last().unwrap()
    );
    assert!(
        listening(port),
        "nothing listens on {port} during the linger"
    );
    assert!(
        run.try_wait().unwrap().is_none(),
        "the run exited instead of lingering"
    );

    // A viewer that connects only now: the Rerun CLI saving what it receives (its own server on
    // a port of its own, not Rerun's default). It stops when the served stream ends.
    let rrd = dir.join("late.rrd");
    let mut viewer = Command::new(python())
        .args(["-m", "rerun", "--port"])
        .arg(free_port().to_string())
        .arg("--connect")
        .arg(format!("rerun+http://127.0.0.1:{port}/proxy"))
        .arg("--save")
        .arg(&rrd)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot run `{} -m rerun`: {e}", python()));
    // The whole run is a few hundred kB: give the client a moment to receive it.
    let start = Instant::now();
    let mut last = (0, Instant::now());
    loop {
        let len = std::fs::metadata(&rrd).map_or(0, |m| m.len());
        if len != last.0 {
            last = (len, Instant::now());
        } else if len > 0 && last.1.elapsed() > Duration::from_secs(2) {
            break;
        }
        assert!(start.elapsed() < WAIT, "the late viewer received nothing");
        if let Some(status) = viewer.try_wait().unwrap() {
            let mut err = String::new();
            std::io::Read::read_to_string(&mut viewer.stderr.take().unwrap(), &mut err).unwrap();
            panic!("the late viewer exited early ({status}):\n{err}");
        }
        std::thread::sleep(Duration::from_millis(100));
    }

    // Ctrl-C ends the linger: the run exits with its own status (0), the server with it, and
    // the viewer sees the stream end and finishes its file.
    let sent = Command::new("kill")
        .arg("-INT")
        .arg(run.id().to_string())
        .status()
        .unwrap();
    assert!(sent.success());
    let status = wait_exit(&mut run, Duration::from_secs(20), "the served run");
    assert_eq!(status.code(), Some(0), "exit status {status}");
    assert!(
        !listening(port),
        "the port still listens after the run exited"
    );
    let status = wait_exit(&mut viewer, Duration::from_secs(30), "the late viewer");
    assert!(status.success(), "the late viewer: {status}");

    let summary = read_back(&rrd);
    assert_eq!(summary["verified"], true);
    assert_eq!(summary["recordings"], 1);
    assert!(summary["blueprints"].as_u64().unwrap() >= 1, "no blueprint");
    let entities = summary["entities"].as_object().unwrap();
    let rows = |path: &str, kind: &str| {
        entities
            .get(&format!("/{path}"))
            .map_or(0, |e| e[kind].as_i64().unwrap())
    };
    println!(
        "late viewer: {} bytes, {} entities",
        summary["bytes"],
        entities.len()
    );
    // From the start: the static scene, and every series row of the 0.3 s (100 Hz, t = 0 to
    // 0.29) and scene row (30 Hz).
    use vs_recorder::entity;
    for path in [entity::BOARD_BOX, entity::IMAGE, entity::DESIRED] {
        assert!(rows(path, "static_rows") >= 1, "/{path}: no static data");
    }
    let series = rows(entity::ERROR_AVG, "temporal_rows");
    assert!(
        (series - 30).abs() <= 2,
        "{series} rows of {}",
        entity::ERROR_AVG
    );
    let scene = rows(entity::CAMERA, "temporal_rows");
    assert!((scene - 9).abs() <= 2, "{scene} rows of {}", entity::CAMERA);
    let first = entities[&format!("/{}", entity::ERROR_AVG)]["sim_time_ns"][0].as_i64();
    assert_eq!(
        first,
        Some(0),
        "the late viewer missed the start of the run"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn without_linger_the_run_exits_and_the_port_is_free_again() {
    let port = free_port();
    let out = testbed(&["--rerun", "serve", "--serve-port", &port.to_string()])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{}:\n{err}", out.status);
    assert!(
        err.contains(&format!(
            "rerun --connect rerun+http://127.0.0.1:{port}/proxy"
        )),
        "{err}"
    );
    assert!(!err.contains("the run is over"), "{err}");
    assert!(!listening(port), "{port} still listens");
}

#[test]
fn a_port_in_use_fails_before_the_run_and_names_it() {
    let busy = TcpListener::bind("0.0.0.0:0").unwrap();
    let port = busy.local_addr().unwrap().port();
    let out = testbed(&["--rerun", "serve", "--serve-port", &port.to_string()])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(!out.status.success(), "{err}");
    assert!(
        err.contains(&format!(
            "cannot serve the Rerun recording on 0.0.0.0:{port}"
        )) && err.contains("--serve-port"),
        "{err}"
    );
    assert!(
        !stdout.contains("complete"),
        "a summary was printed:\n{stdout}"
    );
    drop(busy);
}

#[test]
fn linger_needs_serve_and_a_sane_number() {
    for (args, needle) in [
        (
            &["--rerun", "none", "--serve-linger", "5"][..],
            "only with --rerun serve",
        ),
        (&["--rerun", "serve", "--serve-linger", "-1"][..], "≥ 0"),
        (&["--rerun", "serve", "--serve-linger", "NaN"][..], "≥ 0"),
    ] {
        let out = testbed(args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {err}");
    }
}
