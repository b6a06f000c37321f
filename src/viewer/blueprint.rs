//! The layout a recording opens with: a 2-D world view that reads like the paper's Fig. 1 and
//! fits the scene, time series over the whole run, the scenario as text.
//!
//! Rerun's Rust blueprint API (0.36) cannot set a 2-D view's visual bounds or a time series'
//! x range, so the blueprint is written here from Rerun's own blueprint archetypes, exactly as
//! its API would write it (containers and views under `container/<id>` and `view/<id>`, view
//! properties under `view/<id>/<Archetype>`), with ids numbered from one, so that the same run
//! gives the same blueprint.
//!
//! **y up.** Rerun's 2-D view draws y downward (rerun issue #1387). The world view has its
//! origin at `/` and shows `/world/**`; the `observer` module logs a `Transform3D` scaling y by −1
//! on `world`, so every entity below it (shapes, headings, arrows, trails, contacts,
//! obstacles, edges) is drawn y up with angles counter-clockwise, while text labels stay
//! upright. The view's bounds are given in the view's (flipped) frame: `y ∈ [−y_max, −y_min]`.

use nalgebra::Vector2;
use rerun::external::re_log_types::BlueprintActivationCommand;
use rerun::external::re_sdk_types::blueprint::archetypes::{
    ContainerBlueprint, TimeAxis, TimePanelBlueprint, ViewBlueprint, ViewContents,
    ViewportBlueprint, VisualBounds2D,
};
use rerun::external::re_sdk_types::blueprint::components::{
    ActiveTab, ColumnShare, ContainerKind, IncludedContent, QueryExpression, RootContainer,
    ViewClass,
};
use rerun::external::re_sdk_types::components::Name;
use rerun::external::re_sdk_types::datatypes::{Float32, Range1D, Range2D, TimeRange};
use rerun::{AsComponents, RecordingStream, RecordingStreamBuilder, RecordingStreamResult};

use super::{APP_ID, TIMELINE};
use crate::scenario::Model;

/// Extra room around the scene, as a fraction of its larger side.
const MARGIN_FRACTION: f64 = 0.05;
/// Samples of each reference path taken for the bounds, at most.
const BOUND_SAMPLES: usize = 4000;

/// An axis-aligned box in the world frame (y up), m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    /// Smallest x, m.
    pub x_min: f64,
    /// Largest x, m.
    pub x_max: f64,
    /// Smallest y, m.
    pub y_min: f64,
    /// Largest y, m.
    pub y_max: f64,
}

impl Bounds {
    fn around(p: Vector2<f64>, r: f64) -> Self {
        Self {
            x_min: p.x - r,
            x_max: p.x + r,
            y_min: p.y - r,
            y_max: p.y + r,
        }
    }

    fn union(self, o: Self) -> Self {
        Self {
            x_min: self.x_min.min(o.x_min),
            x_max: self.x_max.max(o.x_max),
            y_min: self.y_min.min(o.y_min),
            y_max: self.y_max.max(o.y_max),
        }
    }

    /// True when `p` lies inside (borders included).
    pub fn contains(&self, p: Vector2<f64>) -> bool {
        (self.x_min..=self.x_max).contains(&p.x) && (self.y_min..=self.y_max).contains(&p.y)
    }

    /// Everything the run of `model` will show, with a margin: the virtual leaders' whole
    /// paths, the robots' starting shapes and the obstacles, the paths widened by how far any
    /// robot's place in the formation lies from a leader robot (its graph distance, the sum of
    /// the spacings along the shortest chain of edges: in formation the triangle inequality
    /// keeps it within that of the leader robot, which holds its virtual leader) and by the
    /// largest robot, then by `MARGIN_FRACTION` of the larger side. So every robot's path
    /// is inside, followers several spacings from any leader included.
    pub fn of_scene(model: &Model) -> Self {
        let robot_r = model
            .shapes()
            .iter()
            .map(|s| s.offset.norm() + s.kind.bounding_radius())
            .fold(0.0, f64::max);
        let reach = robot_r + formation_reach(model);
        let mut b: Option<Self> = None;
        let mut add = |x: Self| b = Some(b.map_or(x, |b| b.union(x)));
        for s in model.initial() {
            add(Self::around(s.position, robot_r));
        }
        let samples = model.output_count().clamp(1, BOUND_SAMPLES);
        for k in 0..model.leader_robots().len() {
            for j in 0..=samples {
                let t = model.duration() * j as f64 / samples as f64;
                add(Self::around(model.leaders().sample(k, t).position, reach));
            }
        }
        for o in model.obstacles() {
            add(Self::around(o.position, o.kind.bounding_radius()));
        }
        let b = b.unwrap_or(Self::around(Vector2::zeros(), 1.0));
        let m = MARGIN_FRACTION * (b.x_max - b.x_min).max(b.y_max - b.y_min).max(0.1);
        Self {
            x_min: b.x_min - m,
            x_max: b.x_max + m,
            y_min: b.y_min - m,
            y_max: b.y_max + m,
        }
    }
}

