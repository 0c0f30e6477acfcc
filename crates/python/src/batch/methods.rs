//! The Python methods of [`super::BatchSimulation`].

use super::*;

#[pymethods]
impl BatchSimulation {
    #[new]
    #[pyo3(signature = (scenario, num_envs, *, overrides=None, external="torque", velocity_gain=None, frame_skip=None, action_low=None, action_high=None, action_scale=None, action_half_width=None, torque_penalty=0.1, convergence_px=testbed::sim::CONVERGENCE_PX, max_duration=None, image_size=None, num_threads=None, profile=false))]
    #[allow(clippy::too_many_arguments)] // the Python signature
    fn py_new(
        scenario: &str,
        num_envs: usize,
        overrides: Option<&Bound<'_, PyDict>>,
        external: &str,
        velocity_gain: Option<Vec<f64>>,
        frame_skip: Option<u64>,
        action_low: Option<PyReadonlyArray1<'_, f64>>,
        action_high: Option<PyReadonlyArray1<'_, f64>>,
        action_scale: Option<PyReadonlyArray1<'_, f64>>,
        action_half_width: Option<PyReadonlyArray1<'_, f64>>,
        torque_penalty: f64,
        convergence_px: f64,
        max_duration: Option<f64>,
        image_size: Option<(u32, u32)>,
        num_threads: Option<usize>,
        profile: bool,
    ) -> PyResult<Self> {
        if num_envs == 0 {
            return Err(PyValueError::new_err("num_envs: at least 1"));
        }
        let ov: Vec<Override> = overrides::parse(overrides)?;
        let root = testbed::repo_root();
        let mut loaded = overrides::load(scenario, &root, &ov).map_err(to_py_err)?;
        let n = loaded.scenario.robot.initial_q.len();
        let (mode, velocity_gain) = external_drive(Some(external), velocity_gain, n)?;
        prepare_external(&mut loaded, mode)?;
        // The constants of the models (rates, camera, limits): a first compilation.
        let models = Models::build(&loaded).map_err(to_py_err)?;
        let cam = models.rig().camera();
        let camera_size = (cam.width, cam.height);
        let dt = models.rates.dt;
        let frame_skip = match frame_skip {
            Some(0) => return Err(PyValueError::new_err("frame_skip: at least 1")),
            Some(k) => k,
            None => {
                // Python's round (ties to even), as IbuvsEnv.
                let k = (1.0 / (loaded.scenario.sensor.frame_rate_hz * dt)).round_ties_even();
                (k as u64).max(1)
            }
        };
        let image_size = image_size.unwrap_or(camera_size);
        if image_size.0 == 0 || image_size.1 == 0 {
            return Err(PyValueError::new_err(
                "image_size: (width, height) of at least 1 px",
            ));
        }
        // IbuvsEnv's 10 × Kinematics.velocity_limits (the prior's URDF limits).
        let vmax = models
            .prior
            .model
            .velocity_limits()
            .iter()
            .map(|v| 10.0 * v)
            .collect();
        let spec = Spec {
            n,
            nf: models.feature_count(),
            frame_skip,
            dt,
            low: per_joint("action_low", action_low, n, f64::NEG_INFINITY)?,
            high: per_joint("action_high", action_high, n, f64::INFINITY)?,
            scale: per_joint("action_scale", action_scale, n, 1.0)?,
            half_width: per_joint("action_half_width", action_half_width, n, 1.0)?,
            torque_penalty,
            convergence_px,
            max_duration,
            camera_size,
            image_size,
            vmax,
        };
        let envs = (0..num_envs)
            .map(|_| Env {
                loaded: loaded.clone(),
                sim: None,
                command: Arc::new(Mutex::new(vec![0.0; n])),
                renderer: None,
                prof: EnvProfile::default(),
            })
            .collect();
        let pool = match num_threads {
            None => None,
            Some(k) => Some(
                rayon::ThreadPoolBuilder::new()
                    .num_threads(k)
                    .thread_name(|i| format!("ibuvs-batch-{i}"))
                    .build()
                    .map_err(|e| PyRuntimeError::new_err(format!("num_threads: {e}")))?,
            ),
        };
        Ok(Self {
            envs: Mutex::new(envs),
            spec,
            root,
            cli: cli_run(RerunMode::None, None, None),
            mode,
            velocity_gain,
            pool,
            name: models.name.clone(),
            profile,
            calls: 0,
            call_ns: 0.0,
            parallel_ns: 0.0,
        })
    }

