//! The simulation loop of the testbed: the paper's Fig. 2 wired into one run. A scenario is
//! compiled once into immutable [`Models`] ([`setup`], with the controller registry of
//! [`controllers`] and the conversions of [`compile`]); a run is a cloneable [`SimState`]
//! stepped by [`Simulation`] through named stages ([`sim`]), with the faults as wrappers around
//! the plant and the camera ([`faults`]), the [`watchdog`] as one stage, and [`sim::Observer`]s
//! watching. The studies, the bench, the CLI and the Python package (the `testbed` and
//! `vs-python` crates) all drive this one loop; nothing here records or prints.
#![warn(missing_docs)]

pub mod chatter;
pub mod compile;
pub mod controllers;
pub mod faults;
pub mod period2;
pub mod rendered;
pub mod setup;
pub mod sim;
pub mod summary;
pub mod trajectory;
pub mod watchdog;

pub use controllers::ControllerRegistry;
pub use sim::{Models, SimOptions, SimState, Simulation, StepStatus};
pub use summary::Summary;
