//! Sweeps: a grid over scenario parameters ([`ParamKey`], [`GridParam`]) times a Monte Carlo
//! over the true camera pose ([`MonteCarlo`], [`Perturbation`]), prepared as jobs
//! ([`SweepSpec::prepare`]), and the statistics of their outcomes ([`Aggregate`]).

use anyhow::{Context, Result, anyhow, bail};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use vs_scenario::{LoadedScenario, MountingKind, Transform3x4};

use super::pool::{Job, Outcome, check};
use super::report::{params_text, quartiles};

/// A scenario parameter a sweep can set.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ParamKey {
    /// λ of a constant gain (IBUVS) or of a baseline (`controller.scheme.gain.lambda` / `.lambda`).
    Lambda,
    /// K_y (`controller.scheme.k_y`).
    KY,
    /// Factor on every K_s entry (`controller.scheme.k_s`).
    KsScale,
    /// α1 (`controller.scheme.alpha1`).
    Alpha1,
    /// Pixel noise σ (`sensor.noise_sigma_px`).
    NoisePx,
    /// Frame latency (`sensor.latency_frames`), an integer.
    LatencyFrames,
    /// Frame drop probability (`sensor.drop_probability`).
    DropProbability,
    /// Ψ_k⁻¹ (`controller.scheme.psi_k_inv`).
    PsiKInv,
    /// Ψ_z⁻¹ (`controller.scheme.psi_z_inv`).
    PsiZInv,
    /// Ψ_d⁻¹ (`controller.scheme.psi_d_inv`).
    PsiDInv,
    /// Pixels per controller image unit (`controller.scheme.image_scale`).
    ImageScale,
    /// θ̂_d(0) scale (`controller.prior.dynamics_scale`).
    DynamicsScale,
    /// The image unit (px per controller unit) with the unit-carrying gains converted so that
    /// the α1 = 1 law (IBUVS-A) is the same law: `image_scale` = v, K_y × (v / s)², the Q̂⁺
    /// damping (`sigma_threshold`, `mu_max`) × s / v, s = the scenario's unit (the prior's
    /// nominal focal length for `"prior"`). For α1 < 1 the fractional term still changes, by
    /// (v / |Δy|)^(1 − α1): the F/A map's unit axis. Applied after every other grid key, so
    /// `k_y` is the gain in the scenario's own unit.
    ImageUnitPx,
    /// rapier substeps (`plant.substeps`), an integer.
    Substeps,
}

impl ParamKey {
    /// Every key with its command-line name.
    pub const ALL: [(Self, &'static str); 14] = [
        (Self::Lambda, "lambda"),
        (Self::KY, "k_y"),
        (Self::KsScale, "k_s_scale"),
        (Self::Alpha1, "alpha1"),
        (Self::NoisePx, "noise_px"),
        (Self::LatencyFrames, "latency_frames"),
        (Self::DropProbability, "drop_probability"),
        (Self::PsiKInv, "psi_k_inv"),
        (Self::PsiZInv, "psi_z_inv"),
        (Self::PsiDInv, "psi_d_inv"),
        (Self::ImageScale, "image_scale"),
        (Self::DynamicsScale, "dynamics_scale"),
        (Self::ImageUnitPx, "image_unit_px"),
        (Self::Substeps, "substeps"),
    ];

    /// The command-line name.
    pub fn name(self) -> &'static str {
        Self::ALL
            .iter()
            .find(|(k, _)| *k == self)
            .map_or("?", |(_, n)| n)
    }

    /// The key of a command-line name.
    pub fn parse(s: &str) -> Result<Self> {
        Self::ALL
            .iter()
            .find(|(_, n)| *n == s)
            .map(|(k, _)| *k)
            .ok_or_else(|| {
                anyhow!(
                    "unknown sweep parameter `{s}` (known: {})",
                    Self::ALL
                        .iter()
                        .map(|(_, n)| *n)
                        .collect::<Vec<_>>()
                        .join(", ")
                )
            })
    }

