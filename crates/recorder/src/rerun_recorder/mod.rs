//! The Rerun recorder: live viewer or `.rrd` file.

use std::collections::{HashMap, VecDeque};
use std::net::{TcpStream, ToSocketAddrs as _};
use std::path::{Path, PathBuf};
use std::time::Duration;

use nalgebra::Point3;
use rerun::{
    Asset3D, Boxes3D, Capsules3D, Ellipsoids3D, FillMode, LineStrips2D, LineStrips3D, Pinhole,
    Points2D, Points3D, RecordingStream, RecordingStreamBuilder, Scalars, SeriesLines, Transform3D,
    ViewCoordinates,
};

use crate::convert::{capsule_frame, p2, p3, quat, transform, v3};
use crate::{
    FeatureView, LinkMesh, Primitive, RecorderError, RerunSink, SceneFrame, SeriesFrame,
    StaticScene,
};

/// Entity paths and the timeline used by [`RerunRecorder`].
///
/// Public so that tools reading an `.rrd` (and the tests) do not hard-code strings.
pub mod entity;
mod frame_log;
mod image_log;
mod static_log;

use entity::*;

/// Default number of points kept per feature trail.
pub const DEFAULT_TRAIL_LENGTH: usize = 150;

/// A trail point is added only when the feature moved at least this far (pixels), so a
/// converged run stops re-logging its trails.
const TRAIL_MIN_STEP_PX: f32 = 0.25;

/// Distance of the drawn image plane from the camera centre (metres), so the frustum is visible
/// without hiding the board.
const IMAGE_PLANE_DISTANCE_M: f32 = 0.1;

/// Bound on the final flush of a live (gRPC) stream, so a closed viewer cannot hang `finish`.
const GRPC_FLUSH_TIMEOUT: Duration = Duration::from_secs(10);

/// How long a spawned viewer may take to listen on its port (a cold start from pip's wrapper
/// takes a few seconds).
const VIEWER_BIND_TIMEOUT: Duration = Duration::from_secs(15);

/// How long to keep waiting for the port after the spawned process exited.
const VIEWER_GRACE_AFTER_EXIT: Duration = Duration::from_millis(1500);

/// Bound on the reachability probe of a [`RerunSink::Connect`] URL.
const CONNECT_PROBE_TIMEOUT: Duration = Duration::from_secs(1);

/// Used for features that the board does not colour.
const PALETTE: [[u8; 3]; 8] = [
    [230, 25, 75],
    [60, 180, 75],
    [0, 130, 200],
    [245, 130, 48],
    [145, 30, 180],
    [70, 240, 240],
    [240, 50, 230],
    [210, 245, 60],
];

const LINK_COLORS: [[u8; 3]; 2] = [[170, 170, 180], [110, 110, 125]];
const BOARD_COLOR: [u8; 3] = [45, 45, 50];
const OBSTACLE_COLOR: [u8; 4] = [200, 90, 60, 150];
const TRUE_COLOR: [u8; 3] = [255, 255, 255];
const HIDDEN_COLOR: [u8; 3] = [128, 128, 128];

/// Records a run to Rerun: a spawned viewer, a running viewer, a gRPC server of this process, an
/// `.rrd` file, or nothing.
///
/// Logging errors are returned, never panicked on; with [`RerunSink::Disabled`] every method
/// returns `Ok(())` at once without touching its argument.
#[derive(Debug)]
pub struct RerunRecorder {
    inner: Option<Box<Inner>>,
}

#[derive(Debug)]
struct Inner {
    rec: RecordingStream,
    /// Human-readable sink, for error messages.
    sink: String,
    /// `Some` when writing a file (requested or fallback).
    rrd_path: Option<PathBuf>,
    /// `Some` when served ([`RerunSink::Serve`]): the options, and whether this recorder started
    /// the server (`false`: an earlier recording of the process did).
    served: Option<(crate::ServeOptions, bool)>,
    trail_length: usize,
    /// Entity path per link (from [`StaticScene::link_shapes`], extended on demand).
    link_paths: Vec<String>,
    feature_colors: Vec<[u8; 3]>,
    trails: Vec<VecDeque<[f32; 2]>>,
    last_measured: Vec<Option<[f32; 2]>>,
    /// Series entity → number of line names logged for it (names are static, logged once).
    series_names: HashMap<String, usize>,
}

