//! Field-by-field validation after parsing; every error names the file and the dotted field.

mod toml_error;

pub(crate) use toml_error::{find_in_table, parse_error};

use crate::{LoadedScenario, ScenarioError, Transform3x4};

struct V<'a> {
    s: &'a LoadedScenario,
}

/// Largest |RᵀR − I| entry accepted: the paper prints rotations to two decimals.
pub const ROTATION_TOLERANCE: f64 = 0.03;

/// Largest |translation| (m) of a transform: far beyond any set-up, small enough that the
/// projection matrices built from it stay finite.
pub const MAX_TRANSLATION: f64 = 1e6;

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
                    format!(
                        "does not apply to {} (it takes {cam_name} and {board_name})",
                        kind_name(kind)
                    ),
                ));
            }
        }
        let cam = cam.ok_or_else(|| {
            self.err(
                &format!("{prefix}.{cam_name}"),
                format!("missing: {} needs it", kind_name(kind)),
            )
        })?;
        let board = board.ok_or_else(|| {
            self.err(
                &format!("{prefix}.{board_name}"),
                format!("missing: {} needs it", kind_name(kind)),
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
            return self.all_finite(field, v);
        }
        // Name the per-joint lists that agree on n, so that the odd one out is clear.
        let agree: Vec<&str> = per_joint_lists(&self.s.scenario)
            .into_iter()
            .filter(|&(name, len)| len == n && name != field)
            .map(|(name, _)| name)
            .collect();
        let why = match agree.as_slice() {
            [] => String::new(),
            [one] => format!(", as {one} has"),
            [rest @ .., last] => format!(", as {} and {last} have", rest.join(", ")),
        };
        Err(self.err(
            field,
            format!("needs {n} entries (one per joint{why}), got {}", v.len()),
        ))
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
            // A finite but huge translation overflows M̄ = Ω[R|P] and θ_k to inf (found by
            // tests/fuzz_loaders.rs).
            if row[3].abs() > MAX_TRANSLATION {
                return Err(self.err(
                    &format!("{field}[{r}][3]"),
                    format!(
                        "translation {} m is out of range (at most {MAX_TRANSLATION:e} m)",
                        row[3]
                    ),
                ));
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

/// How a mounting kind is spelled in the file.
fn kind_name(kind: crate::MountingKind) -> &'static str {
    match kind {
        crate::MountingKind::EyeToHand => "eye_to_hand",
        crate::MountingKind::EyeInHand => "eye_in_hand",
    }
}

/// The required lists with one entry per joint, with their lengths (the scheme's own per-joint
/// gains are checked by its parser, against the URDF's joint count).
fn per_joint_lists(sc: &crate::Scenario) -> Vec<(&'static str, usize)> {
    vec![
        ("robot.initial_q", sc.robot.initial_q.len()),
        ("plant.armature", sc.plant.armature.len()),
        ("trajectory.center_q", sc.trajectory.center_q.len()),
    ]
}

/// The number of joints the file means: the length most of its per-joint lists share (ties go to
/// `robot.initial_q`), so that one list of the wrong length is the one blamed. The URDF's joint
/// count is checked against it when the world is built.
fn joint_count(sc: &crate::Scenario) -> usize {
    let lists = per_joint_lists(sc);
    let votes = |n: usize| lists.iter().filter(|&&(_, len)| len == n).count();
    let q = sc.robot.initial_q.len();
    lists
        .iter()
        .map(|&(_, len)| len)
        .filter(|&len| len > 0)
        .fold(
            q,
            |best, len| {
                if votes(len) > votes(best) { len } else { best }
            },
        )
}

/// Checks every field of a parsed scenario, in the file's order; the first bad field is
/// reported.
pub fn scenario(s: &LoadedScenario) -> Result<(), ScenarioError> {
    let v = V { s };
    let sc = &s.scenario;
    v.positive("duration", sc.duration)?;
    v.file("robot.urdf", &sc.robot.urdf)?;
    let n = joint_count(sc);
    if n == 0 {
        return Err(v.err("robot.initial_q", "must list one angle per joint"));
    }
    robot_and_plant(&v, sc, n)?;
    v.file("camera.file", &sc.camera.file)?;
    v.file("board.file", &sc.board.file)?;
    v.placement("mounting", &sc.mounting.placement(), sc.mounting.kind)?;
    sensor(&v, sc)?;
    trajectory(&v, sc, n)?;
    controller_rate(&v, sc)?;
    // `[controller.scheme]` is the registered scheme's: its parser checks it (testbed).
    prior(&v, sc)?;
    for (i, o) in sc.obstacles.iter().enumerate() {
        v.transform(&format!("obstacles[{i}].pose"), &o.pose)?;
        for (k, h) in o.half_extents.iter().enumerate() {
            v.positive(&format!("obstacles[{i}].half_extents[{k}]"), *h)?;
        }
    }
    v.positive("recording.scene_hz", sc.recording.scene_hz)?;
    v.positive("recording.series_hz", sc.recording.series_hz)?;
    faults(&v, sc, n)?;
    watchdog(&v, sc)?;
    Ok(())
}

/// `[robot]` initial state and `[plant]`: one entry per joint, the physics step.
fn robot_and_plant(v: &V<'_>, sc: &crate::Scenario, n: usize) -> Result<(), ScenarioError> {
    v.len("robot.initial_q", &sc.robot.initial_q, n)?;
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
    // plant.substeps: its limit lives in one place, `vs_plant::PlantConfig::SUBSTEPS`, checked
    // when the plant is built (the error names the file and the field).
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
    if let Some(ab) = &sc.plant.as_built {
        as_built(v, ab, n)?;
    }
    Ok(())
}

/// `[plant.as_built]`: positive mass scales, one per moving link; mounted bodies with a positive
/// mass and finite, non-negative moments.
fn as_built(v: &V<'_>, ab: &crate::AsBuiltSpec, n: usize) -> Result<(), ScenarioError> {
    if let Some(s) = &ab.link_mass_scale {
        v.len("plant.as_built.link_mass_scale", s, n)?;
        for (i, x) in s.iter().enumerate() {
            v.positive(&format!("plant.as_built.link_mass_scale[{i}]"), *x)?;
        }
    }
    for (k, m) in ab.mounted.iter().enumerate() {
        let f = format!("plant.as_built.mounted[{k}]");
        v.positive(&format!("{f}.mass_kg"), m.mass_kg)?;
        v.all_finite(&format!("{f}.com_m"), &m.com_m)?;
        if let Some(i) = &m.inertia_kgm2 {
            for (j, x) in i.iter().enumerate() {
                v.non_negative(&format!("{f}.inertia_kgm2[{j}]"), *x)?;
            }
        }
    }
    Ok(())
}

/// `[sensor]`: frame rate, noise, drops, latency.
fn sensor(v: &V<'_>, sc: &crate::Scenario) -> Result<(), ScenarioError> {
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
    match se.kind {
        crate::SensorKind::Analytic => {
            for (field, given) in [
                ("sensor.render", se.render.is_some()),
                ("sensor.tracker", se.tracker.is_some()),
            ] {
                if given {
                    return Err(v.err(
                        field,
                        "applies only to a rendered camera: set sensor.kind = \"rendered\" or remove it",
                    ));
                }
            }
        }
        crate::SensorKind::Rendered => {
            if se.continuous {
                return Err(v.err(
                    "sensor.continuous",
                    "a rendered camera renders on its frame clock: continuous = true needs sensor.kind = \"analytic\"",
                ));
            }
            if !sc.obstacles.is_empty() {
                return Err(v.err(
                    "sensor.kind",
                    "the rendered camera draws the board and the arm's capsules but not the scenario's [[obstacles]] boxes: use sensor.kind = \"analytic\" with obstacles",
                ));
            }
            // `[sensor.render]` and `[sensor.tracker]` are the renderer's: parsed and checked
            // by the testbed's compile step.
        }
    }
    Ok(())
}

/// `[trajectory]`: the desired circle.
fn trajectory(v: &V<'_>, sc: &crate::Scenario, n: usize) -> Result<(), ScenarioError> {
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
    Ok(())
}

/// `controller.rate_hz` and `controller.update_on` against the physics and the camera.
fn controller_rate(v: &V<'_>, sc: &crate::Scenario) -> Result<(), ScenarioError> {
    let c = &sc.controller;
    let se = &sc.sensor;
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
    if c.update_on != crate::UpdateOn::Clock {
        let mode = match c.update_on {
            crate::UpdateOn::Split => "split",
            _ => "frame",
        };
        if sc.sensor.continuous {
            return Err(v.err(
                "controller.update_on",
                format!("\"{mode}\" needs frames: sensor.continuous must be false"),
            ));
        }
        if (c.rate_hz - se.frame_rate_hz).abs() > 1e-9 * se.frame_rate_hz {
            return Err(v.err(
                "controller.rate_hz",
                format!(
                    "with update_on = \"{mode}\" it must equal sensor.frame_rate_hz ({} Hz), got {}",
                    se.frame_rate_hz, c.rate_hz
                ),
            ));
        }
    }
    if let Some(timeout) = c.driver.command_timeout {
        v.positive("controller.driver.command_timeout", timeout)?;
    }
    let steps_per_update = 1.0 / (c.rate_hz * sc.plant.dt);
    if c.update_on == crate::UpdateOn::Clock
        && (steps_per_update - steps_per_update.round()).abs() > 1e-6
    {
        return Err(v.err(
            "controller.rate_hz",
            format!(
                "must divide the physics rate {} Hz evenly (got {steps_per_update:.3} physics steps per control update)",
                1.0 / sc.plant.dt
            ),
        ));
    }
    Ok(())
}

/// `[controller.prior]`: what the controller is told about the unknowns.
fn prior(v: &V<'_>, sc: &crate::Scenario) -> Result<(), ScenarioError> {
    let p = &sc.controller.prior;
    v.positive("controller.prior.dynamics_scale", p.dynamics_scale)?;
    v.all_finite("controller.prior.intrinsics", &p.intrinsics)?;
    v.positive("controller.prior.intrinsics[0] (fx)", p.intrinsics[0])?;
    v.positive("controller.prior.intrinsics[1] (fy)", p.intrinsics[1])?;
    v.placement("controller.prior.placement", &p.placement, sc.mounting.kind)?;
    // Required: the board file's layout is the truth, which the controller never reads.
    let Some(f) = &p.features else {
        return Err(v.err(
            "controller.prior.features",
            crate::PriorSpec::FEATURES_MISSING,
        ));
    };
    for (i, x) in f.iter().enumerate() {
        v.all_finite(&format!("controller.prior.features[{i}]"), x)?;
    }
    Ok(())
}

/// `[watchdog]`: the checks' rate and thresholds.
fn watchdog(v: &V<'_>, sc: &crate::Scenario) -> Result<(), ScenarioError> {
    let w = &sc.watchdog;
    v.positive("watchdog.check_hz", w.check_hz)?;
    v.finite("watchdog.estimate_growth_factor", w.estimate_growth_factor)?;
    if w.estimate_growth_factor <= 1.0 {
        return Err(v.err(
            "watchdog.estimate_growth_factor",
            format!(
                "must be above 1 (a factor on the initial norm), got {}",
                w.estimate_growth_factor
            ),
        ));
    }
    v.non_negative("watchdog.depth_tolerance_m", w.depth_tolerance_m)?;
    v.non_negative("watchdog.energy_margin_j", w.energy_margin_j)?;
    v.non_negative("watchdog.energy_margin_fraction", w.energy_margin_fraction)?;
    Ok(())
}

/// `[[faults]]`: times inside the run, joints of the robot, finite magnitudes. The feature
/// numbers are checked against the board when the world is built (the board is an asset).
fn faults(v: &V<'_>, sc: &crate::Scenario, n: usize) -> Result<(), ScenarioError> {
    use crate::FaultSpec;
    for (i, f) in sc.faults.iter().enumerate() {
        let p = format!("faults[{i}]");
        let start = f.start();
        v.non_negative(&format!("{p}.start"), start)?;
        if start >= sc.duration {
            return Err(v.err(
                &format!("{p}.start"),
                format!(
                    "{start} s is not inside the run (duration {} s)",
                    sc.duration
                ),
            ));
        }
        if let Some(end) = f.end() {
            v.finite(&format!("{p}.end"), end)?;
            if end <= start {
                return Err(v.err(
                    &format!("{p}.end"),
                    format!("must be after start ({start} s), got {end} s"),
                ));
            }
            if end > sc.duration {
                return Err(v.err(
                    &format!("{p}.end"),
                    format!("{end} s is after the end of the run ({} s)", sc.duration),
                ));
            }
        }
        let joint = |j: usize| -> Result<(), ScenarioError> {
            if (1..=n).contains(&j) {
                Ok(())
            } else {
                Err(v.err(
                    &format!("{p}.joint"),
                    format!("joints are numbered 1 to {n}, got {j}"),
                ))
            }
        };
        match f {
            FaultSpec::Occlusion { feature, .. } => {
                if *feature == 0 {
                    return Err(v.err(
                        &format!("{p}.feature"),
                        "features are numbered from 1 (as u1, v1 in the trace), got 0",
                    ));
                }
            }
            FaultSpec::CameraFreeze { .. } | FaultSpec::CameraDrop { .. } => {}
            FaultSpec::Payload {
                mass_kg, offset_m, ..
            } => {
                v.positive(&format!("{p}.mass_kg"), *mass_kg)?;
                v.all_finite(&format!("{p}.offset_m"), offset_m)?;
            }
            FaultSpec::TorqueDisturbance {
                joint: j,
                torque_nm,
                ..
            } => {
                joint(*j)?;
                v.finite(&format!("{p}.torque_nm"), *torque_nm)?;
            }
            FaultSpec::EncoderBias {
                joint: j, bias_rad, ..
            } => {
                joint(*j)?;
                v.finite(&format!("{p}.bias_rad"), *bias_rad)?;
            }
        }
    }
    Ok(())
}
