//! The `ibuvs` scheme (IBUVS-F, IBUVS-A, IBUVS-AAG): its file form, the one parse into
//! [`IbuvsConfig`] (every rule of [`IbuvsConfig::check`], the `"prior"` units filled from the
//! controller's own prior, their provenance) and the controller (31)-(46) built from the prior.

use anyhow::{Context, Result};
use schemars::JsonSchema;
use serde::de::{self, Deserializer, Unexpected, Visitor};
use serde::{Deserialize, Serialize, Serializer};
use serde_json::json;
use vs_control::{
    AdaptOn, Controller, Discretization, GainArgument, GainSchedule, Ibuvs, IbuvsConfig,
    IbuvsLimits, ImageUnits, InitialEstimates, JointSpeedUnit, LawMode, PixelFilter, ReferenceForm,
    RobustAdaptation, UnitSource,
};
use vs_scenario::{LoadedScenario, PriorSpec, ScenarioError};

use super::{BuildContext, Scheme, SchemeContext};

/// An image unit as a scenario gives it: `"prior"` (the prior's nominal focal length,
/// [`prior_focal_px`]) or an explicit number of pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum UnitSpec {
    /// The prior's nominal focal length √(fx·fy) of `controller.prior.intrinsics`.
    Prior,
    /// This many pixels.
    Value(f64),
}

impl Serialize for UnitSpec {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Self::Prior => s.serialize_str("prior"),
            Self::Value(v) => s.serialize_f64(*v),
        }
    }
}

impl JsonSchema for UnitSpec {
    fn schema_name() -> std::borrow::Cow<'static, str> {
        "UnitSpec".into()
    }

    fn json_schema(_: &mut schemars::SchemaGenerator) -> schemars::Schema {
        schemars::json_schema!({
            "description": "An image unit: \"prior\" (the prior's nominal focal length √(fx·fy) of `controller.prior.intrinsics`) or a number of pixels.",
            "anyOf": [{ "type": "number" }, { "const": "prior" }]
        })
    }
}

/// Accepts a number or one word (`"prior"` for a unit, `"off"` for a limit).
struct NumberOr(&'static str);

impl Visitor<'_> for NumberOr {
    type Value = Option<f64>;
    fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "a number or \"{}\"", self.0)
    }
    fn visit_f64<E: de::Error>(self, v: f64) -> Result<Option<f64>, E> {
        Ok(Some(v))
    }
    fn visit_i64<E: de::Error>(self, v: i64) -> Result<Option<f64>, E> {
        Ok(Some(v as f64))
    }
    fn visit_u64<E: de::Error>(self, v: u64) -> Result<Option<f64>, E> {
        Ok(Some(v as f64))
    }
    fn visit_str<E: de::Error>(self, v: &str) -> Result<Option<f64>, E> {
        if v == self.0 {
            Ok(None)
        } else {
            Err(E::invalid_value(Unexpected::Str(v), &self))
        }
    }
}

impl<'de> Deserialize<'de> for UnitSpec {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        Ok(d.deserialize_any(NumberOr("prior"))?
            .map_or(Self::Prior, Self::Value))
    }
}

/// A positive number, or `"off"` for +∞ (a limit that never binds).
mod number_or_off {
    use super::*;

    /// A number, or `"off"`.
    pub fn schema(_: &mut schemars::SchemaGenerator) -> schemars::Schema {
        schemars::json_schema!({ "anyOf": [{ "type": "number" }, { "const": "off" }] })
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(d.deserialize_any(NumberOr("off"))?.unwrap_or(f64::INFINITY))
    }

    pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        if *v == f64::INFINITY {
            s.serialize_str("off")
        } else {
            s.serialize_f64(*v)
        }
    }
}

fn is_default<T: Default + PartialEq>(v: &T) -> bool {
    *v == T::default()
}

/// [`GainSchedule`] as written.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
enum GainFile {
    Constant {
        lambda: f64,
    },
    Adaptive {
        lambda_inf: f64,
        lambda_zero: f64,
        slope_zero: f64,
        error_unit_px: UnitSpec,
    },
}

