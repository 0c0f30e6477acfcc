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
