//! The task generator: task i of a suite is drawn from ChaCha8(suite seed) on stream i, so it
//! depends on nothing but the suite file and this code. A task is an ordinary scenario (the
//! set-up's base with the drawn start, goal, true camera pose, prior errors, sensor, payload and
//! occluder), written out by `testbed benchmark --export DIR` and rerun like any other.
//!
//! The start and the goal are drawn by rejection: both within the joint limits (with the suite's
//! clearance), above the floor, free of self-penetration, every feature visible, unoccluded and
//! at least `draw.min_margin_px` inside the image (vs-vision's `configuration_score`, the same
//! test the shipped scenarios' configurations passed), the start's average error against the
//! goal image within `draw.initial_error_px`. The rejected candidates are counted per task.

use std::path::PathBuf;

use anyhow::{Context, Result, anyhow, bail};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use vs_robot::RobotModel;
use vs_scenario::{FaultSpec, LoadedScenario, MountingKind, ObstacleSpec, Placement, Transform3x4};
use vs_vision::{Board, BoxObstacle, Camera, OcclusionScene, Rig, SearchOptions};

use super::suite::{Dist, SetupSpec, Suite};

/// What a task drew, beside its scenario: the factors the report breaks the results down by.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Factors {
    /// `eye_to_hand` or `eye_in_hand`.
    pub setup: MountingKind,
    /// The start's average true error against the goal image (px).
    pub initial_error_px: f64,
    /// The prior's calibration error level c.
    pub calibration_level: f64,
    /// θ̂_d(0) scale.
    pub dynamics_scale: f64,
    /// Pixel noise σ (px).
    pub noise_px: f64,
    /// Latency (frames).
    pub latency_frames: usize,
    /// Frame drop probability.
    pub drop_probability: f64,
    /// Payload mass (kg), 0 for none.
    pub payload_kg: f64,
    /// An occluder stands in a line of sight between start and goal.
    pub occluder: bool,
    /// How far the true camera was moved from the base's pose (m, eye-to-hand).
    pub camera_moved_m: f64,
}

/// One drawn task.
#[derive(Clone, Debug)]
pub struct Task {
    /// Its index in the suite.
    pub index: usize,
    /// The drawn factors.
    pub factors: Factors,
    /// Candidates rejected before this one was accepted.
    pub rejections: usize,
    /// The task as a scenario.
    pub scenario: LoadedScenario,
}

impl Task {
    /// The task's file name under an export directory.
    pub fn file_name(&self) -> String {
        format!("task_{:04}.toml", self.index)
    }

    /// The task as a scenario file: a header saying what was drawn and from what, then the
    /// scenario (every number of it either the base scenario's, whose file says why, or drawn
    /// as the header says).
    pub fn scenario_text(&self, suite: &Suite) -> Result<String> {
        self.text_of(suite, &self.scenario.scenario, "")
    }

    /// [`Self::scenario_text`] of `scenario` (the task with a contender applied), `note` after
    /// the header.
    pub(super) fn text_of(
        &self,
        suite: &Suite,
        scenario: &vs_scenario::Scenario,
        note: &str,
    ) -> Result<String> {
        let body = toml::to_string(scenario)
            .map_err(|e| anyhow!("task {}: cannot serialise: {e}", self.index))?;
        let f = &self.factors;
        let s = &suite.file.suite;
        Ok(format!(
            "# Task {} of benchmark suite `{}` version {} (benchmarks/{}.toml), drawn by `testbed benchmark` from\n\
             # ChaCha8(seed {}) on stream {} ({} candidates rejected). Set-up {} on the base scenario\n\
             # named in `description`; the start, goal (trajectory.center_q, radius 0: a fixed desired\n\
             # image), true camera pose, controller.prior, sensor, faults and obstacles are drawn from\n\
             # the distributions of the suite file (calibration level {:.3}, noise {} px, latency {} frames,\n\
             # drops {:.3}, payload {} kg, occluder {}); every other number is the base scenario's.\n\
             # Success: average true error below {} px by {} s and staying below to {} s.\n{note}\n{body}",
            self.index,
            s.name,
            s.version,
            s.name,
            s.seed,
            self.index,
            self.rejections,
            super::report::setup_name(f.setup),
            f.calibration_level,
            f.noise_px,
            f.latency_frames,
            f.drop_probability,
            f.payload_kg,
            f.occluder,
            s.threshold_px,
            s.deadline_s,
            suite.duration(),
        ))
    }
}

