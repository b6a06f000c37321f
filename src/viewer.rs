//! Rerun logging of runs: the world in 2-D and the paper's error signals as time series, on one
//! timeline of simulated seconds (`sim_time`).
//!
//! A [`Viewer`] owns one recording (application id `flotilla`) sent to a [`Sink`]; each run that
//! should appear in it gets a [`RerunObserver`] from [`Viewer::observer`]. The observer only
//! reads the [`Snapshot`]s it is shown, so a run gives the same numbers to the bit with or
//! without it.
//!
//! # Entity paths
//!
//! `{p}` below is `/<prefix>` for a non-empty prefix and nothing for an empty one; with
//! `flotilla compare` the physics plant is e.g. `world/physics/...` and the ideal plant, drawn as a
//! grey ghost, `world/ideal/...`.
//!
//! | path | archetype | what |
//! |------|-----------|------|
//! | `world/obstacles/<k>` | Points2D (discs) / LineStrips2D | obstacle `k`'s shape, static |
//! | `world/reference/<k>` | LineStrips2D | virtual leader `k`'s path over the run, static |
//! | `world{p}/robots/<i>/shape` | Points2D (disc, filled) / LineStrips2D (box, capsule, polygon) | robot `i`'s collision shape at its pose |
//! | `world{p}/robots/<i>/heading` | Arrows2D | unicycles: heading `h(ψ)`; point masses: velocity × 1 s |
//! | `world{p}/robots/<i>/trail` | LineStrips2D | the last positions (bounded ring buffer) |
//! | `world{p}/robots/<i>/force` | Arrows2D | unicycles: `F_R`, `F_L` along `h` at the wheel contacts `P ∓ b n`; point masses: `τ`; [`FORCE_SCALE`] m per N |
//! | `world{p}/leaders/<k>/marker`, `.../heading` | Points2D, Arrows2D | virtual leader `k` |
//! | `world{p}/graph` | LineStrips2D | the graph's edges, green (`|‖p_i − p_j‖ − d_ij|` = 0) to red (≥ ¼ `d_ij`) |
//! | `world{p}/contacts` | Points2D | physics plant: contact points touching at the last step, red |
//! | `plots/tracking_error{p}/<k>` | Scalars | `|p_i − p_rk|` of the robot that tracks leader `k`, m |
//! | `plots/formation_error{p}/<i>-<j>` | Scalars | `|‖p_i − p_j‖ − d_ij|` per edge, m |
//! | `plots/formation_error_max{p}` | Scalars | the largest over all edges, m |
//! | `plots/orientation_error{p}` | Scalars | angle between `p_{l1} − p_{l0}` and `p_r1 − p_r0`, rad (two or more leaders) |
//! | `plots/clearance{p}` | Scalars | smallest distance between robot shapes, m (two or more robots) |
//! | `plots/theta_hat{p}/<i>/<slot>`, `plots/theta_star{p}/<i>/<slot>` | Scalars | `θ̂_i` and the true `θ*_i` |
//! | `plots/control_effort{p}/<i>` | Scalars | `|τ_i|`, N (the force that acted: [`crate::sim::Snapshot::applied_force`]) |
//! | `plots/lyapunov{p}` | Scalars | `V` of (17) or (46) ([`crate::lyapunov`]) with `α` = [`LYAPUNOV_ALPHA`] |
//! | `plots/deviation/<i>` | Scalars | [`Viewer::log_deviation`]: robot `i`'s distance between two plants, m |
//! | `scenario{p}/parameters`, `scenario{p}/graph` | TextDocument | the scenario file as TOML, the edge list, static |
//!
//! Formations of more than [`BATCH_ABOVE`] robots are drawn with one archetype for all robots
//! per sample instead of one entity per robot: `world{p}/robots/discs` (Points2D) and/or
//! `world{p}/robots/outlines` (LineStrips2D), `world{p}/robots/headings`, `.../trails`,
//! `.../forces`, and `world{p}/leaders/markers`, `.../headings`. Per-robot, per-leader and
//! per-edge plots are kept only for the first [`MAX_PLOTTED`] robots or leaders and
//! [`MAX_PLOTTED_EDGES`] edges in every formation; the graph draws at most [`MAX_DRAWN_EDGES`]
//! edges.
//!
//! A default blueprint (a 2-D view of `world`, time-series views of `plots`, a text view of
//! `scenario`, the time panel on `sim_time`) is sent with the recording, so a saved `.rrd`
//! opens laid out.

