//! The Rerun recorder: live viewer or `.rrd` file.

use std::collections::{HashMap, VecDeque};
use std::net::{TcpStream, ToSocketAddrs as _};
use std::path::{Path, PathBuf};
use std::time::Duration;

use nalgebra::Point3;
use rerun::{
    Boxes3D, Capsules3D, Ellipsoids3D, FillMode, LineStrips2D, LineStrips3D, Pinhole, Points2D,
    Points3D, RecordingStream, RecordingStreamBuilder, Scalars, SeriesLines, ViewCoordinates,
};

use crate::convert::{capsule_frame, p2, p3, quat, transform, v3};
use crate::{
    FeatureView, Primitive, RecorderError, RerunSink, SceneFrame, SeriesFrame, StaticScene,
};

/// Entity paths and the timeline used by [`RerunRecorder`].
///
/// Public so that tools reading an `.rrd` (and the tests) do not hard-code strings.
pub mod entity {
    /// Timeline of all temporal data: simulated time (a duration, seconds).
    pub const SIM_TIME: &str = "sim_time";
    /// Root of the 3D scene (Z up).
    pub const WORLD: &str = "world";
    /// Parent of the robot links; each link is `world/robot/<link>` with a per-frame transform
    /// and static primitives in `<link>/capsules`, `<link>/boxes`, `<link>/spheres`.
    pub const ROBOT: &str = "world/robot";
    /// Board pose (per frame).
    pub const BOARD: &str = "world/board";
    /// Board box (static, board frame).
    pub const BOARD_BOX: &str = "world/board/box";
    /// Coloured feature points on the board (static, board frame).
    pub const BOARD_FEATURES: &str = "world/board/features";
    /// Fixed obstacles (static, world frame).
    pub const OBSTACLES: &str = "world/obstacles";
    /// Camera pose (per frame).
    pub const CAMERA: &str = "world/camera";
    /// Pinhole (static); everything below it is in pixels of the camera image.
    pub const IMAGE: &str = "world/camera/image";
    /// Image border rectangle, so features leaving the image are seen as such (static).
    pub const BORDER: &str = "world/camera/image/border";
    /// Desired image paths, closed polylines (static).
    pub const DESIRED: &str = "world/camera/image/desired";
    /// Desired image position at the current instant (per frame).
    pub const TARGET: &str = "world/camera/image/target";
    /// Measured (noisy) feature positions (per frame).
    pub const MEASURED: &str = "world/camera/image/measured";
    /// Noise-free projections (per frame).
    pub const TRUE_PX: &str = "world/camera/image/true";
    /// Hidden features, at their true projection or last measured pixel (per frame).
    pub const HIDDEN: &str = "world/camera/image/hidden";
    /// Bounded trail of past measured positions per feature (logged when it changes).
    pub const TRAILS: &str = "world/camera/image/trails";
    /// Rays from the camera centre to the visible features (per frame, world frame).
    pub const RAYS: &str = "world/rays";

    /// Per-feature image error.
    pub const ERROR_FEATURE: &str = "series/error/feature_px";
    /// Average image error.
    pub const ERROR_AVG: &str = "series/error/avg_px";
    /// Joint positions.
    pub const Q: &str = "series/joints/q";
    /// Joint velocities.
    pub const DQ: &str = "series/joints/dq";
    /// Joint torques.
    pub const TAU: &str = "series/joints/tau";
    /// True feature depths.
    pub const DEPTH_TRUE: &str = "series/depth/true";
    /// Estimated feature depths.
    pub const DEPTH_EST: &str = "series/depth/estimated";
    /// ‖θ_d‖.
    pub const THETA_D: &str = "series/estimates/theta_d";
    /// ‖θ_k‖.
    pub const THETA_K: &str = "series/estimates/theta_k";
    /// ‖θ_z‖.
    pub const THETA_Z: &str = "series/estimates/theta_z";
    /// Lyapunov function.
    pub const LYAPUNOV: &str = "series/lyapunov/V";
    /// Parent of the free-form extra signals, `series/extra/<name>`.
    pub const EXTRA: &str = "series/extra";
}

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

