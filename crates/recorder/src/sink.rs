//! Where a [`crate::RerunRecorder`] sends its data.

use std::path::PathBuf;

/// Destination of the Rerun recording.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum RerunSink {
    /// Spawn a native `rerun` viewer process (found on `PATH`) and stream to it.
    ///
    /// If the viewer cannot be spawned (typically: no `rerun` binary on `PATH`),
    /// the recorder falls back to saving an `.rrd` file at the fallback path given
    /// to [`crate::RerunRecorder::new`] and returns a notice saying so; it never fails.
    Spawn,
    /// Stream to an already running viewer at a gRPC URL such as
    /// `rerun+http://127.0.0.1:9876/proxy`.
    Connect {
        /// gRPC proxy URL of the viewer.
        url: String,
    },
    /// Host Rerun's gRPC server in this process (the SDK's `serve_grpc`) and stream to it: a
    /// viewer on this or another machine connects to it (`rerun --connect
    /// rerun+http://127.0.0.1:PORT/proxy`, through `ssh -L PORT:localhost:PORT user@server`
    /// from a laptop), whenever it likes: the server keeps the data (up to the memory limit) and
    /// runs until the process exits, shared by every later recording of the process at the same
    /// address ([`crate::ServeOptions`]). Fails, rather than falling back, when the port cannot
    /// be bound.
    Serve(crate::ServeOptions),
    /// Write an `.rrd` file at `path` (complete and valid once the recorder is finished or dropped).
    Save {
        /// Output `.rrd` file.
        path: PathBuf,
    },
    /// Record nothing: every logging call returns immediately.
    #[default]
    Disabled,
}

impl RerunSink {
    /// `false` only for [`RerunSink::Disabled`].
    pub fn is_enabled(&self) -> bool {
        !matches!(self, Self::Disabled)
    }
}
