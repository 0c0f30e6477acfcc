//! Spawn sink with no `rerun` on `PATH`: falls back to saving and says so.
//!
//! Its own test binary because it empties `PATH` for the whole process.

use vs_recorder::{RerunRecorder, RerunSink, SceneFrame, StaticScene};

#[test]
fn spawn_without_viewer_falls_back_to_saving_with_a_notice() {
    // A viewer already listening on the default port would be reused instead of spawned.
    if std::net::TcpStream::connect(("127.0.0.1", 9876)).is_ok() {
        eprintln!("SKIPPED: something listens on 127.0.0.1:9876, so spawn would reuse it");
        return;
    }
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos();
    let dir =
        std::env::temp_dir().join(format!("vs_recorder_spawn_{}_{nanos}", std::process::id()));
    let fallback = dir.join("fallback.rrd");

    // SAFETY: this binary has a single test and no other threads read the environment yet.
    unsafe { std::env::set_var("PATH", "") };

    let (mut rec, notice) = RerunRecorder::new(RerunSink::Spawn, "x", &fallback).unwrap();
    let notice = notice.expect("a notice about the fallback");
    eprintln!("notice: {notice}");
    assert!(notice.contains("spawn"), "{notice}");
    assert!(notice.contains(&fallback.display().to_string()), "{notice}");
    assert_eq!(rec.rrd_path(), Some(fallback.as_path()));
    rec.log_static(&StaticScene::default()).unwrap();
    rec.log_scene(&SceneFrame {
        t: 0.0,
        link_poses: Vec::new(),
        world_from_camera: nalgebra::Isometry3::identity(),
        world_from_board: nalgebra::Isometry3::identity(),
        features: Vec::new(),
    })
    .unwrap();
    rec.finish().unwrap();
    assert!(std::fs::metadata(&fallback).unwrap().len() > 0);
    std::fs::remove_dir_all(&dir).unwrap();
}
