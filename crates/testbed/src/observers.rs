//! The observers the testbed ships: the CSV trace, the Rerun recording, in-memory samples and
//! the controller inputs (for replaying in benchmarks). Each sees every step through
//! [`Observer::observe`] and cannot change the run.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, anyhow};
use nalgebra::{Point2, Point3};
use vs_control::DesiredSample;
use vs_recorder::{
    BlobView, BoardGeometry, CameraGeometry, CameraImage, FeatureView, LinkMesh, LinkShapes,
    Primitive, RerunRecorder, RerunSink, SceneFrame, SeriesFrame, StaticScene, TraceWriter,
};
use vs_robot::CollisionShape;

use crate::sim::{Models, Observer, SimState, StepEvent};
use crate::summary::Summary;

/// The trace's column names for `nf` features (README, "Trace columns"; features numbered from
/// 1, as in the summary and the viewer).
pub fn trace_columns(nf: usize) -> Vec<String> {
    let mut c = vec!["t".to_string()];
    for p in ["q", "dq", "tau", "tau_dist", "qlim", "vlim"] {
        for j in 1..=6 {
            c.push(format!("{p}{j}"));
        }
    }
    for i in 1..=nf {
        for (a, b) in [
            ("u", ""),
            ("v", ""),
            ("u", "_true"),
            ("v", "_true"),
            ("u", "_des"),
            ("v", "_des"),
            ("z", ""),
            ("z", "_hat"),
            ("visible", ""),
        ] {
            c.push(format!("{a}{i}{b}"));
        }
    }
    c.push("err_avg_px".into());
    // Issue 11: the least-squares term of V̇ and the direction of the estimated Jacobian.
    for name in [
        "rho_power",
        "image_dissipation",
        "jacobian_angle_rad",
        "jacobian_subspace_angle_rad",
    ] {
        c.push(name.into());
    }
    // The chatter figures' running total variation Σ|Δτ_j| of each joint's command (N·m).
    for j in 1..=6 {
        c.push(format!("tau_tv{j}"));
    }
    c
}

/// The columns the rendered camera adds after [`trace_columns`] (issue 14): per feature i,
/// `ui_track`, `vi_track` (the tracker's centroid in the last rendered frame, before the
/// sensor's latency, drops and noise; empty when lost) and `ui_ref`, `vi_ref` (the exact
/// centroid of the projected square in that frame, from its four pinhole-projected corners).
pub fn rendered_trace_columns(nf: usize) -> Vec<String> {
    let mut c = Vec::with_capacity(4 * nf);
    for i in 1..=nf {
        for name in ["u{}_track", "v{}_track", "u{}_ref", "v{}_ref"] {
            c.push(name.replace("{}", &i.to_string()));
        }
    }
    c
}

/// The trace's columns of a run: [`trace_columns`], then [`rendered_trace_columns`] when the
/// sensor is rendered (the analytic sensor's trace is unchanged).
pub fn trace_columns_of(models: &Models) -> Vec<String> {
    let nf = models.feature_count();
    let mut c = trace_columns(nf);
    if models.rendered.is_some() {
        c.extend(rendered_trace_columns(nf));
    }
    c
}

/// The angles between the controller's image Jacobian D̂/ẑ and the true D/z at the plant's q
/// and the true pixels ([`vs_control::jacobian_angles`]), pixel units both; `None` when the
/// controller has no estimate or a feature is behind the camera. Evaluation only.
pub fn jacobian_angles(models: &Models, state: &SimState) -> Option<vs_control::JacobianAngles> {
    let estimated = state.controller.image_jacobian()?;
    let pixels: Option<Vec<[f64; 2]>> = state.signals.true_px.iter().copied().collect();
    let t = models.rig().unified_transform(&state.signals.q).ok()?;
    let truth = vs_control::regressor::image_jacobian(
        &t,
        &pixels?,
        &models.truth.theta_k,
        &models.truth.theta_z,
    );
    vs_control::jacobian_angles(&estimated, &truth)
}