impl RerunRecorder {
    /// Opens the recording and sends the default viewer layout.
    ///
    /// The notice is `Some` when the requested live sink was unusable and the recording goes to
    /// `fallback_rrd` instead: [`RerunSink::Spawn`] when no viewer can be spawned (no `rerun`
    /// on `PATH`), [`RerunSink::Connect`] when nothing listens at the URL. Errors: a malformed
    /// Connect URL, an `.rrd` file that cannot be created, a [`RerunSink::Serve`] port that
    /// cannot be bound or a memory limit that cannot be read.
    pub fn new(
        sink: RerunSink,
        application_id: &str,
        fallback_rrd: &Path,
    ) -> Result<(Self, Option<String>), RecorderError> {
        if !sink.is_enabled() {
            return Ok((Self { inner: None }, None));
        }
        let app_id = rerun::ApplicationId::try_new(application_id).map_err(|_| {
            RecorderError::BadApplicationId {
                id: application_id.to_owned(),
            }
        })?;
        let builder = || {
            RecordingStreamBuilder::new(app_id.clone())
                .enabled(true) // The sink is the switch; the `RERUN` env var must not override it.
                .with_blueprint(crate::blueprint::default_blueprint())
        };
        let mut served = None;
        let (rec, sink_desc, rrd_path, notice) = match sink {
            RerunSink::Disabled => unreachable!("handled above"),
            RerunSink::Save { path } => {
                let rec = save(builder(), &path)?;
                (rec, path.display().to_string(), Some(path), None)
            }
            RerunSink::Serve(options) => {
                let (sink, started) = crate::serve::server_sink(&options)?;
                let addr = options.addr();
                let rec = builder().set_sinks(vec![sink]).map_err(|source| {
                    RecorderError::RerunConnect {
                        url: format!("rerun+http://{addr}/proxy"),
                        source,
                    }
                })?;
                served = Some((options, started));
                (rec, format!("gRPC server on {addr}"), None, None)
            }
            RerunSink::Spawn => match spawn_viewer() {
                Ok(url) => {
                    let rec = builder().connect_grpc_opts(url.clone()).map_err(|source| {
                        RecorderError::RerunConnect {
                            url: url.clone(),
                            source,
                        }
                    })?;
                    (rec, format!("spawned viewer at {url}"), None, None)
                }
                Err(why) => {
                    let rec = save(builder(), fallback_rrd)?;
                    let notice = format!(
                        "could not spawn the Rerun viewer ({why}); saving the recording to {} \
                         instead (view it with `rerun {}`; install the viewer with \
                         `pip install rerun-sdk==0.36.3`)",
                        fallback_rrd.display(),
                        fallback_rrd.display()
                    );
                    let path = fallback_rrd.to_path_buf();
                    (rec, path.display().to_string(), Some(path), Some(notice))
                }
            },
            RerunSink::Connect { url } => match probe_viewer(&url)? {
                Ok(()) => {
                    let rec = builder().connect_grpc_opts(url.clone()).map_err(|source| {
                        RecorderError::RerunConnect {
                            url: url.clone(),
                            source,
                        }
                    })?;
                    (rec, url, None, None)
                }
                Err(why) => {
                    let rec = save(builder(), fallback_rrd)?;
                    let notice = format!(
                        "no Rerun viewer reachable at {url} ({why}); saving the recording to {} \
                         instead (view it with `rerun {}`)",
                        fallback_rrd.display(),
                        fallback_rrd.display()
                    );
                    let path = fallback_rrd.to_path_buf();
                    (rec, path.display().to_string(), Some(path), Some(notice))
                }
            },
        };
        let inner = Inner {
            rec,
            sink: sink_desc,
            rrd_path,
            served,
            trail_length: DEFAULT_TRAIL_LENGTH,
            link_paths: Vec::new(),
            feature_colors: Vec::new(),
            trails: Vec::new(),
            last_measured: Vec::new(),
            series_names: HashMap::new(),
        };
        Ok((
            Self {
                inner: Some(Box::new(inner)),
            },
            notice,
        ))
    }

    /// Sets how many past measured positions each feature trail keeps (at least 2).
    #[must_use]
    pub fn with_trail_length(mut self, points: usize) -> Self {
        if let Some(inner) = &mut self.inner {
            inner.trail_length = points.max(2);
        }
        self
    }

    /// `false` for [`RerunSink::Disabled`].
    pub fn is_enabled(&self) -> bool {
        self.inner.is_some()
    }

    /// The `.rrd` file being written (requested or fallback), if any.
    pub fn rrd_path(&self) -> Option<&Path> {
        self.inner.as_ref().and_then(|i| i.rrd_path.as_deref())
    }

    /// For [`RerunSink::Serve`]: the server's options, and `true` when this recorder started the
    /// server (an earlier recording of the process at the same address started it otherwise, and
    /// its instructions were given then).
    pub fn served(&self) -> Option<(&crate::ServeOptions, bool)> {
        self.inner
            .as_ref()
            .and_then(|i| i.served.as_ref().map(|(o, started)| (o, *started)))
    }

