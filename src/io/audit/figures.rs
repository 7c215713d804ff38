//! An audit's figures: the gain against the amplitude, the worst
//! disturbance found and the states it drives, the maps of a 2-state
//! plant.

use std::path::Path;

use plotters::style::{BLACK, RGBColor};

use super::header::AuditHeader;
use crate::evaluation::audit::{ControllerAudit, StateMap};
use crate::foundation::error::{Error, Result};
use crate::io::figures::{self, COLORS, Line, Panel};

pub(super) fn gain_figure(
    path: &Path,
    header: &AuditHeader,
    audits: &[ControllerAudit],
) -> Result<()> {
    let amplitudes: Vec<f64> = audits[0].gains.iter().map(|g| g.amplitude).collect();
    let (first, last) = (amplitudes[0], amplitudes[amplitudes.len() - 1]);
    let flat = |y: f64| vec![(first.log10(), y), (last.log10(), y)];
    let labels: Vec<String> = audits
        .iter()
        .map(|a| match &a.norm {
            Some(n) => format!(
                "{} norm ({})",
                a.label,
                if n.exact { "exact" } else { "lin." }
            ),
            None => String::new(),
        })
        .collect();
    let mut lines = vec![Line {
        points: flat(header.gamma),
        color: BLACK,
        label: "gamma",
        dashed: true,
    }];
    for (i, a) in audits.iter().enumerate() {
        let color = COLORS[i % COLORS.len()];
        lines.push(Line {
            points: a
                .gains
                .iter()
                .filter(|g| g.gain.is_finite())
                .map(|g| (g.amplitude.log10(), g.gain_extrapolated.unwrap_or(g.gain)))
                .collect(),
            color,
            label: &a.label,
            dashed: false,
        });
        if let Some(n) = &a.norm {
            lines.push(Line {
                points: flat(n.value),
                color,
                label: &labels[i],
                dashed: true,
            });
        }
    }
    figures::panels(
        path,
        &[Panel {
            title: format!(
                "{}: attained L2 gain from the operating point (extrapolated in T)",
                header.experiment
            ),
            x_label: "log10 amplitude r = |w|_2",
            y_label: "g(r)",
            lines,
        }],
    )
}

pub(super) fn worst_figure(
    path: &Path,
    header: &AuditHeader,
    audit: &ControllerAudit,
) -> Result<()> {
    let Some(worst) = &audit.worst else {
        return Ok(());
    };
    let q = worst.disturbance.first().map_or(0, Vec::len);
    let names = &header.disturbances;
    let mut panels = vec![Panel {
        title: format!(
            "{}: the worst disturbance found from start {}",
            audit.label,
            worst.start + 1
        ),
        x_label: "t [s]",
        y_label: "disturbance",
        lines: (0..q)
            .map(|j| Line {
                points: worst
                    .time
                    .iter()
                    .zip(&worst.disturbance)
                    .map(|(t, w)| (*t, w[j]))
                    .collect(),
                color: COLORS[j % COLORS.len()],
                label: &names[j],
                dashed: false,
            })
            .collect(),
    }];
    panels.push(Panel {
        title: "the states it drives".into(),
        x_label: "t [s]",
        y_label: "state",
        lines: header
            .states
            .iter()
            .enumerate()
            .map(|(j, name)| Line {
                points: worst
                    .time
                    .iter()
                    .zip(&worst.states)
                    .map(|(t, x)| (*t, x[j]))
                    .collect(),
                color: COLORS[j % COLORS.len()],
                label: name,
                dashed: false,
            })
            .collect(),
    });
    figures::panels(path, &panels)
}

/// A colour from blue (low) through white to red (high).
fn heat(t: f64) -> RGBColor {
    let t = t.clamp(0.0, 1.0);
    let mix = |a: f64, b: f64, s: f64| (a + (b - a) * s).round() as u8;
    if t < 0.5 {
        let s = t / 0.5;
        RGBColor(
            mix(40.0, 255.0, s),
            mix(70.0, 255.0, s),
            mix(200.0, 255.0, s),
        )
    } else {
        let s = (t - 0.5) / 0.5;
        RGBColor(
            mix(255.0, 200.0, s),
            mix(255.0, 40.0, s),
            mix(255.0, 40.0, s),
        )
    }
}

