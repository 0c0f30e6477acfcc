//! A sweep set up from `testbed sweep`'s flags: the scenario loaded, the specification parsed
//! ([`SweepSpec::from_args`]) and prepared into runs and jobs ([`SweepSpec::prepare`]), the
//! per-run timeout and the worker pool's options. The CLI and the Python package's `SweepPlan`
//! both set their sweeps up through [`SweepRequest::prepare`], so their runs are the same.

use std::path::Path;
use std::time::Duration;

use anyhow::{Result, bail};

use super::pool::{Job, ParallelOptions};
use super::sweep::{SweepRun, SweepSpec};

/// `testbed sweep`'s flags as given (what the Python `SweepPlan` pickles).
#[derive(Clone, Debug, Default)]
pub struct SweepRequest {
    /// `--scenario`: a name (scenarios/NAME.toml) or a path.
    pub scenario: String,
    /// Each `--param KEY=V1,V2,...`.
    pub params: Vec<String>,
    /// `--monte-carlo N`.
    pub monte_carlo: Option<usize>,
    /// `--camera-sigma-m` (m).
    pub camera_sigma_m: Option<f64>,
    /// `--camera-sigma-rad` (rad).
    pub camera_sigma_rad: Option<f64>,
    /// `--noise-px` (px).
    pub noise_px: Option<f64>,
    /// `--prior-scale`.
    pub prior_scale: Option<f64>,
    /// `--duration` (s): overrides the scenario's.
    pub duration: Option<f64>,
    /// `--run-timeout` (s): 0 for none, default [`run_timeout`]'s.
    pub run_timeout: Option<f64>,
}

/// A sweep ready to run.
#[derive(Clone, Debug)]
pub struct PreparedSweep {
    /// The scenario's file stem (the CSV's default name is `out/sweep_NAME.csv`).
    pub name: String,
    /// The specification.
    pub spec: SweepSpec,
    /// Its runs, in order.
    pub runs: Vec<SweepRun>,
    /// Their jobs, in the same order.
    pub jobs: Vec<Job>,
    /// Simulated duration of each run (s).
    pub duration: f64,
    /// The pool's options for every run: the duration, the convergence threshold, the run
    /// timeout; threads, progress and the stop flag at their defaults for the caller to set.
    pub options: ParallelOptions,
}

impl SweepRequest {
    /// Loads the scenario (name or path, under `root`), parses and prepares the sweep; every
    /// modified scenario is checked and a bad flag is refused before any run.
    pub fn prepare(&self, root: &Path) -> Result<PreparedSweep> {
        if let Some(d) = self.duration
            && !(d.is_finite() && d > 0.0)
        {
            bail!("--duration: must be a positive number of seconds, got {d}");
        }
        let path = vs_scenario::resolve(&self.scenario, root)?;
        let base = vs_scenario::load(&path, root)?;
        let spec = SweepSpec::from_args(
            &self.params,
            self.monte_carlo,
            self.camera_sigma_m,
            self.camera_sigma_rad,
            self.noise_px,
            self.prior_scale,
        )?;
        let (runs, jobs) = spec.prepare(&base)?;
        let duration = self.duration.unwrap_or(base.scenario.duration);
        let options = ParallelOptions {
            duration: self.duration,
            threshold_px: crate::run::CONVERGENCE_PX,
            run_timeout: run_timeout(self.run_timeout, duration)?,
            ..ParallelOptions::default()
        };
        let name = path
            .file_stem()
            .map_or("scenario".into(), |s| s.to_string_lossy().into_owned());
        Ok(PreparedSweep {
            name,
            spec,
            runs,
            jobs,
            duration,
            options,
        })
    }
}

/// The per-run wall-clock limit of the studies' `--run-timeout`: `given` seconds (0 = none),
/// else 60 s + 10 × the simulated `duration`.
pub fn run_timeout(given: Option<f64>, duration: f64) -> Result<Option<Duration>> {
    match given {
        Some(t) if !(t.is_finite() && t >= 0.0) => {
            bail!("--run-timeout: must be a non-negative number of seconds, got {t}")
        }
        Some(0.0) => Ok(None),
        Some(t) => Ok(Some(Duration::from_secs_f64(t))),
        None => Ok(Some(Duration::from_secs_f64(60.0 + 10.0 * duration))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_run_timeout_defaults_to_the_duration_and_refuses_negatives() {
        assert_eq!(
            run_timeout(None, 10.0).unwrap(),
            Some(Duration::from_secs(160))
        );
        assert_eq!(run_timeout(Some(0.0), 10.0).unwrap(), None);
        assert_eq!(
            run_timeout(Some(2.5), 10.0).unwrap(),
            Some(Duration::from_secs_f64(2.5))
        );
        assert!(run_timeout(Some(-1.0), 10.0).is_err());
    }

    #[test]
    fn a_request_prepares_the_sweep_of_its_flags() {
        let root = crate::repo_root();
        let request = SweepRequest {
            scenario: "eth_cam2".into(),
            params: vec!["k_y=10,20".into()],
            monte_carlo: Some(2),
            duration: Some(1.0),
            ..SweepRequest::default()
        };
        let plan = request.prepare(&root).unwrap();
        assert_eq!(plan.name, "eth_cam2");
        assert_eq!((plan.runs.len(), plan.jobs.len()), (4, 4));
        assert_eq!(plan.duration, 1.0);
        assert_eq!(plan.options.duration, Some(1.0));
        assert_eq!(plan.options.run_timeout, Some(Duration::from_secs(70)));
        let bad = SweepRequest {
            duration: Some(-1.0),
            ..request
        };
        assert!(
            bad.prepare(&root)
                .unwrap_err()
                .to_string()
                .contains("--duration")
        );
    }
}
