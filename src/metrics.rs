//! The paper's claims as numbers: tracking, formation and orientation errors, separation,
//! clearance and the bound on the estimates, accumulated incrementally as a run goes.
//!
//! The canonical figures (spec §7) are taken at the output times, so anyone can recompute them
//! from `trajectory.csv`; [`EveryStep`] keeps the same extremes over every plant step.
//!
//! | key                                      | meaning                                         | unit |
//! |------------------------------------------|-------------------------------------------------|------|
//! | `tracking_error_final`                   | `|p_i − p_ri|` at the end, per leader           | m    |
//! | `tracking_error_max_last_quarter`        | its max over `t ≥ 0.75 T`, per leader           | m    |
//! | `formation_error_max_abs_last_quarter`   | max over edges and `t ≥ 0.75 T` of `|‖p_i − p_j‖ − d_ij|` | m |
//! | `orientation_error_final`                | angle between `p_1 − p_0` and `p_r1 − p_r0` (first two leaders) | rad |
//! | `min_center_distance`                    | smallest `‖p_i − p_j‖` over all pairs (absent with one robot) | m |
//! | `min_clearance`                          | smallest signed distance between collision shapes (negative: the deepest overlap; absent with one robot) | m |
//! | `theta_norm_max`                         | largest `|θ̂_i|`                                 | —    |

use nalgebra::Vector2;
use serde::Serialize;

use crate::adaptation::Theta;
pub(crate) use crate::geometry::{Separation, SeparationProbe};
use crate::plant::{ContactRecord, IntegratorReport, PlantFigures, PlantReport, RobotState};
use crate::reference::LeaderState;
use crate::scenario::Model;

/// Start of the "last quarter" window, as a fraction of the duration.
pub const LAST_QUARTER: f64 = 0.75;

/// True for a separation figure of a run with one robot: there is no pair, the minimum over
/// none is infinite, and `metrics.json` leaves the key out rather than write `null` for it.
fn no_pair(v: &f64) -> bool {
    v.is_infinite()
}

/// Extremes over every plant step (not only output times).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct EveryStep {
    /// m (infinite, and left out of `metrics.json`, with one robot).
    #[serde(skip_serializing_if = "no_pair")]
    pub min_center_distance: f64,
    /// Signed (negative: the deepest overlap), m (infinite, and left out of `metrics.json`, with
    /// one robot).
    #[serde(skip_serializing_if = "no_pair")]
    pub min_clearance: f64,
    /// Largest `|θ̂|`.
    pub theta_norm_max: f64,
}

/// How a run ended (`metrics.json` → `status`: `completed`, or `stopped: <why>`).
#[derive(Debug, Clone, PartialEq, Eq)]
#[non_exhaustive]
pub enum Status {
    /// The run reached its end.
    Completed,
    /// The run stopped early, for the reason given (the run's error, as text).
    Stopped(String),
}

impl Status {
    /// Whether the run reached its end.
    pub fn is_completed(&self) -> bool {
        matches!(self, Self::Completed)
    }
}

impl std::fmt::Display for Status {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Completed => f.write_str("completed"),
            Self::Stopped(why) => write!(f, "stopped: {why}"),
        }
    }
}