use std::collections::VecDeque;
use std::path::PathBuf;

use nalgebra::Vector2;
use rerun::{
    Arrows2D, Color, LineStrips2D, Points2D, Radius, RecordingStream, RecordingStreamBuilder,
    Scalars, SeriesLines, TextDocument,
};

use crate::lyapunov::lyapunov;
use crate::metrics::{SeparationProbe, angle_between};
use crate::plant::RobotModel;
use crate::reference::perp;
use crate::scenario::{Model, RobotKind};
use crate::shape::{BodyShape, ShapeKind};
use crate::sim::{Observer, ObserverError, Snapshot};

/// Rerun application id of every recording.
pub const APP_ID: &str = "flotilla";
/// Name of the timeline of simulated seconds.
pub const TIMELINE: &str = "sim_time";
/// Above this many robots, one archetype holds all robots of a sample.
pub const BATCH_ABOVE: usize = 200;
/// Per-robot (and per-leader) plots are logged for the first this many.
pub const MAX_PLOTTED: usize = 16;
/// Per-edge formation-error plots are logged for the first this many edges.
pub const MAX_PLOTTED_EDGES: usize = 32;
/// The graph drawn in the world shows at most this many edges (the first ones).
pub const MAX_DRAWN_EDGES: usize = 5000;
/// Length of force arrows, m per N.
pub const FORCE_SCALE: f64 = 0.01;
/// `α` of the logged Lyapunov function. Any `α > 0` gives a valid candidate; 1 weighs the
/// potential terms like the kinetic and estimate terms, so none of them hides the others.
pub const LYAPUNOV_ALPHA: f64 = 1.0;
/// Trail points per sample, over all robots (each trail keeps `budget / n` points, 8 to 120).
const TRAIL_POINT_BUDGET: usize = 6000;
/// Trail length bounds, points.
const TRAIL_MIN: usize = 8;
const TRAIL_MAX: usize = 120;
/// Points of the sampled reference paths, at most.
const REFERENCE_POINTS: usize = 4000;
/// Points of each half-circle of a capsule outline.
const CAPSULE_ARC: usize = 12;

/// Where the recording goes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Sink {
    /// Write an `.rrd` file.
    Save(PathBuf),
    /// Start a Rerun viewer (`rerun` on `PATH`) and stream to it. If a viewer already listens on
    /// the default port, stream to that one.
    Spawn,
    /// Stream to a running viewer at this gRPC URL (`rerun+http://host:port/proxy`); a bare
    /// `host:port` is accepted too.
    Connect(String),
}

/// Why the recording could not be made.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ViewerError {
    /// [`Sink::Spawn`] found no viewer executable.
    #[error(
        "no Rerun viewer to spawn: the `rerun` executable is not on PATH. Install the viewer that matches this build with `pip install rerun-sdk==0.36.3` or `cargo install rerun-cli --version 0.36.3 --locked`, or save a recording file instead and open it later"
    )]
    NoViewer {
        /// Rerun's own message.
        #[source]
        source: rerun::RecordingStreamError,
    },
    /// The viewer could not be started.
    #[error("cannot start the Rerun viewer: {source}")]
    Spawn {
        /// Rerun's error.
        #[source]
        source: rerun::RecordingStreamError,
    },
    /// The recording file could not be created.
    #[error("cannot create the Rerun recording {}: {source}", path.display())]
    Save {
        /// The file.
        path: PathBuf,
        /// Rerun's error.
        #[source]
        source: rerun::RecordingStreamError,
    },
    /// The URL was refused.
    #[error("cannot stream to the Rerun viewer at {url}: {source}")]
    Connect {
        /// The URL as used.
        url: String,
        /// Rerun's error.
        #[source]
        source: rerun::RecordingStreamError,
    },
    /// Data could not be logged.
    #[error("cannot log to the Rerun recording: {0}")]
    Log(#[from] rerun::RecordingStreamError),
    /// The sink could not take everything logged (file write or connection failure).
    #[error("cannot flush the Rerun recording: {0}")]
    Flush(#[from] rerun::sink::SinkFlushError),
}

/// A Rerun recording of one or more runs.
pub struct Viewer {
    rec: RecordingStream,
}

impl std::fmt::Debug for Viewer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Viewer").finish_non_exhaustive()
    }
}

