//! What a [`RerunObserver`] logs per sample: the world (robots, virtual leaders, graph,
//! contacts) and the time series of the paper's error signals. See the parent module for the
//! entity paths.

use std::collections::VecDeque;

use nalgebra::Vector2;
use rerun::{
    Arrows2D, Color, LineStrips2D, Points2D, Radius, RecordingStream, Scalars, SeriesLines,
    TextDocument, Transform3D,
};

use super::{
    BATCH_ABOVE, FORCE_SCALE, LYAPUNOV_ALPHA, MAX_DRAWN_EDGES, MAX_PLOTTED, MAX_PLOTTED_EDGES,
    TIMELINE, ViewerError,
};
use crate::lyapunov::lyapunov;
use crate::metrics::{SeparationProbe, angle_between};
use crate::plant::RobotModel;
use crate::reference::perp;
use crate::scenario::Model;
use crate::shape::{BodyShape, ShapeKind};
use crate::sim::{Observer, ObserverError, Snapshot};

/// Trail points per sample, over all robots (each trail keeps `budget / n` points, 8 to 120).
const TRAIL_POINT_BUDGET: usize = 6000;
/// Trail length bounds, points.
const TRAIL_MIN: usize = 8;
const TRAIL_MAX: usize = 120;
/// Points of the sampled reference paths, at most.
const REFERENCE_POINTS: usize = 4000;
/// Points of each half-circle of a capsule outline.
const CAPSULE_ARC: usize = 12;
/// Points of a ghost's disc outline.
const DISC_OUTLINE: usize = 32;
/// Grey of the ghosts (the ideal plant in `compare`).
const GHOST_GREY: [u8; 3] = [110, 110, 110];

/// Draw orders: higher is drawn on top. A ghost's entities all lie under the other plant's.
#[derive(Debug, Clone, Copy)]
struct DrawOrder {
    trail: f32,
    graph: f32,
    shape: f32,
    leader: f32,
    heading: f32,
    force: f32,
}

impl DrawOrder {
    const PLAIN: Self = Self {
        trail: 15.0,
        graph: 18.0,
        shape: 20.0,
        leader: 25.0,
        heading: 30.0,
        force: 31.0,
    };
    const GHOST: Self = Self {
        trail: 6.0,
        graph: 7.0,
        shape: 8.0,
        leader: 8.5,
        heading: 9.0,
        force: 9.5,
    };
}

fn rot(v: Vector2<f64>, angle: f64) -> Vector2<f64> {
    let (s, c) = angle.sin_cos();
    Vector2::new(c * v.x - s * v.y, s * v.x + c * v.y)
}

fn f32x2(v: Vector2<f64>) -> [f32; 2] {
    [v.x as f32, v.y as f32]
}

/// Closed outline of a non-disc shape in its own frame (`None` for discs).
fn outline(kind: &ShapeKind) -> Option<Vec<Vector2<f64>>> {
    let mut pts = match kind {
        ShapeKind::Disc { .. } => return None,
        ShapeKind::Box { half_extents: h } => vec![
            Vector2::new(h.x, h.y),
            Vector2::new(-h.x, h.y),
            Vector2::new(-h.x, -h.y),
            Vector2::new(h.x, -h.y),
        ],
        ShapeKind::Capsule {
            half_length,
            radius,
        } => {
            let arc = |centre: f64, from: f64| {
                (0..=CAPSULE_ARC).map(move |k| {
                    let a = from + std::f64::consts::PI * k as f64 / CAPSULE_ARC as f64;
                    Vector2::new(centre + radius * a.cos(), radius * a.sin())
                })
            };
            let half = std::f64::consts::FRAC_PI_2;
            arc(*half_length, -half)
                .chain(arc(-half_length, half))
                .collect()
        }
        ShapeKind::Polygon { vertices } => vertices.clone(),
    };
    if let Some(&first) = pts.first() {
        pts.push(first);
    }
    Some(pts)
}

/// Closed outline of a disc of radius `r` about its centre.
fn circle(r: f64) -> Vec<Vector2<f64>> {
    (0..=DISC_OUTLINE)
        .map(|k| {
            let a = std::f64::consts::TAU * k as f64 / DISC_OUTLINE as f64;
            Vector2::new(r * a.cos(), r * a.sin())
        })
        .collect()
}

fn disc_radius(kind: &ShapeKind) -> Option<f64> {
    match kind {
        ShapeKind::Disc { radius } => Some(*radius),
        _ => None,
    }
}

