//! The stage timer of [`super::Simulation::step`]: each named stage charges its own time, and
//! nothing reads the clock unless profiling is on.

use std::time::Instant;

/// The stages of one physics step, in [`StageTimes::ns`] order; the last one is the rest of
/// the wall time (loop, observers' bookkeeping outside their stage).
pub const STAGES: [&str; 9] = [
    "sense: encoders (q, q̇)",
    "check: the watchdog (state, energy, pixels, command)",
    "sense: camera (occlusion rays + sensor, poll)",
    "truth: y_d(t) + true projection",
    "control: controller update",
    "actuate: torque apply + clamp, plant faults",
    "evaluate: Lyapunov check (52)",
    "record: observers (trace, Rerun, samples)",
    "integrate: plant step (rapier)",
];

/// Index of each stage in [`STAGES`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(usize)]
pub enum Stage {
    /// Encoders.
    Encoders = 0,
    /// Watchdog on q, q̇ and the energy.
    Check = 1,
    /// Camera frame and delivery.
    Camera = 2,
    /// Desired trajectory and true projection.
    Truth = 3,
    /// Controller update.
    Control = 4,
    /// Torque to the plant, fault injection.
    Actuate = 5,
    /// Lyapunov function (52).
    Lyapunov = 6,
    /// Observers.
    Record = 7,
    /// rapier step.
    Integrate = 8,
}

/// Index of the plant step in [`STAGES`].
pub const PLANT_STAGE: usize = Stage::Integrate as usize;

/// Time spent per stage over a profiled run.
#[derive(Clone, Debug, Default)]
pub struct StageTimes {
    /// Nanoseconds per stage ([`STAGES`]), then the rest of the wall time.
    pub ns: [f64; STAGES.len() + 1],
    /// Calls per stage, then the steps.
    pub calls: [u64; STAGES.len() + 1],
    /// Physics steps.
    pub steps: u64,
    /// Simulated time (s).
    pub simulated_s: f64,
    /// Wall time of the loop (s).
    pub wall_s: f64,
}

impl StageTimes {
    /// Name of entry `k` of [`Self::ns`].
    pub fn name(k: usize) -> &'static str {
        STAGES
            .get(k)
            .copied()
            .unwrap_or("other (loop, bookkeeping)")
    }

    /// Adds another run's times.
    pub fn add(&mut self, other: &StageTimes) {
        for k in 0..self.ns.len() {
            self.ns[k] += other.ns[k];
            self.calls[k] += other.calls[k];
        }
        self.steps += other.steps;
        self.simulated_s += other.simulated_s;
        self.wall_s += other.wall_s;
    }
}

/// Charges wall time to stages; does nothing (no clock read) unless on.
#[derive(Debug)]
pub(crate) struct StageClock {
    times: Option<(Instant, StageTimes)>,
}

impl StageClock {
    pub(crate) fn new(on: bool) -> Self {
        Self {
            times: on.then(|| (Instant::now(), StageTimes::default())),
        }
    }

    /// Restarts the mark without charging anyone.
    pub(crate) fn mark(&mut self) {
        if let Some((m, _)) = &mut self.times {
            *m = Instant::now();
        }
    }

    /// Charges the time since the mark to `stage` (a call if `count`).
    pub(crate) fn lap(&mut self, stage: Stage, count: bool) {
        if let Some((m, st)) = &mut self.times {
            let now = Instant::now();
            st.ns[stage as usize] += (now - *m).as_nanos() as f64;
            st.calls[stage as usize] += u64::from(count);
            *m = now;
        }
    }

    /// The times so far, the rest of `wall` charged to "other".
    pub(crate) fn report(&self, wall: f64, steps: u64, simulated_s: f64) -> Option<StageTimes> {
        self.times.as_ref().map(|(_, st)| {
            let mut st = st.clone();
            st.wall_s = wall;
            st.steps = steps;
            st.simulated_s = simulated_s;
            let staged: f64 = st.ns[..STAGES.len()].iter().sum();
            st.ns[STAGES.len()] = (wall * 1e9 - staged).max(0.0);
            st.calls[STAGES.len()] = steps;
            st
        })
    }
}
