//! The deviation figure: how far each robot's position in one run is from its position in
//! another (the ideal and the physics plant), over time.

use super::MAX_LABELLED_ROBOTS;
use super::data::sample_indices;
use super::kit::legend::layout;
use super::kit::panel::{Panel, TIME_DESC, draw_panel};
use super::kit::render::{Area, DrawResult};
use super::kit::scale::{auto_positive_axis, finite_span, fmt_num, linear_axis};
use super::kit::series::{coincidence_ranks, family_lines, reduce};
use super::kit::style::{DARK, FAMILY_SWATCH, Glyph, Line, Stroke, item, palette};

/// Draws the deviation `deviation[robot][sample]` at times `t[sample]` under `title`.
pub(super) fn deviation_figure(
    root: &Area<'_>,
    t: &[f64],
    deviation: &[Vec<f64>],
    title: &str,
) -> DrawResult {
    let n = deviation.len();
    let colours = palette(n);
    let idx = sample_indices(t.len());
    let sets: Vec<Vec<(f64, f64)>> = deviation
        .iter()
        .map(|dev| {
            idx.iter()
                .map(|&k| (t[k], dev[k]))
                .filter(|(a, b)| a.is_finite() && b.is_finite())
                .collect()
        })
        .collect();
    let values = || sets.iter().flatten().map(|p| p.1);
    let y = if values().all(|v| v >= 0.0) {
        auto_positive_axis(values())
    } else {
        linear_axis(values(), &[0.0])
    };
    let mut legend = Vec::new();
    let lines = if n > MAX_LABELLED_ROBOTS {
        let max = reduce(&sets, f64::max);
        let mut lines = family_lines(sets, &colours);
        legend.push(item(
            format!("robots 0–{} (each in its colour)", n - 1),
            Glyph::Line(Stroke::solid(FAMILY_SWATCH, 1)),
        ));
        legend.push(item("max over robots", Glyph::Line(Stroke::solid(DARK, 2))));
        lines.push(Line {
            pts: max,
            stroke: Stroke::solid(DARK, 2),
        });
        lines
    } else {
        let ranks = coincidence_ranks(&sets);
        sets.into_iter()
            .enumerate()
            .map(|(i, pts)| {
                let stroke = Stroke::ranked(colours[i], 2, ranks[i]);
                legend.push(item(format!("robot {i}"), Glyph::Line(stroke)));
                Line { pts, stroke }
            })
            .collect()
    };
    let t_span = finite_span(t.iter().copied()).unwrap_or((0.0, 1.0));
    let subtitle = format!(
        "distance between the positions of each robot in the two runs · {n} robots · t = {} … {} s",
        fmt_num(t_span.0),
        fmt_num(t_span.1),
    );
    let plot = layout(root, title, &subtitle, &legend)?;
    draw_panel(
        &plot,
        &Panel {
            caption: None,
            x_desc: TIME_DESC,
            y_desc: "position deviation (m)",
            x: t_span,
            y,
            lines: &lines,
        },
    )
}
