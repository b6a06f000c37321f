//! Fig. 3: the formation error of each edge, `‖p_i − p_j‖ − d_ij`, over time; with a second
//! panel of its magnitude on a log axis when that spans decades.

use plotters::style::RGBColor;

use super::data::RunData;
use super::kit::legend::layout;
use super::kit::panel::{Panel, TIME_DESC, draw_panel};
use super::kit::render::{Area, DrawResult};
use super::kit::scale::{YAxis, auto_positive_axis, fmt_num, linear_axis};
use super::kit::series::{coincidence_ranks, family_lines, reduce};
use super::kit::style::{
    BOUND_RED, DARK, FAMILY_SWATCH, Glyph, Item, Line, Stroke, edge_palette, item,
};

/// The lines of the signed panel and of the magnitude panel.
type Lines = (Vec<Line>, Vec<Line>);

/// Draws Fig. 3 of the run `d`.
pub(super) fn figure3(root: &Area<'_>, d: &RunData<'_>) -> DrawResult {
    let edges = d.model.graph().edges();
    let sets: Vec<Vec<(f64, f64)>> = edges
        .iter()
        .map(|e| d.series(|k| (d.position(k, e.i) - d.position(k, e.j)).norm() - e.spacing))
        .collect();
    let abs_sets: Vec<Vec<(f64, f64)>> = sets
        .iter()
        .map(|s| s.iter().map(|&(t, v)| (t, v.abs())).collect())
        .collect();
    let abs_axis = auto_positive_axis(abs_sets.iter().flatten().map(|p| p.1));
    let signed_axis = linear_axis(sets.iter().flatten().map(|p| p.1), &[0.0]);
    let zero = Line {
        pts: vec![(d.t_span.0, 0.0), (d.t_span.1, 0.0)],
        stroke: Stroke::solid(RGBColor(60, 60, 60), 1),
    };

    let mut legend = Vec::new();
    let (mut signed, abs) = if d.many_edges() {
        summary_lines(sets, abs_sets, abs_axis.is_log(), &mut legend)
    } else {
        edge_lines(d, sets, abs_sets, &mut legend)
    };
    signed.insert(0, zero);
    let title = "Fig. 3 — formation error of each edge";
    let plot = layout(root, title, &d.subtitle(), &legend)?;
    if abs_axis.is_log() {
        draw_signed_and_magnitude(&plot, d, (signed, abs), signed_axis, abs_axis)
    } else {
        draw_panel(
            &plot,
            &Panel {
                caption: None,
                x_desc: TIME_DESC,
                y_desc: "formation error ‖p_i − p_j‖ − d_ij (m)",
                x: d.t_span,
                y: signed_axis,
                lines: &signed,
            },
        )
    }
}

/// Many edges: a thin shaded line per edge, with the max and min over edges (signed) and the
/// max over edges (magnitude) in bold; the legend names only the summaries.
fn summary_lines(
    sets: Vec<Vec<(f64, f64)>>,
    abs_sets: Vec<Vec<(f64, f64)>>,
    abs_is_log: bool,
    legend: &mut Vec<Item>,
) -> Lines {
    let n_edges = sets.len();
    let max = reduce(&sets, f64::max);
    let min = reduce(&sets, f64::min);
    let amax = reduce(&abs_sets, f64::max);
    let colours = edge_palette(n_edges);
    let mut signed = family_lines(sets, &colours);
    let mut abs = family_lines(abs_sets, &colours);
    legend.push(item(
        format!("each edge ({n_edges}, in its colour)"),
        Glyph::Line(Stroke::solid(FAMILY_SWATCH, 1)),
    ));
    legend.push(item(
        "max and min over edges",
        Glyph::Line(Stroke::solid(DARK, 2)),
    ));
    signed.push(Line {
        pts: max,
        stroke: Stroke::solid(DARK, 2),
    });
    signed.push(Line {
        pts: min,
        stroke: Stroke::solid(DARK, 2),
    });
    if abs_is_log {
        legend.push(item(
            "max |error| over edges",
            Glyph::Line(Stroke::solid(BOUND_RED, 2)),
        ));
    }
    abs.push(Line {
        pts: amax,
        stroke: Stroke::solid(BOUND_RED, 2),
    });
    (signed, abs)
}

/// Few edges: a line per edge in its own colour (dashed or dotted over a twin), each named
/// in the legend with its spacing.
fn edge_lines(
    d: &RunData<'_>,
    sets: Vec<Vec<(f64, f64)>>,
    abs_sets: Vec<Vec<(f64, f64)>>,
    legend: &mut Vec<Item>,
) -> Lines {
    let edges = d.model.graph().edges();
    let mut signed = Vec::new();
    let mut abs = Vec::new();
    let colours = edge_palette(edges.len());
    let ranks = coincidence_ranks(&sets);
    for (k, (e, (s, a))) in edges.iter().zip(sets.into_iter().zip(abs_sets)).enumerate() {
        let stroke = Stroke::ranked(colours[k], 2, ranks[k]);
        legend.push(item(
            format!("{}–{} (d = {} m)", e.i, e.j, fmt_num(e.spacing)),
            Glyph::Line(stroke),
        ));
        signed.push(Line { pts: s, stroke });
        abs.push(Line { pts: a, stroke });
    }
    (signed, abs)
}

/// The signed error above, its magnitude on a log axis below.
fn draw_signed_and_magnitude(
    plot: &Area<'_>,
    d: &RunData<'_>,
    (signed, mut abs): Lines,
    signed_axis: YAxis,
    abs_axis: YAxis,
) -> DrawResult {
    let (_, h) = plot.dim_in_pixel();
    let (top, bottom) = plot.split_vertically(h as i32 * 52 / 100);
    draw_panel(
        &top,
        &Panel {
            caption: None,
            x_desc: TIME_DESC,
            y_desc: "‖p_i − p_j‖ − d_ij (m)",
            x: d.t_span,
            y: signed_axis,
            lines: &signed,
        },
    )?;
    abs.retain(|l| !l.pts.is_empty());
    draw_panel(
        &bottom,
        &Panel {
            caption: None,
            x_desc: TIME_DESC,
            y_desc: "|‖p_i − p_j‖ − d_ij| (m)",
            x: d.t_span,
            y: abs_axis,
            lines: &abs,
        },
    )
}
