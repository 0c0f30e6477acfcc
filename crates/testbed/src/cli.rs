//! The `testbed` command line as a library function ([`main_with`]): run a scenario, list them,
//! reproduce Table 5, sweep, benchmark. The binary calls it with the shipped schemes; a test or
//! a downstream crate calls it with its own [`ControllerRegistry`].

use std::ffi::OsString;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use crate::controllers::ControllerRegistry;
use crate::run::{CliRun, RerunMode};
use crate::{Models, repo_root, run};
use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand, ValueEnum};

#[derive(Parser, Debug)]
#[command(
    name = "testbed",
    version,
    about = "Physics testbed for image-based uncalibrated visual servoing (IBUVS-F/A/AAG) of a Kinova MICO"
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    /// Scenario name (scenarios/NAME.toml) or path to a scenario file.
    #[arg(long, short)]
    scenario: Option<String>,
    #[command(flatten)]
    run: RunArgs,
}

#[derive(clap::Args, Debug, Clone)]
struct RunArgs {
    /// Write a CSV trace (and FILE.json with the resolved scenario beside it).
    #[arg(long, value_name = "FILE.csv")]
    trace: Option<PathBuf>,
    /// One trace row every N physics steps.
    #[arg(long, default_value_t = 1, value_name = "N")]
    trace_every: usize,
    /// Write the summary as JSON.
    #[arg(long, value_name = "FILE")]
    summary_json: Option<PathBuf>,
    /// Where Rerun data goes.
    #[arg(long, value_enum, default_value_t = Viewer::Spawn)]
    rerun: Viewer,
    /// Viewer URL for `--rerun connect`.
    #[arg(long, default_value = "rerun+http://127.0.0.1:9876/proxy")]
    connect_url: String,
    /// Port of the gRPC server of `--rerun serve` (Rerun's default port).
    #[arg(long, default_value_t = vs_recorder::DEFAULT_SERVE_PORT, value_name = "PORT")]
    serve_port: u16,
    /// Address the server of `--rerun serve` listens on: 0.0.0.0, every interface (Rerun's
    /// default), or 127.0.0.1, this machine only (an SSH tunnel still reaches it, the network
    /// does not).
    #[arg(long, default_value = "0.0.0.0", value_name = "IP")]
    serve_bind: std::net::IpAddr,
    /// How much of the run the server of `--rerun serve` keeps in memory for viewers that
    /// connect late, in Rerun's syntax (1GiB, 500MB, 25% of the RAM, unlimited): past it the
    /// oldest data is dropped, static data (robot, board, camera) last.
    #[arg(long, default_value = vs_recorder::DEFAULT_SERVE_MEMORY_LIMIT, value_name = "SIZE")]
    serve_memory_limit: String,
    /// With `--rerun serve`: keep serving this many seconds after the run (Ctrl-C ends the wait;
    /// `inf`: until Ctrl-C), so that a viewer that connects late still gets the data. The server
    /// stops when the process exits: with 0 the process exits at once and only a viewer
    /// connected during the run keeps what it received.
    #[arg(
        long,
        default_value_t = 0.0,
        value_name = "SECONDS",
        allow_negative_numbers = true
    )]
    serve_linger: f64,
    /// `.rrd` path for `--rerun save` (and the fallback when no viewer is available).
    #[arg(long, value_name = "FILE.rrd")]
    rrd: Option<PathBuf>,
    /// Override the scenario's duration (s).
    #[arg(long)]
    duration: Option<f64>,
    /// Folder the URDF's `package://` visual meshes are looked for in (repeatable; a kinova-ros
    /// checkout for the MICO): the viewer draws them beside the capsules. Default: the
    /// ROS_PACKAGE_PATH folders.
    #[arg(long, value_name = "DIR")]
    mesh_path: Vec<PathBuf>,
}

