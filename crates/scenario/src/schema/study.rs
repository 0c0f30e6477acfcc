//! Study files (`study = "table5"`): one base scenario, several controllers.

use serde::{Deserialize, Serialize};

/// A study: the same base scenario run with several controllers (Table 5).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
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
    /// IBUVS-A gains template, the keys of an `ibuvs` scheme (λ is set per group).
    pub ibuvs_a: toml::Table,
    /// IBUVS-AAG template (the adaptive gain is set per group).
    pub ibuvs_aag: toml::Table,
    /// IBUVS-F template (λ is set per group).
    pub ibuvs_f: toml::Table,
    /// The seven groups of Table 5.
    pub groups: Vec<Table5Group>,
}

/// One row of Table 5 with the paper's times.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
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
