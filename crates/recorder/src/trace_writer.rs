//! Crash-safe, deterministic CSV trace writer.

use std::fmt::Write as _;
use std::fs::File;
use std::io::{BufWriter, Write as _};
use std::path::{Path, PathBuf};

use crate::RecorderError;

/// Writes a CSV trace of the run loop.
///
/// * The file is written as `<path>.partial` and renamed to `<path>` by [`TraceWriter::finish`],
///   so the final name means "finished". A run stopped before `finish` (crash, kill, early
///   return) keeps its rows in `<path>.partial`; dropping the writer flushes them.
/// * The header is the column names joined by `,` (names may not contain `,`, `"`, or line breaks).
/// * Each row is formatted completely in memory and pushed to the buffered writer as one whole
///   line, so the file on disk only ever holds whole lines (plus, after a hard crash, possibly a
///   truncated last line: the OS may cut a write short, but `finish` never leaves one).
/// * Numbers use Rust's shortest round-trip formatting (`{}` for `f64`), so parsing a cell with
///   `str::parse::<f64>` gives back the exact same bits; no locale, no timestamps.
///   `None` is an empty cell; NaN and infinities are written `NaN`, `inf`, `-inf`.
#[derive(Debug)]
pub struct TraceWriter {
    final_path: PathBuf,
    partial_path: PathBuf,
    out: BufWriter<File>,
    columns: usize,
    rows: u64,
    line: String,
}

impl TraceWriter {
    /// Creates `<path>.partial` (truncating it) and writes the header line.
    pub fn create(path: &Path, columns: Vec<String>) -> Result<Self, RecorderError> {
        for name in &columns {
            if name.contains([',', '"', '\n', '\r']) {
                return Err(RecorderError::BadColumnName {
                    path: path.to_path_buf(),
                    name: name.clone(),
                });
            }
        }
        let partial_path = partial_name(path);
        let file = File::create(&partial_path).map_err(|source| RecorderError::Io {
            action: "creating",
            path: partial_path.clone(),
            source,
        })?;
        let mut writer = Self {
            final_path: path.to_path_buf(),
            partial_path,
            out: BufWriter::with_capacity(64 * 1024, file),
            columns: columns.len(),
            rows: 0,
            line: String::with_capacity(32 * columns.len().max(1)),
        };
        writer.line.push_str(&columns.join(","));
        writer.line.push('\n');
        writer.push_line()?;
        Ok(writer)
    }

    /// Number of columns in the header.
    pub fn num_columns(&self) -> usize {
        self.columns
    }

    /// Number of data rows written so far.
    pub fn num_rows(&self) -> u64 {
        self.rows
    }

    /// The final path (without `.partial`).
    pub fn path(&self) -> &Path {
        &self.final_path
    }

    /// The file written until [`Self::finish`]: `<path>.partial`.
    pub fn partial_path(&self) -> &Path {
        &self.partial_path
    }

    /// Appends one row; `values.len()` must equal the number of columns.
    pub fn write_row(&mut self, values: &[Option<f64>]) -> Result<(), RecorderError> {
        if values.len() != self.columns {
            return Err(RecorderError::RowLength {
                path: self.final_path.clone(),
                row: self.rows,
                expected: self.columns,
                got: values.len(),
            });
        }
        self.line.clear();
        for (i, value) in values.iter().enumerate() {
            if i > 0 {
                self.line.push(',');
            }
            if let Some(x) = value {
                // Writing into a String cannot fail.
                let _ = write!(self.line, "{x}");
            }
        }
        self.line.push('\n');
        self.push_line()?;
        self.rows += 1;
        Ok(())
    }

    /// Pushes whatever is buffered to the OS (whole lines only), keeping the `.partial` name.
    pub fn flush(&mut self) -> Result<(), RecorderError> {
        self.out.flush().map_err(|source| RecorderError::Io {
            action: "flushing",
            path: self.partial_path.clone(),
            source,
        })
    }

    /// Flushes, syncs and renames `<path>.partial` to `<path>`, returning `<path>`.
    ///
    /// `complete` says whether the run finished normally. In both cases the file gets its
    /// final name and holds only whole rows; nothing is appended to mark an interrupted run
    /// (the run summary JSON carries `"complete": false` for that).
    pub fn finish(mut self, complete: bool) -> Result<PathBuf, RecorderError> {
        let _ = complete; // The CSV content does not depend on it (see above).
        self.flush()?;
        self.out
            .get_ref()
            .sync_all()
            .map_err(|source| RecorderError::Io {
                action: "syncing",
                path: self.partial_path.clone(),
                source,
            })?;
        std::fs::rename(&self.partial_path, &self.final_path).map_err(|source| {
            RecorderError::Io {
                action: "renaming to",
                path: self.final_path.clone(),
                source,
            }
        })?;
        Ok(self.final_path.clone())
    }

    fn push_line(&mut self) -> Result<(), RecorderError> {
        self.out
            .write_all(self.line.as_bytes())
            .map_err(|source| RecorderError::Io {
                action: "writing",
                path: self.partial_path.clone(),
                source,
            })
    }
}

/// `<path>.partial` (the suffix is appended to the full file name).
pub(crate) fn partial_name(path: &Path) -> PathBuf {
    let mut name = path.as_os_str().to_owned();
    name.push(".partial");
    PathBuf::from(name)
}
