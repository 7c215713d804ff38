//! `metrics.csv`: one row per iteration with `mean|H|`, `mean H`, the resets,
//! the iteration time, for approximators linear in their parameters every
//! weight, then the diagnostics (docs/design.md, "What a run shows: diagnostics
//! and the value check"): the share of agents with `H > 0`, mean `l`, `mean|H|
//! / mean l`, the value network's level and the prior's share of `V`, the
//! integral and the target residuals, exits and episode ends, exits per bound,
//! the rollbacks so far and the policy and disturbance rates' scale
//! (docs/design.md, "The safety net: rollback on a blow-up"), and on the
//! iterations it runs the value check (empty elsewhere).

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::foundation::error::{Error, Result};
use crate::trainer::IterationReport;

/// The diagnostics' columns, after the weights.
pub const DIAGNOSTICS: [&str; 13] = [
    "positive_h_share",
    "mean_l",
    "abs_h_over_l",
    "value_level",
    "prior_share",
    "floor_share",
    "integral_residual",
    "target_residual",
    "costate_residual",
    "exits",
    "episode_ends",
    "rollbacks",
    "rate_scale",
];

/// The value check's columns, last (empty on iterations without one).
pub const CHECK: [&str; 7] = [
    "check_median_ratio",
    "check_ratio_q25",
    "check_ratio_q75",
    "check_cost",
    "check_cost_disturbed",
    "check_value",
    "check_worst_estimate",
];

/// A buffered CSV writer for the metrics of a run.
pub struct MetricsWriter {
    out: BufWriter<File>,
    path: PathBuf,
    /// The weights' and the states' names, for a rewrite after a rollback.
    names: (Vec<String>, Vec<String>),
}

impl MetricsWriter {
    /// Create the file with its header; `weight_columns` name the extra
    /// weights, `states` the state names (for the exits per bound).
    pub fn create(path: &Path, weight_columns: &[String], states: &[String]) -> Result<Self> {
        let file = File::create(path).map_err(|e| Error::io(path, e))?;
        let mut writer = Self {
            out: BufWriter::new(file),
            path: path.to_path_buf(),
            names: (weight_columns.to_vec(), states.to_vec()),
        };
        let mut header = String::from("iteration,mean_abs_h,mean_h,resets,iteration_ms");
        let bounds = states
            .iter()
            .flat_map(|s| [format!("exits_{s}_lower"), format!("exits_{s}_upper")]);
        for column in weight_columns
            .iter()
            .cloned()
            .chain(DIAGNOSTICS.iter().map(|c| c.to_string()))
            .chain(bounds)
            .chain(CHECK.iter().map(|c| c.to_string()))
        {
            header.push(',');
            header.push_str(&column);
        }
        writer.line(&header)?;
        Ok(writer)
    }

    /// Continue the metrics of a resumed run: keep the header and the rows up
    /// to `iteration` (a crash may have written rows past the checkpoint), then append.
    pub fn resume(
        path: &Path,
        weight_columns: &[String],
        states: &[String],
        iteration: usize,
    ) -> Result<Self> {
        let text = std::fs::read_to_string(path).unwrap_or_default();
        let mut kept: Vec<&str> = Vec::new();
        for (i, line) in text.lines().enumerate() {
            let row_iteration = line.split(',').next().and_then(|v| v.parse::<usize>().ok());
            if i == 0 || row_iteration.is_some_and(|k| k <= iteration) {
                kept.push(line);
            }
        }
        let mut writer = Self::create(path, weight_columns, states)?;
        for line in kept.iter().skip(1) {
            writer.line(line)?;
        }
        Ok(writer)
    }

    /// Drop the rows after `iteration` (a stretch a rollback undid) and go
    /// on appending.
    pub fn truncate(&mut self, iteration: usize) -> Result<()> {
        self.flush()?;
        let (columns, states) = &self.names;
        *self = Self::resume(&self.path, columns, states, iteration)?;
        Ok(())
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
        let d = &report.diagnostics;
        let optional = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:e}"));
        line.push_str(&format!(
            ",{:e},{:e},{:e},{},{},{},{},{},{},{},{},{},{:e}",
            d.positive_share,
            d.mean_utility,
            report.mean_abs_h / d.mean_utility,
            optional(d.network_level),
            optional(d.prior_share),
            optional(d.floor_share),
            optional(d.integral_residual),
            optional(d.target_residual),
            optional(d.costate_residual),
            d.resets.exits,
            d.resets.episode_ends,
            report.rollbacks,
            report.rate_scale
        ));
        for count in &d.resets.exits_by_bound {
            line.push_str(&format!(",{count}"));
        }
        match &report.value_check {
            Some(c) => line.push_str(&format!(
                ",{:e},{:e},{:e},{:e},{},{:e},{}",
                c.median_ratio,
                c.quartiles[0],
                c.quartiles[1],
                c.mean_cost,
                optional(c.mean_cost_disturbed),
                c.mean_value,
                optional(c.worst_estimate)
            )),
            None => line.push_str(&",".repeat(CHECK.len())),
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