fn rgba([r, g, b]: [u8; 3], alpha: u8) -> Color {
    Color::from_unmultiplied_rgba(r, g, b, alpha)
}

/// The colour of the one-line summaries (largest formation error, orientation, clearance, V):
/// light, because the viewer draws its plots on a dark background.
const SUMMARY_COLOUR: [u8; 3] = [235, 235, 235];

/// Series colour: `c`, and for a ghost `c` dimmed toward the viewer's dark background, so that
/// the run drawn in colour stands out and its ghost recedes (as the ghost robots do in the
/// world view).
fn series_colour([r, g, b]: [u8; 3], ghost: bool) -> Color {
    if ghost {
        let dim = |c: u8| ((u16::from(c) * 2 + 3 * 30) / 5) as u8;
        Color::from_rgb(dim(r), dim(g), dim(b))
    } else {
        Color::from_rgb(r, g, b)
    }
}

/// Line width of a series: thinner for a ghost.
fn series_width(ghost: bool) -> f32 {
    if ghost { 1.0 } else { 2.0 }
}

/// Green at no error, red from a quarter of the spacing on.
fn error_colour(err: f64, spacing: f64) -> Color {
    let x = (err / (0.25 * spacing)).clamp(0.0, 1.0);
    let x = if x.is_nan() { 1.0 } else { x };
    Color::from_rgb((40.0 + 215.0 * x) as u8, (200.0 * (1.0 - x)) as u8, 40)
}

/// Precomputed paths of one robot (non-batched mode).
struct RobotPaths {
    shape: String,
    heading: String,
    trail: String,
    force: String,
}

impl RobotPaths {
    /// The paths of robot `i` under `world`.
    fn new(world: &str, i: usize) -> Self {
        Self {
            shape: format!("{world}/robots/{i}/shape"),
            heading: format!("{world}/robots/{i}/heading"),
            trail: format!("{world}/robots/{i}/trail"),
            force: format!("{world}/robots/{i}/force"),
        }
    }
}

/// Precomputed plot paths.
struct PlotPaths {
    tracking: Vec<String>,
    formation: Vec<String>,
    formation_max: String,
    orientation: String,
    clearance: String,
    theta_hat: Vec<Vec<String>>,
    theta_star: Vec<Vec<String>>,
    effort: Vec<String>,
    lyapunov: String,
    /// What follows each series' name (the laws' own state is plotted under `plots/<name>`).
    sfx: String,
}

impl PlotPaths {
    /// The plot paths of `model`'s run, `sfx` after each series' name: the first
    /// [`MAX_PLOTTED`] leaders and robots (each with `slots` estimates) and
    /// [`MAX_PLOTTED_EDGES`] edges.
    fn new(model: &Model, sfx: &str, slots: usize) -> Self {
        let plotted = model.len().min(MAX_PLOTTED);
        let per_slot = |q: &str| -> Vec<Vec<String>> {
            (0..plotted)
                .map(|i| {
                    (0..slots)
                        .map(|k| format!("plots/{q}{sfx}/{i}/{k}"))
                        .collect()
                })
                .collect()
        };
        Self {
            tracking: (0..model.leader_robots().len().min(MAX_PLOTTED))
                .map(|k| format!("plots/tracking_error{sfx}/{k}"))
                .collect(),
            formation: model
                .graph()
                .edges()
                .iter()
                .take(MAX_PLOTTED_EDGES)
                .map(|e| format!("plots/formation_error{sfx}/{}-{}", e.i, e.j))
                .collect(),
            formation_max: format!("plots/formation_error_max{sfx}"),
            orientation: format!("plots/orientation_error{sfx}"),
            clearance: format!("plots/clearance{sfx}"),
            theta_hat: per_slot("theta_hat"),
            theta_star: per_slot("theta_star"),
            effort: (0..plotted)
                .map(|i| format!("plots/control_effort{sfx}/{i}"))
                .collect(),
            lyapunov: format!("plots/lyapunov{sfx}"),
            sfx: sfx.to_string(),
        }
    }
}

/// Logs every sample of a run into a [`Viewer`](super::Viewer)'s recording.
pub struct RerunObserver {
    rec: RecordingStream,
    model: Model,
    ghost: bool,
    batch: bool,
    world: String,
    robots: Vec<RobotPaths>,
    leaders: Vec<(String, String)>,
    plots: PlotPaths,
    outlines: Vec<Option<Vec<Vector2<f64>>>>,
    trails: Vec<VecDeque<[f32; 2]>>,
    trail_len: usize,
    probe: SeparationProbe,
    slots: usize,
    /// Robot `i`'s colour ([`crate::palette`]).
    colours: Vec<[u8; 3]>,
    order: DrawOrder,
    pending: Option<ViewerError>,
}

