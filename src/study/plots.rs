//! PNG figures of a study, drawn from its `runs.csv` alone (so a merged study draws the same).
//!
//! | axes | figure |
//! |------|--------|
//! | 0 or 1 | `metric_<m>.png` per chosen metric: median against the axis with the 25–75% band (dark) and the 5–95% band (light), one colour per plant; on an axis of labels (or numbers that are not evenly spread) each grid point is a box with its runs as dots |
//! | 0 or 1 | `contact_rate.png`: the contact rate of each grid point and plant with its 95% Wilson interval |
//! | 2 | `heatmap_<m>_<plant>.png`: the median of each metric over the grid, value written in each cell |
//!
//! Studies of more than two axes get no figures (their `summary.csv` has everything). A value
//! axis is logarithmic when the axis is a log range, or when every value is positive and they
//! span more than two decades. Every file is drawn as SVG and rasterised to an anti-aliased PNG with the crate's shipped
//! font ([`crate::plots`]), into a `.partial.png` that is renamed when complete.

use std::path::{Path, PathBuf};

use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::manifest::Manifest;
use super::summary::{Group, METRICS, RunsTable, Stats, wilson};
use crate::plots::{DrawResult, SvgArea};

const SIZE: (u32, u32) = (1200, 760);
const FONT: &str = "sans-serif";
/// One colour per plant, in the study's order (tab10's blue, red and green): a third plant had
/// the first one's blue, and two legend entries looked alike.
const PLANT_COLOURS: [RGBColor; 3] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
];

/// Readable name and unit of a metric column.
pub fn describe(metric: &str) -> &'static str {
    match metric {
        "tracking_error_final_m" => "tracking error at the end, max over leaders (m)",
        "tracking_error_last_quarter_m" => {
            "tracking error, max over leaders and the last quarter (m)"
        }
        "formation_error_last_quarter_m" => {
            "formation error, max over edges and the last quarter (m)"
        }
        "orientation_error_final_rad" => "orientation error at the end (rad)",
        "min_center_distance_m" => "smallest centre distance (m)",
        "min_clearance_m" => "smallest clearance between robots (m)",
        "min_clearance_every_step_m" => "smallest clearance between robots, every step (m)",
        "contact" => "contact (1) or not (0)",
        "contact_count" => "contacts started (physics plant)",
        "theta_norm_max" => "largest |θ̂|",
        "deviation_max_m" => "largest position deviation physics − ideal (m)",
        "deviation_rms_m" => "RMS position deviation physics − ideal, max over robots (m)",
        "t_end_secs" => "simulated time reached (s)",
        "h_min_m2" => "smallest h = d² − D² over pairs, every step (m²)",
        "cbf_active_fraction" => "fraction of robot-steps the CBF filter was active",
        "cbf_infeasible" => "infeasible CBF programs (braking fallback)",
        "deadlocked_robots" => "robots stalled short of their goal or place at the end",
        "goal_reached_secs" => "time to reach the formation (s)",
        "time_to_goals_secs" => "time until every robot is at its goal or place (s)",
        "reached_goal_fraction" => "fraction of robots at their goal or place at the end",
        _ => "value",
    }
}

fn err(e: impl std::fmt::Display) -> String {
    e.to_string()
}

