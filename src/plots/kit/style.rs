//! The look shared by every figure: colours, the font family, line strokes and what a legend
//! row shows.

use plotters::prelude::*;

pub(crate) const GRID_LIGHT: RGBColor = RGBColor(242, 242, 242);
pub(crate) const GRID_BOLD: RGBColor = RGBColor(218, 218, 218);
pub(crate) const FRAME: RGBColor = RGBColor(110, 110, 110);
pub(crate) const GREY: RGBColor = RGBColor(150, 150, 150);
pub(crate) const DARK: RGBColor = RGBColor(30, 30, 30);
pub(crate) const BOUND_RED: RGBColor = RGBColor(200, 30, 30);
pub(crate) const MEAN_ORANGE: RGBColor = RGBColor(245, 130, 20);
pub(crate) const FONT: &str = "sans-serif";

/// The colours of `n` robots, pairwise distinct, as in the viewer ([`crate::palette`]).
pub(crate) fn palette(n: usize) -> Vec<RGBColor> {
    crate::palette::robot_colours(n)
        .into_iter()
        .map(|[r, g, b]| RGBColor(r, g, b))
        .collect()
}

/// The colours of `n` edges, as in the viewer ([`crate::palette::edge_colours`]).
pub(crate) fn edge_palette(n: usize) -> Vec<RGBColor> {
    crate::palette::edge_colours(n)
        .into_iter()
        .map(|[r, g, b]| RGBColor(r, g, b))
        .collect()
}

/// The legend swatch of a family of thin lines drawn each in its own colour.
pub(crate) const FAMILY_SWATCH: RGBColor = GREY;

#[derive(Clone, Copy, PartialEq)]
/// The dash pattern of a line.
pub(crate) enum Dash {
    Solid,
    Dashed,
    Dotted,
}

#[derive(Clone, Copy)]
/// How a line is drawn: colour, width in pixels, dash.
pub(crate) struct Stroke {
    pub(crate) color: RGBColor,
    pub(crate) width: u32,
    pub(crate) dash: Dash,
}

impl Stroke {
    pub(crate) fn solid(color: RGBColor, width: u32) -> Self {
        Self {
            color,
            width,
            dash: Dash::Solid,
        }
    }

    pub(crate) fn dashed(color: RGBColor, width: u32) -> Self {
        Self {
            color,
            width,
            dash: Dash::Dashed,
        }
    }

    /// The stroke of a labelled line in `color` that lies under `rank` earlier lines
    /// ([`coincidence_ranks`](super::series::coincidence_ranks)): solid when it lies on none,
    /// then dashed, then dotted (thinner from the fourth on), so a curve drawn exactly over
    /// another still shows both.
    pub(crate) fn ranked(color: RGBColor, width: u32, rank: usize) -> Self {
        let dash = match rank {
            0 => Dash::Solid,
            1 => Dash::Dashed,
            _ => Dash::Dotted,
        };
        // from the fourth on, thinner dots over the dots below, never a solid line over them all
        let width = if rank >= 3 { width.min(1) } else { width };
        Self { color, width, dash }
    }

    pub(crate) fn style(&self) -> ShapeStyle {
        self.color.stroke_width(self.width)
    }
}

/// What a legend row shows beside its label.
pub(crate) enum Glyph {
    Line(Stroke),
    Marker { color: RGBColor, filled: bool },
    Patch { fill: RGBColor, border: RGBColor },
}

/// A legend row: a glyph and its label.
pub(crate) struct Item {
    pub(crate) label: String,
    pub(crate) glyph: Glyph,
}

pub(crate) fn item(label: impl Into<String>, glyph: Glyph) -> Item {
    Item {
        label: label.into(),
        glyph,
    }
}

/// A line of a chart: its points and its stroke.
pub(crate) struct Line {
    pub(crate) pts: Vec<(f64, f64)>,
    pub(crate) stroke: Stroke,
}

// text sizes, pixels
pub(crate) const TITLE_SIZE: u32 = 26;
pub(crate) const SUBTITLE_SIZE: u32 = 17;
pub(crate) const LABEL_SIZE: u32 = 15;
pub(crate) const AXIS_DESC_SIZE: u32 = 18;
pub(crate) const LEGEND_SIZE: u32 = 16;
