//! `tpi sweep collect`: the finished points of a sweep folder as one
//! `sweep.csv` (a row per point: its settings, its summary's figures, its
//! evaluations'), a table grouped over seeds (mean, spread, worst), and
//! figures of a metric against an axis, one line per group.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use plotters::style::RGBColor;

use super::point::{POINT_FILE, PointRecord};
use crate::app::run::SummaryFile;
use crate::foundation::error::{Error, Result};
use crate::io::figures::{Line, Panel, panels};
use crate::io::{read_json, write_atomic};

/// One finished point: its settings and its figures by column name.
#[derive(Debug, Clone)]
pub struct Row {
    /// Its index in the sweep.
    pub index: usize,
    /// Its folder's name.
    pub name: String,
    /// `(setting, value)` per axis.
    pub settings: Vec<(String, String)>,
    /// Its figures, by column name (missing where it has none).
    pub figures: BTreeMap<String, f64>,
}

/// Columns whose values are wall-clock times (they differ between runs of
/// the same point; everything else is the training's own numbers).
pub const TIMING: [&str; 2] = ["wall_seconds", "median_iteration_ms"];

/// Read every finished point in `folder` (its point folders may nest, as a
/// `folders` template makes them), in index order.
pub fn rows(folder: &Path) -> Result<Vec<Row>> {
    if !folder.is_dir() {
        return Err(Error::input(format!(
            "{}: no such sweep folder",
            folder.display()
        )));
    }
    let mut rows = Vec::new();
    for point in point_folders(folder, 3) {
        let record: PointRecord = read_json(&point.join(POINT_FILE))?;
        let summary = SummaryFile::read(&point)?;
        let mut figures = summary_figures(&summary);
        let e = &record.evaluations;
        for (slope, i_phi, i_y) in &e.eval {
            figures.insert(format!("i_phi_{slope}deg"), *i_phi);
            figures.insert(format!("i_y_{slope}deg"), *i_y);
        }
        if let Some(r) = &e.robustness {
            figures.insert("robust_max_i_phi".into(), r.max_i_phi);
            figures.insert("robust_max_i_y".into(), r.max_i_y);
            figures.insert("robust_off_road".into(), r.off_road as f64);
            figures.insert("robust_dt".into(), r.dt);
            figures.insert("robust_step_change".into(), r.step_change);
        }
        if let Some(a) = &e.audit {
            figures.insert("audit_j_zero".into(), a.j_zero);
            figures.insert("audit_sup_j_mean".into(), a.j_worst_mean);
            figures.insert("audit_sup_j_max".into(), a.j_worst_max);
            figures.insert("audit_unbounded".into(), a.unbounded as f64);
        }
        rows.push(Row {
            index: record.index,
            name: record.name,
            settings: record.settings,
            figures,
        });
    }
    if rows.is_empty() {
        return Err(Error::input(format!(
            "{}: no finished point (no `{POINT_FILE}` below it); run the sweep first (`tpi sweep run FILE`)",
            folder.display()
        )));
    }
    rows.sort_by_key(|r| r.index);
    Ok(rows)
}

/// The folders below `folder`, down to `depth`, that hold a finished point.
fn point_folders(folder: &Path, depth: usize) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(folder) else {
        return Vec::new();
    };
    let mut found = Vec::new();
    for path in entries.filter_map(|e| e.ok()).map(|e| e.path()) {
        if path.join(POINT_FILE).is_file() {
            found.push(path);
        } else if depth > 1 && path.is_dir() {
            found.extend(point_folders(&path, depth - 1));
        }
    }
    found
}