    fn integer(self) -> bool {
        matches!(self, Self::LatencyFrames | Self::Substeps)
    }

    /// Sets the parameter in a scenario; errors say which field does not take it.
    pub fn apply(self, s: &mut vs_scenario::Scenario, v: f64, file: &str) -> Result<()> {
        let name = self.name();
        if self.integer() && !(v.is_finite() && v >= 0.0 && v.fract() == 0.0) {
            bail!("sweep parameter `{name}`: must be a non-negative integer, got {v}");
        }
        let prior_f = crate::controllers::prior_focal_px(&s.controller.prior);
        let scheme = &mut s.controller.scheme;
        // Data operations on the scheme's keys: a scheme that has no such key has no such
        // parameter (the scheme's parser checks the result when the world is built).
        let kind = scheme.kind.clone();
        let params = &mut scheme.params;
        let missing = |key: &str| {
            anyhow!(
                "sweep parameter `{name}`: {file}: field `controller.scheme.{key}`: the scheme kind \"{kind}\" has no such key (IBUVS only)"
            )
        };
        match self {
            Self::Lambda => {
                if let Some(gain) = params.get_mut("gain").and_then(|g| g.as_table_mut()) {
                    if gain.get("kind").and_then(|k| k.as_str()) != Some("constant") {
                        bail!(
                            "sweep parameter `lambda`: {file}: field `controller.scheme.gain` is adaptive (66); lambda sets a constant gain"
                        );
                    }
                    set(gain, "lambda", v).map_err(|_| missing("gain.lambda"))?
                } else {
                    set(params, "lambda", v).map_err(|_| missing("lambda"))?
                }
            }
            Self::KY | Self::Alpha1 | Self::PsiKInv | Self::PsiZInv | Self::PsiDInv => {
                set(params, name, v).map_err(|_| missing(name))?
            }
            Self::ImageScale => set(params, "image_scale", v).map_err(|_| missing(name))?,
            Self::KsScale => {
                let ks = params
                    .get_mut("k_s")
                    .and_then(|k| k.as_array_mut())
                    .ok_or_else(|| missing("k_s"))?;
                for k in ks {
                    *k = toml::Value::Float(number(k).ok_or_else(|| missing("k_s"))? * v);
                }
            }
            Self::NoisePx => s.sensor.noise_sigma_px = v,
            Self::LatencyFrames => s.sensor.latency_frames = v as usize,
            Self::DropProbability => s.sensor.drop_probability = v,
            Self::DynamicsScale => s.controller.prior.dynamics_scale = v,
            Self::ImageUnitPx => {
                if !(v.is_finite() && v > 0.0) {
                    bail!("sweep parameter `{name}`: must be a positive number of pixels, got {v}");
                }
                let old = match params.get("image_scale") {
                    Some(toml::Value::String(p)) if p == "prior" => prior_f,
                    Some(x) => number(x).ok_or_else(|| missing("image_scale"))?,
                    None => return Err(missing("image_scale")),
                };
                let r = v / old;
                let get = |p: &toml::Table, key: &str| {
                    p.get(key).and_then(number).ok_or_else(|| missing(key))
                };
                let (k_y, sigma, mu) = (
                    get(&*params, "k_y")?,
                    get(&*params, "sigma_threshold")?,
                    get(&*params, "mu_max")?,
                );
                set(params, "image_scale", v).map_err(|_| missing("image_scale"))?;
                set(params, "k_y", k_y * r * r).map_err(|_| missing("k_y"))?;
                set(params, "sigma_threshold", sigma / r)
                    .map_err(|_| missing("sigma_threshold"))?;
                set(params, "mu_max", mu / r).map_err(|_| missing("mu_max"))?;
            }
            Self::Substeps => s.plant.substeps = v as usize,
        }
        Ok(())
    }
}