#[derive(ValueEnum, Clone, Copy, Debug, PartialEq)]
enum Viewer {
    /// Spawn a viewer (falls back to saving an .rrd when none can be started).
    Spawn,
    /// Connect to a running viewer.
    Connect,
    /// Serve the recording from this process (Rerun's gRPC server, --serve-port): a viewer on
    /// another machine connects through an SSH tunnel (the commands are printed at the start).
    Serve,
    /// Save an .rrd file.
    Save,
    /// No Rerun output.
    None,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// List the scenarios, one line each.
    List,
    /// Reproduce Table 5: IBUVS-A vs IBUVS-AAG vs IBUVS-F over the study's gain groups, in parallel.
    Table5(Table5Args),
    /// Grid and/or Monte Carlo sweep over one scenario's parameters, in parallel.
    Sweep(SweepArgs),
    /// IBUVS-F's fractional terms sampled explicitly (the paper's law) and implicitly, per
    /// scenario and protocol, over spans of K_s and K_y: convergence, chatter, stability margin.
    Discretization(DiscretizationArgs),
    /// Time the loop's parts (plant, camera, controllers, trace) and the closed loop.
    Bench(BenchArgs),
    /// Score controllers on versioned benchmark task suites (benchmarks/NAME.toml): success rates
    /// with Wilson intervals, medians with bootstrap intervals, a leaderboard.
    Benchmark(crate::benchmark::BenchmarkArgs),
}

// The flags every study takes (after its own). `--duration` and `--csv` mean a different thing
// per study, so each study sets their help text with `mut_arg` (a help text has no final period:
// clap's derive drops the one of a doc comment).
#[derive(clap::Args, Debug)]
struct StudyArgs {
    /// Worker threads (default: the available cores).
    #[arg(long, short, value_name = "N")]
    jobs: Option<usize>,
    /// Override the duration of each run (s).
    #[arg(long, value_name = "S", allow_negative_numbers = true)]
    duration: Option<f64>,
    /// CSV output.
    #[arg(long, value_name = "FILE")]
    csv: Option<PathBuf>,
    /// Wall-clock limit per run (s); 0 for none (default: 60 s + 10 × the duration).
    #[arg(long, value_name = "S", allow_negative_numbers = true)]
    run_timeout: Option<f64>,
}

#[derive(clap::Args, Debug)]
#[command(
    mut_arg("duration", |a| a.help("Override the study's duration of each run (s)")),
    mut_arg("csv", |a| a.help(
        "CSV output (default: out/STUDY.csv under the repository root; with several studies, FILE's name gets _STUDY before its extension)"
    )),
)]
struct Table5Args {
    /// Study file: scenarios/NAME.toml or a path; repeat for several (default: three protocols,
    /// table5 = the paper's 30 Hz loop with the torque held between frames, table5_split = the
    /// image terms per frame and the joint terms at 1 kHz with the base's gravity compensation,
    /// then table5_1khz = the 1 kHz loop on extrapolated pixels; each followed by its
    /// `_implicit` variant, IBUVS-F sampled by backward Euler).
    #[arg(long = "study", value_name = "NAME")]
    studies: Vec<String>,
    /// Stop each run at its convergent time (for searches: the times are the same, the
    /// summary's figures are those at that time)
    #[arg(long)]
    stop_at_convergence: bool,
    /// Cap each run at F × the paper's time of its cell (for searches: a run not converged by
    /// then is at least F − 1 off the paper)
    #[arg(long, value_name = "F")]
    cap: Option<f64>,
    /// Also write what it prints as a results page (Markdown: the command, date, commit and
    /// machine, then each study's tables and claims)
    #[arg(long, value_name = "FILE.md")]
    page: Option<PathBuf>,
    #[command(flatten)]
    common: StudyArgs,
}

