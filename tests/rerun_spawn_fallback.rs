//! `--rerun spawn` with no `rerun` on `PATH`: a testbed run falls back to saving the `.rrd` at
//! its fallback path and says so (on stderr and in the summary's notes).
//!
//! Its own test binary, with a single test, because it empties `PATH` for the whole process.

mod common;

#[test]
fn spawn_without_a_viewer_on_path_saves_the_rrd_and_says_so() {
    // A viewer already listening on the default port would be reused instead of spawned.
    if std::net::TcpStream::connect(("127.0.0.1", 9876)).is_ok() {
        eprintln!("SKIPPED: something listens on 127.0.0.1:9876, so spawn would reuse it");
        return;
    }
    let dir = common::unique_dir("spawn_fallback");
    let fallback = dir.join("out/run.rrd");

    // SAFETY: this binary has a single test and no other thread reads the environment.
    unsafe { std::env::set_var("PATH", "") };

    let (s, _) = common::run_with_spawn(&fallback);
    let notice = common::fallback_notice(&s, &fallback);
    println!("notice: {notice}");
    assert!(notice.contains("spawn"), "{notice}");
    std::fs::remove_dir_all(&dir).unwrap();
}
