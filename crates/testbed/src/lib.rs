//! The testbed: wires the robot model, plant, camera, controller and recorder of the paper's
//! Fig. 2 into runs, studies (Table 5, sweeps) and benchmarks. The `testbed` binary is a thin
//! command line over this library.
#![warn(missing_docs)]

pub mod bench;
pub mod cli;
pub mod compile;
pub mod controllers;
pub mod faults;
pub mod meshes;
pub mod observers;
pub mod rendered;
pub mod run;
pub mod setup;
pub mod sim;
pub mod study;
pub mod summary;
pub mod trajectory;
pub mod watchdog;

use std::path::{Path, PathBuf};

use anyhow::Result;

pub use controllers::ControllerRegistry;
pub use run::{RunOptions, RunResult, Sample, Summary, run, run_with_controller};
pub use sim::{Models, SimOptions, SimState, Simulation, StepStatus};

/// The repository root: `$IBUVS_ROOT`, else the directory holding `scenarios/` at or above the
/// current one, else the workspace this binary was built from.
pub fn repo_root() -> PathBuf {
    if let Ok(r) = std::env::var("IBUVS_ROOT") {
        return PathBuf::from(r);
    }
    if let Ok(mut d) = std::env::current_dir() {
        loop {
            if d.join("scenarios").is_dir() && d.join("assets").is_dir() {
                return d;
            }
            if !d.pop() {
                break;
            }
        }
    }
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// Loads a scenario by name or path and compiles its models ([`Models::load`]).
pub fn load_models(name_or_path: &str, root: &Path) -> Result<Models> {
    Models::load(name_or_path, root)
}