impl Serialize for Status {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

/// The metrics file's content (spec §7 plus context).
///
/// The paper's claims on its own scenario, read from a run's metrics (the figures of the
/// README's "Reference run"):
///
/// ```
/// let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scenarios/paper_circle.toml");
/// let model = flotilla::load(&path, flotilla::Overrides::default())?;
/// let m = flotilla::run(&model, flotilla::PlantKind::Ideal, &mut [], Default::default()).metrics;
/// assert!(m.status.is_completed());
/// // Theorem 3: both leaders track their virtual leader, the formation holds its shape and
/// // orientation, and the estimates stay bounded by (16)
/// assert!(m.tracking_error_max_last_quarter.iter().all(|e| *e < 5e-3), "{:?}", m.tracking_error_max_last_quarter);
/// assert!(m.formation_error_max_abs_last_quarter < 0.1);
/// assert!(m.orientation_error_final.expect("two leaders").abs() < 5e-3);
/// assert!(m.theta_norm_max <= model.adaptation().bound);
/// // metrics.json is this struct serialised
/// let json = serde_json::to_value(&m).expect("serialises");
/// assert_eq!(json["status"], "completed");
/// # Ok::<(), flotilla::ScenarioError>(())
/// ```
#[derive(Debug, Clone, PartialEq, Serialize)]
#[non_exhaustive]
pub struct Metrics {
    /// Scenario name.
    pub scenario: String,
    /// The plant's name ([`crate::plant::Plant::name`]).
    pub plant: String,
    /// Whether the run completed, or why it stopped.
    pub status: Status,
    /// Simulated time reached, s.
    pub t_end_secs: f64,
    /// Plant step, s (an error-controlled integrator: the mean accepted step; see
    /// `integrator`).
    pub dt_secs: f64,
    /// Robot index of each leader.
    pub leader_robots: Vec<usize>,
    /// m, per leader.
    pub tracking_error_final: Vec<f64>,
    /// m, per leader.
    pub tracking_error_max_last_quarter: Vec<f64>,
    /// m.
    pub formation_error_max_abs_last_quarter: f64,
    /// m, per edge at the end.
    pub formation_error_final: Vec<f64>,
    /// Edges `[i, j, d_ij]` in the order of `formation_error_final`.
    pub edges: Vec<(usize, usize, f64)>,
    /// rad; `null` with fewer than two leaders.
    pub orientation_error_final: Option<f64>,
    /// Smallest centre distance between two robots, m. With one robot there is no pair: it is
    /// infinite, and `metrics.json` leaves the key out (a run's distance to the obstacles is
    /// `min_obstacle_clearance`).
    #[serde(skip_serializing_if = "no_pair")]
    pub min_center_distance: f64,
    /// Smallest signed distance between two robots' shapes (negative: the depth of the deepest
    /// overlap), m; left out with one robot, as `min_center_distance`.
    #[serde(skip_serializing_if = "no_pair")]
    pub min_clearance: f64,
    /// Smallest signed distance between a robot and an obstacle, m (`null` without obstacles).
    pub min_obstacle_clearance: Option<f64>,
    /// Largest `|θ̂_i|` over robots and output times.
    pub theta_norm_max: f64,
    /// `θ̂` of each robot at the end.
    pub theta_hat_final: Vec<Vec<f64>>,
    /// `θ*` of each robot.
    pub theta_star: Vec<Vec<f64>>,
    /// `M_θ`.
    pub theta_bound: f64,
    /// A plant that resolves contact (physics): number of robot–robot and robot–obstacle
    /// contacts that started.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub contact_count: Option<usize>,
    /// A plant that resolves contact: every contact episode.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub contacts: Option<Vec<ContactRecord>>,
    /// The plant's own block of figures, under its name (physics: wheel slip, saturation,
    /// steps).
    #[serde(flatten, skip_serializing_if = "Option::is_none")]
    pub plant_figures: Option<PlantFigures>,
    /// Error-controlled integrators only: their counters.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub integrator: Option<IntegratorReport>,
    /// The same extremes over every plant step.
    pub every_step: EveryStep,
    /// The safety figures (`crate::safety::report`): only with a `[safety]` section.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub safety: Option<crate::safety::SafetyReport>,
    /// Wall-clock time of the run, s.
    pub wall_time_secs: f64,
}

/// Accumulates [`Metrics`] sample by sample.
#[derive(Debug, Clone)]
pub struct MetricsAccumulator {
    probe: SeparationProbe,
    n_params: usize,
    last_quarter_from: f64,
    leader_robots: Vec<usize>,
    /// The first two leaders on the first reference: they set the orientation.
    orientation_pair: Option<(usize, usize)>,
    edges: Vec<(usize, usize, f64)>,
    safety: Option<crate::safety::SafetyAccumulator>,
    m: Metrics,
}

impl MetricsAccumulator {
    /// For a run of `model` on `plant`.
    pub fn new(model: &Model, plant: &str, dt: f64) -> Self {
        let np = model.kind().n_params();
        let edges: Vec<_> = model
            .graph()
            .edges()
            .iter()
            .map(|e| (e.i, e.j, e.spacing))
            .collect();
        Self {
            probe: SeparationProbe::new(model.shapes(), model.obstacles()),
            n_params: np,
            last_quarter_from: LAST_QUARTER * model.duration(),
            leader_robots: model.leader_robots().to_vec(),
            orientation_pair: (1..model.leader_robots().len())
                .find(|&k| model.leaders().family[k] == model.leaders().family[0])
                .map(|k| (0, k)),
            m: Metrics {
                scenario: model.name().to_string(),
                plant: plant.to_string(),
                status: Status::Completed,
                t_end_secs: 0.0,
                dt_secs: dt,
                leader_robots: model.leader_robots().to_vec(),
                tracking_error_final: vec![0.0; model.leader_robots().len()],
                tracking_error_max_last_quarter: vec![0.0; model.leader_robots().len()],
                formation_error_max_abs_last_quarter: 0.0,
                formation_error_final: vec![0.0; edges.len()],
                edges: edges.clone(),
                orientation_error_final: None,
                min_center_distance: f64::INFINITY,
                min_clearance: f64::INFINITY,
                min_obstacle_clearance: None,
                theta_norm_max: 0.0,
                theta_hat_final: Vec::new(),
                theta_star: model
                    .robots()
                    .iter()
                    .map(|r| r.theta_star().as_slice()[..np].to_vec())
                    .collect(),
                theta_bound: model.adaptation().bound,
                contact_count: None,
                contacts: None,
                plant_figures: None,
                integrator: None,
                every_step: EveryStep {
                    min_center_distance: f64::INFINITY,
                    min_clearance: f64::INFINITY,
                    theta_norm_max: 0.0,
                },
                safety: None,
                wall_time_secs: 0.0,
            },
            edges,
            safety: crate::safety::SafetyAccumulator::new(
                model.safety(),
                model.leader_robots(),
                model.graph(),
                model.initial(),
            ),
        }
    }

