//! Table 5's results: the table of convergent times beside the paper's ([`Table5Report`]), the
//! paper's claims checked against both ([`Claim`]), and its CSV.

use std::fmt::Write as _;

use vs_scenario::{Table5Group, Table5Study};

use super::pool::Outcome;
use super::report::{
    csv_error, csv_num, csv_stopped_early, csv_warnings, fit_through_origin, fmt_opt,
};
use super::table5::{Table5, Table5Scheme};

/// One cell of the table.
#[derive(Clone, Debug)]
pub struct Table5Cell {
    /// Our convergent time (s), `None` if never.
    pub ours_s: Option<f64>,
    /// The paper's (s).
    pub paper_s: f64,
    /// The run's outcome.
    pub outcome: Outcome,
}

/// The table with the claims computed from it.
#[derive(Clone, Debug)]
pub struct Table5Report {
    /// The study.
    pub study: Table5Study,
    /// Duration each run was given (s).
    pub duration: f64,
    /// Per group, the cells of A, AAG, F.
    pub rows: Vec<[Table5Cell; 3]>,
    /// The AAG gain's error unit as the controller gets it (px): the template's number, or the
    /// prior's nominal focal length for `"prior"`.
    pub error_unit_px: Option<f64>,
}

/// A claim of the paper checked against numbers.
#[derive(Clone, Debug)]
pub struct Claim {
    /// Short statement.
    pub statement: String,
    /// Groups where it holds over groups considered, on our numbers.
    pub ours: (usize, usize),
    /// The same on the paper's numbers.
    pub paper: (usize, usize),
    /// Groups (1-based) where it fails here.
    pub failing_groups: Vec<usize>,
    /// Extra detail (fit results).
    pub detail: String,
}

impl Claim {
    /// Whether it holds in every group considered, here.
    pub fn holds(&self) -> bool {
        self.ours.0 == self.ours.1 && self.ours.1 > 0
    }
}

/// "—" for never, "fail" for a run that failed or stopped early, else the time.
fn cell_text(c: &Table5Cell) -> String {
    let ran = c
        .outcome
        .result
        .as_ref()
        .is_ok_and(|r| r.summary.stopped_early.is_none());
    if ran {
        fmt_opt(c.ours_s, 3)
    } else {
        "fail".into()
    }
}

/// The fraction of the run's control updates on which Q̂⁺ damped (issue 20: the damping is
/// part of what the comparison measures).
pub fn damped_fraction(s: &vs_sim::Summary) -> f64 {
    s.telemetry
        .counts
        .get(vs_control::WarningKind::NearSingularJacobian.name())
        .map_or(0.0, |c| c.fraction)
}

/// The largest |q̇| over the joints as a fraction of each joint's URDF velocity limit.
pub fn peak_speed_ratio(s: &vs_sim::Summary) -> f64 {
    s.limits
        .joints
        .iter()
        .map(|j| j.max_abs_velocity / j.velocity_limit)
        .fold(0.0, f64::max)
}

/// Tolerance of claim (d): |t / (ln(e0/threshold)/λ) − 1| within this in every group.
pub const LOG_LAW_TOLERANCE: f64 = 0.25;

/// The goal of issue 11 for IBUVS-A and IBUVS-AAG: within this fraction of the paper's times.
pub const WITHIN_PAPER: f64 = 0.25;

impl Table5Report {
    /// Reads the outcomes of [`Table5::jobs`] (same order).
    pub fn new(t: &Table5, duration: f64, outcomes: Vec<Outcome>) -> Self {
        let mut it = outcomes.into_iter();
        let rows = t
            .study
            .groups
            .iter()
            .map(|g| {
                std::array::from_fn(|k| {
                    let outcome = it.next().unwrap_or(Outcome {
                        label: "missing".into(),
                        result: Err("no outcome".into()),
                    });
                    // A run that failed or stopped early has no convergent time.
                    let ran = outcome
                        .result
                        .as_ref()
                        .is_ok_and(|r| r.summary.stopped_early.is_none());
                    Table5Cell {
                        ours_s: outcome.convergent_time().filter(|_| ran),
                        paper_s: g.paper_s[k],
                        outcome,
                    }
                })
            })
            .collect();
        // (66)'s error unit as the study writes it: "prior" is the prior's focal length.
        let gain = t.study.ibuvs_aag.get("gain").and_then(|g| g.as_table());
        let error_unit_px = match gain.and_then(|g| g.get("error_unit_px")) {
            Some(toml::Value::String(p)) if p == "prior" => Some(
                crate::controllers::prior_focal_px(&t.base.scenario.controller.prior),
            ),
            Some(v) => super::sweep::number(v),
            None => None,
        };
        Self {
            study: t.study.clone(),
            duration,
            rows,
            error_unit_px,
        }
    }