impl std::fmt::Debug for RerunObserver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RerunObserver")
            .field("world", &self.world)
            .field("ghost", &self.ghost)
            .field("batch", &self.batch)
            .finish_non_exhaustive()
    }
}

impl RerunObserver {
    pub(super) fn new(rec: RecordingStream, model: &Model, prefix: &str, ghost: bool) -> Self {
        let prefix = prefix.trim_matches('/');
        let sfx = if prefix.is_empty() {
            String::new()
        } else {
            format!("/{prefix}")
        };
        let world = format!("world{sfx}");
        let n = model.len();
        let batch = n > BATCH_ABOVE;
        let slots = model.kind().n_params();
        let robots = if batch {
            Vec::new()
        } else {
            (0..n).map(|i| RobotPaths::new(&world, i)).collect()
        };
        let leaders = (0..model.leader_robots().len())
            .map(|k| {
                (
                    format!("{world}/leaders/{k}/marker"),
                    format!("{world}/leaders/{k}/heading"),
                )
            })
            .collect();
        let plots = PlotPaths::new(model, &sfx, slots);
        let trail_len = (TRAIL_POINT_BUDGET / n.max(1)).clamp(TRAIL_MIN, TRAIL_MAX);
        let mut obs = Self {
            rec,
            model: model.clone(),
            ghost,
            batch,
            world,
            robots,
            leaders,
            plots,
            // a ghost is an outline, so the other plant's filled disc can show through it
            outlines: model
                .shapes()
                .iter()
                .map(|s| match disc_radius(&s.kind) {
                    Some(r) if ghost => Some(circle(r)),
                    _ => outline(&s.kind),
                })
                .collect(),
            trails: vec![VecDeque::with_capacity(trail_len); n],
            trail_len,
            probe: SeparationProbe::new(model.shapes(), model.obstacles()),
            slots,
            colours: crate::palette::robot_colours(n),
            order: if ghost {
                DrawOrder::GHOST
            } else {
                DrawOrder::PLAIN
            },
            pending: None,
        };
        if let Err(e) = obs.log_static(prefix, &sfx) {
            obs.pending = Some(e);
        }
        obs
    }

    /// Robot `i`'s colour at `alpha`; a ghost's is grey.
    fn robot_colour(&self, i: usize, alpha: u8) -> Color {
        rgba(
            if self.ghost {
                GHOST_GREY
            } else {
                self.colours[i]
            },
            alpha,
        )
    }

    /// What does not change over a run, in this order: the y flip, the obstacles, the
    /// reference paths, the scenario as text, its graph as a table and the series' styles.
    fn log_static(&self, prefix: &str, sfx: &str) -> Result<(), ViewerError> {
        // y up (Rerun's 2-D view draws y down): everything under `world` is flipped; the
        // world view has its origin above `world`, so the flip applies (see `blueprint`)
        self.rec
            .log_static("world", &Transform3D::from_scale([1.0, -1.0, 1.0]))?;
        self.log_obstacles()?;
        self.log_reference_paths()?;
        self.log_scenario_text(prefix, sfx)?;
        self.log_graph_text(sfx)?;
        self.log_series_styles(prefix)
    }

    /// The obstacles, grey and labelled with their names: a disc as a point of its radius,
    /// any other shape as its outline.
    fn log_obstacles(&self) -> Result<(), ViewerError> {
        let rec = &self.rec;
        let grey = Color::from_unmultiplied_rgba(110, 110, 110, 200);
        for (k, o) in self.model.obstacles().iter().enumerate() {
            let path = format!("world/obstacles/{k}");
            match (disc_radius(&o.kind), outline(&o.kind)) {
                (Some(r), _) => rec.log_static(
                    path,
                    &Points2D::new([f32x2(o.position)])
                        .with_radii([r as f32])
                        .with_colors([grey])
                        .with_labels([o.name.as_str()])
                        .with_draw_order(10.0),
                )?,
                (None, Some(pts)) => rec.log_static(
                    path,
                    &LineStrips2D::new([pts
                        .iter()
                        .map(|v| f32x2(o.position + rot(*v, o.angle)))
                        .collect::<Vec<_>>()])
                    .with_radii([Radius::new_ui_points(2.0)])
                    .with_colors([grey])
                    .with_labels([o.name.as_str()])
                    .with_draw_order(10.0),
                )?,
                (None, None) => {}
            }
        }
        Ok(())
    }

