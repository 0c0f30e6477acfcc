//! Table 5 of the paper: the study file ([`Table5`]), the three schemes of each gain group
//! ([`Table5Scheme`]) and their jobs. [`Table5Report`](super::Table5Report) reads the outcomes.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, anyhow};
use vs_scenario::{LoadedScenario, SchemeSpec, Table5Group, Table5Study};

use super::pool::{Job, check};

/// The three schemes of Table 5, in the paper's column order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Table5Scheme {
    /// IBUVS-A, ref. \[31\].
    A,
    /// IBUVS-AAG, ref. \[32\].
    Aag,
    /// IBUVS-F.
    F,
}

impl Table5Scheme {
    /// In column order.
    pub const ALL: [Self; 3] = [Self::A, Self::Aag, Self::F];

    /// The paper's name.
    pub fn name(self) -> &'static str {
        match self {
            Self::A => "IBUVS-A",
            Self::Aag => "IBUVS-AAG",
            Self::F => "IBUVS-F",
        }
    }
}

/// A loaded Table 5 study: the file, its base scenario.
#[derive(Clone, Debug)]
pub struct Table5 {
    /// The study.
    pub study: Table5Study,
    /// Where it was read from.
    pub path: PathBuf,
    /// The base scenario.
    pub base: LoadedScenario,
    /// Shared gains of the templates that differ from the base scenario's scheme (the file
    /// copies them; the base may have been tuned since).
    pub notes: Vec<String>,
}

/// The fields compared by [`template_drift`], in the order of the scheme table.
const DRIFT_FIELDS: [&str; 15] = [
    "k_y",
    "k_s",
    "psi_d_inv",
    "psi_k_inv",
    "psi_z_inv",
    "image_scale",
    "depth_min",
    "depth_max",
    "sigma_threshold",
    "mu_max",
    "ddq_r_filter_tau",
    "predict_pixels",
    "residual_warning",
    "max_pixel_age",
    "regressor_gravity",
];

/// A value of the scheme's data as the study file writes it (`(default)` when absent).
fn shown(v: Option<&toml::Value>) -> String {
    match v {
        None => "(default)".into(),
        Some(toml::Value::String(s)) => format!("{s:?}"),
        Some(toml::Value::Array(a)) => {
            let xs: Vec<f64> = a.iter().filter_map(super::sweep::number).collect();
            format!("{xs:?}")
        }
        Some(x) => super::sweep::number(x).map_or_else(|| x.to_string(), |f| format!("{f}")),
    }
}

/// Notes for every field other than name, α1 and λ where `template` differs from `base` (both
/// the keys of an `ibuvs` scheme).
fn template_drift(
    field: &str,
    template: &toml::Table,
    base: &toml::Table,
    base_name: &str,
) -> Vec<String> {
    DRIFT_FIELDS
        .iter()
        .filter_map(|name| {
            let (a, b) = (shown(template.get(*name)), shown(base.get(*name)));
            (a != b).then(|| {
                format!(
                    "{field}.{name} = {a} differs from {base_name}'s controller.scheme.{name} = {b}"
                )
            })
        })
        .collect()
}

/// The `gain` table of a template, if it has one.
fn gain_of(t: &toml::Table) -> Option<&toml::Table> {
    t.get("gain").and_then(|g| g.as_table())
}

/// Whether a template's gain is the adaptive one (66).
fn is_adaptive(t: &toml::Table) -> bool {
    gain_of(t)
        .and_then(|g| g.get("kind"))
        .and_then(|k| k.as_str())
        == Some("adaptive")
}

/// Parses a study file's text; a file that is not a study at all gets a hint.
fn parse_study(text: &str, file: &str) -> Result<Table5Study> {
    toml::from_str(text).map_err(|e| {
        let hint = if text.lines().any(|l| l.trim_start().starts_with("study")) {
            ""
        } else {
            " (not a study file: a Table 5 study starts with study = \"table5\")"
        };
        anyhow!("{file}{hint}: {e}")
    })
}

