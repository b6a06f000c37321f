//! Figures of a run, as PNG or SVG: the paper's Figs. 1–3 (trajectories, tracking error, formation error),
//! the parameter estimates, and the ideal-vs-physics position deviation.
//!
//! Every figure is [`FIGURE_SIZE`] pixels on a white background, with a title, labelled axes with
//! units and a legend beside the plot (never on top of the data). Robot `i` has the same colour
//! in every figure. A y axis is logarithmic when the data span more than two decades, linear
//! otherwise; a log axis never shows zero or negative values.
//!
//! Large formations (more than [`MAX_LABELLED_ROBOTS`] robots or [`MAX_LABELLED_EDGES`] edges)
//! are drawn as thin lines of one colour family (shade = index) with a bold summary line
//! ("max over edges", "mean over robots"), and only the summary is named in the legend, so a
//! 1000-robot run gives a readable figure quickly. Long recordings are thinned to at most
//! [`MAX_POINTS_PER_LINE`] points per line.
//!
//! Every figure is drawn as SVG with plotters; a PNG is that SVG rasterised by resvg, so lines
//! and text are anti-aliased. Text is measured and drawn with a font shipped in the crate
//! (DejaVu Sans), so no system font, fontconfig or freetype is needed. Each file is written as
//! `NAME.partial.EXT` beside its final place and renamed when complete, so a reader never sees
//! half a figure.

use std::path::{Path, PathBuf};

use nalgebra::Vector2;
use plotters::coord::Shift;
use plotters::coord::ranged1d::{Ranged, ValueFormatter};
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::app::MemoryObserver;
use crate::plant::RobotModel;
use crate::scenario::Model;
use crate::shape::ShapeKind;

/// Width and height of every figure, pixels.
pub const FIGURE_SIZE: (u32, u32) = (1200, 800);
/// Above this many robots (or leaders) lines are drawn as one colour family with a summary.
pub const MAX_LABELLED_ROBOTS: usize = 12;
/// Above this many edges lines are drawn as one colour family with a summary.
pub const MAX_LABELLED_EDGES: usize = 30;
/// Longer recordings are thinned (evenly, last sample kept) to this many points per line.
pub const MAX_POINTS_PER_LINE: usize = 2000;

/// File name of the trajectories figure (paper Fig. 1).
pub const FIGURE1_FILE: &str = "figure1_trajectories.png";
/// File name of the tracking-error figure (paper Fig. 2).
pub const FIGURE2_FILE: &str = "figure2_tracking_error.png";
/// File name of the formation-error figure (paper Fig. 3).
pub const FIGURE3_FILE: &str = "figure3_formation_error.png";
/// File name of the parameter-estimates figure.
pub const PARAMETERS_FILE: &str = "parameter_estimates.png";

/// Why a figure could not be written. Every variant names the file concerned.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PlotError {
    /// Creating the folder or renaming the finished file failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// Drawing or encoding the image failed (fonts missing, disk full, folder missing, ...).
    #[error("{}: cannot draw the figure: {message}", path.display())]
    Draw {
        /// The figure's file.
        path: PathBuf,
        /// The plotting library's message.
        message: String,
    },
    /// The inputs cannot make this figure (no samples, lengths that disagree, not a `.png`).
    #[error("{}: nothing sensible to plot: {reason}", path.display())]
    Data {
        /// The figure's file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
}

/// The file format of a figure.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum PlotFormat {
    /// An anti-aliased PNG image of [`FIGURE_SIZE`] pixels.
    #[default]
    Png,
    /// A vector image (SVG) of the same layout, for print.
    Svg,
}

impl PlotFormat {
    /// The file extension, without the dot.
    pub fn extension(self) -> &'static str {
        match self {
            Self::Png => "png",
            Self::Svg => "svg",
        }
    }

    /// The format a file extension names (case-insensitive), if any.
    pub fn from_extension(ext: &str) -> Option<Self> {
        [Self::Png, Self::Svg]
            .into_iter()
            .find(|f| ext.eq_ignore_ascii_case(f.extension()))
    }
}

/// Writes the four figures of a run into `dir` as PNG; see [`write_run_plots_as`].
pub fn write_run_plots(
    model: &Model,
    rec: &MemoryObserver,
    dir: &Path,
) -> Result<Vec<PathBuf>, PlotError> {
    write_run_plots_as(model, rec, dir, PlotFormat::Png)
}

