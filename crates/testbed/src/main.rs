//! `testbed`: run a scenario, list them, reproduce Table 5, sweep, benchmark.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Result, bail};
use clap::{Parser, Subcommand, ValueEnum};
use testbed::{RunOptions, load_world, repo_root, run};
use vs_recorder::RerunSink;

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
    /// `.rrd` path for `--rerun save` (and the fallback when no viewer is available).
    #[arg(long, value_name = "FILE.rrd")]
    rrd: Option<PathBuf>,
    /// Override the scenario's duration (s).
    #[arg(long)]
    duration: Option<f64>,
}

#[derive(ValueEnum, Clone, Copy, Debug, PartialEq)]
enum Viewer {
    /// Spawn a viewer (falls back to saving an .rrd when none can be started).
    Spawn,
    /// Connect to a running viewer.
    Connect,
    /// Save an .rrd file.
    Save,
    /// No Rerun output.
    None,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// List the scenarios, one line each.
    List,
}

fn main() {
    if let Err(e) = real_main() {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}

fn real_main() -> Result<()> {
    let cli = Cli::parse();
    let root = repo_root();
    match cli.command {
        Some(Command::List) => {
            for (name, desc) in vs_scenario::list(&root) {
                match desc {
                    Ok(d) => println!("{name:<12} {d}"),
                    Err(e) => println!("{name:<12} (unreadable: {e})"),
                }
            }
            Ok(())
        }
        None => {
            let Some(name) = cli.scenario else {
                bail!("give --scenario NAME (see `testbed list`) or a subcommand (see --help)");
            };
            run_one(&name, &cli.run, &root)
        }
    }
}

fn run_one(name: &str, args: &RunArgs, root: &std::path::Path) -> Result<()> {
    let world = load_world(name, root)?;
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        let _ = ctrlc::set_handler(move || stop.store(true, Ordering::Relaxed));
    }
    let default_rrd = root.join("out").join(format!("{}.rrd", world.name));
    let rrd = args.rrd.clone().unwrap_or(default_rrd);
    let sink = match args.rerun {
        Viewer::Spawn => RerunSink::Spawn,
        Viewer::Connect => RerunSink::Connect {
            url: args.connect_url.clone(),
        },
        Viewer::Save => RerunSink::Save { path: rrd.clone() },
        Viewer::None => RerunSink::Disabled,
    };
    if let Some(dir) = rrd.parent() {
        std::fs::create_dir_all(dir)?;
    }
    let options = RunOptions {
        trace: args.trace.clone(),
        trace_every: args.trace_every.max(1),
        rerun: sink,
        rerun_fallback: rrd,
        duration: args.duration,
        stop,
        lyapunov: true,
    };
    let result = run(world, &options)?;
    print!("{}", result.summary.render());
    if let Some(p) = &args.summary_json {
        std::fs::write(p, serde_json::to_string_pretty(&result.summary)?)?;
    }
    Ok(())
}