/// A number of the scheme's data (TOML integer or float).
pub(crate) fn number(v: &toml::Value) -> Option<f64> {
    v.as_float().or_else(|| v.as_integer().map(|i| i as f64))
}

/// Sets an existing key of the scheme's data to a number; `Err` when it has no such key.
pub(crate) fn set(params: &mut toml::Table, key: &str, v: f64) -> Result<(), ()> {
    match params.get_mut(key) {
        Some(x) => {
            *x = toml::Value::Float(v);
            Ok(())
        }
        None => Err(()),
    }
}

/// One `--param KEY=V1,V2,...`.
#[derive(Clone, Debug, PartialEq)]
pub struct GridParam {
    /// The key.
    pub key: ParamKey,
    /// Its values.
    pub values: Vec<f64>,
}

impl GridParam {
    /// Parses `KEY=V1,V2,...`.
    pub fn parse(s: &str) -> Result<Self> {
        let (k, vs) = s
            .split_once('=')
            .ok_or_else(|| anyhow!("--param `{s}`: expected KEY=V1,V2,..."))?;
        let key = ParamKey::parse(k.trim()).with_context(|| format!("--param `{s}`"))?;
        let mut values = Vec::new();
        for v in vs.split(',') {
            let v = v.trim();
            let x: f64 = v
                .parse()
                .map_err(|_| anyhow!("--param `{s}`: `{v}` is not a number"))?;
            if !x.is_finite() {
                bail!("--param `{s}`: `{v}` is not a finite number");
            }
            values.push(x);
        }
        if values.is_empty() {
            bail!("--param `{s}`: no values");
        }
        Ok(Self { key, values })
    }
}

/// Monte Carlo over the true camera pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MonteCarlo {
    /// Runs per grid point.
    pub runs: usize,
    /// σ of each translation component of the camera position (m), in the mount frame (base
    /// frame eye-to-hand, tool frame eye-in-hand).
    pub camera_sigma_m: f64,
    /// σ of each component of a rotation vector about the camera's own axes (rad).
    pub camera_sigma_rad: f64,
}

/// A sweep: grid × Monte Carlo over one scenario.
#[derive(Clone, Debug, Default)]
pub struct SweepSpec {
    /// Grid parameters (Cartesian product).
    pub grid: Vec<GridParam>,
    /// Monte Carlo, if any.
    pub monte_carlo: Option<MonteCarlo>,
    /// Pixel noise σ for every run (px), overriding the scenario's.
    pub noise_px: Option<f64>,
    /// θ̂_d(0) = prior_scale × θ_d for every run, overriding `controller.prior.dynamics_scale`.
    pub prior_scale: Option<f64>,
}

/// The camera perturbation drawn for one Monte Carlo run.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Perturbation {
    /// Translation of the camera in the mount frame (m).
    pub translation_m: [f64; 3],
    /// Rotation vector about the camera's axes (rad).
    pub rotation_rad: [f64; 3],
}

/// One run of a sweep: where it sits in the grid, its seed and perturbation.
#[derive(Clone, Debug)]
pub struct SweepRun {
    /// Index in the sweep.
    pub index: usize,
    /// Index of its grid point.
    pub grid_point: usize,
    /// Index within the Monte Carlo (0 without one).
    pub mc_index: usize,
    /// Its scenario seed (scenario seed + Monte Carlo index).
    pub seed: u64,
    /// Grid values.
    pub params: Vec<(ParamKey, f64)>,
    /// Camera perturbation, if Monte Carlo.
    pub perturbation: Option<Perturbation>,
}

/// Stream of the Monte Carlo draws (the sensor uses stream 0 of the same seed).
const MC_STREAM: u64 = 0x1b0f5;

/// The isometry of a 3×4 `[R | t]` transform; errors name `field` when R is not a rotation.
fn isometry_of(t: &Transform3x4, field: &str) -> Result<Isometry3<f64>> {
    // The testbed's one 3×4 → isometry conversion (its re-orthonormalisation notes unused here).
    crate::setup::isometry(t, field, &mut Vec::new())
}