/// The summary's numbers: losses, time, the verdict and value check, the
/// errors against an exact answer where there is one. A number JSON could
/// not hold (NaN, infinite) is left out, as a missing one is.
fn summary_figures(s: &SummaryFile) -> BTreeMap<String, f64> {
    let mut f = BTreeMap::new();
    let mut put = |name: &str, v: Option<f64>| {
        if let Some(v) = v.filter(|v| v.is_finite()) {
            f.insert(name.to_string(), v);
        }
    };
    let flag = |b: bool| Some(f64::from(u8::from(b)));
    let (check, verdict) = (&s.value_check, &s.verdict);
    put("iterations", Some(s.iterations as f64));
    put("wall_seconds", Some(s.wall_seconds));
    put("median_iteration_ms", Some(s.median_iteration_ms));
    put("final_mean_abs_h", Some(s.final_mean_abs_h));
    put("final_mean_h", Some(s.final_mean_h));
    put("settled", flag(verdict.settled));
    put("calibrated", flag(verdict.calibrated));
    put("check_median_ratio", Some(check.median_ratio));
    put("check_cost", Some(check.mean_cost));
    put("check_worst_estimate", check.worst_estimate);
    put("start_worst_estimate", verdict.worst_estimate.map(|w| w[1]));
    put("check_step_change", Some(s.value_check_step.change));
    put("rollbacks", Some(s.rollbacks.len() as f64));
    let riccati = s.riccati.as_ref();
    put("theta_rel_error", riccati.map(|r| r.theta_rel_error));
    put("eta_rel_error", riccati.map(|r| r.eta_rel_error));
    let exact = s.exact.as_ref();
    put("exact_u_relative_rms", exact.map(|e| e.u_relative_rms));
    put("exact_v_relative_rms", exact.map(|e| e.v_relative_rms));
    put("exact_w_relative_rms", exact.and_then(|e| e.w_relative_rms));
    f
}

/// Every figure column any row has, in order.
fn columns(rows: &[Row]) -> Vec<String> {
    let mut all: Vec<String> = rows
        .iter()
        .flat_map(|r| r.figures.keys().cloned())
        .collect();
    all.sort();
    all.dedup();
    all
}

/// `sweep.csv`: index, name, the axes, every figure (empty where missing).
pub fn csv(rows: &[Row]) -> String {
    let axes: Vec<&str> = rows[0].settings.iter().map(|(k, _)| k.as_str()).collect();
    let columns = columns(rows);
    let mut out = String::from("index,point");
    for c in axes
        .iter()
        .copied()
        .chain(columns.iter().map(String::as_str))
    {
        out.push(',');
        out.push_str(c);
    }
    out.push('\n');
    for r in rows {
        let _ = write!(out, "{},{}", r.index, r.name);
        for (_, v) in &r.settings {
            let _ = write!(out, ",{v}");
        }
        for c in &columns {
            match r.figures.get(c) {
                Some(v) => {
                    let _ = write!(out, ",{v:e}");
                }
                None => out.push(','),
            }
        }
        out.push('\n');
    }
    out
}

/// A row's group: `setting=value` of every setting but `seed` and those in
/// `also`, or `none` where that leaves nothing.
fn group_label(row: &Row, also: &[&str], none: &str) -> String {
    let label: Vec<String> = row
        .settings
        .iter()
        .filter(|(k, _)| k != "seed" && !also.contains(&k.as_str()))
        .map(|(k, v)| format!("{k}={v}"))
        .collect();
    match label.is_empty() {
        true => none.to_string(),
        false => label.join(", "),
    }
}

/// The rows grouped by every setting but `seed`: the group's label and rows.
pub fn groups(rows: &[Row]) -> Vec<(String, Vec<&Row>)> {
    let mut groups: Vec<(String, Vec<&Row>)> = Vec::new();
    for r in rows {
        let label = group_label(r, &[], "all");
        match groups.iter_mut().find(|(l, _)| *l == label) {
            Some((_, members)) => members.push(r),
            None => groups.push((label, vec![r])),
        }
    }
    groups
}

/// Mean, standard deviation and worst (largest) of `values`.
fn stats(values: &[f64]) -> (f64, f64, f64) {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
    (
        mean,
        var.sqrt(),
        values.iter().copied().fold(f64::NEG_INFINITY, f64::max),
    )
}

/// The table for stdout: per group, per figure, mean ± spread (worst) over
/// its points (its seeds).
pub fn table(rows: &[Row]) -> String {
    let columns = columns(rows);
    let mut out = String::new();
    for (label, members) in groups(rows) {
        let _ = writeln!(out, "{label} ({} points)", members.len());
        for c in &columns {
            let values: Vec<f64> = members
                .iter()
                .filter_map(|r| r.figures.get(c).copied())
                .collect();
            if values.is_empty() {
                continue;
            }
            let (mean, spread, worst) = stats(&values);
            let _ = writeln!(
                out,
                "  {c:<22} {mean:>12.5e} ± {spread:<11.3e} (worst {worst:.5e})"
            );
        }
    }
    out
}