/// A set-up's base scenario and the true geometry it is drawn on (loaded once per suite).
struct SetupBase {
    spec: SetupSpec,
    loaded: LoadedScenario,
    model: RobotModel,
    camera: Camera,
    board: Board,
}

impl SetupBase {
    fn load(spec: &SetupSpec, i: usize, suite: &Suite) -> Result<Self> {
        let field = format!("{}: field `setup[{i}].base`", suite.path.display());
        let path = vs_scenario::resolve(&spec.base, &suite.root).with_context(|| field.clone())?;
        let loaded = vs_scenario::load(&path, &suite.root).with_context(|| field.clone())?;
        let sc = &loaded.scenario;
        if sc.mounting.kind != spec.kind {
            bail!(
                "{field}: `{}` is {:?}, the set-up says {:?}",
                spec.base,
                sc.mounting.kind,
                spec.kind
            );
        }
        let model = RobotModel::from_urdf_file(loaded.asset(&sc.robot.urdf))
            .with_context(|| field.clone())?;
        let camera =
            Camera::from_toml_file(loaded.asset(&sc.camera.file)).with_context(|| field.clone())?;
        let board =
            Board::from_toml_file(loaded.asset(&sc.board.file)).with_context(|| field.clone())?;
        if sc.trajectory.center_q.len() != model.dof() {
            bail!("{field}: trajectory.center_q needs {} angles", model.dof());
        }
        Ok(Self {
            spec: spec.clone(),
            loaded,
            model,
            camera,
            board,
        })
    }

    /// The true occlusion scene of `placement` with `obstacles`.
    fn scene(&self, placement: &Placement, obstacles: Vec<BoxObstacle>) -> Result<OcclusionScene> {
        let kind = self.spec.kind;
        let mounting = vs_sim::setup::mounting_of(kind, placement, "mounting", &mut Vec::new())?;
        let rig = Rig::new(
            self.model.clone(),
            self.camera.clone(),
            self.board.clone(),
            mounting,
        );
        Ok(OcclusionScene::new(rig, obstacles))
    }
}

/// A uniform draw in [−h, h].
fn sym(rng: &mut ChaCha8Rng, h: f64) -> f64 {
    if h > 0.0 {
        rng.random_range(-h..=h)
    } else {
        0.0
    }
}

/// A uniformly random unit vector.
fn unit(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    loop {
        let v = Vector3::new(sym(rng, 1.0), sym(rng, 1.0), sym(rng, 1.0));
        let n = v.norm();
        if (1e-3..=1.0).contains(&n) {
            return v / n;
        }
    }
}

/// A value of `d`.
pub(super) fn sample(d: &Dist, rng: &mut ChaCha8Rng) -> f64 {
    match d {
        Dist::Fixed(v) => *v,
        Dist::Uniform { uniform: [a, b] } => {
            if a < b {
                rng.random_range(*a..=*b)
            } else {
                *a
            }
        }
        Dist::Choices { choices } => choices[rng.random_range(0..choices.len())],
    }
}

fn iso(t: &Transform3x4, field: &str) -> Result<Isometry3<f64>> {
    vs_sim::setup::isometry(t, field, &mut Vec::new())
}

fn transform(iso: &Isometry3<f64>) -> Transform3x4 {
    let m = iso.to_homogeneous();
    std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]))
}

