//! Field-by-field validation after parsing; every error names the file and the dotted field.

use crate::{LoadedScenario, ScenarioError, SchemeSpec, Transform3x4};

struct V<'a> {
    s: &'a LoadedScenario,
}

/// Largest |RᵀR − I| entry accepted: the paper prints rotations to two decimals.
pub const ROTATION_TOLERANCE: f64 = 0.03;

impl V<'_> {
    fn placement(
        &self,
        prefix: &str,
        p: &crate::Placement,
        kind: crate::MountingKind,
    ) -> Result<(), ScenarioError> {
        let (cam, board, cam_name, board_name) = p.pair(kind);
        let others = [
            ("camera_from_base", p.camera_from_base.is_some()),
            ("camera_from_tool", p.camera_from_tool.is_some()),
            ("board_from_tool", p.board_from_tool.is_some()),
            ("board_from_base", p.board_from_base.is_some()),
        ];
        for (name, present) in others {
            if present && name != cam_name && name != board_name {
                return Err(self.err(
                    &format!("{prefix}.{name}"),
                    format!("does not apply to {kind:?} (it takes {cam_name} and {board_name})"),
                ));
            }
        }
        let cam = cam.ok_or_else(|| {
            self.err(
                &format!("{prefix}.{cam_name}"),
                format!("missing: {kind:?} needs it"),
            )
        })?;
        let board = board.ok_or_else(|| {
            self.err(
                &format!("{prefix}.{board_name}"),
                format!("missing: {kind:?} needs it"),
            )
        })?;
        self.transform(&format!("{prefix}.{cam_name}"), cam)?;
        self.transform(&format!("{prefix}.{board_name}"), board)
    }

    fn err(&self, field: &str, reason: impl Into<String>) -> ScenarioError {
        ScenarioError::Invalid {
            file: self.s.path.clone(),
            field: field.to_string(),
            reason: reason.into(),
        }
    }
    fn finite(&self, field: &str, v: f64) -> Result<(), ScenarioError> {
        if v.is_finite() {
            Ok(())
        } else {
            Err(self.err(field, format!("must be a finite number, got {v}")))
        }
    }
    fn positive(&self, field: &str, v: f64) -> Result<(), ScenarioError> {
        if v.is_finite() && v > 0.0 {
            Ok(())
        } else {
            Err(self.err(field, format!("must be a positive number, got {v}")))
        }
    }
    fn non_negative(&self, field: &str, v: f64) -> Result<(), ScenarioError> {
        if v.is_finite() && v >= 0.0 {
            Ok(())
        } else {
            Err(self.err(field, format!("must be a non-negative number, got {v}")))
        }
    }
    fn all_finite(&self, field: &str, v: &[f64]) -> Result<(), ScenarioError> {
        for (i, x) in v.iter().enumerate() {
            self.finite(&format!("{field}[{i}]"), *x)?;
        }
        Ok(())
    }
    fn len(&self, field: &str, v: &[f64], n: usize) -> Result<(), ScenarioError> {
        if v.len() == n {
            self.all_finite(field, v)
        } else {
            Err(self.err(
                field,
                format!("needs {n} entries (one per joint), got {}", v.len()),
            ))
        }
    }
    fn file(&self, field: &str, p: &str) -> Result<(), ScenarioError> {
        let path = self.s.asset(p);
        if path.is_file() {
            Ok(())
        } else {
            Err(self.err(field, format!("asset {} does not exist", path.display())))
        }
    }
    fn transform(&self, field: &str, t: &Transform3x4) -> Result<(), ScenarioError> {
        for (r, row) in t.iter().enumerate() {
            for (c, v) in row.iter().enumerate() {
                self.finite(&format!("{field}[{r}][{c}]"), *v)?;
            }
        }
        let r = nalgebra::Matrix3::from_fn(|i, j| t[i][j]);
        let dev = (r.transpose() * r - nalgebra::Matrix3::identity())
            .abs()
            .max();
        if dev > ROTATION_TOLERANCE || r.determinant() <= 0.0 {
            return Err(self.err(
                field,
                format!(
                    "the 3 × 3 part is not a rotation (max |RᵀR − I| = {dev:.3}, det = {:.3}; two-decimal rotations within {ROTATION_TOLERANCE} are accepted and re-orthonormalised)",
                    r.determinant()
                ),
            ));
        }
        Ok(())
    }
}