/// The checks of a study's own fields (the kind, the duration and threshold, every group's
/// gains and times, the AAG template's gain kind); errors name the field.
fn check_study(study: &Table5Study, file: &str) -> Result<()> {
    let bad = |field: &str, reason: String| anyhow!("{file}: field `{field}`: {reason}");
    if study.study != "table5" {
        return Err(bad(
            "study",
            format!("must be \"table5\", got {:?}", study.study),
        ));
    }
    let positive = |field: &str, v: f64| {
        if v.is_finite() && v > 0.0 {
            Ok(())
        } else {
            Err(bad(field, format!("must be a positive number, got {v}")))
        }
    };
    positive("duration", study.duration)?;
    positive("threshold_px", study.threshold_px)?;
    if study.groups.is_empty() {
        return Err(bad("groups", "needs at least one [[groups]] entry".into()));
    }
    for (i, g) in study.groups.iter().enumerate() {
        let f = |name: &str| format!("groups[{i}].{name}");
        positive(&f("a_lambda"), g.a_lambda)?;
        positive(&f("f_lambda"), g.f_lambda)?;
        positive(&f("aag[0] (λ(∞))"), g.aag[0])?;
        positive(&f("aag[1] (λ(0))"), g.aag[1])?;
        if !(g.aag[2].is_finite() && g.aag[2] >= 0.0) {
            return Err(bad(
                &f("aag[2] (λ'(0))"),
                format!("must be a non-negative number, got {}", g.aag[2]),
            ));
        }
        if g.aag[1] < g.aag[0] {
            return Err(bad(
                &f("aag"),
                format!("λ(0) = {} is below λ(∞) = {} (66)", g.aag[1], g.aag[0]),
            ));
        }
        for (k, t) in g.paper_s.iter().enumerate() {
            positive(&f(&format!("paper_s[{k}]")), *t)?;
        }
    }
    if !is_adaptive(&study.ibuvs_aag) {
        return Err(bad(
            "ibuvs_aag.gain",
            "must be kind = \"adaptive\" (it supplies error_unit_px; the three gains are set per group)".into(),
        ));
    }
    Ok(())
}

/// The [`template_drift`] notes of the three templates against an IBUVS base (none for a base
/// with another scheme).
fn drift_notes(study: &Table5Study, base: &LoadedScenario) -> Vec<String> {
    let mut notes = Vec::new();
    let scheme = &base.scenario.controller.scheme;
    if scheme.kind == "ibuvs" {
        let b = &scheme.params;
        for (field, tpl) in [
            ("ibuvs_a", &study.ibuvs_a),
            ("ibuvs_aag", &study.ibuvs_aag),
            ("ibuvs_f", &study.ibuvs_f),
        ] {
            notes.extend(template_drift(field, tpl, b, &study.base));
        }
    }
    notes
}

/// `name` resolved as a scenario (`scenarios/NAME.toml` or a path), else as a file beside
/// `beside`.
fn resolve_relative(name: &str, root: &Path, beside: &Path) -> Result<PathBuf> {
    match vs_scenario::resolve(name, root) {
        Ok(p) => Ok(p),
        Err(e) => {
            let alt = beside
                .parent()
                .map(|d| d.join(name))
                .filter(|p| p.is_file());
            alt.ok_or_else(|| anyhow!("{e}"))
        }
    }
}

impl Table5 {
    /// Loads and checks a study (`scenarios/NAME.toml` or a path); errors name the file and field.
    pub fn load(name_or_path: &str, root: &Path) -> Result<Self> {
        let path = vs_scenario::resolve(name_or_path, root)?;
        let file = path.display().to_string();
        let text = std::fs::read_to_string(&path).with_context(|| format!("reading {file}"))?;
        // A study may extend another (`scenarios/rendered/table5.toml`: another base).
        let text = vs_scenario::extended_text(&text, &path)?;
        let study = parse_study(&text, &file)?;
        check_study(&study, &file)?;
        let base_path = resolve_relative(&study.base, root, &path)
            .with_context(|| format!("{file}: field `base`"))?;
        let base =
            vs_scenario::load(&base_path, root).with_context(|| format!("{file}: field `base`"))?;
        let notes = drift_notes(&study, &base);
        let t = Self {
            study,
            path,
            base,
            notes,
        };
        t.check_templates(&file)?;
        Ok(t)
    }