/// The 3×4 `[R | t]` transform of an isometry.
fn transform_of(iso: &Isometry3<f64>) -> Transform3x4 {
    let m = iso.to_homogeneous();
    std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]))
}

/// Draws run `seed`'s camera perturbation.
pub fn draw_perturbation(mc: &MonteCarlo, seed: u64) -> Result<Perturbation> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(MC_STREAM);
    let nt = Normal::new(0.0, mc.camera_sigma_m)
        .map_err(|e| anyhow!("--camera-sigma-m {}: {e}", mc.camera_sigma_m))?;
    let nr = Normal::new(0.0, mc.camera_sigma_rad)
        .map_err(|e| anyhow!("--camera-sigma-rad {}: {e}", mc.camera_sigma_rad))?;
    Ok(Perturbation {
        translation_m: std::array::from_fn(|_| nt.sample(&mut rng)),
        rotation_rad: std::array::from_fn(|_| nr.sample(&mut rng)),
    })
}

/// Moves the TRUE camera of a scenario (mounting.camera_from_base or camera_from_tool): the
/// camera's position in the mount frame moves by `translation_m`, its orientation turns by
/// `rotation_rad` about its own axes. The controller's prior is left as it is.
pub fn perturb_camera(s: &mut vs_scenario::Scenario, p: &Perturbation, file: &str) -> Result<()> {
    let (slot, field) = match s.mounting.kind {
        MountingKind::EyeToHand => (
            &mut s.mounting.camera_from_base,
            "mounting.camera_from_base",
        ),
        MountingKind::EyeInHand => (
            &mut s.mounting.camera_from_tool,
            "mounting.camera_from_tool",
        ),
    };
    let t = slot
        .as_ref()
        .ok_or_else(|| anyhow!("{file}: field `{field}` missing"))?;
    let camera_from_mount = isometry_of(t, field).with_context(|| file.to_string())?;
    let mount_from_camera = Translation3::from(Vector3::from(p.translation_m))
        * camera_from_mount.inverse()
        * UnitQuaternion::from_scaled_axis(Vector3::from(p.rotation_rad));
    *slot = Some(transform_of(&mount_from_camera.inverse()));
    Ok(())
}

impl SweepSpec {
    /// The specification of `testbed sweep`'s flags: `--param KEY=V1,V2,...` (each of
    /// `params`), `--monte-carlo N` with `--camera-sigma-m` / `--camera-sigma-rad` (0 when not
    /// given), `--noise-px`, `--prior-scale`. The CLI and the Python package's sweep both parse
    /// through it.
    pub fn from_args(
        params: &[String],
        monte_carlo: Option<usize>,
        camera_sigma_m: Option<f64>,
        camera_sigma_rad: Option<f64>,
        noise_px: Option<f64>,
        prior_scale: Option<f64>,
    ) -> Result<Self> {
        let grid = params
            .iter()
            .map(|p| GridParam::parse(p))
            .collect::<Result<Vec<_>>>()?;
        Ok(Self {
            grid,
            monte_carlo: monte_carlo.map(|runs| MonteCarlo {
                runs,
                camera_sigma_m: camera_sigma_m.unwrap_or(0.0),
                camera_sigma_rad: camera_sigma_rad.unwrap_or(0.0),
            }),
            noise_px,
            prior_scale,
        })
    }

    /// The runs and their jobs over a base scenario; every modified scenario is checked.
    pub fn prepare(&self, base: &LoadedScenario) -> Result<(Vec<SweepRun>, Vec<Job>)> {
        let file = base.path.display().to_string();
        self.validate()?;
        let n_mc = self.monte_carlo.map_or(1, |m| m.runs);
        let mut runs = Vec::new();
        let mut jobs = Vec::new();
        for (gp, params) in self.grid_points().iter().enumerate() {
            for k in 0..n_mc {
                let (run, job) = self.prepare_run(base, &file, runs.len(), gp, params, k)?;
                runs.push(run);
                jobs.push(job);
            }
        }
        Ok((runs, jobs))
    }

