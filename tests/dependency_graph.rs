//! The controller sees only what a real one would: vs-control must not depend (through normal
//! dependencies, directly or through other workspace crates) on the plant, the camera simulation
//! or the physics engine, the robot model must not depend on the physics engine, and the scenario
//! crate (data) on no crate whose types it describes. Checked on
//! `cargo metadata`'s resolved graph.

use std::collections::{BTreeMap, BTreeSet};
use std::process::Command;

use serde_json::Value;

/// The resolved graph: package id → (name, normal dependencies' ids), and the workspace members.
struct Graph {
    names: BTreeMap<String, String>,
    deps: BTreeMap<String, Vec<String>>,
    members: BTreeSet<String>,
}

fn graph() -> Graph {
    let cargo = env!("CARGO");
    let out = Command::new(cargo)
        .args(["metadata", "--format-version", "1"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap_or_else(|e| panic!("cannot run `{cargo} metadata`: {e}"));
    assert!(
        out.status.success(),
        "`cargo metadata` failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let meta: Value = serde_json::from_slice(&out.stdout).unwrap();
    let names = meta["packages"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            (
                p["id"].as_str().unwrap().to_owned(),
                p["name"].as_str().unwrap().to_owned(),
            )
        })
        .collect();
    let members = meta["workspace_members"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m.as_str().unwrap().to_owned())
        .collect();
    let deps = meta["resolve"]["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|node| {
            let normal = node["deps"]
                .as_array()
                .unwrap()
                .iter()
                // A normal dependency has a dep_kind with `kind: null` (dev and build have names).
                .filter(|d| {
                    d["dep_kinds"]
                        .as_array()
                        .unwrap()
                        .iter()
                        .any(|k| k["kind"].is_null())
                })
                .map(|d| d["pkg"].as_str().unwrap().to_owned())
                .collect();
            (node["id"].as_str().unwrap().to_owned(), normal)
        })
        .collect();
    Graph {
        names,
        deps,
        members,
    }
}

impl Graph {
    fn id(&self, name: &str) -> String {
        self.members
            .iter()
            .find(|id| self.names[*id] == name)
            .unwrap_or_else(|| panic!("{name} is not a workspace member"))
            .clone()
    }

    /// Normal dependencies of `name`, following workspace crates transitively (not external
    /// crates' own dependencies): the names it can reach through the workspace.
    fn workspace_closure(&self, name: &str) -> BTreeSet<String> {
        self.closure(name, true)
    }

    /// Every package reachable from `name` through normal dependencies.
    fn full_closure(&self, name: &str) -> BTreeSet<String> {
        self.closure(name, false)
    }

    fn closure(&self, name: &str, workspace_only: bool) -> BTreeSet<String> {
        let start = self.id(name);
        let mut seen = BTreeSet::new();
        let mut stack = vec![start.clone()];
        while let Some(id) = stack.pop() {
            for d in &self.deps[&id] {
                if seen.insert(d.clone()) && (!workspace_only || self.members.contains(d)) {
                    stack.push(d.clone());
                }
            }
        }
        seen.remove(&start);
        seen.into_iter().map(|id| self.names[&id].clone()).collect()
    }
}

fn assert_free_of(g: &Graph, name: &str, forbidden: &[&str]) {
    let ws = g.workspace_closure(name);
    let full = g.full_closure(name);
    println!(
        "{name}: normal dependencies through the workspace ({}): {}",
        ws.len(),
        ws.iter().cloned().collect::<Vec<_>>().join(", ")
    );
    println!("{name}: {} packages in the full closure", full.len());
    for f in forbidden {
        assert!(!ws.contains(*f), "{name} depends on {f}: {ws:?}");
        assert!(
            !full.contains(*f),
            "{name} depends on {f} through an external crate"
        );
    }
}

#[test]
fn controller_does_not_depend_on_plant_vision_or_physics() {
    let g = graph();
    assert_free_of(
        &g,
        "vs-control",
        &["vs-plant", "vs-vision", "rapier3d-f64", "parry3d-f64"],
    );
}

#[test]
fn robot_model_does_not_depend_on_physics() {
    let g = graph();
    assert_free_of(&g, "vs-robot", &["rapier3d-f64", "parry3d-f64"]);
}

/// The scenario crate is data: the controller's and the renderer's types are made from it by
/// the loop's compile step (vs-sim), so it depends on neither (issue 19).
#[test]
fn scenario_is_data_free_of_control_and_render() {
    let g = graph();
    assert_free_of(
        &g,
        "vs-scenario",
        &[
            "vs-control",
            "vs-render",
            "vs-plant",
            "vs-vision",
            "vs-robot",
        ],
    );
}

/// The loop is a crate of its own below the tools that drive it (issue 19): it records,
/// prints and parses no command line; the recorder, Rerun and the CLI sit above it.
#[test]
fn the_loop_is_below_the_recorder_and_the_cli() {
    let g = graph();
    assert_free_of(
        &g,
        "vs-sim",
        &[
            "vs-recorder",
            "testbed",
            "rerun",
            "clap",
            "indicatif",
            "rayon",
        ],
    );
    assert!(g.workspace_closure("testbed").contains("vs-sim"));
}

/// The check itself works: the plant does depend on rapier.
#[test]
fn the_plant_does_depend_on_rapier() {
    let g = graph();
    assert!(g.full_closure("vs-plant").contains("rapier3d-f64"));
    assert!(g.workspace_closure("testbed").contains("vs-control"));
}
