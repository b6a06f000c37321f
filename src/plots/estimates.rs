//! The parameter estimates: each slot of every robot's θ_hat over time against the true θ*,
//! and the norm of the estimate against the B-MRAC bound M_θ.

use super::data::RunData;
use super::kit::legend::layout;
use super::kit::panel::{Panel, TIME_DESC, draw_panel};
use super::kit::render::{Area, DrawResult};
use super::kit::scale::{YAxis, fmt_num, linear_axis};
use super::kit::series::{coincidence_ranks, family_lines, mean_of};
use super::kit::style::{
    BOUND_RED, DARK, FAMILY_SWATCH, Glyph, Item, Line, MEAN_ORANGE, Stroke, item,
};
use crate::adaptation::Theta;
use crate::plant::RobotModel;

/// One panel: its y axis description, lines and axis.
struct Spec {
    y_desc: String,
    lines: Vec<Line>,
    y: YAxis,
}

/// The run and its true parameters, for drawing the estimates.
struct Estimates<'d, 'a> {
    d: &'d RunData<'a>,
    n: usize,
    many: bool,
    /// Robot `i`'s true θ*.
    stars: Vec<Theta>,
}

/// Draws the parameter-estimates figure of the run `d`.
pub(super) fn parameters(root: &Area<'_>, d: &RunData<'_>) -> DrawResult {
    let model = d.model;
    let unicycle = model
        .robots()
        .iter()
        .any(|r| matches!(r, RobotModel::Unicycle(_)));
    let slots: &[&str] = if unicycle {
        &["m11", "m12", "c"]
    } else {
        &["m"]
    };
    let bound = model.adaptation().bound;
    let e = Estimates {
        d,
        n: model.len(),
        many: d.many_robots(),
        stars: model.robots().iter().map(|r| r.theta_star()).collect(),
    };
    let mut specs: Vec<Spec> = slots
        .iter()
        .enumerate()
        .map(|(s, name)| e.slot_panel(s, name))
        .collect();
    specs.push(e.norm_panel(bound));
    let legend = e.legend(slots.len(), bound);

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

impl Estimates<'_, '_> {
    /// The θ* value `f(i)` every robot shares, if they do.
    fn shared(&self, f: &dyn Fn(usize) -> f64) -> Option<f64> {
        let v0 = f(0);
        (0..self.n)
            .all(|i| (f(i) - v0).abs() <= 1e-9 * v0.abs().max(1.0))
            .then_some(v0)
    }

    /// The true value `f(i)` as dashed horizontal lines: one if shared, else one per robot.
    fn star_lines(&self, f: &dyn Fn(usize) -> f64) -> Vec<Line> {
        let t = self.d.t_span;
        match self.shared(f) {
            Some(v) => vec![Line {
                pts: vec![(t.0, v), (t.1, v)],
                stroke: Stroke::dashed(DARK, 2),
            }],
            None => (0..self.n)
                .map(|i| Line {
                    pts: vec![(t.0, f(i)), (t.1, f(i))],
                    stroke: Stroke::dashed(if self.many { DARK } else { self.d.colour(i) }, 1),
                })
                .collect(),
        }
    }

    /// A line per robot: shaded with the mean over robots for many, else in the robots'
    /// colours (dashed, then dotted, where estimates coincide, e.g. all c = 0).
    fn robot_lines(&self, sets: Vec<Vec<(f64, f64)>>) -> Vec<Line> {
        if self.many {
            let mean = mean_of(&sets);
            let colours: Vec<_> = (0..sets.len()).map(|i| self.d.colour(i)).collect();
            let mut l = family_lines(sets, &colours);
            l.push(Line {
                pts: mean,
                stroke: Stroke::solid(MEAN_ORANGE, 2),
            });
            l
        } else {
            let ranks = coincidence_ranks(&sets);
            sets.into_iter()
                .zip(ranks)
                .enumerate()
                .map(|(i, (pts, rank))| Line {
                    pts,
                    stroke: Stroke::ranked(self.d.colour(i), 2, rank),
                })
                .collect()
        }
    }

    /// The panel of slot `s` (named `name`) of the estimates.
    fn slot_panel(&self, s: usize, name: &str) -> Spec {
        let d = self.d;
        let sets: Vec<Vec<(f64, f64)>> = (0..self.n)
            .map(|i| d.series(|k| d.rec.theta_hat[k][i][s]))
            .collect();
        let mut lines = self.star_lines(&|i| self.stars[i][s]);
        lines.extend(self.robot_lines(sets));
        let y = linear_axis(lines.iter().flat_map(|l| l.pts.iter().map(|p| p.1)), &[]);
        Spec {
            y_desc: format!("estimate of {name} (kg)"),
            lines,
            y,
        }
    }

    /// The panel of the norm of the estimates, with the bound M_θ.
    fn norm_panel(&self, bound: f64) -> Spec {
        let d = self.d;
        let sets: Vec<Vec<(f64, f64)>> = (0..self.n)
            .map(|i| d.series(|k| d.rec.theta_hat[k][i].norm()))
            .collect();
        let mut lines = self.star_lines(&|i| self.stars[i].norm());
        lines.push(Line {
            pts: vec![(d.t_span.0, bound), (d.t_span.1, bound)],
            stroke: Stroke::dashed(BOUND_RED, 2),
        });
        lines.extend(self.robot_lines(sets));
        let y = linear_axis(lines.iter().flat_map(|l| l.pts.iter().map(|p| p.1)), &[0.0]);
        Spec {
            y_desc: "norm of the estimate |θ_hat| (kg)".into(),
            lines,
            y,
        }
    }

    /// Each robot's largest coincidence rank over the panels (slots and norm), as its curves
    /// are drawn.
    fn legend_ranks(&self, n_slots: usize) -> Vec<usize> {
        let d = self.d;
        let mut ranks = vec![0; self.n];
        let mut fold = |sets: Vec<Vec<(f64, f64)>>| {
            for (r, k) in ranks.iter_mut().zip(coincidence_ranks(&sets)) {
                *r = (*r).max(k);
            }
        };
        for s in 0..n_slots {
            fold(
                (0..self.n)
                    .map(|i| d.series(|k| d.rec.theta_hat[k][i][s]))
                    .collect(),
            );
        }
        fold(
            (0..self.n)
                .map(|i| d.series(|k| d.rec.theta_hat[k][i].norm()))
                .collect(),
        );
        ranks
    }

    /// The robots (or their shades and mean), the true θ* and the bound.
    fn legend(&self, n_slots: usize, bound: f64) -> Vec<Item> {
        let n = self.n;
        let mut legend = Vec::new();
        if self.many {
            legend.push(item(
                format!("robots 0–{} (each in its colour)", n - 1),
                Glyph::Line(Stroke::solid(FAMILY_SWATCH, 1)),
            ));
            legend.push(item(
                "mean over robots",
                Glyph::Line(Stroke::solid(MEAN_ORANGE, 2)),
            ));
        } else {
            // the legend draws each robot as its curves are drawn: dashed (dotted) where it
            // lies on an earlier robot's curve in some panel
            for (i, &rank) in self.legend_ranks(n_slots).iter().enumerate() {
                let label = match rank {
                    0 => format!("robot {i}"),
                    _ => format!("robot {i} (on an earlier robot's curve)"),
                };
                legend.push(item(
                    label,
                    Glyph::Line(Stroke::ranked(self.d.colour(i), 2, rank)),
                ));
            }
        }
        let all_shared = (0..n_slots).all(|s| self.shared(&|i| self.stars[i][s]).is_some());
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
        legend
    }
}
