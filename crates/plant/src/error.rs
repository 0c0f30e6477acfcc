use thiserror::Error;

/// What can go wrong building or driving the plant.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum PlantError {
    /// A vector has the wrong length for this robot.
    #[error("plant: `{what}` has {got} entries, the robot has {expected} joints")]
    DofMismatch {
        /// Which input.
        what: &'static str,
        /// Number of joints.
        expected: usize,
        /// Entries given.
        got: usize,
    },
    /// A number that must be finite is not (NaN never reaches the multibody).
    #[error("plant: `{what}`[{index}] is not finite ({value})")]
    NotFinite {
        /// Which input.
        what: &'static str,
        /// Joint index.
        index: usize,
        /// The value.
        value: f64,
    },
    /// A configuration value is out of range.
    #[error("plant config: `{field}` {reason}")]
    BadConfig {
        /// Field name.
        field: &'static str,
        /// Why.
        reason: String,
    },
    /// `set_state` would put a joint outside its enforced position limits (by more than
    /// [`crate::SET_STATE_LIMIT_MARGIN`]), where rapier's limit constraint would fling it back.
    #[error(
        "plant: joint {joint} set to q = {q} rad, outside its position limits [{lower}, {upper}] \
         rad, which the plant enforces"
    )]
    OutsidePositionLimits {
        /// Joint index.
        joint: usize,
        /// The position asked for (rad).
        q: f64,
        /// Lower limit (rad).
        lower: f64,
        /// Upper limit (rad).
        upper: f64,
    },
    /// The multibody state left the finite numbers (the simulation diverged).
    #[error("plant: the multibody state is no longer finite at t = {t} s (joint {joint})")]
    Diverged {
        /// Simulated time.
        t: f64,
        /// First joint found non-finite.
        joint: usize,
    },
}
