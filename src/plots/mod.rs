//! Figures of a run, as PNG or SVG: the paper's Figs. 1–3 (trajectories, tracking error, formation error),
//! the parameter estimates, and the ideal-vs-physics position deviation.
//!
//! Every figure is [`FIGURE_SIZE`] pixels on a white background, with a title, labelled axes with
//! units and a legend beside the plot (never on top of the data). Robot `i` has the same colour
//! in every figure. A y axis is logarithmic when the data span more than two decades, linear
//! otherwise; a log axis never shows zero or negative values.
//!
//! Large formations (more than [`MAX_LABELLED_ROBOTS`] robots or [`MAX_LABELLED_EDGES`] edges)
//! are drawn as thin lines, each robot in its colour (the viewer's) and each edge in its own
//! (`crate::palette::edge_colours`), with a bold summary line
//! ("max over edges", "mean over robots"), and only the summary is named in the legend, so a
//! 1000-robot run gives a readable figure quickly. Long recordings are thinned to at most
//! [`MAX_POINTS_PER_LINE`] points per line.
//!
//! Every figure is drawn as SVG with plotters; a PNG is that SVG rasterised by resvg, so lines
//! and text are anti-aliased. Text is measured and drawn with a font shipped in the crate
//! (DejaVu Sans), so no system font, fontconfig or freetype is needed. Each file is written as
//! `NAME.partial.EXT` beside its final place and renamed when complete, so a reader never sees
//! half a figure.
//!
//! The module is a drawing kit (`kit`: files, fonts, styles, axes, legend, charts) under the
//! figures: `data` checks a run's recording once, and each figure has its file
//! (`trajectories`, `tracking`, `formation`, `estimates`, `deviation`). Imports point
//! down: a figure uses the kit and the data, the kit uses neither.

use std::path::{Path, PathBuf};

mod data;
mod deviation;
mod estimates;
mod formation;
pub(crate) mod kit;
mod tracking;
mod trajectories;

pub use data::{MAX_LABELLED_EDGES, MAX_LABELLED_ROBOTS, MAX_POINTS_PER_LINE};
pub(crate) use kit::render::{Area as SvgArea, DrawResult, render_sized};
pub use kit::render::{PlotError, PlotFormat};

use crate::recording::MemoryObserver;
use crate::scenario::Model;
use data::RunData;
use kit::render::Area;

/// Width and height of every figure, pixels.
pub const FIGURE_SIZE: (u32, u32) = (1200, 800);

/// File name of the trajectories figure (paper Fig. 1).
pub const FIGURE1_FILE: &str = "figure1_trajectories.png";
/// File name of the tracking-error figure (paper Fig. 2).
pub const FIGURE2_FILE: &str = "figure2_tracking_error.png";
/// File name of the formation-error figure (paper Fig. 3).
pub const FIGURE3_FILE: &str = "figure3_formation_error.png";
/// File name of the parameter-estimates figure.
pub const PARAMETERS_FILE: &str = "parameter_estimates.png";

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
        (FIGURE1_FILE, trajectories::figure1),
        (FIGURE2_FILE, tracking::figure2),
        (FIGURE3_FILE, formation::figure3),
        (PARAMETERS_FILE, estimates::parameters),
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
    render(path, |root| {
        deviation::deviation_figure(root, t, deviation, title)
    })
}

/// Draws one figure of a run.
type FigureFn = fn(&Area<'_>, &RunData<'_>) -> DrawResult;

/// Draws a white [`FIGURE_SIZE`] figure with `draw`; see [`render_sized`].
fn render(path: &Path, draw: impl FnOnce(&Area<'_>) -> DrawResult) -> Result<PathBuf, PlotError> {
    render_sized(path, FIGURE_SIZE, draw)
}
