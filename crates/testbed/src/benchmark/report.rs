//! What a benchmark run writes: a CSV row per task (every metric, the failure reason and the
//! drawn factors), a JSON report (per suite and per drawn factor, the success rate with its
//! Wilson interval and the medians with their bootstrap intervals), a Markdown leaderboard and
//! an HTML page with the plots (success rate against noise, calibration error and set-up;
//! drawn with plotters' SVG backend).

use std::fmt::Write as _;

use serde::{Deserialize, Serialize};

use super::draw::Factors;
use super::metrics::GroupStats;
use super::runner::Scored;
use crate::study::{csv_num, csv_text};

/// The CSV header of [`csv_row`].
pub const CSV_HEADER: &str = "suite,version,task,controller,success,failure,convergent_time_s,settled_time_s,initial_error_px,final_error_px,rms_error_px,effort,peak_speed_ratio,velocity_excursion_s,position_limit_s,simulated_s,wall_s,chatter_tv_per_s,chatter_hf_rms_nm,setup,calibration_level,dynamics_scale,noise_px,latency_frames,drop_probability,payload_kg,occluder,camera_moved_m,rejections,detail";

/// One task's CSV line (with its newline).
pub fn csv_row(suite: &str, version: u32, s: &Scored) -> String {
    let m = &s.metrics;
    let f = &s.factors;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{suite},{version},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{:.3},{},{},{},{},{},{},{},{},{},{},{},{},{}",
        s.task,
        csv_text(&s.controller),
        m.success,
        m.failure.map_or("", |f| f.name()),
        csv_num(m.convergent_time_s),
        csv_num(m.settled_time_s),
        m.initial_error_px,
        m.final_error_px,
        m.rms_error_px,
        m.effort,
        m.peak_speed_ratio,
        m.velocity_excursion_s,
        m.position_limit_s,
        m.simulated_s,
        m.wall_s,
        m.chatter_tv_per_s,
        csv_num(m.chatter_hf_rms_nm),
        setup_name(f.setup),
        f.calibration_level,
        f.dynamics_scale,
        f.noise_px,
        f.latency_frames,
        f.drop_probability,
        f.payload_kg,
        f.occluder,
        f.camera_moved_m,
        s.rejections,
        csv_text(&m.detail),
    );
    out
}

/// The set-up's name as in the files (`eye_to_hand`, `eye_in_hand`).
pub fn setup_name(kind: vs_scenario::MountingKind) -> &'static str {
    match kind {
        vs_scenario::MountingKind::EyeToHand => "eye_to_hand",
        vs_scenario::MountingKind::EyeInHand => "eye_in_hand",
    }
}

/// The CSV of a run.
pub fn csv(suite: &str, version: u32, rows: &[Scored]) -> String {
    let mut s = format!("{CSV_HEADER}\n");
    for r in rows {
        s.push_str(&csv_row(suite, version, r));
    }
    s
}

/// One group of a factor's breakdown.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct FactorGroup {
    /// The group's label ("0.5", "[0.25, 0.44)", "eye_to_hand", "yes").
    pub label: String,
    /// Its statistics.
    pub stats: GroupStats,
}

/// The results broken down by one drawn factor.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Breakdown {
    /// The factor's name (the CSV column).
    pub factor: String,
    /// Its groups, in increasing order.
    pub groups: Vec<FactorGroup>,
}

/// A contender's report on a suite.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SuiteReport {
    /// Suite name.
    pub suite: String,
    /// Suite version.
    pub version: u32,
    /// Contender name.
    pub controller: String,
    /// Wall time of the run (s) and its threads.
    pub wall_s: f64,
    /// Worker threads.
    pub threads: usize,
    /// Over every task.
    pub overall: GroupStats,
    /// Per drawn factor.
    pub by_factor: Vec<Breakdown>,
    /// Largest candidate rejections of a task, and their total.
    pub rejections: [usize; 2],
}

/// A factor's value of a task, as a number.
type FactorOf = fn(&Factors) -> f64;

