//! The discretization study (`study = "discretization"`): IBUVS-F's fractional terms sampled as
//! the paper writes them (explicit) and by backward Euler (implicit), per scenario and protocol,
//! at the scenario's gains and over spans of K_s and K_y: convergent time, final error, the
//! chatter figures ([`crate::chatter`]) and the smallest gain factor at which each form cycles.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, anyhow};
use vs_control::Discretization;
use vs_scenario::{DiscretizationCase, DiscretizationStudy, LoadedScenario};

use super::pool::{Job, Outcome, check};
use crate::controllers::edit_ibuvs;

/// Both forms, the paper's first.
pub const FORMS: [Discretization; 2] = [Discretization::Explicit, Discretization::Implicit];

/// A form's name in the tables and the file (`discretization = "…"`).
pub fn form_name(d: Discretization) -> &'static str {
    match d {
        Discretization::Explicit => "explicit",
        Discretization::Implicit => "implicit",
    }
}

/// A loaded study: the file and each case's scenario.
#[derive(Clone, Debug)]
pub struct DiscretizationRuns {
    /// The study.
    pub study: DiscretizationStudy,
    /// Where it was read from.
    pub path: PathBuf,
    /// Each case's scenario, in the file's order.
    pub scenarios: Vec<LoadedScenario>,
}

/// One run of the study: its case, form and gain factors.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Point {
    /// Index into the study's cases.
    pub case: usize,
    /// The form.
    pub form: Discretization,
    /// Factor on K_s.
    pub k_s_scale: f64,
    /// Factor on K_y.
    pub k_y_scale: f64,
}

impl DiscretizationRuns {
    /// Loads and checks a study; errors name the file and field.
    pub fn load(name_or_path: &str, root: &Path) -> Result<Self> {
        let path = vs_scenario::resolve(name_or_path, root)?;
        let file = path.display().to_string();
        let text = std::fs::read_to_string(&path).with_context(|| format!("reading {file}"))?;
        let study: DiscretizationStudy =
            toml::from_str(&text).map_err(|e| anyhow!("{file}: {e}"))?;
        let bad = |field: &str, reason: String| anyhow!("{file}: field `{field}`: {reason}");
        if study.study != "discretization" {
            return Err(bad(
                "study",
                format!("must be \"discretization\", got {:?}", study.study),
            ));
        }
        for (field, v) in [
            ("duration", study.duration),
            ("threshold_px", study.threshold_px),
            ("cycle_amplitude_nm", study.cycle_amplitude_nm),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(field, format!("must be a positive number, got {v}")));
            }
        }
        for (field, list) in [
            ("k_s_scale", &study.k_s_scale),
            ("k_y_scale", &study.k_y_scale),
            ("k_y_sweep_k_s_scales", &study.k_y_sweep_k_s_scales),
        ] {
            if list.is_empty() {
                return Err(bad(field, "needs at least one factor".into()));
            }
            if let Some((i, v)) = list
                .iter()
                .enumerate()
                .find(|(_, v)| !(v.is_finite() && **v > 0.0))
            {
                return Err(bad(
                    &format!("{field}[{i}]"),
                    format!("must be a positive number, got {v}"),
                ));
            }
            if list.windows(2).any(|w| w[1] <= w[0]) {
                return Err(bad(field, "must increase".into()));
            }
        }
        if study.cases.is_empty() {
            return Err(bad("cases", "needs at least one case".into()));
        }
        let mut scenarios = Vec::new();
        for (i, c) in study.cases.iter().enumerate() {
            let field = format!("cases[{i}].scenario");
            let p = resolve_beside(&c.scenario, root, &path).map_err(|e| bad(&field, e))?;
            let mut loaded =
                vs_scenario::load(&p, root).with_context(|| format!("{file}: {field}"))?;
            // Every form must build: an `ibuvs` scheme.
            edit_ibuvs(&mut loaded, |_| {}).map_err(|e| bad(&field, e.to_string()))?;
            check(&loaded).with_context(|| format!("{file}: {field}"))?;
            scenarios.push(loaded);
        }
        Ok(Self {
            study,
            path,
            scenarios,
        })
    }

    /// Every run: per case and form, the scenario's own gains, then the K_s factors (K_y
    /// unchanged), then the K_y factors at each of `k_y_sweep_k_s_scales`, each point once.
    pub fn points(&self) -> Vec<Point> {
        let mut out = Vec::new();
        for case in 0..self.study.cases.len() {
            for form in FORMS {
                let p = |k_s_scale, k_y_scale| Point {
                    case,
                    form,
                    k_s_scale,
                    k_y_scale,
                };
                let st = &self.study;
                let all = std::iter::once(p(1.0, 1.0))
                    .chain(st.k_s_scale.iter().map(|&s| p(s, 1.0)))
                    .chain(
                        st.k_y_sweep_k_s_scales
                            .iter()
                            .flat_map(|&ks| st.k_y_scale.iter().map(move |&s| p(ks, s))),
                    );
                for pt in all {
                    if !out.contains(&pt) {
                        out.push(pt);
                    }
                }
            }
        }
        out
    }

    /// The jobs of [`Self::points`], in its order.
    pub fn jobs(&self, points: &[Point]) -> Result<Vec<Job>> {
        points
            .iter()
            .map(|pt| {
                let mut sc = self.scenarios[pt.case].clone();
                edit_ibuvs(&mut sc, |c| {
                    c.discretization = pt.form;
                    for k in &mut c.k_s {
                        *k *= pt.k_s_scale;
                    }
                    c.k_y *= pt.k_y_scale;
                })?;
                sc.scenario.duration = self.study.duration;
                Ok(Job {
                    label: format!(
                        "{} {} K_s×{} K_y×{}",
                        self.case_label(pt.case),
                        form_name(pt.form),
                        pt.k_s_scale,
                        pt.k_y_scale
                    ),
                    scenario: sc,
                    duration_cap: None,
                })
            })
            .collect()
    }

    /// "eth_cam2, 1 kHz".
    pub fn case_label(&self, i: usize) -> String {
        let c: &DiscretizationCase = &self.study.cases[i];
        format!("{}, {}", c.experiment, c.protocol)
    }
}

