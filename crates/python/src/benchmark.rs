//! The benchmark from Python (issue 21): a suite's tasks ([`Benchmark`]), scored with a Rust
//! controller file in parallel (the CLI's runner, the GIL released) or with a Python controller
//! one task at a time, by the same scoring code ([`testbed::benchmark::score`]), so that the
//! per-task figures of a controller are the same whichever side runs it.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use pyo3::prelude::*;
use testbed::benchmark::{Contender, Scored, Suite, SuiteReport, SuiteRunOptions, Task};

use crate::controller::{Kinematics, PyController, RustController};
use crate::{to_py_err, to_python};

/// A benchmark suite's tasks (`benchmarks/NAME.toml`), drawn once.
#[pyclass(module = "ibuvs._ibuvs")]
pub struct Benchmark {
    suite: Suite,
    tasks: Vec<Task>,
}

impl Benchmark {
    fn task(&self, i: usize) -> PyResult<&Task> {
        self.tasks.get(i).ok_or_else(|| {
            pyo3::exceptions::PyIndexError::new_err(format!(
                "task {i}: the benchmark has {} tasks",
                self.tasks.len()
            ))
        })
    }

    fn contender(&self, controller: Option<&str>) -> PyResult<Contender> {
        let name = controller.unwrap_or(&self.suite.file.suite.default_controller);
        Contender::load(name, &self.suite.root).map_err(to_py_err)
    }
}

#[pymethods]
impl Benchmark {
    /// The tasks of suite `suite` (a name under `benchmarks/` or a path), the first `tasks`
    /// only when given.
    #[new]
    #[pyo3(signature = (suite, tasks=None))]
    fn py_new(suite: &str, tasks: Option<usize>) -> PyResult<Self> {
        let suite = Suite::load(suite, &testbed::repo_root()).map_err(to_py_err)?;
        let tasks = suite.tasks(tasks).map_err(to_py_err)?;
        Ok(Self { suite, tasks })
    }

    fn __len__(&self) -> usize {
        self.tasks.len()
    }

    /// The suite's name.
    #[getter]
    fn name(&self) -> String {
        self.suite.name().to_owned()
    }

    /// The suite's version.
    #[getter]
    fn version(&self) -> u32 {
        self.suite.file.suite.version
    }

    /// The suite's default controller file.
    #[getter]
    fn default_controller(&self) -> String {
        self.suite.file.suite.default_controller.clone()
    }

    /// The shipped controller files (`benchmarks/controllers/`), by name.
    #[staticmethod]
    fn shipped_controllers() -> Vec<String> {
        Contender::shipped(&testbed::repo_root())
    }

