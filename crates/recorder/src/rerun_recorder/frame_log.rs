//! Logging per-frame data: the scene at a time step and the time series.

#[allow(clippy::wildcard_imports)]
use super::*;

impl Inner {
    pub(super) fn log_scene(&mut self, frame: &SceneFrame) -> Result<(), RecorderError> {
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

    pub(super) fn log_series(&mut self, s: &SeriesFrame) -> Result<(), RecorderError> {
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