#[derive(clap::Args, Debug)]
#[command(
    mut_arg("duration", |a| a.help("Override the scenario's duration (s)")),
    mut_arg("csv", |a| a.help(
        "CSV output (default: out/sweep_NAME.csv under the repository root)"
    )),
)]
struct SweepArgs {
    /// Scenario name (scenarios/NAME.toml) or path.
    #[arg(long, short)]
    scenario: String,
    /// A grid parameter, KEY=V1,V2,... (repeat for a Cartesian product). Keys: lambda, k_y,
    /// k_s_scale, alpha1, noise_px, latency_frames, drop_probability, psi_k_inv, psi_z_inv,
    /// psi_d_inv, image_scale, dynamics_scale, substeps, image_unit_px (the image unit with K_y
    /// and the Q̂⁺ damping converted so that IBUVS-A is unchanged; applied last).
    #[arg(long = "param", value_name = "KEY=V1,V2,...")]
    params: Vec<String>,
    /// Monte Carlo runs per grid point: the TRUE camera pose is perturbed, run k seeded with the
    /// scenario seed + k (the same draws at every grid point).
    #[arg(long, value_name = "N")]
    monte_carlo: Option<usize>,
    /// σ of each camera position component (m), in the base frame (eye-to-hand) or tool frame
    /// (eye-in-hand).
    #[arg(
        long,
        value_name = "S",
        requires = "monte_carlo",
        allow_negative_numbers = true
    )]
    camera_sigma_m: Option<f64>,
    /// σ of each component of a rotation vector about the camera's own axes (rad).
    #[arg(
        long,
        value_name = "R",
        requires = "monte_carlo",
        allow_negative_numbers = true
    )]
    camera_sigma_rad: Option<f64>,
    /// Pixel noise σ (px) for every run (sensor.noise_sigma_px).
    #[arg(long, value_name = "P", allow_negative_numbers = true)]
    noise_px: Option<f64>,
    /// θ̂_d(0) = F × θ_d of the URDF for every run (controller.prior.dynamics_scale).
    #[arg(long, value_name = "F", allow_negative_numbers = true)]
    prior_scale: Option<f64>,
    #[command(flatten)]
    common: StudyArgs,
}

#[derive(clap::Args, Debug)]
#[command(
    mut_arg("duration", |a| a.help("Override the study's duration of each run (s)")),
    mut_arg("csv", |a| a.help("CSV of every run (default: runs.csv in --out)")),
)]
struct DiscretizationArgs {
    /// Study file: scenarios/NAME.toml or a path.
    #[arg(
        long = "study",
        value_name = "NAME",
        default_value = "discretization/study"
    )]
    study: String,
    /// Directory of the results page (README.md, runs.csv, a chart per sweep).
    #[arg(long, value_name = "DIR", default_value = "out/discretization")]
    out: PathBuf,
    #[command(flatten)]
    common: StudyArgs,
}

#[derive(clap::Args, Debug)]
struct BenchArgs {
    /// Wall-clock seconds per measurement.
    #[arg(
        long,
        default_value_t = 1.0,
        value_name = "S",
        allow_negative_numbers = true
    )]
    seconds: f64,
    /// Run only the measurements whose name contains this text (e.g. "IBUVS-F", "plant").
    #[arg(long, value_name = "TEXT")]
    only: Option<String>,
    /// Steps per MuJoCo anchor run (the median of 5 runs; needs `pip install mujoco`).
    #[arg(long, default_value_t = 100_000, value_name = "N")]
    mujoco_steps: u64,
    /// Also write every figure by name to this JSON file (scripts/speed-docs.sh reads it).
    #[arg(long, value_name = "PATH")]
    json: Option<PathBuf>,
}

/// The command line's definition (its arguments, defaults and help texts), for the generated
/// reference (`docs/reference/cli.md`, [`crate::docs`]).
pub fn command() -> clap::Command {
    <Cli as clap::CommandFactory>::command()
}

/// Exit status of a run stopped by the user (Ctrl-C / SIGINT), after its trace and summary are
/// written: 128 + SIGINT, as a shell reports a command killed by it, so that scripts stop too.
const EXIT_INTERRUPTED: i32 = 130;
/// Exit status of a run stopped early by the watchdog or a controller or plant failure (its
/// trace and summary are written; the summary says why).
const EXIT_STOPPED_EARLY: i32 = 3;

