//! The compile step's conversions of the scenario's data sections into other crates' types:
//! `[sensor.render]` and `[sensor.tracker]` into the rendered camera's settings, parsed once
//! (when the world is built) with every rule of vs-render's `validate`.

use std::path::Path;

use vs_render::{RenderConfig, RenderError, RenderedSensorConfig, TrackerConfig};
use vs_scenario::{ScenarioError, SensorKind, SensorSpec};

/// The rendered camera's settings of `sensor` (defaults filled in) when `sensor.kind =
/// "rendered"`, `None` for the analytic camera; errors name `file` and the dotted field
/// (`sensor.render.supersample`).
pub fn rendered_sensor(
    sensor: &SensorSpec,
    file: &Path,
) -> Result<Option<RenderedSensorConfig>, ScenarioError> {
    if sensor.kind != SensorKind::Rendered {
        return Ok(None);
    }
    let render: RenderConfig = match &sensor.render {
        Some(t) => vs_scenario::parse_section(file, "sensor.render", t)?,
        None => RenderConfig::default(),
    };
    let tracker: TrackerConfig = match &sensor.tracker {
        Some(t) => vs_scenario::parse_section(file, "sensor.tracker", t)?,
        None => TrackerConfig::default(),
    };
    let config = RenderedSensorConfig { render, tracker };
    // vs-render names its fields `render.*` / `tracker.*`.
    config.validate("scenario").map_err(|e| match e {
        RenderError::Invalid { field, reason, .. } => ScenarioError::Invalid {
            file: file.to_path_buf(),
            field: format!("sensor.{field}"),
            reason,
        },
        other => ScenarioError::Invalid {
            file: file.to_path_buf(),
            field: "sensor".into(),
            reason: other.to_string(),
        },
    })?;
    Ok(Some(config))
}