/// `[controller.scheme]` of kind `ibuvs` as written: the keys of [`IbuvsConfig`], in its order;
/// `image_scale` and `gain.error_unit_px` may be `"prior"`, `depth_max` and `max_pixel_age`
/// `"off"`; the options after `max_pixel_age` default to the behaviour before they existed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct IbuvsFile {
    name: String,
    gain: GainFile,
    alpha1: f64,
    k_y: f64,
    k_s: Vec<f64>,
    psi_d_inv: f64,
    psi_k_inv: f64,
    psi_z_inv: f64,
    image_scale: UnitSpec,
    depth_min: f64,
    #[serde(with = "number_or_off")]
    #[schemars(schema_with = "number_or_off::schema")]
    depth_max: f64,
    sigma_threshold: f64,
    mu_max: f64,
    ddq_r_filter_tau: f64,
    predict_pixels: bool,
    residual_warning: f64,
    #[serde(default = "vs_control::default_max_pixel_age", with = "number_or_off")]
    #[schemars(schema_with = "number_or_off::schema")]
    max_pixel_age: f64,
    #[serde(default, skip_serializing_if = "is_default")]
    law: LawMode,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    law_features: Vec<usize>,
    #[serde(default, skip_serializing_if = "is_default")]
    robust: RobustAdaptation,
    #[serde(default, skip_serializing_if = "is_default")]
    adapt_on: AdaptOn,
    /// `[controller.scheme.pixel_filter]` (issue 21); absent: none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pixel_filter: Option<PixelFilter>,
    /// [`IbuvsConfig::regressor_gravity`]; absent: true (the paper's Y_d, with g).
    #[serde(default = "yes", skip_serializing_if = "is_true")]
    regressor_gravity: bool,
    /// [`IbuvsConfig::reference`] (issue 20): `"printed"` (default) or `"fractional"`.
    #[serde(default, skip_serializing_if = "is_default")]
    reference: ReferenceForm,
    /// [`IbuvsConfig::joint_speed_unit`] (issue 20): `"rad/s"` (default) or `"deg/s"`.
    #[serde(default, skip_serializing_if = "is_default")]
    joint_speed_unit: JointSpeedUnit,
    /// [`IbuvsConfig::gain_argument`] (issue 20): `"image_error"` (default) or
    /// `"joint_reference"`.
    #[serde(default, skip_serializing_if = "is_default")]
    gain_argument: GainArgument,
    /// [`IbuvsConfig::discretization`]: `"explicit"` (default, the paper's literal law) or
    /// `"implicit"` (backward Euler of the fractional terms, [`Discretization::Implicit`]).
    #[serde(default, skip_serializing_if = "is_default")]
    discretization: Discretization,
    /// [`IbuvsConfig::prior_armature`] (kg·m² per joint); absent: none.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    prior_armature: Vec<f64>,
}

fn yes() -> bool {
    true
}

fn is_true(v: &bool) -> bool {
    *v
}

/// Where one number of the controller comes from, for the resolved-scenario JSON.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct UnitProvenance {
    /// Dotted field (`controller.scheme.image_scale`, `controller.scheme.gain.error_unit_px`).
    pub parameter: String,
    /// The number the controller gets.
    pub value: f64,
    /// Its unit.
    pub unit: String,
    /// `controller.prior.intrinsics` or `explicit number in the scenario`.
    pub source: String,
    /// How it was obtained.
    pub derivation: String,
}

/// The prior's nominal focal length √(fx·fy) (px) of `controller.prior.intrinsics`: the one
/// number a `"prior"` image unit means (the geometric mean, so that the normalised coordinates
/// of a non-square-pixel prior keep the pixel's area; fx itself when fx = fy).
pub fn prior_focal_px(prior: &PriorSpec) -> f64 {
    (prior.intrinsics[0] * prior.intrinsics[1]).sqrt()
}