/// Runs the command line `args` (the program name first, as `std::env::args_os`) with the
/// schemes of `registry` for `--scenario` runs; returns the exit status (clap's for `--help`
/// and usage errors, which it prints).
pub fn main_with<I, T>(registry: &ControllerRegistry, args: I) -> Result<i32>
where
    I: IntoIterator<Item = T>,
    T: Into<OsString> + Clone,
{
    let cli = match Cli::try_parse_from(args) {
        Ok(c) => c,
        Err(e) => {
            e.print()?;
            return Ok(e.exit_code());
        }
    };
    let root = repo_root();
    match cli.command {
        Some(Command::List) => {
            for (name, desc) in vs_scenario::list(&root) {
                match desc {
                    Ok(d) => println!("{name:<12} {d}"),
                    Err(e) => println!("{name:<12} (unreadable: {e})"),
                }
            }
            Ok(0)
        }
        Some(Command::Table5(args)) => table5(&args, &root).map(|()| 0),
        Some(Command::Sweep(args)) => sweep(&args, &root).map(|()| 0),
        Some(Command::Discretization(args)) => discretization(&args, &root).map(|()| 0),
        Some(Command::Benchmark(args)) => crate::benchmark::run_command(&args, &root, stop_flag()),
        Some(Command::Bench(args)) => {
            let mujoco = crate::bench::MujocoOptions {
                steps: args.mujoco_steps,
                ..Default::default()
            };
            let (text, figures) = crate::bench::run_bench_figures(
                &root,
                args.seconds,
                args.only.as_deref(),
                &mujoco,
            )?;
            print!("{text}");
            if let Some(path) = &args.json {
                let map: serde_json::Map<String, serde_json::Value> = figures
                    .into_iter()
                    .map(|(k, v)| (k, serde_json::json!(v)))
                    .collect();
                std::fs::write(path, serde_json::to_string_pretty(&map)? + "\n")
                    .with_context(|| format!("writing {}", path.display()))?;
            }
            Ok(0)
        }
        None => {
            let Some(name) = cli.scenario else {
                bail!("give --scenario NAME (see `testbed list`) or a subcommand (see --help)");
            };
            run_one(registry, &name, &cli.run, &root)
        }
    }
}

/// Exit status 0 for a complete run, [`EXIT_INTERRUPTED`] after Ctrl-C, [`EXIT_STOPPED_EARLY`]
/// for another early stop; the trace is finished and the summary printed and written in all
/// three cases.
fn run_one(
    registry: &ControllerRegistry,
    name: &str,
    args: &RunArgs,
    root: &std::path::Path,
) -> Result<i32> {
    check_output_paths(args)?;
    let linger = serve_linger(args)?;
    let path = vs_scenario::resolve(name, root)?;
    let loaded = vs_scenario::load(&path, root)?;
    let world = Models::build_with(&loaded, registry)?;
    let mode = match args.rerun {
        Viewer::Spawn => RerunMode::Spawn,
        Viewer::Connect => RerunMode::Connect,
        Viewer::Serve => RerunMode::Serve,
        Viewer::Save => RerunMode::Save,
        Viewer::None => RerunMode::None,
    };
    let serve = vs_recorder::ServeOptions {
        bind: args.serve_bind,
        port: args.serve_port,
        memory_limit: args.serve_memory_limit.clone(),
    };
    let cli_run = CliRun {
        rerun: mode,
        connect_url: args.connect_url.clone(),
        serve: serve.clone(),
        rrd: args.rrd.clone(),
        trace: args.trace.clone(),
        trace_every: args.trace_every,
        duration: args.duration,
        mesh_path: crate::meshes::mesh_path(
            &args.mesh_path,
            std::env::var("ROS_PACKAGE_PATH").ok().as_deref(),
        ),
    };
    let stop = stop_flag();
    let options = cli_run.options(&world.name, root, stop.clone())?;
    let result = run(world, &options)?;
    let summary = &result.summary;
    print!("{}", summary.render());
    if let Some(p) = &args.summary_json {
        if let Some(dir) = p.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)?;
        }
        std::fs::write(p, serde_json::to_string_pretty(summary)?)?;
    }
    if let Some(linger) = linger
        && !summary.interrupted
    {
        linger_serving(&serve, linger, &stop);
    }
    Ok(if summary.complete {
        0
    } else if summary.interrupted {
        EXIT_INTERRUPTED
    } else {
        EXIT_STOPPED_EARLY
    })
}

/// `--serve-linger` as a wait after the run: `None` for none (0 s, or another mode than serve),
/// `Some(Duration::MAX)` for `inf`; refuses a negative or NaN value, and one without
/// `--rerun serve`.
fn serve_linger(args: &RunArgs) -> Result<Option<std::time::Duration>> {
    let s = args.serve_linger;
    if s.is_nan() || s < 0.0 {
        bail!("--serve-linger: a number of seconds ≥ 0 (or inf), got {s}");
    }
    if s == 0.0 {
        return Ok(None);
    }
    if args.rerun != Viewer::Serve {
        bail!("--serve-linger: only with --rerun serve");
    }
    Ok(Some(
        std::time::Duration::try_from_secs_f64(s).unwrap_or(std::time::Duration::MAX),
    ))
}

