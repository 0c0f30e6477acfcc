//! Joint limits: the URDF position limits the multibody enforces and the velocity limits it
//! monitors, with what happened to each joint since the plant was built.

use vs_robot::{JointKind, RobotModel};

/// Tolerance (rad) within which a joint counts as at its position limit: a joint held against
/// a limit by rapier's constraint sits on it to about this (see `tests/plant_limits.rs`).
pub const POSITION_LIMIT_TOLERANCE: f64 = 1e-4;

/// Where a joint is against its position limits.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum PositionLimit {
    /// Inside the limits by more than [`POSITION_LIMIT_TOLERANCE`], or a continuous joint.
    #[default]
    Inside,
    /// At or below the lower limit (within the tolerance).
    Lower,
    /// At or above the upper limit (within the tolerance).
    Upper,
}

impl PositionLimit {
    /// −1 at the lower limit, +1 at the upper, 0 inside: a number for a trace column.
    pub fn sign(self) -> i8 {
        match self {
            Self::Inside => 0,
            Self::Lower => -1,
            Self::Upper => 1,
        }
    }
}

/// One joint's limit state after the last step (or the last `set_state`).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct JointLimitState {
    /// Against a position limit or not.
    pub position: PositionLimit,
    /// |q̇| above the URDF velocity limit.
    pub over_velocity: bool,
}

impl JointLimitState {
    /// At a position limit or over the velocity limit.
    pub fn any(&self) -> bool {
        self.position != PositionLimit::Inside || self.over_velocity
    }
}

/// What one joint did against its limits, counted over the physics steps since the plant was
/// built (states set with `set_state` are not counted, only the steps after them).
#[derive(Clone, Debug, PartialEq)]
pub struct JointLimitReport {
    /// URDF joint name.
    pub name: String,
    /// URDF position limits [lower, upper] (rad); `None` for a continuous joint.
    pub position_limits: Option<[f64; 2]>,
    /// URDF velocity limit (rad/s).
    pub velocity_limit: f64,
    /// Steps that ended with the joint at (or past) a position limit.
    pub steps_at_position_limit: u64,
    /// Simulated time (s) at the end of the first such step.
    pub first_at_position_limit: Option<f64>,
    /// Largest excursion past a position limit seen at the end of a step (rad), 0 when never past.
    pub max_position_excess: f64,
    /// Steps that ended with |q̇| above the velocity limit.
    pub steps_over_velocity_limit: u64,
    /// Simulated time (s) at the end of the first such step.
    pub first_over_velocity_limit: Option<f64>,
    /// Largest |q̇| seen at the end of a step (rad/s).
    pub max_abs_velocity: f64,
}

impl JointLimitReport {
    /// Whether the joint ever reached a position limit or exceeded its velocity limit.
    pub fn any(&self) -> bool {
        self.steps_at_position_limit > 0 || self.steps_over_velocity_limit > 0
    }
}

/// Every joint's [`JointLimitReport`].
#[derive(Clone, Debug, PartialEq)]
pub struct LimitReport {
    /// Whether rapier enforced the position limits (`PlantConfig::enforce_position_limits`).
    pub position_limits_enforced: bool,
    /// Physics steps observed.
    pub steps: u64,
    /// One entry per joint, in joint order.
    pub joints: Vec<JointLimitReport>,
}

impl LimitReport {
    /// Whether any joint ever reached a position limit or exceeded its velocity limit.
    pub fn any(&self) -> bool {
        self.joints.iter().any(JointLimitReport::any)
    }

    /// Joint-steps at a position limit, all joints together.
    pub fn steps_at_position_limit(&self) -> u64 {
        self.joints.iter().map(|j| j.steps_at_position_limit).sum()
    }

    /// Joint-steps over the velocity limit, all joints together.
    pub fn steps_over_velocity_limit(&self) -> u64 {
        self.joints
            .iter()
            .map(|j| j.steps_over_velocity_limit)
            .sum()
    }
}