/// `x_from_mount` with the x frame moved by `dt` (m, mount axes) and turned by the rotation
/// vector `dr` (rad, x's own axes): what a misplaced camera or a misbelieved board is.
fn moved(x_from_mount: &Isometry3<f64>, dt: Vector3<f64>, dr: Vector3<f64>) -> Isometry3<f64> {
    let mount_from_x =
        Translation3::from(dt) * x_from_mount.inverse() * UnitQuaternion::from_scaled_axis(dr);
    mount_from_x.inverse()
}

/// A candidate's geometry: start, goal, true placement, occluders and the start's error.
struct Geometry {
    start: Vec<f64>,
    goal: Vec<f64>,
    placement: Placement,
    obstacles: Vec<ObstacleSpec>,
    initial_error_px: f64,
    camera_moved_m: f64,
}

/// The search rules of [`vs_vision::configuration_score`] from the suite's `[draw]`.
fn search_options(suite: &Suite) -> SearchOptions {
    let d = &suite.file.draw;
    SearchOptions {
        min_margin_px: d.min_margin_px,
        min_height: d.min_height_m,
        limit_clearance: d.limit_clearance_rad,
        ..SearchOptions::default()
    }
}

/// Draws one candidate; `None` when it breaks a rule.
fn candidate(
    base: &SetupBase,
    suite: &Suite,
    rng: &mut ChaCha8Rng,
    with_occluder: bool,
) -> Result<Option<Geometry>> {
    let spec = &base.spec;
    let sc = &base.loaded.scenario;
    let goal: Vec<f64> = sc
        .trajectory
        .center_q
        .iter()
        .map(|c| c + sym(rng, spec.goal_spread_rad))
        .collect();
    let start: Vec<f64> = goal
        .iter()
        .map(|g| g + sym(rng, spec.start_spread_rad))
        .collect();
    let mut placement = sc.mounting.placement();
    let mut camera_moved_m = 0.0;
    if spec.kind == MountingKind::EyeToHand {
        let t = placement
            .camera_from_base
            .ok_or_else(|| anyhow!("{}: mounting.camera_from_base missing", spec.base))?;
        let dt = Vector3::from_fn(|_, _| sym(rng, spec.camera_translation_m));
        let r = spec.camera_rotation_deg.to_radians();
        let dr = Vector3::from_fn(|_, _| sym(rng, r));
        camera_moved_m = dt.norm();
        placement.camera_from_base = Some(transform(&moved(
            &iso(&t, "mounting.camera_from_base")?,
            dt,
            dr,
        )));
    }
    let opts = search_options(suite);
    let scene = base.scene(&placement, Vec::new())?;
    let accept = |scene: &OcclusionScene, q: &[f64]| -> Result<bool> {
        Ok(vs_vision::configuration_score(scene, q, &opts)?.is_some())
    };
    if !(accept(&scene, &goal)? && accept(&scene, &start)?) {
        return Ok(None);
    }
    let rig = scene.rig();
    let (y0, yg) = (rig.project(&start)?, rig.project(&goal)?);
    let e0 = y0
        .iter()
        .zip(&yg)
        .map(|(a, b)| (a.pixel - b.pixel).norm())
        .sum::<f64>()
        / y0.len() as f64;
    let [lo, hi] = suite.file.draw.initial_error_px;
    if !(lo..=hi).contains(&e0) {
        return Ok(None);
    }
    let mut obstacles = Vec::new();
    if with_occluder {
        let o = &suite.file.occluder;
        let h = sample(&o.half_extent_m, rng);
        let f = sample(&o.ray_fraction, rng);
        let k = rng.random_range(0..base.board.features.len());
        let mid: Vec<f64> = start
            .iter()
            .zip(&goal)
            .map(|(a, b)| 0.5 * (a + b))
            .collect();
        let cam = rig.base_from_camera(&mid)?.translation.vector;
        let feature = rig.features_in_base(&mid)?[k].coords;
        let centre = cam + (feature - cam) * f;
        let pose = Isometry3::from_parts(Translation3::from(centre), UnitQuaternion::identity());
        let occluded = base.scene(
            &placement,
            vec![BoxObstacle {
                name: "occluder".into(),
                base_from_box: pose,
                half_extents: Vector3::repeat(h),
            }],
        )?;
        if !(accept(&occluded, &goal)? && accept(&occluded, &start)?) {
            return Ok(None);
        }
        obstacles.push(ObstacleSpec {
            pose: transform(&pose),
            half_extents: [h; 3],
        });
    }
    Ok(Some(Geometry {
        start,
        goal,
        placement,
        obstacles,
        initial_error_px: e0,
        camera_moved_m,
    }))
}