    /// Each virtual leader's path over the run, sampled.
    fn log_reference_paths(&self) -> Result<(), ViewerError> {
        let m = &self.model;
        let samples = m.output_count().clamp(1, REFERENCE_POINTS);
        for k in 0..m.leader_robots().len() {
            let path: Vec<[f32; 2]> = (0..=samples)
                .map(|j| {
                    f32x2(
                        m.leaders()
                            .sample(k, m.duration() * j as f64 / samples as f64)
                            .position,
                    )
                })
                .collect();
            // in the colour of the robot that tracks it, and without a label: the paths of a
            // formation are concentric, so labels on them would sit on each other (the
            // scenario text says which robot tracks which virtual leader)
            self.rec.log_static(
                format!("world/reference/{k}"),
                &LineStrips2D::new([path])
                    .with_radii([Radius::new_ui_points(1.0)])
                    .with_colors([rgba(self.colours[m.leader_robots()[k]], 150)])
                    .with_draw_order(5.0),
            )?;
        }
        Ok(())
    }

    /// The scenario as text: name, description, sizes and its TOML.
    fn log_scenario_text(&self, prefix: &str, sfx: &str) -> Result<(), ViewerError> {
        let m = &self.model;
        let toml = toml::to_string(m.file()).unwrap_or_else(|_| format!("{:#?}", m.file()));
        let title = if prefix.is_empty() {
            m.name().to_string()
        } else {
            format!("{} ({prefix})", m.name())
        };
        self.rec.log_static(
            format!("scenario{sfx}/parameters"),
            &TextDocument::from_markdown(format!(
                "# {title}\n\n{}\n\n{} robots ({:?}), {} edges, {} leaders, {} s, outputs every {} s.\n\n```toml\n{toml}```\n",
                m.file().description,
                m.len(),
                m.kind(),
                m.graph().edges().len(),
                m.leader_robots().len(),
                m.duration(),
                m.output_every(),
            )),
        )?;
        Ok(())
    }

    /// The communication graph as a table (the first 500 edges) and who tracks which leader.
    fn log_graph_text(&self, sfx: &str) -> Result<(), ViewerError> {
        let m = &self.model;
        let mut graph = String::from(
            "# Communication graph\n\n| edge | i | j | d_ij (m) |\n|---:|---:|---:|---:|\n",
        );
        for (k, e) in m.graph().edges().iter().enumerate().take(500) {
            graph.push_str(&format!("| {k} | {} | {} | {} |\n", e.i, e.j, e.spacing));
        }
        if m.graph().edges().len() > 500 {
            graph.push_str(&format!(
                "\n… and {} more edges.\n",
                m.graph().edges().len() - 500
            ));
        }
        let leaders: Vec<String> = m
            .leader_robots()
            .iter()
            .enumerate()
            .map(|(k, r)| format!("robot {r} tracks virtual leader {k}"))
            .collect();
        graph.push_str(&format!("\nLeaders: {}.\n", leaders.join(", ")));
        self.rec.log_static(
            format!("scenario{sfx}/graph"),
            &TextDocument::from_markdown(graph),
        )?;
        Ok(())
    }

    /// The name, colour and width of a time series at `path`.
    fn log_style(
        &self,
        path: &str,
        name: String,
        colour: Color,
        width: f32,
    ) -> Result<(), ViewerError> {
        self.rec.log_static(
            path,
            &SeriesLines::new()
                .with_names([name])
                .with_colors([colour])
                .with_widths([width]),
        )?;
        Ok(())
    }

