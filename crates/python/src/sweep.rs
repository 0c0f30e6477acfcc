//! `testbed sweep` from Python: the flags set up by [`SweepRequest::prepare`], the CLI's own
//! set-up; each run run by [`testbed::study::run_one`] (the worker pool's per-run code) and
//! written as its CSV line by [`testbed::study::sweep_csv_row`]. A plan is picklable (it pickles
//! its arguments and prepares again where it is unpickled), so a Ray task can carry it; the rows
//! are those of `testbed sweep` by construction.

use pyo3::prelude::*;
use testbed::study::{ParamKey, PreparedSweep, SweepRequest};

use crate::{IbuvsError, to_py_err};

/// A prepared sweep: its runs, their jobs, the options every run gets.
#[pyclass(frozen, module = "ibuvs._ibuvs")]
pub struct SweepPlan {
    /// The arguments as given (what pickling keeps).
    args: SweepRequest,
    plan: PreparedSweep,
}

impl SweepPlan {
    fn prepare(args: SweepRequest) -> anyhow::Result<Self> {
        let mut plan = args.prepare(&testbed::repo_root())?;
        // One run per call: the caller (a Ray task, a loop) is the parallelism.
        plan.options.threads = Some(1);
        Ok(Self { args, plan })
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
        Self::prepare(SweepRequest {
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
        self.plan.runs.len()
    }

    /// The scenario's name (file stem): the CSV's default name is `out/sweep_NAME.csv`.
    #[getter]
    fn name(&self) -> String {
        self.plan.name.clone()
    }

    /// The CSV's header line (with its newline).
    #[getter]
    fn header(&self) -> String {
        testbed::study::sweep_csv_header(&self.plan.spec)
    }

    /// Each run's label ("run 3 (k_y=14)").
    #[getter]
    fn labels(&self) -> Vec<String> {
        self.plan.jobs.iter().map(|j| j.label.clone()).collect()
    }

    /// Each run's scenario seed.
    #[getter]
    fn seeds(&self) -> Vec<u64> {
        self.plan.runs.iter().map(|r| r.seed).collect()
    }

    /// Runs run `index` on this thread as `testbed sweep`'s pool runs each (Rerun off, the
    /// finiteness guard, the run timeout) and returns its CSV line (with its newline). The GIL
    /// is released while it runs.
    fn run(&self, py: Python<'_>, index: usize) -> PyResult<String> {
        let (Some(job), Some(run)) = (self.plan.jobs.get(index), self.plan.runs.get(index)) else {
            return Err(IbuvsError::new_err(format!(
                "run {index}: the sweep has {} runs",
                self.plan.runs.len()
            )));
        };
        let job = job.clone();
        let options = self.plan.options.clone();
        let outcome = py.detach(move || testbed::study::run_one(job, &options));
        Ok(testbed::study::sweep_csv_row(
            &self.plan.spec,
            run,
            &outcome,
        ))
    }
}

/// The sweep keys (`testbed sweep --param KEY=...`, also accepted as Simulation overrides).
#[pyfunction]
pub fn param_keys() -> Vec<&'static str> {
    ParamKey::ALL.iter().map(|(_, n)| *n).collect()
}
