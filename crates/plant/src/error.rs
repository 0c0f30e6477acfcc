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
    /// The multibody state left the finite numbers (the simulation diverged).
    #[error("plant: the multibody state is no longer finite at t = {t} s (joint {joint})")]
    Diverged {
        /// Simulated time.
        t: f64,
        /// First joint found non-finite.
        joint: usize,
    },
}