    /// Refuses a key given twice, a setting given both as a flag and as a grid parameter, and
    /// an empty or ill-formed Monte Carlo.
    fn validate(&self) -> Result<()> {
        for (i, g) in self.grid.iter().enumerate() {
            if self.grid[..i].iter().any(|h| h.key == g.key) {
                bail!("--param {} given twice", g.key.name());
            }
            if g.key == ParamKey::NoisePx && self.noise_px.is_some() {
                bail!("give the noise either as --noise-px or as --param noise_px, not both");
            }
            if g.key == ParamKey::DynamicsScale && self.prior_scale.is_some() {
                bail!(
                    "give the dynamics prior either as --prior-scale or as --param dynamics_scale, not both"
                );
            }
        }
        if let Some(mc) = &self.monte_carlo {
            if mc.runs == 0 {
                bail!("--monte-carlo must be at least 1");
            }
            for (flag, v) in [
                ("--camera-sigma-m", mc.camera_sigma_m),
                ("--camera-sigma-rad", mc.camera_sigma_rad),
            ] {
                if !(v.is_finite() && v >= 0.0) {
                    bail!("{flag}: must be a non-negative number, got {v}");
                }
            }
        }
        Ok(())
    }

    /// The grid points: the Cartesian product of the grid values, first parameter slowest (one
    /// empty point without a grid).
    fn grid_points(&self) -> Vec<Vec<(ParamKey, f64)>> {
        let mut points: Vec<Vec<(ParamKey, f64)>> = vec![Vec::new()];
        for g in &self.grid {
            let mut next = Vec::with_capacity(points.len() * g.values.len());
            for p in &points {
                for &v in &g.values {
                    let mut q = p.clone();
                    q.push((g.key, v));
                    next.push(q);
                }
            }
            points = next;
        }
        points
    }

    /// Run `index` of the sweep: Monte Carlo run `k` at grid point `gp` (values `params`). The
    /// first run of every grid point is checked.
    fn prepare_run(
        &self,
        base: &LoadedScenario,
        file: &str,
        index: usize,
        gp: usize,
        params: &[(ParamKey, f64)],
        k: usize,
    ) -> Result<(SweepRun, Job)> {
        let mut s = base.clone();
        let sc = &mut s.scenario;
        let seed = sc.seed.wrapping_add(k as u64);
        sc.seed = seed;
        if let Some(p) = self.noise_px {
            sc.sensor.noise_sigma_px = p;
        }
        if let Some(f) = self.prior_scale {
            sc.controller.prior.dynamics_scale = f;
        }
        // The unit conversion last: it converts the K_y the other keys left.
        let (unit, others): (Vec<_>, Vec<_>) = params
            .iter()
            .partition(|(k, _)| *k == ParamKey::ImageUnitPx);
        for (key, v) in others.iter().chain(&unit) {
            key.apply(sc, *v, file)?;
        }
        let perturbation = match &self.monte_carlo {
            Some(mc) => {
                let p = draw_perturbation(mc, seed)?;
                perturb_camera(sc, &p, file)?;
                Some(p)
            }
            None => None,
        };
        let label = if params.is_empty() {
            format!("run {index}")
        } else {
            format!("run {index} ({})", params_text(params))
        };
        // Validate the first run of every grid point (the Monte Carlo only moves the
        // camera, which `check` would accept anyway within its rotation tolerance).
        if k == 0 {
            check(&s).with_context(|| format!("sweep {label}"))?;
        }
        let run = SweepRun {
            index,
            grid_point: gp,
            mc_index: k,
            seed,
            params: params.to_vec(),
            perturbation,
        };
        Ok((
            run,
            Job {
                label,
                scenario: s,
                duration_cap: None,
            },
        ))
    }
}