    /// Several studies' times beside the paper's, one line per group: per scheme the paper's
    /// time, then each study's time and its deviation from the paper's; under it, per study,
    /// which claims hold.
    pub fn render_side_by_side(reports: &[(&str, &Table5Report)]) -> String {
        let mut s = String::from(
            "Convergent times (s) beside the paper's; (±%) = deviation from the paper's time\n",
        );
        let mut head = format!("{:>5}", "group");
        for scheme in Table5Scheme::ALL {
            let _ = write!(head, " | {:>9} paper", scheme.name());
            for (name, _) in reports {
                let _ = write!(head, " {:>18}", name);
            }
        }
        let _ = writeln!(s, "{head}");
        let _ = writeln!(s, "{}", "-".repeat(head.chars().count()));
        let groups = reports.iter().map(|(_, r)| r.rows.len()).min().unwrap_or(0);
        for g in 0..groups {
            let _ = write!(s, "{:>5}", g + 1);
            for k in 0..3 {
                let _ = write!(s, " | {:>15.3}", reports[0].1.rows[g][k].paper_s);
                for (_, r) in reports {
                    let c = &r.rows[g][k];
                    let text = match c.ours_s {
                        Some(t) => format!("{t:.3} ({:+.0} %)", 100.0 * (t / c.paper_s - 1.0)),
                        None => cell_text(c),
                    };
                    let _ = write!(s, " {text:>18}");
                }
            }
            s.push('\n');
        }
        for (name, r) in reports {
            let verdicts: Vec<String> = r
                .claims()
                .iter()
                .map(|c| {
                    let tag = c.statement.split(' ').next().unwrap_or("?");
                    format!("{tag} {}/{}", c.ours.0, c.ours.1)
                })
                .collect();
            let within: Vec<String> = ["A", "AAG"]
                .iter()
                .enumerate()
                .map(|(k, n)| {
                    let ok = r.within_of_paper(k, WITHIN_PAPER);
                    format!(
                        "{n} within {:.0} % of the paper in {}/{}",
                        100.0 * WITHIN_PAPER,
                        ok.len(),
                        r.rows.len()
                    )
                })
                .collect();
            let _ = writeln!(
                s,
                "  {name}: claims {}; {}",
                verdicts.join(", "),
                within.join(", ")
            );
        }
        s
    }

    /// The groups (1-based) where scheme column `k`'s time is within `tol` (a fraction) of the
    /// paper's.
    pub fn within_of_paper(&self, k: usize, tol: f64) -> Vec<usize> {
        self.rows
            .iter()
            .enumerate()
            .filter(|(_, row)| {
                row[k]
                    .ours_s
                    .is_some_and(|t| (t / row[k].paper_s - 1.0).abs() <= tol)
            })
            .map(|(i, _)| i + 1)
            .collect()
    }

    /// The table in the paper's layout, ours beside the paper's.
    pub fn render_table(&self) -> String {
        let mut s = String::new();
        self.render_header(&mut s);
        for (i, (row, g)) in self.rows.iter().zip(&self.study.groups).enumerate() {
            render_row(&mut s, i, row, g);
        }
        self.render_problems(&mut s);
        s
    }

    /// The title line, the column heads and the rule under them.
    fn render_header(&self, s: &mut String) {
        let _ = writeln!(
            s,
            "Table 5 on {} ({} s per run, convergent time = first t with average error < {} px; — = never; fail = the run failed or stopped early, see below)",
            self.study.base, self.duration, self.study.threshold_px
        );
        let _ = writeln!(
            s,
            "{:>5} | {:>5} {:>8} {:>8} | {:>20} {:>8} {:>8} | {:>5} {:>8} {:>8} | {:>7}",
            "",
            "A: λ",
            "ours",
            "paper",
            "AAG: λ(∞),λ(0),λ'(0)",
            "ours",
            "paper",
            "F: λ",
            "ours",
            "paper",
            "e0 (px)"
        );
        let _ = writeln!(s, "{}", "-".repeat(112));
    }

