//! Issue 11 part 1: no true calibration value reaches the controller.
//!
//! - The leak test: change the TRUE camera of a shipped scenario (focal lengths × 1.2, principal
//!   point moved 20 px, a camera file written to a temporary directory) and the controller's
//!   configuration as the Models resolves it (the `controller` entry of `Models::resolved`: the
//!   scheme as its registered parser made it, with its units' provenance) and its initial
//!   estimates θ̂(0) are
//!   unchanged, bit for bit, while the plant's camera did change.
//! - No number of any shipped scenario's controller equals (within 0.5 %) a true calibration
//!   value fx, fy, u0, v0 of `assets/cameras/*.toml`, and every image unit comes from the
//!   controller's prior.

mod common;

use std::path::{Path, PathBuf};

use testbed::{ControllerRegistry, Models};

/// The scenarios this test holds to the rule: every single-run file under `scenarios/`.
fn shipped_scenarios() -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(common::repo().join("scenarios"))
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    v.sort();
    v
}

/// fx, fy, u0, v0 of every camera asset, with the file's name.
fn calibration_values() -> Vec<(String, &'static str, f64)> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(common::repo().join("assets/cameras"))
        .unwrap()
        .flatten()
    {
        let p = e.path();
        if p.extension().is_none_or(|x| x != "toml") {
            continue;
        }
        let c = vs_vision::Camera::from_toml_file(&p).unwrap();
        let name: String = p.file_name().unwrap().to_string_lossy().into();
        for (key, v) in [("fx", c.fx), ("fy", c.fy), ("u0", c.u0), ("v0", c.v0)] {
            out.push((name.clone(), key, v));
        }
    }
    assert!(out.len() >= 8, "expected the C310 and C920 files");
    out
}

/// The number of a `key = number  # comment` line.
fn value_of(line: &str, key: &str) -> Option<f64> {
    let rest = line
        .trim_start()
        .strip_prefix(key)?
        .trim_start()
        .strip_prefix('=')?;
    let v = rest.split('#').next()?.trim();
    v.parse().ok()
}

/// Every number in a JSON value, with its path.
fn numbers(v: &serde_json::Value, path: &str, out: &mut Vec<(String, f64)>) {
    match v {
        serde_json::Value::Number(n) => out.push((path.to_string(), n.as_f64().unwrap())),
        serde_json::Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                numbers(x, &format!("{path}[{i}]"), out);
            }
        }
        serde_json::Value::Object(m) => {
            for (k, x) in m {
                numbers(x, &format!("{path}.{k}"), out);
            }
        }
        _ => {}
    }
}

/// A copy of the camera file `file` with fx, fy × 1.2 and u0, v0 + 20 px, in a fresh temporary
/// directory.
fn perturbed_camera(file: &Path, tag: &str) -> PathBuf {
    let text = std::fs::read_to_string(file).unwrap();
    let mut changed = 0;
    let lines: Vec<String> = text
        .lines()
        .map(|l| {
            for (key, f) in [("fx", 1.2), ("fy", 1.2), ("u0", 0.0), ("v0", 0.0)] {
                if let Some(v) = value_of(l, key) {
                    changed += 1;
                    let new = if f > 0.0 { v * f } else { v + 20.0 };
                    return format!("{key} = {new:?}");
                }
            }
            l.to_string()
        })
        .collect();
    assert_eq!(changed, 4, "{}: fx, fy, u0, v0 lines", file.display());
    let dir = common::unique_dir(&format!("calibration_free_{tag}"));
    let out = dir.join("camera.toml");
    std::fs::write(&out, lines.join("\n") + "\n").unwrap();
    out
}