/// Writes the figures of `table` into `dir`; returns the files.
pub fn write_plots(table: &RunsTable, meta: &Manifest, dir: &Path) -> Result<Vec<PathBuf>, String> {
    std::fs::create_dir_all(dir).map_err(err)?;
    let groups = table.groups();
    let title = meta
        .plot
        .title
        .clone()
        .unwrap_or_else(|| meta.study.clone());
    let chosen: Vec<usize> = if meta.plot.metrics.is_empty() {
        let mut d = vec![
            "formation_error_last_quarter_m",
            "tracking_error_last_quarter_m",
            "min_clearance_m",
        ];
        if meta.plants.len() == 2 {
            d.push("deviation_max_m");
        }
        d.iter()
            .filter_map(|m| METRICS.iter().position(|x| x == m))
            .collect()
    } else {
        meta.plot
            .metrics
            .iter()
            .map(|m| {
                METRICS.iter().position(|x| x == m).ok_or_else(|| {
                    format!(
                        "plot.metrics: `{m}` is not a metric; the metrics are {}",
                        METRICS.join(", ")
                    )
                })
            })
            .collect::<Result<_, _>>()?
    };
    let mut files = Vec::new();
    // one figure per chosen metric against the first axis (one line per second-axis value)
    let metric_figures = |name: &str,
                          numeric: bool,
                          log_axis: bool,
                          by_second: Option<&str>,
                          files: &mut Vec<PathBuf>|
     -> Result<(), String> {
        for &m in &chosen {
            if groups.iter().all(|g| g.values(m).is_empty()) {
                continue;
            }
            let p = dir.join(format!("metric_{}.png", METRICS[m]));
            draw_metric(
                &p,
                &groups,
                m,
                name,
                numeric,
                log_axis,
                &meta.plants,
                by_second,
                &title,
            )
            .map_err(err)?;
            files.push(p);
        }
        Ok(())
    };
    match meta.axes.len() {
        0 | 1 => {
            let axis = meta.axes.first();
            let name = axis.map_or("all runs".to_string(), |a| axis_title(meta, &a.name));
            let numeric = axis.is_some_and(|a| a.numeric);
            let log_axis = axis.is_some_and(|a| a.log);
            metric_figures(&name, numeric, log_axis, None, &mut files)?;
            let p = dir.join("contact_rate.png");
            draw_contact(&p, &groups, &name, &meta.plants, &title).map_err(err)?;
            files.push(p);
        }
        2 => {
            // a few values on the second axis: one line each against the first axis
            let second: std::collections::BTreeSet<&String> =
                groups.iter().filter_map(|g| g.axes.get(1)).collect();
            if second.len() <= 4 {
                let a = &meta.axes[0];
                metric_figures(
                    &axis_title(meta, &a.name),
                    a.numeric,
                    a.log,
                    Some(&meta.axes[1].name),
                    &mut files,
                )?;
            }
            for &m in &chosen {
                for plant in &meta.plants {
                    let gs: Vec<&Group<'_>> = groups.iter().filter(|g| &g.plant == plant).collect();
                    if gs.iter().all(|g| g.values(m).is_empty()) {
                        continue;
                    }
                    let p = dir.join(format!("heatmap_{}_{plant}.png", METRICS[m]));
                    draw_heatmap(
                        &p,
                        &gs,
                        m,
                        &axis_title(meta, &meta.axes[1].name),
                        &axis_title(meta, &meta.axes[0].name),
                        plant,
                        &title,
                    )
                    .map_err(err)?;
                    files.push(p);
                }
            }
        }
        _ => {}
    }
    Ok(files)
}

/// The x axis: each distinct value of the first axis (in grid order) with its position, and
/// whether the positions are the values themselves (a numeric axis).
fn x_positions(groups: &[Group<'_>], numeric: bool) -> (Vec<(String, f64)>, bool) {
    let mut sorted: Vec<&Group<'_>> = groups.iter().collect();
    sorted.sort_by_key(|g| g.point);
    let mut labels: Vec<String> = Vec::new();
    for g in sorted {
        let l = g.axes.first().cloned().unwrap_or_else(|| "all runs".into());
        if !labels.contains(&l) {
            labels.push(l);
        }
    }
    let vals: Vec<Option<f64>> = labels.iter().map(|l| l.parse::<f64>().ok()).collect();
    if numeric && labels.len() > 1 && vals.iter().all(Option::is_some) {
        let v: Vec<f64> = vals.into_iter().flatten().collect();
        (labels.into_iter().zip(v).collect(), true)
    } else {
        (
            labels
                .into_iter()
                .enumerate()
                .map(|(i, l)| (l, i as f64))
                .collect(),
            false,
        )
    }
}

/// One line (or set of boxes) of a figure: a plant, or a plant and a value of the second axis.
struct Series {
    name: String,
    colour: RGBColor,
    /// Drawn dashed, with open markers, on top of the solid series (the second plant): where
    /// the plants agree both lines stay visible.
    dashed: bool,
    /// `(index into the x axis, values of the ok runs)`.
    points: Vec<(usize, Vec<f64>)>,
    /// The x indices of grid points with runs but no ok run (drawn as ×).
    failed: Vec<usize>,
}

const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(23, 190, 207),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
];