const NUMERIC: [(&str, FactorOf); 6] = [
    ("noise_px", |f| f.noise_px),
    ("calibration_level", |f| f.calibration_level),
    ("latency_frames", |f| f.latency_frames as f64),
    ("drop_probability", |f| f.drop_probability),
    ("dynamics_scale", |f| f.dynamics_scale),
    ("initial_error_px", |f| f.initial_error_px),
];

/// Groups of a numeric factor: its distinct values when there are at most six, else four
/// equal-width bins over the observed range.
fn numeric_groups(rows: &[&Scored], of: FactorOf, seed: u64) -> Vec<FactorGroup> {
    let mut values: Vec<f64> = rows.iter().map(|r| of(&r.factors)).collect();
    values.sort_by(f64::total_cmp);
    values.dedup();
    let group = |label: String, pick: &dyn Fn(f64) -> bool| FactorGroup {
        label,
        stats: GroupStats::of(
            rows.iter()
                .filter(|r| pick(of(&r.factors)))
                .map(|r| &r.metrics),
            seed,
        ),
    };
    if values.len() <= 6 {
        return values
            .iter()
            .map(|&v| group(format!("{v}"), &|x| x == v))
            .collect();
    }
    let (lo, hi) = (values[0], values[values.len() - 1]);
    let w = (hi - lo) / 4.0;
    (0..4)
        .map(|k| {
            let a = lo + w * k as f64;
            let b = if k == 3 { hi } else { a + w };
            let close = if k == 3 { "]" } else { ")" };
            group(format!("[{a:.3}, {b:.3}{close}"), &|x| {
                x >= a && (x < b || (k == 3 && x <= b))
            })
        })
        .filter(|g| g.stats.tasks > 0)
        .collect()
}

impl SuiteReport {
    /// The report of `rows` (one contender's run of a suite).
    pub fn of(
        (suite, version): (&str, u32),
        controller: &str,
        rows: &[Scored],
        (wall_s, threads): (f64, usize),
        seed: u64,
    ) -> Self {
        let refs: Vec<&Scored> = rows.iter().collect();
        let mut by_factor = Vec::new();
        let cat = |name: &str, label: fn(&Factors) -> String| {
            let mut labels: Vec<String> = refs.iter().map(|r| label(&r.factors)).collect();
            labels.sort();
            labels.dedup();
            Breakdown {
                factor: name.into(),
                groups: labels
                    .into_iter()
                    .map(|l| FactorGroup {
                        stats: GroupStats::of(
                            refs.iter()
                                .filter(|r| label(&r.factors) == l)
                                .map(|r| &r.metrics),
                            seed,
                        ),
                        label: l,
                    })
                    .collect(),
            }
        };
        by_factor.push(cat("setup", |f| setup_name(f.setup).to_owned()));
        for (name, of) in NUMERIC {
            by_factor.push(Breakdown {
                factor: name.into(),
                groups: numeric_groups(&refs, of, seed),
            });
        }
        by_factor.push(cat("payload", |f| {
            if f.payload_kg > 0.0 { "yes" } else { "no" }.into()
        }));
        by_factor.push(cat("occluder", |f| {
            if f.occluder { "yes" } else { "no" }.into()
        }));
        Self {
            suite: suite.into(),
            version,
            controller: controller.into(),
            wall_s,
            threads,
            overall: GroupStats::of(rows.iter().map(|r| &r.metrics), seed),
            by_factor,
            rejections: [
                rows.iter().map(|r| r.rejections).max().unwrap_or(0),
                rows.iter().map(|r| r.rejections).sum(),
            ],
        }
    }

    /// The breakdown of `factor`.
    pub fn breakdown(&self, factor: &str) -> Option<&Breakdown> {
        self.by_factor.iter().find(|b| b.factor == factor)
    }

