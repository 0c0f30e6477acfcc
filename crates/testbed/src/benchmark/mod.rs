//! The visual-servoing benchmark (`testbed benchmark`): versioned task suites as data
//! (`benchmarks/NAME.toml`, [`Suite`]), each task drawn from its own seed and written out as an
//! ordinary scenario ([`Task`]); controllers as data (`benchmarks/controllers/NAME.toml`,
//! [`Contender`]); per-task metrics with a failure reason for every failure ([`TaskMetrics`],
//! [`Failure`]); success rates with Wilson intervals and medians with bootstrap intervals, per
//! suite and per drawn factor ([`SuiteReport`]); the CSV, JSON, HTML and leaderboard outputs.
//! The tasks run through the one loop ([`crate::sim::Simulation`]), in parallel with rayon.

mod command;
mod contender;
mod draw;
mod lock;
mod metrics;
mod report;
mod runner;
mod suite;

pub use command::{BenchmarkArgs, EXIT_BELOW_BASELINE, run as run_command};
pub use contender::{Contender, ContenderFile};
pub use draw::{Factors, Task};
pub use lock::{Lock, task_digest};
pub use metrics::{
    BOOTSTRAP_RESAMPLES, Failure, GroupStats, TaskMetrics, bootstrap_median, mcnemar_exact, median,
    wilson,
};
pub use report::{
    Breakdown, CSV_HEADER, Chart, FactorGroup, SuiteReport, charts, csv, csv_row, html,
    leaderboard_markdown, paired_tests_markdown, rate_chart,
};
pub use runner::{Scored, SuiteRunOptions, run_suite, score, score_task, setup_failure};
pub use suite::Suite;
pub use suite::{
    CalibrationSpec, Dist, DrawRules, OccluderDraw, PayloadDraw, SensorDraw, SetupSpec, SuiteFile,
    SuiteHeader,
};