fn builder() -> RecordingStreamBuilder {
    RecordingStreamBuilder::new(APP_ID)
        // an explicit sink was asked for: the RERUN=off environment variable does not apply
        .enabled(true)
        .with_blueprint(default_blueprint())
}

/// `rerun+http://host:port/proxy` from a full URL or a bare `host:port`.
fn connect_url(s: &str) -> String {
    if s.contains("://") {
        s.to_string()
    } else {
        format!("rerun+http://{}/proxy", s.trim_end_matches('/'))
    }
}

fn spawn_error(e: rerun::RecordingStreamError) -> ViewerError {
    use rerun::{RecordingStreamError as E, SpawnError as S};
    match e {
        E::SpawnViewer(S::ExecutableNotFoundInPath { .. } | S::ExecutableNotFound { .. }) => {
            ViewerError::NoViewer { source: e }
        }
        _ => ViewerError::Spawn { source: e },
    }
}

/// The layout a recording opens with.
pub fn default_blueprint() -> rerun::blueprint::Blueprint {
    use rerun::blueprint::{
        Blueprint, Horizontal, Spatial2DView, Tabs, TextDocumentView, TimePanel, TimeSeriesView,
        Vertical,
    };
    let ts = |name: &str, origin: &str| TimeSeriesView::new(name).with_origin(origin).into();
    Blueprint::new(
        Horizontal::new([
            Spatial2DView::new("World").with_origin("/world").into(),
            Vertical::new([
                Tabs::new([
                    ts("Tracking error (m)", "/plots/tracking_error"),
                    ts("Formation error (m)", "/plots/formation_error"),
                    ts("Largest formation error (m)", "/plots/formation_error_max"),
                    ts("Orientation error (rad)", "/plots/orientation_error"),
                ])
                .into(),
                Tabs::new([
                    TimeSeriesView::new("θ̂ and θ*")
                        .with_origin("/plots")
                        .with_contents(["+ $origin/theta_hat/**", "+ $origin/theta_star/**"])
                        .into(),
                    ts("Control effort |τ| (N)", "/plots/control_effort"),
                    ts("Lyapunov V", "/plots/lyapunov"),
                ])
                .into(),
                Tabs::new([
                    ts("Clearance (m)", "/plots/clearance"),
                    ts("Plant deviation (m)", "/plots/deviation"),
                    TextDocumentView::new("Scenario")
                        .with_origin("/scenario")
                        .into(),
                ])
                .into(),
            ])
            .into(),
        ])
        .with_column_shares([3.0, 2.0]),
    )
    .with_time_panel(TimePanel::new().with_timeline(TIMELINE))
}

impl Viewer {
    /// Opens a recording on `sink`.
    pub fn new(sink: Sink) -> Result<Self, ViewerError> {
        let rec = match sink {
            Sink::Save(path) => builder()
                .save(&path)
                .map_err(|source| ViewerError::Save { path, source })?,
            Sink::Spawn => builder().spawn().map_err(spawn_error)?,
            Sink::Connect(url) => {
                let url = connect_url(&url);
                builder()
                    .connect_grpc_opts(url.clone())
                    .map_err(|source| ViewerError::Connect { url, source })?
            }
        };
        // only simulated time matters; wall-clock log time would only clutter the timelines
        rec.set_log_time_enabled(false);
        Ok(Self { rec })
    }

    /// The underlying Rerun stream (to log more).
    pub fn recording(&self) -> &RecordingStream {
        &self.rec
    }

