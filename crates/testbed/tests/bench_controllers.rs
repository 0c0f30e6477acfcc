//! Issue 21: the benchmark's two new controllers, `benchmarks/controllers/kalman_jacobian.toml`
//! (kind `kalman_jacobian`) and `benchmarks/controllers/ibuvs_f_kf.toml` (IBUVS-F with the pixel
//! filter), applied to eth_cam2 as the benchmark runner applies them (the file's
//! `[controller]` replaces rate_hz, update_on and the scheme; the task keeps its prior), in
//! regulation (radius 0) for 8 s; and their configuration errors, naming the field.

use std::path::{Path, PathBuf};

use testbed::{Models, RunOptions, RunResult, run};
use vs_scenario::{LoadedScenario, SchemeSpec};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// `benchmarks/controllers/NAME.toml`, parsed.
fn controller_file(name: &str) -> toml::Table {
    let path = root().join(format!("benchmarks/controllers/{name}.toml"));
    toml::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap()
}

/// The benchmark's controller file `name` applied to a task as the runner applies it
/// ([`testbed::benchmark::Contender::apply`]: its `[controller]` replaces rate_hz, update_on and
/// the scheme, `[eye_in_hand.scheme]` merged for an eye-in-hand task; the task keeps its prior).
fn apply(loaded: &mut LoadedScenario, name: &str) {
    let c = testbed::benchmark::Contender::load(name, &root()).unwrap();
    *loaded = c.apply(loaded).unwrap();
}

/// eth_cam2 in regulation (radius 0) with pixel noise σ (px).
fn eth_cam2_regulation(noise_sigma_px: f64) -> LoadedScenario {
    let root = root();
    let mut loaded = vs_scenario::load(&root.join("scenarios/eth_cam2.toml"), &root).unwrap();
    loaded.scenario.trajectory.radius = 0.0;
    loaded.scenario.sensor.noise_sigma_px = noise_sigma_px;
    loaded
}

fn run_for(loaded: &LoadedScenario, seconds: f64) -> RunResult {
    let opts = RunOptions {
        duration: Some(seconds),
        lyapunov: false,
        ..RunOptions::default()
    };
    run(Models::build(loaded).unwrap(), &opts).unwrap()
}

/// RMS of the average true error (px) and of the joint velocities (rad/s, over the joints) over
/// the samples at or after `from` (s): the second shows the torque noise the pixels cause.
fn tail_rms(r: &RunResult, from: f64) -> (f64, f64) {
    let tail: Vec<_> = r.samples.iter().filter(|s| s.t >= from).collect();
    let err = (tail.iter().map(|s| s.err_avg_px.powi(2)).sum::<f64>() / tail.len() as f64).sqrt();
    let (mut sum, mut n) = (0.0, 0.0);
    for w in tail.windows(2) {
        let dt = w[1].t - w[0].t;
        for (a, b) in w[0].q.iter().zip(&w[1].q) {
            sum += ((b - a) / dt).powi(2);
            n += 1.0;
        }
    }
    (err, (sum / n).sqrt())
}

fn report(label: &str, r: &RunResult) -> (f64, f64) {
    let s = &r.summary;
    let (err, dq) = tail_rms(r, 6.0);
    println!(
        "{label}: {}; error {:.2} → {:.3} px, below 10 px at {:?} s; over 6-8 s: error RMS {err:.3} px, q̇ RMS {dq:.4} rad/s",
        s.controller, s.initial_error_px, s.final_error_px, s.convergent_time_s,
    );
    assert!(s.stopped_early.is_none(), "{label}: {:?}", s.stopped_early);
    (err, dq)
}

#[test]
fn kalman_jacobian_regulates_eth_cam2_below_10px() {
    for noise in [0.0, 1.0] {
        let mut loaded = eth_cam2_regulation(noise);
        apply(&mut loaded, "kalman_jacobian");
        assert_eq!(loaded.scenario.controller.scheme.kind, "kalman_jacobian");
        let kalman = run_for(&loaded, 8.0);
        report(&format!("kalman_jacobian, noise {noise} px"), &kalman);
        let s = &kalman.summary;
        assert_eq!(s.controller, "IBVS-Kalman");
        assert!(s.initial_error_px > 50.0);
        assert!(
            s.final_error_px < 10.0,
            "final error {} px",
            s.final_error_px
        );
        assert!(s.convergent_time_s.is_some());
        // Broyden's rule with the same law and joint loop (β = 0.2, the fuzz corpus's): the
        // small motions near rest divide the pixel noise by ‖Δq‖², J degrades and the error
        // stalls (18 px measured at 1 px noise); the filter weighs them by P and R.
        let params = &mut loaded.scenario.controller.scheme.params;
        for key in ["process_noise", "measurement_noise_px", "initial_std"] {
            params.remove(key);
        }
        params.insert("beta".into(), 0.2.into());
        loaded.scenario.controller.scheme.kind = "broyden".into();
        let broyden = run_for(&loaded, 8.0);
        report(&format!("broyden, same law, noise {noise} px"), &broyden);
        if noise > 0.0 {
            assert!(
                s.final_error_px < 0.5 * broyden.summary.final_error_px,
                "Kalman {} px, Broyden {} px",
                s.final_error_px,
                broyden.summary.final_error_px
            );
        }
    }
}

