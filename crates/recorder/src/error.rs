//! The crate's error type.

use std::path::PathBuf;

/// Everything that can go wrong while recording.
///
/// Every variant that touches the file system names the file concerned.
#[derive(Debug, thiserror::Error)]
pub enum RecorderError {
    /// An I/O operation on `path` failed.
    #[error("I/O error while {action} {path}: {source}")]
    Io {
        /// What was being done, e.g. "creating" or "renaming to".
        action: &'static str,
        /// The file concerned.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },

    /// A CSV row did not have as many cells as the header has columns.
    #[error("row {row} of {path} has {got} values but the header has {expected} columns")]
    RowLength {
        /// The trace file (final name, without the `.partial` suffix).
        path: PathBuf,
        /// Zero-based index of the offending data row.
        row: u64,
        /// Number of columns in the header.
        expected: usize,
        /// Number of values passed.
        got: usize,
    },

    /// A CSV column name contains a character that would break the CSV layout.
    #[error("column name {name:?} of {path} contains a comma, quote or line break")]
    BadColumnName {
        /// The trace file (final name).
        path: PathBuf,
        /// The offending column name.
        name: String,
    },

    /// Serialising JSON for `path` failed.
    #[error("failed to serialise JSON for {path}: {source}")]
    Json {
        /// The JSON file concerned.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: serde_json::Error,
    },

    /// Creating the `.rrd` file sink at `path` failed.
    #[error("failed to create the Rerun recording file {path}: {source}")]
    RerunSave {
        /// The `.rrd` file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: rerun::RecordingStreamError,
    },

    /// The Rerun application id is invalid (empty).
    #[error("invalid Rerun application id {id:?}")]
    BadApplicationId {
        /// The id given.
        id: String,
    },

    /// Connecting to a Rerun viewer at `url` failed (e.g. a malformed URL).
    #[error("failed to connect to the Rerun viewer at {url}: {source}")]
    RerunConnect {
        /// The gRPC URL.
        url: String,
        /// The underlying error.
        #[source]
        source: rerun::RecordingStreamError,
    },

    /// The gRPC server of [`crate::RerunSink::Serve`] cannot listen at `addr` (the port is in
    /// use, e.g. by a viewer or another served run, or needs privileges).
    #[error(
        "cannot serve the Rerun recording on {addr}: {source} (choose another port: the CLI's --serve-port, Python's serve_port=; or stop what listens there)"
    )]
    ServeBind {
        /// The address asked for.
        addr: String,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },

    /// A memory limit for the served recording that Rerun cannot read.
    #[error(
        "memory limit {limit:?} of the served Rerun recording: {message} (e.g. \"1GiB\", \"500MB\", \"25%\", \"unlimited\")"
    )]
    BadMemoryLimit {
        /// The limit given.
        limit: String,
        /// Rerun's parse error.
        message: String,
    },

    /// Logging to the recording stream failed (serialisation of an archetype).
    #[error("failed to log {entity} to Rerun: {source}")]
    RerunLog {
        /// Entity path that was being logged.
        entity: String,
        /// The underlying error.
        #[source]
        source: rerun::RecordingStreamError,
    },

    /// A camera image whose byte count does not match its size.
    #[error("{0}")]
    BadImage(String),

    /// Flushing the recording sink failed or timed out.
    #[error("failed to flush the Rerun sink ({sink}): {message}")]
    RerunFlush {
        /// Human-readable description of the sink (file path or URL).
        sink: String,
        /// The flush error.
        message: String,
    },
}