/// The parsed `ibuvs` scheme: the configuration the controller gets (units resolved, every rule
/// applied) and the provenance of its units.
#[derive(Clone, Debug)]
pub struct IbuvsScheme {
    /// The configuration as the controller gets it.
    pub config: IbuvsConfig,
    /// Where `image_scale` and `gain.error_unit_px` came from.
    pub units: Vec<UnitProvenance>,
}

/// The registered parser of kind `ibuvs`.
pub fn parse(
    params: &toml::Table,
    ctx: &SchemeContext<'_>,
) -> Result<Box<dyn Scheme>, ScenarioError> {
    Ok(Box::new(IbuvsScheme::parse(params, ctx)?))
}

/// A unit as written: its number (the prior's focal length for `"prior"`) and source.
fn unit(u: UnitSpec, prior_f: f64) -> (f64, UnitSource) {
    match u {
        UnitSpec::Prior => (prior_f, UnitSource::Prior),
        UnitSpec::Value(v) => (v, UnitSource::Explicit),
    }
}

impl IbuvsScheme {
    /// The one parse of an `ibuvs` section: the file form, its `"prior"` units filled from
    /// `controller.prior.intrinsics` (never the true camera), [`IbuvsConfig::check`] with the
    /// robot's joints, the board's features and the sensor's newest pixel age.
    pub fn parse(params: &toml::Table, ctx: &SchemeContext<'_>) -> Result<Self, ScenarioError> {
        let f: IbuvsFile = ctx.section(params)?;
        let prior_f = prior_focal_px(ctx.prior);
        let (image_scale, image_src) = unit(f.image_scale, prior_f);
        let (gain, error_src) = match f.gain {
            GainFile::Constant { lambda } => {
                (GainSchedule::Constant { lambda }, UnitSource::Explicit)
            }
            GainFile::Adaptive {
                lambda_inf,
                lambda_zero,
                slope_zero,
                error_unit_px,
            } => {
                let (error_unit_px, src) = unit(error_unit_px, prior_f);
                let g = GainSchedule::Adaptive {
                    lambda_inf,
                    lambda_zero,
                    slope_zero,
                    error_unit_px,
                };
                (g, src)
            }
        };
        let config = IbuvsConfig {
            name: f.name,
            gain,
            alpha1: f.alpha1,
            k_y: f.k_y,
            k_s: f.k_s,
            psi_d_inv: f.psi_d_inv,
            psi_k_inv: f.psi_k_inv,
            psi_z_inv: f.psi_z_inv,
            image_scale,
            depth_min: f.depth_min,
            depth_max: f.depth_max,
            sigma_threshold: f.sigma_threshold,
            mu_max: f.mu_max,
            ddq_r_filter_tau: f.ddq_r_filter_tau,
            predict_pixels: f.predict_pixels,
            residual_warning: f.residual_warning,
            max_pixel_age: f.max_pixel_age,
            law: f.law,
            law_features: f.law_features,
            robust: f.robust,
            adapt_on: f.adapt_on,
            pixel_filter: f.pixel_filter,
            regressor_gravity: f.regressor_gravity,
            reference: f.reference,
            joint_speed_unit: f.joint_speed_unit,
            gain_argument: f.gain_argument,
            discretization: f.discretization,
            prior_armature: f.prior_armature,
            units: ImageUnits {
                image_scale: image_src,
                error_unit_px: error_src,
            },
        };
        let limits = IbuvsLimits {
            dof: ctx.dof,
            n_features: ctx.n_features,
            newest_pixel_age_s: ctx.newest_pixel_age_s(),
        };
        config.check(&limits).map_err(|e| ctx.control_error(e))?;
        let units = unit_provenance(&config, ctx.prior);
        Ok(Self { config, units })
    }

    /// The `ibuvs` scheme of a loaded scenario, parsed as [`super::parse_scheme`] does (joints
    /// from `robot.initial_q`, features unknown); an error for another kind.
    pub fn of(loaded: &LoadedScenario) -> Result<Self, ScenarioError> {
        let sc = &loaded.scenario;
        let ctx = SchemeContext::of(loaded, sc.robot.initial_q.len(), None);
        if sc.controller.scheme.kind != "ibuvs" {
            return Err(ctx.err(
                "kind",
                format!("is \"{}\", not \"ibuvs\"", sc.controller.scheme.kind),
            ));
        }
        Self::parse(&sc.controller.scheme.params, &ctx)
    }

