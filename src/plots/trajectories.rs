//! Fig. 1: the robots' paths in the plane at equal scale on both axes, with their virtual
//! leaders' paths, formation snapshots, the final formation, the bodies to scale at the end and
//! the obstacles.

use nalgebra::Vector2;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use super::data::RunData;
use super::kit::legend::layout;
use super::kit::panel::{chart_builder, configure_mesh, draw_line};
use super::kit::render::{Area, DrawResult};
use super::kit::scale::{finite_span, fmt_num};
use super::kit::style::{BOUND_RED, DARK, FAMILY_SWATCH, GREY, Glyph, Item, Stroke, item};
use crate::graph::Edge;
use crate::plant::RobotModel;
use crate::shape::ShapeKind;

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

/// The chart of Fig. 1: metres on both axes.
type Chart<'a, 'b> = ChartContext<'a, SVGBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// The fill and the border of an obstacle.
const OBSTACLE_FILL: RGBColor = RGBColor(215, 215, 215);
const OBSTACLE_BORDER: RGBColor = RGBColor(90, 90, 90);

/// What Fig. 1 draws, gathered from the run once.
struct Scene<'d, 'a> {
    d: &'d RunData<'a>,
    /// Too many robots or edges to name: shades, small markers, no snapshots or bodies.
    many: bool,
    /// The last sample.
    last: usize,
    /// Robot `i`'s path.
    traj: Vec<Vec<(f64, f64)>>,
    /// Virtual leader `j`'s path.
    leaders: Vec<Vec<(f64, f64)>>,
    /// Robot `i`'s body outline at the end (none when `many`).
    bodies: Vec<Vec<(f64, f64)>>,
    /// The obstacles' outlines.
    obstacles: Vec<Vec<(f64, f64)>>,
    /// Samples of the formation snapshots before the end (none when `many`).
    snaps: Vec<usize>,
}

/// Draws Fig. 1 of the run `d`.
pub(super) fn figure1(root: &Area<'_>, d: &RunData<'_>) -> DrawResult {
    let scene = Scene::new(d);
    let plot = layout(
        root,
        "Fig. 1 — trajectories in the plane",
        &d.subtitle(),
        &scene.legend(),
    )?;
    let (xr, yr) = scene.equal_aspect_ranges(&plot)?;
    let mut b = chart_builder(&plot, None);
    let mut chart = b.build_cartesian_2d(xr.0..xr.1, yr.0..yr.1)?;
    configure_mesh(&mut chart, "x (m)", "y (m)", false)?;
    scene.draw_obstacles(&mut chart)?;
    scene.draw_leader_paths(&mut chart)?;
    scene.draw_snapshots(&mut chart)?;
    scene.draw_paths(&mut chart)?;
    scene.draw_final_formation(&mut chart)?;
    scene.draw_starts(&mut chart)?;
    scene.draw_bodies(&mut chart)?;
    scene.draw_ends(&mut chart)?;
    scene.draw_headings(&mut chart)
}

/// The finite points of `f(k)` over the drawn samples.
fn path(d: &RunData<'_>, f: impl Fn(usize) -> Vector2<f64>) -> Vec<(f64, f64)> {
    d.idx
        .iter()
        .map(|&k| f(k))
        .filter(|p| p.x.is_finite() && p.y.is_finite())
        .map(|p| (p.x, p.y))
        .collect()
}

impl<'d, 'a> Scene<'d, 'a> {
    fn new(d: &'d RunData<'a>) -> Self {
        let (model, rec) = (d.model, d.rec);
        let n = model.len();
        let many = d.many_robots() || d.many_edges();
        let last = rec.t.len() - 1;
        let traj = (0..n).map(|i| path(d, |k| d.position(k, i))).collect();
        let leaders = (0..model.leader_robots().len())
            .map(|j| path(d, |k| rec.leaders[k][j].position))
            .collect();
        let bodies = if many {
            Vec::new()
        } else {
            (0..n)
                .map(|i| {
                    let r = &rec.robots[last][i];
                    let b = &model.shapes()[i];
                    outline(
                        &b.kind,
                        b.centre(r.position, r.heading),
                        r.heading + b.angle,
                    )
                })
                .collect()
        };
        let obstacles = model
            .obstacles()
            .iter()
            .map(|o| outline(&o.kind, o.position, o.angle))
            .collect();
        let snaps = if many {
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
        Self {
            d,
            many,
            last,
            traj,
            leaders,
            bodies,
            obstacles,
            snaps,
        }
    }

    fn n(&self) -> usize {
        self.d.model.len()
    }

    fn edges(&self) -> &'a [Edge] {
        self.d.model.graph().edges()
    }