    /// Takes one output sample.
    pub fn observe(
        &mut self,
        t: f64,
        robots: &[RobotState],
        theta_hat: &[Theta],
        leaders: &[LeaderState],
    ) {
        let lq = t >= self.last_quarter_from - 1e-9;
        for (k, &r) in self.leader_robots.iter().enumerate() {
            let e = (robots[r].position - leaders[k].position).norm();
            self.m.tracking_error_final[k] = e;
            if lq {
                let m = &mut self.m.tracking_error_max_last_quarter[k];
                *m = m.max(e);
            }
        }
        for (k, &(i, j, d)) in self.edges.iter().enumerate() {
            let e = ((robots[i].position - robots[j].position).norm() - d).abs();
            self.m.formation_error_final[k] = e;
            if lq {
                self.m.formation_error_max_abs_last_quarter =
                    self.m.formation_error_max_abs_last_quarter.max(e);
            }
        }
        if let Some((ka, kb)) = self.orientation_pair {
            let (a, b) = (self.leader_robots[ka], self.leader_robots[kb]);
            let v = robots[b].position - robots[a].position;
            let w = leaders[kb].position - leaders[ka].position;
            self.m.orientation_error_final = Some(angle_between(v, w));
        }
        let sep = self.probe.measure(robots);
        self.m.min_center_distance = self.m.min_center_distance.min(sep.min_center_distance);
        self.m.min_clearance = self.m.min_clearance.min(sep.min_clearance);
        if self.probe.has_obstacles() {
            let oc = self.probe.obstacle_clearance(robots);
            self.m.min_obstacle_clearance =
                Some(self.m.min_obstacle_clearance.map_or(oc, |m| m.min(oc)));
        }
        let tn = theta_hat.iter().map(|t| t.norm()).fold(0.0, f64::max);
        self.m.theta_norm_max = self.m.theta_norm_max.max(tn);
        self.m.theta_hat_final = theta_hat
            .iter()
            .map(|t| t.as_slice()[..self.n_params].to_vec())
            .collect();
        self.m.t_end_secs = t;
        if let Some(s) = &mut self.safety {
            s.observe(t, robots, leaders);
        }
        self.observe_step(robots, theta_hat, Some(sep));
    }