    /// The styles of every time series: tracking, formation, the one-line summaries, then
    /// each plotted robot's effort and estimates (`(prefix)` after a prefixed run's names).
    fn log_series_styles(&self, prefix: &str) -> Result<(), ViewerError> {
        let m = &self.model;
        let tag = if prefix.is_empty() {
            String::new()
        } else {
            format!(" ({prefix})")
        };
        let w = series_width(self.ghost);
        for (k, p) in self.plots.tracking.iter().enumerate() {
            let r = m.leader_robots()[k];
            let c = series_colour(self.colours[r], self.ghost);
            self.log_style(p, format!("robot {r} to leader {k}{tag}"), c, w)?;
        }
        let edge_colours = crate::palette::edge_colours(self.plots.formation.len());
        for (k, p) in self.plots.formation.iter().enumerate() {
            let e = m.graph().edges()[k];
            let c = series_colour(edge_colours[k], self.ghost);
            self.log_style(p, format!("{}–{}{tag}", e.i, e.j), c, w)?;
        }
        let light = series_colour(SUMMARY_COLOUR, self.ghost);
        let p = &self.plots;
        self.log_style(&p.formation_max, format!("max{tag}"), light, w)?;
        self.log_style(&p.orientation, format!("orientation{tag}"), light, w)?;
        self.log_style(&p.clearance, format!("clearance{tag}"), light, w)?;
        self.log_style(&p.lyapunov, format!("V{tag}"), light, w)?;
        // light enough to read on the viewer's dark background, below the estimates' colours
        let true_grey = Color::from_rgb(170, 170, 170);
        for i in 0..p.effort.len() {
            let c = series_colour(self.colours[i], self.ghost);
            self.log_style(&p.effort[i], format!("|τ_{i}|{tag}"), c, w)?;
            for k in 0..self.slots {
                let (hat, star) = (&p.theta_hat[i][k], &p.theta_star[i][k]);
                self.log_style(hat, format!("estimate θ_{i}[{k}]{tag}"), c, w)?;
                self.log_style(star, format!("true θ_{i}[{k}]"), true_grey, 1.0)?;
            }
        }
        Ok(())
    }

    /// `(world position of the disc centre, radius)` or the world outline of robot `i`.
    fn placed_shape(&self, shape: &BodyShape, i: usize, p: Vector2<f64>, psi: f64) -> Placed {
        match (&self.outlines[i], disc_radius(&shape.kind)) {
            (None, Some(r)) => Placed::Disc(f32x2(shape.centre(p, psi)), r as f32),
            (Some(pts), _) => Placed::Outline(
                pts.iter()
                    .map(|v| f32x2(p + rot(shape.offset + rot(*v, shape.angle), psi)))
                    .collect(),
            ),
            (None, None) => Placed::Outline(Vec::new()),
        }
    }

    /// Heading arrow (unicycles) or velocity × 1 s (point masses): `(origin, vector)`.
    fn heading_arrow(&self, i: usize, s: &Snapshot<'_>) -> ([f32; 2], [f32; 2]) {
        let r = &s.robots[i];
        let v = match self.model.robots()[i] {
            RobotModel::Unicycle(_) => {
                1.6 * self.model.shapes()[i].kind.bounding_radius()
                    * Vector2::new(r.heading.cos(), r.heading.sin())
            }
            RobotModel::PointMass { .. } => r.nu,
        };
        (f32x2(r.position), f32x2(v))
    }

    /// Force arrows of robot `i`: `(origin, vector)` pairs.
    fn force_arrows(&self, i: usize, s: &Snapshot<'_>, out: &mut Vec<([f32; 2], [f32; 2])>) {
        let r = &s.robots[i];
        let f = s.applied_force(i);
        match self.model.robots()[i] {
            RobotModel::Unicycle(u) => {
                let h = Vector2::new(r.heading.cos(), r.heading.sin());
                let n = perp(h);
                let b = u.half_track;
                out.push((f32x2(r.position - b * n), f32x2(FORCE_SCALE * f.x * h)));
                out.push((f32x2(r.position + b * n), f32x2(FORCE_SCALE * f.y * h)));
            }
            RobotModel::PointMass { .. } => {
                out.push((f32x2(r.position), f32x2(FORCE_SCALE * f)));
            }
        }
    }

    fn log_world(&mut self, s: &Snapshot<'_>) -> Result<(), ViewerError> {
        for (trail, r) in self.trails.iter_mut().zip(s.robots) {
            if trail.len() == self.trail_len {
                trail.pop_front();
            }
            trail.push_back(f32x2(r.position));
        }
        if self.batch {
            self.log_robots_batched(s)?;
        } else {
            self.log_robots(s)?;
        }
        self.log_leaders(s)?;
        self.log_graph(s)?;
        // [safety] filter = "cbf": each robot's safety disc, radius D/2 (two discs touch at h = 0);
        // the filter's counters are law state, plotted with it (cbf_active_steps, …)
        if let Some(crate::safety::Safety {
            filter: crate::safety::Filter::Cbf(c),
            ..
        }) = self.model.safety()
        {
            let ring = circle(0.5 * c.safety_distance);
            self.rec.log(
                format!("{}/safety_discs", self.world),
                &LineStrips2D::new(s.robots.iter().map(|r| {
                    ring.iter()
                        .map(|q| f32x2(r.position + q))
                        .collect::<Vec<_>>()
                }))
                .with_colors([Color::from_unmultiplied_rgba(120, 120, 120, 160)])
                .with_radii([Radius::new_ui_points(1.0)])
                .with_draw_order(5.0),
            )?;
        }
        // contacts (physics plant)
        if let Some(points) = s.plant.contact_points {
            self.rec.log(
                format!("{}/contacts", self.world),
                &Points2D::new(points.iter().map(|c| f32x2(c.position)))
                    .with_radii([Radius::new_ui_points(4.0)])
                    .with_colors([Color::from_rgb(230, 0, 0)])
                    .with_draw_order(40.0),
            )?;
        }
        Ok(())
    }

