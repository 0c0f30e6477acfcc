//! The CSV trace kept in memory: the same columns ([`testbed::observers::trace_columns_of`]) and
//! rows ([`testbed::observers::trace_row`]) as `--trace`, one row every `every` physics steps,
//! an empty cell as NaN.

use anyhow::Result;
use testbed::sim::{Models, Observer, SimState, StepEvent};

/// The trace of a run, row-major.
pub struct TraceBuffer {
    every: u64,
    /// Column names.
    pub columns: Vec<String>,
    /// Rows × columns values, row-major.
    pub data: Vec<f64>,
    row: Vec<Option<f64>>,
}

impl TraceBuffer {
    /// A buffer of one row every `every` steps for `models`.
    pub fn new(every: usize, models: &Models) -> Self {
        Self {
            every: every.max(1) as u64,
            columns: testbed::observers::trace_columns_of(models),
            data: Vec::new(),
            row: Vec::new(),
        }
    }

    /// Rows kept.
    pub fn rows(&self) -> usize {
        self.data.len() / self.columns.len().max(1)
    }

    /// Column `k` as a vector.
    pub fn column(&self, k: usize) -> Vec<f64> {
        let n = self.columns.len();
        self.data.iter().skip(k).step_by(n).copied().collect()
    }
}

impl Observer for TraceBuffer {
    fn wants_truth(&self, step: u64) -> bool {
        step.is_multiple_of(self.every)
    }

    fn observe(&mut self, models: &Models, state: &SimState, event: &StepEvent) -> Result<()> {
        if event.step.is_multiple_of(self.every) {
            testbed::observers::trace_row(models, state, &mut self.row);
            // The columns are fixed at construction; a row of another length would shift them.
            anyhow::ensure!(
                self.row.len() == self.columns.len(),
                "trace row of {} values for {} columns",
                self.row.len(),
                self.columns.len()
            );
            self.data
                .extend(self.row.iter().map(|v| v.unwrap_or(f64::NAN)));
        }
        Ok(())
    }
}