/// `metric` against the numeric axis `axis`, a line per group of the other
/// settings (the mean over seeds where a point has several), into `path`.
pub fn figure(rows: &[Row], metric: &str, axis: &str, path: &Path) -> Result<()> {
    if !rows.iter().any(|r| r.figures.contains_key(metric)) {
        return Err(Error::input(format!(
            "--figure `{metric}:{axis}`: no point has `{metric}` (columns: {})",
            columns(rows).join(", ")
        )));
    }
    let value_of = |r: &Row| -> Option<f64> {
        r.settings
            .iter()
            .find(|(k, _)| k == axis)
            .and_then(|(_, v)| v.parse::<f64>().ok())
    };
    if rows.iter().any(|r| value_of(r).is_none()) {
        return Err(Error::input(format!(
            "--figure `{metric}:{axis}`: `{axis}` is not a numeric axis of this sweep (axes: {})",
            rows[0]
                .settings
                .iter()
                .map(|(k, _)| k.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        )));
    }
    // Groups of everything but the axis and the seed.
    let mut lines: Vec<(String, BTreeMap<u64, Vec<f64>>)> = Vec::new();
    for r in rows {
        let Some(y) = r.figures.get(metric) else {
            continue;
        };
        let label = group_label(r, &[axis], metric);
        let x = value_of(r).expect("checked above");
        let entry = match lines.iter_mut().position(|(l, _)| *l == label) {
            Some(i) => &mut lines[i].1,
            None => {
                lines.push((label, BTreeMap::new()));
                &mut lines.last_mut().expect("just pushed").1
            }
        };
        entry.entry(x.to_bits()).or_default().push(*y);
    }
    const COLORS: [RGBColor; 6] = [
        RGBColor(31, 119, 180),
        RGBColor(214, 39, 40),
        RGBColor(44, 160, 44),
        RGBColor(148, 103, 189),
        RGBColor(255, 127, 14),
        RGBColor(23, 190, 207),
    ];
    let drawn: Vec<Line> = lines
        .iter()
        .enumerate()
        .map(|(i, (label, by_x))| {
            let mut points: Vec<(f64, f64)> = by_x
                .iter()
                .map(|(x, ys)| (f64::from_bits(*x), ys.iter().sum::<f64>() / ys.len() as f64))
                .collect();
            points.sort_by(|a, b| a.0.total_cmp(&b.0));
            Line {
                points,
                color: COLORS[i % COLORS.len()],
                label: label.as_str(),
                dashed: false,
            }
        })
        .collect();
    // Against the seed itself, or with one seed, nothing is averaged.
    let averaged = lines
        .iter()
        .any(|(_, by_x)| by_x.values().any(|ys| ys.len() > 1));
    let over = if averaged { " (mean over seeds)" } else { "" };
    panels(
        path,
        &[Panel {
            title: format!("{metric} against {axis}{over}"),
            x_label: axis,
            y_label: metric,
            lines: drawn,
        }],
    )
}

/// Collect `folder`: write `sweep.csv` (and each figure `METRIC:AXIS` as
/// `METRIC-vs-AXIS.png`); the table and the files written.
pub fn collect(folder: &Path, figures: &[String]) -> Result<(String, Vec<PathBuf>)> {
    let rows = rows(folder)?;
    let mut written = vec![folder.join("sweep.csv")];
    write_atomic(&written[0], csv(&rows).as_bytes())?;
    for spec in figures {
        let Some((metric, axis)) = spec.split_once(':') else {
            return Err(Error::input(format!(
                "--figure `{spec}`: expected METRIC:AXIS, e.g. final_mean_abs_h:gamma"
            )));
        };
        let path = folder.join(format!("{metric}-vs-{axis}.png"));
        figure(&rows, metric, axis, &path)?;
        written.push(path);
    }
    Ok((table(&rows), written))
}
