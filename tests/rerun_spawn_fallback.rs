//! `--rerun spawn` with no `rerun` on `PATH`: a testbed run falls back to saving the `.rrd` at
//! its fallback path and says so (on stderr and in the summary's notes).
//!
//! Its own test binary, with a single test, because it empties `PATH` for the whole process.

mod common;

use testbed::RunOptions;
use vs_recorder::RerunSink;

#[test]
fn spawn_without_a_viewer_on_path_saves_the_rrd_and_says_so() {
    // A viewer already listening on the default port would be reused instead of spawned.
    if std::net::TcpStream::connect(("127.0.0.1", 9876)).is_ok() {
        eprintln!("SKIPPED: something listens on 127.0.0.1:9876, so spawn would reuse it");
        return;
    }
    let root = common::repo();
    let world = testbed::load_world("eth_cam2", &root).expect("eth_cam2 builds");
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos();
    let dir = std::env::temp_dir().join(format!(
        "ibuvs_spawn_fallback_{}_{nanos}",
        std::process::id()
    ));
    let fallback = dir.join("out/run.rrd");

    // SAFETY: this binary has a single test and no other thread reads the environment.
    unsafe { std::env::set_var("PATH", "") };

    let options = RunOptions {
        rerun: RerunSink::Spawn,
        rerun_fallback: fallback.clone(),
        duration: Some(0.2),
        ..RunOptions::default()
    };
    let result = testbed::run(world, &options).expect("the run completes despite no viewer");
    let s = &result.summary;
    assert_eq!(s.stopped_early, None);
    let shown = fallback.display().to_string();
    let notice = s
        .notes
        .iter()
        .find(|n| n.contains(&shown))
        .unwrap_or_else(|| panic!("no note names the fallback {shown}: {:?}", s.notes));
    println!("notice: {notice}");
    assert!(notice.contains("spawn"), "{notice}");
    assert_eq!(s.rrd.as_deref(), Some(shown.as_str()));
    assert!(std::fs::metadata(&fallback).unwrap().len() > 0);
    std::fs::remove_dir_all(&dir).unwrap();
}