#[test]
fn changing_the_true_camera_leaves_the_controller_unchanged_bit_for_bit() {
    let root = common::repo();
    let mut checked = 0;
    for path in shipped_scenarios() {
        let Ok(loaded) = vs_scenario::load(&path, &root) else {
            continue; // a study file (table5*): checked by the next test's text scan
        };
        let stem = path.file_stem().unwrap().to_string_lossy().into_owned();
        let camera_file = loaded.asset(&loaded.scenario.camera.file);
        let mut other = loaded.clone();
        other.scenario.camera.file = perturbed_camera(&camera_file, &stem)
            .to_string_lossy()
            .into_owned();

        let a = Models::build(&loaded).unwrap();
        let b = Models::build(&other).unwrap();
        // The plant's camera did change...
        for (key, f) in [("fx", 1.2), ("fy", 1.2)] {
            let (va, vb) = (
                a.resolved["camera"][key].as_f64().unwrap(),
                b.resolved["camera"][key].as_f64().unwrap(),
            );
            assert!((vb - f * va).abs() < 1e-9, "{stem}: true {key} {va} → {vb}");
        }
        for key in ["u0", "v0"] {
            let (va, vb) = (
                a.resolved["camera"][key].as_f64().unwrap(),
                b.resolved["camera"][key].as_f64().unwrap(),
            );
            assert!(
                (vb - va - 20.0).abs() < 1e-9,
                "{stem}: true {key} {va} → {vb}"
            );
        }
        // ...and the controller, as resolved and as built, did not.
        let (ca, cb) = (&a.resolved["controller"], &b.resolved["controller"]);
        assert!(
            ca.is_object(),
            "{stem}: no controller entry in the resolved JSON"
        );
        assert_eq!(
            serde_json::to_string(ca).unwrap(),
            serde_json::to_string(cb).unwrap(),
            "{stem}: the resolved controller depends on the true camera"
        );
        let (ea, eb) = (a.controller().estimates(), b.controller().estimates());
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&ea.0), bits(&eb.0), "{stem}: θ̂_d(0)");
        assert_eq!(bits(&ea.1), bits(&eb.1), "{stem}: θ̂_k(0)");
        assert_eq!(bits(&ea.2), bits(&eb.2), "{stem}: θ̂_z(0)");
        println!(
            "{stem}: true camera fx {} → {}, controller unchanged ({} bytes of resolved JSON, {} estimates)",
            a.resolved["camera"]["fx"],
            b.resolved["camera"]["fx"],
            serde_json::to_string(ca).unwrap().len(),
            ea.0.len() + ea.1.len() + ea.2.len()
        );
        checked += 1;
    }
    assert!(checked >= 6, "only {checked} scenarios checked");
}

#[test]
fn no_controller_number_of_a_shipped_scenario_is_a_true_calibration_value() {
    let root = common::repo();
    let calib = calibration_values();
    let near = |v: f64| {
        calib
            .iter()
            .find(|(_, _, c)| (v - c).abs() <= 0.005 * c.abs())
            .cloned()
    };
    let mut checked = 0;
    for path in shipped_scenarios() {
        let stem = path.file_stem().unwrap().to_string_lossy().into_owned();
        // Text scan of every file, studies included: the image units as written.
        let text = std::fs::read_to_string(&path).unwrap();
        for (n, line) in text.lines().enumerate() {
            for key in ["image_scale", "error_unit_px"] {
                if let Some(v) = value_of(line, key) {
                    assert!(
                        near(v).is_none(),
                        "{stem}.toml line {}: {key} = {v} is the true calibration value {:?}",
                        n + 1,
                        near(v)
                    );
                }
            }
        }
        // Every number of the controller as a single-run scenario resolves it.
        if let Ok(loaded) = vs_scenario::load(&path, &root) {
            let scheme =
                testbed::controllers::parse_scheme(&ControllerRegistry::shipped(), &loaded)
                    .unwrap();
            let prov = scheme.units();
            let mut all = Vec::new();
            numbers(&scheme.as_run(), &stem, &mut all);
            for (at, v) in &all {
                assert!(
                    near(*v).is_none(),
                    "{at} = {v} is the true calibration value {:?}",
                    near(*v)
                );
            }
            if loaded.scenario.controller.scheme.kind == "ibuvs" {
                for p in &prov {
                    assert!(
                        near(p.value).is_none(),
                        "{stem}: {} = {} is the true calibration value {:?}",
                        p.parameter,
                        p.value,
                        near(p.value)
                    );
                    assert_eq!(
                        p.source, "controller.prior.intrinsics",
                        "{stem}: {} = {} is not from the prior",
                        p.parameter, p.value
                    );
                }
                assert!(!prov.is_empty(), "{stem}: no unit provenance");
            }
            println!(
                "{stem}: {} controller numbers, none a calibration value; units {:?}",
                all.len(),
                prov.iter()
                    .map(|p| (p.parameter.as_str(), p.value, p.source.as_str()))
                    .collect::<Vec<_>>()
            );
            checked += 1;
        }
    }
    assert!(checked >= 6, "only {checked} scenarios checked");
}