    /// Under the table, one line per run that failed or stopped early, saying why.
    fn render_problems(&self, s: &mut String) {
        for cell in self.rows.iter().flatten() {
            match &cell.outcome.result {
                Err(e) => {
                    let _ = writeln!(s, "  FAILED {e}");
                }
                Ok(r) => {
                    if let Some(e) = &r.summary.stopped_early {
                        let _ = writeln!(s, "  stopped early {}: {e}", cell.outcome.label);
                    }
                }
            }
        }
    }

    fn pairwise(&self, statement: &str, fast: usize, slow: usize, groups: &[usize]) -> Claim {
        let mut ours = (0, 0);
        let mut paper = (0, 0);
        let mut failing = Vec::new();
        for &g in groups {
            let row = &self.rows[g];
            ours.1 += 1;
            paper.1 += 1;
            match (row[fast].ours_s, row[slow].ours_s) {
                (Some(a), Some(b)) if a < b => ours.0 += 1,
                _ => failing.push(g + 1),
            }
            if row[fast].paper_s < row[slow].paper_s {
                paper.0 += 1;
            }
        }
        Claim {
            statement: statement.into(),
            ours,
            paper,
            failing_groups: failing,
            detail: String::new(),
        }
    }

    /// Claims (a)-(d) of the paper, on our numbers and on the paper's.
    pub fn claims(&self) -> Vec<Claim> {
        let all: Vec<usize> = (0..self.rows.len()).collect();
        let late: Vec<usize> = (2..self.rows.len()).collect();
        vec![
            self.pairwise(
                "(a) IBUVS-F converges faster than IBUVS-A in every group",
                2,
                0,
                &all,
            ),
            self.pairwise(
                "(b) IBUVS-AAG converges faster than IBUVS-A in every group",
                1,
                0,
                &all,
            ),
            self.pairwise(
                "(c) IBUVS-F converges faster than IBUVS-AAG in groups 3-7",
                2,
                1,
                &late,
            ),
            self.log_law_claim(),
        ]
    }

    /// Claim (d), A's time ≈ ln(e0/threshold)/λ, on our numbers only (the paper does not give
    /// e0); its detail gives the fit over the groups and the e0 the paper's times imply.
    fn log_law_claim(&self) -> Claim {
        let thr = self.study.threshold_px;
        let mut xs = Vec::new();
        let mut ys = Vec::new();
        let mut ours = (0, self.rows.len());
        let mut failing = Vec::new();
        let mut detail = String::new();
        let mut ratios = Vec::new();
        for (i, (row, g)) in self.rows.iter().zip(&self.study.groups).enumerate() {
            let e0 = row[0]
                .outcome
                .result
                .as_ref()
                .map_or(f64::NAN, |r| r.summary.initial_error_px);
            let pred = (e0 / thr).ln() / g.a_lambda;
            match row[0].ours_s {
                Some(t) if pred.is_finite() && pred > 0.0 => {
                    xs.push(pred);
                    ys.push(t);
                    let r = t / pred;
                    ratios.push(format!("{}: {r:.2}", i + 1));
                    if (r - 1.0).abs() <= LOG_LAW_TOLERANCE {
                        ours.0 += 1;
                    } else {
                        failing.push(i + 1);
                    }
                }
                _ => {
                    ratios.push(format!("{}: —", i + 1));
                    failing.push(i + 1);
                }
            }
        }
        match fit_through_origin(&xs, &ys) {
            Some((c, r2)) => {
                let _ = write!(
                    detail,
                    "fit t_A = c·ln(e0/{thr} px)/λ over {} converged groups: c = {c:.3}, R² = {r2:.3}; per-group t/prediction {}",
                    xs.len(),
                    ratios.join(", ")
                );
            }
            None => detail.push_str("no converged IBUVS-A run to fit"),
        }
        detail.push_str(&self.paper_implied_e0());
        Claim {
            statement: format!(
                "(d) IBUVS-A's time ≈ ln(e0/{thr} px)/λ (within ±{:.0} % in every group)",
                100.0 * LOG_LAW_TOLERANCE
            ),
            ours,
            paper: (0, 0),
            failing_groups: failing,
            detail,
        }
    }