#[test]
fn the_pixel_filter_regulates_noisy_eth_cam2_against_ibuvs_f_without_it() {
    let noisy = eth_cam2_regulation(1.0);
    // The two benchmark files: the same gains, the filter the one difference.
    let mut unfiltered = noisy.clone();
    apply(&mut unfiltered, "ibuvs_f");
    let plain = run_for(&unfiltered, 8.0);
    let mut filtered = noisy.clone();
    apply(&mut filtered, "ibuvs_f_kf");
    let kf = run_for(&filtered, 8.0);
    let (_, dq_plain) = report(
        "IBUVS-F (benchmarks/controllers/ibuvs_f.toml), noise 1 px",
        &plain,
    );
    let (_, dq_kf) = report("IBUVS-F-KF, noise 1 px", &kf);
    assert_eq!(kf.summary.controller, "IBUVS-F-KF");
    for r in [&plain, &kf] {
        let s = &r.summary;
        assert!(
            s.final_error_px < 10.0,
            "final error {} px",
            s.final_error_px
        );
        assert!(s.convergent_time_s.is_some());
    }
    // The final error is mostly the four-feature law's own offset (2.5 px without noise), the
    // same for both: the filter must not add to it. What it removes is the noise the
    // fractional term passes to the joints (measured 0.107 against 0.191 rad/s with the files' λ = 1).
    assert!(kf.summary.final_error_px < plain.summary.final_error_px + 1.0);
    assert!(dq_kf < 0.7 * dq_plain, "q̇ RMS {dq_kf} vs {dq_plain} rad/s");
}

/// eth_cam2 with `scheme` as its `[controller.scheme]`, loaded and built: the error as text.
fn build_error(scheme: &str) -> String {
    let mut loaded = eth_cam2_regulation(0.0);
    let mut t: toml::Table = toml::from_str(scheme).unwrap();
    let kind = t.remove("kind").unwrap().as_str().unwrap().to_owned();
    loaded.scenario.controller.scheme = SchemeSpec { kind, params: t };
    match Models::build(&loaded) {
        Ok(_) => String::new(),
        Err(e) => format!("{e:#}"),
    }
}

/// A benchmark file's scheme as TOML text with `edit` applied to its table.
fn scheme_text(name: &str, edit: impl FnOnce(&mut toml::Table)) -> String {
    let file = controller_file(name);
    let mut scheme = file["controller"]["scheme"].as_table().unwrap().clone();
    edit(&mut scheme);
    toml::to_string(&scheme).unwrap()
}

#[test]
fn bad_pixel_filter_and_kalman_settings_name_their_field() {
    let filter = |key: &str, v: toml::Value| {
        build_error(&scheme_text("ibuvs_f_kf", |s| {
            s["pixel_filter"]
                .as_table_mut()
                .unwrap()
                .insert(key.into(), v);
        }))
    };
    for key in [
        "measurement_sigma_px",
        "process_sigma_px_per_sqrt_s",
        "gate_sigma",
    ] {
        let e = filter(key, toml::Value::Float(-1.0));
        println!("{e}");
        assert!(
            e.contains(&format!("controller.scheme.pixel_filter.{key}")) && e.contains("positive"),
            "{key}: {e}"
        );
    }
    let e = filter("gate", toml::Value::Float(5.0));
    assert!(e.contains("controller.scheme.pixel_filter"), "{e}");
    assert!(e.contains("unknown field `gate`"), "{e}");
    let e = filter("kind", toml::Value::String("median".into()));
    assert!(e.contains("controller.scheme.pixel_filter"), "{e}");
    assert!(e.contains("median"), "{e}");
    // The shipped files build.
    assert_eq!(build_error(&scheme_text("ibuvs_f_kf", |_| ())), "");
    assert_eq!(build_error(&scheme_text("kalman_jacobian", |_| ())), "");
    for (key, v) in [
        ("process_noise", -1.0),
        ("measurement_noise_px", 0.0),
        ("initial_std", -3.0),
        ("min_motion", 0.0),
        ("lambda", -0.3),
    ] {
        let e = build_error(&scheme_text("kalman_jacobian", |s| {
            s.insert(key.into(), toml::Value::Float(v));
        }));
        println!("{e}");
        assert!(
            e.contains(&format!("controller.scheme.{key}")),
            "{key}: {e}"
        );
    }
    let e = build_error(&scheme_text("kalman_jacobian", |s| {
        s.insert("beta".into(), toml::Value::Float(0.2));
    }));
    assert!(e.contains("unknown field `beta`"), "{e}");
}

/// The filter shows in the scheme as run (the resolved scenario) and is absent without it.
#[test]
fn the_pixel_filter_is_shown_as_run() {
    let mut loaded = eth_cam2_regulation(0.0);
    let plain = testbed::controllers::IbuvsScheme::of(&loaded).unwrap();
    let as_run = testbed::controllers::resolved_json(&plain);
    assert!(as_run["scheme_as_run"].get("pixel_filter").is_none());
    apply(&mut loaded, "ibuvs_f_kf");
    let kf = testbed::controllers::IbuvsScheme::of(&loaded).unwrap();
    let as_run = testbed::controllers::resolved_json(&kf);
    let pf = &as_run["scheme_as_run"]["pixel_filter"];
    assert_eq!(pf["kind"], "kalman", "{as_run}");
    assert_eq!(pf["measurement_sigma_px"], 1.0);
    assert!(
        as_run["parameters"]
            .as_array()
            .unwrap()
            .iter()
            .any(|p| p["parameter"] == "controller.scheme.pixel_filter.gate_sigma")
    );
}