/// Keeps the process, and with it the gRPC server of `--rerun serve`, alive for `linger` after the
/// run, or until Ctrl-C sets `stop`.
fn linger_serving(
    serve: &vs_recorder::ServeOptions,
    linger: std::time::Duration,
    stop: &AtomicBool,
) {
    let how_long = if linger == std::time::Duration::MAX {
        "until Ctrl-C".to_owned()
    } else {
        format!("for {} s more (Ctrl-C ends it)", linger.as_secs_f64())
    };
    eprintln!(
        "Rerun: the run is over; serving its recording on {} {how_long}: {}",
        serve.addr(),
        serve.connect_command()
    );
    let start = std::time::Instant::now();
    while !stop.load(Ordering::SeqCst) && start.elapsed() < linger {
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
}

/// Refuses a `--summary-json` that is the trace itself or the resolved-scenario JSON the trace
/// writes beside it (one would silently overwrite the other).
fn check_output_paths(args: &RunArgs) -> Result<()> {
    let (Some(trace), Some(summary)) = (&args.trace, &args.summary_json) else {
        return Ok(());
    };
    let absolute = |p: &std::path::Path| std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
    let s = absolute(summary);
    if s == absolute(trace) || s == absolute(&trace.with_extension("json")) {
        bail!(
            "--summary-json {}: the trace {} writes its resolved scenario to {}; choose another file for the summary",
            summary.display(),
            trace.display(),
            trace.with_extension("json").display()
        );
    }
    Ok(())
}

/// The flag Ctrl-C sets: the loop stops at the end of its step and keeps its data. A second
/// Ctrl-C exits at once (status 130; a trace then stays `FILE.partial`).
fn stop_flag() -> Arc<AtomicBool> {
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    let _ = ctrlc::set_handler(move || {
        if s.swap(true, Ordering::SeqCst) {
            eprintln!("interrupted again: exiting now");
            std::process::exit(EXIT_INTERRUPTED);
        }
        eprintln!("interrupted: stopping at the end of this step (Ctrl-C again to exit now)");
    });
    stop
}

impl StudyArgs {
    /// Refuses `--jobs 0` and a `--duration` that is not a positive number of seconds.
    fn check(&self) -> Result<()> {
        if self.jobs == Some(0) {
            bail!("--jobs: must be at least 1");
        }
        if let Some(d) = self.duration
            && !(d.is_finite() && d > 0.0)
        {
            bail!("--duration: must be a positive number of seconds, got {d}");
        }
        Ok(())
    }

    /// The per-run wall-clock limit: `--run-timeout` (0 = none), else 60 s + 10 × the simulated
    /// `duration`.
    fn run_timeout(&self, duration: f64) -> Result<Option<std::time::Duration>> {
        crate::study::run_timeout(self.run_timeout, duration)
    }

    /// The CSV path: `--csv`, else `default`.
    fn csv_or(&self, default: impl FnOnce() -> PathBuf) -> PathBuf {
        self.csv.clone().unwrap_or_else(default)
    }
}

/// The studies `testbed table5` runs without `--study`: the paper's protocol (30 Hz, torque
/// held), the split protocol (image terms at 30 Hz, joint terms at 1 kHz, the base's gravity
/// compensation), then the 1 kHz one; each followed by its variant with IBUVS-F's fractional
/// terms sampled implicitly (the paper's literal law is the first of each pair).
const DEFAULT_TABLE5_STUDIES: [&str; 6] = [
    "table5",
    "table5_implicit",
    "table5_split",
    "table5_split_implicit",
    "table5_1khz",
    "table5_1khz_implicit",
];

/// The CSV of study `stem` (`index` of `count`): `--csv FILE` for one study, FILE with
/// `_STEM` before its extension for several, else `out/STEM.csv`.
fn table5_csv_path(
    csv: Option<&std::path::Path>,
    root: &std::path::Path,
    stem: &str,
    count: usize,
) -> PathBuf {
    match csv {
        Some(p) if count == 1 => p.to_path_buf(),
        Some(p) => {
            let base = p
                .file_stem()
                .map_or("table5".into(), |s| s.to_string_lossy());
            let name = match p.extension() {
                Some(e) => format!("{base}_{stem}.{}", e.to_string_lossy()),
                None => format!("{base}_{stem}"),
            };
            p.with_file_name(name)
        }
        None => root.join("out").join(format!("{stem}.csv")),
    }
}

fn table5(args: &Table5Args, root: &std::path::Path) -> Result<()> {
    use crate::study::{ParallelOptions, Table5, Table5Report, run_parallel, write_file};
    let common = &args.common;
    common.check()?;
    if let Some(c) = args.cap
        && !(c.is_finite() && c > 0.0)
    {
        bail!("--cap: must be a positive number, got {c}");
    }
    let names: Vec<String> = if args.studies.is_empty() {
        DEFAULT_TABLE5_STUDIES
            .iter()
            .map(|s| s.to_string())
            .collect()
    } else {
        args.studies.clone()
    };
    // Load every study first: a bad file fails before any run.
    let studies = names
        .iter()
        .map(|n| Table5::load(n, root))
        .collect::<Result<Vec<_>>>()?;
    let stop = stop_flag();
    let mut reports = Vec::new();
    // The page's sections: (study, description, what was printed for it).
    let mut sections: Vec<(String, String, String)> = Vec::new();
    let (mut wall_total, mut threads_used) = (0.0, 1);
    for t in &studies {
        let duration = common.duration.unwrap_or(t.study.duration);
        let stem = t
            .path
            .file_stem()
            .map_or("table5".into(), |s| s.to_string_lossy().into_owned());
        for n in &t.notes {
            eprintln!("note ({stem}): {n}");
        }
        let jobs = t.capped_jobs(args.cap);
        let opts = ParallelOptions {
            threads: common.jobs,
            duration: Some(duration),
            threshold_px: t.study.threshold_px,
            progress: true,
            stop: stop.clone(),
            run_timeout: common.run_timeout(duration)?,
            criterion: t.study.criterion,
            stop_at_convergence: args.stop_at_convergence,
        };
        eprintln!(
            "table5 {stem}: {} runs of {duration} s on {} threads ({} from {})",
            jobs.len(),
            crate::study::thread_count(common.jobs),
            t.study.base,
            t.path.display()
        );
        let batch = run_parallel(jobs, &opts)?;
        let (wall, threads, rate) = (batch.wall_s, batch.threads, batch.runs_per_second());
        let report = Table5Report::new(t, duration, batch.outcomes);
        let csv = table5_csv_path(common.csv.as_deref(), root, &stem, studies.len());
        write_file(&csv, &report.csv())?;
        let body = format!(
            "{}\n{}{}{} runs in {wall:.1} s wall on {threads} threads ({rate:.3} runs/s); CSV: {}\n",
            report.render_table(),
            report.render_claims(),
            report.render_period2(),
            report.rows.len() * 3,
            csv.strip_prefix(root).unwrap_or(&csv).display()
        );
        println!("== {stem}: {}", t.study.description);
        println!("{body}");
        wall_total += wall;
        threads_used = threads;
        sections.push((stem.clone(), t.study.description.clone(), body));
        reports.push((stem, report));
    }
    let side_by_side = if reports.len() > 1 {
        let named: Vec<(&str, &Table5Report)> =
            reports.iter().map(|(n, r)| (n.as_str(), r)).collect();
        Table5Report::render_side_by_side(&named)
    } else {
        String::new()
    };
    print!("{side_by_side}");
    if let Some(page) = &args.page {
        let mut command = String::from("testbed table5");
        for n in &args.studies {
            command.push_str(&format!(" --study {n}"));
        }
        if args.stop_at_convergence {
            command.push_str(" --stop-at-convergence");
        }
        if let Some(c) = args.cap {
            command.push_str(&format!(" --cap {c}"));
        }
        if let Some(d) = common.duration {
            command.push_str(&format!(" --duration {d}"));
        }
        command.push_str(&format!(" --page {}", page.display()));
        let mut text = format!(
            "{}\n",
            crate::study::provenance_line(&command, wall_total, threads_used)
        );
        for (stem, description, body) in &sections {
            text.push_str(&format!(
                "\n## {stem}\n\n{description}\n\n```text\n{body}```\n"
            ));
        }
        if !side_by_side.is_empty() {
            text.push_str(&format!(
                "\n## Side by side\n\n```text\n{side_by_side}```\n"
            ));
        }
        write_file(page, &text)?;
        eprintln!("wrote {}", page.display());
    }
    Ok(())
}

fn discretization(args: &DiscretizationArgs, root: &std::path::Path) -> Result<()> {
    use crate::study::{
        DiscretizationReport, DiscretizationRuns, ParallelOptions, PointFigures, run_parallel,
        write_file,
    };
    let common = &args.common;
    common.check()?;
    let mut runs = DiscretizationRuns::load(&args.study, root)?;
    if let Some(d) = common.duration {
        runs.study.duration = d;
    }
    let duration = runs.study.duration;
    let points = runs.points();
    let jobs = runs.jobs(&points)?;
    let opts = ParallelOptions {
        threads: common.jobs,
        duration: Some(duration),
        threshold_px: runs.study.threshold_px,
        progress: true,
        stop: stop_flag(),
        run_timeout: common.run_timeout(duration)?,
        criterion: Default::default(),
        stop_at_convergence: false,
    };
    eprintln!(
        "discretization: {} runs of {duration} s on {} threads ({})",
        jobs.len(),
        crate::study::thread_count(common.jobs),
        runs.path.display()
    );
    let batch = run_parallel(jobs, &opts)?;
    let figures = batch.outcomes.iter().map(PointFigures::of).collect();
    let report = DiscretizationReport {
        runs: &runs,
        points,
        figures,
    };
    let command = format!(
        "testbed discretization --study {} --out {}{}",
        args.study,
        args.out.display(),
        common
            .duration
            .map_or(String::new(), |d| format!(" --duration {d}"))
    );
    let header = crate::study::provenance_line(&command, batch.wall_s, batch.threads);
    let page = report.markdown(&header);
    write_file(&args.out.join("README.md"), &page)?;
    let csv = common.csv_or(|| args.out.join("runs.csv"));
    write_file(&csv, &report.csv())?;
    for sweep in report.sweeps() {
        let file = args.out.join(format!("{}.svg", sweep.stem()));
        write_file(&file, &report.chart(sweep))?;
    }
    print!("{page}");
    println!(
        "{} runs in {:.1} s wall on {} threads; {}",
        report.points.len(),
        batch.wall_s,
        batch.threads,
        args.out.display()
    );
    Ok(())
}

fn sweep(args: &SweepArgs, root: &std::path::Path) -> Result<()> {
    use crate::study::{ParallelOptions, SweepRequest, run_parallel, sweep_csv, sweep_report};
    let common = &args.common;
    common.check()?;
    let plan = SweepRequest {
        scenario: args.scenario.clone(),
        params: args.params.clone(),
        monte_carlo: args.monte_carlo,
        camera_sigma_m: args.camera_sigma_m,
        camera_sigma_rad: args.camera_sigma_rad,
        noise_px: args.noise_px,
        prior_scale: args.prior_scale,
        duration: common.duration,
        run_timeout: common.run_timeout,
    }
    .prepare(root)?;
    let opts = ParallelOptions {
        threads: common.jobs,
        progress: true,
        stop: stop_flag(),
        ..plan.options.clone()
    };
    let (name, spec, runs, jobs) = (&plan.name, &plan.spec, &plan.runs, plan.jobs);
    eprintln!(
        "sweep {name}: {} runs of {} s on {} threads",
        jobs.len(),
        plan.duration,
        crate::study::thread_count(common.jobs)
    );
    let batch = run_parallel(jobs, &opts)?;
    let csv = common.csv_or(|| root.join("out").join(format!("sweep_{name}.csv")));
    crate::study::write_file(&csv, &sweep_csv(spec, runs, &batch.outcomes))?;
    println!(
        "sweep of {name} ({} runs; success = converged, ran to the end, final average error < {} px):",
        runs.len(),
        crate::run::CONVERGENCE_PX
    );
    print!("{}", sweep_report(runs, &batch.outcomes, &batch));
    println!("  CSV: {}", csv.display());
    Ok(())
}