    /// Every template must make a valid scenario: each is checked as the base's scheme.
    fn check_templates(&self, file: &str) -> Result<()> {
        for (scheme, field) in [
            (Table5Scheme::A, "ibuvs_a"),
            (Table5Scheme::Aag, "ibuvs_aag"),
            (Table5Scheme::F, "ibuvs_f"),
        ] {
            let s = self.scenario(0, scheme);
            check(&s).with_context(|| {
                format!("{file}: field `{field}` (checked as `controller.scheme` of the base)")
            })?;
        }
        Ok(())
    }

    /// The controller of group `g` (0-based) for `scheme`: the template with its gain set (as
    /// data: the scheme's parser checks it when the world is built).
    pub fn config(&self, g: usize, scheme: Table5Scheme) -> SchemeSpec {
        let grp: &Table5Group = &self.study.groups[g];
        let constant = |template: &toml::Table, lambda: f64| {
            let mut t = template.clone();
            let mut gain = toml::Table::new();
            gain.insert("kind".into(), "constant".into());
            gain.insert("lambda".into(), lambda.into());
            t.insert("gain".into(), gain.into());
            t
        };
        let params = match scheme {
            Table5Scheme::A => constant(&self.study.ibuvs_a, grp.a_lambda),
            Table5Scheme::F => constant(&self.study.ibuvs_f, grp.f_lambda),
            Table5Scheme::Aag => {
                let mut t = self.study.ibuvs_aag.clone();
                // Adaptive (refused otherwise by `load`): its error_unit_px is kept.
                let mut gain = gain_of(&t).cloned().unwrap_or_default();
                gain.insert("lambda_inf".into(), grp.aag[0].into());
                gain.insert("lambda_zero".into(), grp.aag[1].into());
                gain.insert("slope_zero".into(), grp.aag[2].into());
                t.insert("gain".into(), gain.into());
                t
            }
        };
        SchemeSpec {
            kind: "ibuvs".into(),
            params,
        }
    }

    /// The base scenario with group `g`'s `scheme` and the study's duration.
    pub fn scenario(&self, g: usize, scheme: Table5Scheme) -> LoadedScenario {
        let mut s = self.base.clone();
        s.scenario.controller.scheme = self.config(g, scheme);
        s.scenario.duration = self.study.duration;
        s
    }

    /// The 3 × groups jobs, group-major, schemes in column order.
    pub fn jobs(&self) -> Vec<Job> {
        self.capped_jobs(None)
    }

    /// [`Self::jobs`], each run's duration capped at `cap` × the paper's time of its cell (a
    /// search's pruning: a run still above the threshold there is at least `cap − 1` off the
    /// paper, whatever it would do later).
    pub fn capped_jobs(&self, cap: Option<f64>) -> Vec<Job> {
        let mut jobs = Vec::new();
        for (g, grp) in self.study.groups.iter().enumerate() {
            for (k, scheme) in Table5Scheme::ALL.into_iter().enumerate() {
                jobs.push(Job {
                    label: format!("group {} {}", g + 1, scheme.name()),
                    scenario: self.scenario(g, scheme),
                    duration_cap: cap.map(|c| c * grp.paper_s[k]),
                });
            }
        }
        jobs
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Models, SimOptions, Simulation};