/// One trace row of the state's current step ([`trace_columns_of`] order).
pub fn trace_row(models: &Models, state: &SimState, row: &mut Vec<Option<f64>>) {
    let sig = &state.signals;
    let plant = &state.plant;
    let tel = state.controller.telemetry();
    row.clear();
    row.push(Some(sig.t));
    row.extend(sig.q.iter().map(|v| Some(*v)));
    row.extend(sig.dq.iter().map(|v| Some(*v)));
    row.extend(plant.applied_torque().iter().map(|v| Some(*v)));
    row.extend(plant.disturbance().iter().map(|v| Some(*v)));
    let limits = plant.limit_state();
    row.extend(limits.iter().map(|l| Some(f64::from(l.position.sign()))));
    row.extend(
        limits
            .iter()
            .map(|l| Some(if l.over_velocity { 1.0 } else { 0.0 })),
    );
    for i in 0..models.feature_count() {
        row.push(sig.pixels[i].map(|p| p[0]));
        row.push(sig.pixels[i].map(|p| p[1]));
        row.push(sig.true_px[i].map(|p| p[0]));
        row.push(sig.true_px[i].map(|p| p[1]));
        row.push(Some(sig.desired.y[i][0]));
        row.push(Some(sig.desired.y[i][1]));
        row.push(Some(sig.depths[i]));
        row.push(tel.depth_estimates.get(i).copied());
        row.push(Some(if sig.pixels[i].is_some() { 1.0 } else { 0.0 }));
    }
    row.push(Some(sig.err_avg));
    row.push(Some(tel.residual_power));
    row.push(Some(tel.image_dissipation));
    let angles = jacobian_angles(models, state);
    row.push(angles.as_ref().map(|a| a.matrix_angle));
    row.push(angles.as_ref().map(|a| a.largest_principal_angle));
    row.extend((0..6).map(|j| Some(state.metrics.chatter.total_variation(j))));
    if let Some(cam) = state.camera.rendered() {
        let last = cam.last();
        for i in 0..models.feature_count() {
            let tracked = last.and_then(|f| f.tracked.get(i)?.centroid);
            let reference = last.and_then(|f| *f.reference.get(i)?);
            row.push(tracked.map(|c| c.x));
            row.push(tracked.map(|c| c.y));
            row.push(reference.map(|c| c[0]));
            row.push(reference.map(|c| c[1]));
        }
    }
}

/// The CSV trace: a row every `every` physics steps, the resolved scenario's JSON beside it.
/// Written as `FILE.csv.partial` and renamed when the run ends ([`TraceWriter`]).
pub struct TraceObserver {
    writer: Option<TraceWriter>,
    every: u64,
    row: Vec<Option<f64>>,
}

impl TraceObserver {
    /// Creates `path` (and its directory) and `path` with extension `json` holding the resolved
    /// scenario.
    pub fn create(path: &Path, every: usize, models: &Models) -> Result<Self> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
        vs_recorder::write_json_atomic(&path.with_extension("json"), &models.resolved)?;
        let writer = TraceWriter::create(path, trace_columns_of(models))?;
        Ok(Self {
            writer: Some(writer),
            every: every.max(1) as u64,
            row: Vec::new(),
        })
    }

    /// Rows written.
    pub fn rows(&self) -> u64 {
        self.writer.as_ref().map_or(0, |w| w.num_rows())
    }
}

impl Observer for TraceObserver {
    fn wants_truth(&self, step: u64) -> bool {
        step.is_multiple_of(self.every)
    }

    fn observe(&mut self, models: &Models, state: &SimState, event: &StepEvent) -> Result<()> {
        if let Some(w) = self
            .writer
            .as_mut()
            .filter(|_| event.step.is_multiple_of(self.every))
        {
            trace_row(models, state, &mut self.row);
            w.write_row(&self.row)?;
        }
        Ok(())
    }

    fn finish(&mut self, _: &Models, _: &SimState, summary: &mut Summary) -> Result<()> {
        if let Some(w) = self.writer.take() {
            summary.trace = Some(w.finish(summary.complete)?.display().to_string());
        }
        Ok(())
    }
}

/// The Rerun recording: the static scene once, the 3D scene and the camera image at the
/// recording's scene rate, the time series at its series rate (control updates only).
pub struct RerunObserver {
    recorder: Option<RerunRecorder>,
    /// The links' visual meshes found on the mesh path.
    meshes: Vec<Vec<LinkMesh>>,
    scene_every: u64,
    series_every: u64,
    /// The series are logged at the first control update at or after this step.
    next_series: u64,
}

