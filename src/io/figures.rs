//! PNG figures: the tracking run (paper Fig. 4), the robustness sweep (Fig. 5)
//! and the learning curves (Figs. 2 and 3). Text uses the DejaVu Sans font
//! compiled into the binary, so figures render on a machine without fonts.

use std::path::Path;
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::{FontStyle, register_font};

use crate::evaluation::tracking::Trajectory;
use crate::foundation::error::{Error, Result};
use crate::io::run_dir::write_atomic;

static FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");
static REGISTER: Once = Once::new();

/// Figure size in pixels.
const SIZE: (u32, u32) = (1200, 900);

fn fail(path: &Path) -> impl Fn(String) -> Error + '_ {
    move |e| Error::io(path, format!("cannot draw the figure: {e}"))
}

/// A figure's drawing area: an RGB buffer in memory.
pub type Canvas<'a> = DrawingArea<BitMapBackend<'a>, Shift>;

/// Draw a `size` figure with `draw` and write it to `path` as a PNG: drawn
/// in memory, encoded by the `png` crate, written atomically, so a failed
/// figure leaves no half-made file. Text is in the bundled font.
pub fn png(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(&Canvas<'_>) -> Result<()>,
) -> Result<()> {
    REGISTER.call_once(|| {
        // The bundled file is a valid TrueType font; a failure would only show as missing text.
        let _ = register_font("sans-serif", FontStyle::Normal, FONT);
    });
    let err = fail(path);
    let mut pixels = vec![0u8; size.0 as usize * size.1 as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut pixels, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        draw(&root)?;
        root.present().map_err(|e| err(e.to_string()))?;
    }
    let mut encoded = Vec::new();
    let mut encoder = ::png::Encoder::new(&mut encoded, size.0, size.1);
    encoder.set_color(::png::ColorType::Rgb);
    encoder.set_depth(::png::BitDepth::Eight);
    encoder
        .write_header()
        .and_then(|mut writer| {
            writer.write_image_data(&pixels)?;
            writer.finish()
        })
        .map_err(|e| err(e.to_string()))?;
    write_atomic(path, &encoded)
}

/// A line to draw: points, colour, legend label, dashed or not.
pub struct Line<'a> {
    /// `(x, y)` points.
    pub points: Vec<(f64, f64)>,
    /// Colour.
    pub color: RGBColor,
    /// Legend label.
    pub label: &'a str,
    /// Dashed (references, exact answers).
    pub dashed: bool,
}

/// One panel: title, axis labels, lines.
pub struct Panel<'a> {
    /// Caption.
    pub title: String,
    /// X axis label, with unit.
    pub x_label: &'a str,
    /// Y axis label, with unit.
    pub y_label: &'a str,
    /// The lines.
    pub lines: Vec<Line<'a>>,
}

fn bounds(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    // A flat line (a zero disturbance) gets a span of its own.
    let pad = match hi > lo {
        true => (hi - lo) * 0.05,
        false => (lo.abs() * 0.1).max(1.0),
    };
    (lo - pad, hi + pad)
}

/// A tick label with as many decimals as the axis' span needs, no trailing
/// zeros, and no negative zero (`500`, not `500.0`; `0`, not `-0.0`).
fn tick(value: f64, span: f64) -> String {
    let decimals = if span > 0.0 && span.is_finite() {
        (1.0 - (span / 10.0).log10().floor()).clamp(0.0, 12.0) as usize
    } else {
        3
    };
    let text = format!("{value:.decimals$}");
    let text = if text.contains('.') {
        text.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        text
    };
    if text.parse::<f64>() == Ok(0.0) {
        "0".to_string()
    } else {
        text
    }
}

fn draw_panel(area: &Canvas<'_>, panel: &Panel, path: &Path) -> Result<()> {
    let err = fail(path);
    let points = || panel.lines.iter().flat_map(|l| l.points.iter());
    let ((x0, x1), (y0, y1)) = (bounds(points().map(|p| p.0)), bounds(points().map(|p| p.1)));
    let mut chart = ChartBuilder::on(area)
        .caption(&panel.title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(75)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|e| err(e.to_string()))?;
    chart
        .configure_mesh()
        .x_desc(panel.x_label)
        .y_desc(panel.y_label)
        .label_style(("sans-serif", 15))
        .x_label_formatter(&|v| tick(*v, x1 - x0))
        .y_label_formatter(&|v| tick(*v, y1 - y0))
        .axis_desc_style(("sans-serif", 17))
        .draw()
        .map_err(|e| err(e.to_string()))?;
    for line in &panel.lines {
        let style = line.color.stroke_width(2);
        let color = line.color;
        let series = if line.dashed {
            chart.draw_series(DashedLineSeries::new(
                line.points.iter().copied(),
                8,
                6,
                style,
            ))
        } else {
            chart.draw_series(LineSeries::new(line.points.iter().copied(), style))
        };
        // A line without a label (a controller's second start) has no
        // legend entry.
        if line.label.is_empty() {
            series.map_err(|e| err(e.to_string()))?;
            continue;
        }
        // The legend draws a dashed line dashed: two short strokes.
        let [first, second] = if line.dashed {
            [(0, 9), (15, 24)]
        } else {
            [(0, 12), (12, 24)]
        };
        series
            .map_err(|e| err(e.to_string()))?
            .label(line.label)
            .legend(move |(x, y)| {
                let stroke = |(a, b): (i32, i32)| {
                    PathElement::new(vec![(a, 0), (b, 0)], color.stroke_width(2))
                };
                EmptyElement::at((x, y)) + stroke(first) + stroke(second)
            });
    }
    chart
        .configure_series_labels()
        .label_font(("sans-serif", 15))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(|e| err(e.to_string()))?;
    Ok(())
}