/// The series of metric `m`: one per plant, or per plant and value of the second axis.
fn series_of(
    groups: &[Group<'_>],
    xs: &[(String, f64)],
    m: usize,
    plants: &[String],
    by_second: bool,
) -> Vec<Series> {
    let mut keys: Vec<(usize, String)> = Vec::new();
    let mut sorted: Vec<&Group<'_>> = groups.iter().collect();
    sorted.sort_by_key(|g| g.point);
    for g in &sorted {
        let pi = plants.iter().position(|p| *p == g.plant).unwrap_or(0);
        let second = if by_second {
            g.axes.get(1).cloned().unwrap_or_default()
        } else {
            String::new()
        };
        if !keys.contains(&(pi, second.clone())) {
            keys.push((pi, second));
        }
    }
    keys.sort_by_key(|k| k.0);
    keys.iter()
        .enumerate()
        .map(|(si, (pi, second))| {
            let plant = &plants[*pi];
            let all: Vec<(usize, Vec<f64>)> = sorted
                .iter()
                .filter(|g| &g.plant == plant && (!by_second || g.axes.get(1) == Some(second)))
                .filter_map(|g| {
                    let l = g.axes.first().cloned().unwrap_or_else(|| "all runs".into());
                    let xi = xs.iter().position(|x| x.0 == l)?;
                    Some((xi, g.values(m)))
                })
                .collect();
            let failed = all.iter().filter(|p| p.1.is_empty()).map(|p| p.0).collect();
            let points = all.into_iter().filter(|p| !p.1.is_empty()).collect();
            Series {
                name: if by_second {
                    format!("{plant}, {second}")
                } else {
                    format!("{plant} plant")
                },
                colour: if by_second {
                    PALETTE[si % PALETTE.len()]
                } else {
                    PLANT_COLOURS[pi % PLANT_COLOURS.len()]
                },
                dashed: *pi > 0,
                points,
                failed,
            }
        })
        .collect()
}

/// How the numbers of one axis are written: one notation for every tick of the axis.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Ticks {
    /// `d` decimals: `0.50, 0.63, 1.00`.
    Fixed(usize),
    /// Exponent notation with `d` decimals in the mantissa: `2.5e-4, 1.0e-3`.
    Exp(usize),
}

impl Ticks {
    /// The notation of an axis whose ticks are `values` (`step`: the spacing of the ticks, if
    /// they are evenly spaced): exponents when the largest magnitude is below 10⁻² or from 10⁵,
    /// or the values span more than three decades; otherwise fixed decimals enough for the
    /// step and for two significant digits of the smallest value. Decimals grow until every
    /// value has its own label.
    fn of(values: &[f64], step: Option<f64>) -> Self {
        let mags: Vec<f64> = values
            .iter()
            .map(|v| v.abs())
            .filter(|a| *a > 0.0 && a.is_finite())
            .collect();
        let Some(hi) = mags.iter().copied().reduce(f64::max) else {
            return Self::Fixed(0);
        };
        let lo = mags.iter().copied().fold(hi, f64::min);
        let distinct = |t: Ticks| {
            let mut l: Vec<String> = values.iter().map(|&v| t.fmt(v)).collect();
            l.sort();
            l.dedup();
            l.len() == {
                let mut v = values.to_vec();
                v.sort_by(f64::total_cmp);
                v.dedup();
                v.len()
            }
        };
        if !(1e-2..1e5).contains(&hi) || hi / lo > 1e3 {
            (1..=4)
                .map(Self::Exp)
                .find(|&t| distinct(t))
                .unwrap_or(Self::Exp(4))
        } else {
            // whole numbers need no decimals; others two significant digits of the smallest
            let whole = values.iter().all(|v| v.fract() == 0.0);
            let mut d = if whole {
                0
            } else {
                (1.0 - lo.log10().floor()).max(0.0) as usize
            };
            if let Some(st) = step.filter(|s| *s > 0.0) {
                d = d.max((-st.log10().floor()).max(0.0) as usize);
            }
            (d.min(8)..=8)
                .map(Self::Fixed)
                .find(|&t| distinct(t))
                .unwrap_or(Self::Fixed(8))
        }
    }

    fn fmt(self, v: f64) -> String {
        if v == 0.0 {
            return "0".into();
        }
        match self {
            Self::Fixed(d) => format!("{v:.d$}"),
            Self::Exp(d) => format!("{v:.d$e}"),
        }
    }
}

/// "Nice" ticks (1, 2 or 5 × 10ᵏ apart) over `lo..hi`, about `n` of them, and their step.
fn nice_ticks(lo: f64, hi: f64, n: usize) -> (Vec<f64>, f64) {
    let span = (hi - lo).abs().max(f64::MIN_POSITIVE);
    let raw = span / n.max(1) as f64;
    let p = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * p)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * p);
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    let ticks = (first..=last.min(first + 1000))
        .map(|i| i as f64 * step)
        .collect();
    (ticks, step)
}