impl RerunObserver {
    /// Opens `sink` (falling back to saving `fallback` when no viewer can be reached), the
    /// URDF's visual meshes looked for in `mesh_path`; returns the notices to give the user.
    pub fn open(
        sink: RerunSink,
        fallback: &Path,
        models: &Models,
        mesh_path: &[PathBuf],
    ) -> Result<(Self, Vec<String>)> {
        let (recorder, notice) =
            RerunRecorder::new(sink, &format!("ibuvs_testbed/{}", models.name), fallback)?;
        let rec = &models.recording;
        let mut notices: Vec<String> = notice.into_iter().collect();
        let meshes = if recorder.is_enabled() {
            let urdf = &models.urdf;
            let (meshes, notice) = crate::meshes::link_meshes(&models.model, urdf, mesh_path);
            notices.extend(notice);
            meshes
        } else {
            Vec::new()
        };
        Ok((
            Self {
                recorder: recorder.is_enabled().then_some(recorder),
                meshes,
                scene_every: models.step_at(1.0 / rec.scene_hz).max(1),
                series_every: models.step_at(1.0 / rec.series_hz).max(1),
                next_series: 0,
            },
            notices,
        ))
    }

    /// For a recording served by a server it started ([`RerunSink::Serve`]): where it is served
    /// and the commands that watch it from another machine
    /// ([`vs_recorder::ServeOptions::instructions`]).
    pub fn serve_instructions(&self) -> Option<String> {
        let (options, started) = self.recorder.as_ref()?.served()?;
        started.then(|| options.instructions())
    }

    fn series(&mut self, models: &Models, state: &SimState) -> Result<()> {
        let Some(rec) = self.recorder.as_mut() else {
            return Ok(());
        };
        let sig = &state.signals;
        let angles = jacobian_angles(models, state);
        let tel = state.controller.telemetry();
        let per: Vec<f64> = sig
            .true_px
            .iter()
            .zip(&sig.desired.y)
            .map(|(p, d)| {
                p.map_or(f64::NAN, |p| {
                    ((p[0] - d[0]).powi(2) + (p[1] - d[1]).powi(2)).sqrt()
                })
            })
            .collect();
        let arr =
            |v: &[f64]| -> [f64; 6] { std::array::from_fn(|j| v.get(j).copied().unwrap_or(0.0)) };
        rec.log_series(&SeriesFrame {
            t: sig.t,
            feature_error_px: per,
            avg_error_px: Some(sig.err_avg),
            q: arr(&sig.q),
            dq: arr(&sig.dq),
            tau: arr(state.plant.applied_torque()),
            depth_true: sig.depths.clone(),
            depth_estimated: tel.depth_estimates.clone(),
            theta_d_norm: tel.theta_d_norm,
            theta_k_norm: tel.theta_k_norm,
            theta_z_norm: tel.theta_z_norm,
            lyapunov: sig.lyapunov,
            extra: vec![
                ("lambda".into(), tel.lambda),
                (
                    "jacobian_inverse_condition".into(),
                    tel.jacobian_inverse_condition,
                ),
                ("pinv_residual".into(), tel.residual),
                // μ of the pseudo-inverse's damping (0: undamped), telemetry rather than a
                // summary warning.
                (
                    crate::summary::PINV_SERIES.into(),
                    tel.pinv.map_or(f64::NAN, |p| p.mu2.sqrt()),
                ),
                ("rho_power".into(), tel.residual_power),
                ("image_dissipation".into(), tel.image_dissipation),
                (
                    "jacobian_angle_rad".into(),
                    angles.as_ref().map_or(f64::NAN, |a| a.matrix_angle),
                ),
                (
                    "jacobian_subspace_angle_rad".into(),
                    angles
                        .as_ref()
                        .map_or(f64::NAN, |a| a.largest_principal_angle),
                ),
            ],
        })?;
        Ok(())
    }

    fn scene(&mut self, models: &Models, state: &SimState) -> Result<()> {
        let Some(rec) = self.recorder.as_mut() else {
            return Ok(());
        };
        let sig = &state.signals;
        let rig = models.rig();
        let e = |e: vs_vision::VisionError| anyhow!("{e}");
        let cam = rig.base_from_camera(&sig.q).map_err(e)?;
        let board = rig.base_from_board(&sig.q).map_err(e)?;
        let feats = rig.features_in_base(&sig.q).map_err(e)?;
        let features = (0..models.feature_count())
            .map(|i| FeatureView {
                measured_px: sig.pixels[i].map(|p| Point2::new(p[0], p[1])),
                true_px: sig.true_px[i].map(|p| Point2::new(p[0], p[1])),
                desired_px: Point2::new(sig.desired.y[i][0], sig.desired.y[i][1]),
                visible: sig.visibility.get(i).is_some_and(|v| v.visible),
                p_in_world: feats[i],
            })
            .collect();
        rec.log_scene(&SceneFrame {
            t: sig.t,
            link_poses: state.plant.link_poses(),
            world_from_camera: cam,
            world_from_board: board,
            features,
        })?;
        Ok(())
    }
}