/// The controller's prior of a task: the true intrinsics, placement and feature layout, each
/// off by an error of magnitude level × the suite's, in a random direction. The prior is the
/// benchmark's input to the controller (what its user would have measured roughly); the
/// controller reads nothing else of the truth.
fn drawn_prior(
    base: &SetupBase,
    suite: &Suite,
    placement: &Placement,
    level: f64,
    rng: &mut ChaCha8Rng,
) -> Result<vs_scenario::PriorSpec> {
    let c = &suite.file.calibration;
    let cam = &base.camera;
    let mut f = |v: f64| v * (1.0 + sym(rng, level * c.focal_fraction));
    let (fx, fy) = (f(cam.fx), f(cam.fy));
    let pp = level * c.principal_point_px;
    let intrinsics = [fx, fy, cam.u0 + sym(rng, pp), cam.v0 + sym(rng, pp)];
    let (cam_t, board_t, cam_name, board_name) = placement.pair(base.spec.kind);
    let cam_t = cam_t.ok_or_else(|| anyhow!("mounting.{cam_name} missing"))?;
    let board_t = board_t.ok_or_else(|| anyhow!("mounting.{board_name} missing"))?;
    let dt = unit(rng) * level * c.camera_translation_m;
    let dr = unit(rng) * (level * c.camera_rotation_deg).to_radians();
    let believed_cam = transform(&moved(&iso(cam_t, cam_name)?, dt, dr));
    let db = unit(rng) * level * c.board_translation_m;
    let believed_board = transform(&moved(&iso(board_t, board_name)?, db, Vector3::zeros()));
    let mut believed = Placement::default();
    match base.spec.kind {
        MountingKind::EyeToHand => {
            believed.camera_from_base = Some(believed_cam);
            believed.board_from_tool = Some(believed_board);
        }
        MountingKind::EyeInHand => {
            believed.camera_from_tool = Some(believed_cam);
            believed.board_from_base = Some(believed_board);
        }
    }
    let fe = level * c.feature_m;
    let features = base
        .board
        .features
        .iter()
        .map(|ft| {
            let p: Point3<f64> = ft.position;
            [p.x + sym(rng, fe), p.y + sym(rng, fe), p.z + sym(rng, fe)]
        })
        .collect();
    Ok(vs_scenario::PriorSpec {
        dynamics_scale: sample(&c.dynamics_scale, rng),
        intrinsics,
        placement: believed,
        features: Some(features),
    })
}

/// The random stream of task `i`.
fn task_rng(suite: &Suite, i: usize) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(suite.file.suite.seed);
    rng.set_stream(i as u64);
    rng
}