    /// What task `i` drew (a dict: set-up, calibration level, noise, latency, ...).
    fn factors<'py>(&self, py: Python<'py>, i: usize) -> PyResult<Bound<'py, PyAny>> {
        to_python(py, &self.task(i)?.factors)
    }

    /// Task `i` as a scenario file's text: as drawn (its base scenario's controller), or with
    /// controller file `controller` applied as [`Benchmark::run`] applies it.
    #[pyo3(signature = (i, controller=None))]
    fn scenario_text(&self, i: usize, controller: Option<&str>) -> PyResult<String> {
        let task = self.task(i)?;
        match controller {
            None => task.scenario_text(&self.suite),
            Some(_) => self.contender(controller)?.task_text(&self.suite, task),
        }
        .map_err(to_py_err)
    }

    /// Writes every task as a scenario file under `directory`; their paths.
    fn export(&self, directory: &str) -> PyResult<Vec<String>> {
        let paths = self
            .suite
            .export(&self.tasks, std::path::Path::new(directory))
            .map_err(to_py_err)?;
        Ok(paths.iter().map(|p| p.display().to_string()).collect())
    }

    /// The Rust controller of controller file `controller` (default: the suite's) built for
    /// task `i`, from that task's prior: what [`Benchmark::run`] runs on it.
    #[pyo3(signature = (i, controller=None))]
    fn rust_controller(&self, i: usize, controller: Option<&str>) -> PyResult<RustController> {
        let loaded = self
            .contender(controller)?
            .apply(&self.task(i)?.scenario)
            .map_err(to_py_err)?;
        let models = testbed::Models::build(&loaded).map_err(to_py_err)?;
        Ok(RustController::from_controller(models.controller()))
    }

    /// Scores controller file `controller` (default: the suite's) on every task (or the tasks
    /// `indices`) in Rust, in parallel on `threads` threads (default: the cores), the GIL
    /// released: one row (a dict of the task, the controller, the drawn factors and the
    /// metrics) per task.
    #[pyo3(signature = (controller=None, threads=None, indices=None))]
    fn run<'py>(
        &self,
        py: Python<'py>,
        controller: Option<&str>,
        threads: Option<usize>,
        indices: Option<Vec<usize>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let contender = self.contender(controller)?;
        let picked: Vec<Task>;
        let tasks = match indices {
            None => &self.tasks[..],
            Some(ix) => {
                picked = ix
                    .iter()
                    .map(|&i| self.task(i).cloned())
                    .collect::<PyResult<_>>()?;
                &picked[..]
            }
        };
        let opts = SuiteRunOptions {
            threads,
            ..SuiteRunOptions::default()
        };
        let (rows, _) = py
            .detach(|| testbed::benchmark::run_suite(&self.suite, tasks, &contender, &opts))
            .map_err(to_py_err)?;
        to_python(py, &rows)
    }

    /// Scores a Python controller on task `i`: `controller` is an object with
    /// `update(inp) -> tau` (its `reset()` is called first when it has one) or a callable
    /// taking the task's :class:`Kinematics` and returning one (a fresh controller per task).
    /// Named `name` in the row (default: its `name` attribute or class name).
    #[pyo3(signature = (i, controller, name=None))]
    fn score<'py>(
        &self,
        py: Python<'py>,
        i: usize,
        controller: &Bound<'py, PyAny>,
        name: Option<String>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let task = self.task(i)?;
        let models = testbed::Models::build(&task.scenario).map_err(to_py_err)?;
        let is_class = controller.is_instance_of::<pyo3::types::PyType>();
        let obj = if !is_class && controller.hasattr("update")? {
            if controller.hasattr("reset")? {
                controller.call_method0("reset")?;
            }
            controller.clone()
        } else if controller.is_callable() {
            let kin = Py::new(py, Kinematics::new(models.prior.clone()))?;
            controller.call1((kin,))?
        } else {
            return Err(pyo3::exceptions::PyTypeError::new_err(
                "controller: expected an object with update(inp) -> tau or a callable taking the Kinematics and returning one",
            ));
        };
        let wrapped = PyController::new(&obj)?;
        let label = name.unwrap_or_else(|| wrapped.name().to_owned());
        let stop = Arc::new(AtomicBool::new(false));
        let header = &self.suite.file.suite;
        let metrics = testbed::benchmark::score(models, Box::new(wrapped), header, None, stop)
            .unwrap_or_else(|e| testbed::benchmark::setup_failure(&e));
        let row = Scored {
            task: task.index,
            controller: label,
            factors: task.factors.clone(),
            rejections: task.rejections,
            metrics,
        };
        to_python(py, &row)
    }

    /// The report of `rows` (from [`Benchmark::run`] or [`Benchmark::score`]) under the name
    /// `controller`: the success rate with its Wilson interval, the medians with their
    /// bootstrap intervals, per suite and per drawn factor (the CLI's JSON report).
    fn report<'py>(
        &self,
        py: Python<'py>,
        controller: &str,
        rows: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let text: String = py
            .import("json")?
            .call_method1("dumps", (rows,))?
            .extract()?;
        let rows: Vec<Scored> = serde_json::from_str(&text).map_err(|e| {
            pyo3::exceptions::PyValueError::new_err(format!("rows: not benchmark rows: {e}"))
        })?;
        let s = &self.suite.file.suite;
        let report = SuiteReport::of(
            (self.suite.name(), s.version),
            controller,
            &rows,
            (0.0, 1),
            s.seed,
        );
        to_python(py, &report)
    }

    fn __repr__(&self) -> String {
        format!(
            "Benchmark(suite={:?}, version={}, tasks={})",
            self.suite.name(),
            self.suite.file.suite.version,
            self.tasks.len()
        )
    }
}
