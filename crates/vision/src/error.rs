//! The crate's one error enum: every variant names what failed (file, field) and why.

use std::path::PathBuf;

use vs_robot::RobotModelError;

/// Why a rotation given as three rows was refused by [`crate::rotation_from_rows`].
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum RotationError {
    /// An entry is NaN or infinite.
    #[error("entry [{row}][{col}] is not a finite number ({value})")]
    NotFinite {
        /// Row index (0-based).
        row: usize,
        /// Column index (0-based).
        col: usize,
        /// The offending value.
        value: f64,
    },
    /// RᵀR is too far from the identity to be a rounded rotation.
    #[error(
        "not a rotation: max |RᵀR − I| = {deviation:.4} exceeds the tolerance {tolerance} \
         (rows {rows:?})"
    )]
    NotOrthonormal {
        /// max over entries of |RᵀR − I|.
        deviation: f64,
        /// The tolerance it was checked against.
        tolerance: f64,
        /// The rows as given.
        rows: [[f64; 3]; 3],
    },
    /// det R < 0: a reflection, not a rotation.
    #[error("not a rotation: det = {det:.4} < 0 (a reflection; rows {rows:?})")]
    Reflection {
        /// The determinant.
        det: f64,
        /// The rows as given.
        rows: [[f64; 3]; 3],
    },
}

/// Errors of the vision crate.
#[derive(Debug, thiserror::Error)]
pub enum VisionError {
    /// A file could not be read.
    #[error("{path}: cannot read: {reason}")]
    Io {
        /// File that failed.
        path: PathBuf,
        /// The operating system's reason.
        reason: String,
    },
    /// The TOML is malformed, has an unknown field, misses a field or has a wrong type (the
    /// parser's message names the field and the line).
    #[error("{source_name}: {reason}")]
    Parse {
        /// File (or label) being parsed.
        source_name: String,
        /// Parser message.
        reason: String,
    },
    /// A value parsed but is out of range.
    #[error("{source_name}: field `{field}`: {reason}")]
    Invalid {
        /// File (or label) the value came from.
        source_name: String,
        /// Dotted path of the field (`fx`, `features[2].position`, `setup[1].camera_from_tool`).
        field: String,
        /// What is wrong.
        reason: String,
    },
    /// A rotation field is not a (rounded) rotation.
    #[error("{source_name}: field `{field}`: {source}")]
    Rotation {
        /// File (or label) the rotation came from.
        source_name: String,
        /// Dotted path of the field.
        field: String,
        /// What is wrong with it.
        #[source]
        source: Box<RotationError>,
    },
    /// The robot model refused the call (wrong number of joint values, …).
    #[error(transparent)]
    Robot(#[from] RobotModelError),
    /// Input vector of the wrong length.
    #[error("expected {expected} values for `{what}`, got {got}")]
    LengthMismatch {
        /// What was passed.
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Actual length.
        got: usize,
    },
}

impl VisionError {
    pub(crate) fn invalid(
        source_name: &str,
        field: impl Into<String>,
        reason: impl Into<String>,
    ) -> Self {
        Self::Invalid {
            source_name: source_name.to_string(),
            field: field.into(),
            reason: reason.into(),
        }
    }
}

/// Reads a whole file, mapping the failure to [`VisionError::Io`].
pub(crate) fn read_file(path: &std::path::Path) -> Result<String, VisionError> {
    std::fs::read_to_string(path).map_err(|e| VisionError::Io {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })
}

/// Parses TOML into a raw serde struct, mapping the failure to [`VisionError::Parse`].
pub(crate) fn parse_toml<T: serde::de::DeserializeOwned>(
    text: &str,
    source_name: &str,
) -> Result<T, VisionError> {
    toml::from_str(text).map_err(|e| VisionError::Parse {
        source_name: source_name.to_string(),
        reason: e.to_string().trim_end().to_string(),
    })
}

/// Checks that `v` is finite and positive.
pub(crate) fn positive(source_name: &str, field: &str, v: f64) -> Result<f64, VisionError> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(VisionError::invalid(
            source_name,
            field,
            format!("must be a finite positive number, got {v}"),
        ))
    }
}

/// Checks that `v` is finite.
pub(crate) fn finite(source_name: &str, field: &str, v: f64) -> Result<f64, VisionError> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(VisionError::invalid(
            source_name,
            field,
            format!("must be a finite number, got {v}"),
        ))
    }
}
