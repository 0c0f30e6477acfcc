//! `testbed benchmark`: score controllers on suites, write the CSV, JSON, HTML and the
//! leaderboard, export tasks as scenarios, record and check locks and baselines.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use anyhow::{Context, Result, bail};

use super::{
    Contender, Lock, Scored, Suite, SuiteReport, SuiteRunOptions, csv, html, leaderboard_markdown,
    paired_tests_markdown, run_suite,
};

/// `testbed benchmark`'s flags.
#[derive(clap::Args, Debug)]
pub struct BenchmarkArgs {
    /// Suite: benchmarks/NAME.toml or a path (repeatable).
    #[arg(long, required = true, value_name = "NAME")]
    pub suite: Vec<String>,
    /// Controller file: benchmarks/controllers/NAME.toml or a path (repeatable; `all`: every
    /// shipped one; default: the suite's `default_controller`).
    #[arg(long, value_name = "SPEC")]
    pub controller: Vec<String>,
    /// Run the first N tasks only (the report says so).
    #[arg(long, value_name = "N")]
    pub tasks: Option<usize>,
    /// Worker threads (default: the available cores).
    #[arg(long, short, value_name = "N")]
    pub jobs: Option<usize>,
    /// Folder of the per-run CSV and JSON files, `report.html` and `leaderboard.md`.
    #[arg(long, value_name = "DIR", default_value = "out/benchmark")]
    pub out: PathBuf,
    /// One CSV of every scored task (every run's rows).
    #[arg(long, value_name = "FILE")]
    pub csv: Option<PathBuf>,
    /// Write every task, with each controller applied, as a scenario file under
    /// DIR/SUITE/CONTROLLER/ (`testbed --scenario FILE` reruns that task's run).
    #[arg(long, value_name = "DIR")]
    pub export: Option<PathBuf>,
    /// Only draw (and export or lock) the tasks; run nothing.
    #[arg(long)]
    pub no_run: bool,
    /// Record each suite's lock (`benchmarks/NAME.lock`) instead of running.
    #[arg(long)]
    pub record_lock: bool,
    /// Replace the leaderboard between `<!-- leaderboard:begin -->` and `<!-- leaderboard:end -->`
    /// in this Markdown file.
    #[arg(long, value_name = "FILE.md")]
    pub readme: Option<PathBuf>,
    /// Fail (exit 4) if a contender's successes on a suite fall below those recorded in FILE.
    #[arg(long, value_name = "FILE.json")]
    pub baseline: Option<PathBuf>,
    /// Write the successes of this run as the baseline FILE.
    #[arg(long, value_name = "FILE.json")]
    pub record_baseline: Option<PathBuf>,
    /// Keep the runs already in --out (their JSON report and CSV written for the same suite
    /// version and number of tasks) instead of running them again: a stopped or split
    /// leaderboard run goes on where it stopped.
    #[arg(long)]
    pub resume: bool,
    /// Wall-clock limit per task (s; 0 for none).
    #[arg(long, value_name = "S", default_value_t = 300.0)]
    pub task_timeout: f64,
}

/// Exit status of a run whose successes fell below the baseline.
pub const EXIT_BELOW_BASELINE: i32 = 4;

/// The recorded successes: suite → contender → successes out of tasks.
type Baseline = BTreeMap<String, BTreeMap<String, [usize; 2]>>;

fn write(path: &Path, text: &str) -> Result<()> {
    crate::study::write_file(path, text)
}

/// The contender names to run on `suite`.
fn contenders(args: &BenchmarkArgs, suite: &Suite, root: &Path) -> Vec<String> {
    if args.controller.is_empty() {
        return vec![suite.file.suite.default_controller.clone()];
    }
    if args.controller.iter().any(|c| c == "all") {
        return Contender::shipped(root);
    }
    args.controller.clone()
}

/// Replaces the text between the leaderboard markers of `file`.
fn update_readme(file: &Path, table: &str, command: &str) -> Result<()> {
    let text =
        std::fs::read_to_string(file).with_context(|| format!("reading {}", file.display()))?;
    let (begin, end) = ("<!-- leaderboard:begin -->", "<!-- leaderboard:end -->");
    let (Some(a), Some(b)) = (text.find(begin), text.find(end)) else {
        bail!("{}: no `{begin}` … `{end}` markers", file.display());
    };
    if b < a {
        bail!("{}: `{end}` comes before `{begin}`", file.display());
    }
    let new = format!(
        "{}{begin}\n<!-- written by `{command}`; do not edit by hand -->\n\n{table}\n{}",
        &text[..a],
        &text[b..]
    );
    std::fs::write(file, new).with_context(|| format!("writing {}", file.display()))
}