/// Panels stacked vertically into one PNG.
pub fn panels(path: &Path, panels: &[Panel]) -> Result<()> {
    png(path, SIZE, |root| {
        let areas = root.split_evenly((panels.len(), 1));
        for (area, panel) in areas.iter().zip(panels) {
            draw_panel(area, panel, path)?;
        }
        Ok(())
    })
}

/// Panels in a grid of `columns`, row by row, each row 300 pixels high.
pub fn grid(path: &Path, panels: &[Panel], columns: usize) -> Result<()> {
    let columns = columns.clamp(1, panels.len().max(1));
    let rows = panels.len().div_ceil(columns).max(1);
    png(path, (SIZE.0, 300 * rows as u32), |root| {
        let areas = root.split_evenly((rows, columns));
        for (area, panel) in areas.iter().zip(panels) {
            draw_panel(area, panel, path)?;
        }
        Ok(())
    })
}

/// Line colours, one per controller.
pub const COLORS: [RGBColor; 6] = [BLUE, RED, GREEN, MAGENTA, CYAN, RGBColor(200, 120, 0)];

/// A file-name-safe form of a label: its letters and digits, lower case,
/// each run of anything else one `-` ("TPI seed 0 (run)": `tpi-seed-0-run`).
pub fn slug(label: &str) -> String {
    label
        .split(|c: char| !c.is_ascii_alphanumeric())
        .filter(|word| !word.is_empty())
        .map(str::to_ascii_lowercase)
        .collect::<Vec<_>>()
        .join("-")
}

/// Paper Fig. 4: the path against the reference, and the yaw and lateral errors.
pub fn tracking(path: &Path, t: &Trajectory, title: &str) -> Result<()> {
    let xy = |a: &[f64], b: &[f64]| a.iter().copied().zip(b.iter().copied()).collect::<Vec<_>>();
    let e_phi: Vec<f64> = t
        .psi
        .iter()
        .zip(&t.phi_ref)
        .map(|(a, b)| (a - b).to_degrees())
        .collect();
    let e_y: Vec<f64> = t.y.iter().zip(&t.y_ref).map(|(a, b)| a - b).collect();
    panels(
        path,
        &[
            Panel {
                title: format!(
                    "{title}: path (I_phi = {:.3} deg, I_y = {:.3} m)",
                    t.i_phi_degrees(),
                    t.i_y()
                ),
                x_label: "X [m]",
                y_label: "Y [m]",
                lines: vec![
                    Line {
                        points: xy(&t.x, &t.y_ref),
                        color: BLACK,
                        label: "reference y_ref",
                        dashed: true,
                    },
                    Line {
                        points: xy(&t.x, &t.y),
                        color: BLUE,
                        label: "vehicle Y",
                        dashed: false,
                    },
                ],
            },
            Panel {
                title: "yaw angle error".into(),
                x_label: "time [s]",
                y_label: "psi - phi_ref [deg]",
                lines: vec![Line {
                    points: xy(&t.time, &e_phi),
                    color: RED,
                    label: "psi - phi_ref",
                    dashed: false,
                }],
            },
            Panel {
                title: "lateral error".into(),
                x_label: "time [s]",
                y_label: "Y - y_ref [m]",
                lines: vec![Line {
                    points: xy(&t.time, &e_y),
                    color: RED,
                    label: "Y - y_ref",
                    dashed: false,
                }],
            },
        ],
    )
}

#[cfg(test)]
mod tests {
    use super::tick;

    #[test]
    fn ticks_are_integers_where_the_axis_counts_and_never_negative_zero() {
        assert_eq!(tick(500.0, 5000.0), "500");
        assert_eq!(tick(-10.0, 22.0), "-10");
        assert_eq!(tick(-0.0, 2.0), "0");
        assert_eq!(tick(-0.00001, 2.0), "0");
        assert_eq!(tick(0.022, 0.012), "0.022");
        assert_eq!(tick(2.5, 10.0), "2.5");
    }
}