impl std::fmt::Display for LimitReport {
    /// One line per joint that met a limit, or one line saying none did.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let enforced = if self.position_limits_enforced {
            "enforced"
        } else {
            "not enforced"
        };
        if !self.any() {
            return write!(
                f,
                "no joint reached a position limit ({enforced}) or its velocity limit in {} steps",
                self.steps
            );
        }
        let mut first = true;
        for j in self.joints.iter().filter(|j| j.any()) {
            if !first {
                writeln!(f)?;
            }
            first = false;
            write!(f, "{}:", j.name)?;
            if let (Some(t), Some([lo, hi])) = (j.first_at_position_limit, j.position_limits) {
                write!(
                    f,
                    " {} steps at a position limit [{lo}, {hi}] rad ({enforced}; first at {t:.3} s, \
                     max excess {:.2e} rad)",
                    j.steps_at_position_limit, j.max_position_excess
                )?;
            }
            if let Some(t) = j.first_over_velocity_limit {
                write!(
                    f,
                    " {} steps over the velocity limit {} rad/s (first at {t:.3} s, peak {:.3} rad/s)",
                    j.steps_over_velocity_limit, j.velocity_limit, j.max_abs_velocity
                )?;
            }
        }
        Ok(())
    }
}

/// The per-step check: allocation-free, a few comparisons per joint.
#[derive(Clone, Debug)]
pub(crate) struct LimitMonitor {
    report: LimitReport,
    state: Vec<JointLimitState>,
}

impl LimitMonitor {
    pub(crate) fn new(model: &RobotModel, enforced: bool) -> Self {
        let joints = model
            .joints
            .iter()
            .map(|j| JointLimitReport {
                name: j.name.clone(),
                position_limits: match j.kind {
                    JointKind::Revolute { lower, upper } => Some([lower, upper]),
                    JointKind::Continuous => None,
                },
                velocity_limit: j.velocity_limit,
                steps_at_position_limit: 0,
                first_at_position_limit: None,
                max_position_excess: 0.0,
                steps_over_velocity_limit: 0,
                first_over_velocity_limit: None,
                max_abs_velocity: 0.0,
            })
            .collect();
        Self {
            report: LimitReport {
                position_limits_enforced: enforced,
                steps: 0,
                joints,
            },
            state: vec![JointLimitState::default(); model.dof()],
        }
    }

    /// Joint `j`'s state at (q, q̇) and its excursion past a limit (rad, 0 inside).
    fn classify(&self, j: usize, q: f64, dq: f64) -> (JointLimitState, f64) {
        let r = &self.report.joints[j];
        let (position, excess) = match r.position_limits {
            Some([lo, hi]) => {
                let excess = (lo - q).max(q - hi).max(0.0);
                let side = if q <= lo + POSITION_LIMIT_TOLERANCE {
                    PositionLimit::Lower
                } else if q >= hi - POSITION_LIMIT_TOLERANCE {
                    PositionLimit::Upper
                } else {
                    PositionLimit::Inside
                };
                (side, excess)
            }
            None => (PositionLimit::Inside, 0.0),
        };
        let state = JointLimitState {
            position,
            over_velocity: dq.abs() > r.velocity_limit,
        };
        (state, excess)
    }

    /// Updates joint `j`'s state without counting (after `set_state`).
    pub(crate) fn refresh(&mut self, j: usize, q: f64, dq: f64) {
        self.state[j] = self.classify(j, q, dq).0;
    }

    /// Counts one step: call once per step, for every joint, then [`Self::end_step`].
    pub(crate) fn observe(&mut self, j: usize, q: f64, dq: f64, t: f64) {
        let (state, excess) = self.classify(j, q, dq);
        self.state[j] = state;
        let r = &mut self.report.joints[j];
        if state.position != PositionLimit::Inside {
            r.steps_at_position_limit += 1;
            r.first_at_position_limit.get_or_insert(t);
        }
        r.max_position_excess = r.max_position_excess.max(excess);
        if state.over_velocity {
            r.steps_over_velocity_limit += 1;
            r.first_over_velocity_limit.get_or_insert(t);
        }
        r.max_abs_velocity = r.max_abs_velocity.max(dq.abs());
    }

    pub(crate) fn end_step(&mut self) {
        self.report.steps += 1;
    }

    pub(crate) fn state(&self) -> &[JointLimitState] {
        &self.state
    }

    pub(crate) fn report(&self) -> &LimitReport {
        &self.report
    }

    /// Position limits of joint `j`, when it has them.
    pub(crate) fn position_limits(&self, j: usize) -> Option<[f64; 2]> {
        self.report.joints[j].position_limits
    }
}
