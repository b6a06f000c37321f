//! The safety figures of `metrics.json` (key `safety`, present exactly when the scenario has a
//! `[safety]` section, so that every other run's output keeps its bytes).
//!
//! | key                     | meaning                                                          | unit |
//! |-------------------------|------------------------------------------------------------------|------|
//! | `filter`                | `none` or `cbf`                                                  | —    |
//! | `safety_distance_m`     | `D` of `h = |p_i − p_j|² − D²`                                   | m    |
//! | `h_min_m2`              | smallest `h` over robot pairs and every plant step (`d_min² − D²`) | m²  |
//! | `cbf_active_steps`      | robot-control-periods at whose start the filter changed `v_d` (cbf only) | — |
//! | `cbf_robot_steps`       | robot-control-periods evaluated (cbf only)                       | —    |
//! | `cbf_infeasible`        | of those, infeasible programs (braking fallback; cbf only)       | —    |
//! | `cbf_h_min_m2`          | smallest `h` the filter saw, robots and obstacles (cbf only)     | m²   |
//! | `goal_reached_secs`     | first output time from which every leader is within `goal_tolerance_m` of its reference point and every edge within it of its spacing, to the end (`null`: not at the end) | s |
//! | `deadlocked_robots`     | leaders farther than `goal_tolerance_m` from their reference point at the end that moved less than `stall_distance_m` over the last `deadlock_secs` | — |

use nalgebra::Vector2;
use serde::Serialize;

use super::law::COUNTERS;
use super::{Filter, Safety};
use crate::control_pass::LawLayout;
use crate::graph::Graph;
use crate::plant::RobotState;
use crate::reference::LeaderState;

/// See the module doc.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SafetyReport {
    /// `none` or `cbf`.
    pub filter: String,
    /// m.
    pub safety_distance_m: f64,
    /// m² (`null` with one robot).
    pub h_min_m2: Option<f64>,
    /// Filter on only.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cbf_active_steps: Option<u64>,
    /// Filter on only.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cbf_robot_steps: Option<u64>,
    /// Filter on only.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cbf_infeasible: Option<u64>,
    /// Filter on only, m² (`null`: nothing sensed).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cbf_h_min_m2: Option<Option<f64>>,
    /// s.
    pub goal_reached_secs: Option<f64>,
    /// Leaders.
    pub deadlocked_robots: usize,
    /// m.
    pub goal_tolerance_m: f64,
    /// s.
    pub deadlock_secs: f64,
    /// m.
    pub stall_distance_m: f64,
}

/// Accumulates a [`SafetyReport`] over a run's output samples.
#[derive(Debug, Clone)]
pub struct SafetyAccumulator {
    cfg: Safety,
    leader_robots: Vec<usize>,
    edges: Vec<(usize, usize, f64)>,
    /// Where each leader last moved more than `stall_distance`, and when.
    anchors: Vec<(Vector2<f64>, f64)>,
    final_error: Vec<f64>,
    settled_since: Option<f64>,
    t: f64,
}

impl SafetyAccumulator {
    /// For a run under `cfg` (`None` without a `[safety]` section: no accumulator) of robots
    /// starting at `initial`, with the leaders `leader_robots` and the graph `graph`.
    pub fn new(
        cfg: Option<&Safety>,
        leader_robots: &[usize],
        graph: &Graph,
        initial: &[RobotState],
    ) -> Option<Self> {
        Some(Self {
            cfg: *cfg?,
            leader_robots: leader_robots.to_vec(),
            edges: (graph.edges().iter())
                .map(|e| (e.i, e.j, e.spacing))
                .collect(),
            anchors: (leader_robots.iter())
                .map(|&r| (initial[r].position, 0.0))
                .collect(),
            final_error: vec![f64::INFINITY; leader_robots.len()],
            settled_since: None,
            t: 0.0,
        })
    }

    /// Takes the output sample at `t`.
    pub fn observe(&mut self, t: f64, robots: &[RobotState], leaders: &[LeaderState]) {
        let tol = self.cfg.goal_tolerance;
        let mut at_goal = true;
        for (k, &r) in self.leader_robots.iter().enumerate() {
            let p = robots[r].position;
            let e = (p - leaders[k].position).norm();
            self.final_error[k] = e;
            at_goal &= e <= tol;
            let a = &mut self.anchors[k];
            if (p - a.0).norm() > self.cfg.stall_distance {
                *a = (p, t);
            }
        }
        for &(i, j, d) in &self.edges {
            at_goal &= ((robots[i].position - robots[j].position).norm() - d).abs() <= tol;
        }
        self.settled_since = if at_goal {
            self.settled_since.or(Some(t))
        } else {
            None
        };
        self.t = t;
    }

    /// The report, given the every-step smallest centre distance (infinite with one robot) and
    /// the laws' final sampled state (the filter's counters, see `COUNTERS`).
    pub fn finish(
        &self,
        min_center_distance: f64,
        layout: &LawLayout,
        sampled: &[f64],
    ) -> SafetyReport {
        let d = self.cfg.safety_distance;
        let (filter, counters) = match self.cfg.filter {
            Filter::None => ("none", None),
            Filter::Cbf(_) => ("cbf", Some(counters(layout, sampled))),
        };
        let deadlocked = (self.final_error.iter().zip(&self.anchors))
            .filter(|&(&e, &(_, since))| {
                e > self.cfg.goal_tolerance && self.t - since >= self.cfg.deadlock_secs
            })
            .count();
        SafetyReport {
            filter: filter.to_string(),
            safety_distance_m: d,
            h_min_m2: min_center_distance
                .is_finite()
                .then_some(min_center_distance * min_center_distance - d * d),
            cbf_active_steps: counters.map(|c| c.active),
            cbf_robot_steps: counters.map(|c| c.robot_steps),
            cbf_infeasible: counters.map(|c| c.infeasible),
            cbf_h_min_m2: counters.map(|c| c.h_min.is_finite().then_some(c.h_min)),
            goal_reached_secs: self.settled_since,
            deadlocked_robots: deadlocked,
            goal_tolerance_m: self.cfg.goal_tolerance,
            deadlock_secs: self.cfg.deadlock_secs,
            stall_distance_m: self.cfg.stall_distance,
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Counters {
    active: u64,
    robot_steps: u64,
    infeasible: u64,
    h_min: f64,
}

/// The filter's counters summed over robots (robots whose law keeps none are skipped).
fn counters(layout: &LawLayout, sampled: &[f64]) -> Counters {
    let mut c = Counters {
        active: 0,
        robot_steps: 0,
        infeasible: 0,
        h_min: f64::INFINITY,
    };
    for (i, names) in layout.sampled.iter().enumerate() {
        let Some(k) = names.iter().position(|n| n == COUNTERS[0]) else {
            continue;
        };
        let s = &sampled[layout.sampled_range(i)];
        c.active += s[k] as u64;
        c.infeasible += s[k + 1] as u64;
        c.h_min = c.h_min.min(s[k + 2]);
        c.robot_steps += s[k + 3] as u64;
    }
    c
}
