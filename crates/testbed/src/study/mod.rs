//! Studies: many runs of prepared scenarios in parallel.
//!
//! [`run_parallel`] is the one machinery: it takes a `Vec` of prepared scenarios ([`Job`]), runs
//! them on a rayon pool of N threads with a progress bar and Rerun off, and returns one
//! [`Outcome`] per job, in the jobs' order. Every run is seeded by its own scenario, so the
//! results do not depend on the number of threads or on the order the pool runs them in.
//! Table 5 ([`Table5`]) and sweeps ([`SweepSpec`]) only prepare scenarios and read outcomes.
//!
//! The parts: `pool` (the jobs, the worker pool, the per-run timeout and finiteness guard),
//! `table5` (the study file and its jobs), `table5_report` (the table, the paper's claims, the
//! CSV), `sweep` (grid × Monte Carlo, aggregates), `plan` (a sweep set up from its flags, for the CLI
//! and Python) and `report` (formatting and CSV helpers,
//! statistics, the sweep's CSV and report). Everything public is re-exported here.

mod discretization;
mod plan;
mod pool;
mod report;
mod sweep;
mod table5;
mod table5_report;

pub use discretization::{
    DiscretizationReport, DiscretizationRuns, FORMS, Margin, Point, PointFigures, Sweep, form_name,
};
pub use plan::{PreparedSweep, SweepRequest, run_timeout};
pub use pool::{
    Batch, Criterion, FiniteGuard, Job, Outcome, ParallelOptions, RunStats, TIMEOUT_GRACE, check,
    convergence, convergence_by, run_one, run_parallel, thread_count,
};
pub use report::provenance_line;
pub(crate) use report::{csv_num, csv_text};
pub use report::{
    fit_through_origin, quartiles, sweep_csv, sweep_csv_header, sweep_csv_row, sweep_report,
    write_file,
};
pub(crate) use sweep::number;
pub use sweep::{
    Aggregate, GridParam, MonteCarlo, ParamKey, Perturbation, SweepRun, SweepSpec,
    draw_perturbation, perturb_camera,
};
pub use table5::{Table5, Table5Scheme};
pub use table5_report::{Claim, LOG_LAW_TOLERANCE, Table5Cell, Table5Report, WITHIN_PAPER};