    /// Force arrows from `(origin, vector)` pairs, orange (grey for a ghost).
    fn force_archetype(&self, arrows: impl IntoIterator<Item = ([f32; 2], [f32; 2])>) -> Arrows2D {
        let colour = if self.ghost {
            rgba(GHOST_GREY, 120)
        } else {
            Color::from_rgb(230, 120, 0)
        };
        let (origins, vectors): (Vec<_>, Vec<_>) = arrows.into_iter().unzip();
        Arrows2D::from_vectors(vectors)
            .with_origins(origins)
            .with_colors([colour])
            .with_radii([Radius::new_ui_points(1.0)])
            .with_draw_order(self.order.force)
    }

    /// Shape alpha: a filled disc is see-through so that what lies under it shows.
    const DISC_ALPHA: u8 = 150;

    /// One entity per robot and kind; each robot is labelled with its index (ghosts are not:
    /// their labels would sit on the other plant's).
    fn log_robots(&self, s: &Snapshot<'_>) -> Result<(), ViewerError> {
        let (rec, o) = (&self.rec, self.order);
        let mut forces = Vec::with_capacity(2);
        let outline_width = if self.ghost { 1.5 } else { 2.0 };
        for (i, (r, paths)) in s.robots.iter().zip(&self.robots).enumerate() {
            let label = (!self.ghost).then(|| format!("{i}"));
            match self.placed_shape(&self.model.shapes()[i], i, r.position, r.heading) {
                Placed::Disc(c, rad) => rec.log(
                    paths.shape.as_str(),
                    &Points2D::new([c])
                        .with_radii([rad])
                        .with_colors([self.robot_colour(i, Self::DISC_ALPHA)])
                        .with_labels(label)
                        .with_draw_order(o.shape),
                )?,
                Placed::Outline(pts) => rec.log(
                    paths.shape.as_str(),
                    &LineStrips2D::new([pts])
                        .with_colors([self.robot_colour(i, 255)])
                        .with_radii([Radius::new_ui_points(outline_width)])
                        .with_labels(label)
                        .with_draw_order(o.shape),
                )?,
            }
            let (org, v) = self.heading_arrow(i, s);
            rec.log(
                paths.heading.as_str(),
                &Arrows2D::from_vectors([v])
                    .with_origins([org])
                    .with_colors([self.robot_colour(i, 255)])
                    .with_radii([Radius::new_ui_points(1.5)])
                    .with_draw_order(o.heading),
            )?;
            rec.log(
                paths.trail.as_str(),
                &LineStrips2D::new([self.trails[i].iter().copied().collect::<Vec<_>>()])
                    .with_colors([self.robot_colour(i, 140)])
                    .with_radii([Radius::new_ui_points(1.0)])
                    .with_draw_order(o.trail),
            )?;
            forces.clear();
            self.force_arrows(i, s, &mut forces);
            rec.log(
                paths.force.as_str(),
                &self.force_archetype(forces.iter().copied()),
            )?;
        }
        Ok(())
    }

