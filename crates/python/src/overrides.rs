//! Scenario overrides from a Python dict: the keys of `testbed sweep --param`
//! ([`testbed::study::ParamKey`], applied by its own [`ParamKey::apply`]) and any scenario field
//! as a dotted path into the TOML (`"duration"`, `"sensor.noise_sigma_px"`,
//! `"controller.scheme.k_y"`), checked by the scenario crate's validator and the scheme's
//! registered parser.

use anyhow::{Context, Result, anyhow, bail};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};
use testbed::study::ParamKey;
use vs_scenario::LoadedScenario;

/// One override.
#[derive(Clone, Debug, PartialEq)]
pub enum Override {
    /// A sweep key and its value.
    Param(ParamKey, f64),
    /// A field (dotted path) and its TOML value.
    Field(String, toml::Value),
}

/// A Python value as TOML: bool, int, float, str, list/tuple, dict, and anything with
/// `tolist()` (NumPy arrays and scalars).
pub fn toml_of(v: &Bound<'_, PyAny>) -> PyResult<toml::Value> {
    if v.is_instance_of::<PyBool>() {
        return Ok(toml::Value::Boolean(v.extract()?));
    }
    if v.is_instance_of::<PyInt>() {
        return Ok(toml::Value::Integer(v.extract()?));
    }
    if v.is_instance_of::<PyFloat>() {
        return Ok(toml::Value::Float(v.extract()?));
    }
    if v.is_instance_of::<PyString>() {
        return Ok(toml::Value::String(v.extract()?));
    }
    if v.is_instance_of::<PyList>() || v.is_instance_of::<PyTuple>() {
        let items = v
            .try_iter()?
            .map(|x| toml_of(&x?))
            .collect::<PyResult<Vec<_>>>()?;
        return Ok(toml::Value::Array(items));
    }
    if let Ok(d) = v.cast::<PyDict>() {
        let mut t = toml::map::Map::new();
        for (k, x) in d.iter() {
            t.insert(k.extract::<String>()?, toml_of(&x)?);
        }
        return Ok(toml::Value::Table(t));
    }
    if v.hasattr("tolist")? {
        return toml_of(&v.call_method0("tolist")?);
    }
    Err(pyo3::exceptions::PyTypeError::new_err(format!(
        "override value {}: not a bool, number, string, list or dict",
        v.repr()?
    )))
}

/// The overrides of a Python dict, in its order: a key of [`ParamKey::ALL`] is a sweep key (its
/// value a number), any other a dotted field path.
pub fn parse(d: Option<&Bound<'_, PyDict>>) -> PyResult<Vec<Override>> {
    let Some(d) = d else {
        return Ok(Vec::new());
    };
    let mut out = Vec::new();
    for (k, v) in d.iter() {
        let key: String = k.extract()?;
        match ParamKey::parse(&key) {
            Ok(p) => {
                let x: f64 = v.extract().map_err(|_| {
                    crate::IbuvsError::new_err(format!(
                        "override `{key}` (a sweep parameter): expected a number, got {}",
                        v.repr().map_or_else(|_| "?".into(), |r| r.to_string())
                    ))
                })?;
                out.push(Override::Param(p, x));
            }
            Err(_) => out.push(Override::Field(key, toml_of(&v)?)),
        }
    }
    Ok(out)
}

/// Sets `path` (dotted) in a TOML table; every table on the way must exist. An integer given
/// for a float field becomes a float.
fn set_path(root: &mut toml::Value, path: &str, value: toml::Value) -> Result<()> {
    let parts: Vec<&str> = path.split('.').collect();
    if parts.iter().any(|p| p.is_empty()) {
        bail!("override `{path}`: empty component in the field path");
    }
    let (last, parents) = parts
        .split_last()
        .ok_or_else(|| anyhow!("empty override key"))?;
    let mut node = root;
    for (i, p) in parents.iter().enumerate() {
        let here = parts[..=i].join(".");
        node = node
            .as_table_mut()
            .ok_or_else(|| anyhow!("override `{path}`: field `{here}` is not a table"))?
            .get_mut(*p)
            .ok_or_else(|| anyhow!("override `{path}`: the scenario has no field `{here}`"))?;
    }
    let table = node
        .as_table_mut()
        .ok_or_else(|| anyhow!("override `{path}`: its parent is not a table"))?;
    let value = match (table.get(*last), value) {
        (Some(toml::Value::Float(_)), toml::Value::Integer(i)) => toml::Value::Float(i as f64),
        (_, v) => v,
    };
    table.insert((*last).to_string(), value);
    Ok(())
}

/// The scenario with `overrides` applied: the field paths first (the result re-read and
/// validated by the scenario crate, so errors name the file and the field), then the sweep keys
/// in their given order (`image_unit_px` last, as `testbed sweep` applies it), then the whole
/// checked again.
pub fn apply(loaded: LoadedScenario, overrides: &[Override]) -> Result<LoadedScenario> {
    if overrides.is_empty() {
        return Ok(loaded);
    }
    let file = loaded.path.display().to_string();
    let fields: Vec<_> = overrides
        .iter()
        .filter_map(|o| match o {
            Override::Field(k, v) => Some((k, v)),
            Override::Param(..) => None,
        })
        .collect();
    let mut loaded = if fields.is_empty() {
        loaded
    } else {
        let mut value = toml::Value::try_from(&loaded.scenario)
            .map_err(|e| anyhow!("{file}: cannot re-serialise the scenario: {e}"))?;
        for (k, v) in fields {
            set_path(&mut value, k, v.clone()).with_context(|| file.clone())?;
        }
        let text = toml::to_string(&value)
            .map_err(|e| anyhow!("{file}: cannot write the overridden scenario: {e}"))?;
        vs_scenario::parse(&text, &loaded.path, &loaded.root)
            .with_context(|| "with the overrides applied".to_string())?
    };
    let (unit, others): (Vec<_>, Vec<_>) = overrides
        .iter()
        .filter_map(|o| match o {
            Override::Param(k, v) => Some((*k, *v)),
            Override::Field(..) => None,
        })
        .partition(|(k, _)| *k == ParamKey::ImageUnitPx);
    if !(unit.is_empty() && others.is_empty()) {
        for (k, v) in others.iter().chain(&unit) {
            k.apply(&mut loaded.scenario, *v, &file)?;
        }
        testbed::study::check(&loaded).context("with the overrides applied")?;
    }
    Ok(loaded)
}

/// Loads scenario `name_or_path` (under `root`) with `overrides` applied.
pub fn load(
    name_or_path: &str,
    root: &std::path::Path,
    overrides: &[Override],
) -> Result<LoadedScenario> {
    let path = vs_scenario::resolve(name_or_path, root)?;
    let loaded = vs_scenario::load(&path, root)?;
    apply(loaded, overrides)
}