    /// A person's summary: the overall line and each breakdown.
    pub fn render(&self) -> String {
        let o = &self.overall;
        let mut s = format!(
            "{} on `{}` v{}: {}/{} succeeded, {} (Wilson 95 %); median convergent time {} (bootstrap 95 %); median final error {}; {:.1} s wall on {} threads\n",
            self.controller,
            self.suite,
            self.version,
            o.successes,
            o.tasks,
            o.rate_text(),
            o.time_text(),
            o.final_error_text(),
            self.wall_s,
            self.threads
        );
        let failures = o.failures_text();
        if !failures.is_empty() {
            let _ = writeln!(s, "  failures: {failures}");
        }
        for b in &self.by_factor {
            let parts: Vec<String> = b
                .groups
                .iter()
                .map(|g| {
                    format!(
                        "{} → {} (n {})",
                        g.label,
                        g.stats.rate_text(),
                        g.stats.tasks
                    )
                })
                .collect();
            let _ = writeln!(s, "  by {}: {}", b.factor, parts.join("; "));
        }
        s
    }
}

/// The leaderboard of several reports, as a Markdown table (one row per contender and suite).
pub fn leaderboard_markdown(reports: &[SuiteReport]) -> String {
    let mut s = String::from(
        "| Controller | Suite | Tasks | Success (Wilson 95 %) | Median convergent time of successes (bootstrap 95 %) | Median final error (bootstrap 95 %) | Median chatter: RMS torque above a quarter of the command rate (bootstrap 95 %) | Failures | Wall (2 cores) |\n|---|---|---:|---|---|---|---|---|---:|\n",
    );
    for r in reports {
        let o = &r.overall;
        let failures = o.failures_text();
        let _ = writeln!(
            s,
            "| {} | {} v{} | {} | {} | {} | {} | {} | {} | {:.0} s |",
            r.controller,
            r.suite,
            r.version,
            o.tasks,
            o.rate_text(),
            o.time_text(),
            o.final_error_text(),
            o.chatter_text(),
            if failures.is_empty() {
                "—"
            } else {
                &failures
            },
            r.wall_s
        );
    }
    s
}

/// Each contender's success per task (task index → success) on `suite`, from the per-run CSVs
/// in `dir` (`SUITE_*.csv`, [`csv`]'s rows: their `suite`, `task`, `controller` and `success`
/// columns), by contender name.
fn successes_by_task(
    dir: &std::path::Path,
    suite: &str,
) -> std::collections::BTreeMap<String, std::collections::BTreeMap<usize, bool>> {
    let mut out: std::collections::BTreeMap<String, std::collections::BTreeMap<usize, bool>> =
        Default::default();
    let Ok(entries) = std::fs::read_dir(dir) else {
        return out;
    };
    let mut files: Vec<_> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension().is_some_and(|x| x == "csv")
                && p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.starts_with(&format!("{suite}_")))
        })
        .collect();
    files.sort();
    for f in files {
        let Ok(text) = std::fs::read_to_string(&f) else {
            continue;
        };
        let mut lines = text.lines();
        let Some(header) = lines.next() else { continue };
        let cols: Vec<&str> = header.split(',').collect();
        let col = |name: &str| cols.iter().position(|c| *c == name);
        let (Some(cs), Some(ct), Some(cc), Some(cok)) =
            (col("suite"), col("task"), col("controller"), col("success"))
        else {
            continue;
        };
        for line in lines {
            // The leading columns hold no commas (names, numbers, booleans).
            let v: Vec<&str> = line.splitn(cols.len(), ',').collect();
            if v.len() <= cok.max(cc).max(ct).max(cs) || v[cs] != suite {
                continue;
            }
            if let Ok(task) = v[ct].parse::<usize>() {
                out.entry(v[cc].to_owned())
                    .or_default()
                    .insert(task, v[cok] == "true");
            }
        }
    }
    out
}