/// The largest graph distance (sum of spacings along the shortest chain of edges) from any
/// robot to the nearest leader robot, m; robots no chain joins to a leader count with the
/// largest spacing, as before there was a chain to follow.
fn formation_reach(model: &Model) -> f64 {
    use std::cmp::Reverse;
    use std::collections::BinaryHeap;
    let n = model.len();
    let edges = model.graph().edges();
    let largest = edges.iter().map(|e| e.spacing).fold(0.0, f64::max);
    let mut adj: Vec<Vec<(usize, f64)>> = vec![Vec::new(); n];
    for e in edges {
        if e.i < n && e.j < n {
            adj[e.i].push((e.j, e.spacing));
            adj[e.j].push((e.i, e.spacing));
        }
    }
    let mut dist = vec![f64::INFINITY; n];
    // distances are finite and non-negative: their bits order like the numbers
    let mut heap = BinaryHeap::new();
    for &r in model.leader_robots() {
        if r < n {
            dist[r] = 0.0;
            heap.push(Reverse((0.0f64.to_bits(), r)));
        }
    }
    while let Some(Reverse((d, i))) = heap.pop() {
        let d = f64::from_bits(d);
        if d > dist[i] {
            continue;
        }
        for &(j, w) in &adj[i] {
            let nd = d + w;
            if nd < dist[j] {
                dist[j] = nd;
                heap.push(Reverse((nd.to_bits(), j)));
            }
        }
    }
    dist.into_iter()
        .map(|d| if d.is_finite() { d } else { largest })
        .fold(largest, f64::max)
}

/// What the blueprint shows.
#[derive(Debug, Clone, PartialEq)]
pub struct Layout {
    /// The world view's bounds.
    pub world: Bounds,
    /// Whether there is a "Plant deviation" tab (only `compare` logs a deviation).
    pub deviation: bool,
    /// The names of the laws' own state, plotted in a "Law state" tab (none: no tab).
    pub law_state: Vec<String>,
}

impl Layout {
    /// One run of `model` with its own laws: with the CBF filter on, the "Law state" tab plots
    /// the filter's counters (active and infeasible control periods, smallest `h`).
    pub fn run(model: &Model) -> Self {
        let cbf = matches!(
            model.safety(),
            Some(crate::safety::Safety {
                filter: crate::safety::Filter::Cbf(_),
                ..
            })
        );
        Self {
            world: Bounds::of_scene(model),
            deviation: false,
            law_state: if cbf {
                crate::safety::law::COUNTERS.map(String::from).to_vec()
            } else {
                Vec::new()
            },
        }
    }

    /// The layout with a "Law state" tab that plots every name of `laws` (continuous, then
    /// sampled, each name once), as [`crate::sim::Controllers::layout`] gives it.
    pub fn with_law_state(mut self, laws: &crate::sim::LawLayout) -> Self {
        for name in laws.continuous.iter().chain(&laws.sampled).flatten() {
            if !self.law_state.contains(name) {
                self.law_state.push(name.clone());
            }
        }
        self
    }

    /// Both plants on `model`, with their deviation.
    pub fn compare(model: &Model) -> Self {
        Self {
            deviation: true,
            ..Self::run(model)
        }
    }
}

