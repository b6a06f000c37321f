//! A run's recording as the figures read it: checked once against its scenario, thinned to at
//! most [`MAX_POINTS_PER_LINE`] samples, with the robots' colours.

use nalgebra::Vector2;
use plotters::style::RGBColor;

use super::kit::scale::{finite_span, fmt_num};
use super::kit::style::palette;
use crate::recording::MemoryObserver;
use crate::scenario::Model;

/// Above this many robots (or leaders) lines are drawn as one colour family with a summary.
pub const MAX_LABELLED_ROBOTS: usize = 12;
/// Above this many edges lines are drawn as one colour family with a summary.
pub const MAX_LABELLED_EDGES: usize = 30;
/// Longer recordings are thinned (evenly, last sample kept) to this many points per line.
pub const MAX_POINTS_PER_LINE: usize = 2000;

/// A run of a scenario, checked: every sample has all robots, estimates and leaders.
pub(super) struct RunData<'a> {
    pub(super) model: &'a Model,
    pub(super) rec: &'a MemoryObserver,
    /// Samples drawn (all, or evenly thinned).
    pub(super) idx: Vec<usize>,
    /// (t_first, t_last), s.
    pub(super) t_span: (f64, f64),
    /// Robot `i`'s colour.
    colours: Vec<RGBColor>,
}

impl<'a> RunData<'a> {
    /// `rec` checked against `model`, or why it does not fit.
    pub(super) fn new(model: &'a Model, rec: &'a MemoryObserver) -> Result<Self, String> {
        let n_t = rec.t.len();
        if n_t == 0 {
            return Err("the recording has no samples".into());
        }
        let (n, n_l) = (model.len(), model.leader_robots().len());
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
        if model.leader_robots().iter().any(|&i| i >= n) {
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

    /// Robot `i`'s colour in every figure.
    pub(super) fn colour(&self, i: usize) -> RGBColor {
        self.colours[i]
    }

    /// The time of the last sample, s.
    pub(super) fn t_end(&self) -> f64 {
        self.rec.t.last().copied().unwrap_or(0.0)
    }

    /// Too many robots to name each in a legend.
    pub(super) fn many_robots(&self) -> bool {
        self.model.len() > MAX_LABELLED_ROBOTS
    }

    /// Too many leader robots to name each in a legend.
    pub(super) fn many_leaders(&self) -> bool {
        self.model.leader_robots().len() > MAX_LABELLED_ROBOTS
    }

    /// Too many edges to name each in a legend.
    pub(super) fn many_edges(&self) -> bool {
        self.model.graph().edges().len() > MAX_LABELLED_EDGES
    }

    /// `(t, f(k))` over the drawn samples, non-finite values dropped.
    pub(super) fn series(&self, f: impl Fn(usize) -> f64) -> Vec<(f64, f64)> {
        self.idx
            .iter()
            .map(|&k| (self.rec.t[k], f(k)))
            .filter(|(t, v)| t.is_finite() && v.is_finite())
            .collect()
    }

    /// Robot `i`'s position at sample `k`, m.
    pub(super) fn position(&self, k: usize, i: usize) -> Vector2<f64> {
        self.rec.robots[k][i].position
    }

    /// The subtitle of a run's figure: scenario, sizes, time span.
    pub(super) fn subtitle(&self) -> String {
        format!(
            "scenario {} · {} robots, {} edges, {} virtual leaders · t = {} … {} s",
            self.model.name(),
            self.model.len(),
            self.model.graph().edges().len(),
            self.model.leader_robots().len(),
            fmt_num(self.t_span.0),
            fmt_num(self.t_span.1),
        )
    }
}

/// Indices of at most [`MAX_POINTS_PER_LINE`] evenly spread samples, first and last included.
pub(super) fn sample_indices(n: usize) -> Vec<usize> {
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
