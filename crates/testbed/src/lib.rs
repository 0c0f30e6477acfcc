//! The testbed's tools over the simulation loop (the `vs-sim` crate, re-exported here): runs
//! with their recorders (CSV trace, Rerun), the studies (Table 5, sweeps, Monte Carlo) and the
//! `testbed` command line, a thin binary over [`cli::main_with`].
#![warn(missing_docs)]

// Fixtures of `testbed bench` and the criterion benches: not part of the library's API.
#[doc(hidden)]
pub mod bench;
pub mod benchmark;
pub mod cli;
pub mod docs;
pub mod meshes;
pub mod observers;
pub mod run;
pub mod study;

pub use vs_sim::{
    chatter, compile, controllers, faults, period2, rendered, setup, sim, summary, trajectory,
    watchdog,
};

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
