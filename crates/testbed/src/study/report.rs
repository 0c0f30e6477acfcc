//! Formatting and CSV helpers, the statistics the reports use (quartiles, a least-squares fit
//! through the origin), and the sweep's CSV and printed report.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result};

use super::pool::{Batch, Outcome};
use super::sweep::{Aggregate, ParamKey, SweepRun, SweepSpec};
use crate::run::Summary;

/// A number with `prec` decimals, "—" for `None`.
pub(super) fn fmt_opt(v: Option<f64>, prec: usize) -> String {
    v.map_or("—".to_string(), |v| format!("{v:.prec$}"))
}

/// A CSV number field: empty for `None` and for a non-finite value.
pub(crate) fn csv_num(v: Option<f64>) -> String {
    match v {
        Some(v) if v.is_finite() => format!("{v}"),
        _ => String::new(),
    }
}

/// A CSV text field, quoted when it holds a comma, a quote or a line break.
pub(crate) fn csv_text(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// Writes a file, creating its directory.
pub fn write_file(path: &Path, text: &str) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
}

/// Median and quartiles (linear interpolation between order statistics).
pub fn quartiles(values: &[f64]) -> Option<[f64; 3]> {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let q = |p: f64| {
        let h = p * (v.len() - 1) as f64;
        let lo = h.floor() as usize;
        let hi = h.ceil() as usize;
        v[lo] + (h - lo as f64) * (v[hi] - v[lo])
    };
    Some([q(0.25), q(0.5), q(0.75)])
}

/// A run's warning counts as one CSV field, `KIND=N;KIND=N` (empty without a summary).
pub(super) fn csv_warnings(summary: Option<&Summary>) -> String {
    csv_text(&summary.map_or(String::new(), |s| {
        s.warnings
            .iter()
            .map(|(k, v)| format!("{k}={v}"))
            .collect::<Vec<_>>()
            .join(";")
    }))
}

/// The period-2 torque cycles of a run, as a CSV field: `jJ@SAMPLED=FINAL/MAX` (N·m; FINAL `-`
/// when the cycle was gone by the end), `;`-separated, empty when none.
pub(super) fn csv_period2(summary: Option<&Summary>) -> String {
    csv_text(&summary.map_or(String::new(), period2_text))
}

/// [`csv_period2`]'s text of a summary.
pub(super) fn period2_text(s: &Summary) -> String {
    s.period2_cycles
        .iter()
        .map(|c| {
            let last = c
                .final_amplitude_nm
                .map_or("-".to_string(), |a| format!("{a:.3e}"));
            format!(
                "j{}@{}={last}/{:.3e}",
                c.joint, c.sampled, c.max_amplitude_nm
            )
        })
        .collect::<Vec<_>>()
        .join(";")
}

/// Why a run stopped early, as a CSV field (empty if it did not, or without a summary).
pub(super) fn csv_stopped_early(summary: Option<&Summary>) -> String {
    csv_text(
        summary
            .and_then(|s| s.stopped_early.as_deref())
            .unwrap_or(""),
    )
}

/// A failed run's error, as a CSV field (empty for a run that ran).
pub(super) fn csv_error(outcome: &Outcome) -> String {
    csv_text(outcome.result.as_ref().err().map_or("", |e| e.as_str()))
}

/// The grid values of a run as `KEY=V KEY=V` (labels of runs and of grid points).
pub(super) fn params_text(params: &[(ParamKey, f64)]) -> String {
    params
        .iter()
        .map(|(k, v)| format!("{}={v}", k.name()))
        .collect::<Vec<_>>()
        .join(" ")
}

/// Least-squares fit of y = c·x through the origin: (c, R² about the mean of y).
pub fn fit_through_origin(x: &[f64], y: &[f64]) -> Option<(f64, f64)> {
    let sxx: f64 = x.iter().map(|a| a * a).sum();
    if x.is_empty() || sxx <= 0.0 {
        return None;
    }
    let c = x.iter().zip(y).map(|(a, b)| a * b).sum::<f64>() / sxx;
    let mean = y.iter().sum::<f64>() / y.len() as f64;
    let ss_res: f64 = x.iter().zip(y).map(|(a, b)| (b - c * a).powi(2)).sum();
    let ss_tot: f64 = y.iter().map(|b| (b - mean).powi(2)).sum();
    let r2 = if ss_tot > 0.0 {
        1.0 - ss_res / ss_tot
    } else {
        f64::NAN
    };
    Some((c, r2))
}