    /// An observer that logs a run of `model` into this recording, under `world{/prefix}` and
    /// `plots/<quantity>{/prefix}` (see the module doc). `ghost` draws the robots faded grey,
    /// for a second plant drawn over the first. Logs the static scene (obstacles, reference
    /// paths, scenario text) now.
    ///
    /// The observer holds a weak handle: once [`Self::finish`] has run, it logs nothing.
    pub fn observer(&self, model: &Model, prefix: &str, ghost: bool) -> RerunObserver {
        RerunObserver::new(self.rec.clone_weak(), model, prefix, ghost)
    }

    /// Logs robot `robot`'s deviation between two plants at `t` (s) under
    /// `plots/deviation/<robot>`. Rerun only fails here on malformed data, which this cannot
    /// produce; a failing sink shows up in [`Self::finish`].
    pub fn log_deviation(&self, t: f64, robot: usize, deviation_m: f64) {
        self.rec.set_duration_secs(TIMELINE, t);
        let _ = self.rec.log(
            format!("plots/deviation/{robot}"),
            &Scalars::single(deviation_m),
        );
    }

    /// Flushes everything to the sink and closes the recording (an `.rrd` gets its footer).
    pub fn finish(self) -> Result<(), ViewerError> {
        let flushed = self.rec.flush_blocking();
        drop(self.rec);
        flushed.map_err(ViewerError::Flush)
    }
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

fn disc_radius(kind: &ShapeKind) -> Option<f64> {
    match kind {
        ShapeKind::Disc { radius } => Some(*radius),
        _ => None,
    }
}

/// Robot colours (tab10).
const PALETTE: [[u8; 3]; 10] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [127, 127, 127],
    [188, 189, 34],
    [23, 190, 207],
];

fn robot_colour(i: usize, ghost: bool, alpha: u8) -> Color {
    if ghost {
        return Color::from_unmultiplied_rgba(150, 150, 150, alpha / 2);
    }
    let [r, g, b] = PALETTE[i % PALETTE.len()];
    Color::from_unmultiplied_rgba(r, g, b, alpha)
}

/// Series colour: the robot's, paler for a ghost.
fn series_colour(i: usize, ghost: bool) -> Color {
    let [r, g, b] = PALETTE[i % PALETTE.len()];
    if ghost {
        let pale = |c: u8| ((u16::from(c) + 2 * 220) / 3) as u8;
        Color::from_rgb(pale(r), pale(g), pale(b))
    } else {
        Color::from_rgb(r, g, b)
    }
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
}

