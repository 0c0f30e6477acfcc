use thiserror::Error;

/// A failure that stops the run (a controller never hands the plant a NaN).
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ControlError {
    /// A computed quantity is NaN or infinite.
    #[error("controller `{controller}` at t = {t:.4} s: {quantity} is not finite ({diagnosis})")]
    NotFinite {
        /// Controller name.
        controller: String,
        /// Simulated time.
        t: f64,
        /// Which quantity.
        quantity: &'static str,
        /// What was going on (condition number, depths, error norm).
        diagnosis: String,
    },
    /// The input does not fit the controller (wrong number of joints or features).
    #[error("controller `{controller}`: {reason}")]
    BadInput {
        /// Controller name.
        controller: String,
        /// What is wrong.
        reason: String,
    },
    /// A gain or configuration value is out of range.
    #[error("controller config: `{field}` {reason}")]
    BadConfig {
        /// Field name.
        field: String,
        /// Why.
        reason: String,
    },
}