pub fn scenario(s: &LoadedScenario) -> Result<(), ScenarioError> {
    let v = V { s };
    let sc = &s.scenario;
    v.positive("duration", sc.duration)?;
    v.file("robot.urdf", &sc.robot.urdf)?;
    let n = sc.robot.initial_q.len();
    if n == 0 {
        return Err(v.err("robot.initial_q", "must list one angle per joint"));
    }
    v.all_finite("robot.initial_q", &sc.robot.initial_q)?;
    if let Some(dq) = &sc.robot.initial_dq {
        v.len("robot.initial_dq", dq, n)?;
    }
    v.positive("plant.dt", sc.plant.dt)?;
    if sc.plant.dt > 0.01 {
        return Err(v.err(
            "plant.dt",
            format!(
                "{} s is too coarse for the wrist joints (at most 0.01 s)",
                sc.plant.dt
            ),
        ));
    }
    if sc.plant.substeps == 0 || sc.plant.substeps > 64 {
        return Err(v.err(
            "plant.substeps",
            format!("must be in 1..=64, got {}", sc.plant.substeps),
        ));
    }
    v.len("plant.armature", &sc.plant.armature, n)?;
    for (i, a) in sc.plant.armature.iter().enumerate() {
        v.non_negative(&format!("plant.armature[{i}]"), *a)?;
    }
    for (name, vals) in [
        ("plant.damping", &sc.plant.damping),
        ("plant.friction", &sc.plant.friction),
    ] {
        if let Some(d) = vals {
            v.len(name, d, n)?;
            for (i, a) in d.iter().enumerate() {
                v.non_negative(&format!("{name}[{i}]"), *a)?;
            }
        }
    }
    v.file("camera.file", &sc.camera.file)?;
    v.file("board.file", &sc.board.file)?;
    v.placement("mounting", &sc.mounting.placement(), sc.mounting.kind)?;
    let se = &sc.sensor;
    v.positive("sensor.frame_rate_hz", se.frame_rate_hz)?;
    v.non_negative("sensor.noise_sigma_px", se.noise_sigma_px)?;
    if !(0.0..1.0).contains(&se.drop_probability) {
        return Err(v.err(
            "sensor.drop_probability",
            format!("must be in [0, 1), got {}", se.drop_probability),
        ));
    }
    if se.latency_frames > 100 {
        return Err(v.err(
            "sensor.latency_frames",
            "more than 100 frames of latency is not a camera",
        ));
    }
    let tr = &sc.trajectory;
    v.len("trajectory.center_q", &tr.center_q, n)?;
    v.non_negative("trajectory.radius", tr.radius)?;
    v.positive("trajectory.period", tr.period)?;
    v.finite("trajectory.phase", tr.phase)?;
    if let crate::CirclePlane::Normal(nrm) = &tr.plane {
        v.all_finite("trajectory.plane.normal", nrm)?;
        if nrm.iter().map(|x| x * x).sum::<f64>() < 1e-12 {
            return Err(v.err("trajectory.plane.normal", "must be a non-zero vector"));
        }
    }
    let c = &sc.controller;
    v.positive("controller.rate_hz", c.rate_hz)?;
    if c.rate_hz * sc.plant.dt > 1.0 + 1e-9 {
        return Err(v.err(
            "controller.rate_hz",
            format!(
                "{} Hz is faster than the physics ({} Hz)",
                c.rate_hz,
                1.0 / sc.plant.dt
            ),
        ));
    }
    let steps_per_update = 1.0 / (c.rate_hz * sc.plant.dt);
    if (steps_per_update - steps_per_update.round()).abs() > 1e-6 {
        return Err(v.err(
            "controller.rate_hz",
            format!(
                "must divide the physics rate {} Hz evenly",
                1.0 / sc.plant.dt
            ),
        ));
    }
    match &c.scheme {
        SchemeSpec::Ibuvs(g) => {
            v.finite("controller.scheme.alpha1", g.alpha1)?;
            if !(g.alpha1 > 0.0 && g.alpha1 <= 1.0) {
                return Err(v.err(
                    "controller.scheme.alpha1",
                    format!("must be in (0, 1], got {}", g.alpha1),
                ));
            }
            v.positive("controller.scheme.k_y", g.k_y)?;
            v.len("controller.scheme.k_s", &g.k_s, n)?;
            for (i, k) in g.k_s.iter().enumerate() {
                v.positive(&format!("controller.scheme.k_s[{i}]"), *k)?;
            }
            v.non_negative("controller.scheme.psi_d_inv", g.psi_d_inv)?;
            v.non_negative("controller.scheme.psi_k_inv", g.psi_k_inv)?;
            v.non_negative("controller.scheme.psi_z_inv", g.psi_z_inv)?;
            v.positive("controller.scheme.image_scale", g.image_scale)?;
            v.positive("controller.scheme.depth_min", g.depth_min)?;
            v.positive("controller.scheme.depth_max", g.depth_max)?;
            v.positive("controller.scheme.sigma_threshold", g.sigma_threshold)?;
            v.non_negative("controller.scheme.mu_max", g.mu_max)?;
            v.non_negative("controller.scheme.ddq_r_filter_tau", g.ddq_r_filter_tau)?;
            match &g.gain {
                vs_control::GainSchedule::Constant { lambda } => {
                    v.positive("controller.scheme.gain.lambda", *lambda)?
                }
                vs_control::GainSchedule::Adaptive {
                    lambda_inf,
                    lambda_zero,
                    slope_zero,
                    error_unit_px,
                } => {
                    v.positive("controller.scheme.gain.lambda_inf", *lambda_inf)?;
                    v.positive("controller.scheme.gain.lambda_zero", *lambda_zero)?;
                    v.non_negative("controller.scheme.gain.slope_zero", *slope_zero)?;
                    v.positive("controller.scheme.gain.error_unit_px", *error_unit_px)?;
                }
            }
        }
        SchemeSpec::CalibratedIbvs(g) => {
            v.positive("controller.scheme.lambda", g.lambda)?;
            v.positive("controller.scheme.depth_estimate", g.depth_estimate)?;
            v.len("controller.scheme.joint_loop.k_v", &g.joint_loop.k_v, n)?;
        }
        SchemeSpec::Broyden(g) => {
            v.positive("controller.scheme.lambda", g.lambda)?;
            v.positive("controller.scheme.beta", g.beta)?;
            v.len("controller.scheme.joint_loop.k_v", &g.joint_loop.k_v, n)?;
        }
    }
    let p = &c.prior;
    v.positive("controller.prior.dynamics_scale", p.dynamics_scale)?;
    v.all_finite("controller.prior.intrinsics", &p.intrinsics)?;
    v.positive("controller.prior.intrinsics[0] (fx)", p.intrinsics[0])?;
    v.positive("controller.prior.intrinsics[1] (fy)", p.intrinsics[1])?;
    v.placement("controller.prior.placement", &p.placement, sc.mounting.kind)?;
    if let Some(f) = &p.features {
        for (i, x) in f.iter().enumerate() {
            v.all_finite(&format!("controller.prior.features[{i}]"), x)?;
        }
    }
    for (i, o) in sc.obstacles.iter().enumerate() {
        v.transform(&format!("obstacles[{i}].pose"), &o.pose)?;
        for (k, h) in o.half_extents.iter().enumerate() {
            v.positive(&format!("obstacles[{i}].half_extents[{k}]"), *h)?;
        }
    }
    v.positive("recording.scene_hz", sc.recording.scene_hz)?;
    v.positive("recording.series_hz", sc.recording.series_hz)?;
    Ok(())
}
