//! Fig. 2: the tracking error of each leader robot, the distance to its virtual leader, over
//! time.

use plotters::style::WHITE;

use super::data::RunData;
use super::kit::legend::layout;
use super::kit::panel::{Panel, TIME_DESC, draw_panel};
use super::kit::render::{Area, DrawResult};
use super::kit::scale::auto_positive_axis;
use super::kit::series::{coincidence_ranks, family_lines, reduce};
use super::kit::style::{DARK, FAMILY_SWATCH, Glyph, Line, Stroke, item};

/// Draws Fig. 2 of the run `d`.
pub(super) fn figure2(root: &Area<'_>, d: &RunData<'_>) -> DrawResult {
    let model = d.model;
    let many = d.many_leaders();
    let sets: Vec<Vec<(f64, f64)>> = model
        .leader_robots()
        .iter()
        .enumerate()
        .map(|(j, &i)| d.series(|k| (d.position(k, i) - d.rec.leaders[k][j].position).norm()))
        .collect();
    let y = auto_positive_axis(sets.iter().flatten().map(|p| p.1));
    let mut legend = Vec::new();
    let lines = if many {
        let max = reduce(&sets, f64::max);
        let colours: Vec<_> = model.leader_robots().iter().map(|&i| d.colour(i)).collect();
        let mut lines = family_lines(sets, &colours);
        legend.push(item(
            format!("each leader robot ({}, in its colour)", lines.len()),
            Glyph::Line(Stroke::solid(FAMILY_SWATCH, 1)),
        ));
        legend.push(item(
            "max over leader robots",
            Glyph::Line(Stroke::solid(DARK, 2)),
        ));
        lines.push(Line {
            pts: max,
            stroke: Stroke::solid(DARK, 2),
        });
        lines
    } else {
        let ranks = coincidence_ranks(&sets);
        model
            .leader_robots()
            .iter()
            .zip(sets)
            .zip(ranks)
            .map(|((&i, pts), rank)| {
                let stroke = Stroke::ranked(d.colour(i), 2, rank);
                legend.push(item(format!("robot {i}"), Glyph::Line(stroke)));
                Line { pts, stroke }
            })
            .collect()
    };
    if model.leader_robots().is_empty() {
        legend.push(item(
            "no leader robots",
            Glyph::Line(Stroke::solid(WHITE, 1)),
        ));
    }
    let title = "Fig. 2 — tracking error of the leader robots";
    let plot = layout(root, title, &d.subtitle(), &legend)?;
    draw_panel(
        &plot,
        &Panel {
            caption: None,
            x_desc: TIME_DESC,
            y_desc: "tracking error |p_i − p_ri| (m)",
            x: d.t_span,
            y,
            lines: &lines,
        },
    )
}