    /// Logs what does not move (as static data): link primitives, board, camera pinhole,
    /// desired image paths, obstacles. Call once, before the first [`Self::log_scene`].
    pub fn log_static(&mut self, scene: &StaticScene) -> Result<(), RecorderError> {
        match &mut self.inner {
            None => Ok(()),
            Some(inner) => inner.log_static(scene),
        }
    }

    /// Logs one snapshot of the moving scene at time `frame.t` on the `sim_time` timeline.
    pub fn log_scene(&mut self, frame: &SceneFrame) -> Result<(), RecorderError> {
        match &mut self.inner {
            None => Ok(()),
            Some(inner) => inner.log_scene(frame),
        }
    }

    /// Logs one sample of the plotted signals (see [`SeriesFrame`] for the entity table).
    pub fn log_series(&mut self, frame: &SeriesFrame) -> Result<(), RecorderError> {
        match &mut self.inner {
            None => Ok(()),
            Some(inner) => inner.log_series(frame),
        }
    }

    /// Flushes everything and closes the stream; for a file sink the `.rrd` is complete when
    /// this returns. (Dropping the recorder also completes the file, but hides errors.)
    pub fn finish(self) -> Result<(), RecorderError> {
        let Some(inner) = self.inner else {
            return Ok(());
        };
        let timeout = if inner.rrd_path.is_some() {
            Duration::MAX
        } else {
            GRPC_FLUSH_TIMEOUT
        };
        let result =
            inner
                .rec
                .flush_with_timeout(timeout)
                .map_err(|err| RecorderError::RerunFlush {
                    sink: inner.sink.clone(),
                    message: err.to_string(),
                });
        if result.is_err() && inner.rrd_path.is_none() {
            // A live sink whose viewer went away: dropping the stream would join a gRPC thread
            // that still waits for it, so the stream is let go instead (the process exits soon).
            std::mem::forget(inner);
            return result;
        }
        // Dropping the last handle joins the batcher and file-writer threads (writes the footer).
        drop(inner);
        result
    }
}

/// Creates the parent directory and a file-backed stream.
fn save(builder: RecordingStreamBuilder, path: &Path) -> Result<RecordingStream, RecorderError> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|source| RecorderError::Io {
            action: "creating the directory of",
            path: path.to_path_buf(),
            source,
        })?;
    }
    builder
        .save(path)
        .map_err(|source| RecorderError::RerunSave {
            path: path.to_path_buf(),
            source,
        })
}