    /// The legend: robots (or their shades), leaders, markers, formations, obstacles.
    fn legend(&self) -> Vec<Item> {
        let mut legend = if self.many {
            self.summary_legend()
        } else {
            self.robot_legend()
        };
        if !self.obstacles.is_empty() {
            legend.push(item(
                "obstacle",
                Glyph::Patch {
                    fill: OBSTACLE_FILL,
                    border: OBSTACLE_BORDER,
                },
            ));
        }
        legend
    }

    /// The legend of many robots: one row per kind of line or marker.
    fn summary_legend(&self) -> Vec<Item> {
        let (n, n_l) = (self.n(), self.leaders.len());
        let mut legend = vec![item(
            format!("robots 0–{} (each in its colour)", n - 1),
            Glyph::Line(Stroke::solid(FAMILY_SWATCH, 2)),
        )];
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
            format!("graph at t = {} s", fmt_num(self.d.t_end())),
            Glyph::Line(Stroke::solid(GREY, 1)),
        ));
        legend
    }

    /// The legend of a few robots: each robot and virtual leader, markers, formations.
    fn robot_legend(&self) -> Vec<Item> {
        let d = self.d;
        let edges = self.edges();
        let mut legend = Vec::new();
        for i in 0..self.n() {
            legend.push(item(
                format!("robot {i}"),
                Glyph::Line(Stroke::solid(d.colour(i), 2)),
            ));
        }
        for &i in d.model.leader_robots() {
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
        if !self.snaps.is_empty() && !edges.is_empty() {
            let times: Vec<String> = self.snaps.iter().map(|&k| fmt_num(d.rec.t[k])).collect();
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
        legend
    }

    /// The x and y ranges of everything drawn, padded, widened so that a metre is as long on
    /// both axes of `plot`.
    fn equal_aspect_ranges(&self, plot: &Area<'_>) -> DrawResult<((f64, f64), (f64, f64))> {
        let all = self
            .traj
            .iter()
            .chain(&self.leaders)
            .chain(&self.bodies)
            .chain(&self.obstacles)
            .flatten();
        let xs = finite_span(all.clone().map(|p| p.0)).unwrap_or((-1.0, 1.0));
        let ys = finite_span(all.map(|p| p.1)).unwrap_or((-1.0, 1.0));
        let size = (xs.1 - xs.0).max(ys.1 - ys.0);
        let pad = (0.05 * size).max(0.05);
        let (xr, yr) = ((xs.0 - pad, xs.1 + pad), (ys.0 - pad, ys.1 + pad));
        let (pw, ph) = {
            let mut b = chart_builder(plot, None);
            let probe = b.build_cartesian_2d(0.0..1.0, 0.0..1.0)?;
            probe.plotting_area().dim_in_pixel()
        };
        let scale = ((xr.1 - xr.0) / pw.max(1) as f64).max((yr.1 - yr.0) / ph.max(1) as f64);
        let (cx, cy) = (0.5 * (xr.0 + xr.1), 0.5 * (yr.0 + yr.1));
        Ok((
            (cx - 0.5 * scale * pw as f64, cx + 0.5 * scale * pw as f64),
            (cy - 0.5 * scale * ph as f64, cy + 0.5 * scale * ph as f64),
        ))
    }

    /// The obstacles, filled and outlined.
    fn draw_obstacles(&self, chart: &mut Chart<'_, '_>) -> DrawResult {
        for o in &self.obstacles {
            chart.draw_series(std::iter::once(Polygon::new(
                o.clone(),
                OBSTACLE_FILL.filled(),
            )))?;
            draw_line(chart, o, Stroke::solid(OBSTACLE_BORDER, 1))?;
        }
        Ok(())
    }

    /// The virtual leaders' paths, dashed in the colour of the robot that tracks each.
    fn draw_leader_paths(&self, chart: &mut Chart<'_, '_>) -> DrawResult {
        for (j, l) in self.leaders.iter().enumerate() {
            let s = if self.many {
                Stroke::dashed(BOUND_RED, 1)
            } else {
                Stroke::dashed(self.d.colour(self.d.model.leader_robots()[j]), 1)
            };
            draw_line(chart, l, s)?;
        }
        Ok(())
    }

    /// Edge `e` at sample `k` as a segment.
    fn edge_pts(&self, k: usize, e: &Edge) -> Vec<(f64, f64)> {
        let (a, b) = (self.d.position(k, e.i), self.d.position(k, e.j));
        vec![(a.x, a.y), (b.x, b.y)]
    }

    /// The formation (edges and robots) at each snapshot.
    fn draw_snapshots(&self, chart: &mut Chart<'_, '_>) -> DrawResult {
        let d = self.d;
        for &k in &self.snaps {
            chart.draw_series(
                self.edges()
                    .iter()
                    .map(|e| PathElement::new(self.edge_pts(k, e), GREY.stroke_width(1))),
            )?;
            chart.draw_series((0..self.n()).map(|i| {
                let p = d.position(k, i);
                Circle::new((p.x, p.y), 3, d.colour(i).filled())
            }))?;
        }
        Ok(())
    }

    /// The robots' paths.
    fn draw_paths(&self, chart: &mut Chart<'_, '_>) -> DrawResult {
        for (i, t) in self.traj.iter().enumerate() {
            let s = if self.many {
                Stroke::solid(self.d.colour(i), 1)
            } else {
                Stroke::solid(self.d.colour(i), 2)
            };
            draw_line(chart, t, s)?;
        }
        Ok(())
    }

    /// The graph's edges at the last sample.
    fn draw_final_formation(&self, chart: &mut Chart<'_, '_>) -> DrawResult {
        let style = if self.many {
            GREY.stroke_width(1)
        } else {
            DARK.stroke_width(2)
        };
        chart.draw_series(
            self.edges()
                .iter()
                .map(|e| PathElement::new(self.edge_pts(self.last, e), style)),
        )?;
        Ok(())
    }

    /// Open circles at the robots' first positions.
    fn draw_starts(&self, chart: &mut Chart<'_, '_>) -> DrawResult {
        let (d, many) = (self.d, self.many);
        let r = if many { 2 } else { 6 };
        chart.draw_series((0..self.n()).map(|i| {
            let p = d.rec.robots[0][i].position;
            let c = if many { GREY } else { d.colour(i) };
            Circle::new((p.x, p.y), r, c.stroke_width(if many { 1 } else { 2 }))
        }))?;
        Ok(())
    }

    /// The bodies' outlines at the end.
    fn draw_bodies(&self, chart: &mut Chart<'_, '_>) -> DrawResult {
        for (i, b) in self.bodies.iter().enumerate() {
            draw_line(chart, b, Stroke::solid(self.d.colour(i), 2))?;
        }
        Ok(())
    }

    /// Filled dots at the robots' last positions.
    fn draw_ends(&self, chart: &mut Chart<'_, '_>) -> DrawResult {
        let (d, many) = (self.d, self.many);
        let r = if many { 2 } else { 4 };
        chart.draw_series((0..self.n()).map(|i| {
            let p = d.rec.robots[self.last][i].position;
            let c = if many { DARK } else { d.colour(i) };
            Circle::new((p.x, p.y), r, c.filled())
        }))?;
        Ok(())
    }

    /// The unicycles' headings at the end, from the centre to beyond the body (not when
    /// `many`).
    fn draw_headings(&self, chart: &mut Chart<'_, '_>) -> DrawResult {
        if self.many {
            return Ok(());
        }
        let (d, model) = (self.d, self.d.model);
        for i in 0..self.n() {
            if let RobotModel::Unicycle(_) = model.robots()[i] {
                let r = &d.rec.robots[self.last][i];
                let b = &model.shapes()[i];
                let len = b.kind.bounding_radius() + b.offset.norm();
                let tip = r.position + len * Vector2::new(r.heading.cos(), r.heading.sin());
                draw_line(
                    chart,
                    &[(r.position.x, r.position.y), (tip.x, tip.y)],
                    Stroke::solid(d.colour(i), 2),
                )?;
            }
        }
        Ok(())
    }
}