/// Writes the four figures of a run into `dir` (created if missing): [`FIGURE1_FILE`],
/// [`FIGURE2_FILE`], [`FIGURE3_FILE`] and [`PARAMETERS_FILE`] (with the extension of `format`),
/// and returns their paths in that order.
///
/// `rec` must be a recording of a run of `model` (same robots and leaders at every sample).
pub fn write_run_plots_as(
    model: &Model,
    rec: &MemoryObserver,
    dir: &Path,
    format: PlotFormat,
) -> Result<Vec<PathBuf>, PlotError> {
    std::fs::create_dir_all(dir).map_err(|source| PlotError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let data = RunData::new(model, rec).map_err(|reason| PlotError::Data {
        path: dir.to_path_buf(),
        reason,
    })?;
    let figures: [(&str, FigureFn); 4] = [
        (FIGURE1_FILE, figure1),
        (FIGURE2_FILE, figure2),
        (FIGURE3_FILE, figure3),
        (PARAMETERS_FILE, parameters),
    ];
    figures
        .iter()
        .map(|(name, draw)| {
            let path = dir.join(name).with_extension(format.extension());
            render(&path, |root| draw(root, &data))
        })
        .collect()
}

/// Writes a figure of the position deviation (m) of each robot over time to `path` (a `.png`
/// or `.svg` file in an existing folder): `deviation[robot][sample]` at times `t[sample]` (s), e.g. the
/// distance between a robot's positions under the ideal and the physics plant. Returns `path`.
pub fn write_deviation_plot(
    path: &Path,
    t: &[f64],
    deviation: &[Vec<f64>],
    title: &str,
) -> Result<PathBuf, PlotError> {
    let data_err = |reason: String| PlotError::Data {
        path: path.to_path_buf(),
        reason,
    };
    if t.is_empty() {
        return Err(data_err("no samples (t is empty)".into()));
    }
    if deviation.is_empty() {
        return Err(data_err("no robots (deviation is empty)".into()));
    }
    if let Some((i, d)) = deviation
        .iter()
        .enumerate()
        .find(|(_, d)| d.len() != t.len())
    {
        return Err(data_err(format!(
            "robot {i} has {} samples but t has {}",
            d.len(),
            t.len()
        )));
    }
    render(path, |root| deviation_figure(root, t, deviation, title))
}

// ---------------------------------------------------------------------------------------------
// Rendering into a file, atomically

type Area<'a> = DrawingArea<SVGBackend<'a>, Shift>;
type DrawResult<T = ()> = Result<T, Box<dyn std::error::Error + Send + Sync>>;
/// Draws one figure of a run.
type FigureFn = fn(&Area<'_>, &RunData<'_>) -> DrawResult;

/// `dir/stem.partial.EXT` for `dir/stem.EXT`, and the format that `EXT` names.
fn partial_file(path: &Path) -> Result<(PathBuf, PlotFormat), PlotError> {
    let format = path
        .extension()
        .and_then(|e| e.to_str())
        .and_then(PlotFormat::from_extension);
    let (Some(stem), Some(format)) = (path.file_stem(), format) else {
        return Err(PlotError::Data {
            path: path.to_path_buf(),
            reason: "figures are PNG or SVG images: the file name must end in .png or .svg".into(),
        });
    };
    let mut name = stem.to_owned();
    name.push(format!(".partial.{}", format.extension()));
    Ok((path.with_file_name(name), format))
}

/// The font of every figure's text, shipped with the crate (`assets/fonts`, DejaVu Sans, with
/// its licence), so that drawing needs no system fonts, fontconfig or freetype.
const FONT_DATA: &[u8] = include_bytes!("../assets/fonts/DejaVuSans.ttf");
/// The family name inside [`FONT_DATA`].
const FONT_FAMILY: &str = "DejaVu Sans";

/// Registers [`FONT_DATA`] as plotters' [`FONT`] (once per process); plotters measures text
/// with it while laying a figure out.
fn register_font() -> Result<(), String> {
    static REGISTERED: std::sync::OnceLock<Result<(), String>> = std::sync::OnceLock::new();
    REGISTERED
        .get_or_init(|| {
            plotters::style::register_font(FONT, FontStyle::Normal, FONT_DATA)
                .map_err(|_| "the shipped font DejaVuSans.ttf cannot be read".to_string())
        })
        .clone()
}

/// Options for turning a figure's SVG into pixels: only the shipped font, as `sans-serif`.
fn raster_options() -> &'static resvg::usvg::Options<'static> {
    static OPTIONS: std::sync::OnceLock<resvg::usvg::Options<'static>> = std::sync::OnceLock::new();
    OPTIONS.get_or_init(|| {
        let mut o = resvg::usvg::Options {
            font_family: FONT_FAMILY.into(),
            ..Default::default()
        };
        let db = o.fontdb_mut();
        db.load_font_data(FONT_DATA.to_vec());
        db.set_sans_serif_family(FONT_FAMILY);
        o
    })
}

/// A figure's SVG text as an anti-aliased PNG of [`FIGURE_SIZE`].
fn rasterise(svg: &str) -> Result<Vec<u8>, String> {
    let tree = resvg::usvg::Tree::from_str(svg, raster_options()).map_err(|e| e.to_string())?;
    let (w, h) = FIGURE_SIZE;
    let mut pixmap = resvg::tiny_skia::Pixmap::new(w, h)
        .ok_or_else(|| "cannot allocate the image".to_string())?;
    pixmap.fill(resvg::tiny_skia::Color::WHITE);
    resvg::render(
        &tree,
        resvg::tiny_skia::Transform::identity(),
        &mut pixmap.as_mut(),
    );
    pixmap.encode_png().map_err(|e| e.to_string())
}

/// Draws a white [`FIGURE_SIZE`] figure with `draw` as SVG, writes it (as SVG, or rasterised
/// to PNG, by `path`'s extension) into the partial file, then renames it into place.
fn render(path: &Path, draw: impl FnOnce(&Area<'_>) -> DrawResult) -> Result<PathBuf, PlotError> {
    let (partial, format) = partial_file(path)?;
    let draw_err = |message: String| PlotError::Draw {
        path: path.to_path_buf(),
        message,
    };
    register_font().map_err(draw_err)?;
    let mut svg = String::new();
    (|| -> DrawResult {
        let root = SVGBackend::with_string(&mut svg, FIGURE_SIZE).into_drawing_area();
        root.fill(&WHITE)?;
        draw(&root)?;
        root.present()?;
        Ok(())
    })()
    .map_err(|e| draw_err(e.to_string()))?;
    let bytes = match format {
        PlotFormat::Svg => svg.into_bytes(),
        PlotFormat::Png => rasterise(&svg).map_err(draw_err)?,
    };
    let written = std::fs::write(&partial, bytes).and_then(|()| std::fs::rename(&partial, path));
    written.map_err(|source| {
        // best effort: the partial file may not exist at all
        let _ = std::fs::remove_file(&partial);
        PlotError::Io {
            path: path.to_path_buf(),
            source,
        }
    })?;
    Ok(path.to_path_buf())
}

// ---------------------------------------------------------------------------------------------
// The run's data, checked once

struct RunData<'a> {
    model: &'a Model,
    rec: &'a MemoryObserver,
    /// Samples drawn (all, or evenly thinned).
    idx: Vec<usize>,
    /// (t_first, t_last), s.
    t_span: (f64, f64),
    /// Robot `i`'s colour.
    colours: Vec<RGBColor>,
}

impl<'a> RunData<'a> {
    fn new(model: &'a Model, rec: &'a MemoryObserver) -> Result<Self, String> {
        let n_t = rec.t.len();
        if n_t == 0 {
            return Err("the recording has no samples".into());
        }
        let (n, n_l) = (model.len(), model.leader_robots.len());
        for (what, len) in [
            ("robot", rec.robots.len()),
            ("estimate", rec.theta_hat.len()),
            ("leader", rec.leaders.len()),
        ] {
            if len != n_t {
                return Err(format!("{len} {what} samples but {n_t} times"));
            }
        }
        for k in 0..n_t {
            if rec.robots[k].len() != n || rec.theta_hat[k].len() != n {
                return Err(format!(
                    "sample {k} has {} robots and {} estimates; the scenario has {n} robots",
                    rec.robots[k].len(),
                    rec.theta_hat[k].len()
                ));
            }
            if rec.leaders[k].len() != n_l {
                return Err(format!(
                    "sample {k} has {} virtual leaders; the scenario has {n_l}",
                    rec.leaders[k].len()
                ));
            }
        }
        if model.leader_robots.iter().any(|&i| i >= n) {
            return Err("a virtual leader names a robot that does not exist".into());
        }
        let t_span = finite_span(rec.t.iter().copied()).unwrap_or((0.0, 0.0));
        Ok(Self {
            model,
            rec,
            idx: sample_indices(n_t),
            t_span,
            colours: palette(n),
        })
    }

    fn colour(&self, i: usize) -> RGBColor {
        self.colours[i]
    }

    fn t_end(&self) -> f64 {
        self.rec.t.last().copied().unwrap_or(0.0)
    }

    fn many_robots(&self) -> bool {
        self.model.len() > MAX_LABELLED_ROBOTS
    }

    fn many_leaders(&self) -> bool {
        self.model.leader_robots.len() > MAX_LABELLED_ROBOTS
    }

    fn many_edges(&self) -> bool {
        self.model.graph.edges().len() > MAX_LABELLED_EDGES
    }

    /// `(t, f(k))` over the drawn samples, non-finite values dropped.
    fn series(&self, f: impl Fn(usize) -> f64) -> Vec<(f64, f64)> {
        self.idx
            .iter()
            .map(|&k| (self.rec.t[k], f(k)))
            .filter(|(t, v)| t.is_finite() && v.is_finite())
            .collect()
    }

    fn position(&self, k: usize, i: usize) -> Vector2<f64> {
        self.rec.robots[k][i].position
    }

    fn subtitle(&self) -> String {
        format!(
            "scenario {} · {} robots, {} edges, {} virtual leaders · t = {} … {} s",
            self.model.name,
            self.model.len(),
            self.model.graph.edges().len(),
            self.model.leader_robots.len(),
            fmt_num(self.t_span.0),
            fmt_num(self.t_span.1),
        )
    }
}

/// Indices of at most [`MAX_POINTS_PER_LINE`] evenly spread samples, first and last included.
fn sample_indices(n: usize) -> Vec<usize> {
    if n <= MAX_POINTS_PER_LINE {
        return (0..n).collect();
    }
    let stride = n.div_ceil(MAX_POINTS_PER_LINE - 1);
    let mut v: Vec<usize> = (0..n).step_by(stride).collect();
    if v.last() != Some(&(n - 1)) {
        v.push(n - 1);
    }
    v
}

// ---------------------------------------------------------------------------------------------
// Styles

const GRID_LIGHT: RGBColor = RGBColor(242, 242, 242);
const GRID_BOLD: RGBColor = RGBColor(218, 218, 218);
const FRAME: RGBColor = RGBColor(110, 110, 110);
const GREY: RGBColor = RGBColor(150, 150, 150);
const DARK: RGBColor = RGBColor(30, 30, 30);
const BOUND_RED: RGBColor = RGBColor(200, 30, 30);
const MEAN_ORANGE: RGBColor = RGBColor(245, 130, 20);
const FONT: &str = "sans-serif";

/// The colours of `n` robots (or edges), pairwise distinct ([`crate::palette`]).
fn palette(n: usize) -> Vec<RGBColor> {
    crate::palette::robot_colours(n)
        .into_iter()
        .map(|[r, g, b]| RGBColor(r, g, b))
        .collect()
}

/// Shade `i` of `n` in a blue family, light (158, 202, 225) to dark (8, 48, 107).
fn family(i: usize, n: usize) -> RGBColor {
    let f = if n > 1 {
        i as f64 / (n - 1) as f64
    } else {
        0.5
    };
    let mix = |a: u8, b: u8| (a as f64 + (b as f64 - a as f64) * f).round() as u8;
    RGBColor(mix(158, 8), mix(202, 48), mix(225, 107))
}

#[derive(Clone, Copy, PartialEq)]
enum Dash {
    Solid,
    Dashed,
    Dotted,
}

#[derive(Clone, Copy)]
struct Stroke {
    color: RGBColor,
    width: u32,
    dash: Dash,
}

impl Stroke {
    fn solid(color: RGBColor, width: u32) -> Self {
        Self {
            color,
            width,
            dash: Dash::Solid,
        }
    }

    fn dashed(color: RGBColor, width: u32) -> Self {
        Self {
            color,
            width,
            dash: Dash::Dashed,
        }
    }

    /// The stroke of a labelled line in `color` that lies under `rank` earlier lines
    /// ([`coincidence_ranks`]): solid when it lies under none, then dashed, then dotted, so a
    /// curve drawn exactly over another still shows both.
    fn ranked(color: RGBColor, width: u32, rank: usize) -> Self {
        let dash = match rank % 3 {
            0 => Dash::Solid,
            1 => Dash::Dashed,
            _ => Dash::Dotted,
        };
        Self { color, width, dash }
    }

    fn style(&self) -> ShapeStyle {
        self.color.stroke_width(self.width)
    }
}

/// What a legend row shows beside its label.
enum Glyph {
    Line(Stroke),
    Marker { color: RGBColor, filled: bool },
    Patch { fill: RGBColor, border: RGBColor },
}

struct Item {
    label: String,
    glyph: Glyph,
}

fn item(label: impl Into<String>, glyph: Glyph) -> Item {
    Item {
        label: label.into(),
        glyph,
    }
}

struct Line {
    pts: Vec<(f64, f64)>,
    stroke: Stroke,
}

// ---------------------------------------------------------------------------------------------
// Numbers

fn finite_span(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    values
        .filter(|v| v.is_finite())
        .fold(None, |acc, v| match acc {
            None => Some((v, v)),
            Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
        })
}

/// `(lo, hi)` widened by `frac` of its width, never empty.
fn padded((lo, hi): (f64, f64), frac: f64) -> (f64, f64) {
    let w = hi - lo;
    if w > 1e-12 * lo.abs().max(hi.abs()).max(1e-300) {
        (lo - frac * w, hi + frac * w)
    } else {
        let h = (lo.abs() * 0.1).max(1e-3);
        (lo - h, hi + h)
    }
}

/// A tick or number label: short decimals, scientific outside `[1e-3, 1e5)`.
fn fmt_num(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return if v == 0.0 { "0".into() } else { format!("{v}") };
    }
    let a = v.abs();
    if (1e-3..1e5).contains(&a) {
        let s = format!("{v:.4}");
        let s = s.trim_end_matches('0').trim_end_matches('.');
        if s == "-0" { "0".into() } else { s.into() }
    } else {
        format!("{v:.0e}")
    }
}