    /// Resets environment i with scenario seed `seeds[i]` (`None`: left alone) and writes its
    /// observation and info rows into `out`; returns each environment's `stopped_early`.
    fn reset(
        &mut self,
        py: Python<'_>,
        seeds: Vec<Option<u64>>,
        out: &Bound<'_, PyDict>,
    ) -> PyResult<Vec<Option<String>>> {
        let n = self.num();
        if seeds.len() != n {
            return Err(PyValueError::new_err(format!(
                "reset: {} seeds for {n} environments",
                seeds.len()
            )));
        }
        let todo: Vec<Todo> = seeds
            .iter()
            .map(|s| s.map_or(Todo::Skip, Todo::Reset))
            .collect();
        self.run(py, &todo, None, out)
    }

    /// One step of every environment: environment i is reset with scenario seed
    /// `reset_seeds[i]` where that is ≥ 0 (its action ignored), else stepped with
    /// `actions[i]`; writes every row of `out`; returns each environment's `stopped_early`.
    fn step(
        &mut self,
        py: Python<'_>,
        actions: PyReadonlyArray2<'_, f64>,
        reset_seeds: PyReadonlyArray1<'_, i64>,
        out: &Bound<'_, PyDict>,
    ) -> PyResult<Vec<Option<String>>> {
        let n = self.num();
        let shape = actions.shape();
        if shape != [n, self.spec.n] {
            return Err(PyValueError::new_err(format!(
                "step: actions of shape [{n}, {}], got {shape:?}",
                self.spec.n
            )));
        }
        let seeds = reset_seeds.as_array();
        if seeds.len() != n {
            return Err(PyValueError::new_err(format!(
                "step: {} reset seeds for {n} environments",
                seeds.len()
            )));
        }
        let todo: Vec<Todo> = seeds
            .iter()
            .map(|&s| {
                if s >= 0 {
                    Todo::Reset(s as u64)
                } else {
                    Todo::Step
                }
            })
            .collect();
        let a = actions.as_array();
        let flat: Vec<f64> = a.iter().copied().collect();
        self.run(py, &todo, Some(&flat), out)
    }