/// Compares the run's successes with the recorded baseline; the lines of the comparison and
/// whether any fell below.
fn check_baseline(path: &Path, reports: &[SuiteReport]) -> Result<(Vec<String>, bool)> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let base: Baseline = serde_json::from_str(&text)
        .with_context(|| format!("{}: not a baseline", path.display()))?;
    let mut lines = Vec::new();
    let mut below = false;
    for r in reports {
        let Some(&[k, n]) = base.get(&r.suite).and_then(|m| m.get(&r.controller)) else {
            lines.push(format!(
                "{} on {}: no recorded baseline",
                r.controller, r.suite
            ));
            continue;
        };
        let o = &r.overall;
        let drop = o.tasks == n && o.successes < k;
        below |= drop;
        lines.push(format!(
            "{} on {}: {}/{} against the recorded {k}/{n}{}",
            r.controller,
            r.suite,
            o.successes,
            o.tasks,
            if drop { "  BELOW THE BASELINE" } else { "" }
        ));
    }
    Ok((lines, below))
}

/// A run's report kept in `dir` (`STEM.json` with its `STEM.csv`) for suite version and task
/// count `(version, tasks)`.
fn kept_report(dir: &Path, stem: &str, (version, tasks): (u32, usize)) -> Option<SuiteReport> {
    if !dir.join(format!("{stem}.csv")).is_file() {
        return None;
    }
    let text = std::fs::read_to_string(dir.join(format!("{stem}.json"))).ok()?;
    let r: SuiteReport = serde_json::from_str(&text).ok()?;
    (r.version == version && r.overall.tasks == tasks).then_some(r)
}

/// Runs `testbed benchmark`; returns the exit status.
pub fn run(args: &BenchmarkArgs, root: &Path, stop: Arc<AtomicBool>) -> Result<i32> {
    let command = format!(
        "testbed benchmark {}",
        std::env::args().skip(2).collect::<Vec<_>>().join(" ")
    );
    let mut reports = Vec::new();
    let mut all_rows: Vec<(String, u32, Scored)> = Vec::new();
    let opts = SuiteRunOptions {
        threads: args.jobs,
        wall_limit: (args.task_timeout > 0.0).then(|| Duration::from_secs_f64(args.task_timeout)),
        progress: true,
        stop: stop.clone(),
    };
    let threads = crate::study::thread_count(args.jobs);
    for name in &args.suite {
        let suite = Suite::load(name, root)?;
        let t0 = std::time::Instant::now();
        let tasks = suite.tasks(args.tasks)?;
        let rejected: usize = tasks.iter().map(|t| t.rejections).sum();
        eprintln!(
            "suite `{}` v{}: {} tasks drawn in {:.2} s ({} candidates rejected, at most {} for one task)",
            suite.name(),
            suite.file.suite.version,
            tasks.len(),
            t0.elapsed().as_secs_f64(),
            rejected,
            tasks.iter().map(|t| t.rejections).max().unwrap_or(0)
        );
        if args.record_lock {
            if args.tasks.is_some() {
                bail!("--record-lock draws every task: drop --tasks");
            }
            let path = Lock::of(&suite, &tasks)?.record(&suite)?;
            eprintln!("recorded {}", path.display());
            continue;
        }
        if let Some(dir) = &args.export {
            for c in contenders(args, &suite, root) {
                let contender = Contender::load(&c, root)?;
                let dir = dir.join(suite.name()).join(c.replace(['/', '.'], "_"));
                let paths = contender.export(&suite, &tasks, &dir)?;
                eprintln!(
                    "exported {} tasks with {} to {} (`testbed --scenario {}` reruns one)",
                    paths.len(),
                    contender.name,
                    dir.display(),
                    dir.join("task_0000.toml").display()
                );
            }
        }
        if args.no_run {
            continue;
        }
        for c in contenders(args, &suite, root) {
            let contender = Contender::load(&c, root)?;
            let v = suite.file.suite.version;
            let stem = format!("{}_{}", suite.name(), c.replace(['/', '.'], "_"));
            if args.resume
                && let Some(report) = kept_report(&args.out, &stem, (v, tasks.len()))
            {
                eprintln!("kept {}/{stem}.json (--resume)", args.out.display());
                print!("{}", report.render());
                reports.push(report);
                continue;
            }
            let (rows, wall) = run_suite(&suite, &tasks, &contender, &opts)?;
            let report = SuiteReport::of(
                (suite.name(), v),
                &contender.name,
                &rows,
                (wall, threads),
                suite.file.suite.seed,
            );
            print!("{}", report.render());
            write(
                &args.out.join(format!("{stem}.csv")),
                &csv(suite.name(), v, &rows),
            )?;
            write(
                &args.out.join(format!("{stem}.json")),
                &serde_json::to_string_pretty(&report)?,
            )?;
            all_rows.extend(rows.into_iter().map(|r| (suite.name().to_owned(), v, r)));
            reports.push(report);
            if stop.load(std::sync::atomic::Ordering::Relaxed) {
                break;
            }
        }
    }
    if reports.is_empty() {
        return Ok(0);
    }
    finish(args, &reports, &all_rows, &command)
}