fn resolve_beside(name: &str, root: &Path, beside: &Path) -> Result<PathBuf, String> {
    let alt = beside
        .parent()
        .map(|d| d.join(name))
        .filter(|p| p.is_file());
    match alt {
        Some(p) => Ok(p),
        None => vs_scenario::resolve(name, root).map_err(|e| e.to_string()),
    }
}

/// The figures of one finished run.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PointFigures {
    /// First time the average error fell below the threshold (s).
    pub convergent_time_s: Option<f64>,
    /// Average error at the end (px).
    pub final_error_px: f64,
    /// Why the run stopped early, or its error.
    pub stopped: Option<String>,
    /// The largest end amplitude of a period-2 cycle still on at the end (N·m), 0 if none.
    pub period2_end_nm: f64,
    /// Largest total variation per second over the joints (N·m/s).
    pub tv_per_s: f64,
    /// Largest power share above the cutoff over the joints.
    pub hf_share: Option<f64>,
    /// Largest RMS above the cutoff over the joints (N·m).
    pub hf_rms_nm: Option<f64>,
    /// Per joint, RMS above the cutoff (N·m).
    pub hf_rms_per_joint: Vec<Option<f64>>,
    /// The cutoff (Hz).
    pub cutoff_hz: f64,
    /// Largest |q̇_j| / its limit over the joints.
    pub peak_speed_ratio: f64,
}

impl PointFigures {
    /// The figures of an outcome.
    pub fn of(o: &Outcome) -> Self {
        let s = match &o.result {
            Ok(s) => s,
            Err(e) => {
                return Self {
                    stopped: Some(e.clone()),
                    final_error_px: f64::NAN,
                    ..Self::default()
                };
            }
        };
        let sm = &s.summary;
        let ch = &sm.chatter;
        Self {
            convergent_time_s: s.convergent_time_s,
            final_error_px: sm.final_error_px,
            stopped: sm.stopped_early.clone(),
            period2_end_nm: sm
                .period2_cycles
                .iter()
                .filter_map(|c| c.final_amplitude_nm)
                .fold(0.0, f64::max),
            tv_per_s: ch.worst_tv_per_s(),
            hf_share: ch.joints.iter().filter_map(|j| j.hf_share).reduce(f64::max),
            hf_rms_nm: ch.worst_hf_rms_nm(),
            hf_rms_per_joint: ch.joints.iter().map(|j| j.hf_rms_nm).collect(),
            cutoff_hz: ch.cutoff_hz,
            peak_speed_ratio: super::table5_report::peak_speed_ratio(sm),
        }
    }