/// A tick label of a log axis: every tick in one notation (`1e-3`, `2e-4`, `1e0`), so a
/// decade never reads `0.001` beside `1e-4`.
fn fmt_log_tick(v: f64) -> String {
    if !(v.is_finite() && v > 0.0) {
        return fmt_num(v);
    }
    let e = v.log10().floor();
    let m = v / 10f64.powf(e);
    // 9.9999 rounds to the next decade
    let (m, e) = if (m - 10.0).abs() < 1e-6 {
        (1.0, e + 1.0)
    } else {
        (m, e)
    };
    let m = format!("{m:.1}");
    let m = m.trim_end_matches('0').trim_end_matches('.');
    format!("{m}e{e}")
}

#[derive(Clone, Copy)]
enum YAxis {
    Linear(f64, f64),
    Log(f64, f64),
}

impl YAxis {
    fn is_log(&self) -> bool {
        matches!(self, Self::Log(..))
    }
}

/// Log when the positive values span more than two decades (floor: `1e-6 ×` the largest),
/// else linear from 0. For values that are never negative.
fn auto_positive_axis(values: impl Iterator<Item = f64>) -> YAxis {
    let Some((lo, hi)) = finite_span(values.filter(|v| *v > 0.0)) else {
        return YAxis::Linear(0.0, 1.0);
    };
    let lo = lo.max(hi * 1e-6);
    if hi / lo > 100.0 {
        let lo = 10f64.powf(lo.log10().floor());
        let hi = 10f64.powf((hi * 1.0001).log10().ceil());
        // a hair beyond the decades, so that rounding keeps both end decades labelled
        YAxis::Log(lo * 0.999, hi * 1.001)
    } else {
        YAxis::Linear(0.0, hi * 1.06)
    }
}