    /// The paper does not give e0: the e0 its times imply, threshold·exp(λ t), as the tail of
    /// claim (d)'s detail ("; the paper's times imply ...").
    fn paper_implied_e0(&self) -> String {
        let thr = self.study.threshold_px;
        let implied: Vec<f64> = self
            .rows
            .iter()
            .zip(&self.study.groups)
            .map(|(row, g)| thr * (g.a_lambda * row[0].paper_s).exp())
            .collect();
        let lo = implied.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = implied.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        format!(
            "; the paper's times imply e0 = {thr}·exp(λ·t) between {lo:.0} and {hi:.0} px ({})",
            implied
                .iter()
                .map(|v| format!("{v:.0}"))
                .collect::<Vec<_>>()
                .join(", ")
        )
    }

    /// The claims, one paragraph each.
    pub fn render_claims(&self) -> String {
        let mut s = String::from("Claims of the paper, computed from the numbers above:\n");
        for c in self.claims() {
            let verdict = if c.holds() { "HOLDS" } else { "DOES NOT HOLD" };
            let _ = write!(
                s,
                "  {verdict:<13} {}\n                here: {}/{} groups",
                c.statement, c.ours.0, c.ours.1
            );
            if !c.failing_groups.is_empty() {
                let _ = write!(s, " (fails in {:?})", c.failing_groups);
            }
            if c.paper.1 > 0 {
                let _ = write!(s, "; on the paper's own times: {}/{}", c.paper.0, c.paper.1);
            }
            s.push('\n');
            if !c.detail.is_empty() {
                let _ = writeln!(s, "                {}", c.detail);
            }
        }
        s
    }

    /// The period-2 torque cycles of the runs ([`crate::period2`]): one line per run that has
    /// one (`jJ@SAMPLED=FINAL/MAX` N·m), empty when none has.
    pub fn render_period2(&self) -> String {
        let mut s = String::new();
        for (i, row) in self.rows.iter().enumerate() {
            for (k, scheme) in Table5Scheme::ALL.iter().enumerate() {
                let Some(sm) = row[k].outcome.result.as_ref().ok().map(|r| &r.summary) else {
                    continue;
                };
                let text = super::report::period2_text(sm);
                if !text.is_empty() {
                    let _ = writeln!(s, "  group {} {}: {text}", i + 1, scheme.name());
                }
            }
        }
        if !s.is_empty() {
            s.insert_str(
                0,
                "period-2 torque cycles (joint@sampling = amplitude at the end / largest, N·m):\n",
            );
        }
        s
    }

    /// One CSV row per group × scheme.
    pub fn csv(&self) -> String {
        let mut s = String::from(
            "group,scheme,lambda,lambda_inf,lambda_zero,slope_zero,error_unit_px,alpha1,paper_s,convergent_time_s,settled_time_s,threshold_px,initial_error_px,final_error_px,rms_error_px,clamp_events,features_lost,warnings,stopped_early,error,wall_s,period2,pinv_damped_fraction,peak_speed_ratio,chatter_tv_per_s,chatter_hf_rms_nm,simulated_s\n",
        );
        for (i, (row, g)) in self.rows.iter().zip(&self.study.groups).enumerate() {
            for (k, scheme) in Table5Scheme::ALL.iter().enumerate() {
                self.csv_row(&mut s, i, g, *scheme, &row[k]);
            }
        }
        s
    }

    /// The CSV row of group `i` (0-based), `scheme`.
    fn csv_row(
        &self,
        s: &mut String,
        i: usize,
        g: &Table5Group,
        scheme: Table5Scheme,
        cell: &Table5Cell,
    ) {
        let [lam, linf, lzero, slope, unit] = self.gain_columns(g, scheme);
        let template = match scheme {
            Table5Scheme::A => &self.study.ibuvs_a,
            Table5Scheme::Aag => &self.study.ibuvs_aag,
            Table5Scheme::F => &self.study.ibuvs_f,
        };
        // Checked when the study was loaded: every template has a numeric α1.
        let alpha1 = template
            .get("alpha1")
            .and_then(super::sweep::number)
            .unwrap_or(f64::NAN);
        let r = cell.outcome.result.as_ref().ok();
        let sm = r.map(|r| &r.summary);
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            i + 1,
            scheme.name(),
            csv_num(lam),
            csv_num(linf),
            csv_num(lzero),
            csv_num(slope),
            csv_num(unit),
            alpha1,
            cell.paper_s,
            csv_num(cell.ours_s),
            csv_num(r.and_then(|r| r.settled_time_s)),
            self.study.threshold_px,
            csv_num(sm.map(|s| s.initial_error_px)),
            csv_num(sm.map(|s| s.final_error_px)),
            csv_num(sm.map(|s| s.rms_error_px)),
            sm.map_or(String::new(), |s| s.clamp_events.to_string()),
            sm.map_or(String::new(), |s| s.features_lost.to_string()),
            csv_warnings(sm),
            csv_stopped_early(sm),
            csv_error(&cell.outcome),
            csv_num(sm.map(|s| s.wall_s)),
            super::report::csv_period2(sm),
            csv_num(sm.map(damped_fraction)),
            csv_num(sm.map(peak_speed_ratio)),
            csv_num(sm.map(|s| s.chatter.worst_tv_per_s())),
            csv_num(sm.and_then(|s| s.chatter.worst_hf_rms_nm())),
            csv_num(sm.map(|s| s.simulated_s)),
        );
    }

    /// The gain columns of `scheme` in group `g`: λ (A and F), or λ(∞), λ(0), λ'(0) and the
    /// error unit (AAG); the others empty.
    fn gain_columns(&self, g: &Table5Group, scheme: Table5Scheme) -> [Option<f64>; 5] {
        match scheme {
            Table5Scheme::A => [Some(g.a_lambda), None, None, None, None],
            Table5Scheme::F => [Some(g.f_lambda), None, None, None, None],
            Table5Scheme::Aag => [
                None,
                Some(g.aag[0]),
                Some(g.aag[1]),
                Some(g.aag[2]),
                self.error_unit_px,
            ],
        }
    }
}