/// Draws task `index` of `suite` (its set-ups loaded in `bases`).
fn draw_task(suite: &Suite, bases: &[SetupBase], index: usize) -> Result<Task> {
    let mut rng = task_rng(suite, index);
    let total: f64 = bases.iter().map(|b| b.spec.weight).sum();
    let mut pick = rng.random_range(0.0..total);
    let base = bases
        .iter()
        .find(|b| {
            pick -= b.spec.weight;
            pick < 0.0
        })
        .unwrap_or(&bases[bases.len() - 1]);
    let with_occluder = rng.random_bool(suite.file.occluder.probability);
    let s = &suite.file.suite;
    let mut rejections = 0;
    let geometry = loop {
        if let Some(g) = candidate(base, suite, &mut rng, with_occluder)? {
            break g;
        }
        rejections += 1;
        if rejections >= s.max_rejections {
            bail!(
                "{}: task {index}: no acceptable start and goal in {} candidates on `{}` (widen setup spreads, draw.initial_error_px or lower draw.min_margin_px)",
                suite.path.display(),
                s.max_rejections,
                base.spec.base
            );
        }
    };
    let level = sample(&suite.file.calibration.level, &mut rng);
    let prior = drawn_prior(base, suite, &geometry.placement, level, &mut rng)?;
    let sd = &suite.file.sensor;
    let noise_px = sample(&sd.noise_px, &mut rng);
    let latency_frames = sample(&sd.latency_frames, &mut rng).round() as usize;
    let drop_probability = sample(&sd.drop_probability, &mut rng);
    let pd = &suite.file.payload;
    let mut faults = Vec::new();
    let mut payload_kg = 0.0;
    if rng.random_bool(pd.probability) {
        payload_kg = sample(&pd.mass_kg, &mut rng);
        faults.push(FaultSpec::Payload {
            start: sample(&pd.start_s, &mut rng),
            mass_kg: payload_kg,
            offset_m: [0.0, 0.0, sample(&pd.offset_z_m, &mut rng)],
        });
    }
    let task_seed = rng.random::<u32>() as u64;

    let mut scenario = base.loaded.scenario.clone();
    scenario.description = format!(
        "benchmark {} v{} task {index}: {} on {}",
        s.name,
        s.version,
        super::report::setup_name(base.spec.kind),
        base.spec.base
    );
    scenario.seed = task_seed;
    scenario.duration = suite.duration();
    scenario.robot.initial_q = geometry.start.clone();
    scenario.trajectory.center_q = geometry.goal.clone();
    scenario.trajectory.radius = 0.0;
    scenario.trajectory.phase = 0.0;
    let p = &geometry.placement;
    scenario.mounting.camera_from_base = p.camera_from_base;
    scenario.mounting.camera_from_tool = p.camera_from_tool;
    scenario.mounting.board_from_tool = p.board_from_tool;
    scenario.mounting.board_from_base = p.board_from_base;
    scenario.sensor.noise_sigma_px = noise_px;
    scenario.sensor.latency_frames = latency_frames;
    scenario.sensor.drop_probability = drop_probability;
    scenario.controller.prior = prior;
    scenario.faults = faults;
    scenario.obstacles = geometry.obstacles;
    let dir = suite.root.join("benchmarks").join(&s.name);
    let task = Task {
        index,
        factors: Factors {
            setup: base.spec.kind,
            initial_error_px: geometry.initial_error_px,
            calibration_level: level,
            dynamics_scale: scenario.controller.prior.dynamics_scale,
            noise_px,
            latency_frames,
            drop_probability,
            payload_kg,
            occluder: with_occluder,
            camera_moved_m: geometry.camera_moved_m,
        },
        rejections,
        scenario: LoadedScenario {
            scenario,
            path: dir.join(format!("task_{index:04}.toml")),
            root: suite.root.clone(),
        },
    };
    Ok(task)
}

impl Suite {
    /// Every task of the suite, in order (the first `limit` only, if given).
    pub fn tasks(&self, limit: Option<usize>) -> Result<Vec<Task>> {
        let bases = self
            .file
            .setup
            .iter()
            .enumerate()
            .map(|(i, s)| SetupBase::load(s, i, self))
            .collect::<Result<Vec<_>>>()?;
        let n = limit.map_or(self.file.suite.tasks, |l| l.min(self.file.suite.tasks));
        (0..n).map(|i| draw_task(self, &bases, i)).collect()
    }

    /// Writes every task as a scenario file under `dir` (created); returns the paths.
    pub fn export(&self, tasks: &[Task], dir: &std::path::Path) -> Result<Vec<PathBuf>> {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        tasks
            .iter()
            .map(|t| {
                let path = dir.join(t.file_name());
                std::fs::write(&path, t.scenario_text(self)?)
                    .with_context(|| format!("writing {}", path.display()))?;
                Ok(path)
            })
            .collect()
    }
}