/// Logs every sample of a run into a [`Viewer`]'s recording.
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
    fn new(rec: RecordingStream, model: &Model, prefix: &str, ghost: bool) -> Self {
        let prefix = prefix.trim_matches('/');
        let sfx = if prefix.is_empty() {
            String::new()
        } else {
            format!("/{prefix}")
        };
        let world = format!("world{sfx}");
        let n = model.len();
        let batch = n > BATCH_ABOVE;
        let slots = match model.kind {
            RobotKind::PointMass => 1,
            RobotKind::Unicycle => 3,
        };
        let robots = if batch {
            Vec::new()
        } else {
            (0..n)
                .map(|i| RobotPaths {
                    shape: format!("{world}/robots/{i}/shape"),
                    heading: format!("{world}/robots/{i}/heading"),
                    trail: format!("{world}/robots/{i}/trail"),
                    force: format!("{world}/robots/{i}/force"),
                })
                .collect()
        };
        let leaders = (0..model.leader_robots.len())
            .map(|k| {
                (
                    format!("{world}/leaders/{k}/marker"),
                    format!("{world}/leaders/{k}/heading"),
                )
            })
            .collect();
        let plotted = n.min(MAX_PLOTTED);
        let per_slot = |q: &str| -> Vec<Vec<String>> {
            (0..plotted)
                .map(|i| {
                    (0..slots)
                        .map(|k| format!("plots/{q}{sfx}/{i}/{k}"))
                        .collect()
                })
                .collect()
        };
        let plots = PlotPaths {
            tracking: (0..model.leader_robots.len().min(MAX_PLOTTED))
                .map(|k| format!("plots/tracking_error{sfx}/{k}"))
                .collect(),
            formation: model
                .graph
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
        };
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
            outlines: model.shapes.iter().map(|s| outline(&s.kind)).collect(),
            trails: vec![VecDeque::with_capacity(trail_len); n],
            trail_len,
            probe: SeparationProbe::new(model),
            slots,
            pending: None,
        };
        if let Err(e) = obs.log_static(prefix, &sfx) {
            obs.pending = Some(e);
        }
        obs
    }

    fn log_static(&self, prefix: &str, sfx: &str) -> Result<(), ViewerError> {
        let rec = &self.rec;
        let m = &self.model;
        // obstacles
        let grey = Color::from_unmultiplied_rgba(110, 110, 110, 200);
        for (k, o) in m.obstacles.iter().enumerate() {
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
        // reference paths over the run
        let samples = m.output_count().clamp(1, REFERENCE_POINTS);
        for k in 0..m.leader_robots.len() {
            let path: Vec<[f32; 2]> = (0..=samples)
                .map(|j| {
                    f32x2(
                        m.leaders
                            .sample(k, m.duration * j as f64 / samples as f64)
                            .position,
                    )
                })
                .collect();
            rec.log_static(
                format!("world/reference/{k}"),
                &LineStrips2D::new([path])
                    .with_radii([Radius::new_ui_points(1.0)])
                    .with_colors([Color::from_unmultiplied_rgba(120, 120, 120, 160)])
                    .with_labels([format!("reference of virtual leader {k}")])
                    .with_draw_order(5.0),
            )?;
        }
        // the scenario as text
        let toml = toml::to_string(&m.file).unwrap_or_else(|_| format!("{:#?}", m.file));
        let title = if prefix.is_empty() {
            m.name.clone()
        } else {
            format!("{} ({prefix})", m.name)
        };
        rec.log_static(
            format!("scenario{sfx}/parameters"),
            &TextDocument::from_markdown(format!(
                "# {title}\n\n{}\n\n{} robots ({:?}), {} edges, {} leaders, {} s, outputs every {} s.\n\n```toml\n{toml}```\n",
                m.file.description,
                m.len(),
                m.kind,
                m.graph.edges().len(),
                m.leader_robots.len(),
                m.duration,
                m.output_every,
            )),
        )?;
        let mut graph = String::from(
            "# Communication graph\n\n| edge | i | j | d_ij (m) |\n|---:|---:|---:|---:|\n",
        );
        for (k, e) in m.graph.edges().iter().enumerate().take(500) {
            graph.push_str(&format!("| {k} | {} | {} | {} |\n", e.i, e.j, e.spacing));
        }
        if m.graph.edges().len() > 500 {
            graph.push_str(&format!(
                "\n… and {} more edges.\n",
                m.graph.edges().len() - 500
            ));
        }
        let leaders: Vec<String> = m
            .leader_robots
            .iter()
            .enumerate()
            .map(|(k, r)| format!("robot {r} tracks virtual leader {k}"))
            .collect();
        graph.push_str(&format!("\nLeaders: {}.\n", leaders.join(", ")));
        rec.log_static(
            format!("scenario{sfx}/graph"),
            &TextDocument::from_markdown(graph),
        )?;
        // series styles
        let tag = if prefix.is_empty() {
            String::new()
        } else {
            format!(" ({prefix})")
        };
        let style = |path: &str, name: String, colour: Color, width: f32| {
            rec.log_static(
                path,
                &SeriesLines::new()
                    .with_names([name])
                    .with_colors([colour])
                    .with_widths([width]),
            )
        };
        for (k, p) in self.plots.tracking.iter().enumerate() {
            let r = m.leader_robots[k];
            style(
                p,
                format!("robot {r} to leader {k}{tag}"),
                series_colour(r, self.ghost),
                2.0,
            )?;
        }
        for (k, p) in self.plots.formation.iter().enumerate() {
            let e = m.graph.edges()[k];
            style(
                p,
                format!("{}–{}{tag}", e.i, e.j),
                series_colour(k, self.ghost),
                2.0,
            )?;
        }
        let black = series_colour(7, self.ghost);
        style(&self.plots.formation_max, format!("max{tag}"), black, 2.0)?;
        style(
            &self.plots.orientation,
            format!("orientation{tag}"),
            black,
            2.0,
        )?;
        style(&self.plots.clearance, format!("clearance{tag}"), black, 2.0)?;
        style(&self.plots.lyapunov, format!("V{tag}"), black, 2.0)?;
        for i in 0..self.plots.effort.len() {
            let c = series_colour(i, self.ghost);
            style(&self.plots.effort[i], format!("|τ_{i}|{tag}"), c, 2.0)?;
            for k in 0..self.slots {
                style(
                    &self.plots.theta_hat[i][k],
                    format!("θ̂_{i}[{k}]{tag}"),
                    c,
                    2.0,
                )?;
                style(
                    &self.plots.theta_star[i][k],
                    format!("θ*_{i}[{k}]"),
                    Color::from_rgb(90, 90, 90),
                    1.0,
                )?;
            }
        }
        Ok(())
    }

    /// `(world position of the disc centre, radius)` or the world outline of robot `i`.
    fn placed_shape(&self, shape: &BodyShape, i: usize, p: Vector2<f64>, psi: f64) -> Placed {
        match (disc_radius(&shape.kind), &self.outlines[i]) {
            (Some(r), _) => Placed::Disc(f32x2(shape.centre(p, psi)), r as f32),
            (None, Some(pts)) => Placed::Outline(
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
        let v = match self.model.robots[i] {
            RobotModel::Unicycle(_) => {
                1.6 * self.model.shapes[i].kind.bounding_radius()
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
        match self.model.robots[i] {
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
        let n = self.model.len();
        for (trail, r) in self.trails.iter_mut().zip(s.robots) {
            if trail.len() == self.trail_len {
                trail.pop_front();
            }
            trail.push_back(f32x2(r.position));
        }
        let rec = &self.rec;
        let w = &self.world;
        let force_colour = if self.ghost {
            Color::from_unmultiplied_rgba(150, 150, 150, 120)
        } else {
            Color::from_rgb(230, 120, 0)
        };
        let mut forces = Vec::with_capacity(2);
        if self.batch {
            let (mut dc, mut dr, mut dcol, mut outl, mut ocol) =
                (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
            let (mut ho, mut hv) = (Vec::with_capacity(n), Vec::with_capacity(n));
            for (i, r) in s.robots.iter().enumerate() {
                match self.placed_shape(&self.model.shapes[i], i, r.position, r.heading) {
                    Placed::Disc(c, rad) => {
                        dc.push(c);
                        dr.push(rad);
                        dcol.push(robot_colour(i, self.ghost, 150));
                    }
                    Placed::Outline(pts) => {
                        outl.push(pts);
                        ocol.push(robot_colour(i, self.ghost, 255));
                    }
                }
                let (o, v) = self.heading_arrow(i, s);
                ho.push(o);
                hv.push(v);
                self.force_arrows(i, s, &mut forces);
            }
            if !dc.is_empty() {
                rec.log(
                    format!("{w}/robots/discs"),
                    &Points2D::new(dc)
                        .with_radii(dr)
                        .with_colors(dcol)
                        .with_draw_order(20.0),
                )?;
            }
            if !outl.is_empty() {
                rec.log(
                    format!("{w}/robots/outlines"),
                    &LineStrips2D::new(outl)
                        .with_colors(ocol)
                        .with_radii([Radius::new_ui_points(1.0)])
                        .with_draw_order(20.0),
                )?;
            }
            rec.log(
                format!("{w}/robots/headings"),
                &Arrows2D::from_vectors(hv)
                    .with_origins(ho)
                    .with_colors([robot_colour(0, true, 255)])
                    .with_radii([Radius::new_ui_points(1.0)])
                    .with_draw_order(30.0),
            )?;
            rec.log(
                format!("{w}/robots/trails"),
                &LineStrips2D::new(
                    self.trails
                        .iter()
                        .map(|t| t.iter().copied().collect::<Vec<_>>()),
                )
                .with_colors((0..n).map(|i| robot_colour(i, self.ghost, 110)))
                .with_radii([Radius::new_ui_points(0.75)])
                .with_draw_order(15.0),
            )?;
            let (fo, fv): (Vec<_>, Vec<_>) = forces.into_iter().unzip();
            rec.log(
                format!("{w}/robots/forces"),
                &Arrows2D::from_vectors(fv)
                    .with_origins(fo)
                    .with_colors([force_colour])
                    .with_radii([Radius::new_ui_points(1.0)])
                    .with_draw_order(31.0),
            )?;
        } else {
            for (i, (r, paths)) in s.robots.iter().zip(&self.robots).enumerate() {
                let label = format!("{i}");
                match self.placed_shape(&self.model.shapes[i], i, r.position, r.heading) {
                    Placed::Disc(c, rad) => rec.log(
                        paths.shape.as_str(),
                        &Points2D::new([c])
                            .with_radii([rad])
                            .with_colors([robot_colour(i, self.ghost, 150)])
                            .with_labels([label])
                            .with_draw_order(20.0),
                    )?,
                    Placed::Outline(pts) => rec.log(
                        paths.shape.as_str(),
                        &LineStrips2D::new([pts])
                            .with_colors([robot_colour(i, self.ghost, 255)])
                            .with_radii([Radius::new_ui_points(1.5)])
                            .with_labels([label])
                            .with_draw_order(20.0),
                    )?,
                }
                let (o, v) = self.heading_arrow(i, s);
                rec.log(
                    paths.heading.as_str(),
                    &Arrows2D::from_vectors([v])
                        .with_origins([o])
                        .with_colors([robot_colour(i, self.ghost, 255)])
                        .with_radii([Radius::new_ui_points(1.5)])
                        .with_draw_order(30.0),
                )?;
                rec.log(
                    paths.trail.as_str(),
                    &LineStrips2D::new([self.trails[i].iter().copied().collect::<Vec<_>>()])
                        .with_colors([robot_colour(i, self.ghost, 140)])
                        .with_radii([Radius::new_ui_points(1.0)])
                        .with_draw_order(15.0),
                )?;
                forces.clear();
                self.force_arrows(i, s, &mut forces);
                let (fo, fv): (Vec<_>, Vec<_>) = forces.iter().copied().unzip();
                rec.log(
                    paths.force.as_str(),
                    &Arrows2D::from_vectors(fv)
                        .with_origins(fo)
                        .with_colors([force_colour])
                        .with_radii([Radius::new_ui_points(1.0)])
                        .with_draw_order(31.0),
                )?;
            }
        }
        // virtual leaders
        let leader_colour = if self.ghost {
            Color::from_unmultiplied_rgba(150, 150, 150, 90)
        } else {
            Color::from_unmultiplied_rgba(0, 0, 0, 90)
        };
        let marker = |l: &crate::reference::LeaderState| {
            let h = Vector2::new(l.heading.cos(), l.heading.sin());
            (f32x2(l.position), f32x2(0.15 * h))
        };
        if self.batch {
            let (lp, lh): (Vec<_>, Vec<_>) = s.leaders.iter().map(marker).unzip();
            rec.log(
                format!("{w}/leaders/markers"),
                &Points2D::new(lp.iter().copied())
                    .with_radii([Radius::new_ui_points(4.0)])
                    .with_colors([leader_colour])
                    .with_draw_order(25.0),
            )?;
            rec.log(
                format!("{w}/leaders/headings"),
                &Arrows2D::from_vectors(lh)
                    .with_origins(lp)
                    .with_colors([leader_colour])
                    .with_radii([Radius::new_ui_points(1.0)])
                    .with_draw_order(25.0),
            )?;
        } else {
            for (k, (l, (mp, hp))) in s.leaders.iter().zip(&self.leaders).enumerate() {
                let (p, h) = marker(l);
                rec.log(
                    mp.as_str(),
                    &Points2D::new([p])
                        .with_radii([Radius::new_ui_points(5.0)])
                        .with_colors([leader_colour])
                        .with_labels([format!("r{k}")])
                        .with_draw_order(25.0),
                )?;
                rec.log(
                    hp.as_str(),
                    &Arrows2D::from_vectors([h])
                        .with_origins([p])
                        .with_colors([leader_colour])
                        .with_radii([Radius::new_ui_points(1.0)])
                        .with_draw_order(25.0),
                )?;
            }
        }
        // graph edges coloured by formation error
        let edges = self.model.graph.edges();
        let (strips, colours): (Vec<_>, Vec<_>) = edges
            .iter()
            .take(MAX_DRAWN_EDGES)
            .map(|e| {
                let (pi, pj) = (s.robots[e.i].position, s.robots[e.j].position);
                let err = ((pi - pj).norm() - e.spacing).abs();
                let c = if self.ghost {
                    Color::from_unmultiplied_rgba(150, 150, 150, 100)
                } else {
                    error_colour(err, e.spacing)
                };
                ([f32x2(pi), f32x2(pj)], c)
            })
            .unzip();
        rec.log(
            format!("{w}/graph"),
            &LineStrips2D::new(strips)
                .with_colors(colours)
                .with_radii([Radius::new_ui_points(1.5)])
                .with_draw_order(18.0),
        )?;
        // contacts (physics plant)
        if let Some(report) = s.physics {
            rec.log(
                format!("{w}/contacts"),
                &Points2D::new(report.contact_points.iter().map(|c| f32x2(c.position)))
                    .with_radii([Radius::new_ui_points(4.0)])
                    .with_colors([Color::from_rgb(230, 0, 0)])
                    .with_draw_order(40.0),
            )?;
        }
        Ok(())
    }

    fn log_plots(&mut self, s: &Snapshot<'_>) -> Result<(), ViewerError> {
        let rec = &self.rec;
        let m = &self.model;
        let scalar = |path: &str, v: f64| rec.log(path, &Scalars::single(v));
        for (k, p) in self.plots.tracking.iter().enumerate() {
            let i = m.leader_robots[k];
            scalar(p, (s.robots[i].position - s.leaders[k].position).norm())?;
        }
        let edge_err = |e: &crate::graph::Edge| {
            ((s.robots[e.i].position - s.robots[e.j].position).norm() - e.spacing).abs()
        };
        for (p, e) in self.plots.formation.iter().zip(m.graph.edges()) {
            scalar(p, edge_err(e))?;
        }
        if !m.graph.edges().is_empty() {
            let max = m.graph.edges().iter().map(edge_err).fold(0.0, f64::max);
            scalar(&self.plots.formation_max, max)?;
        }
        // the first two leaders on the first reference set the orientation (as in metrics)
        if let Some(kb) =
            (1..m.leader_robots.len()).find(|&k| m.leaders.family[k] == m.leaders.family[0])
        {
            let (a, b) = (m.leader_robots[0], m.leader_robots[kb]);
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
            let th_star = m.robots[i].theta_star();
            for k in 0..self.slots {
                scalar(&self.plots.theta_hat[i][k], s.theta_hat[i][k])?;
                scalar(&self.plots.theta_star[i][k], th_star[k])?;
            }
        }
        scalar(&self.plots.lyapunov, lyapunov(m, s, LYAPUNOV_ALPHA))?;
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

    /// Observers and viewers can move to worker threads.
    #[test]
    fn observer_and_viewer_are_send() {
        fn send<T: Send>() {}
        send::<RerunObserver>();
        send::<Viewer>();
        send::<ViewerError>();
    }

    #[test]
    fn bare_host_port_becomes_a_proxy_url() {
        assert_eq!(
            connect_url("127.0.0.1:9876"),
            "rerun+http://127.0.0.1:9876/proxy"
        );
        assert_eq!(
            connect_url("rerun+http://h:1/proxy"),
            "rerun+http://h:1/proxy"
        );
    }

    #[test]
    fn a_missing_viewer_says_how_to_get_one() {
        let e = spawn_error(rerun::RecordingStreamError::SpawnViewer(
            rerun::SpawnError::ExecutableNotFoundInPath {
                message: "tips".into(),
                executable_name: "rerun".into(),
                search_path: "/usr/bin".into(),
            },
        ));
        assert!(matches!(e, ViewerError::NoViewer { .. }));
        let msg = e.to_string();
        assert!(msg.contains("pip install rerun-sdk==0.36.3"), "{msg}");
        assert!(
            msg.contains("cargo install rerun-cli --version 0.36.3 --locked"),
            "{msg}"
        );
    }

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
