//! The frame of a figure: title, subtitle and the legend column beside the plot.

use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::render::{Area, DrawResult};
use super::style::{Dash, FONT, FRAME, Glyph, Item, LEGEND_SIZE, SUBTITLE_SIZE, TITLE_SIZE};

/// Height of a legend row, pixels.
const LEGEND_ROW: i32 = 26;
/// Space between the legend's frame and its rows, pixels.
const LEGEND_PAD: i32 = 12;
/// Width of a legend row's glyph, pixels.
const SWATCH: i32 = 38;

/// Draws the title, subtitle and legend; returns the area left for the plot(s).
pub(crate) fn layout<'a>(
    root: &Area<'a>,
    title: &str,
    subtitle: &str,
    legend: &[Item],
) -> DrawResult<Area<'a>> {
    let root = root.margin(10, 6, 6, 6);
    let body = root.titled(title, (FONT, TITLE_SIZE).into_font().color(&BLACK))?;
    let body = body.titled(
        subtitle,
        (FONT, SUBTITLE_SIZE)
            .into_font()
            .color(&RGBColor(80, 80, 80)),
    )?;
    let font: TextStyle = (FONT, LEGEND_SIZE).into_font().into();
    let mut label_w = 0u32;
    for it in legend {
        label_w = label_w.max(body.estimate_text_size(&it.label, &font)?.0);
    }
    let (w, _) = body.dim_in_pixel();
    let legend_w =
        (label_w as i32 + SWATCH + 10 + 2 * LEGEND_PAD + 12).clamp(150, w as i32 * 2 / 5);
    let (plot, leg) = body.split_horizontally(w as i32 - legend_w);
    draw_legend(&leg, legend, 20)?;
    Ok(plot)
}

/// Draws the legend's framed rows from `top` down; rows that do not fit are counted in a last
/// "… and N more" row.
fn draw_legend(area: &Area<'_>, items: &[Item], top: i32) -> DrawResult {
    if items.is_empty() {
        return Ok(());
    }
    let (w, h) = area.dim_in_pixel();
    let font = (FONT, LEGEND_SIZE)
        .into_font()
        .color(&BLACK)
        .pos(Pos::new(HPos::Left, VPos::Center));
    let max_rows = ((h as i32 - top - 2 * LEGEND_PAD) / LEGEND_ROW).max(1) as usize;
    let (shown, more) = if items.len() > max_rows {
        (max_rows - 1, items.len() - (max_rows - 1))
    } else {
        (items.len(), 0)
    };
    let rows = shown + usize::from(more > 0);
    let (x0, x1) = (2, w as i32 - 10);
    let y1 = top + 2 * LEGEND_PAD + LEGEND_ROW * rows as i32;
    area.draw(&Rectangle::new([(x0, top), (x1, y1)], WHITE.filled()))?;
    area.draw(&Rectangle::new(
        [(x0, top), (x1, y1)],
        FRAME.stroke_width(1),
    ))?;
    for (r, it) in items.iter().take(shown).enumerate() {
        let cy = top + LEGEND_PAD + LEGEND_ROW * r as i32 + LEGEND_ROW / 2;
        let gx = x0 + LEGEND_PAD;
        draw_glyph(area, &it.glyph, gx, cy)?;
        area.draw(&Text::new(
            it.label.clone(),
            (gx + SWATCH + 10, cy),
            font.clone(),
        ))?;
    }
    if more > 0 {
        let cy = top + LEGEND_PAD + LEGEND_ROW * shown as i32 + LEGEND_ROW / 2;
        area.draw(&Text::new(
            format!("… and {more} more"),
            (x0 + LEGEND_PAD, cy),
            font,
        ))?;
    }
    Ok(())
}

/// Draws a legend row's glyph, [`SWATCH`] wide, from `gx` on the row's centre line `cy`.
fn draw_glyph(area: &Area<'_>, glyph: &Glyph, gx: i32, cy: i32) -> DrawResult {
    match glyph {
        Glyph::Line(s) => {
            let pts = vec![(gx, cy), (gx + SWATCH, cy)];
            match s.dash {
                Dash::Solid => area.draw(&PathElement::new(pts, s.style()))?,
                Dash::Dashed => area.draw(&DashedPathElement::new(pts, 8, 5, s.style()))?,
                Dash::Dotted => area.draw(&DashedPathElement::new(pts, 2, 4, s.style()))?,
            }
        }
        Glyph::Marker { color, filled } => {
            let style = if *filled {
                color.filled()
            } else {
                color.stroke_width(2)
            };
            area.draw(&Circle::new((gx + SWATCH / 2, cy), 6, style))?;
        }
        Glyph::Patch { fill, border } => {
            let r = [(gx + 4, cy - 7), (gx + SWATCH - 4, cy + 7)];
            area.draw(&Rectangle::new(r, fill.filled()))?;
            area.draw(&Rectangle::new(r, border.stroke_width(1)))?;
        }
    }
    Ok(())
}