/// Aggregate statistics of a set of outcomes.
#[derive(Clone, Debug, PartialEq)]
pub struct Aggregate {
    /// Runs.
    pub runs: usize,
    /// Runs that failed to run.
    pub errors: usize,
    /// Converged, ran to the end, final error below threshold.
    pub successes: usize,
    /// Runs that converged at some point.
    pub converged: usize,
    /// Runs that stopped before their duration (controller or plant failure, Ctrl-C).
    pub stopped_early: usize,
    /// Convergent time Q1, median, Q3 over converged runs (s).
    pub convergent_time_quartiles: Option<[f64; 3]>,
    /// Final error Q1, median, Q3 over runs that ran (px).
    pub final_error_quartiles: Option<[f64; 3]>,
}

impl Aggregate {
    /// Statistics of `outcomes`.
    pub fn of<'a>(outcomes: impl IntoIterator<Item = &'a Outcome>) -> Self {
        let mut a = Self {
            runs: 0,
            errors: 0,
            successes: 0,
            converged: 0,
            stopped_early: 0,
            convergent_time_quartiles: None,
            final_error_quartiles: None,
        };
        let mut times = Vec::new();
        let mut finals = Vec::new();
        for o in outcomes {
            a.runs += 1;
            match &o.result {
                Err(_) => a.errors += 1,
                Ok(r) => {
                    finals.push(r.summary.final_error_px);
                    a.stopped_early += usize::from(r.summary.stopped_early.is_some());
                    if let Some(t) = r.convergent_time_s {
                        times.push(t);
                        a.converged += 1;
                    }
                }
            }
            if o.success() {
                a.successes += 1;
            }
        }
        a.convergent_time_quartiles = quartiles(&times);
        a.final_error_quartiles = quartiles(&finals);
        a
    }

    /// One line.
    pub fn render(&self) -> String {
        let q = |v: Option<[f64; 3]>, unit: &str| {
            v.map_or("—".to_string(), |[a, m, b]| {
                format!("{m:.3} {unit} [{a:.3}, {b:.3}]")
            })
        };
        format!(
            "success {}/{} ({:.0} %), converged {}, stopped early {}, failed to run {}; convergent time median [Q1, Q3] {}; final error {}",
            self.successes,
            self.runs,
            100.0 * self.successes as f64 / self.runs.max(1) as f64,
            self.converged,
            self.stopped_early,
            self.errors,
            q(self.convergent_time_quartiles, "s"),
            q(self.final_error_quartiles, "px"),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_params_parse_and_refuse() {
        let g = GridParam::parse("lambda=0.1, 0.2,0.3").unwrap();
        assert_eq!(g.key, ParamKey::Lambda);
        assert_eq!(g.values, vec![0.1, 0.2, 0.3]);
        for bad in ["lambda", "nope=1", "k_y=", "k_y=1,x", "k_y=inf"] {
            let e = GridParam::parse(bad).unwrap_err().to_string();
            assert!(e.contains(bad), "{bad}: {e}");
        }
        let e = format!("{:#}", GridParam::parse("nope=1").unwrap_err());
        assert!(e.contains("psi_k_inv"), "{e}");
    }

    #[test]
    fn image_unit_converts_the_gains_after_k_y() {
        let root = crate::repo_root();
        let path = vs_scenario::resolve("table5_base", &root).unwrap();
        let base = vs_scenario::load(&path, &root).unwrap();
        let spec = SweepSpec {
            // Given unit first: it is still applied after k_y.
            grid: vec![
                GridParam::parse("image_unit_px=70").unwrap(),
                GridParam::parse("k_y=0.5").unwrap(),
            ],
            ..SweepSpec::default()
        };
        let (_, jobs) = spec.prepare(&base).unwrap();
        let b = &base.scenario.controller.scheme.params;
        let c = &jobs[0].scenario.scenario.controller.scheme.params;
        let n = |t: &toml::Table, k: &str| number(&t[k]).unwrap();
        // The prior's 700 px → 70 px: r = 0.1.
        assert_eq!(b["image_scale"].as_str(), Some("prior"));
        assert_eq!(c["image_scale"].as_float(), Some(70.0));
        assert!((n(c, "k_y") - 0.5 * 0.01).abs() < 1e-12, "{}", c["k_y"]);
        assert!((n(c, "sigma_threshold") - n(b, "sigma_threshold") * 10.0).abs() < 1e-12);
        assert!((n(c, "mu_max") - n(b, "mu_max") * 10.0).abs() < 1e-12);
        let bad = SweepSpec {
            grid: vec![GridParam::parse("image_unit_px=0").unwrap()],
            ..SweepSpec::default()
        };
        assert!(format!("{:#}", bad.prepare(&base).unwrap_err()).contains("positive"));
    }

    #[test]
    fn camera_perturbation_keeps_a_rotation() {
        let mc = MonteCarlo {
            runs: 1,
            camera_sigma_m: 0.01,
            camera_sigma_rad: 0.02,
        };
        let p = draw_perturbation(&mc, 7).unwrap();
        assert_eq!(p, draw_perturbation(&mc, 7).unwrap(), "deterministic");
        assert_ne!(p, draw_perturbation(&mc, 8).unwrap());
        let root = crate::repo_root();
        let path = vs_scenario::resolve("eth_cam2", &root).unwrap();
        let mut l = vs_scenario::load(&path, &root).unwrap();
        let before =
            isometry_of(l.scenario.mounting.camera_from_base.as_ref().unwrap(), "x").unwrap();
        perturb_camera(&mut l.scenario, &p, "eth_cam2").unwrap();
        let after =
            isometry_of(l.scenario.mounting.camera_from_base.as_ref().unwrap(), "x").unwrap();
        let moved = after.inverse().translation.vector - before.inverse().translation.vector;
        assert!((moved - Vector3::from(p.translation_m)).norm() < 1e-9);
        let angle = (before.rotation.inverse() * after.rotation).angle();
        assert!((angle - Vector3::from(p.rotation_rad).norm()).abs() < 1e-9);
        check(&l).unwrap();
    }

    #[test]
    fn sweep_prepares_grid_times_monte_carlo_and_refuses_bad_input() {
        let root = crate::repo_root();
        let path = vs_scenario::resolve("eth_cam2", &root).unwrap();
        let base = vs_scenario::load(&path, &root).unwrap();
        let spec = SweepSpec {
            grid: vec![GridParam::parse("k_y=1e-3,2e-3").unwrap()],
            monte_carlo: Some(MonteCarlo {
                runs: 3,
                camera_sigma_m: 0.01,
                camera_sigma_rad: 0.01,
            }),
            noise_px: Some(0.5),
            prior_scale: None,
        };
        let (runs, jobs) = spec.prepare(&base).unwrap();
        assert_eq!(runs.len(), 6);
        assert_eq!(runs[4].grid_point, 1);
        assert_eq!(runs[4].seed, base.scenario.seed + 1);
        assert_eq!(
            runs[1].perturbation, runs[4].perturbation,
            "common random numbers"
        );
        assert_eq!(jobs[3].scenario.scenario.sensor.noise_sigma_px, 0.5);
        let bad = SweepSpec {
            grid: vec![GridParam::parse("k_y=-1").unwrap()],
            ..SweepSpec::default()
        };
        let e = format!("{:#}", bad.prepare(&base).unwrap_err());
        assert!(e.contains("controller.scheme.k_y"), "{e}");
        let bad = SweepSpec {
            grid: vec![GridParam::parse("substeps=1.5").unwrap()],
            ..SweepSpec::default()
        };
        assert!(format!("{:#}", bad.prepare(&base).unwrap_err()).contains("integer"));
    }
}