/// The tick labels of `values` on one axis of a figure: one notation for all of them (every
/// label in exponents, or every label with the same decimals), each value its own label.
pub fn axis_labels(values: &[f64]) -> Vec<String> {
    let t = Ticks::of(values, None);
    values.iter().map(|&v| t.fmt(v)).collect()
}

/// The tick labels of a categorical axis: numbers in one notation (as [`Ticks::of`]), text as
/// it is.
fn category_labels(labels: &[String]) -> Vec<String> {
    let nums: Vec<Option<f64>> = labels.iter().map(|l| l.parse::<f64>().ok()).collect();
    let values: Vec<f64> = nums.iter().flatten().copied().collect();
    let t = Ticks::of(&values, None);
    labels
        .iter()
        .zip(&nums)
        .map(|(l, n)| n.map_or_else(|| l.clone(), |v| t.fmt(v)))
        .collect()
}

/// An axis's name with its unit: `physics_dt_secs (s)`, `mass_factor (× base value)`.
fn axis_title(meta: &Manifest, name: &str) -> String {
    match meta
        .axes
        .iter()
        .find(|a| a.name == name)
        .and_then(|a| a.unit.clone())
    {
        Some(u) if !name.ends_with(&format!("({u})")) => format!("{name} ({u})"),
        _ => name.to_string(),
    }
}

fn use_log(values: &[f64]) -> bool {
    use_log_from(values, 100.0)
}

/// All positive and spanning more than `ratio`.
fn use_log_from(values: &[f64], ratio: f64) -> bool {
    let pos = values.iter().all(|&v| v > 0.0);
    let (lo, hi) = values
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(a, b), &v| (a.min(v), b.max(v)));
    pos && !values.is_empty() && hi / lo > ratio
}

fn tr(v: f64, log: bool) -> f64 {
    if log { v.log10() } else { v }
}

