//! `testbed sweep`'s specification from Python: parsed by [`SweepSpec::from_args`], prepared by
//! [`SweepSpec::prepare`], each run run by [`testbed::study::run_one`] (the worker pool's own
//! per-run code) and written as its CSV line by [`testbed::study::sweep_csv_row`]. A plan is
//! picklable (it pickles its arguments and prepares again where it is unpickled), so a Ray task
//! can carry it; the rows are those of `testbed sweep` by construction.

use std::time::Duration;

use pyo3::prelude::*;
use testbed::study::{Job, ParallelOptions, ParamKey, SweepRun, SweepSpec};

use crate::{IbuvsError, to_py_err};

/// The arguments of a plan, as given (what pickling keeps).
#[derive(Clone, Debug)]
struct Args {
    scenario: String,
    params: Vec<String>,
    monte_carlo: Option<usize>,
    camera_sigma_m: Option<f64>,
    camera_sigma_rad: Option<f64>,
    noise_px: Option<f64>,
    prior_scale: Option<f64>,
    duration: Option<f64>,
    run_timeout: Option<f64>,
}

/// A prepared sweep: its runs, their jobs, the options every run gets.
#[pyclass(frozen, module = "ibuvs._ibuvs")]
pub struct SweepPlan {
    args: Args,
    name: String,
    spec: SweepSpec,
    runs: Vec<SweepRun>,
    jobs: Vec<Job>,
    options: ParallelOptions,
}

impl SweepPlan {
    fn prepare(args: Args) -> anyhow::Result<Self> {
        let root = testbed::repo_root();
        let path = vs_scenario::resolve(&args.scenario, &root)?;
        let base = vs_scenario::load(&path, &root)?;
        let spec = SweepSpec::from_args(
            &args.params,
            args.monte_carlo,
            args.camera_sigma_m,
            args.camera_sigma_rad,
            args.noise_px,
            args.prior_scale,
        )?;
        if let Some(d) = args.duration
            && !(d.is_finite() && d > 0.0)
        {
            anyhow::bail!("duration: must be a positive number of seconds, got {d}");
        }
        let (runs, jobs) = spec.prepare(&base)?;
        // testbed sweep's --run-timeout: 0 for none, default 60 s + 10 × the duration.
        let duration = args.duration.unwrap_or(base.scenario.duration);
        let run_timeout = match args.run_timeout {
            Some(t) if !(t.is_finite() && t >= 0.0) => {
                anyhow::bail!("run_timeout: must be a non-negative number of seconds, got {t}")
            }
            Some(0.0) => None,
            Some(t) => Some(Duration::from_secs_f64(t)),
            None => Some(Duration::from_secs_f64(60.0 + 10.0 * duration)),
        };
        let options = ParallelOptions {
            threads: Some(1),
            duration: args.duration,
            threshold_px: testbed::run::CONVERGENCE_PX,
            progress: false,
            run_timeout,
            ..ParallelOptions::default()
        };
        let name = path
            .file_stem()
            .map_or("scenario".into(), |s| s.to_string_lossy().into_owned());
        Ok(Self {
            args,
            name,
            spec,
            runs,
            jobs,
            options,
        })
    }
}

#[pymethods]
impl SweepPlan {
    /// The sweep `testbed sweep --scenario SCENARIO --param P ... --monte-carlo N
    /// --camera-sigma-m S --camera-sigma-rad R --noise-px P --prior-scale F --duration D
    /// --run-timeout T` would run.
    #[new]
    #[pyo3(signature = (scenario, params=Vec::new(), monte_carlo=None, camera_sigma_m=None, camera_sigma_rad=None, noise_px=None, prior_scale=None, duration=None, run_timeout=None))]
    #[allow(clippy::too_many_arguments)] // the Python signature, one per CLI flag
    fn py_new(
        scenario: String,
        params: Vec<String>,
        monte_carlo: Option<usize>,
        camera_sigma_m: Option<f64>,
        camera_sigma_rad: Option<f64>,
        noise_px: Option<f64>,
        prior_scale: Option<f64>,
        duration: Option<f64>,
        run_timeout: Option<f64>,
    ) -> PyResult<Self> {
        Self::prepare(Args {
            scenario,
            params,
            monte_carlo,
            camera_sigma_m,
            camera_sigma_rad,
            noise_px,
            prior_scale,
            duration,
            run_timeout,
        })
        .map_err(to_py_err)
    }

    /// The arguments to make this plan again (pickling).
    #[allow(clippy::type_complexity)]
    fn __getnewargs__(
        &self,
    ) -> (
        String,
        Vec<String>,
        Option<usize>,
        Option<f64>,
        Option<f64>,
        Option<f64>,
        Option<f64>,
        Option<f64>,
        Option<f64>,
    ) {
        let a = &self.args;
        (
            a.scenario.clone(),
            a.params.clone(),
            a.monte_carlo,
            a.camera_sigma_m,
            a.camera_sigma_rad,
            a.noise_px,
            a.prior_scale,
            a.duration,
            a.run_timeout,
        )
    }

    /// Number of runs.
    fn __len__(&self) -> usize {
        self.runs.len()
    }

    /// The scenario's name (file stem): the CSV's default name is `out/sweep_NAME.csv`.
    #[getter]
    fn name(&self) -> String {
        self.name.clone()
    }

    /// The CSV's header line (with its newline).
    #[getter]
    fn header(&self) -> String {
        testbed::study::sweep_csv_header(&self.spec)
    }

    /// Each run's label ("run 3 (k_y=14)").
    #[getter]
    fn labels(&self) -> Vec<String> {
        self.jobs.iter().map(|j| j.label.clone()).collect()
    }

    /// Each run's scenario seed.
    #[getter]
    fn seeds(&self) -> Vec<u64> {
        self.runs.iter().map(|r| r.seed).collect()
    }

    /// Runs run `index` on this thread as `testbed sweep`'s pool runs each (Rerun off, the
    /// finiteness guard, the run timeout) and returns its CSV line (with its newline). The GIL
    /// is released while it runs.
    fn run(&self, py: Python<'_>, index: usize) -> PyResult<String> {
        let (Some(job), Some(run)) = (self.jobs.get(index), self.runs.get(index)) else {
            return Err(IbuvsError::new_err(format!(
                "run {index}: the sweep has {} runs",
                self.runs.len()
            )));
        };
        let job = job.clone();
        let options = self.options.clone();
        let outcome = py.detach(move || testbed::study::run_one(job, &options));
        Ok(testbed::study::sweep_csv_row(&self.spec, run, &outcome))
    }
}

/// The sweep keys (`testbed sweep --param KEY=...`, also accepted as Simulation overrides).
#[pyfunction]
pub fn param_keys() -> Vec<&'static str> {
    ParamKey::ALL.iter().map(|(_, n)| *n).collect()
}