    /// Cycles: a period-2 cycle of at least `amplitude_nm` on at the end (of the run, or where
    /// it stopped).
    pub fn cycles(&self, amplitude_nm: f64) -> bool {
        self.period2_end_nm >= amplitude_nm
    }
}

/// The study's outcomes with their points.
pub struct DiscretizationReport<'a> {
    /// The study.
    pub runs: &'a DiscretizationRuns,
    /// The points run, in order.
    pub points: Vec<Point>,
    /// Their figures.
    pub figures: Vec<PointFigures>,
}

fn opt(v: Option<f64>, f: impl Fn(f64) -> String) -> String {
    v.map_or_else(|| "—".into(), f)
}

/// One sweep of the study: over K_s (K_y the scenario's), or over K_y at a factor on K_s.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Sweep {
    /// K_s × each of `k_s_scale`.
    KS,
    /// K_y × each of `k_y_scale`, with K_s × `k_s_scale`.
    KY {
        /// The factor on K_s.
        k_s_scale: f64,
    },
}

impl Sweep {
    /// "K_s", "K_y (K_s × 0.1)".
    pub fn label(self) -> String {
        match self {
            Self::KS => "K_s".into(),
            Self::KY { k_s_scale } => format!("K_y (K_s × {k_s_scale})"),
        }
    }

    /// The chart's file stem: `k_s`, `k_y_at_k_s_0.1`.
    pub fn stem(self) -> String {
        match self {
            Self::KS => "k_s".into(),
            Self::KY { k_s_scale } => format!("k_y_at_k_s_{k_s_scale}"),
        }
    }
}

/// Where a form's sweep over one gain first cycles.
#[derive(Clone, Debug, PartialEq)]
pub struct Margin {
    /// The largest factor below the first that cycles; `None`: the smallest cycles.
    pub largest_free: Option<f64>,
    /// The smallest factor that cycles; `None`: none in the span.
    pub first_cycling: Option<f64>,
    /// The factors below `first_cycling` whose runs stopped early without a cycle (the
    /// watchdog, a failure): not cycles, but not usable gains either.
    pub stopped: Vec<f64>,
}