    /// All robots of a sample in one entity per kind, without labels.
    fn log_robots_batched(&self, s: &Snapshot<'_>) -> Result<(), ViewerError> {
        let (rec, w, o) = (&self.rec, &self.world, self.order);
        let n = self.model.len();
        let (mut dc, mut dr, mut dcol, mut outl, mut ocol) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let (mut ho, mut hv) = (Vec::with_capacity(n), Vec::with_capacity(n));
        let mut forces = Vec::with_capacity(2 * n);
        for (i, r) in s.robots.iter().enumerate() {
            match self.placed_shape(&self.model.shapes()[i], i, r.position, r.heading) {
                Placed::Disc(c, rad) => {
                    dc.push(c);
                    dr.push(rad);
                    dcol.push(self.robot_colour(i, Self::DISC_ALPHA));
                }
                Placed::Outline(pts) => {
                    outl.push(pts);
                    ocol.push(self.robot_colour(i, 255));
                }
            }
            let (org, v) = self.heading_arrow(i, s);
            ho.push(org);
            hv.push(v);
            self.force_arrows(i, s, &mut forces);
        }
        if !dc.is_empty() {
            rec.log(
                format!("{w}/robots/discs"),
                &Points2D::new(dc)
                    .with_radii(dr)
                    .with_colors(dcol)
                    .with_draw_order(o.shape),
            )?;
        }
        if !outl.is_empty() {
            rec.log(
                format!("{w}/robots/outlines"),
                &LineStrips2D::new(outl)
                    .with_colors(ocol)
                    .with_radii([Radius::new_ui_points(1.0)])
                    .with_draw_order(o.shape),
            )?;
        }
        rec.log(
            format!("{w}/robots/headings"),
            &Arrows2D::from_vectors(hv)
                .with_origins(ho)
                .with_colors([rgba(GHOST_GREY, 255)])
                .with_radii([Radius::new_ui_points(1.0)])
                .with_draw_order(o.heading),
        )?;
        rec.log(
            format!("{w}/robots/trails"),
            &LineStrips2D::new(
                self.trails
                    .iter()
                    .map(|t| t.iter().copied().collect::<Vec<_>>()),
            )
            .with_colors(
                (0..n)
                    .map(|i| self.robot_colour(i, 110))
                    .collect::<Vec<_>>(),
            )
            .with_radii([Radius::new_ui_points(0.75)])
            .with_draw_order(o.trail),
        )?;
        rec.log(format!("{w}/robots/forces"), &self.force_archetype(forces))?;
        Ok(())
    }

    /// The virtual leaders, as rings in the colour of the robot that tracks each (no label:
    /// a tracking robot sits on its leader, so a label would cover the robot's).
    fn log_leaders(&self, s: &Snapshot<'_>) -> Result<(), ViewerError> {
        let (rec, w, o) = (&self.rec, &self.world, self.order);
        let colour = |k: usize| {
            if self.ghost {
                rgba(GHOST_GREY, 90)
            } else {
                rgba(self.colours[self.model.leader_robots()[k]], 170)
            }
        };
        let marker = |l: &crate::reference::LeaderState| {
            let h = Vector2::new(l.heading.cos(), l.heading.sin());
            (f32x2(l.position), f32x2(0.15 * h))
        };
        if self.batch {
            let (lp, lh): (Vec<_>, Vec<_>) = s.leaders.iter().map(marker).unzip();
            let colours: Vec<Color> = (0..s.leaders.len()).map(colour).collect();
            rec.log(
                format!("{w}/leaders/markers"),
                &Points2D::new(lp.iter().copied())
                    .with_radii([Radius::new_ui_points(4.0)])
                    .with_colors(colours.clone())
                    .with_draw_order(o.leader),
            )?;
            rec.log(
                format!("{w}/leaders/headings"),
                &Arrows2D::from_vectors(lh)
                    .with_origins(lp)
                    .with_colors(colours)
                    .with_radii([Radius::new_ui_points(1.0)])
                    .with_draw_order(o.leader),
            )?;
        } else {
            for (k, (l, (mp, hp))) in s.leaders.iter().zip(&self.leaders).enumerate() {
                let (p, h) = marker(l);
                rec.log(
                    mp.as_str(),
                    &Points2D::new([p])
                        .with_radii([Radius::new_ui_points(5.0)])
                        .with_colors([colour(k)])
                        .with_draw_order(o.leader),
                )?;
                rec.log(
                    hp.as_str(),
                    &Arrows2D::from_vectors([h])
                        .with_origins([p])
                        .with_colors([colour(k)])
                        .with_radii([Radius::new_ui_points(1.0)])
                        .with_draw_order(o.leader),
                )?;
            }
        }
        Ok(())
    }

    /// The graph's edges, coloured by formation error.
    fn log_graph(&self, s: &Snapshot<'_>) -> Result<(), ViewerError> {
        let (strips, colours): (Vec<_>, Vec<_>) = self
            .model
            .graph()
            .edges()
            .iter()
            .take(MAX_DRAWN_EDGES)
            .map(|e| {
                let (pi, pj) = (s.robots[e.i].position, s.robots[e.j].position);
                let err = ((pi - pj).norm() - e.spacing).abs();
                let c = if self.ghost {
                    rgba(GHOST_GREY, 100)
                } else {
                    error_colour(err, e.spacing)
                };
                ([f32x2(pi), f32x2(pj)], c)
            })
            .unzip();
        self.rec.log(
            format!("{}/graph", self.world),
            &LineStrips2D::new(strips)
                .with_colors(colours)
                .with_radii([Radius::new_ui_points(1.5)])
                .with_draw_order(self.order.graph),
        )?;
        Ok(())
    }

