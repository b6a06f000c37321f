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
//! | `deadlocked_robots`     | robots short of their goal or place at the end (farther than `goal_tolerance_m` from it) that moved less than `stall_distance_m` over the last `deadlock_secs` | — |
//! | `time_to_goals_secs`    | first output time from which every robot is at its goal or place, to the end (`null`: not at the end) | s |
//! | `reached_goal_fraction` | robots at their goal or place at the end, over the robots that have one | — |
//!
//! **Goals and places** (liveness: a filter that keeps `h ≥ 0` by stopping everyone is safe
//! and useless, so the report says who got there). A leader's goal is its virtual leader's
//! point `p_ri(t)` (spec §3, erratum 8), its distance from it `|p_i − p_ri|`. A follower has no
//! goal point, only a place: the minimum of the formation potential, where every edge to the
//! robots it follows (its graph neighbours) has its spacing (`crate::control::pose`'s module
//! doc); its distance from it is the largest `| |p_i − p_j| − d_ij |` over those edges. A
//! robot with neither (a follower without edges, which validation refuses: every connected part
//! of the graph needs a leader) is not counted.
//! Every figure is taken at the output samples, as the rest of `metrics.json`.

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
    /// Robots, leaders and followers.
    pub deadlocked_robots: usize,
    /// m.
    pub goal_tolerance_m: f64,
    /// s.
    pub deadlock_secs: f64,
    /// m.
    pub stall_distance_m: f64,
    /// s (`null`: not every robot at its goal or place at the end).
    pub time_to_goals_secs: Option<f64>,
    /// In `[0, 1]`.
    pub reached_goal_fraction: f64,
}

/// Where a robot is headed (see the module doc).
#[derive(Debug, Clone)]
enum Goal {
    /// A leader: the point of virtual leader `k`.
    Reference(usize),
    /// A follower: the spacing `d_ij` of each edge to a neighbour `j`.
    Place(Vec<(usize, f64)>),
}

/// One robot with a goal or a place, and what the samples so far say about it.
#[derive(Debug, Clone)]
struct Tracked {
    robot: usize,
    goal: Goal,
    /// Where the robot last moved more than `stall_distance`, and when.
    anchor: (Vector2<f64>, f64),
    /// Its distance from its goal or place at the last sample, m.
    error: f64,
}

/// Accumulates a [`SafetyReport`] over a run's output samples.
#[derive(Debug, Clone)]
pub struct SafetyAccumulator {
    cfg: Safety,
    leader_robots: Vec<usize>,
    edges: Vec<(usize, usize, f64)>,
    tracked: Vec<Tracked>,
    /// Since when every leader is at its goal and every edge at its spacing.
    settled_since: Option<f64>,
    /// Since when every tracked robot is at its goal or place.
    all_at_goal_since: Option<f64>,
    t: f64,
}

impl SafetyAccumulator {
    /// For a run under `cfg` (`None` without a `[safety]` section: no accumulator) of robots
    /// starting at `initial`, with the leaders `leader_robots` (the rest are followers) and the
    /// graph `graph`.
    pub fn new(
        cfg: Option<&Safety>,
        leader_robots: &[usize],
        graph: &Graph,
        initial: &[RobotState],
    ) -> Option<Self> {
        let edges: Vec<_> = (graph.edges().iter())
            .map(|e| (e.i, e.j, e.spacing))
            .collect();
        let tracked = (0..initial.len())
            .filter_map(|r| {
                let goal = match leader_robots.iter().position(|&l| l == r) {
                    Some(k) => Goal::Reference(k),
                    None => {
                        let place: Vec<_> = (edges.iter())
                            .filter_map(|&(i, j, d)| match (i == r, j == r) {
                                (true, _) => Some((j, d)),
                                (_, true) => Some((i, d)),
                                _ => None,
                            })
                            .collect();
                        if place.is_empty() {
                            return None;
                        }
                        Goal::Place(place)
                    }
                };
                Some(Tracked {
                    robot: r,
                    goal,
                    anchor: (initial[r].position, 0.0),
                    error: f64::INFINITY,
                })
            })
            .collect();
        Some(Self {
            cfg: *cfg?,
            leader_robots: leader_robots.to_vec(),
            edges,
            tracked,
            settled_since: None,
            all_at_goal_since: None,
            t: 0.0,
        })
    }

    /// Takes the output sample at `t`.
    pub fn observe(&mut self, t: f64, robots: &[RobotState], leaders: &[LeaderState]) {
        let tol = self.cfg.goal_tolerance;
        let spacing_error = |i: usize, j: usize, d: f64| {
            ((robots[i].position - robots[j].position).norm() - d).abs()
        };
        let mut all_at_goal = true;
        for k in &mut self.tracked {
            let p = robots[k.robot].position;
            k.error = match &k.goal {
                Goal::Reference(l) => (p - leaders[*l].position).norm(),
                Goal::Place(edges) => (edges.iter())
                    .map(|&(j, d)| spacing_error(k.robot, j, d))
                    .fold(0.0, f64::max),
            };
            all_at_goal &= k.error <= tol;
            if (p - k.anchor.0).norm() > self.cfg.stall_distance {
                k.anchor = (p, t);
            }
        }
        let mut settled = (self.leader_robots.iter().enumerate())
            .all(|(k, &r)| (robots[r].position - leaders[k].position).norm() <= tol);
        for &(i, j, d) in &self.edges {
            settled &= spacing_error(i, j, d) <= tol;
        }
        let since = |at: bool, from: Option<f64>| if at { from.or(Some(t)) } else { None };
        self.settled_since = since(settled, self.settled_since);
        self.all_at_goal_since = since(all_at_goal, self.all_at_goal_since);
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
        let tol = self.cfg.goal_tolerance;
        let deadlocked = (self.tracked.iter())
            .filter(|k| k.error > tol && self.t - k.anchor.1 >= self.cfg.deadlock_secs)
            .count();
        let reached = self.tracked.iter().filter(|k| k.error <= tol).count();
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
            goal_tolerance_m: tol,
            deadlock_secs: self.cfg.deadlock_secs,
            stall_distance_m: self.cfg.stall_distance,
            time_to_goals_secs: self.all_at_goal_since,
            // every one of none (validation leaves every robot a goal or a place)
            reached_goal_fraction: if self.tracked.is_empty() {
                1.0
            } else {
                reached as f64 / self.tracked.len() as f64
            },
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