/// Writes blueprint entities into a blueprint store, numbering ids.
struct Writer {
    rec: RecordingStream,
    next_id: u64,
}

/// A container or view already written: its blueprint path.
struct Written(String);

impl Writer {
    fn id(&mut self) -> [u8; 16] {
        self.next_id += 1;
        let mut bytes = [0u8; 16];
        bytes[8..].copy_from_slice(&self.next_id.to_be_bytes());
        // a version-4, RFC 4122 variant uuid, as Rerun's own ids
        bytes[6] = 0x40;
        bytes[8] |= 0x80;
        bytes
    }

    fn view(
        &mut self,
        class: &str,
        name: &str,
        origin: &str,
        contents: &[&str],
        properties: &[(&str, &dyn AsComponents)],
    ) -> RecordingStreamResult<Written> {
        let path = format!("view/{}", uuid_text(&self.id()));
        self.rec.log(
            format!("{path}/ViewContents"),
            &ViewContents::new(contents.iter().map(|q| QueryExpression((*q).into()))),
        )?;
        self.rec.log(
            path.as_str(),
            &ViewBlueprint::new(ViewClass(class.into()))
                .with_display_name(Name(name.into()))
                .with_space_origin(origin),
        )?;
        for (prop, archetype) in properties {
            self.rec.log(format!("{path}/{prop}"), *archetype)?;
        }
        Ok(Written(path))
    }

    fn time_series(&mut self, name: &str, origin: &str) -> RecordingStreamResult<Written> {
        self.time_series_of(name, origin, &["$origin/**"])
    }

    fn time_series_of(
        &mut self,
        name: &str,
        origin: &str,
        contents: &[&str],
    ) -> RecordingStreamResult<Written> {
        // the whole run on the x axis, not a window around the time cursor
        let whole_run = TimeAxis::new().with_view_range(TimeRange::EVERYTHING);
        self.view(
            "TimeSeries",
            name,
            origin,
            contents,
            &[("TimeAxis", &whole_run)],
        )
    }

    fn container(
        &mut self,
        kind: ContainerKind,
        children: Vec<Written>,
        column_shares: Option<&[f32]>,
    ) -> RecordingStreamResult<(Written, [u8; 16])> {
        let id = self.id();
        let path = format!("container/{}", uuid_text(&id));
        let mut arch = ContainerBlueprint::new(kind).with_contents(
            children
                .iter()
                .map(|c| IncludedContent(c.0.as_str().into())),
        );
        if let Some(shares) = column_shares {
            arch = arch.with_col_shares(shares.iter().map(|&s| ColumnShare(Float32(s))));
        }
        self.rec.log(path.as_str(), &arch)?;
        Ok((Written(path), id))
    }

    fn tabs(&mut self, children: Vec<Written>) -> RecordingStreamResult<Written> {
        Ok(self.container(ContainerKind::Tabs, children, None)?.0)
    }

    /// Tabs with `children[active]` shown first.
    fn tabs_showing(
        &mut self,
        children: Vec<Written>,
        active: usize,
    ) -> RecordingStreamResult<Written> {
        let id = self.id();
        let path = format!("container/{}", uuid_text(&id));
        let arch = ContainerBlueprint::new(ContainerKind::Tabs)
            .with_contents(
                children
                    .iter()
                    .map(|c| IncludedContent(c.0.as_str().into())),
            )
            .with_active_tab(ActiveTab(children[active].0.as_str().into()));
        self.rec.log(path.as_str(), &arch)?;
        Ok(Written(path))
    }
}

/// `8-4-4-4-12` lower-case hex, as uuids print.
fn uuid_text(b: &[u8; 16]) -> String {
    let hex: String = b.iter().map(|x| format!("{x:02x}")).collect();
    format!(
        "{}-{}-{}-{}-{}",
        &hex[0..8],
        &hex[8..12],
        &hex[12..16],
        &hex[16..20],
        &hex[20..32]
    )
}

/// The world view's range in its own frame: `world` with y flipped (see the module doc).
pub fn view_range(world: &Bounds) -> Range2D {
    Range2D {
        x_range: Range1D([world.x_min, world.x_max]),
        y_range: Range1D([-world.y_max, -world.y_min]),
    }
}

