//! Field-by-field validation after parsing; every error names the file and the dotted field.

use crate::{LoadedScenario, ScenarioError, SchemeSpec, Transform3x4};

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
    fn positive_or_off(&self, field: &str, v: f64) -> Result<(), ScenarioError> {
        if v > 0.0 && !v.is_nan() {
            Ok(())
        } else {
            Err(self.err(
                field,
                format!("must be a positive number or \"off\", got {v}"),
            ))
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

/// The required lists with one entry per joint, with their lengths.
fn per_joint_lists(sc: &crate::Scenario) -> Vec<(&'static str, usize)> {
    let mut lists = vec![
        ("robot.initial_q", sc.robot.initial_q.len()),
        ("plant.armature", sc.plant.armature.len()),
        ("trajectory.center_q", sc.trajectory.center_q.len()),
    ];
    match &sc.controller.scheme {
        SchemeSpec::Ibuvs(g) => lists.push(("controller.scheme.k_s", g.k_s.len())),
        SchemeSpec::CalibratedIbvs(g) => {
            lists.push(("controller.scheme.joint_loop.k_v", g.joint_loop.k_v.len()))
        }
        SchemeSpec::Broyden(g) => {
            lists.push(("controller.scheme.joint_loop.k_v", g.joint_loop.k_v.len()))
        }
    }
    lists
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

pub fn scenario(s: &LoadedScenario) -> Result<(), ScenarioError> {
    let v = V { s };
    let sc = &s.scenario;
    v.positive("duration", sc.duration)?;
    v.file("robot.urdf", &sc.robot.urdf)?;
    let n = joint_count(sc);
    if n == 0 {
        return Err(v.err("robot.initial_q", "must list one angle per joint"));
    }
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
    if c.update_on == crate::UpdateOn::Frame {
        if sc.sensor.continuous {
            return Err(v.err(
                "controller.update_on",
                "\"frame\" needs frames: sensor.continuous must be false".to_string(),
            ));
        }
        if (c.rate_hz - se.frame_rate_hz).abs() > 1e-9 * se.frame_rate_hz {
            return Err(v.err(
                "controller.rate_hz",
                format!(
                    "with update_on = \"frame\" it must equal sensor.frame_rate_hz ({} Hz), got {}",
                    se.frame_rate_hz, c.rate_hz
                ),
            ));
        }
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
            if g.units.image_scale == vs_control::UnitSource::Explicit {
                v.positive("controller.scheme.image_scale", g.image_scale)?;
            }
            v.positive("controller.scheme.depth_min", g.depth_min)?;
            v.positive_or_off("controller.scheme.depth_max", g.depth_max)?;
            if g.depth_max <= g.depth_min {
                return Err(v.err(
                    "controller.scheme.depth_max",
                    format!(
                        "must exceed depth_min ({} m), got {}",
                        g.depth_min, g.depth_max
                    ),
                ));
            }
            v.positive("controller.scheme.sigma_threshold", g.sigma_threshold)?;
            v.non_negative("controller.scheme.mu_max", g.mu_max)?;
            v.non_negative("controller.scheme.ddq_r_filter_tau", g.ddq_r_filter_tau)?;
            v.positive_or_off("controller.scheme.max_pixel_age", g.max_pixel_age)?;
            // Every frame arrives latency + up to one period after capture: a limit below that
            // would call every frame stale and switch the image feedback off for good.
            let newest_age = (sc.sensor.latency_frames as f64 + 1.0) / sc.sensor.frame_rate_hz;
            if !sc.sensor.continuous && g.max_pixel_age <= newest_age {
                return Err(v.err(
                    "controller.scheme.max_pixel_age",
                    format!(
                        "must exceed the sensor's latency plus one frame period ({newest_age:.4} s), got {}",
                        g.max_pixel_age
                    ),
                ));
            }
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
                    if g.units.error_unit_px == vs_control::UnitSource::Explicit {
                        v.positive("controller.scheme.gain.error_unit_px", *error_unit_px)?;
                    }
                }
            }
            // Law mode, law features, robust adaptation (issue 11); the feature numbers are
            // checked against the board when the controller is built.
            g.validate_options(n, None).map_err(|e| match e {
                vs_control::ControlError::BadConfig { field, reason } => {
                    v.err(&format!("controller.scheme.{field}"), reason)
                }
                other => v.err("controller.scheme", other.to_string()),
            })?;
            // "prior" units come from the prior's intrinsics (checked below); resolving here
            // reports a unit that cannot be resolved at load time.
            let [fx, fy, ..] = sc.controller.prior.intrinsics;
            if fx.is_finite() && fx > 0.0 && fy.is_finite() && fy > 0.0 {
                crate::resolve_ibuvs_units(g, &sc.controller.prior)
                    .map_err(|e| v.err(&e.field, e.reason))?;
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
    faults(&v, sc, n)?;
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

/// A TOML error as a [`ScenarioError::Parse`], prefixed with the dotted field it is about where
/// that can be told from the text. The parser's own message (key, line, column, snippet) names
/// the key of a wrong value, but inside an internally tagged table (`[controller.scheme]`,
/// `[controller.scheme.gain]`) serde buffers the table first and the parser can then only point
/// at the table's header, with a message such as `invalid type: string "3e-4", expected f64`.
pub(crate) fn parse_error(
    text: &str,
    file: &std::path::Path,
    e: &toml::de::Error,
) -> ScenarioError {
    let message = e.to_string();
    let field = e
        .span()
        .and_then(|span| locate_parse_error(text, span.start, e.message()));
    ScenarioError::Parse {
        file: file.to_path_buf(),
        reason: match field {
            Some(f) => format!("field `{f}`: {message}"),
            None => message,
        },
    }
}

/// The dotted path of the field a parse error at byte `at` is about, if it can be found.
fn locate_parse_error(text: &str, at: usize, message: &str) -> Option<String> {
    let at = at.min(text.len());
    let line_start = text.get(..at)?.rfind('\n').map_or(0, |i| i + 1);
    let line = text[line_start..].lines().next().unwrap_or("").trim();
    let header =
        table_header(line).map(|(path, array)| resolve_header(text, line_start, path, array));
    let missing = backticked(message, "missing field `");
    if let Some(key) = missing {
        return match header {
            // A missing field is reported at the header of its table; when the table has
            // sub-tables it may be one of theirs (tagged tables are buffered whole), so say nothing.
            Some(path) => {
                let table = lookup(text, &path)?;
                (!table.values().any(|v| v.is_table())).then(|| join(&path, key))
            }
            None if at == 0 => Some(key.to_owned()),
            None => key_line(text, line_start, line).map(|k| format!("{k}.{key}")),
        };
    }
    match header {
        Some(path) => {
            let table = lookup(text, &path)?;
            let rel = find_in_table(&table, message)?;
            Some(join(&path, &rel))
        }
        None => key_line(text, line_start, line),
    }
}

/// `[a.b]` → (["a", "b"], false), `[[obstacles]]` → (["obstacles"], true).
fn table_header(line: &str) -> Option<(Vec<String>, bool)> {
    let line = line.split('#').next().unwrap_or("").trim();
    let (inner, array) = if let Some(s) = line.strip_prefix("[[") {
        (s.strip_suffix("]]")?, true)
    } else {
        (line.strip_prefix('[')?.strip_suffix(']')?, false)
    };
    let ok = |c: char| c.is_ascii_alphanumeric() || "_-. \"'".contains(c);
    if inner.trim().is_empty() || !inner.chars().all(ok) {
        return None;
    }
    let parts = inner
        .split('.')
        .map(|p| p.trim().trim_matches(|c| c == '"' || c == '\'').to_owned())
        .collect();
    Some((parts, array))
}

/// A header's dotted path, with the index of an array-of-tables entry (`obstacles[1]`).
fn resolve_header(text: &str, line_start: usize, path: Vec<String>, array: bool) -> String {
    let mut s = path.join(".");
    if array {
        let index = text[..line_start]
            .lines()
            .filter(|l| table_header(l.trim()) == Some((path.clone(), true)))
            .count();
        s = format!("{s}[{index}]");
    }
    s
}

/// For a `key = value` line, the key's dotted path under the nearest table header above it.
fn key_line(text: &str, line_start: usize, line: &str) -> Option<String> {
    if line.starts_with('#') {
        return None;
    }
    let (key, _) = line.split_once('=')?;
    let key = key.trim().trim_matches(|c| c == '"' || c == '\'');
    let bare = |c: char| c.is_ascii_alphanumeric() || "_-.".contains(c);
    if key.is_empty() || !key.chars().all(bare) {
        return None;
    }
    // The starts of the lines above (each just after a `\n`, so char boundaries), searched
    // nearest first.
    let starts = std::iter::once(0)
        .chain(text[..line_start].match_indices('\n').map(|(i, _)| i + 1))
        .filter(|&s| s < line_start)
        .collect::<Vec<_>>();
    for &start in starts.iter().rev() {
        let l = text[start..].lines().next().unwrap_or("");
        if let Some((path, array)) = table_header(l.trim()) {
            let table = resolve_header(text, start, path, array);
            return Some(join(&table, key));
        }
    }
    Some(key.to_owned())
}

fn join(table: &str, key: &str) -> String {
    if table.is_empty() {
        key.to_owned()
    } else {
        format!("{table}.{key}")
    }
}

/// The untyped table at a dotted header path (arrays of tables by their `[i]`).
fn lookup(text: &str, path: &str) -> Option<toml::Table> {
    let doc: toml::Table = toml::from_str(text).ok()?;
    let mut t = doc;
    for seg in path.split('.') {
        let (name, index) = match seg.strip_suffix(']').and_then(|s| s.split_once('[')) {
            Some((n, i)) => (n, Some(i.parse::<usize>().ok()?)),
            None => (seg, None),
        };
        let v = t.remove(name)?;
        t = match (v, index) {
            (toml::Value::Table(t), None) => t,
            (toml::Value::Array(mut a), Some(i)) if i < a.len() => match a.swap_remove(i) {
                toml::Value::Table(t) => t,
                _ => return None,
            },
            _ => return None,
        };
    }
    Some(t)
}

/// The text between `prefix` and the next backtick of `message`.
fn backticked<'m>(message: &'m str, prefix: &str) -> Option<&'m str> {
    let rest = &message[message.find(prefix)? + prefix.len()..];
    Some(&rest[..rest.find('`')?])
}

/// Inside a table reported as a whole, the one key (dotted, relative) the serde message is about:
/// the unknown field, or the one value of the unexpected type and value.
fn find_in_table(table: &toml::Table, message: &str) -> Option<String> {
    let mut hits = Vec::new();
    if let Some(key) = backticked(message, "unknown field `") {
        walk(table, "", &mut |path, k, _| {
            if k == key {
                hits.push(path.to_owned());
            }
        });
    } else if let Some(variant) = backticked(message, "unknown variant `") {
        walk(table, "", &mut |path, _, v| {
            if v.as_str() == Some(variant) {
                hits.push(path.to_owned());
            }
        });
    } else {
        let unexpected = message
            .strip_prefix("invalid type: ")
            .or_else(|| message.strip_prefix("invalid value: "))?;
        let unexpected = unexpected.split(", expected").next()?;
        let number = |prefix: &str| {
            unexpected
                .strip_prefix(prefix)
                .and_then(|s| s.strip_prefix('`')?.strip_suffix('`'))
                .map(str::to_owned)
        };
        walk(table, "", &mut |path, _, v| {
            let matches = match v {
                toml::Value::String(s) => unexpected == format!("string {s:?}"),
                toml::Value::Float(f) => number("floating point ")
                    .and_then(|x| x.parse::<f64>().ok())
                    .is_some_and(|x| x == *f || (x.is_nan() && f.is_nan())),
                toml::Value::Integer(i) => number("integer ").is_some_and(|x| x == i.to_string()),
                toml::Value::Boolean(b) => number("boolean ").is_some_and(|x| x == b.to_string()),
                toml::Value::Array(_) => unexpected == "sequence",
                toml::Value::Table(_) => unexpected == "map",
                toml::Value::Datetime(_) => false,
            };
            if matches {
                hits.push(path.to_owned());
            }
        });
    }
    match hits.as_slice() {
        [one] => Some(one.clone()),
        _ => None,
    }
}

/// Calls `f(dotted path, key, value)` for every key of `table` and of its sub-tables.
fn walk(table: &toml::Table, prefix: &str, f: &mut dyn FnMut(&str, &str, &toml::Value)) {
    for (k, v) in table {
        let path = join(prefix, k);
        f(&path, k, v);
        if let toml::Value::Table(t) = v {
            walk(t, &path, f);
        }
    }
}