/// One group's line: the gains, our times and the paper's, and e0 (of the first run that ran).
fn render_row(s: &mut String, i: usize, row: &[Table5Cell; 3], g: &Table5Group) {
    let e0 = row
        .iter()
        .find_map(|c| c.outcome.result.as_ref().ok())
        .map_or(f64::NAN, |r| r.summary.initial_error_px);
    let _ = writeln!(
        s,
        "{:>5} | {:>5.2} {:>8} {:>8.3} | {:>20} {:>8} {:>8.3} | {:>5.2} {:>8} {:>8.3} | {:>7.1}",
        i + 1,
        g.a_lambda,
        cell_text(&row[0]),
        row[0].paper_s,
        format!("{:.2}, {:.2}, {:.2}", g.aag[0], g.aag[1], g.aag[2]),
        cell_text(&row[1]),
        row[1].paper_s,
        g.f_lambda,
        cell_text(&row[2]),
        row[2].paper_s,
        e0
    );
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run::Summary;
    use crate::study::RunStats;

    fn outcome(t: Option<f64>, e0: f64) -> Outcome {
        Outcome {
            label: "x".into(),
            result: Ok(RunStats {
                summary: Summary {
                    initial_error_px: e0,
                    final_error_px: 1.0,
                    ..Summary::default()
                },
                convergent_time_s: t,
                settled_time_s: t,
                threshold_px: 10.0,
            }),
        }
    }

    #[test]
    fn table5_file_loads_and_claims_count() {
        let root = crate::repo_root();
        let t = Table5::load("table5", &root).unwrap();
        assert_eq!(t.study.groups.len(), 7);
        let jobs = t.jobs();
        assert_eq!(jobs.len(), 21);
        let scheme = &jobs[1].scenario.scenario.controller.scheme;
        assert_eq!(scheme.kind, "ibuvs");
        let gain = scheme.params["gain"].as_table().unwrap();
        assert_eq!(gain["kind"].as_str(), Some("adaptive"));
        assert_eq!(gain["lambda_inf"].as_float(), Some(0.6));
        // Synthetic outcomes: F fastest except in group 2 where it never converges.
        let mut outs = Vec::new();
        for (g, grp) in t.study.groups.iter().enumerate() {
            let ta = (100.0f64 / 10.0).ln() / grp.a_lambda;
            outs.push(outcome(Some(ta), 100.0));
            outs.push(outcome(Some(0.8 * ta), 100.0));
            outs.push(outcome((g != 1).then_some(0.5 * ta), 100.0));
        }
        let r = Table5Report::new(&t, 49.5, outs);
        let c = r.claims();
        assert_eq!(c[0].ours, (6, 7));
        assert_eq!(c[0].failing_groups, vec![2]);
        assert_eq!(
            c[0].paper,
            (6, 7),
            "the paper's own group 1 has F slower than A"
        );
        assert!(c[1].holds());
        assert_eq!(c[2].ours, (5, 5));
        assert!(c[3].holds(), "{}", c[3].detail);
        assert!(r.render_table().contains('—'));
        assert_eq!(r.csv().lines().count(), 22);
    }
}