/// Sends the blueprint of `layout` to `rec` and makes it the active and default one.
pub fn send(rec: &RecordingStream, layout: &Layout) -> RecordingStreamResult<()> {
    let (bp, storage) = RecordingStreamBuilder::new(APP_ID)
        .recording_id(rerun::external::re_log_types::RecordingId::random())
        .blueprint()
        .memory()?;
    // the viewer identifies blueprint data by this timeline
    bp.set_time_sequence("blueprint", 0);
    let mut w = Writer {
        rec: bp.clone(),
        next_id: 0,
    };
    let bounds = VisualBounds2D::new(view_range(&layout.world));
    let world = w.view(
        "2D",
        "World (y up)",
        "/",
        &["+ /world/**"],
        &[("VisualBounds2D", &bounds)],
    )?;
    let errors = vec![
        w.time_series("Tracking error (m)", "/plots/tracking_error")?,
        w.time_series("Formation error (m)", "/plots/formation_error")?,
        w.time_series("Largest formation error (m)", "/plots/formation_error_max")?,
        w.time_series("Orientation error (rad)", "/plots/orientation_error")?,
    ];
    let errors = w.tabs(errors)?;
    let dynamics = vec![
        w.time_series_of(
            "Estimates and true parameters",
            "/plots",
            &["+ $origin/theta_hat/**", "+ $origin/theta_star/**"],
        )?,
        w.time_series("Control effort |τ| (N)", "/plots/control_effort")?,
        w.time_series("Lyapunov V", "/plots/lyapunov")?,
    ];
    let mut dynamics = dynamics;
    if !layout.law_state.is_empty() {
        let contents: Vec<String> = (layout.law_state.iter())
            .map(|name| format!("+ $origin/{name}/**"))
            .collect();
        let contents: Vec<&str> = contents.iter().map(String::as_str).collect();
        dynamics.push(w.time_series_of("Law state", "/plots", &contents)?);
    }
    // a law with state of its own opens on it: that is what its user wrote the law for
    let dynamics = if layout.law_state.is_empty() {
        w.tabs(dynamics)?
    } else {
        let last = dynamics.len() - 1;
        w.tabs_showing(dynamics, last)?
    };
    let mut last = vec![w.time_series("Clearance (m)", "/plots/clearance")?];
    if layout.deviation {
        last.push(w.time_series("Plant deviation (m)", "/plots/deviation")?);
    }
    last.push(w.view(
        "TextDocument",
        "Scenario",
        "/scenario",
        &["$origin/**"],
        &[],
    )?);
    let last = w.tabs(last)?;
    let (right, _) = w.container(ContainerKind::Vertical, vec![errors, dynamics, last], None)?;
    let (_, root) = w.container(
        ContainerKind::Horizontal,
        vec![world, right],
        Some(&[3.0, 2.0]),
    )?;
    bp.log(
        "viewport",
        &ViewportBlueprint::new().with_root_container(RootContainer(root.into())),
    )?;
    bp.log(
        "time_panel",
        &TimePanelBlueprint::new().with_timeline(TIMELINE),
    )?;
    let msgs = storage.take();
    let Some(id) = msgs.first().map(|m| m.store_id().clone()) else {
        return Ok(());
    };
    rec.send_blueprint(msgs, BlueprintActivationCommand::make_active(id));
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_print_as_uuids() {
        let mut w_id = [0u8; 16];
        w_id[15] = 1;
        w_id[6] = 0x40;
        w_id[8] = 0x80;
        assert_eq!(uuid_text(&w_id), "00000000-0000-4000-8000-000000000001");
    }

    #[test]
    fn the_view_range_is_the_world_flipped_in_y() {
        let b = Bounds {
            x_min: -1.0,
            x_max: 2.0,
            y_min: -0.5,
            y_max: 3.0,
        };
        let r = view_range(&b);
        assert_eq!(r.x_range.0, [-1.0, 2.0]);
        assert_eq!(r.y_range.0, [-3.0, 0.5]);
        assert!(b.contains(Vector2::new(0.0, 2.9)));
        assert!(!b.contains(Vector2::new(0.0, 3.1)));
    }
}