/// A copy of the board file with every feature moved 1 cm along the board's x, in a fresh
/// temporary directory.
fn perturbed_board(file: &Path, tag: &str) -> PathBuf {
    let text = std::fs::read_to_string(file).unwrap();
    let mut moved = 0;
    let lines: Vec<String> = text
        .lines()
        .map(|l| {
            let Some(rest) = l.trim_start().strip_prefix("position = [") else {
                return l.to_string();
            };
            let inside = &rest[..rest.find(']').unwrap()];
            let v: Vec<f64> = inside
                .split(',')
                .map(|x| x.trim().parse().unwrap())
                .collect();
            moved += 1;
            format!("position = [{:?}, {:?}, {:?}]", v[0] + 0.01, v[1], v[2])
        })
        .collect();
    assert!(moved >= 4, "{}: {moved} feature positions", file.display());
    let dir = common::unique_dir(&format!("calibration_free_board_{tag}"));
    let out = dir.join("board.toml");
    std::fs::write(&out, lines.join("\n") + "\n").unwrap();
    out
}

#[test]
fn changing_the_true_board_and_dynamics_leaves_the_controller_unchanged_bit_for_bit() {
    let root = common::repo();
    let mut checked = 0;
    for path in shipped_scenarios() {
        let Ok(loaded) = vs_scenario::load(&path, &root) else {
            continue;
        };
        let stem = path.file_stem().unwrap().to_string_lossy().into_owned();
        let mut other = loaded.clone();
        let board_file = loaded.asset(&loaded.scenario.board.file);
        other.scenario.board.file = perturbed_board(&board_file, &stem)
            .to_string_lossy()
            .into_owned();
        // Another arm as built: every link 20 % heavier and 0.3 kg more on the tool.
        let mut ab = other
            .scenario
            .plant
            .as_built
            .clone()
            .unwrap_or(vs_scenario::AsBuiltSpec {
                link_mass_scale: None,
                mounted: Vec::new(),
            });
        let scales = ab.link_mass_scale.clone().unwrap_or(vec![1.0; 6]);
        ab.link_mass_scale = Some(scales.iter().map(|s| s * 1.2).collect());
        ab.mounted.push(vs_scenario::MountedMassSpec {
            name: "extra".into(),
            mass_kg: 0.3,
            com_m: [0.0, 0.0, 0.05],
            inertia_kgm2: None,
        });
        other.scenario.plant.as_built = Some(ab);
        // Heavier rotors: the implicit discretization's prior armature must not follow them.
        for a in &mut other.scenario.plant.armature {
            *a = *a * 1.5 + 0.005;
        }

        let a = Models::build(&loaded).unwrap();
        let b = Models::build(&other).unwrap();
        // The truth did change...
        assert_ne!(a.truth.theta_d, b.truth.theta_d, "{stem}: θ_d");
        assert_ne!(a.truth.theta_k, b.truth.theta_k, "{stem}: θ_k (features)");
        // ...and the controller did not.
        assert_eq!(
            serde_json::to_string(&a.resolved["controller"]).unwrap(),
            serde_json::to_string(&b.resolved["controller"]).unwrap(),
            "{stem}: the resolved controller depends on the true board or dynamics"
        );
        let (ea, eb) = (a.controller().estimates(), b.controller().estimates());
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&ea.0), bits(&eb.0), "{stem}: θ̂_d(0)");
        assert_eq!(bits(&ea.1), bits(&eb.1), "{stem}: θ̂_k(0)");
        assert_eq!(bits(&ea.2), bits(&eb.2), "{stem}: θ̂_z(0)");
        // The same measurements give the same torques, bit for bit, over updates near and far
        // from convergence (every number of the law, the implicit solve's included).
        let (mut ca, mut cb) = (a.controller(), b.controller());
        let q = loaded.scenario.robot.initial_q.clone();
        let desired = a.trajectory.sample(a.rig(), 0.0);
        for (k, (offset_px, speed)) in [(40.0, 0.3), (2.0, 0.01), (0.01, 1e-5)]
            .into_iter()
            .enumerate()
        {
            let dq: Vec<f64> = (0..q.len()).map(|j| speed * (j as f64 - 2.5)).collect();
            let pixels: Vec<Option<[f64; 2]>> = desired
                .y
                .iter()
                .map(|y| Some([y[0] + offset_px, y[1] - 0.5 * offset_px]))
                .collect();
            let input = vs_control::ControlInput {
                t: k as f64 * 1e-3,
                dt: 1.0 / loaded.scenario.controller.rate_hz,
                q: &q,
                dq: &dq,
                pixels: &pixels,
                pixel_age: 0.0,
                new_frame: true,
                desired: &desired,
            };
            let (ta, tb) = (
                ca.update(&input).unwrap().tau,
                cb.update(&input).unwrap().tau,
            );
            assert_eq!(
                bits(&ta),
                bits(&tb),
                "{stem}: τ at update {k} depends on the plant"
            );
        }
        checked += 1;
    }
    assert!(checked >= 6, "only {checked} scenarios checked");
}