/// The 2nd and 98th percentiles of `values`: colour limits that one far
/// corner's value does not flatten.
fn robust_range(mut values: Vec<f64>) -> (f64, f64) {
    values.retain(|v| v.is_finite());
    if values.is_empty() {
        return (0.0, 1.0);
    }
    values.sort_by(f64::total_cmp);
    let at = |p: f64| values[((values.len() - 1) as f64 * p).round() as usize];
    (at(0.02), at(0.98))
}

/// `audit-maps.png`: each map as a heat map with its colour bar, three to
/// a row; the `u` maps share one colour scale and the `V` maps another
/// (their 2nd to 98th percentiles, values beyond drawn at the ends), so
/// they compare at a glance.
pub(super) fn maps_figure(path: &Path, header: &AuditHeader, maps: &[StateMap]) -> Result<()> {
    use plotters::prelude::*;
    let err = |e: String| Error::io(path, format!("cannot draw the figure: {e}"));
    let cols = 3.min(maps.len());
    let rows = maps.len().div_ceil(cols);
    let size = (480 * cols as u32, 380 * rows as u32);
    let range = |value: bool| {
        robust_range(
            maps.iter()
                .filter(|m| m.value == value)
                .flat_map(|m| m.values.iter().flatten().copied())
                .collect(),
        )
    };
    let ranges = [range(false), range(true)];
    figures::png(path, size, |root| {
        for (area, map) in root.split_evenly((rows, cols)).iter().zip(maps) {
            let [x, y] = &map.axes;
            let (lo, hi) = ranges[usize::from(map.value)];
            let (width, _) = area.dim_in_pixel();
            let (left, bar) = area.split_horizontally(width.saturating_sub(90));
            let mut chart = ChartBuilder::on(&left)
                .caption(&map.title, ("sans-serif", 16))
                .margin(8)
                .x_label_area_size(35)
                .y_label_area_size(50)
                .build_cartesian_2d(x[0]..x[x.len() - 1], y[0]..y[y.len() - 1])
                .map_err(|e| err(e.to_string()))?;
            chart
                .configure_mesh()
                .x_desc(header.states[0].as_str())
                .y_desc(header.states[1].as_str())
                .disable_mesh()
                .draw()
                .map_err(|e| err(e.to_string()))?;
            let (dx, dy) = ((x[1] - x[0]) / 2.0, (y[1] - y[0]) / 2.0);
            let shade = |v: f64| heat(if hi > lo { (v - lo) / (hi - lo) } else { 0.5 });
            chart
                .draw_series(map.values.iter().enumerate().flat_map(|(j, row)| {
                    row.iter().enumerate().map(move |(i, v)| {
                        Rectangle::new(
                            [(x[i] - dx, y[j] - dy), (x[i] + dx, y[j] + dy)],
                            shade(*v).filled(),
                        )
                    })
                }))
                .map_err(|e| err(e.to_string()))?;
            // The colour bar: the scale from lo to hi, its ticks in the map's values.
            let top = if hi > lo { hi } else { lo + 1.0 };
            let mut scale = ChartBuilder::on(&bar)
                .margin_top(30)
                .margin_bottom(43)
                .margin_left(4)
                .set_label_area_size(LabelAreaPosition::Right, 60)
                .build_cartesian_2d(0.0..1.0, lo..top)
                .map_err(|e| err(e.to_string()))?;
            scale
                .configure_mesh()
                .disable_mesh()
                .disable_x_axis()
                .y_labels(5)
                .y_label_style(("sans-serif", 13))
                .y_label_formatter(&|v| crate::io::significant(*v, 3))
                .draw()
                .map_err(|e| err(e.to_string()))?;
            const STRIPS: usize = 60;
            let step = (top - lo) / STRIPS as f64;
            scale
                .draw_series((0..STRIPS).map(|k| {
                    let v = lo + step * k as f64;
                    Rectangle::new([(0.0, v), (1.0, v + step)], shade(v + step / 2.0).filled())
                }))
                .map_err(|e| err(e.to_string()))?;
        }
        Ok(())
    })
}
