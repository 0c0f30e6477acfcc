use std::path::PathBuf;

/// Why a robot description could not be turned into a [`crate::RobotModel`].
#[derive(Debug, thiserror::Error)]
pub enum RobotModelError {
    /// The file could not be read.
    #[error("{path}: cannot read robot description: {reason}")]
    Io {
        /// File that failed.
        path: PathBuf,
        /// The operating system's reason.
        reason: String,
    },
    /// The XML is not a URDF urdf-rs can parse.
    #[error("{source_name}: not a valid URDF: {reason}")]
    Parse {
        /// File (or label) being parsed.
        source_name: String,
        /// Parser message.
        reason: String,
    },
    /// The joints do not form one serial chain from a single root.
    #[error("{source_name}: not a serial chain: {reason}")]
    NotSerialChain {
        /// File being parsed.
        source_name: String,
        /// What breaks the chain.
        reason: String,
    },
    /// A joint type the model does not support.
    #[error(
        "{source_name}: joint `{joint}` has unsupported type {joint_type} (revolute, continuous or fixed only)"
    )]
    UnsupportedJoint {
        /// File being parsed.
        source_name: String,
        /// Joint name.
        joint: String,
        /// The URDF type.
        joint_type: String,
    },
    /// A moving link has no (or a non-physical) inertial.
    #[error("{source_name}: link `{link}`: {reason}")]
    BadInertial {
        /// File being parsed.
        source_name: String,
        /// Link name.
        link: String,
        /// What is wrong.
        reason: String,
    },
    /// A number is NaN, infinite or out of range.
    #[error("{source_name}: {element} `{name}`, field `{field}`: {reason}")]
    BadNumber {
        /// File being parsed.
        source_name: String,
        /// `joint` or `link`.
        element: &'static str,
        /// Element name.
        name: String,
        /// Field name.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// The capsule sidecar beside a URDF (`<stem>.capsules.toml`) is unreadable or wrong.
    #[error("{path}: capsule sidecar, field `{field}`: {reason}")]
    Sidecar {
        /// The sidecar file.
        path: PathBuf,
        /// The field at fault, as `capsule[<index from 0>].<key>` (or `(syntax)`, `(file)`).
        field: String,
        /// What is wrong.
        reason: String,
    },
    /// The chain has no moving joint.
    #[error("{source_name}: the chain has no revolute or continuous joint")]
    NoJoints {
        /// File being parsed.
        source_name: String,
    },
    /// Input vector of the wrong length.
    #[error("expected {expected} values for `{what}`, got {got}")]
    DofMismatch {
        /// What was passed.
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Actual length.
        got: usize,
    },
}