impl RerunObserver {
    /// The rendered camera's frame just captured, every `recording.image_every`-th, with the
    /// tracker's blobs (issue 14); nothing for the analytic camera.
    fn camera_image(&mut self, models: &Models, state: &SimState) -> Result<()> {
        let every = u64::from(models.recording.image_every);
        let (Some(rec), Some(frame)) = (
            self.recorder.as_mut(),
            state.camera.rendered().and_then(|c| c.last()),
        ) else {
            return Ok(());
        };
        if every == 0 || !frame.index.is_multiple_of(every) {
            return Ok(());
        }
        let blobs: Vec<BlobView> = frame
            .tracked
            .iter()
            .map(|f| BlobView {
                feature: f.index,
                centroid: f.blob_centroid,
                bbox: f.bbox,
                tracked: f.is_tracked(),
                status: match f.status {
                    vs_render::TrackStatus::Tracked => "tracked".into(),
                    vs_render::TrackStatus::Lost(r) => format!("lost: {r:?}"),
                },
            })
            .collect();
        rec.log_camera_image(&CameraImage {
            t: frame.t,
            width: frame.image().width(),
            height: frame.image().height(),
            rgb: frame.image().as_raw(),
            blobs: &blobs,
        })?;
        Ok(())
    }
}

impl Observer for RerunObserver {
    fn start(&mut self, models: &Models, _: &SimState) -> Result<()> {
        if let Some(rec) = self.recorder.as_mut() {
            rec.log_static(&static_scene(models, &self.meshes))?;
        }
        Ok(())
    }

    fn observe(&mut self, models: &Models, state: &SimState, event: &StepEvent) -> Result<()> {
        if event.control_updated && event.step >= self.next_series {
            self.series(models, state)?;
            self.next_series = (event.step / self.series_every + 1) * self.series_every;
        }
        if event.step.is_multiple_of(self.scene_every) {
            self.scene(models, state)?;
        }
        if event.frame_captured {
            self.camera_image(models, state)?;
        }
        Ok(())
    }

    fn finish(&mut self, _: &Models, _: &SimState, summary: &mut Summary) -> Result<()> {
        if let Some(rec) = self.recorder.take() {
            summary.rrd = rec.rrd_path().map(|p| p.display().to_string());
            let live = summary.rrd.is_none();
            match rec.finish() {
                // A viewer closed during the run loses what it had not received; the run and
                // its other outputs stand.
                Err(e) if live => summary.notes.push(format!("Rerun viewer: {e}")),
                other => other?,
            }
        }
        Ok(())
    }
}

/// One sample of the run at a control update, kept in memory for tests and studies.
#[derive(Clone, Debug, Default)]
pub struct Sample {
    /// Time (s).
    pub t: f64,
    /// Average true pixel error (px).
    pub err_avg_px: f64,
    /// Largest true pixel error of a feature (px; NaN when one is behind the camera).
    pub err_max_px: f64,
    /// Joint positions.
    pub q: Vec<f64>,
    /// Camera position in the base frame.
    pub camera_position: Point3<f64>,
    /// Tool position in the base frame.
    pub tool_position: Point3<f64>,
    /// V of (52), if evaluated.
    pub lyapunov: Option<f64>,
}

/// The largest feature error (px), NaN when a feature has no projection (as the average is).
fn largest_error(true_px: &[Option<[f64; 2]>], desired: &[[f64; 2]]) -> f64 {
    true_px
        .iter()
        .zip(desired)
        .map(|(p, d)| p.map_or(f64::NAN, |p| (p[0] - d[0]).hypot(p[1] - d[1])))
        .fold(0.0, |m, e| {
            if e.is_nan() || m.is_nan() {
                f64::NAN
            } else {
                m.max(e)
            }
        })
}