/// Records a run to Rerun: a spawned viewer, a running viewer, an `.rrd` file, or nothing.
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
    /// Connect URL, or an `.rrd` file that cannot be created.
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
        let (rec, sink_desc, rrd_path, notice) = match sink {
            RerunSink::Disabled => unreachable!("handled above"),
            RerunSink::Save { path } => {
                let rec = save(builder(), &path)?;
                (rec, path.display().to_string(), Some(path), None)
            }
            RerunSink::Spawn => match builder().spawn() {
                Ok(rec) => (rec, "spawned viewer".to_owned(), None, None),
                Err(err) => {
                    let rec = save(builder(), fallback_rrd)?;
                    let notice = format!(
                        "could not spawn the Rerun viewer ({}); saving the recording to {} \
                         instead (view it with `rerun {}`; install the viewer with \
                         `pip install rerun-sdk==0.36.3`)",
                        first_line(&err.to_string()),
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

    fn log_static(&mut self, scene: &StaticScene) -> Result<(), RecorderError> {
        self.log_static_at(WORLD, &ViewCoordinates::RIGHT_HAND_Z_UP())?;

        // Links: unique, valid path parts from the link names.
        self.link_paths.clear();
        for (i, link) in scene.link_shapes.iter().enumerate() {
            let mut part = if link.name.is_empty() {
                format!("link{i}")
            } else {
                sanitize(&link.name)
            };
            let candidate = |p: &str| format!("{ROBOT}/{p}");
            if self.link_paths.contains(&candidate(&part)) {
                part = format!("{part}_{i}");
            }
            self.link_paths.push(candidate(&part));
        }
        for (i, link) in scene.link_shapes.iter().enumerate() {
            self.log_link_shapes(i, &link.primitives)?;
        }

        // Board.
        let board = &scene.board;
        self.feature_colors = board.features.iter().map(|(_, c)| *c).collect();
        self.log_static_at(
            BOARD_BOX,
            &Boxes3D::from_centers_and_half_sizes(
                [v3(&board.box_pose_in_board.translation.vector)],
                [v3(&board.half_extents)],
            )
            .with_quaternions([quat(&board.box_pose_in_board.rotation)])
            .with_colors([BOARD_COLOR])
            .with_fill_mode(FillMode::Solid),
        )?;
        let radius = (board.half_extents.x.min(board.half_extents.y) * 0.06).clamp(0.002, 0.01);
        self.log_static_at(
            BOARD_FEATURES,
            &Points3D::new(board.features.iter().map(|(p, _)| p3(p)))
                .with_colors(board.features.iter().map(|(_, c)| *c))
                .with_radii([radius as f32])
                .with_labels((0..board.features.len()).map(feature_label)),
        )?;

        // Camera: pinhole below the camera entity so the 2D view has its own origin.
        let cam = &scene.camera;
        self.log_static_at(
            IMAGE,
            &Pinhole::new([
                [cam.fx as f32, 0.0, 0.0],
                [0.0, cam.fy as f32, 0.0],
                [cam.u0 as f32, cam.v0 as f32, 1.0],
            ])
            .with_resolution([cam.width as f32, cam.height as f32])
            .with_camera_xyz(rerun::components::ViewCoordinates::RDF)
            .with_image_plane_distance(IMAGE_PLANE_DISTANCE_M),
        )?;

        let (w, h) = (cam.width as f32, cam.height as f32);
        self.log_static_at(
            BORDER,
            &LineStrips2D::new([[[0.0, 0.0], [w, 0.0], [w, h], [0.0, h], [0.0, 0.0]]])
                .with_colors([HIDDEN_COLOR])
                .with_radii([1.0_f32])
                .with_draw_order(5.0),
        )?;

        // Desired image paths, closed.
        let strips: Vec<Vec<[f32; 2]>> = scene
            .desired_image_paths
            .iter()
            .map(|path| {
                let mut s: Vec<[f32; 2]> = path.iter().map(p2).collect();
                if let Some(&first) = s.first() {
                    s.push(first);
                }
                s
            })
            .collect();
        let n = strips.len();
        self.log_static_at(
            DESIRED,
            &LineStrips2D::new(strips)
                .with_colors((0..n).map(|i| {
                    let [r, g, b] = self.color(i);
                    rerun::Color::from_unmultiplied_rgba(r, g, b, 140)
                }))
                .with_radii([1.0_f32])
                .with_draw_order(10.0),
        )?;

        // Obstacles.
        let obstacles = &scene.obstacles;
        self.log_static_at(
            OBSTACLES,
            &Boxes3D::from_centers_and_half_sizes(
                obstacles
                    .iter()
                    .map(|(pose, _)| v3(&pose.translation.vector)),
                obstacles.iter().map(|(_, half)| v3(half)),
            )
            .with_quaternions(obstacles.iter().map(|(pose, _)| quat(&pose.rotation)))
            .with_colors([OBSTACLE_COLOR])
            .with_fill_mode(FillMode::Solid),
        )
    }

    fn log_link_shapes(&mut self, i: usize, primitives: &[Primitive]) -> Result<(), RecorderError> {
        let color = LINK_COLORS[i % LINK_COLORS.len()];
        let base = self.link_path(i).to_owned();

        let (mut lengths, mut radii, mut starts, mut rots) = (vec![], vec![], vec![], vec![]);
        let (mut box_c, mut box_h, mut box_q) = (vec![], vec![], vec![]);
        let (mut sph_c, mut sph_r) = (vec![], vec![]);
        for prim in primitives {
            match prim {
                Primitive::Capsule { a, b, radius } => {
                    let (len, start, rot) = capsule_frame(a, b);
                    lengths.push(len);
                    radii.push(*radius as f32);
                    starts.push(start);
                    rots.push(rot);
                }
                Primitive::Box { half_extents, pose } => {
                    box_c.push(v3(&pose.translation.vector));
                    box_h.push(v3(half_extents));
                    box_q.push(quat(&pose.rotation));
                }
                Primitive::Sphere { center, radius } => {
                    sph_c.push(p3(center));
                    sph_r.push(*radius as f32);
                }
            }
        }
        if !lengths.is_empty() {
            self.log_static_at(
                &format!("{base}/capsules"),
                &Capsules3D::from_lengths_and_radii(lengths, radii)
                    .with_translations(starts)
                    .with_quaternions(rots)
                    .with_colors([color])
                    .with_fill_mode(FillMode::Solid),
            )?;
        }
        if !box_c.is_empty() {
            self.log_static_at(
                &format!("{base}/boxes"),
                &Boxes3D::from_centers_and_half_sizes(box_c, box_h)
                    .with_quaternions(box_q)
                    .with_colors([color])
                    .with_fill_mode(FillMode::Solid),
            )?;
        }
        if !sph_c.is_empty() {
            self.log_static_at(
                &format!("{base}/spheres"),
                &Ellipsoids3D::from_centers_and_radii(sph_c, sph_r)
                    .with_colors([color])
                    .with_fill_mode(FillMode::Solid),
            )?;
        }
        Ok(())
    }

    fn log_scene(&mut self, frame: &SceneFrame) -> Result<(), RecorderError> {
        self.rec.set_duration_secs(SIM_TIME, frame.t);

        for (i, pose) in frame.link_poses.iter().enumerate() {
            let path = self.link_path(i).to_owned();
            self.log_at(&path, &transform(pose))?;
        }
        self.log_at(CAMERA, &transform(&frame.world_from_camera))?;
        self.log_at(BOARD, &transform(&frame.world_from_board))?;

        let features = &frame.features;
        let n = features.len();
        if self.trails.len() != n {
            self.trails.resize_with(n, VecDeque::new);
            self.last_measured.resize(n, None);
        }

        // Rays from the camera centre to the visible features.
        let centre = Point3::from(frame.world_from_camera.translation.vector);
        let visible = || features.iter().enumerate().filter(|(_, f)| f.visible);
        self.log_at(
            RAYS,
            &LineStrips3D::new(visible().map(|(_, f)| [p3(&centre), p3(&f.p_in_world)]))
                .with_colors(visible().map(|(i, _)| self.color(i)))
                .with_radii([0.001_f32]),
        )?;

        // Image plane.
        let measured = || {
            features
                .iter()
                .enumerate()
                .filter_map(|(i, f)| f.measured_px.map(|p| (i, p2(&p))))
        };
        self.log_at(
            MEASURED,
            &Points2D::new(measured().map(|(_, p)| p))
                .with_colors(measured().map(|(i, _)| self.color(i)))
                .with_labels(measured().map(|(i, _)| feature_label(i)))
                .with_radii([5.0_f32])
                .with_draw_order(40.0),
        )?;
        let truth = || features.iter().filter_map(|f| f.true_px.as_ref().map(p2));
        self.log_at(
            TRUE_PX,
            &Points2D::new(truth())
                .with_colors([TRUE_COLOR])
                .with_radii([2.0_f32])
                .with_draw_order(45.0),
        )?;
        self.log_at(
            TARGET,
            &Points2D::new(features.iter().map(|f| p2(&f.desired_px)))
                .with_colors((0..n).map(|i| self.color(i)))
                .with_radii([3.0_f32])
                .with_draw_order(30.0),
        )?;

        let hidden: Vec<(usize, [f32; 2])> = features
            .iter()
            .enumerate()
            .filter(|(_, f)| !f.visible)
            .filter_map(|(i, f)| {
                f.true_px
                    .as_ref()
                    .map(p2)
                    .or(self.last_measured[i])
                    .map(|p| (i, p))
            })
            .collect();
        self.log_at(
            HIDDEN,
            &Points2D::new(hidden.iter().map(|(_, p)| *p))
                .with_colors([HIDDEN_COLOR])
                .with_labels(
                    hidden
                        .iter()
                        .map(|(i, _)| format!("{} hidden", feature_label(*i))),
                )
                .with_radii([7.0_f32])
                .with_draw_order(35.0),
        )?;

        if self.update_trails(features) {
            let strips: Vec<Vec<[f32; 2]>> = self
                .trails
                .iter()
                .map(|t| t.iter().copied().collect())
                .collect();
            self.log_at(
                TRAILS,
                &LineStrips2D::new(strips)
                    .with_colors((0..n).map(|i| self.color(i)))
                    .with_radii([1.0_f32])
                    .with_draw_order(20.0),
            )?;
        }
        Ok(())
    }

    /// Appends the new measurements; `true` when any trail changed.
    fn update_trails(&mut self, features: &[FeatureView]) -> bool {
        let mut changed = false;
        for (i, f) in features.iter().enumerate() {
            let Some(p) = f.measured_px.as_ref().map(p2) else {
                continue;
            };
            self.last_measured[i] = Some(p);
            let trail = &mut self.trails[i];
            let far = trail.back().is_none_or(|q| {
                let (dx, dy) = (p[0] - q[0], p[1] - q[1]);
                dx * dx + dy * dy >= TRAIL_MIN_STEP_PX * TRAIL_MIN_STEP_PX
            });
            if far {
                trail.push_back(p);
                while trail.len() > self.trail_length {
                    trail.pop_front();
                }
                changed = true;
            }
        }
        changed
    }

    /// Logs the line names of `entity` once (again only if the line count changes).
    fn ensure_names(
        &mut self,
        entity: &str,
        count: usize,
        name: impl Fn(usize) -> String,
    ) -> Result<(), RecorderError> {
        if self.series_names.get(entity) == Some(&count) {
            return Ok(());
        }
        self.log_static_at(entity, &SeriesLines::new().with_names((0..count).map(name)))?;
        self.series_names.insert(entity.to_owned(), count);
        Ok(())
    }

    fn scalars(
        &mut self,
        entity: &str,
        values: &[f64],
        name: impl Fn(usize) -> String,
    ) -> Result<(), RecorderError> {
        if values.is_empty() {
            return Ok(());
        }
        self.ensure_names(entity, values.len(), name)?;
        self.log_at(entity, &Scalars::new(values.iter().copied()))
    }

    fn scalar(
        &mut self,
        entity: &str,
        value: Option<f64>,
        name: &str,
    ) -> Result<(), RecorderError> {
        match value {
            None => Ok(()),
            Some(v) => self.scalars(entity, &[v], |_| name.to_owned()),
        }
    }

    fn log_series(&mut self, s: &SeriesFrame) -> Result<(), RecorderError> {
        self.rec.set_duration_secs(SIM_TIME, s.t);
        self.scalars(ERROR_FEATURE, &s.feature_error_px, feature_label)?;
        self.scalar(ERROR_AVG, s.avg_error_px, "avg")?;
        self.scalars(Q, &s.q, |i| format!("q{}", i + 1))?;
        self.scalars(DQ, &s.dq, |i| format!("dq{}", i + 1))?;
        self.scalars(TAU, &s.tau, |i| format!("tau{}", i + 1))?;
        self.scalars(DEPTH_TRUE, &s.depth_true, |i| format!("z{} true", i + 1))?;
        self.scalars(DEPTH_EST, &s.depth_estimated, |i| format!("z{} est", i + 1))?;
        self.scalar(THETA_D, s.theta_d_norm, "|theta_d|")?;
        self.scalar(THETA_K, s.theta_k_norm, "|theta_k|")?;
        self.scalar(THETA_Z, s.theta_z_norm, "|theta_z|")?;
        self.scalar(LYAPUNOV, s.lyapunov, "V")?;
        for (name, value) in &s.extra {
            let path = format!("{EXTRA}/{}", sanitize(name));
            self.scalar(&path, Some(*value), name)?;
        }
        Ok(())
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