/// Spawns a native viewer (or finds one already listening on Rerun's default port) and returns
/// its gRPC proxy URL, or why there is none. Without the checks a viewer that exits at once (no
/// display on a headless Linux machine) left a gRPC stream waiting for it forever.
fn spawn_viewer() -> Result<String, String> {
    // rerun's own `wait_for_bind` debug-asserts (panics in a dev build) when the viewer never
    // binds, so the wait is done here.
    let opts = rerun::SpawnOptions::default();
    let addr = opts.connect_addr();
    let listening = |addr: &std::net::SocketAddr| {
        TcpStream::connect_timeout(addr, CONNECT_PROBE_TIMEOUT).is_ok()
    };
    if !listening(&addr)
        && let Some(why) = no_display()
    {
        return Err(why);
    }
    let info = rerun::spawn(&opts).map_err(|err| first_line(&err.to_string()).to_owned())?;
    let addr = std::net::SocketAddr::new(addr.ip(), info.port);
    let start = std::time::Instant::now();
    let mut exited_at = None;
    while !listening(&addr) {
        let waited = start.elapsed();
        if exited_at.is_none() && info.child_pid.is_some_and(process_exited) {
            exited_at = Some(waited);
        }
        // A launcher may fork the viewer and exit, so an exit alone is not yet a failure.
        let gave_up = exited_at.is_some_and(|e| waited > e + VIEWER_GRACE_AFTER_EXIT);
        if gave_up || waited > VIEWER_BIND_TIMEOUT {
            return Err(format!(
                "the spawned `rerun` was not listening on {addr} after {:.1} s{}",
                waited.as_secs_f64(),
                if exited_at.is_some() {
                    ": it exited"
                } else {
                    ""
                }
            ));
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    Ok(format!("rerun+http://{addr}/proxy"))
}

/// Whether the process `pid` has exited (a zombie: the SDK does not reap it) or is gone; only
/// known on Linux (`/proc`), elsewhere `false`.
fn process_exited(pid: u32) -> bool {
    if !cfg!(target_os = "linux") {
        return false;
    }
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        // The state follows the parenthesised command name, which may itself hold spaces.
        Ok(stat) => stat
            .rsplit_once(')')
            .and_then(|(_, rest)| rest.split_whitespace().next())
            .is_some_and(|state| state == "Z" || state == "X"),
        Err(_) => true,
    }
}

/// On Linux and the BSDs a native viewer needs an X11 or Wayland display: `Some(reason)` when
/// the environment names none.
fn no_display() -> Option<String> {
    if !cfg!(unix) || cfg!(target_os = "macos") {
        return None;
    }
    let set = |k: &str| std::env::var_os(k).is_some_and(|v| !v.is_empty());
    if set("DISPLAY") || set("WAYLAND_DISPLAY") || set("WAYLAND_SOCKET") {
        None
    } else {
        Some(
            "no display: none of DISPLAY, WAYLAND_DISPLAY, WAYLAND_SOCKET is set, and nothing \
             listens on Rerun's port"
                .to_owned(),
        )
    }
}

/// Checks that `url` is a proxy URL (outer error) and that something accepts TCP connections
/// at its host and port (inner error, a reason). The gRPC sink itself connects lazily and
/// would silently drop everything, hence the probe.
fn probe_viewer(url: &str) -> Result<Result<(), String>, RecorderError> {
    use rerun::external::re_uri::RedapUri;
    let uri: RedapUri = url.parse().map_err(|err| RecorderError::RerunConnect {
        url: url.to_owned(),
        source: rerun::RecordingStreamError::UriError(err),
    })?;
    let RedapUri::Proxy(proxy) = uri else {
        return Err(RecorderError::RerunConnect {
            url: url.to_owned(),
            source: rerun::RecordingStreamError::NotAProxyEndpoint,
        });
    };
    let host = proxy.origin.format_host();
    let host = host.trim_start_matches('[').trim_end_matches(']');
    let addrs = match (host, proxy.origin.port).to_socket_addrs() {
        Ok(addrs) => addrs.collect::<Vec<_>>(),
        Err(err) => return Ok(Err(format!("cannot resolve {host}: {err}"))),
    };
    let mut last_err = format!("{host} resolves to no address");
    for addr in addrs {
        match TcpStream::connect_timeout(&addr, CONNECT_PROBE_TIMEOUT) {
            Ok(_) => return Ok(Ok(())),
            Err(err) => last_err = format!("{addr}: {err}"),
        }
    }
    Ok(Err(last_err))
}

fn first_line(s: &str) -> &str {
    s.lines().next().unwrap_or(s).trim()
}

/// Keeps letters, digits, `_`, `-`, `.`; anything else becomes `_`, so names are valid
/// entity-path parts.
fn sanitize(name: &str) -> String {
    let s: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.') {
                c
            } else {
                '_'
            }
        })
        .collect();
    if s.is_empty() || s.chars().all(|c| c == '.') {
        format!("_{s}")
    } else {
        s
    }
}

/// Features are numbered from 1, as in the trace (`u1`, `visible1`) and the summary.
fn feature_label(i: usize) -> String {
    format!("f{}", i + 1)
}

impl Inner {
    fn log_err(entity: &str) -> impl FnOnce(rerun::RecordingStreamError) -> RecorderError + '_ {
        move |source| RecorderError::RerunLog {
            entity: entity.to_owned(),
            source,
        }
    }

    fn log_static_at(
        &self,
        entity: &str,
        archetype: &impl rerun::AsComponents,
    ) -> Result<(), RecorderError> {
        self.rec
            .log_static(entity, archetype)
            .map_err(Self::log_err(entity))
    }

    fn log_at(
        &self,
        entity: &str,
        archetype: &impl rerun::AsComponents,
    ) -> Result<(), RecorderError> {
        self.rec
            .log(entity, archetype)
            .map_err(Self::log_err(entity))
    }

    fn color(&self, i: usize) -> [u8; 3] {
        self.feature_colors
            .get(i)
            .copied()
            .unwrap_or(PALETTE[i % PALETTE.len()])
    }

    fn link_path(&mut self, i: usize) -> &str {
        while self.link_paths.len() <= i {
            let n = self.link_paths.len();
            self.link_paths.push(format!("{ROBOT}/link{n}"));
        }
        &self.link_paths[i]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sanitize_keeps_valid_parts() {
        assert_eq!(sanitize("shoulder_link"), "shoulder_link");
        assert_eq!(sanitize("a b/c"), "a_b_c");
        assert_eq!(sanitize(""), "_");
        assert_eq!(sanitize(".."), "_..");
    }

    #[test]
    fn malformed_connect_url_is_an_error() {
        let r = RerunRecorder::new(
            RerunSink::Connect {
                url: "not a url".into(),
            },
            "test",
            Path::new("/nonexistent/x.rrd"),
        );
        assert!(
            matches!(r, Err(RecorderError::RerunConnect { .. })),
            "{r:?}"
        );
    }
}