/// Linear axis over all values (and `include`), padded.
fn linear_axis(values: impl Iterator<Item = f64>, include: &[f64]) -> YAxis {
    let span = finite_span(values.chain(include.iter().copied())).unwrap_or((0.0, 1.0));
    let (lo, hi) = padded(span, 0.06);
    YAxis::Linear(lo, hi)
}

// ---------------------------------------------------------------------------------------------
// Layout: title, subtitle, legend column

const TITLE_SIZE: u32 = 26;
const SUBTITLE_SIZE: u32 = 17;
const LABEL_SIZE: u32 = 15;
const AXIS_DESC_SIZE: u32 = 18;
const LEGEND_SIZE: u32 = 16;
const LEGEND_ROW: i32 = 26;
const LEGEND_PAD: i32 = 12;
const SWATCH: i32 = 38;

/// Draws the title, subtitle and legend; returns the area left for the plot(s).
fn layout<'a>(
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
        match &it.glyph {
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

// ---------------------------------------------------------------------------------------------
// Time-series panels

struct Panel<'a> {
    /// Drawn above the panel when set.
    caption: Option<&'a str>,
    x_desc: &'a str,
    y_desc: &'a str,
    x: (f64, f64),
    y: YAxis,
    lines: &'a [Line],
}

fn chart_builder<'a, 'b>(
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

fn draw_panel(area: &Area<'_>, p: &Panel<'_>) -> DrawResult {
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

fn configure_mesh<X, Y>(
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

fn draw_line<X, Y>(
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

/// A thin line per point set, shaded by index in the blue family.
fn family_lines(sets: Vec<Vec<(f64, f64)>>) -> Vec<Line> {
    let n = sets.len();
    sets.into_iter()
        .enumerate()
        .map(|(i, pts)| Line {
            pts,
            stroke: Stroke::solid(family(i, n), 1),
        })
        .collect()
}

/// Pointwise fold over sets that share their x values (a run's series): `(x, fold, count)`
/// sorted by x. A value missing from a set (non-finite) is simply left out.
fn fold_sets(sets: &[Vec<(f64, f64)>], f: impl Fn(f64, f64) -> f64) -> Vec<(f64, f64, usize)> {
    let mut acc: std::collections::HashMap<u64, (f64, f64, usize)> =
        std::collections::HashMap::new();
    for &(x, y) in sets.iter().flatten() {
        acc.entry(x.to_bits())
            .and_modify(|e| {
                e.1 = f(e.1, y);
                e.2 += 1;
            })
            .or_insert((x, y, 1));
    }
    let mut out: Vec<(f64, f64, usize)> = acc.into_values().collect();
    out.sort_by(|a, b| a.0.total_cmp(&b.0));
    out
}

/// Pointwise reduction (max, min) over sets that share their x values.
fn reduce(sets: &[Vec<(f64, f64)>], f: impl Fn(f64, f64) -> f64) -> Vec<(f64, f64)> {
    fold_sets(sets, f)
        .into_iter()
        .map(|(x, y, _)| (x, y))
        .collect()
}

/// Pointwise mean over sets that share their x values.
fn mean_of(sets: &[Vec<(f64, f64)>]) -> Vec<(f64, f64)> {
    fold_sets(sets, |a, b| a + b)
        .into_iter()
        .map(|(x, sum, n)| (x, sum / n as f64))
        .collect()
}

/// For each line, how many earlier lines it lies exactly on (all its points within a
/// millionth of the values' span of theirs): symmetric scenarios give such twins, and a
/// twin drawn in the same dash would hide the line under it.
fn coincidence_ranks(sets: &[Vec<(f64, f64)>]) -> Vec<usize> {
    let span = finite_span(sets.iter().flatten().map(|p| p.1)).map_or(0.0, |(lo, hi)| hi - lo);
    let tol = 1e-6 * span.max(f64::MIN_POSITIVE);
    let same = |a: &[(f64, f64)], b: &[(f64, f64)]| {
        a.len() == b.len()
            && a.iter()
                .zip(b)
                .all(|(p, q)| p.0 == q.0 && (p.1 - q.1).abs() <= tol)
    };
    (0..sets.len())
        .map(|k| (0..k).filter(|&j| same(&sets[j], &sets[k])).count())
        .collect()
}

const TIME_DESC: &str = "time t (s)";

// ---------------------------------------------------------------------------------------------
// Figure 1: trajectories

/// Outline of `kind` placed at `position` turned by `angle`, closed.
fn outline(kind: &ShapeKind, position: Vector2<f64>, angle: f64) -> Vec<(f64, f64)> {
    let arc = |c: Vector2<f64>, r: f64, a0: f64, a1: f64, n: usize| -> Vec<Vector2<f64>> {
        (0..=n)
            .map(|k| {
                let a = a0 + (a1 - a0) * k as f64 / n as f64;
                c + r * Vector2::new(a.cos(), a.sin())
            })
            .collect()
    };
    let local: Vec<Vector2<f64>> = match kind {
        ShapeKind::Disc { radius } => {
            arc(Vector2::zeros(), *radius, 0.0, std::f64::consts::TAU, 64)
        }
        ShapeKind::Box { half_extents: h } => vec![
            Vector2::new(-h.x, -h.y),
            Vector2::new(h.x, -h.y),
            Vector2::new(h.x, h.y),
            Vector2::new(-h.x, h.y),
        ],
        ShapeKind::Capsule {
            half_length,
            radius,
        } => {
            use std::f64::consts::FRAC_PI_2;
            let mut v = arc(
                Vector2::new(*half_length, 0.0),
                *radius,
                -FRAC_PI_2,
                FRAC_PI_2,
                24,
            );
            v.extend(arc(
                Vector2::new(-*half_length, 0.0),
                *radius,
                FRAC_PI_2,
                3.0 * FRAC_PI_2,
                24,
            ));
            v
        }
        ShapeKind::Polygon { vertices } => vertices.clone(),
    };
    let (s, c) = angle.sin_cos();
    let mut pts: Vec<(f64, f64)> = local
        .iter()
        .map(|p| {
            let q = position + Vector2::new(c * p.x - s * p.y, s * p.x + c * p.y);
            (q.x, q.y)
        })
        .collect();
    if let Some(&first) = pts.first() {
        pts.push(first);
    }
    pts
}

fn figure1(root: &Area<'_>, d: &RunData<'_>) -> DrawResult {
    let (model, rec) = (d.model, d.rec);
    let n = model.len();
    let n_l = model.leader_robots.len();
    let many = d.many_robots() || d.many_edges();
    let last = rec.t.len() - 1;
    let edges = model.graph.edges();

    let traj: Vec<Vec<(f64, f64)>> = (0..n)
        .map(|i| {
            d.idx
                .iter()
                .map(|&k| d.position(k, i))
                .filter(|p| p.x.is_finite() && p.y.is_finite())
                .map(|p| (p.x, p.y))
                .collect()
        })
        .collect();
    let leaders: Vec<Vec<(f64, f64)>> = (0..n_l)
        .map(|j| {
            d.idx
                .iter()
                .map(|&k| rec.leaders[k][j].position)
                .filter(|p| p.x.is_finite() && p.y.is_finite())
                .map(|p| (p.x, p.y))
                .collect()
        })
        .collect();
    let bodies: Vec<Vec<(f64, f64)>> = if many {
        Vec::new()
    } else {
        (0..n)
            .map(|i| {
                let r = &rec.robots[last][i];
                let b = &model.shapes[i];
                outline(
                    &b.kind,
                    b.centre(r.position, r.heading),
                    r.heading + b.angle,
                )
            })
            .collect()
    };
    let obstacles: Vec<Vec<(f64, f64)>> = model
        .obstacles
        .iter()
        .map(|o| outline(&o.kind, o.position, o.angle))
        .collect();
    // formation snapshots before the end
    let snaps: Vec<usize> = if many {
        Vec::new()
    } else {
        let mut v: Vec<usize> = [0.0, 0.25, 0.5, 0.75]
            .iter()
            .map(|f| (f * last as f64).round() as usize)
            .filter(|&k| k < last)
            .collect();
        v.dedup();
        v
    };

    // legend
    let mut legend = Vec::new();
    if many {
        legend.push(item(
            format!("robots 0–{} (shade = index)", n - 1),
            Glyph::Line(Stroke::solid(family(n / 2, n), 2)),
        ));
        if n_l > 0 {
            legend.push(item(
                format!("virtual leaders ({n_l})"),
                Glyph::Line(Stroke::dashed(BOUND_RED, 2)),
            ));
        }
        legend.push(item(
            "start",
            Glyph::Marker {
                color: GREY,
                filled: false,
            },
        ));
        legend.push(item(
            "end",
            Glyph::Marker {
                color: DARK,
                filled: true,
            },
        ));
        legend.push(item(
            format!("graph at t = {} s", fmt_num(d.t_end())),
            Glyph::Line(Stroke::solid(GREY, 1)),
        ));
    } else {
        for i in 0..n {
            legend.push(item(
                format!("robot {i}"),
                Glyph::Line(Stroke::solid(d.colour(i), 2)),
            ));
        }
        for &i in &model.leader_robots {
            legend.push(item(
                format!("virtual leader of robot {i}"),
                Glyph::Line(Stroke::dashed(d.colour(i), 1)),
            ));
        }
        legend.push(item(
            "start",
            Glyph::Marker {
                color: DARK,
                filled: false,
            },
        ));
        legend.push(item(
            "end (body to scale)",
            Glyph::Marker {
                color: DARK,
                filled: true,
            },
        ));
        if !snaps.is_empty() && !edges.is_empty() {
            let times: Vec<String> = snaps.iter().map(|&k| fmt_num(rec.t[k])).collect();
            legend.push(item(
                format!("formation at t = {} s", times.join(", ")),
                Glyph::Line(Stroke::solid(GREY, 1)),
            ));
        }
        if !edges.is_empty() {
            legend.push(item(
                format!("formation at t = {} s", fmt_num(d.t_end())),
                Glyph::Line(Stroke::solid(DARK, 2)),
            ));
        }
    }
    if !obstacles.is_empty() {
        legend.push(item(
            "obstacle",
            Glyph::Patch {
                fill: RGBColor(215, 215, 215),
                border: RGBColor(90, 90, 90),
            },
        ));
    }

    let plot = layout(
        root,
        "Fig. 1 — trajectories in the plane",
        &d.subtitle(),
        &legend,
    )?;

    // data range, then equal aspect ratio
    let all = traj
        .iter()
        .chain(&leaders)
        .chain(&bodies)
        .chain(&obstacles)
        .flatten();
    let xs = finite_span(all.clone().map(|p| p.0)).unwrap_or((-1.0, 1.0));
    let ys = finite_span(all.map(|p| p.1)).unwrap_or((-1.0, 1.0));
    let size = (xs.1 - xs.0).max(ys.1 - ys.0);
    let pad = (0.05 * size).max(0.05);
    let (mut xr, mut yr) = ((xs.0 - pad, xs.1 + pad), (ys.0 - pad, ys.1 + pad));
    let (pw, ph) = {
        let mut b = chart_builder(&plot, None);
        let probe = b.build_cartesian_2d(0.0..1.0, 0.0..1.0)?;
        probe.plotting_area().dim_in_pixel()
    };
    let scale = ((xr.1 - xr.0) / pw.max(1) as f64).max((yr.1 - yr.0) / ph.max(1) as f64);
    let (cx, cy) = (0.5 * (xr.0 + xr.1), 0.5 * (yr.0 + yr.1));
    xr = (cx - 0.5 * scale * pw as f64, cx + 0.5 * scale * pw as f64);
    yr = (cy - 0.5 * scale * ph as f64, cy + 0.5 * scale * ph as f64);

    let mut b = chart_builder(&plot, None);
    let mut chart = b.build_cartesian_2d(xr.0..xr.1, yr.0..yr.1)?;
    configure_mesh(&mut chart, "x (m)", "y (m)", false)?;

    for o in &obstacles {
        chart.draw_series(std::iter::once(Polygon::new(
            o.clone(),
            RGBColor(215, 215, 215).filled(),
        )))?;
        draw_line(&mut chart, o, Stroke::solid(RGBColor(90, 90, 90), 1))?;
    }
    for (j, l) in leaders.iter().enumerate() {
        let s = if many {
            Stroke::dashed(BOUND_RED, 1)
        } else {
            Stroke::dashed(d.colour(model.leader_robots[j]), 1)
        };
        draw_line(&mut chart, l, s)?;
    }
    let edge_pts = |k: usize, e: &crate::graph::Edge| {
        let (a, b) = (d.position(k, e.i), d.position(k, e.j));
        vec![(a.x, a.y), (b.x, b.y)]
    };
    for &k in &snaps {
        chart.draw_series(
            edges
                .iter()
                .map(|e| PathElement::new(edge_pts(k, e), GREY.stroke_width(1))),
        )?;
        chart.draw_series((0..n).map(|i| {
            let p = d.position(k, i);
            Circle::new((p.x, p.y), 3, d.colour(i).filled())
        }))?;
    }
    for (i, t) in traj.iter().enumerate() {
        let s = if many {
            Stroke::solid(family(i, n), 1)
        } else {
            Stroke::solid(d.colour(i), 2)
        };
        draw_line(&mut chart, t, s)?;
    }
    let final_edge_style = if many {
        GREY.stroke_width(1)
    } else {
        DARK.stroke_width(2)
    };
    chart.draw_series(
        edges
            .iter()
            .map(|e| PathElement::new(edge_pts(last, e), final_edge_style)),
    )?;
    let (start_r, end_r) = if many { (2, 2) } else { (6, 4) };
    chart.draw_series((0..n).map(|i| {
        let p = rec.robots[0][i].position;
        let c = if many { GREY } else { d.colour(i) };
        Circle::new(
            (p.x, p.y),
            start_r,
            c.stroke_width(if many { 1 } else { 2 }),
        )
    }))?;
    for (i, b) in bodies.iter().enumerate() {
        draw_line(&mut chart, b, Stroke::solid(d.colour(i), 2))?;
    }
    chart.draw_series((0..n).map(|i| {
        let p = rec.robots[last][i].position;
        let c = if many { DARK } else { d.colour(i) };
        Circle::new((p.x, p.y), end_r, c.filled())
    }))?;
    if !many {
        // heading of unicycles at the end
        for i in 0..n {
            if let RobotModel::Unicycle(_) = model.robots[i] {
                let r = &rec.robots[last][i];
                let b = &model.shapes[i];
                let len = b.kind.bounding_radius() + b.offset.norm();
                let tip = r.position + len * Vector2::new(r.heading.cos(), r.heading.sin());
                draw_line(
                    &mut chart,
                    &[(r.position.x, r.position.y), (tip.x, tip.y)],
                    Stroke::solid(d.colour(i), 2),
                )?;
            }
        }
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Figure 2: tracking error

fn figure2(root: &Area<'_>, d: &RunData<'_>) -> DrawResult {
    let model = d.model;
    let many = d.many_leaders();
    let sets: Vec<Vec<(f64, f64)>> = model
        .leader_robots
        .iter()
        .enumerate()
        .map(|(j, &i)| d.series(|k| (d.position(k, i) - d.rec.leaders[k][j].position).norm()))
        .collect();
    let y = auto_positive_axis(sets.iter().flatten().map(|p| p.1));
    let mut legend = Vec::new();
    let lines = if many {
        let max = reduce(&sets, f64::max);
        let mut lines = family_lines(sets);
        legend.push(item(
            format!("each leader robot ({})", lines.len()),
            Glyph::Line(Stroke::solid(family(1, 2), 1)),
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
            .leader_robots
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
    if model.leader_robots.is_empty() {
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

// ---------------------------------------------------------------------------------------------
// Figure 3: formation error

fn figure3(root: &Area<'_>, d: &RunData<'_>) -> DrawResult {
    let edges = d.model.graph.edges();
    let many = d.many_edges();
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
    let (mut signed, mut abs) = if many {
        let max = reduce(&sets, f64::max);
        let min = reduce(&sets, f64::min);
        let amax = reduce(&abs_sets, f64::max);
        let mut signed = family_lines(sets);
        let mut abs = family_lines(abs_sets);
        legend.push(item(
            format!("each edge ({})", edges.len()),
            Glyph::Line(Stroke::solid(family(1, 2), 1)),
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
        if abs_axis.is_log() {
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
    } else {
        let mut signed = Vec::new();
        let mut abs = Vec::new();
        let colours = palette(edges.len());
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
    };
    signed.insert(0, zero);
    let title = "Fig. 3 — formation error of each edge";
    let plot = layout(root, title, &d.subtitle(), &legend)?;
    if abs_axis.is_log() {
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

// ---------------------------------------------------------------------------------------------
// Parameter estimates

fn parameters(root: &Area<'_>, d: &RunData<'_>) -> DrawResult {
    let model = d.model;
    let n = model.len();
    let many = d.many_robots();
    let unicycle = model
        .robots
        .iter()
        .any(|r| matches!(r, RobotModel::Unicycle(_)));
    let slots: &[&str] = if unicycle {
        &["m11", "m12", "c"]
    } else {
        &["m"]
    };
    let bound = model.adaptation.bound;
    let stars: Vec<crate::adaptation::Theta> =
        model.robots.iter().map(|r| r.theta_star()).collect();

    // one shared θ* per slot, or per robot
    let shared = |f: &dyn Fn(usize) -> f64| -> Option<f64> {
        let v0 = f(0);
        (0..n)
            .all(|i| (f(i) - v0).abs() <= 1e-9 * v0.abs().max(1.0))
            .then_some(v0)
    };
    let star_lines = |f: &dyn Fn(usize) -> f64| -> Vec<Line> {
        let t = d.t_span;
        match shared(f) {
            Some(v) => vec![Line {
                pts: vec![(t.0, v), (t.1, v)],
                stroke: Stroke::dashed(DARK, 2),
            }],
            None => (0..n)
                .map(|i| Line {
                    pts: vec![(t.0, f(i)), (t.1, f(i))],
                    stroke: Stroke::dashed(if many { DARK } else { d.colour(i) }, 1),
                })
                .collect(),
        }
    };
    let robot_lines = |sets: Vec<Vec<(f64, f64)>>| -> Vec<Line> {
        if many {
            let mean = mean_of(&sets);
            let mut l = family_lines(sets);
            l.push(Line {
                pts: mean,
                stroke: Stroke::solid(MEAN_ORANGE, 2),
            });
            l
        } else {
            sets.into_iter()
                .enumerate()
                .map(|(i, pts)| Line {
                    pts,
                    stroke: Stroke::solid(d.colour(i), 2),
                })
                .collect()
        }
    };

    struct Spec {
        y_desc: String,
        lines: Vec<Line>,
        y: YAxis,
    }
    let mut specs = Vec::new();
    for (s, name) in slots.iter().enumerate() {
        let sets: Vec<Vec<(f64, f64)>> = (0..n)
            .map(|i| d.series(|k| d.rec.theta_hat[k][i][s]))
            .collect();
        let mut lines = star_lines(&|i| stars[i][s]);
        lines.extend(robot_lines(sets));
        let y = linear_axis(lines.iter().flat_map(|l| l.pts.iter().map(|p| p.1)), &[]);
        specs.push(Spec {
            y_desc: format!("estimate of {name} (kg)"),
            lines,
            y,
        });
    }
    {
        let sets: Vec<Vec<(f64, f64)>> = (0..n)
            .map(|i| d.series(|k| d.rec.theta_hat[k][i].norm()))
            .collect();
        let mut lines = star_lines(&|i| stars[i].norm());
        lines.push(Line {
            pts: vec![(d.t_span.0, bound), (d.t_span.1, bound)],
            stroke: Stroke::dashed(BOUND_RED, 2),
        });
        lines.extend(robot_lines(sets));
        let y = linear_axis(lines.iter().flat_map(|l| l.pts.iter().map(|p| p.1)), &[0.0]);
        specs.push(Spec {
            y_desc: "norm of the estimate |θ_hat| (kg)".into(),
            lines,
            y,
        });
    }

    let mut legend = Vec::new();
    if many {
        legend.push(item(
            format!("robots 0–{} (shade = index)", n - 1),
            Glyph::Line(Stroke::solid(family(n / 2, n), 1)),
        ));
        legend.push(item(
            "mean over robots",
            Glyph::Line(Stroke::solid(MEAN_ORANGE, 2)),
        ));
    } else {
        for i in 0..n {
            legend.push(item(
                format!("robot {i}"),
                Glyph::Line(Stroke::solid(d.colour(i), 2)),
            ));
        }
    }
    let all_shared = (0..slots.len()).all(|s| shared(&|i| stars[i][s]).is_some());
    legend.push(item(
        if all_shared {
            "true θ*"
        } else {
            "true θ* (per robot)"
        },
        Glyph::Line(Stroke::dashed(DARK, 2)),
    ));
    legend.push(item(
        format!("bound M_θ = {}", fmt_num(bound)),
        Glyph::Line(Stroke::dashed(BOUND_RED, 2)),
    ));

    let title = format!(
        "Parameter estimates θ_hat vs true θ* (B-MRAC bound |θ_hat| ≤ M_θ = {})",
        fmt_num(bound)
    );
    let plot = layout(root, &title, &d.subtitle(), &legend)?;
    let cells = if specs.len() > 2 {
        plot.split_evenly((2, 2))
    } else {
        plot.split_evenly((1, specs.len()))
    };
    for (cell, spec) in cells.iter().zip(&specs) {
        draw_panel(
            cell,
            &Panel {
                caption: None,
                x_desc: TIME_DESC,
                y_desc: &spec.y_desc,
                x: d.t_span,
                y: spec.y,
                lines: &spec.lines,
            },
        )?;
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Deviation between two runs

fn deviation_figure(root: &Area<'_>, t: &[f64], deviation: &[Vec<f64>], title: &str) -> DrawResult {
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
        let mut lines = family_lines(sets);
        legend.push(item(
            format!("robots 0–{} (shade = index)", n - 1),
            Glyph::Line(Stroke::solid(family(n / 2, n), 1)),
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_ticks_use_one_notation() {
        assert_eq!(fmt_log_tick(1e-3), "1e-3");
        assert_eq!(fmt_log_tick(1e-4), "1e-4");
        assert_eq!(fmt_log_tick(1.0), "1e0");
        assert_eq!(fmt_log_tick(100.0), "1e2");
        assert_eq!(fmt_log_tick(2e-4), "2e-4");
        assert_eq!(fmt_log_tick(0.0009999999999), "1e-3");
        // what the old labels mixed: 0.001 beside 1e-4
        assert_ne!(fmt_log_tick(1e-3), fmt_num(1e-3));
    }

    #[test]
    fn twins_are_ranked_so_the_second_is_dashed() {
        let a = vec![(0.0, 1.0), (1.0, 2.0)];
        let b = vec![(0.0, 1.5), (1.0, 0.5)];
        let sets = vec![a.clone(), b.clone(), a.clone(), b, a.clone()];
        assert_eq!(coincidence_ranks(&sets), [0, 0, 1, 1, 2]);
        let styles: Vec<Dash> = coincidence_ranks(&sets)
            .into_iter()
            .map(|r| Stroke::ranked(BLACK, 2, r).dash)
            .collect();
        assert!(styles[0] == Dash::Solid && styles[2] == Dash::Dashed && styles[4] == Dash::Dotted);
        // a hair apart still counts as the same line; a visible gap does not
        let near = vec![(0.0, 1.0 + 1e-9), (1.0, 2.0)];
        let far = vec![(0.0, 1.1), (1.0, 2.0)];
        assert_eq!(coincidence_ranks(&[a.clone(), near]), [0, 1]);
        assert_eq!(coincidence_ranks(&[a, far]), [0, 0]);
    }

    #[test]
    fn the_shipped_font_draws_the_greek_and_the_dashes() {
        register_font().expect("font");
        let svg = format!(
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="{}" height="{}"><text x="20" y="60" font-family="sans-serif" font-size="40">θ̂ – ‖p‖</text></svg>"#,
            FIGURE_SIZE.0, FIGURE_SIZE.1
        );
        let png = rasterise(&svg).expect("raster");
        let blank = rasterise(&format!(
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="{}" height="{}"></svg>"#,
            FIGURE_SIZE.0, FIGURE_SIZE.1
        ))
        .expect("blank");
        assert!(
            png.len() > blank.len() + 200,
            "{} vs {}",
            png.len(),
            blank.len()
        );
    }
}