/// McNemar's exact test for each pair of contenders the leaderboard ranks on each suite, paired
/// task by task from the per-run CSVs in `dir`: the tasks only the higher-ranked one solved,
/// only the lower-ranked one, and the two-sided p-value ([`super::metrics::mcnemar_exact`]). The
/// pairs are ranked by success rate, as the leaderboard's text ranks them.
pub fn paired_tests_markdown(dir: &std::path::Path, reports: &[SuiteReport]) -> String {
    let mut s = String::from(
        "| Suite | Higher success | Lower success | Paired tasks | Only the higher solved | Only the lower solved | McNemar exact p | Different at 5 % |\n|---|---|---|---:|---:|---:|---:|---|\n",
    );
    let mut suites: Vec<&str> = reports.iter().map(|r| r.suite.as_str()).collect();
    suites.dedup();
    for suite in suites {
        let by = successes_by_task(dir, suite);
        let mut ranked: Vec<&SuiteReport> = reports.iter().filter(|r| r.suite == suite).collect();
        ranked.sort_by(|a, b| b.overall.success_rate.total_cmp(&a.overall.success_rate));
        for (i, hi) in ranked.iter().enumerate() {
            for lo in &ranked[i + 1..] {
                let (Some(a), Some(b)) = (by.get(&hi.controller), by.get(&lo.controller)) else {
                    continue;
                };
                let (mut only_a, mut only_b, mut n) = (0, 0, 0);
                for (task, ok_a) in a {
                    if let Some(ok_b) = b.get(task) {
                        n += 1;
                        only_a += usize::from(*ok_a && !ok_b);
                        only_b += usize::from(!ok_a && *ok_b);
                    }
                }
                let p = super::metrics::mcnemar_exact(only_a, only_b);
                let _ = writeln!(
                    s,
                    "| {suite} v{} | {} | {} | {n} | {only_a} | {only_b} | {p:.3e} | {} |",
                    hi.version,
                    hi.controller,
                    lo.controller,
                    if p < 0.05 { "yes" } else { "no" }
                );
            }
        }
    }
    s
}

/// An SVG chart of success rate (with its Wilson interval as a bar) against the groups of
/// `factor`, one series per report.
pub fn rate_chart(reports: &[&SuiteReport], factor: &str, title: &str) -> String {
    use plotters::prelude::*;
    let mut labels: Vec<String> = Vec::new();
    for r in reports {
        for g in r.breakdown(factor).map_or(&[][..], |b| &b.groups[..]) {
            if !labels.contains(&g.label) {
                labels.push(g.label.clone());
            }
        }
    }
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (720, 360)).into_drawing_area();
        let _ = root.fill(&WHITE);
        let n = labels.len().max(1);
        let chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(50)
            // Room on the right for the legend, clear of the points.
            .build_cartesian_2d(-0.5f64..(n as f64 + 0.45), 0.0f64..1.02);
        let Ok(mut chart) = chart else {
            return svg_fallback(title);
        };
        let label_of = labels.clone();
        let _ = chart
            .configure_mesh()
            .disable_x_mesh()
            .light_line_style(WHITE)
            .x_labels(4 * (n + 1))
            .x_label_formatter(&|x| {
                let i = x.round();
                if (x - i).abs() < 1e-6 && i >= 0.0 {
                    label_of.get(i as usize).cloned().unwrap_or_default()
                } else {
                    String::new()
                }
            })
            .y_desc("success rate")
            .x_desc(factor)
            .draw();
        let k = reports.len().max(1) as f64;
        for (si, r) in reports.iter().enumerate() {
            let colour = Palette99::pick(si).to_rgba();
            let dx = (si as f64 - (k - 1.0) / 2.0) * 0.6 / k;
            let points: Vec<(f64, [f64; 3])> = r
                .breakdown(factor)
                .map(|b| {
                    b.groups
                        .iter()
                        .filter_map(|g| {
                            let x = labels.iter().position(|l| *l == g.label)? as f64 + dx;
                            let st = &g.stats;
                            Some((x, [st.success_rate, st.success_ci[0], st.success_ci[1]]))
                        })
                        .collect()
                })
                .unwrap_or_default();
            for (x, [_, lo, hi]) in &points {
                let _ = chart.draw_series(std::iter::once(PathElement::new(
                    vec![(*x, *lo), (*x, *hi)],
                    colour.stroke_width(2),
                )));
            }
            if let Ok(series) = chart.draw_series(
                points
                    .iter()
                    .map(|(x, [p, _, _])| Circle::new((*x, *p), 4, colour.filled())),
            ) {
                series
                    .label(r.controller.clone())
                    .legend(move |(x, y)| Circle::new((x, y), 4, colour.filled()));
            }
        }
        let _ = chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .border_style(BLACK)
            .background_style(WHITE.mix(0.8))
            .draw();
        let _ = root.present();
    }
    svg
}

