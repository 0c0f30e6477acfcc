//! Issue 14: the rendered camera in the closed loop (`sensor.kind = "rendered"`,
//! `scenarios/rendered/*.toml`): eth_cam2 and eih_pose1 converge on the tracker's centroids with
//! their figures beside the analytic sensor's; the trace gains the tracked and exact centroids
//! (the analytic trace does not); same seed, same bytes, and a fork continues identically; bad
//! sensor settings name the file, field and reason. Figures are printed
//! (`cargo test --test rendered_sensor -- --nocapture`).

mod common;

use std::path::{Path, PathBuf};

use testbed::rendered::vs_render;
use testbed::sim::{SimOptions, Simulation};
use testbed::{RunOptions, Summary, load_models, run};

/// Simulated seconds of each closed-loop run (eth_cam2 and eih_pose1 converge in under 3 s;
/// the 20 s of `tests/scenarios_converge.rs`).
const SECONDS: f64 = 20.0;

fn summary(name: &str, seconds: f64) -> Summary {
    let root = common::repo();
    let world = load_models(name, &root).unwrap();
    run(
        world,
        &RunOptions {
            duration: Some(seconds),
            lyapunov: false,
            keep_samples: false,
            ..RunOptions::default()
        },
    )
    .unwrap()
    .summary
}

fn figures(s: &Summary) -> String {
    format!(
        "convergent {:>6} s, final {:.3} px, RMS {:.3} px, RMS last 10 s {:.3} px, features lost {}, {:.1}× real time",
        s.convergent_time_s
            .map_or("never".into(), |t| format!("{t:.3}")),
        s.final_error_px,
        s.rms_error_px,
        s.rms_error_last_10s_px,
        s.features_lost,
        s.real_time_factor
    )
}

fn converges_like_the_analytic_sensor(base: &str) {
    let analytic = summary(base, SECONDS);
    let rendered = summary(&format!("rendered/{base}"), SECONDS);
    println!("{base}, {SECONDS} s (dev profile):");
    println!("  analytic: {}", figures(&analytic));
    println!("  rendered: {}", figures(&rendered));
    assert!(
        rendered.complete,
        "{base} rendered: {:?}",
        rendered.stopped_early
    );
    let t = rendered
        .convergent_time_s
        .unwrap_or_else(|| panic!("{base} rendered: never below 10 px"));
    let t0 = analytic.convergent_time_s.unwrap();
    assert!(
        t < t0 + 1.0,
        "{base}: rendered converged at {t} s, analytic at {t0} s"
    );
    // Tracking the moving circle: the rendered sensor's measurement error (the perspective
    // bias of the centroid, 0.1-0.3 px here, and the image noise) adds to the analytic error.
    assert!(
        rendered.rms_error_last_10s_px < analytic.rms_error_last_10s_px + 1.0,
        "{base}: RMS over the last 10 s {} px (analytic {} px)",
        rendered.rms_error_last_10s_px,
        analytic.rms_error_last_10s_px
    );
    assert!(
        rendered.final_error_px < 5.0,
        "{base}: final {}",
        rendered.final_error_px
    );
    assert!(rendered.frames >= (SECONDS * 30.0) as u64 - 1);
}

#[test]
fn eth_cam2_converges_with_the_rendered_sensor() {
    converges_like_the_analytic_sensor("eth_cam2");
}

#[test]
fn eih_pose1_converges_with_the_rendered_sensor() {
    converges_like_the_analytic_sensor("eih_pose1");
}

fn trace(name: &str, seconds: f64, dir: &Path, file: &str) -> String {
    let out = dir.join(file);
    let world = load_models(name, &common::repo()).unwrap();
    let r = run(
        world,
        &RunOptions {
            trace: Some(out.clone()),
            trace_every: 10,
            duration: Some(seconds),
            lyapunov: false,
            ..RunOptions::default()
        },
    )
    .unwrap();
    assert!(r.summary.complete, "{:?}", r.summary.stopped_early);
    std::fs::read_to_string(&out).unwrap()
}

fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ibuvs_rendered_{tag}_{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn the_trace_has_the_tracked_centroid_only_when_rendered() {
    let dir = temp_dir("trace");
    let rendered = trace("rendered/eth_cam2", 1.0, &dir, "r.csv");
    let analytic = trace("eth_cam2", 0.1, &dir, "a.csv");
    let a_header = analytic.lines().next().unwrap();
    assert!(!a_header.contains("_track") && !a_header.contains("_ref"));
    let mut lines = rendered.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |n: &str| header.iter().position(|h| *h == n).unwrap();
    assert_eq!(
        &header[..a_header.split(',').count()],
        a_header.split(',').collect::<Vec<_>>()
    );
    let (mut n, mut worst_ref, mut worst_meas) = (0, 0.0f64, 0.0f64);
    for line in lines {
        let v: Vec<&str> = line.split(',').collect();
        let num = |n: &str| v[col(n)].parse::<f64>().ok();
        for i in 1..=4 {
            let (Some(ut), Some(vt)) = (num(&format!("u{i}_track")), num(&format!("v{i}_track")))
            else {
                continue;
            };
            let (ur, vr) = (
                num(&format!("u{i}_ref")).unwrap(),
                num(&format!("v{i}_ref")).unwrap(),
            );
            worst_ref = worst_ref.max(((ut - ur).powi(2) + (vt - vr).powi(2)).sqrt());
            // No latency, no analytic noise: the delivered pixel is the tracked one.
            if let (Some(u), Some(vv)) = (num(&format!("u{i}")), num(&format!("v{i}"))) {
                worst_meas = worst_meas.max(((u - ut).powi(2) + (vv - vt).powi(2)).sqrt());
            }
            n += 1;
        }
    }
    println!(
        "rendered eth_cam2, first second: {n} tracked centroids, worst |tracked − exact square centroid| {worst_ref:.3} px (blur 0.5 px, read and shot noise on), worst |delivered − tracked| {worst_meas:.2e} px"
    );
    assert!(n > 300, "only {n} tracked centroids");
    assert!(
        worst_ref < 0.5,
        "tracked centroid {worst_ref} px from the exact one"
    );
    assert_eq!(worst_meas, 0.0);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn same_seed_same_bytes_and_a_fork_continues_identically() {
    let dir = temp_dir("seed");
    let a = trace("rendered/eih_pose1", 0.5, &dir, "a.csv");
    let b = trace("rendered/eih_pose1", 0.5, &dir, "b.csv");
    assert_eq!(a, b, "same seed, different traces");
    let _ = std::fs::remove_dir_all(&dir);

    // Fork at 0.2 s: the clone's renderer noise stream and tracks continue as the original's.
    let root = common::repo();
    let mut sim = Simulation::new(
        load_models("rendered/eih_pose1", &root).unwrap(),
        SimOptions {
            duration: Some(0.6),
            ..SimOptions::default()
        },
    )
    .unwrap();
    sim.run_until(0.2).unwrap();
    let mut fork = Simulation::resume(
        sim.models().clone(),
        sim.state().clone(),
        SimOptions {
            duration: Some(0.6),
            ..SimOptions::default()
        },
    );
    sim.run_to_end().unwrap();
    fork.run_to_end().unwrap();
    let (s, f) = (sim.state(), fork.state());
    assert_eq!(s.signals.pixels, f.signals.pixels);
    assert_eq!(s.signals.q, f.signals.q);
    let (rs, rf) = (s.camera.rendered().unwrap(), f.camera.rendered().unwrap());
    assert_eq!(rs.frames(), rf.frames());
    assert_eq!(rs.last().unwrap().image(), rf.last().unwrap().image());
}

/// Writes `body` as a scenario extending eth_cam2 and returns the error of loading it or, for
/// `[sensor.render]` / `[sensor.tracker]` (the renderer's, parsed by the compile step), of
/// building its world.
fn load_error(dir: &Path, file: &str, body: &str) -> String {
    let base = common::repo().join("scenarios/eth_cam2.toml");
    let path = dir.join(file);
    std::fs::write(
        &path,
        format!("extends = {:?}\n{body}", base.display().to_string()),
    )
    .unwrap();
    let e = match vs_scenario::load(&path, &common::repo()) {
        Err(e) => e.to_string(),
        Ok(l) => match testbed::Models::build(&l) {
            Err(e) => format!("{e:#}"),
            Ok(_) => panic!("{file}: accepted"),
        },
    };
    println!("{file}: {e}");
    assert!(e.contains(file), "the error does not name the file: {e}");
    e
}

#[test]
fn bad_sensor_settings_name_the_file_field_and_reason() {
    let dir = temp_dir("bad");
    let e = load_error(&dir, "kind.toml", "[sensor]\nkind = \"raytraced\"\n");
    assert!(e.contains("raytraced") && e.contains("rendered"), "{e}");
    let e = load_error(
        &dir,
        "supersample.toml",
        "[sensor]\nkind = \"rendered\"\n[sensor.render]\nsupersample = 0\n",
    );
    assert!(
        e.contains("sensor.render.supersample") && e.contains("1..=16"),
        "{e}"
    );
    let e = load_error(
        &dir,
        "coverage.toml",
        "[sensor]\nkind = \"rendered\"\n[sensor.tracker]\nmin_coverage = 1.5\n",
    );
    assert!(e.contains("sensor.tracker.min_coverage"), "{e}");
    let e = load_error(
        &dir,
        "analytic.toml",
        "[sensor.render]\nblur_sigma_px = 1.0\n",
    );
    assert!(e.contains("sensor.render") && e.contains("rendered"), "{e}");
    let e = load_error(
        &dir,
        "unknown.toml",
        "[sensor]\nkind = \"rendered\"\n[sensor.render]\nblur = 1.0\n",
    );
    assert!(e.contains("blur"), "{e}");
    let e = load_error(
        &dir,
        "continuous.toml",
        "[sensor]\nkind = \"rendered\"\ncontinuous = true\n",
    );
    assert!(e.contains("sensor.continuous"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_rrd_has_the_rendered_image_and_blobs_at_image_every() {
    use vs_recorder::{RerunSink, entity};
    let root = common::repo();
    let mut loaded = common::loaded("rendered/eth_cam2");
    loaded.scenario.recording.image_every = 3;
    let world = testbed::Models::build(&loaded).unwrap();
    let dir = temp_dir("rrd");
    let rrd = dir.join("r.rrd");
    let r = run(
        world,
        &RunOptions {
            rerun: RerunSink::Save { path: rrd.clone() },
            rerun_fallback: dir.join("fallback.rrd"),
            duration: Some(1.0),
            lyapunov: false,
            ..RunOptions::default()
        },
    )
    .unwrap();
    assert!(r.summary.complete);
    let out = std::process::Command::new(std::env::var("VS_PYTHON").unwrap_or("python3".into()))
        .arg(root.join("crates/recorder/tests/read_rrd.py"))
        .arg(&rrd)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "read_rrd.py (needs `python3 -m pip install rerun-sdk==0.36.3`): {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["verified"], true);
    let rows = |p: &str| v["entities"][format!("/{p}")]["temporal_rows"].as_i64();
    let bytes = std::fs::metadata(&rrd).unwrap().len();
    println!(
        "1 s of rendered/eth_cam2, image_every = 3: {bytes} bytes; rows: image {:?}, blob boxes {:?}, centroids {:?}; components of the image: {}",
        rows(entity::RENDERED_IMAGE),
        rows(entity::BLOB_BOXES),
        rows(entity::BLOB_CENTROIDS),
        v["entities"][format!("/{}", entity::RENDERED_IMAGE)]["components"]
    );
    // Frames 0, 3, …, 27 of the 30 in [0, 1) s.
    for p in [
        entity::RENDERED_IMAGE,
        entity::BLOB_BOXES,
        entity::BLOB_CENTROIDS,
    ] {
        assert_eq!(rows(p), Some(10), "{p}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The rendered sensor's pixel noise at a fixed pose (eth_cam2's q(0), rendered/eth_cam2's
/// settings: blur 0.5 px, read noise 2 DN, shot noise 0.05 DN/e⁻), over `n` seeds: per-axis σ of
/// tracked − exact square centroid and its mean (the bias left by blur and noise), pooled over
/// the four features.
fn rendered_pixel_noise(n: u64) -> (f64, f64, f64) {
    let loaded = common::loaded("rendered/eth_cam2");
    let world = testbed::Models::build(&loaded).unwrap();
    let rig = world.rig();
    let config = world.rendered.as_ref().unwrap().config().clone();
    let q = &loaded.scenario.robot.initial_q;
    let scene = vs_render::SceneState::from_rig(rig, q).unwrap();
    let cfb = scene.camera_from_board();
    let reference: Vec<_> = rig
        .board()
        .features
        .iter()
        .map(|f| {
            vs_render::square_reference(rig.camera(), &cfb, &f.position, 0.03)
                .unwrap()
                .centroid
        })
        .collect();
    let mut errs = Vec::new();
    for seed in 0..n {
        let mut sensor = vs_render::RenderedSensor::from_rig(&config, rig, seed).unwrap();
        let (_, tracked) = sensor.measure(&scene);
        for (t, r) in tracked.iter().zip(&reference) {
            let c = t.centroid.expect("every square tracked at q(0)");
            errs.push(c.x - r.x);
            errs.push(c.y - r.y);
        }
    }
    let m = errs.iter().sum::<f64>() / errs.len() as f64;
    let var = errs.iter().map(|e| (e - m).powi(2)).sum::<f64>() / (errs.len() - 1) as f64;
    let worst = errs.iter().fold(0.0f64, |a, e| a.max(e.abs()));
    (var.sqrt(), m, worst)
}

#[test]
fn monte_carlo_rendered_noise_against_the_analytic_sensor_at_the_matching_sigma() {
    const SEEDS: u64 = 200;
    let (sigma, mean, worst) = rendered_pixel_noise(SEEDS);
    println!(
        "rendered/eth_cam2 at q(0), {SEEDS} seeds × 4 squares × 2 axes: σ = {sigma:.4} px per axis, mean {mean:+.4} px, worst |error| {worst:.4} px"
    );
    assert!(sigma > 1e-4 && sigma < 0.1, "σ = {sigma}");
    assert!(mean.abs() < 0.02, "mean {mean}");

    // Closed loop: the rendered sensor against the analytic one at that σ, a few seeds each.
    // 12 s: the RMS over the last 10 s starts after the 1.6 s transient.
    let seconds = 12.0;
    let mut rows = Vec::new();
    for seed in [1u64, 2, 3] {
        let mut figures = Vec::new();
        for rendered in [false, true] {
            let name = if rendered {
                "rendered/eth_cam2"
            } else {
                "eth_cam2"
            };
            let mut loaded = common::loaded(name);
            loaded.scenario.seed = seed;
            if !rendered {
                loaded.scenario.sensor.noise_sigma_px = sigma;
            }
            let world = testbed::Models::build(&loaded).unwrap();
            let s = run(
                world,
                &RunOptions {
                    duration: Some(seconds),
                    lyapunov: false,
                    keep_samples: false,
                    ..RunOptions::default()
                },
            )
            .unwrap()
            .summary;
            assert!(s.complete, "{name} seed {seed}: {:?}", s.stopped_early);
            figures.push((s.final_error_px, s.rms_error_px, s.rms_error_last_10s_px));
        }
        println!(
            "  seed {seed}, {seconds} s: analytic σ = {sigma:.4} px: final {:.3} px, RMS {:.3} px, RMS over the last 10 s {:.3} px | rendered: final {:.3} px, RMS {:.3} px, last 10 s {:.3} px",
            figures[0].0, figures[0].1, figures[0].2, figures[1].0, figures[1].1, figures[1].2
        );
        rows.push(figures);
    }
    let mean_of = |k: usize, f: fn(&(f64, f64, f64)) -> f64| {
        rows.iter().map(|r| f(&r[k])).sum::<f64>() / rows.len() as f64
    };
    let (af, ar) = (mean_of(0, |x| x.0), mean_of(0, |x| x.2));
    let (rf, rr) = (mean_of(1, |x| x.0), mean_of(1, |x| x.2));
    println!(
        "  mean over 3 seeds: analytic final {af:.3} px, RMS last 10 s {ar:.3} px; rendered final {rf:.3} px, RMS last 10 s {rr:.3} px"
    );
    // The noise is far below the tracking error of the moving circle: both sensors give the
    // same closed loop to within the perspective bias of the centroid (≤ 0.3 px here).
    assert!((rf - af).abs() < 0.5, "final errors {rf} vs {af}");
    assert!((rr - ar).abs() < 0.5, "RMS errors {rr} vs {ar}");
}