/// The sweep's CSV: one row per run, its parameters then its summary.
pub fn sweep_csv(spec: &SweepSpec, runs: &[SweepRun], outcomes: &[Outcome]) -> String {
    let mut s = sweep_csv_header(spec);
    for (r, o) in runs.iter().zip(outcomes) {
        sweep_csv_inputs(&mut s, spec, r);
        sweep_csv_results(&mut s, o);
    }
    s
}

/// One run's line of [`sweep_csv`] (with its newline): for backends that run the runs apart
/// and gather the lines ([`sweep_csv_header`] first).
pub fn sweep_csv_row(spec: &SweepSpec, run: &SweepRun, outcome: &Outcome) -> String {
    let mut s = String::new();
    sweep_csv_inputs(&mut s, spec, run);
    sweep_csv_results(&mut s, outcome);
    s
}

/// The header line: the run's indices, the grid keys, the fixed settings and perturbation, the
/// results.
pub fn sweep_csv_header(spec: &SweepSpec) -> String {
    let mut s = String::from("run,grid_point,mc_index,seed");
    for g in &spec.grid {
        s.push(',');
        s.push_str(g.key.name());
    }
    s.push_str(",noise_px,prior_scale,cam_dx_m,cam_dy_m,cam_dz_m,cam_rx_rad,cam_ry_rad,cam_rz_rad");
    s.push_str(",success,convergent_time_s,settled_time_s,threshold_px,initial_error_px,final_error_px,rms_error_px,rms_error_last_10s_px,clamp_events,clamp_fraction,features_lost,frames,frames_dropped,warnings,simulated_s,wall_s,real_time_factor,stopped_early,error,peak_torque_max_nm,max_velocity_ratio,steps_over_velocity_limit\n");
    s
}

/// The first part of a run's row: where it sits in the sweep and what was set.
fn sweep_csv_inputs(s: &mut String, spec: &SweepSpec, r: &SweepRun) {
    let _ = write!(s, "{},{},{},{}", r.index, r.grid_point, r.mc_index, r.seed);
    for (_, v) in &r.params {
        let _ = write!(s, ",{v}");
    }
    let p = r.perturbation;
    let _ = write!(
        s,
        ",{},{}",
        csv_num(spec.noise_px),
        csv_num(spec.prior_scale)
    );
    for k in 0..3 {
        let _ = write!(s, ",{}", csv_num(p.map(|p| p.translation_m[k])));
    }
    for k in 0..3 {
        let _ = write!(s, ",{}", csv_num(p.map(|p| p.rotation_rad[k])));
    }
}

/// The rest of a run's row, to the end of the line: its outcome.
fn sweep_csv_results(s: &mut String, o: &Outcome) {
    let st = o.result.as_ref().ok();
    let sm = st.map(|r| &r.summary);
    let _ = writeln!(
        s,
        ",{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
        o.success(),
        csv_num(st.and_then(|r| r.convergent_time_s)),
        csv_num(st.and_then(|r| r.settled_time_s)),
        csv_num(st.map(|r| r.threshold_px)),
        csv_num(sm.map(|s| s.initial_error_px)),
        csv_num(sm.map(|s| s.final_error_px)),
        csv_num(sm.map(|s| s.rms_error_px)),
        csv_num(sm.map(|s| s.rms_error_last_10s_px)),
        sm.map_or(String::new(), |s| s.clamp_events.to_string()),
        csv_num(sm.map(|s| s.clamp_fraction)),
        sm.map_or(String::new(), |s| s.features_lost.to_string()),
        sm.map_or(String::new(), |s| s.frames.to_string()),
        sm.map_or(String::new(), |s| s.frames_dropped.to_string()),
        csv_warnings(sm),
        csv_num(sm.map(|s| s.simulated_s)),
        csv_num(sm.map(|s| s.wall_s)),
        csv_num(sm.map(|s| s.real_time_factor)),
        csv_stopped_early(sm),
        csv_error(o),
        csv_num(sm.map(|s| s.peak_torque.iter().fold(0.0f64, |m, t| m.max(t.abs())))),
        csv_num(sm.map(max_velocity_ratio)),
        sm.map_or(String::new(), |s| s
            .limits
            .joints
            .iter()
            .map(|j| j.steps_over_velocity_limit)
            .sum::<u64>()
            .to_string()),
    );
}