    /// Takes the every-step extremes (pass `sep` if already measured).
    pub fn observe_step(
        &mut self,
        robots: &[RobotState],
        theta_hat: &[Theta],
        sep: Option<Separation>,
    ) {
        let e = &mut self.m.every_step;
        match sep {
            Some(sep) => {
                e.min_center_distance = e.min_center_distance.min(sep.min_center_distance);
                e.min_clearance = e.min_clearance.min(sep.min_clearance);
            }
            None => {
                self.probe
                    .lower_extremes(robots, &mut e.min_center_distance, &mut e.min_clearance);
            }
        }
        // the largest norm is the root of the largest squared norm (the root is monotonic)
        let n2 = theta_hat
            .iter()
            .map(|t| t.norm_squared())
            .fold(f64::NEG_INFINITY, f64::max);
        if n2 >= 0.0 {
            e.theta_norm_max = e.theta_norm_max.max(n2.sqrt());
        }
    }

    /// Takes what the plant reports at the end: the physics plant's contacts, constraint and
    /// slip, or an error-controlled pair's steps (its mean step becomes `dt_secs`).
    pub fn absorb(&mut self, report: &PlantReport) {
        let m = &mut self.m;
        if let Some(integrator) = &report.integrator {
            m.dt_secs = m.t_end_secs / integrator.accepted_steps.max(1) as f64;
            m.integrator = Some(integrator.clone());
        }
        if let Some(contacts) = &report.contacts {
            m.contact_count = Some(contacts.len());
            m.contacts = Some(contacts.clone());
        }
        if let Some(c) = report.min_clearance {
            m.every_step.min_clearance = m.every_step.min_clearance.min(c);
        }
        if let Some(f) = &report.figures {
            m.plant_figures = Some(f.clone());
        }
    }

    /// Marks the run as stopped early.
    pub fn stopped(&mut self, why: &str) {
        self.m.status = Status::Stopped(why.to_string());
    }

    /// The metrics so far.
    pub fn metrics(&self) -> &Metrics {
        &self.m
    }

    /// Takes the laws' final sampled state (the safety filter's counters): call once, after
    /// [`Self::absorb`].
    pub fn absorb_laws(&mut self, layout: &crate::control_pass::LawLayout, sampled: &[f64]) {
        if let Some(s) = &self.safety {
            self.m.safety = Some(s.finish(self.m.every_step.min_center_distance, layout, sampled));
        }
    }