/// When, at which commit and on what machine a leaderboard was written (its first line).
fn provenance(command: &str) -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let (y, m, d) = civil_date(secs / 86_400);
    let commit = std::process::Command::new("git")
        .args(["rev-parse", "--short", "HEAD"])
        .current_dir(crate::repo_root())
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map_or("unknown".into(), |o| {
            String::from_utf8_lossy(&o.stdout).trim().to_owned()
        });
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find_map(|l| l.strip_prefix("model name")?.split_once(':'))
                .map(|(_, v)| v.trim().to_owned())
        })
        .unwrap_or_else(|| std::env::consts::ARCH.to_owned());
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    format!(
        "Written by `{command}` on {y:04}-{m:02}-{d:02} at commit {commit}, on {cpu} ({cores} \
         cores, {}).",
        std::env::consts::OS
    )
}

/// (year, month, day) of the `days`-th day after 1970-01-01 (proleptic Gregorian, UTC).
fn civil_date(days: u64) -> (i64, u32, u32) {
    let z = days as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    let y = yoe + era * 400 + i64::from(m <= 2);
    (y, m, d)
}

/// The outputs of every run together (leaderboard, HTML, the joint CSV, the README, the
/// baseline) and the exit status.
fn finish(
    args: &BenchmarkArgs,
    reports: &[SuiteReport],
    all_rows: &[(String, u32, Scored)],
    command: &str,
) -> Result<i32> {
    let board = leaderboard_markdown(reports);
    let paired = paired_tests_markdown(&args.out, reports);
    write(
        &args.out.join("leaderboard.md"),
        &format!(
            "{}\n\n{board}\nPaired tests: McNemar's exact test for each pair of contenders ranked by success rate on a suite, task by task.\n\n{paired}",
            provenance(command)
        ),
    )?;
    let charts = super::report::charts(reports);
    write(
        &args.out.join("report.html"),
        &html(reports, &charts, command),
    )?;
    for c in &charts {
        write(&args.out.join(format!("{}.svg", c.stem)), &c.svg)?;
    }
    if let Some(p) = &args.csv {
        let mut text = format!("{}\n", super::CSV_HEADER);
        for (s, v, r) in all_rows {
            text.push_str(&super::csv_row(s, *v, r));
        }
        write(p, &text)?;
    }
    eprintln!(
        "wrote {}/leaderboard.md, report.html, the charts (SUITE_FACTOR.svg) and a CSV and JSON per run",
        args.out.display()
    );
    if let Some(readme) = &args.readme {
        update_readme(readme, &board, command)?;
        eprintln!("updated the leaderboard in {}", readme.display());
    }
    if let Some(p) = &args.record_baseline {
        let mut base: Baseline = BTreeMap::new();
        for r in reports {
            base.entry(r.suite.clone())
                .or_default()
                .insert(r.controller.clone(), [r.overall.successes, r.overall.tasks]);
        }
        write(p, &format!("{}\n", serde_json::to_string_pretty(&base)?))?;
    }
    if let Some(p) = &args.baseline {
        let (lines, below) = check_baseline(p, reports)?;
        for l in lines {
            println!("{l}");
        }
        if below {
            return Ok(EXIT_BELOW_BASELINE);
        }
    }
    Ok(0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::benchmark::{Factors, TaskMetrics};

    fn report(successes: usize, tasks: usize) -> SuiteReport {
        let rows: Vec<Scored> = (0..tasks)
            .map(|i| Scored {
                task: i,
                controller: "C".into(),
                factors: Factors {
                    setup: vs_scenario::MountingKind::EyeToHand,
                    initial_error_px: 50.0,
                    calibration_level: 0.5,
                    dynamics_scale: 1.0,
                    noise_px: 0.0,
                    latency_frames: 0,
                    drop_probability: 0.0,
                    payload_kg: 0.0,
                    occluder: false,
                    camera_moved_m: 0.0,
                },
                rejections: 0,
                metrics: TaskMetrics {
                    success: i < successes,
                    convergent_time_s: Some(1.0),
                    ..TaskMetrics::default()
                },
            })
            .collect();
        SuiteReport::of(("smoke", 1), "C", &rows, (1.0, 1), 1)
    }

    #[test]
    fn the_baseline_fails_a_drop_and_passes_an_equal_or_better_rate() {
        let path = std::env::temp_dir().join(format!("ibuvs_baseline_{}.json", std::process::id()));
        std::fs::write(&path, r#"{"smoke": {"C": [15, 20]}}"#).unwrap();
        let (_, below) = check_baseline(&path, &[report(14, 20)]).unwrap();
        assert!(below);
        let (lines, below) = check_baseline(&path, &[report(15, 20)]).unwrap();
        assert!(!below, "{lines:?}");
        assert!(!check_baseline(&path, &[report(20, 20)]).unwrap().1);
        std::fs::write(&path, "not json").unwrap();
        let err = check_baseline(&path, &[report(1, 1)]).unwrap_err();
        assert!(format!("{err:#}").contains("not a baseline"));
        std::fs::remove_file(&path).ok();
    }
}
