//! A new scheme is one file plus one registration line (issue 19): this file defines a dummy
//! controller (gravity compensation from the dynamics prior plus joint damping), its typed
//! configuration, its parser and its `Scheme`, registers it, and runs it through the command
//! line's `--scenario` path ([`testbed::cli::main_with`]). An unknown kind is refused naming the
//! file, the field `controller.scheme.kind` and the registered kinds.

use std::path::{Path, PathBuf};

use anyhow::Result;
use nalgebra::DVector;
use serde::Deserialize;
use testbed::controllers::{BuildContext, ControllerRegistry, Scheme, SchemeContext};
use vs_control::{ControlError, ControlInput, ControlOutput, Controller, Telemetry};
use vs_robot::RobotModel;
use vs_scenario::ScenarioError;

/// The dummy's `[controller.scheme]` (kind = "dummy").
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct DummyConfig {
    /// Joint damping (N·m·s/rad).
    damping: f64,
}

/// The controller: τ = g(q; θ̂_d(0)) − damping · q̇.
#[derive(Clone)]
struct Dummy {
    model: RobotModel,
    theta: DVector<f64>,
    damping: f64,
}

impl Controller for Dummy {
    fn name(&self) -> &str {
        "dummy hold"
    }
    fn update(&mut self, i: &ControlInput<'_>) -> Result<ControlOutput, ControlError> {
        let g = self.model.gravity_torques(i.q, &self.theta).unwrap();
        let tau = (0..i.q.len())
            .map(|j| g[j] - self.damping * i.dq[j])
            .collect();
        Ok(ControlOutput {
            tau,
            warnings: vec![],
        })
    }
    fn telemetry(&self) -> Telemetry {
        Telemetry::default()
    }
}

struct DummyScheme(DummyConfig);

/// The parser: every rule of the section here.
fn parse(params: &toml::Table, ctx: &SchemeContext<'_>) -> Result<Box<dyn Scheme>, ScenarioError> {
    let c: DummyConfig = ctx.section(params)?;
    if !(c.damping.is_finite() && c.damping >= 0.0) {
        return Err(ctx.err(
            "damping",
            format!("must be a non-negative number, got {}", c.damping),
        ));
    }
    Ok(Box::new(DummyScheme(c)))
}

impl Scheme for DummyScheme {
    fn build(&self, ctx: &BuildContext<'_>) -> Result<Box<dyn Controller>> {
        Ok(Box::new(Dummy {
            model: ctx.prior.model.clone(),
            theta: ctx.prior.theta_d0.clone(),
            damping: self.0.damping,
        }))
    }
    fn as_run(&self) -> serde_json::Value {
        serde_json::json!({"kind": "dummy", "damping": self.0.damping})
    }
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// eth_cam2 with its `[controller.scheme]` replaced by `scheme`, written to a fresh file.
fn scenario_with(scheme: &str, tag: &str) -> PathBuf {
    let root = repo();
    let text = std::fs::read_to_string(root.join("scenarios/eth_cam2.toml")).unwrap();
    let mut doc: toml::Table = toml::from_str(&text).unwrap();
    let scheme: toml::Table = toml::from_str(scheme).unwrap();
    doc["controller"]
        .as_table_mut()
        .unwrap()
        .insert("scheme".into(), scheme.into());
    let dir = std::env::temp_dir().join(format!("custom_scheme_{tag}_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(format!("{tag}.toml"));
    std::fs::write(&path, toml::to_string(&doc).unwrap()).unwrap();
    path
}

fn cli(registry: &ControllerRegistry, path: &Path, summary: &Path) -> Result<i32> {
    testbed::cli::main_with(
        registry,
        [
            "testbed".into(),
            "--scenario".into(),
            path.display().to_string(),
            "--rerun".into(),
            "none".into(),
            "--duration".into(),
            "0.5".into(),
            "--summary-json".into(),
            summary.display().to_string(),
        ],
    )
}

#[test]
fn a_scheme_registered_in_one_file_runs_through_the_cli() {
    let mut registry = ControllerRegistry::shipped();
    registry.register("dummy", parse);
    let path = scenario_with("kind = \"dummy\"\ndamping = 0.5\n", "dummy");
    let summary = path.with_extension("summary.json");
    let code = cli(&registry, &path, &summary).unwrap();
    assert_eq!(code, 0, "the run did not complete");
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    assert_eq!(s["controller"], "dummy hold", "{s}");
    assert!(
        (s["simulated_s"].as_f64().unwrap() - 0.5).abs() < 1e-9,
        "{s}"
    );
    // Its own rules, its own field names.
    let bad = scenario_with("kind = \"dummy\"\ndamping = -1.0\n", "dummy_bad");
    let e = format!("{:#}", cli(&registry, &bad, &summary).unwrap_err());
    assert!(e.contains(&bad.display().to_string()), "{e}");
    assert!(
        e.contains("controller.scheme.damping") && e.contains("non-negative"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(path.parent().unwrap());
    let _ = std::fs::remove_dir_all(bad.parent().unwrap());
}

#[test]
fn an_unknown_kind_names_the_file_the_field_and_the_known_kinds() {
    let mut registry = ControllerRegistry::shipped();
    registry.register("dummy", parse);
    let path = scenario_with("kind = \"pbvs\"\n", "unknown");
    let summary = path.with_extension("summary.json");
    let e = format!("{:#}", cli(&registry, &path, &summary).unwrap_err());
    println!("{e}");
    assert!(e.contains(&path.display().to_string()), "{e}");
    assert!(
        e.contains("controller.scheme.kind") && e.contains("`pbvs`"),
        "{e}"
    );
    for kind in [
        "ibuvs",
        "calibrated_ibvs",
        "broyden",
        "kalman_jacobian",
        "dummy",
    ] {
        assert!(e.contains(&format!("`{kind}`")), "{kind}: {e}");
    }
    // The shipped registry does not know the dummy.
    let ok = scenario_with("kind = \"dummy\"\ndamping = 0.5\n", "unregistered");
    let e = format!(
        "{:#}",
        cli(&ControllerRegistry::shipped(), &ok, &summary).unwrap_err()
    );
    assert!(e.contains("unknown variant `dummy`"), "{e}");
    let _ = std::fs::remove_dir_all(path.parent().unwrap());
    let _ = std::fs::remove_dir_all(ok.parent().unwrap());
}