impl DiscretizationReport<'_> {
    fn find(&self, case: usize, form: Discretization, ks: f64, ky: f64) -> Option<&PointFigures> {
        self.points
            .iter()
            .position(|p| {
                p.case == case && p.form == form && p.k_s_scale == ks && p.k_y_scale == ky
            })
            .map(|i| &self.figures[i])
    }

    /// The (K_s, K_y) factors of factor `s` of `sweep`.
    fn factors(sweep: Sweep, s: f64) -> (f64, f64) {
        match sweep {
            Sweep::KS => (s, 1.0),
            Sweep::KY { k_s_scale } => (k_s_scale, s),
        }
    }

    /// Every sweep of the study: K_s, then K_y at each of its K_s factors.
    pub fn sweeps(&self) -> Vec<Sweep> {
        std::iter::once(Sweep::KS)
            .chain(
                (self.runs.study.k_y_sweep_k_s_scales.iter())
                    .map(|&k_s_scale| Sweep::KY { k_s_scale }),
            )
            .collect()
    }

    /// The factors `sweep` goes through.
    fn scales(&self, sweep: Sweep) -> &[f64] {
        match sweep {
            Sweep::KS => &self.runs.study.k_s_scale,
            Sweep::KY { .. } => &self.runs.study.k_y_scale,
        }
    }

    /// The margin of `form` on case `case` over `sweep`.
    pub fn margin(&self, case: usize, form: Discretization, sweep: Sweep) -> Margin {
        let st = &self.runs.study;
        let mut m = Margin {
            largest_free: None,
            first_cycling: None,
            stopped: Vec::new(),
        };
        for &s in self.scales(sweep) {
            let (ks, ky) = Self::factors(sweep, s);
            let f = self.find(case, form, ks, ky);
            match f {
                Some(f) if f.cycles(st.cycle_amplitude_nm) => {
                    m.first_cycling = Some(s);
                    break;
                }
                Some(f) if f.stopped.is_some() => m.stopped.push(s),
                _ => {}
            }
            m.largest_free = Some(s);
        }
        m
    }

    /// Every run as CSV.
    pub fn csv(&self) -> String {
        let mut s = String::from(
            "experiment,protocol,scenario,discretization,k_s_scale,k_y_scale,convergent_time_s,final_error_px,stopped,period2_end_nm,cycles,tv_per_s_max,hf_share_max,hf_rms_nm_max,cutoff_hz,peak_speed_ratio,hf_rms_nm_per_joint\n",
        );
        let st = &self.runs.study;
        for (p, f) in self.points.iter().zip(&self.figures) {
            let c = &st.cases[p.case];
            let num = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v}"));
            let _ = writeln!(
                s,
                "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
                c.experiment,
                c.protocol,
                c.scenario,
                form_name(p.form),
                p.k_s_scale,
                p.k_y_scale,
                num(f.convergent_time_s),
                f.final_error_px,
                super::csv_text(f.stopped.as_deref().unwrap_or("")),
                f.period2_end_nm,
                f.cycles(st.cycle_amplitude_nm),
                f.tv_per_s,
                num(f.hf_share),
                num(f.hf_rms_nm),
                f.cutoff_hz,
                f.peak_speed_ratio,
                f.hf_rms_per_joint
                    .iter()
                    .map(|v| num(*v))
                    .collect::<Vec<_>>()
                    .join(" "),
            );
        }
        s
    }

    /// The results page: the runs at each scenario's gains, the margins, the plots.
    pub fn markdown(&self, header: &str) -> String {
        let st = &self.runs.study;
        let mut s = String::new();
        let _ = writeln!(s, "# Explicit and implicit IBUVS-F\n\n{header}\n");
        let _ = writeln!(
            s,
            "Each scenario's IBUVS-F run {} s with its fractional terms K_s sig(s_q)^α2 and \
             Q̂ᵀK_y sig(Δy)^α1 sampled as the paper writes them (`discretization = \"explicit\"`) \
             and by backward Euler (`\"implicit\"`). Chatter is measured on the torque command: \
             its total variation per second and, from Welch's spectrum, the share of its power \
             and its RMS above a quarter of the command rate (the largest over the joints). A run \
             *cycles* when a period-2 torque cycle of at least {} N·m is still on at its end (or \
             it stopped early). Convergence: the average feature error below {} px. IBUVS-A and \
             IBUVS-AAG have no α < 1 term (α1 = α2 = 1): their law is the same under both forms, \
             so they are not compared here.\n",
            st.duration, st.cycle_amplitude_nm, st.threshold_px
        );
        let _ = writeln!(s, "## At each scenario's own gains\n");
        s += "| experiment | protocol | form | convergent time (s) | final error (px) | TV (N·m/s) | power share above cutoff | RMS above cutoff (N·m) | period-2 at end (N·m) | peak speed / limit |\n|---|---|---|---|---|---|---|---|---|---|\n";
        for (ci, c) in st.cases.iter().enumerate() {
            for form in FORMS {
                let Some(f) = self.find(ci, form, 1.0, 1.0) else {
                    continue;
                };
                let _ = writeln!(
                    s,
                    "| {} | {} | {} | {} | {:.3} | {:.4} | {} | {} | {} | {:.3} |",
                    c.experiment,
                    c.protocol,
                    form_name(form),
                    opt(f.convergent_time_s, |v| format!("{v:.3}")),
                    f.final_error_px,
                    f.tv_per_s,
                    opt(f.hf_share, |v| format!("{v:.2e}")),
                    opt(f.hf_rms_nm, |v| format!("{v:.2e}")),
                    if f.period2_end_nm > 0.0 {
                        format!("{:.2e}", f.period2_end_nm)
                    } else {
                        "none".into()
                    },
                    f.peak_speed_ratio,
                );
            }
        }
        let _ = writeln!(
            s,
            "\n## Stability margin\n\nThe first gain factor at which each form cycles and the largest \
             below it (no smaller factor cycles either), over K_s × {:?} (K_y the scenario's) and \
             K_y × {:?} at K_s × each of {:?}; factors whose runs stopped early without a cycle \
             (the watchdog: too little or too much gain) are listed apart.\n",
            st.k_s_scale, st.k_y_scale, st.k_y_sweep_k_s_scales
        );
        s += "| experiment | protocol | gain | explicit: largest free | explicit: first cycling | implicit: largest free | implicit: first cycling | stopped early (explicit / implicit) |\n|---|---|---|---|---|---|---|---|\n";
        let show = |v: Option<f64>, none: &str| v.map_or(none.to_string(), |v| format!("× {v}"));
        let stopped = |m: &Margin| {
            if m.stopped.is_empty() {
                "none".to_string()
            } else {
                m.stopped
                    .iter()
                    .map(|v| format!("× {v}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            }
        };
        for (ci, c) in st.cases.iter().enumerate() {
            for sweep in self.sweeps() {
                let e = self.margin(ci, Discretization::Explicit, sweep);
                let i = self.margin(ci, Discretization::Implicit, sweep);
                let _ = writeln!(
                    s,
                    "| {} | {} | {} | {} | {} | {} | {} | {} / {} |",
                    c.experiment,
                    c.protocol,
                    sweep.label(),
                    show(e.largest_free, "none"),
                    show(e.first_cycling, "none in the span"),
                    show(i.largest_free, "none"),
                    show(i.first_cycling, "none in the span"),
                    stopped(&e),
                    stopped(&i),
                );
            }
        }
        s += "\n## Over the spans\n\nThe RMS torque above the cutoff against the gain factor (the \
              other gain as in the margin table); every run, with its convergent time and final \
              error, is in `runs.csv`.\n\n";
        for sweep in self.sweeps() {
            let _ = writeln!(s, "![{}]({}.svg)\n", sweep.label(), sweep.stem());
        }
        s
    }

    /// An SVG of the RMS torque above the cutoff against the factors of `sweep`, a line per
    /// case and form (explicit thin, implicit thick).
    pub fn chart(&self, sweep: Sweep) -> String {
        use plotters::prelude::*;
        let st = &self.runs.study;
        let scales = self.scales(sweep);
        let name = sweep.label();
        // (label, explicit, points) per case and form; a run without a whole Welch segment (it
        // stopped within the first 256 commands) has no point.
        type Series = (String, bool, Vec<(f64, f64)>);
        let series: Vec<Series> = (0..st.cases.len())
            .flat_map(|ci| {
                FORMS.into_iter().map(move |form| {
                    let pts = scales
                        .iter()
                        .filter_map(|&s| {
                            let (ks, ky) = Self::factors(sweep, s);
                            let rms = self.find(ci, form, ks, ky)?.hf_rms_nm?;
                            Some((s, rms.max(1e-12)))
                        })
                        .collect();
                    (
                        format!("{} {}", self.runs.case_label(ci), form_name(form)),
                        form == Discretization::Explicit,
                        pts,
                    )
                })
            })
            .collect();
        let values = || series.iter().flat_map(|s| s.2.iter().map(|p| p.1));
        let top = values().fold(1e-6_f64, f64::max) * 3.0;
        let bottom = values().fold(top, f64::min) / 3.0;
        let (lo, hi) = (scales[0] / 1.5, scales[scales.len() - 1] * 1.5);
        let title = format!("RMS torque above a quarter of the command rate vs {name} factor");
        let mut svg = String::new();
        {
            let root = SVGBackend::with_string(&mut svg, (960, 480)).into_drawing_area();
            let _ = root.fill(&WHITE);
            // The chart on the left, the legend beside it: no line hidden behind the legend.
            let (left, right) = root.split_horizontally(700);
            let chart = ChartBuilder::on(&left)
                .caption(&title, ("sans-serif", 16))
                .margin(12)
                .x_label_area_size(40)
                .y_label_area_size(70)
                .build_cartesian_2d((lo..hi).log_scale(), (bottom..top).log_scale());
            let Ok(mut chart) = chart else {
                drop((left, right, root));
                return format!(
                    "<svg xmlns='http://www.w3.org/2000/svg'><text>{title}: no data</text></svg>"
                );
            };
            let _ = chart
                .configure_mesh()
                .x_desc(format!("factor on {name}"))
                .y_desc("largest joint RMS above cutoff (N·m)")
                .x_label_formatter(&|x| format!("{x}"))
                .y_label_formatter(&|y| format!("{y:.0e}"))
                .draw();
            for (i, (label, explicit, pts)) in series.iter().enumerate() {
                let colour = Palette99::pick(i / 2).to_rgba();
                let style = colour.stroke_width(if *explicit { 1 } else { 3 });
                let _ = chart.draw_series(LineSeries::new(pts.clone(), style));
                let _ = chart.draw_series(
                    pts.iter()
                        .map(|p| Circle::new(*p, if *explicit { 3 } else { 4 }, colour.filled())),
                );
                let y = 40 + 22 * i as i32;
                let _ = right.draw(&PathElement::new(vec![(8, y), (38, y)], style));
                let _ = right.draw(&Text::new(label.clone(), (46, y - 7), ("sans-serif", 13)));
            }
            let _ = root.present();
        }
        svg
    }
}
