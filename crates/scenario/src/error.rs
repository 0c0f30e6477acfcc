use std::path::PathBuf;

use thiserror::Error;

/// Why a scenario cannot be run; every variant names the file.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ScenarioError {
    /// No such scenario.
    #[error(
        "scenario `{name}` not found (looked for {looked_in:?}); `testbed list` shows the scenarios"
    )]
    NotFound {
        /// Name or path given.
        name: String,
        /// Paths tried.
        looked_in: Vec<PathBuf>,
    },
    /// The file cannot be read.
    #[error("{file}: cannot read: {reason}")]
    Io {
        /// File.
        file: PathBuf,
        /// OS reason.
        reason: String,
    },
    /// TOML syntax, a missing field, a wrong type or an unknown key (the parser names the key and
    /// its line).
    #[error("{file}: {reason}")]
    Parse {
        /// File.
        file: PathBuf,
        /// Parser message with the field and line.
        reason: String,
    },
    /// A field parsed but its value is not acceptable.
    #[error("{file}: field `{field}`: {reason}")]
    Invalid {
        /// File.
        file: PathBuf,
        /// Dotted field path.
        field: String,
        /// Why.
        reason: String,
    },
}