    /// The scheme's data of this configuration (its file form: a unit whose source is
    /// [`UnitSource::Prior`] is written `"prior"`, so assign units with
    /// [`IbuvsConfig::set_image_scale`]).
    pub fn params(&self) -> toml::Table {
        match toml::Value::try_from(self.file_form()) {
            Ok(toml::Value::Table(t)) => t,
            other => unreachable!("the file form is a table: {other:?}"),
        }
    }

    /// The file form of the configuration as run (every default filled, units as written).
    fn file_form(&self) -> IbuvsFile {
        let c = self.config.clone();
        let to = |v: f64, src: UnitSource| match src {
            UnitSource::Prior => UnitSpec::Prior,
            UnitSource::Explicit => UnitSpec::Value(v),
        };
        let gain = match c.gain {
            GainSchedule::Constant { lambda } => GainFile::Constant { lambda },
            GainSchedule::Adaptive {
                lambda_inf,
                lambda_zero,
                slope_zero,
                error_unit_px,
            } => GainFile::Adaptive {
                lambda_inf,
                lambda_zero,
                slope_zero,
                error_unit_px: to(error_unit_px, c.units.error_unit_px),
            },
        };
        IbuvsFile {
            name: c.name,
            gain,
            alpha1: c.alpha1,
            k_y: c.k_y,
            k_s: c.k_s,
            psi_d_inv: c.psi_d_inv,
            psi_k_inv: c.psi_k_inv,
            psi_z_inv: c.psi_z_inv,
            image_scale: to(c.image_scale, c.units.image_scale),
            depth_min: c.depth_min,
            depth_max: c.depth_max,
            sigma_threshold: c.sigma_threshold,
            mu_max: c.mu_max,
            ddq_r_filter_tau: c.ddq_r_filter_tau,
            predict_pixels: c.predict_pixels,
            residual_warning: c.residual_warning,
            max_pixel_age: c.max_pixel_age,
            law: c.law,
            law_features: c.law_features,
            robust: c.robust,
            adapt_on: c.adapt_on,
            pixel_filter: c.pixel_filter,
            regressor_gravity: c.regressor_gravity,
            reference: c.reference,
            joint_speed_unit: c.joint_speed_unit,
            gain_argument: c.gain_argument,
            discretization: c.discretization,
            prior_armature: c.prior_armature,
        }
    }
}

/// Edits the `ibuvs` scheme of `loaded` as its typed configuration (for tests and tools that
/// vary a shipped scenario's controller): parsed, edited, written back as data; returns the
/// edited configuration with its units resolved.
pub fn edit_ibuvs(
    loaded: &mut LoadedScenario,
    edit: impl FnOnce(&mut IbuvsConfig),
) -> Result<IbuvsConfig, ScenarioError> {
    let mut scheme = IbuvsScheme::of(loaded)?;
    edit(&mut scheme.config);
    loaded.scenario.controller.scheme.params = scheme.params();
    Ok(IbuvsScheme::of(loaded)?.config)
}

/// Where each image unit of `c` came from: the prior's intrinsics or an explicit number.
fn unit_provenance(c: &IbuvsConfig, prior: &PriorSpec) -> Vec<UnitProvenance> {
    let [fx, fy, ..] = prior.intrinsics;
    let entry = |parameter: &str, value: f64, src: UnitSource| UnitProvenance {
        parameter: parameter.into(),
        value,
        unit: "px per controller image unit".into(),
        source: match src {
            UnitSource::Prior => "controller.prior.intrinsics".into(),
            UnitSource::Explicit => "explicit number in the scenario".into(),
        },
        derivation: match src {
            UnitSource::Prior => format!("\"prior\": sqrt(fx·fy) = sqrt({fx} · {fy})"),
            UnitSource::Explicit => "as written".into(),
        },
    };
    let mut out = vec![entry(
        "controller.scheme.image_scale",
        c.image_scale,
        c.units.image_scale,
    )];
    if let GainSchedule::Adaptive { error_unit_px, .. } = c.gain {
        out.push(entry(
            "controller.scheme.gain.error_unit_px",
            error_unit_px,
            c.units.error_unit_px,
        ));
    }
    out
}