    /// Finishes.
    pub fn finish(self) -> Metrics {
        self.m
    }
}

/// Unsigned angle between two vectors, rad in `[0, π]`.
pub fn angle_between(v: Vector2<f64>, w: Vector2<f64>) -> f64 {
    (v.x * w.y - v.y * w.x).atan2(v.dot(&w)).abs()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::{Figure, Part};

    fn paper() -> Model {
        crate::scenario::parse(
            include_str!("../assets/scenarios/paper_circle.toml"),
            std::path::Path::new("paper_circle.toml"),
            crate::Overrides {
                duration_secs: Some(4.0),
                ..Default::default()
            },
        )
        .expect("the paper scenario")
    }

    /// The robots exactly on their leaders and on every edge's spacing, then moved by known
    /// amounts: the errors are those amounts, the last quarter only counts from 3 s.
    #[test]
    fn errors_are_the_distances_put_in() {
        let m = paper();
        let mut acc = MetricsAccumulator::new(&m, "ideal", 1e-3);
        let mut leaders = Vec::new();
        m.leaders().sample_all(0.0, &mut leaders);
        let mut robots = m.initial().to_vec();
        // leaders on their virtual leaders
        for (k, &r) in m.leader_robots().iter().enumerate() {
            robots[r].position = leaders[k].position;
        }
        let theta = m.theta_hat0().to_vec();
        acc.observe(0.0, &robots, &theta, &leaders);
        assert!(acc.metrics().tracking_error_final.iter().all(|&e| e == 0.0));
        // 0.3 m off the first leader's virtual leader, at a time before the last quarter
        let r0 = m.leader_robots()[0];
        robots[r0].position.x += 0.3;
        acc.observe(1.0, &robots, &theta, &leaders);
        let mm = acc.metrics();
        assert!((mm.tracking_error_final[0] - 0.3).abs() < 1e-12);
        assert_eq!(
            mm.tracking_error_max_last_quarter[0], 0.0,
            "1 s is not in the last quarter"
        );
        // back on it in the last quarter: the final error is 0, the last-quarter maximum too
        robots[r0].position.x -= 0.3;
        acc.observe(3.0, &robots, &theta, &leaders);
        assert!(acc.metrics().tracking_error_final[0].abs() < 1e-12);
        assert!(acc.metrics().tracking_error_max_last_quarter[0] < 1e-12);
        // an edge's error is | |p_i − p_j| − d_ij |
        let (i, j, d) = acc.edges[0];
        let mut r = robots.clone();
        r[j].position = r[i].position + Vector2::new(d + 0.05, 0.0);
        acc.observe(3.5, &r, &theta, &leaders);
        assert!((acc.metrics().formation_error_final[0] - 0.05).abs() < 1e-12);
        assert!(acc.metrics().formation_error_max_abs_last_quarter >= 0.05 - 1e-12);
        assert_eq!(acc.metrics().t_end_secs, 3.5);
    }

    #[test]
    fn the_largest_estimate_is_kept_at_outputs_and_between_them() {
        let m = paper();
        let mut acc = MetricsAccumulator::new(&m, "ideal", 1e-3);
        let mut leaders = Vec::new();
        m.leaders().sample_all(0.0, &mut leaders);
        let mut theta = m.theta_hat0().to_vec();
        acc.observe(0.0, m.initial(), &theta, &leaders);
        let start = m.theta_hat0().iter().map(|t| t.norm()).fold(0.0, f64::max);
        assert_eq!(acc.metrics().theta_norm_max, start);
        // between two outputs, one estimate of norm 2·start + 10
        let big = 2.0 * start + 10.0;
        theta[1] = Theta::new(0.6 * big, 0.8 * big, 0.0);
        acc.observe_step(m.initial(), &theta, None);
        assert!((acc.metrics().every_step.theta_norm_max - big).abs() < 1e-12);
        // an output sees only its own sample
        theta[1] = m.theta_hat0()[1];
        acc.observe(1.0, m.initial(), &theta, &leaders);
        let mm = acc.metrics();
        assert_eq!(mm.theta_norm_max, start);
        assert!((mm.every_step.theta_norm_max - big).abs() < 1e-12);
        // unicycles report three estimates per robot
        assert!(mm.theta_hat_final.iter().all(|t| t.len() == 3));
    }

    #[test]
    fn plant_reports_are_absorbed() {
        let m = paper();
        let mut acc = MetricsAccumulator::new(&m, "physics", 1e-3);
        let report = PlantReport {
            contacts: Some(vec![ContactRecord {
                a: Part::Robot(0),
                b: Part::Robot(2),
                start_secs: 1.5,
                max_penetration_m: 1e-3,
            }]),
            min_clearance: Some(0.02),
            figures: Some(PlantFigures::new("physics").with("physics_steps", Figure::Count(4000))),
            ..PlantReport::default()
        };
        acc.absorb(&report);
        let mm = acc.metrics();
        assert_eq!(mm.contact_count, Some(1));
        assert_eq!(mm.every_step.min_clearance, 0.02);
        let block = mm.plant_figures.as_ref().expect("physics block");
        assert_eq!(block.get("physics_steps"), Some(Figure::Count(4000)));
        // the block sits in metrics.json under the plant's name
        let json = serde_json::to_value(mm).expect("json");
        assert_eq!(json["physics"]["physics_steps"], 4000);

        let mut acc = MetricsAccumulator::new(&m, "ideal", 1e-3);
        let mut leaders = Vec::new();
        m.leaders().sample_all(4.0, &mut leaders);
        acc.observe(4.0, m.initial(), m.theta_hat0(), &leaders);
        let report = PlantReport {
            integrator: Some(IntegratorReport {
                method: "dopri5".into(),
                rtol: 1e-6,
                atol: 1e-6,
                accepted_steps: 16,
                rejected_steps: 2,
                evaluations: 110,
                min_step_secs: 0.1,
                max_step_secs: 0.5,
            }),
            ..PlantReport::default()
        };
        acc.absorb(&report);
        let mm = acc.metrics();
        // the mean accepted step over the run
        assert_eq!(mm.dt_secs, 0.25);
        let ir = mm.integrator.as_ref().expect("integrator block");
        assert_eq!((ir.accepted_steps, ir.rejected_steps), (16, 2));
        acc.stopped("robot 1 diverged");
        let status = acc.finish().status;
        assert_eq!(status, Status::Stopped("robot 1 diverged".into()));
        assert_eq!(status.to_string(), "stopped: robot 1 diverged");
    }
}