/// The largest |q̇| / velocity limit over the joints (NaN without limits): above 1 a joint
/// broke its velocity limit, far above it the loop oscillates or diverges.
fn max_velocity_ratio(s: &Summary) -> f64 {
    s.limits
        .joints
        .iter()
        .filter(|j| j.velocity_limit > 0.0)
        .map(|j| j.max_abs_velocity / j.velocity_limit)
        .fold(f64::NAN, f64::max)
}

/// The sweep's printed statistics: overall, and per grid point when there are several.
pub fn sweep_report(runs: &[SweepRun], outcomes: &[Outcome], batch: &Batch) -> String {
    let mut s = String::new();
    let points = runs.iter().map(|r| r.grid_point).max().map_or(0, |m| m + 1);
    if points > 1 {
        for gp in 0..points {
            let idx: Vec<usize> = runs
                .iter()
                .filter(|r| r.grid_point == gp)
                .map(|r| r.index)
                .collect();
            let label = params_text(&runs[idx[0]].params);
            let agg = Aggregate::of(idx.iter().map(|&i| &outcomes[i]));
            let _ = writeln!(s, "  {label:<32} {}", agg.render());
        }
    }
    let agg = Aggregate::of(outcomes);
    let _ = writeln!(s, "  {:<32} {}", "all runs", agg.render());
    sweep_problems(&mut s, outcomes);
    let _ = writeln!(
        s,
        "  {} runs in {:.2} s wall on {} threads: {:.3} runs/s",
        outcomes.len(),
        batch.wall_s,
        batch.threads,
        batch.runs_per_second()
    );
    s
}

/// One line per run that failed or stopped early, saying why.
fn sweep_problems(s: &mut String, outcomes: &[Outcome]) {
    for o in outcomes {
        match &o.result {
            Err(e) => {
                let _ = writeln!(s, "  FAILED {e}");
            }
            Ok(r) => {
                if let Some(e) = &r.summary.stopped_early {
                    let _ = writeln!(s, "  stopped early, {}: {e}", o.label);
                }
            }
        }
    }
}

/// The line a results page opens with: the command that wrote it, the date (UTC), the commit
/// (`+ changes` when the work tree differs from it) and the machine, and the run's time.
pub fn provenance_line(command: &str, wall_s: f64, threads: usize) -> String {
    let git = |args: &[&str]| {
        std::process::Command::new("git")
            .args(args)
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
    };
    let commit = git(&["rev-parse", "--short=10", "HEAD"]).unwrap_or_else(|| "unknown".into());
    let dirty =
        git(&["status", "--porcelain", "--untracked-files=no"]).is_some_and(|s| !s.is_empty());
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_string())
        })
        .unwrap_or_else(|| std::env::consts::ARCH.to_string());
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    format!(
        "Written by `{command}` on {} from commit {commit}{} on {cores} cores ({cpu}): {wall_s:.0} s wall on {threads} threads.",
        utc_date(),
        if dirty { " + changes" } else { "" },
    )
}

/// Today's date (UTC) as YYYY-MM-DD, from the system clock (days to civil date, Hinnant's
/// algorithm).
fn utc_date() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let z = (secs / 86_400) as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}-{m:02}-{d:02}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quartiles_interpolate() {
        assert_eq!(quartiles(&[]), None);
        assert_eq!(quartiles(&[2.0]), Some([2.0, 2.0, 2.0]));
        assert_eq!(quartiles(&[4.0, 1.0, 3.0, 2.0, 5.0]), Some([2.0, 3.0, 4.0]));
        assert_eq!(quartiles(&[1.0, 2.0]), Some([1.25, 1.5, 1.75]));
    }

    #[test]
    fn fit_through_origin_recovers_slope() {
        let x = [1.0, 2.0, 4.0];
        let y = [2.0, 4.0, 8.0];
        let (c, r2) = fit_through_origin(&x, &y).unwrap();
        assert!((c - 2.0).abs() < 1e-12 && (r2 - 1.0).abs() < 1e-12);
        assert!(fit_through_origin(&[], &[]).is_none());
    }
}