    /// The TRUE camera's image of environment `i`'s current state (`Simulation.camera_image`).
    #[pyo3(signature = (i, width=None, height=None, mark_features=false))]
    fn camera_image<'py>(
        &mut self,
        py: Python<'py>,
        i: usize,
        width: Option<u32>,
        height: Option<u32>,
        mark_features: bool,
    ) -> PyResult<Bound<'py, numpy::PyArray3<u8>>> {
        use numpy::PyArrayMethods;
        let image = self.env_mut(i)?.image((width, height), mark_features)?;
        let (w, h) = image.dimensions();
        numpy::PyArray1::from_vec(py, image.into_raw()).reshape([h as usize, w as usize, 3])
    }

    /// The number of environments.
    #[getter]
    fn num_envs(&mut self) -> usize {
        self.num()
    }

    /// Physics steps per batch step.
    #[getter]
    fn frame_skip(&self) -> u64 {
        self.spec.frame_skip
    }

    /// The physics time step (s).
    #[getter]
    fn dt(&self) -> f64 {
        self.spec.dt
    }

    /// The drive's mode ("torque", "gravity_compensated", "joint_velocity", "residual").
    #[getter]
    fn external(&self) -> &'static str {
        self.mode.name()
    }

    /// The image observation's (width, height), px.
    #[getter]
    fn image_size(&self) -> (u32, u32) {
        self.spec.image_size
    }

    /// Each environment's scenario seed (its last reset's).
    #[getter]
    fn seeds(&mut self) -> Vec<u64> {
        self.envs.get_mut().map_or_else(
            |_| Vec::new(),
            |e| e.iter().map(|e| e.loaded.scenario.seed).collect(),
        )
    }

    /// Each environment's simulated time (s); NaN before its first reset.
    #[getter]
    fn times(&mut self) -> Vec<f64> {
        self.envs.get_mut().map_or_else(
            |_| Vec::new(),
            |e| {
                e.iter()
                    .map(|e| e.sim.as_ref().map_or(f64::NAN, |s| s.time()))
                    .collect()
            },
        )
    }

    /// The worker threads stepping the batch (its own pool's, else rayon's global pool's).
    #[getter]
    pub(super) fn num_threads(&self) -> usize {
        self.pool
            .as_ref()
            .map_or_else(rayon::current_num_threads, |p| p.current_num_threads())
    }

    /// Where the time went since construction or `reset_profile()`, made with `profile=True`
    /// (else zeros), in seconds summed over the environments: `stages` (the loop's stages of
    /// every physics step, `testbed bench`'s names; the plant step is "integrate: plant step
    /// (rapier)"), `stepping_s` (the physics steps, stages and loop), `writing_s` (the command
    /// from the action and the observation, reward and info rows), `image_s` (the image
    /// observations), `reset_s` (resets); and the wall time of the calls: `call_s` (inside
    /// `reset`/`step`, argument checks included) and `parallel_s` (their parallel part, the
    /// GIL released); `calls`, `env_steps`, `resets`, `physics_steps`, `num_threads`.
    fn profile<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let envs = self
            .envs
            .get_mut()
            .map_err(|_| PyRuntimeError::new_err("poisoned batch"))?;
        let mut total = EnvProfile::default();
        for e in envs.iter() {
            total.stages.add(&e.prof.stages);
            if let Some(st) = e.sim.as_ref().and_then(|s| s.stage_times()) {
                total.stages.add(&since(&st, &e.prof.offset));
            }
            total.step_ns += e.prof.step_ns;
            total.write_ns += e.prof.write_ns;
            total.image_ns += e.prof.image_ns;
            total.reset_ns += e.prof.reset_ns;
            total.env_steps += e.prof.env_steps;
            total.resets += e.prof.resets;
        }
        let stages = PyDict::new(py);
        for (k, ns) in total.stages.ns.iter().enumerate() {
            stages.set_item(StageTimes::name(k), ns * 1e-9)?;
        }
        let d = PyDict::new(py);
        d.set_item("stages", stages)?;
        d.set_item("physics_steps", total.stages.steps)?;
        d.set_item("stepping_s", total.step_ns * 1e-9)?;
        d.set_item("writing_s", total.write_ns * 1e-9)?;
        d.set_item("image_s", total.image_ns * 1e-9)?;
        d.set_item("reset_s", total.reset_ns * 1e-9)?;
        d.set_item("env_steps", total.env_steps)?;
        d.set_item("resets", total.resets)?;
        d.set_item("calls", self.calls)?;
        d.set_item("call_s", self.call_ns * 1e-9)?;
        d.set_item("parallel_s", self.parallel_ns * 1e-9)?;
        d.set_item("num_threads", self.num_threads())?;
        Ok(d)
    }

    /// Starts `profile()` again from zero (the stage times of the runs so far dropped).
    fn reset_profile(&mut self) -> PyResult<()> {
        self.calls = 0;
        self.call_ns = 0.0;
        self.parallel_ns = 0.0;
        let envs = self
            .envs
            .get_mut()
            .map_err(|_| PyRuntimeError::new_err("poisoned batch"))?;
        for e in envs.iter_mut() {
            e.prof = EnvProfile::default();
            if let Some(st) = e.sim.as_ref().and_then(|s| s.stage_times()) {
                e.prof.offset = st;
            }
        }
        Ok(())
    }

    fn __len__(&mut self) -> usize {
        self.num()
    }

    fn __repr__(&mut self) -> String {
        format!(
            "BatchSimulation({} × {}, external={}, frame_skip={})",
            self.num(),
            self.name,
            self.mode.name(),
            self.spec.frame_skip
        )
    }
}