#[allow(clippy::too_many_arguments)]
fn draw_metric(
    path: &Path,
    groups: &[Group<'_>],
    m: usize,
    axis_name: &str,
    numeric: bool,
    log_axis: bool,
    plants: &[String],
    by_second: Option<&str>,
    title: &str,
) -> Result<(), Box<dyn std::error::Error>> {
    let (xs, continuous) = x_positions(groups, numeric);
    let series = series_of(groups, &xs, m, plants, by_second.is_some());
    // a log range is evenly spaced in log: its values sit at equal steps, each one labelled
    let stepped = continuous && log_axis;
    let xlog = continuous && (log_axis || use_log(&xs.iter().map(|x| x.1).collect::<Vec<_>>()));
    let series: Vec<Series> = series
        .into_iter()
        .filter(|s| !s.points.is_empty())
        .collect();
    let all: Vec<f64> = series
        .iter()
        .flat_map(|s| s.points.iter().flat_map(|p| p.1.iter().copied()))
        .collect();
    // on a log x axis a y spanning a decade is drawn log too (an order of convergence is a slope)
    let ylog = use_log(&all) || (xlog && use_log_from(&all, 10.0));
    let (ylo, yhi) = all
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(tr(v, ylog)), b.max(tr(v, ylog)))
        });
    let pad = ((yhi - ylo) * 0.08).max(if ylog {
        0.1
    } else {
        1e-9f64.max(yhi.abs() * 0.05)
    });
    let (ylo, yhi) = (ylo - pad, yhi + pad);
    let xt: Vec<f64> = if stepped {
        (0..xs.len()).map(|i| i as f64).collect()
    } else {
        xs.iter().map(|x| tr(x.1, xlog)).collect()
    };
    let (xlo, xhi) = if stepped {
        (-0.3, xs.len() as f64 - 0.7)
    } else if continuous {
        let (a, b) = xt
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
                (a.min(v), b.max(v))
            });
        let p = (b - a) * 0.05;
        (a - p, b + p)
    } else {
        (-0.6, xs.len() as f64 - 0.4)
    };
    crate::plots::render_sized(path, SIZE, |root: &SvgArea<'_>| -> DrawResult {
        let (plot, legend) = root.split_horizontally(SIZE.0 - 260);
        let mut chart = ChartBuilder::on(&plot)
            .caption(format!("{title}: {}", METRICS[m]), (FONT, 26))
            .margin(16)
            .x_label_area_size(60)
            .y_label_area_size(90)
            .build_cartesian_2d(xlo..xhi, ylo..yhi)?;
        let labels = category_labels(&xs.iter().map(|x| x.0.clone()).collect::<Vec<_>>());
        let n = labels.len();
        let nx = if continuous && !stepped { 10 } else { n + 1 };
        let x_ticks = if continuous && !stepped {
            let (t, step) = nice_ticks(xlo, xhi, nx);
            if xlog {
                Ticks::of(&t.iter().map(|v| 10f64.powf(*v)).collect::<Vec<_>>(), None)
            } else {
                Ticks::of(&t, Some(step))
            }
        } else {
            Ticks::Fixed(0)
        };
        let (yt, ystep) = nice_ticks(ylo, yhi, 10);
        let y_ticks = if ylog {
            Ticks::of(&yt.iter().map(|v| 10f64.powf(*v)).collect::<Vec<_>>(), None)
        } else {
            Ticks::of(&yt, Some(ystep))
        };
        chart
            .configure_mesh()
            .x_desc(match (xlog, axis_name.strip_suffix(')')) {
                (true, Some(head)) => format!("{head}, log scale)"),
                (true, None) => format!("{axis_name} (log scale)"),
                (false, _) => axis_name.to_string(),
            })
            .y_desc(format!(
                "{}{}",
                describe(METRICS[m]),
                if ylog { " (log scale)" } else { "" }
            ))
            .axis_desc_style((FONT, 18))
            .label_style((FONT, 15))
            .x_labels(nx)
            .y_labels(10)
            .x_label_formatter(&|v| {
                if continuous && !stepped {
                    x_ticks.fmt(if xlog { 10f64.powf(*v) } else { *v })
                } else {
                    let i = v.round();
                    if (v - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < n {
                        labels[i as usize].clone()
                    } else {
                        String::new()
                    }
                }
            })
            .y_label_formatter(&|v| {
                if !ylog && v.abs() < 1e-9 * (yhi - ylo) {
                    "0".into()
                } else {
                    y_ticks.fmt(if ylog { 10f64.powf(*v) } else { *v })
                }
            })
            .light_line_style(RGBColor(242, 242, 242))
            .bold_line_style(RGBColor(218, 218, 218))
            .draw()?;
        let ns = series.len().max(1) as f64;
        let y = |v: f64| tr(v, ylog);
        let q = |s: &Stats, n: &str| s.quantile(n).unwrap_or(s.mean);
        for (si, se) in series.iter().enumerate() {
            let c = se.colour;
            let band: Vec<(f64, Stats, &Vec<f64>)> = se
                .points
                .iter()
                .filter_map(|(xi, v)| Stats::of(v).map(|s| (xt[*xi], s, v)))
                .collect();
            if continuous {
                for (lo, hi, alpha) in [("q05", "q95", 0.10), ("q25", "q75", 0.25)] {
                    let mut poly: Vec<(f64, f64)> =
                        band.iter().map(|b| (b.0, y(q(&b.1, lo)))).collect();
                    poly.extend(band.iter().rev().map(|b| (b.0, y(q(&b.1, hi)))));
                    chart
                        .draw_series(std::iter::once(Polygon::new(poly, c.mix(alpha).filled())))?;
                }
                let line: Vec<(f64, f64)> =
                    band.iter().map(|b| (b.0, y(q(&b.1, "median")))).collect();
                if se.dashed {
                    chart
                        .draw_series(DashedLineSeries::new(
                            line.clone(),
                            12,
                            8,
                            c.stroke_width(3),
                        ))?
                        .label(se.name.clone())
                        .legend(move |(x, yy)| {
                            DashedPathElement::new(
                                vec![(x, yy), (x + 30, yy)],
                                8,
                                5,
                                c.stroke_width(3),
                            )
                        });
                    chart
                        .draw_series(line.iter().map(|&p| Circle::new(p, 7, c.stroke_width(2))))?;
                } else {
                    chart
                        .draw_series(LineSeries::new(line.clone(), c.stroke_width(3)))?
                        .label(se.name.clone())
                        .legend(move |(x, yy)| {
                            PathElement::new(vec![(x, yy), (x + 30, yy)], c.stroke_width(3))
                        });
                    chart.draw_series(line.iter().map(|&p| Circle::new(p, 4, c.filled())))?;
                }
            } else {
                let w = 0.8 / ns;
                let off = (si as f64 - (ns - 1.0) / 2.0) * w;
                for b in &band {
                    let x = b.0 + off;
                    let (q25, q75) = (y(q(&b.1, "q25")), y(q(&b.1, "q75")));
                    chart.draw_series(std::iter::once(PathElement::new(
                        vec![(x, y(q(&b.1, "q05"))), (x, y(q(&b.1, "q95")))],
                        c.stroke_width(2),
                    )))?;
                    chart.draw_series(std::iter::once(Rectangle::new(
                        [(x - w * 0.38, q25), (x + w * 0.38, q75)],
                        c.mix(0.3).filled(),
                    )))?;
                    chart.draw_series(std::iter::once(Rectangle::new(
                        [(x - w * 0.38, q25), (x + w * 0.38, q75)],
                        c.stroke_width(1),
                    )))?;
                    let nv = b.2.len().max(1) as f64;
                    chart.draw_series(b.2.iter().enumerate().map(|(j, &v)| {
                        // the dots spread evenly across the box, in run order (reproducible)
                        let jx = x - w * 0.32 + w * 0.64 * (j as f64 + 0.5) / nv;
                        Circle::new((jx, y(v)), 2, BLACK.mix(0.45).filled())
                    }))?;
                    let med = y(q(&b.1, "median"));
                    chart.draw_series(std::iter::once(PathElement::new(
                        vec![(x - w * 0.42, med), (x + w * 0.42, med)],
                        BLACK.stroke_width(3),
                    )))?;
                }
                chart
                    .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())?
                    .label(se.name.clone())
                    .legend(move |(x, yy)| {
                        Rectangle::new([(x, yy - 7), (x + 30, yy + 7)], c.mix(0.5).filled())
                    });
            }
        }
        // grid points whose runs all stopped or were invalid: a × at the bottom, not a gap
        let any_failed = series.iter().any(|s| !s.failed.is_empty());
        for (si, se) in series.iter().enumerate() {
            let off = if continuous {
                0.0
            } else {
                (si as f64 - (ns - 1.0) / 2.0) * 0.8 / ns
            };
            let yb = ylo + 0.04 * (yhi - ylo);
            for &xi in &se.failed {
                let x = xt[xi] + off;
                chart.draw_series(std::iter::once(Cross::new(
                    (x, yb),
                    7,
                    se.colour.stroke_width(3),
                )))?;
            }
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            // plotters puts the text `legend_area_size` (default 30) after the glyph's start,
            // and the glyphs here are 30 wide: 42 leaves 12 pixels between glyph and text
            .legend_area_size(42)
            .label_font((FONT, 16))
            .background_style(WHITE.mix(0.9))
            .border_style(RGBColor(110, 110, 110))
            .draw()?;
        let counts = series
            .iter()
            .flat_map(|s| s.points.iter().map(|p| p.1.len()))
            .max()
            .unwrap_or(0);
        // a band or a box is only named when there is one to see (more than one run)
        let mut notes: Vec<String> = match (continuous, counts > 1) {
            (true, true) => vec![
                "line: median over runs".into(),
                "dark band: 25–75%".into(),
                "light band: 5–95%".into(),
            ],
            (false, true) => vec![
                "box: 25–75% of runs".into(),
                "black bar: median".into(),
                "whisker: 5–95%".into(),
                "dots: one per run".into(),
            ],
            (true, false) => vec!["line: the run at each point".into()],
            (false, false) => vec!["bar: the run at each point".into()],
        };
        notes.push(if counts == 1 {
            "1 run per point".to_string()
        } else {
            format!("up to {counts} ok runs per point")
        });
        if continuous && series.iter().any(|s| s.dashed) {
            notes.push("dashed: drawn over solid".into());
        }
        if any_failed {
            notes.push("×: no ok run at the point".into());
        }
        for (i, t) in notes.iter().enumerate() {
            legend.draw(&Text::new(
                t.clone(),
                (10, 80 + 26 * i as i32),
                (FONT, 16).into_font().color(&BLACK),
            ))?;
        }
        Ok(())
    })?;
    Ok(())
}