    /// Control updates of `t`'s group 1 `scheme` over `seconds` simulated.
    fn updates_over(t: &Table5, scheme: Table5Scheme, seconds: f64) -> u64 {
        let world = Models::build(&t.scenario(0, scheme)).unwrap();
        let mut sim = Simulation::new(world, SimOptions::default()).unwrap();
        sim.run_until(seconds).unwrap();
        sim.state().metrics.updates
    }

    #[test]
    fn template_drift_names_each_differing_field_in_order() {
        let t = Table5::load("table5", &crate::repo_root()).unwrap();
        let base = &t.study.ibuvs_a;
        assert!(template_drift("ibuvs_a", base, base, "b").is_empty());
        let mut other = base.clone();
        let k_y = crate::study::number(&base["k_y"]).unwrap();
        let age = base.get("max_pixel_age").and_then(crate::study::number);
        other.insert("k_y".into(), (k_y + 1.0).into());
        other.insert("max_pixel_age".into(), (2.0 * age.unwrap_or(0.1)).into());
        let notes = template_drift("ibuvs_a", &other, base, "b");
        assert_eq!(notes.len(), 2, "{notes:?}");
        assert_eq!(
            notes[0],
            format!(
                "ibuvs_a.k_y = {} differs from b's controller.scheme.k_y = {}",
                k_y + 1.0,
                k_y
            )
        );
        assert!(
            notes[1].starts_with("ibuvs_a.max_pixel_age = "),
            "{notes:?}"
        );
    }

    #[test]
    fn paper_protocol_study_updates_on_frames() {
        let root = crate::repo_root();
        let t = Table5::load("table5", &root).unwrap();
        let c = &t.base.scenario.controller;
        assert_eq!(c.update_on, vs_scenario::UpdateOn::Frame);
        assert_eq!(c.rate_hz, t.base.scenario.sensor.frame_rate_hz);
        assert_eq!(t.study.groups.len(), 7);
        assert!(t.notes.is_empty(), "templates drifted: {:?}", t.notes);
        // One update at t = 0 and one per 30 Hz frame: about 30 per simulated second.
        for scheme in [Table5Scheme::A, Table5Scheme::F] {
            let n = updates_over(&t, scheme, 1.0);
            assert!(
                (29..=32).contains(&n),
                "{}: {n} updates in 1 s",
                scheme.name()
            );
        }
    }

    #[test]
    fn both_protocols_start_where_experiment_2_starts() {
        let root = crate::repo_root();
        let paper = Table5::load("table5", &root).unwrap();
        let fast = Table5::load("table5_1khz", &root).unwrap();
        let exp2 = vs_scenario::load(&vs_scenario::resolve("eth_cam2", &root).unwrap(), &root)
            .unwrap()
            .scenario;
        for t in [&paper, &fast] {
            let s = &t.base.scenario;
            assert_eq!(s.robot.initial_q, exp2.robot.initial_q);
            assert_eq!(s.trajectory.center_q, exp2.trajectory.center_q);
            assert_eq!(s.trajectory.radius, exp2.trajectory.radius);
            assert_eq!(s.trajectory.phase, exp2.trajectory.phase);
            // No controller unit from the true camera: both from the prior.
            for cfg in [&t.study.ibuvs_a, &t.study.ibuvs_aag, &t.study.ibuvs_f] {
                assert_eq!(cfg["image_scale"].as_str(), Some("prior"));
            }
        }
        // (66)'s error unit from the prior too, in both studies.
        for t in [&paper, &fast] {
            assert!(is_adaptive(&t.study.ibuvs_aag));
            let gain = gain_of(&t.study.ibuvs_aag).unwrap();
            assert_eq!(gain["error_unit_px"].as_str(), Some("prior"));
        }
        assert_eq!(
            fast.base.scenario.controller.update_on,
            vs_scenario::UpdateOn::Clock
        );
        // 1 kHz: an update every physics step.
        let n = updates_over(&fast, Table5Scheme::A, 0.1);
        assert!((99..=101).contains(&n), "{n} updates in 0.1 s");
    }
}
