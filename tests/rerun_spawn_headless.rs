//! `--rerun spawn` where a `rerun` is on `PATH` but cannot open a window (issue 12: on a
//! headless machine the spawned viewer exited and the run then waited for it forever): the run
//! falls back to saving the `.rrd`, says why, and does not wait.
//!
//! Its own test binary, with a single test, because it changes `PATH` and `DISPLAY` for the whole
//! process. The `rerun` here is a stand-in script that exits at once, as the real viewer does
//! without a display.

mod common;

use std::os::unix::fs::PermissionsExt as _;
use std::time::Duration;

use common::{fallback_notice, run_with_spawn};

#[test]
fn a_viewer_that_cannot_open_a_window_does_not_hang_the_run() {
    if std::net::TcpStream::connect(("127.0.0.1", 9876)).is_ok() {
        eprintln!("SKIPPED: something listens on 127.0.0.1:9876, so spawn would reuse it");
        return;
    }
    let dir = common::unique_dir("spawn_headless");
    let bin = dir.join("bin");
    std::fs::create_dir_all(&bin).unwrap();
    let fake = bin.join("rerun");
    std::fs::write(&fake, "#!/bin/sh\necho 'no display' >&2\nexit 1\n").unwrap();
    std::fs::set_permissions(&fake, std::fs::Permissions::from_mode(0o755)).unwrap();
    let path = format!("{}:/usr/bin:/bin", bin.display());

    // No display named at all: the viewer is not even started.
    // SAFETY: this binary has a single test and no other thread reads the environment.
    unsafe {
        std::env::set_var("PATH", &path);
        for k in ["DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET"] {
            std::env::remove_var(k);
        }
    }
    let fallback = dir.join("a/run.rrd");
    let (s, took) = run_with_spawn(&fallback);
    let notice = fallback_notice(&s, &fallback);
    println!("no display ({took:?}): {notice}");
    assert!(notice.contains("no display"), "{notice}");

    // A display is named but the viewer exits at once: noticed within a couple of seconds.
    // SAFETY: as above.
    unsafe { std::env::set_var("DISPLAY", ":99") };
    let fallback = dir.join("b/run.rrd");
    let (s, took) = run_with_spawn(&fallback);
    let notice = fallback_notice(&s, &fallback);
    println!("viewer exits ({took:?}): {notice}");
    assert!(notice.contains("it exited"), "{notice}");
    assert!(took < Duration::from_secs(10), "the fallback took {took:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}