fn draw_contact(
    path: &Path,
    groups: &[Group<'_>],
    axis_name: &str,
    plants: &[String],
    title: &str,
) -> Result<(), Box<dyn std::error::Error>> {
    let (xs, _) = x_positions(groups, false);
    crate::plots::render_sized(path, SIZE, |root: &SvgArea<'_>| -> DrawResult {
        let mut chart = ChartBuilder::on(root)
            .caption(
                format!("{title}: contact rate with its 95% Wilson interval"),
                (FONT, 26),
            )
            .margin(16)
            .x_label_area_size(60)
            .y_label_area_size(90)
            .build_cartesian_2d(-0.6..xs.len() as f64 - 0.4, -0.02..1.02)?;
        let labels = category_labels(&xs.iter().map(|x| x.0.clone()).collect::<Vec<_>>());
        let n = labels.len();
        chart
            .configure_mesh()
            .x_desc(axis_name)
            .y_desc("runs with a contact / ok runs")
            .axis_desc_style((FONT, 18))
            .label_style((FONT, 15))
            .x_labels(n + 1)
            .x_label_formatter(&|v| {
                let i = v.round();
                if (v - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < n {
                    labels[i as usize].clone()
                } else {
                    String::new()
                }
            })
            .y_label_formatter(&|v| format!("{:.0}%", v * 100.0))
            .light_line_style(RGBColor(242, 242, 242))
            .bold_line_style(RGBColor(218, 218, 218))
            .draw()?;
        let np = plants.len().max(1) as f64;
        for (pi, plant) in plants.iter().enumerate() {
            let c = PLANT_COLOURS[pi % PLANT_COLOURS.len()];
            let off = (pi as f64 - (np - 1.0) / 2.0) * 0.25;
            let mut pts = Vec::new();
            for g in groups.iter().filter(|g| &g.plant == plant) {
                let label = g.axes.first().cloned().unwrap_or_else(|| "all runs".into());
                let Some(xi) = xs.iter().position(|x| x.0 == label) else {
                    continue;
                };
                let (k, nn) = g.contacts();
                if nn == 0 {
                    // no ok run: a × at 0 and the count, not a gap
                    let x = xi as f64 + off;
                    chart.draw_series(std::iter::once(Cross::new(
                        (x, 0.0),
                        8,
                        c.stroke_width(3),
                    )))?;
                    chart.draw_series(std::iter::once(Text::new(
                        format!("no ok run of {}", g.rows.len()),
                        (x + 0.05, 0.04 + 0.05 * pi as f64),
                        (FONT, 16)
                            .into_font()
                            .color(&BLACK)
                            .pos(Pos::new(HPos::Left, VPos::Center)),
                    )))?;
                    continue;
                }
                let (lo, hi) = wilson(k, nn);
                pts.push((xi as f64 + off, k as f64 / nn as f64, lo, hi, k, nn));
            }
            for p in &pts {
                chart.draw_series(std::iter::once(PathElement::new(
                    vec![(p.0, p.2), (p.0, p.3)],
                    c.stroke_width(3),
                )))?;
                for yv in [p.2, p.3] {
                    chart.draw_series(std::iter::once(PathElement::new(
                        vec![(p.0 - 0.05, yv), (p.0 + 0.05, yv)],
                        c.stroke_width(3),
                    )))?;
                }
                chart.draw_series(std::iter::once(Text::new(
                    format!("{}/{}", p.4, p.5),
                    (p.0 + 0.07, p.1),
                    (FONT, 16)
                        .into_font()
                        .color(&BLACK)
                        .pos(Pos::new(HPos::Left, VPos::Center)),
                )))?;
            }
            chart
                .draw_series(pts.iter().map(|p| Circle::new((p.0, p.1), 7, c.filled())))?
                .label(format!("{plant} plant"))
                .legend(move |(x, y)| Circle::new((x + 15, y), 7, c.filled()));
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .label_font((FONT, 16))
            .background_style(WHITE)
            .border_style(RGBColor(110, 110, 110))
            .draw()?;
        Ok(())
    })?;
    Ok(())
}

/// A colour on a blue → yellow scale for `t` in `[0, 1]`.
fn scale_colour(t: f64) -> RGBColor {
    let t = t.clamp(0.0, 1.0);
    let stops = [
        (68.0, 1.0, 84.0),
        (59.0, 82.0, 139.0),
        (33.0, 145.0, 140.0),
        (94.0, 201.0, 98.0),
        (253.0, 231.0, 37.0),
    ];
    let f = t * (stops.len() - 1) as f64;
    let i = (f.floor() as usize).min(stops.len() - 2);
    let u = f - i as f64;
    let (a, b) = (stops[i], stops[i + 1]);
    let mix = |x: f64, y: f64| (x + (y - x) * u).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

fn draw_heatmap(
    path: &Path,
    groups: &[&Group<'_>],
    m: usize,
    x_name: &str,
    y_name: &str,
    plant: &str,
    title: &str,
) -> Result<(), Box<dyn std::error::Error>> {
    let mut xl: Vec<String> = Vec::new();
    let mut yl: Vec<String> = Vec::new();
    for g in groups {
        if !xl.contains(&g.axes[1]) {
            xl.push(g.axes[1].clone());
        }
        if !yl.contains(&g.axes[0]) {
            yl.push(g.axes[0].clone());
        }
    }
    let cells: Vec<(usize, usize, Option<f64>)> = groups
        .iter()
        .map(|g| {
            let xi = xl.iter().position(|x| *x == g.axes[1]).unwrap_or(0);
            let yi = yl.iter().position(|y| *y == g.axes[0]).unwrap_or(0);
            (
                xi,
                yi,
                Stats::of(&g.values(m)).and_then(|s| s.quantile("median")),
            )
        })
        .collect();
    let vals: Vec<f64> = cells.iter().filter_map(|c| c.2).collect();
    let log = use_log(&vals);
    let (lo, hi) = vals
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(tr(v, log)), b.max(tr(v, log)))
        });
    let span = if hi > lo { hi - lo } else { 1.0 };
    let cell_ticks = Ticks::of(&vals, None);
    let bar_values: Vec<f64> = (0..=4)
        .map(|i| {
            let v = lo + f64::from(i) / 4.0 * span;
            if log { 10f64.powf(v) } else { v }
        })
        .collect();
    let bar_ticks = Ticks::of(&bar_values, None);
    crate::plots::render_sized(path, SIZE, |root: &SvgArea<'_>| -> DrawResult {
        let (plot, bar) = root.split_horizontally(SIZE.0 - 170);
        let mut chart = ChartBuilder::on(&plot)
            .caption(
                format!("{title}: median {} ({plant} plant)", METRICS[m]),
                (FONT, 24),
            )
            .margin(16)
            .x_label_area_size(60)
            .y_label_area_size(110)
            .build_cartesian_2d(-0.5..xl.len() as f64 - 0.5, -0.5..yl.len() as f64 - 0.5)?;
        let (nx, ny) = (xl.len(), yl.len());
        let (xlab, ylab) = (category_labels(&xl), category_labels(&yl));
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc(x_name)
            .y_desc(y_name)
            .axis_desc_style((FONT, 18))
            .label_style((FONT, 15))
            .x_labels(nx + 1)
            .y_labels(ny + 1)
            .x_label_formatter(&|v| {
                let i = v.round();
                if (v - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < nx {
                    xlab[i as usize].clone()
                } else {
                    String::new()
                }
            })
            .y_label_formatter(&|v| {
                let i = v.round();
                if (v - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < ny {
                    ylab[i as usize].clone()
                } else {
                    String::new()
                }
            })
            .draw()?;
        for &(xi, yi, v) in &cells {
            let (x, y) = (xi as f64, yi as f64);
            let colour = v.map_or(RGBColor(200, 200, 200), |v| {
                scale_colour((tr(v, log) - lo) / span)
            });
            chart.draw_series(std::iter::once(Rectangle::new(
                [(x - 0.5, y - 0.5), (x + 0.5, y + 0.5)],
                colour.filled(),
            )))?;
            let t = v.map_or("—".to_string(), |v| cell_ticks.fmt(v));
            let dark = v.is_some_and(|v| (tr(v, log) - lo) / span < 0.6);
            chart.draw_series(std::iter::once(Text::new(
                t,
                (x, y),
                (FONT, 16)
                    .into_font()
                    .color(if dark { &WHITE } else { &BLACK })
                    .pos(Pos::new(HPos::Center, VPos::Center)),
            )))?;
        }
        // colour bar
        let (top, bottom) = (80, SIZE.1 as i32 - 100);
        for py in top..bottom {
            let t = 1.0 - (py - top) as f64 / (bottom - top) as f64;
            bar.draw(&Rectangle::new(
                [(20, py), (50, py + 1)],
                scale_colour(t).filled(),
            ))?;
        }
        for (i, bv) in bar_values.iter().enumerate() {
            let t = i as f64 / 4.0;
            let py = bottom - ((bottom - top) as f64 * t) as i32;
            bar.draw(&Text::new(
                bar_ticks.fmt(*bv),
                (56, py),
                (FONT, 15)
                    .into_font()
                    .color(&BLACK)
                    .pos(Pos::new(HPos::Left, VPos::Center)),
            ))?;
        }
        bar.draw(&Text::new(
            if log { "median (log)" } else { "median" },
            (10, 50),
            (FONT, 16).into_font().color(&BLACK),
        ))?;
        Ok(())
    })?;
    Ok(())
}