/// Keeps a [`Sample`] at every control update.
#[derive(Default)]
pub struct SampleObserver {
    /// The samples so far.
    pub samples: Vec<Sample>,
}

impl Observer for SampleObserver {
    fn observe(&mut self, models: &Models, state: &SimState, event: &StepEvent) -> Result<()> {
        if !event.control_updated {
            return Ok(());
        }
        let sig = &state.signals;
        // One forward kinematics for both positions.
        let tool = models.model.tool_pose(&sig.q)?;
        let cam = models.rig().base_from_camera_at_tool(&tool);
        self.samples.push(Sample {
            t: sig.t,
            err_avg_px: sig.err_avg,
            err_max_px: largest_error(&sig.true_px, &sig.desired.y),
            q: sig.q.clone(),
            camera_position: Point3::from(cam.translation.vector),
            tool_position: Point3::from(tool.translation.vector),
            lyapunov: sig.lyapunov,
        });
        Ok(())
    }
}

/// One control input, owned, recorded from a closed-loop run.
pub type RecordedInput = vs_control::OwnedControlInput;

/// Keeps every controller input (for replaying in benchmarks).
#[derive(Default)]
pub struct InputRecorder {
    /// The inputs so far.
    pub inputs: Vec<RecordedInput>,
}

impl Observer for InputRecorder {
    fn observe(&mut self, _: &Models, state: &SimState, event: &StepEvent) -> Result<()> {
        if event.control_updated {
            let sig = &state.signals;
            self.inputs.push(RecordedInput {
                t: sig.t,
                dt: sig.control_dt,
                q: sig.control_q.clone(),
                dq: sig.dq.clone(),
                pixels: sig.pixels.clone(),
                pixel_age: sig.control_pixel_age,
                new_frame: sig.control_new_frame,
                desired: sig.desired.clone(),
            });
        }
        Ok(())
    }
}

/// What the viewer draws once: link shapes (and the links' `meshes`, link order), board,
/// camera, desired image paths, obstacles.
pub fn static_scene(models: &Models, meshes: &[Vec<LinkMesh>]) -> StaticScene {
    let link_shapes = models
        .model
        .links
        .iter()
        .enumerate()
        .map(|(i, l)| LinkShapes {
            name: l.name.clone(),
            meshes: meshes.get(i).cloned().unwrap_or_default(),
            primitives: l
                .collision
                .iter()
                .map(|s| match *s {
                    CollisionShape::Capsule { a, b, radius } => Primitive::Capsule { a, b, radius },
                    CollisionShape::Cuboid {
                        link_from_shape,
                        half_extents,
                    } => Primitive::Box {
                        half_extents,
                        pose: link_from_shape,
                    },
                    CollisionShape::Cylinder {
                        link_from_shape,
                        half_height,
                        radius,
                    } => Primitive::Capsule {
                        a: link_from_shape.transform_point(&Point3::new(0.0, 0.0, -half_height)),
                        b: link_from_shape.transform_point(&Point3::new(0.0, 0.0, half_height)),
                        radius,
                    },
                    CollisionShape::Ball { center, radius } => Primitive::Sphere { center, radius },
                })
                .collect(),
        })
        .collect();
    let rig = models.rig();
    let board = rig.board();
    let cam = rig.camera();
    // Desired image paths: one period of the circle, sampled.
    let period = models.trajectory.period();
    let samples: Vec<DesiredSample> = (0..120)
        .map(|k| models.trajectory.sample(rig, period * k as f64 / 120.0))
        .collect();
    let desired_image_paths = (0..board.features.len())
        .map(|i| {
            samples
                .iter()
                .map(|s| Point2::new(s.y[i][0], s.y[i][1]))
                .collect()
        })
        .collect();
    StaticScene {
        link_shapes,
        board: BoardGeometry {
            half_extents: board.body.half_extents(),
            box_pose_in_board: board.body.board_from_box(),
            features: board
                .features
                .iter()
                .map(|f| (f.position, f.colour))
                .collect(),
        },
        camera: CameraGeometry {
            fx: cam.fx,
            fy: cam.fy,
            u0: cam.u0,
            v0: cam.v0,
            width: cam.width,
            height: cam.height,
        },
        desired_image_paths,
        obstacles: models
            .obstacles
            .iter()
            .map(|o| (o.base_from_box, o.half_extents))
            .collect(),
    }
}