fn svg_fallback(title: &str) -> String {
    format!(
        "<svg xmlns='http://www.w3.org/2000/svg' width='720' height='40'><text x='10' y='25'>{title}: no data</text></svg>"
    )
}

/// The plotted factors and what they are.
pub const CHARTS: [(&str, &str); 3] = [
    ("noise_px", "pixel noise σ (px)"),
    ("calibration_level", "calibration error level"),
    ("setup", "set-up"),
];

/// One chart of a suite: its file stem (`SUITE_FACTOR`) and its SVG.
pub struct Chart {
    /// The suite it plots.
    pub suite: String,
    /// `SUITE_FACTOR`, the file stem.
    pub stem: String,
    /// The SVG.
    pub svg: String,
}

/// Every chart of the reports, per suite in the reports' order, [`CHARTS`] each.
pub fn charts(reports: &[SuiteReport]) -> Vec<Chart> {
    let mut suites: Vec<&str> = reports.iter().map(|r| r.suite.as_str()).collect();
    suites.dedup();
    let mut out = Vec::new();
    for suite in suites {
        let rs: Vec<&SuiteReport> = reports.iter().filter(|r| r.suite == suite).collect();
        for (factor, what) in CHARTS {
            let title = format!("{suite}: success rate against {what}");
            out.push(Chart {
                suite: suite.to_owned(),
                stem: format!("{suite}_{factor}"),
                svg: rate_chart(&rs, factor, &title),
            });
        }
    }
    out
}

/// An HTML page: the leaderboard table and the plots of success rate against noise,
/// calibration error and set-up ([`charts`]), per suite.
pub fn html(reports: &[SuiteReport], charts: &[Chart], command: &str) -> String {
    let mut body = String::new();
    let _ = writeln!(
        body,
        "<h1>IBUVS testbed benchmark</h1><p>Regenerate: <code>{command}</code>. Rates with Wilson 95 % intervals (bars), medians with percentile-bootstrap 95 % intervals.</p>"
    );
    let _ = writeln!(body, "<h2>Leaderboard</h2>{}", markdown_table_html(reports));
    for (i, c) in charts.iter().enumerate() {
        if i == 0 || charts[i - 1].suite != c.suite {
            let _ = writeln!(body, "<h2>Suite <code>{}</code></h2>", c.suite);
        }
        let _ = writeln!(body, "<div>{}</div>", c.svg);
    }
    format!(
        "<!doctype html><html><head><meta charset='utf-8'><title>IBUVS benchmark</title><style>body{{font-family:sans-serif;max-width:1000px;margin:auto}}table{{border-collapse:collapse}}td,th{{border:1px solid #ccc;padding:4px 8px}}</style></head><body>{body}</body></html>\n"
    )
}

fn markdown_table_html(reports: &[SuiteReport]) -> String {
    let mut s = String::from(
        "<table><tr><th>Controller</th><th>Suite</th><th>Tasks</th><th>Success</th><th>Median time</th><th>Median final error</th><th>Failures</th></tr>",
    );
    for r in reports {
        let o = &r.overall;
        let _ = write!(
            s,
            "<tr><td>{}</td><td>{} v{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            r.controller,
            r.suite,
            r.version,
            o.tasks,
            o.rate_text(),
            o.time_text(),
            o.final_error_text(),
            o.failures_text()
        );
    }
    s.push_str("</table>");
    s
}