    fn log_plots(&mut self, s: &Snapshot<'_>) -> Result<(), ViewerError> {
        let rec = &self.rec;
        let m = &self.model;
        let scalar = |path: &str, v: f64| rec.log(path, &Scalars::single(v));
        for (k, p) in self.plots.tracking.iter().enumerate() {
            let i = m.leader_robots()[k];
            scalar(p, (s.robots[i].position - s.leaders[k].position).norm())?;
        }
        let edge_err = |e: &crate::graph::Edge| {
            ((s.robots[e.i].position - s.robots[e.j].position).norm() - e.spacing).abs()
        };
        for (p, e) in self.plots.formation.iter().zip(m.graph().edges()) {
            scalar(p, edge_err(e))?;
        }
        if !m.graph().edges().is_empty() {
            let max = m.graph().edges().iter().map(edge_err).fold(0.0, f64::max);
            scalar(&self.plots.formation_max, max)?;
        }
        // the first two leaders on the first reference set the orientation (as in metrics)
        if let Some(kb) =
            (1..m.leader_robots().len()).find(|&k| m.leaders().family[k] == m.leaders().family[0])
        {
            let (a, b) = (m.leader_robots()[0], m.leader_robots()[kb]);
            let v = s.robots[b].position - s.robots[a].position;
            let w = s.leaders[kb].position - s.leaders[0].position;
            scalar(&self.plots.orientation, angle_between(v, w))?;
        }
        let clearance = self.probe.measure(s.robots).min_clearance;
        if clearance.is_finite() {
            scalar(&self.plots.clearance, clearance)?;
        }
        for (i, p) in self.plots.effort.iter().enumerate() {
            scalar(p, s.applied_force(i).norm())?;
            let th_star = m.robots()[i].theta_star();
            for k in 0..self.slots {
                scalar(&self.plots.theta_hat[i][k], s.theta_hat[i][k])?;
                scalar(&self.plots.theta_star[i][k], th_star[k])?;
            }
        }
        scalar(&self.plots.lyapunov, lyapunov(m, s, LYAPUNOV_ALPHA))?;
        // the laws' own state under its names (none for the paper's laws)
        for i in 0..s.robots.len().min(MAX_PLOTTED) {
            for (name, v) in s.law.of(i) {
                scalar(&format!("plots/{name}{}/{i}", self.plots.sfx), v)?;
            }
        }
        Ok(())
    }
}

enum Placed {
    Disc([f32; 2], f32),
    Outline(Vec<[f32; 2]>),
}

impl Observer for RerunObserver {
    fn observe(&mut self, s: &Snapshot<'_>) -> Result<(), ObserverError> {
        if let Some(e) = self.pending.take() {
            return Err(Box::new(e));
        }
        self.rec.set_duration_secs(TIMELINE, s.t);
        self.log_world(s)?;
        self.log_plots(s)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outlines_are_closed_and_capsules_are_round() {
        let b = outline(&ShapeKind::Box {
            half_extents: Vector2::new(0.2, 0.1),
        })
        .unwrap_or_default();
        assert_eq!(b.len(), 5);
        assert_eq!(b[0], b[4]);
        let c = outline(&ShapeKind::Capsule {
            half_length: 0.3,
            radius: 0.1,
        })
        .unwrap_or_default();
        assert_eq!(c.first(), c.last());
        for p in &c {
            let q = Vector2::new(p.x.abs() - 0.3, p.y);
            assert!((q.norm() - 0.1).abs() < 1e-12 || p.x.abs() <= 0.3 + 1e-12);
        }
        assert!(outline(&ShapeKind::Disc { radius: 1.0 }).is_none());
    }

    #[test]
    fn error_colours_go_from_green_to_red() {
        assert_eq!(error_colour(0.0, 0.3), Color::from_rgb(40, 200, 40));
        assert_eq!(error_colour(1.0, 0.3), Color::from_rgb(255, 0, 40));
        assert_eq!(error_colour(f64::NAN, 0.3), Color::from_rgb(255, 0, 40));
    }
}
