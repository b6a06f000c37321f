//! Charts: a panel of time series (axes, grid, tick labels, lines) and the helpers every chart
//! of a figure shares.

use plotters::coord::ranged1d::{Ranged, ValueFormatter};
use plotters::prelude::*;

use super::render::{Area, DrawResult};
use super::scale::{YAxis, fmt_log_tick, fmt_num, padded};
use super::style::{
    AXIS_DESC_SIZE, Dash, FONT, FRAME, GRID_BOLD, GRID_LIGHT, LABEL_SIZE, Line, Stroke,
};

/// The x axis description of a time series.
pub(crate) const TIME_DESC: &str = "time t (s)";

/// A chart of lines over time.
pub(crate) struct Panel<'a> {
    /// Drawn above the panel when set.
    pub(crate) caption: Option<&'a str>,
    pub(crate) x_desc: &'a str,
    pub(crate) y_desc: &'a str,
    pub(crate) x: (f64, f64),
    pub(crate) y: YAxis,
    pub(crate) lines: &'a [Line],
}

/// A chart builder with the margins and label areas of every panel, `caption` above it.
pub(crate) fn chart_builder<'a, 'b>(
    area: &'a Area<'b>,
    caption: Option<&str>,
) -> ChartBuilder<'a, 'b, SVGBackend<'b>> {
    let mut b = ChartBuilder::on(area);
    b.margin(12)
        .margin_right(24)
        .x_label_area_size(52)
        .y_label_area_size(84);
    if let Some(c) = caption {
        b.caption(c, (FONT, AXIS_DESC_SIZE).into_font());
    }
    b
}

/// Draws `p` into `area`: axes, grid and its lines.
pub(crate) fn draw_panel(area: &Area<'_>, p: &Panel<'_>) -> DrawResult {
    let (x0, x1) = if p.x.1 > p.x.0 { p.x } else { padded(p.x, 0.0) };
    let mut b = chart_builder(area, p.caption);
    match p.y {
        YAxis::Linear(lo, hi) => {
            let chart = b.build_cartesian_2d(x0..x1, lo..hi)?;
            finish_panel(chart, p, f64::NEG_INFINITY)
        }
        YAxis::Log(lo, hi) => {
            let chart = b.build_cartesian_2d(x0..x1, (lo..hi).log_scale())?;
            finish_panel(chart, p, lo)
        }
    }
}

/// Tick labels of a linear axis over `range`: rounding noise around zero (`-1e-16`) shows as 0.
fn linear_ticks(range: std::ops::Range<f64>) -> impl Fn(&f64) -> String {
    let eps = 1e-9 * (range.end - range.start).abs();
    move |v: &f64| fmt_num(if v.abs() < eps { 0.0 } else { *v })
}

/// Draws the axes, their descriptions, tick labels and grid (`, log scale` on a log y axis).
pub(crate) fn configure_mesh<X, Y>(
    chart: &mut ChartContext<'_, SVGBackend<'_>, Cartesian2d<X, Y>>,
    x_desc: &str,
    y_desc: &str,
    y_log: bool,
) -> DrawResult
where
    X: Ranged<ValueType = f64> + ValueFormatter<f64>,
    Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    let x_fmt = linear_ticks(chart.x_range());
    let y_lin = linear_ticks(chart.y_range());
    let y_fmt = |v: &f64| if y_log { fmt_log_tick(*v) } else { y_lin(v) };
    let y_desc = if y_log {
        format!("{y_desc}, log scale")
    } else {
        y_desc.to_string()
    };
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .x_labels(10)
        .y_labels(8)
        .x_label_formatter(&x_fmt)
        .y_label_formatter(&y_fmt)
        .label_style((FONT, LABEL_SIZE).into_font())
        .axis_desc_style((FONT, AXIS_DESC_SIZE).into_font())
        .light_line_style(GRID_LIGHT)
        .bold_line_style(GRID_BOLD)
        .axis_style(FRAME)
        .draw()?;
    Ok(())
}

/// Draws the mesh and lines of a built chart; a log axis clamps values up to `floor`.
fn finish_panel<X, Y>(
    mut chart: ChartContext<'_, SVGBackend<'_>, Cartesian2d<X, Y>>,
    p: &Panel<'_>,
    floor: f64,
) -> DrawResult
where
    X: Ranged<ValueType = f64> + ValueFormatter<f64>,
    Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    configure_mesh(&mut chart, p.x_desc, p.y_desc, p.y.is_log())?;
    for l in p.lines {
        // a log axis has no place for zero (a deviation at t = 0): the line breaks there
        // instead of dropping to the axis; values above zero but below the floor sit on it
        let undefined = |y: f64| y.is_nan() || (p.y.is_log() && y <= 0.0);
        for piece in l.pts.split(|&(_, y)| undefined(y)) {
            let pts: Vec<(f64, f64)> = piece.iter().map(|&(x, y)| (x, y.max(floor))).collect();
            draw_line(&mut chart, &pts, l.stroke)?;
        }
    }
    Ok(())
}

/// Draws one line in stroke `s`; a single point as a dot.
pub(crate) fn draw_line<X, Y>(
    chart: &mut ChartContext<'_, SVGBackend<'_>, Cartesian2d<X, Y>>,
    pts: &[(f64, f64)],
    s: Stroke,
) -> DrawResult
where
    X: Ranged<ValueType = f64>,
    Y: Ranged<ValueType = f64>,
{
    match pts {
        [] => {}
        [p] => {
            chart.draw_series(std::iter::once(Circle::new(*p, 3, s.color.filled())))?;
        }
        _ => {
            let it = pts.iter().copied();
            match s.dash {
                Dash::Solid => {
                    chart.draw_series(LineSeries::new(it, s.style()))?;
                }
                Dash::Dashed => {
                    chart.draw_series(DashedLineSeries::new(it, 10, 6, s.style()))?;
                }
                Dash::Dotted => {
                    chart.draw_series(DashedLineSeries::new(it, 2, 5, s.style()))?;
                }
            }
        }
    }
    Ok(())
}
