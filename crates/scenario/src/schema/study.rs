//! Study files (`study = "table5"`): one base scenario, several controllers.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// Which error a convergence threshold applies to (issue 20). The paper, Section V-C: "the
/// convergent time is the time at which the average error of the 4 features is less than 10
/// pixels"; a reader of "all feature errors converge" takes the largest.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Criterion {
    /// The average of the features' errors (the default).
    #[default]
    Average,
    /// The largest feature error.
    Largest,
}

fn is_average(c: &Criterion) -> bool {
    *c == Criterion::Average
}

/// A study: the same base scenario run with several controllers (Table 5).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Table5Study {
    /// Must be "table5".
    pub study: String,
    /// One line for `testbed list`.
    pub description: String,
    /// Base scenario name or path.
    pub base: String,
    /// Duration of each run (s).
    pub duration: f64,
    /// Convergence threshold on the average pixel error (px).
    pub threshold_px: f64,
    /// Which error the threshold applies to (default: the average, the paper's sentence).
    #[serde(default, skip_serializing_if = "is_average")]
    pub criterion: Criterion,
    /// IBUVS-A gains template, the keys of an `ibuvs` scheme (λ is set per group).
    #[schemars(schema_with = "super::any_table")]
    pub ibuvs_a: toml::Table,
    /// IBUVS-AAG template (the adaptive gain is set per group).
    #[schemars(schema_with = "super::any_table")]
    pub ibuvs_aag: toml::Table,
    /// IBUVS-F template (λ is set per group).
    #[schemars(schema_with = "super::any_table")]
    pub ibuvs_f: toml::Table,
    /// The seven groups of Table 5.
    pub groups: Vec<Table5Group>,
}

/// One row of Table 5 with the paper's times.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Table5Group {
    /// IBUVS-A λ.
    pub a_lambda: f64,
    /// IBUVS-AAG λ(∞), λ(0), λ'(0).
    pub aag: [f64; 3],
    /// IBUVS-F λ.
    pub f_lambda: f64,
    /// The paper's convergent times (s): A, AAG, F.
    pub paper_s: [f64; 3],
}

/// A discretization study (`study = "discretization"`): IBUVS-F scenarios run with the
/// fractional terms of (36) sampled explicitly (the paper's literal law) and implicitly, at
/// their own gains and over spans of K_s and K_y, to measure convergence, chatter and the gain
/// at which each form first cycles.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct DiscretizationStudy {
    /// Must be "discretization".
    pub study: String,
    /// One line for `testbed list`.
    pub description: String,
    /// Duration of each run (s).
    pub duration: f64,
    /// Convergence threshold on the average pixel error (px).
    pub threshold_px: f64,
    /// A run cycles when a joint's period-2 cycle is still on at its end with at least this
    /// amplitude (N·m).
    pub cycle_amplitude_nm: f64,
    /// Factors on every K_s entry (K_y as the scenario's).
    pub k_s_scale: Vec<f64>,
    /// Factors on K_y, swept at each of `k_y_sweep_k_s_scales`.
    pub k_y_scale: Vec<f64>,
    /// The factors on K_s at which K_y is swept: 1 (the scenario's gains) and one below where
    /// either form cycles through K_s, where the sweep finds K_y's own margin.
    pub k_y_sweep_k_s_scales: Vec<f64>,
    /// The scenarios, each under one protocol.
    pub cases: Vec<DiscretizationCase>,
}

/// One scenario of a [`DiscretizationStudy`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct DiscretizationCase {
    /// Scenario name or path (relative to the study file or `scenarios/`).
    pub scenario: String,
    /// The experiment it is (for the tables).
    pub experiment: String,
    /// Its protocol, as the tables name it (`"1 kHz"`, `"split"`, `"30 Hz hold"`).
    pub protocol: String,
}
