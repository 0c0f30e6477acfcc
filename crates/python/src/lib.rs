//! `ibuvs._ibuvs`: the testbed as a Python extension module (issue 13).
//!
//! - [`sim::Simulation`]: a scenario by name or file with overrides (the keys of
//!   `testbed sweep --param` and any scenario field as a dotted path), stepped from Python, its
//!   summary (the CLI's serde struct, as a dict), state and trace as NumPy arrays, the CLI's
//!   Rerun modes;
//! - [`controller::PyController`]: an object with `update(inp) -> tau` driving the plant at the
//!   scenario's control rate, seeing only what a Rust [`vs_control::Controller`] sees
//!   ([`controller::ControlInput`]) and, at construction, the controller's prior
//!   ([`controller::Kinematics`]: the kinematic model, the prior rig's image Jacobian, the
//!   dynamics prior's gravity);
//! - [`controller::ExternalDrive`]: a command held from outside (the Gymnasium environment's
//!   action) made a torque in Rust at each update: the torque itself, the torque on the prior's
//!   gravity, a joint-velocity loop on the prior's model at the physics rate, or a residual on
//!   the scenario's own controller;
//! - [`batch::BatchSimulation`]: N such runs with external drives stepped together in parallel
//!   (rayon, the GIL released), writing observations, rewards and terminations into NumPy
//!   arrays the caller owns: the Rust half of the Gymnasium vector environment;
//! - [`camera_image::FrameRenderer`]: the true camera's rendered image of the current state
//!   (`Simulation.camera_image`), resized by the `image` crate;
//! - [`benchmark::Benchmark`]: a benchmark suite's tasks, scored with a Rust controller file in
//!   parallel or with a Python controller, by the CLI's scoring code;
//! - [`sweep::SweepPlan`]: `testbed sweep`'s specification, prepared by the testbed's own code,
//!   one run at a time (the Python side runs them as Ray tasks).
//!
//! Every error reaches Python as an exception ([`IbuvsError`]) with the testbed's message (file,
//! field, reason); pyo3 turns a panic into `pyo3_runtime.PanicException` at the boundary.
#![warn(missing_docs)]

use pyo3::prelude::*;

pub mod batch;
pub mod benchmark;
pub mod camera_image;
pub mod controller;
pub mod overrides;
pub mod sim;
pub mod sweep;
pub mod trace;

pyo3::create_exception!(
    _ibuvs,
    IbuvsError,
    pyo3::exceptions::PyException,
    "An error of the testbed: a scenario file or field, an override, a sweep specification."
);

/// An anyhow error as an [`IbuvsError`] with its whole chain (`file: field: reason`).
pub fn to_py_err(e: anyhow::Error) -> PyErr {
    IbuvsError::new_err(format!("{e:#}"))
}

/// A serde value as the Python object `json.loads` makes of its JSON (NaN and ±∞ become `None`,
/// as in the CLI's `--summary-json`).
pub fn to_python<'py>(
    py: Python<'py>,
    value: &impl serde::Serialize,
) -> PyResult<Bound<'py, PyAny>> {
    let text = serde_json::to_string(value)
        .map_err(|e| IbuvsError::new_err(format!("cannot serialise: {e}")))?;
    py.import("json")?.call_method1("loads", (text,))
}

/// The module.
#[pymodule]
fn _ibuvs(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("IbuvsError", m.py().get_type::<IbuvsError>())?;
    m.add("CONVERGENCE_PX", testbed::sim::CONVERGENCE_PX)?;
    m.add_class::<sim::Simulation>()?;
    m.add_class::<batch::BatchSimulation>()?;
    m.add_class::<controller::ControlInput>()?;
    m.add_class::<controller::Kinematics>()?;
    m.add_class::<controller::RustController>()?;
    m.add_class::<sweep::SweepPlan>()?;
    m.add_class::<benchmark::Benchmark>()?;
    m.add_function(wrap_pyfunction!(sweep::param_keys, m)?)?;
    m.add_function(wrap_pyfunction!(repo_root, m)?)?;
    Ok(())
}

/// The repository root the scenarios are found under (`$IBUVS_ROOT`, else the directory with
/// `scenarios/` and `assets/` at or above the current one, else the source tree it was built
/// from).
#[pyfunction]
fn repo_root() -> String {
    testbed::repo_root().display().to_string()
}