impl Scheme for IbuvsScheme {
    fn build(&self, ctx: &BuildContext<'_>) -> Result<Box<dyn Controller>> {
        let p = ctx.prior;
        let (theta_k, theta_z) = p.theta_kz0.clone();
        let init = InitialEstimates {
            theta_d: p.theta_d0.clone(),
            theta_k,
            theta_z,
        };
        let c = Ibuvs::new(p.model.clone(), p.mounting, self.config.clone(), init)
            .with_context(|| ctx.field())?;
        Ok(Box::new(c))
    }

    fn as_run(&self) -> serde_json::Value {
        let mut v = serde_json::to_value(self.file_form()).unwrap_or_default();
        if let Some(o) = v.as_object_mut() {
            o.insert("kind".into(), json!("ibuvs"));
        }
        v
    }

    fn units(&self) -> Vec<UnitProvenance> {
        self.units.clone()
    }

    fn parameters(&self) -> serde_json::Value {
        parameter_provenance(&self.config)
    }

    fn depth_limits(&self) -> Option<(f64, f64)> {
        Some((self.config.depth_min, self.config.depth_max))
    }
}

/// Every other IBUVS parameter that has a physical unit, with its value, unit and source (all
/// explicit numbers of the scenario: the gains and bounds are chosen, never read from the plant).
fn parameter_provenance(c: &IbuvsConfig) -> serde_json::Value {
    let entry = |name: &str, value: serde_json::Value, unit: &str| {
        json!({
            "parameter": format!("controller.scheme.{name}"),
            "value": value,
            "unit": unit,
            "source": "explicit number in the scenario",
        })
    };
    let off = |v: f64| {
        if v.is_finite() {
            json!(v)
        } else {
            json!("off")
        }
    };
    let unit_m_rad = "controller image units · m / rad";
    let mut out = vec![
        entry(
            "k_y",
            json!(c.k_y),
            "gain of Q̂ᵀK_y sig(Δy)^α1 in (36), Δy in controller image units",
        ),
        entry("k_s", json!(c.k_s), "N·m per (rad/s)^α2, per joint"),
        entry("psi_d_inv", json!(c.psi_d_inv), "adaptation gain of (44)"),
        entry("psi_k_inv", json!(c.psi_k_inv), "adaptation gain of (45)"),
        entry("psi_z_inv", json!(c.psi_z_inv), "adaptation gain of (46)"),
        entry("depth_min", json!(c.depth_min), "m"),
        entry("depth_max", off(c.depth_max), "m"),
        entry("sigma_threshold", json!(c.sigma_threshold), unit_m_rad),
        entry("mu_max", json!(c.mu_max), unit_m_rad),
        entry("ddq_r_filter_tau", json!(c.ddq_r_filter_tau), "s"),
        entry(
            "prior_armature",
            json!(c.prior_armature),
            "kg·m² per joint (the controller's belief; discretization = \"implicit\" only)",
        ),
        entry("max_pixel_age", off(c.max_pixel_age), "s"),
    ];
    if let Some(PixelFilter::Kalman {
        measurement_sigma_px,
        process_sigma_px_per_sqrt_s,
        gate_sigma,
    }) = c.pixel_filter
    {
        out.extend([
            entry(
                "pixel_filter.measurement_sigma_px",
                json!(measurement_sigma_px),
                "px (the controller's belief about its tracker)",
            ),
            entry(
                "pixel_filter.process_sigma_px_per_sqrt_s",
                json!(process_sigma_px_per_sqrt_s),
                "px/√s",
            ),
            entry(
                "pixel_filter.gate_sigma",
                json!(gate_sigma),
                "σ of the innovation",
            ),
        ]);
    }
    serde_json::Value::Array(out)
}
