//! `metrics.csv`: one row per iteration with `mean|H|`, `mean H`, the resets,
//! the iteration time and, for approximators linear in their parameters, every weight.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::trainer::IterationReport;

/// A buffered CSV writer for the metrics of a run.
pub struct MetricsWriter {
    out: BufWriter<File>,
    path: PathBuf,
}

impl MetricsWriter {
    /// Create the file with its header; `weight_columns` name the extra weights.
    pub fn create(path: &Path, weight_columns: &[String]) -> Result<Self> {
        let file = File::create(path).map_err(|e| Error::io(path, e))?;
        let mut writer = Self {
            out: BufWriter::new(file),
            path: path.to_path_buf(),
        };
        let mut header = String::from("iteration,mean_abs_h,mean_h,resets,iteration_ms");
        for column in weight_columns {
            header.push(',');
            header.push_str(column);
        }
        writer.line(&header)?;
        Ok(writer)
    }

    /// Continue the metrics of a resumed run: keep the header and the rows up
    /// to `iteration` (a crash may have written rows past the checkpoint), then append.
    pub fn resume(path: &Path, weight_columns: &[String], iteration: usize) -> Result<Self> {
        let text = std::fs::read_to_string(path).unwrap_or_default();
        let mut kept: Vec<&str> = Vec::new();
        for (i, line) in text.lines().enumerate() {
            let row_iteration = line.split(',').next().and_then(|v| v.parse::<usize>().ok());
            if i == 0 || row_iteration.is_some_and(|k| k <= iteration) {
                kept.push(line);
            }
        }
        let mut writer = Self::create(path, weight_columns)?;
        for line in kept.iter().skip(1) {
            writer.line(line)?;
        }
        Ok(writer)
    }

    /// Append one iteration's row.
    pub fn row(&mut self, report: &IterationReport, weights: &[f64]) -> Result<()> {
        let mut line = format!(
            "{},{:e},{:e},{},{:.3}",
            report.iteration, report.mean_abs_h, report.mean_h, report.resets, report.milliseconds
        );
        for w in weights {
            line.push_str(&format!(",{w:e}"));
        }
        self.line(&line)
    }

    /// Flush to disk.
    pub fn flush(&mut self) -> Result<()> {
        self.out.flush().map_err(|e| Error::io(&self.path, e))
    }

    fn line(&mut self, line: &str) -> Result<()> {
        writeln!(self.out, "{line}").map_err(|e| Error::io(&self.path, e))
    }
}
