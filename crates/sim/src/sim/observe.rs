//! Observers: what watches a run (trace, Rerun, samples, recorded inputs) without being part of
//! it. An observer sees the models and the state after the step's actuation, before the plant
//! integrates it; it cannot change the simulation.

use std::any::Any;

use anyhow::Result;

use super::state::{Models, SimState};
use crate::summary::Summary;

/// What happened in the step an observer is shown.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepEvent {
    /// The step's index.
    pub step: u64,
    /// Its time (s).
    pub t: f64,
    /// The controller was updated at this step (a new torque is held from now).
    pub control_updated: bool,
    /// The truth (desired trajectory, true projection, error) was evaluated at this step.
    pub truth_fresh: bool,
    /// A camera frame was captured at this step.
    pub frame_captured: bool,
}

/// Something that watches a run. Every method but [`Observer::observe`] has a default. `Send`,
/// so that a simulation with its observers can be stepped on another thread (the Python batch
/// of the vector environment steps its simulations in parallel).
pub trait Observer: Any + Send {
    /// Once, before the first step it sees (also when attached to a resumed state).
    fn start(&mut self, _models: &Models, _state: &SimState) -> Result<()> {
        Ok(())
    }

    /// Whether it needs the truth evaluated at `step` even when no control update is due (the
    /// truth stage runs at every control update anyway).
    fn wants_truth(&self, _step: u64) -> bool {
        false
    }

    /// Every step, after actuation and before integration.
    fn observe(&mut self, models: &Models, state: &SimState, event: &StepEvent) -> Result<()>;

    /// Once, when the run ends, with its summary (complete or not) to add to.
    fn finish(
        &mut self,
        _models: &Models,
        _state: &SimState,
        _summary: &mut Summary,
    ) -> Result<()> {
        Ok(())
    }
}
