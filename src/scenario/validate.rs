//! Validation: the parsed file, section by section, into the typed pieces of a [`Model`].

use nalgebra::Vector2;

use super::diagnostics::{Ctx, find_span};
use super::file::{self, IntegratorName, RobotKind, ScenarioFile};
use super::formation::expand_formation;
use super::references::reference_trajectory;
use super::{
    ATOL_RANGE, Avoidance, DEFAULT_RADIUS, DEFAULT_RTOL, Integrator, MAX_DT, MAX_DURATION,
    MAX_TOLERANCE_RANGE, MULTIPLE_TOL, Model, Origin, Overrides, PhysicsConfig, RTOL_RANGE,
    ScenarioError, StepBudgets, limits, vec2,
};
use crate::adaptation::{AdaptiveLaw, ParameterSet, Theta};
use crate::control::{AicardiGains, Body, Gains, RobotController, UnicycleLaw};
use crate::graph::{Graph, GraphError};
use crate::plant::ode::{Pair, Tolerance};
use crate::plant::{RobotModel, RobotState, UnicycleParams};
use crate::potential::PairPotential;
use crate::reference::VirtualLeaders;
use crate::shape::{BodyShape, Obstacle, ShapeKind};

/// Tolerance on (8) for leader pairs, m.
const COMPAT_TOL: f64 = 1e-9;

pub(super) fn whole_multiple(big: f64, small: f64) -> bool {
    let k = (big / small).round();
    k >= 1.0 && (big - k * small).abs() <= MULTIPLE_TOL * big.abs().max(small)
}

fn shape_kind(
    ctx: &Ctx,
    field: &str,
    s: &file::ShapeEntry,
) -> Result<(ShapeKind, Option<Vector2<f64>>), ScenarioError> {
    use file::ShapeEntry as S;
    Ok(match s {
        S::Disc { radius_m, offset_m } => (
            ShapeKind::Disc {
                radius: ctx.positive(&format!("{field}.radius_m"), *radius_m)?,
            },
            offset_m.map(vec2),
        ),
        S::Box {
            half_extents_m,
            offset_m,
        } => {
            ctx.positive(&format!("{field}.half_extents_m"), half_extents_m[0])?;
            ctx.positive(&format!("{field}.half_extents_m"), half_extents_m[1])?;
            (
                ShapeKind::Box {
                    half_extents: vec2(*half_extents_m),
                },
                offset_m.map(vec2),
            )
        }
        S::Capsule {
            half_length_m,
            radius_m,
            offset_m,
        } => (
            ShapeKind::Capsule {
                half_length: ctx.non_negative(&format!("{field}.half_length_m"), *half_length_m)?,
                radius: ctx.positive(&format!("{field}.radius_m"), *radius_m)?,
            },
            offset_m.map(vec2),
        ),
        S::Polygon { vertices_m } => {
            let v: Vec<_> = vertices_m.iter().map(|&p| vec2(p)).collect();
            if v.len() < 3 {
                return Err(ctx.err(
                    &format!("{field}.vertices_m"),
                    "a polygon needs at least 3 vertices",
                ));
            }
            // convex and counter-clockwise: every turn is a left turn
            for k in 0..v.len() {
                let (a, b, c) = (v[k], v[(k + 1) % v.len()], v[(k + 2) % v.len()]);
                let cross = (b - a).perp(&(c - b));
                if cross <= 0.0 {
                    return Err(ctx.err(
                        &format!("{field}.vertices_m"),
                        format!("vertices must form a convex polygon listed counter-clockwise; the turn at vertex {} is not a left turn", (k + 1) % v.len()),
                    ));
                }
            }
            (ShapeKind::Polygon { vertices: v }, None)
        }
    })
}

/// The file, section by section, into a [`Model`]. The sections are checked in this order, so
/// the first refusal of a file with several faults does not depend on how the code is cut.
pub(super) fn validate(
    file: ScenarioFile,
    ctx: &Ctx,
    ov: &Overrides,
) -> Result<Model, ScenarioError> {
    // a [formation] becomes the robots, graph and leaders it stands for; the model keeps the
    // file as written
    let expanded = expand_formation(ctx, &file)?;
    let f = expanded.as_ref().unwrap_or(&file);
    let name = name(ctx, f)?;
    let time = simulation(ctx, f, ov)?;
    let integrator = integrator(ctx, &f.simulation, ov)?;
    let control_period = control_period(ctx, f, ov)?;
    let robots = robots(ctx, f)?;
    let n = robots.models.len();
    let (graph, explicit) = graph(ctx, f, n)?;
    let edge_potentials = potential(ctx, &f.potential, &graph)?;
    let law = controller(ctx, &f.controller, robots.unicycle.as_ref())?;
    let adaptation = adaptation(ctx, f, &robots)?;
    let leaders = leaders(ctx, f, &graph, explicit)?;
    let controllers: Vec<RobotController> = leaders
        .leader_of
        .iter()
        .map(|l| RobotController {
            is_leader: l.is_some(),
            ..law.clone()
        })
        .collect();
    let physics = physics(ctx, &f.physics, control_period)?;
    let obstacles = obstacles(ctx, &f.obstacles, n)?;
    let avoidance = avoidance(ctx, &f.avoidance)?;
    let safety = match &f.safety {
        Some(s) => {
            let scene = Scene {
                shape: &robots.shape,
                half_track: robots.unicycle.as_ref().map(|u| u.half_track),
                robots: n,
                obstacles: !obstacles.is_empty(),
                duration: time.duration,
                dt: time.dt,
                control_period,
            };
            Some(safety(ctx, s, &scene)?)
        }
        None => None,
    };
    // [safety] filter = "cbf": the paper's kinematic part through the filter (crate::safety)
    let filtered = match &safety {
        Some(
            s @ crate::safety::Safety {
                filter: crate::safety::Filter::Cbf(_),
                ..
            },
        ) => (controllers.iter())
            .map(|c: &RobotController| {
                let law = crate::safety::PaperKinematic(c.clone());
                crate::safety::Guarded::new(law, c.body, c.gains.k_d, s.filter)
            })
            .collect(),
        _ => Vec::new(),
    };
    let model = Model {
        name,
        source: ctx.file.to_path_buf(),
        kind: f.robot.kind,
        shapes: vec![robots.shape; n],
        robots: robots.models,
        initial: robots.initial,
        theta_hat0: robots.theta_hat0,
        graph,
        edge_potentials,
        controllers,
        adaptation,
        leaders: leaders.leaders,
        leader_robots: leaders.leader_robots,
        leader_of: leaders.leader_of,
        duration: time.duration,
        dt: time.dt,
        budgets: time.budgets,
        integrator,
        output_every: time.output_every,
        physics,
        obstacles,
        avoidance,
        safety,
        filtered,
        file,
        origin: Origin::default(),
    };
    check_initial_state(ctx, &model)?;
    check_start_overlaps(ctx, &model)?;
    if !model.graph.edges().is_empty() {
        check_close_pairs(
            ctx,
            &model,
            "avoidance.robot_cutoff_m",
            model.avoidance.robot_cutoff,
            model.avoidance.robot_cutoff,
            limits::MAX_CLOSE_PAIRS,
            "and every one is evaluated at every step (limits::MAX_CLOSE_PAIRS); a cutoff of a few spacings is what the repulsion needs",
        )?;
    }
    if let Some(crate::safety::Safety {
        filter: crate::safety::Filter::Cbf(cbf),
        ..
    }) = model.safety
    {
        // the filter senses between shapes: centres within the radius and two bounding radii
        let reach = model
            .shapes
            .iter()
            .map(|s| s.kind.bounding_radius() + s.offset.norm());
        let reach = reach.fold(0.0, f64::max);
        check_close_pairs(
            ctx,
            &model,
            "safety.sensing_radius_m",
            cbf.sensing_radius,
            cbf.sensing_radius + 2.0 * reach,
            limits::MAX_SENSED_PAIRS,
            "measured between their shapes; each is a constraint of both robots' CBF programs at every evaluation, and the cost per pair grows with the radius (limits::MAX_SENSED_PAIRS); a radius of a few safety distances is what the filter needs",
        )?;
    }
    Ok(model)
}

/// `name`: the output folder's name, by default the file's stem.
fn name(ctx: &Ctx, f: &ScenarioFile) -> Result<String, ScenarioError> {
    Ok(match &f.name {
        Some(n) if n.trim().is_empty() => return Err(ctx.err("name", "must not be empty")),
        Some(n) if matches!(n.trim(), "." | "..") || n.contains('\0') => {
            return Err(ctx.err(
                "name",
                format!("is `{n}`; it names the output folder out/<name>, so it must be a plain folder name"),
            ));
        }
        Some(n) if n.contains(['/', '\\']) => {
            return Err(ctx.err(
                "name",
                "must not contain path separators (it names the output folder)",
            ));
        }
        Some(n) => n.clone(),
        None => ctx.file.file_stem().map_or_else(
            || "scenario".to_string(),
            |s| s.to_string_lossy().into_owned(),
        ),
    })
}

/// The time settings of a run, after validation.
struct Timing {
    duration: f64,
    dt: f64,
    output_every: f64,
    /// The refusals of each step's count, given when a plant that takes it is chosen.
    budgets: StepBudgets,
}

/// `[simulation]` times and the physics plant's step: positive, in range, and each a whole
/// multiple of the next finer one.
fn simulation(ctx: &Ctx, f: &ScenarioFile, ov: &Overrides) -> Result<Timing, ScenarioError> {
    let sim = &f.simulation;
    let dur_flag = ov.duration_secs.map(|_| "--duration");
    let dt_flag = ov.ideal_dt().map(|_| "--dt");
    let pdt_flag = ov.physics_flag();
    // NaN can come from the command line
    if sim.duration_secs.is_nan() || sim.duration_secs <= 0.0 {
        return Err(ctx.err_flag(
            "simulation.duration_secs",
            dur_flag,
            format!("is {} s; it must be > 0", sim.duration_secs),
        ));
    }
    if sim.duration_secs > MAX_DURATION {
        return Err(ctx.err_flag(
            "simulation.duration_secs",
            dur_flag,
            format!(
                "is {} s; more than {MAX_DURATION:e} s is not a sensible run",
                sim.duration_secs
            ),
        ));
    }
    if sim.output_every_secs <= 0.0 || sim.output_every_secs > sim.duration_secs {
        return Err(ctx.err(
            "simulation.output_every_secs",
            format!(
                "is {} s; it must be > 0 and at most the duration ({} s)",
                sim.output_every_secs, sim.duration_secs
            ),
        ));
    }
    let mut budgets = StepBudgets::default();
    for (field, flag, dt) in [
        ("simulation.dt_secs", dt_flag, sim.dt_secs),
        ("physics.dt_secs", pdt_flag, f.physics.dt_secs),
    ] {
        if dt.is_nan() || dt <= 0.0 {
            return Err(ctx.err_flag(field, flag, format!("is {dt} s; a step must be > 0")));
        }
        if dt > MAX_DT {
            return Err(ctx.err_flag(
                field,
                flag,
                format!("is {dt} s; steps above {MAX_DT} s are absurd for these dynamics"),
            ));
        }
        let refused = limits::step_budget(sim.duration_secs, dt, f.robots.len())
            .map(|reason| ctx.err_flag(field, flag, reason));
        if field == "physics.dt_secs" {
            budgets.physics = refused;
        } else {
            budgets.simulation = refused;
        }
        if !whole_multiple(sim.output_every_secs, dt) {
            return Err(match flag {
                Some(_) => ctx.err_flag(field, flag, format!("is {dt} s, but the output interval simulation.output_every_secs = {} s is not a whole multiple of it", sim.output_every_secs)),
                None => ctx.err("simulation.output_every_secs", format!("is {} s, not a whole multiple of the step {field} = {dt} s", sim.output_every_secs)),
            });
        }
    }
    if !whole_multiple(sim.duration_secs, sim.dt_secs) {
        return Err(ctx.err_flag(
            "simulation.duration_secs",
            dur_flag.or(dt_flag),
            format!(
                "is {} s, not a whole multiple of the step {} s",
                sim.duration_secs, sim.dt_secs
            ),
        ));
    }
    Ok(Timing {
        duration: sim.duration_secs,
        dt: sim.dt_secs,
        output_every: sim.output_every_secs,
        budgets,
    })
}

/// The physics plant's control period, s: a whole multiple of its step that divides the output
/// interval (the steps themselves are checked by [`simulation`]).
fn control_period(ctx: &Ctx, f: &ScenarioFile, ov: &Overrides) -> Result<f64, ScenarioError> {
    let sim = &f.simulation;
    let control_period = f.physics.control_period_secs.unwrap_or(f.physics.dt_secs);
    // a scaled step scales a written control period with it
    let cp_flag = ov
        .physics_step_factor
        .and(f.physics.control_period_secs)
        .map(|_| "--dt-sweep");
    if !whole_multiple(control_period, f.physics.dt_secs) {
        return Err(ctx.err_flag("physics.control_period_secs", cp_flag, format!("is {control_period} s; it must be a whole multiple (≥ 1) of physics.dt_secs = {} s", f.physics.dt_secs)));
    }
    if !whole_multiple(sim.output_every_secs, control_period) {
        return Err(ctx.err_flag(
            "physics.control_period_secs",
            cp_flag,
            format!(
                "is {control_period} s, but the output interval {} s is not a whole multiple of it",
                sim.output_every_secs
            ),
        ));
    }
    Ok(control_period)
}

/// The robots after validation: their models, shape, initial states and estimates.
struct Robots {
    /// The unicycle's parameters (`None` for point masses).
    unicycle: Option<UnicycleParams>,
    /// Parameters in `θ` (3 for a unicycle, 1 for a point mass).
    n_params: usize,
    models: Vec<RobotModel>,
    /// Every robot's collision shape.
    shape: BodyShape,
    initial: Vec<RobotState>,
    theta_hat0: Vec<Theta>,
}

/// `v` as a `θ` of `n_params` parameters.
fn theta_from(ctx: &Ctx, field: &str, v: &[f64], n_params: usize) -> Result<Theta, ScenarioError> {
    if v.len() != n_params {
        return Err(ctx.err(
            field,
            format!(
                "has {} values; a {} has {n_params} parameter(s) ({})",
                v.len(),
                if n_params == 3 {
                    "unicycle"
                } else {
                    "point mass"
                },
                if n_params == 3 { "m11, m12, c" } else { "m" }
            ),
        ));
    }
    let mut t = Theta::zeros();
    t.as_mut_slice()[..n_params].copy_from_slice(v);
    Ok(t)
}

/// `[robot]` and `[[robots]]` (as written or generated by a formation).
fn robots(ctx: &Ctx, f: &ScenarioFile) -> Result<Robots, ScenarioError> {
    let n = f.robots.len();
    if n == 0 {
        return Err(ctx.err(
            "robots",
            "there must be at least one robot ([[robots]] entries, or a [formation])",
        ));
    }
    if n > limits::MAX_ROBOTS {
        return Err(ctx.err(
            "robots",
            format!(
                "has {n} robots; at most {} are accepted (limits::MAX_ROBOTS)",
                limits::MAX_ROBOTS
            ),
        ));
    }
    let r = &f.robot;
    ctx.mass("robot.mass_kg", r.mass_kg)?;
    let default_shape_offset;
    let unicycle = match r.kind {
        RobotKind::Unicycle => {
            let need = |v: Option<f64>, key: &str| {
                v.ok_or_else(|| ctx.err(&format!("robot.{key}"), "is missing; a unicycle needs it"))
            };
            let p = UnicycleParams {
                mass: r.mass_kg,
                yaw_inertia_com: ctx.positive(
                    "robot.yaw_inertia_com_kgm2",
                    need(r.yaw_inertia_com_kgm2, "yaw_inertia_com_kgm2")?,
                )?,
                com_offset: need(r.com_offset_m, "com_offset_m")?,
                half_track: ctx
                    .positive("robot.half_track_m", need(r.half_track_m, "half_track_m")?)?,
            };
            default_shape_offset = Vector2::new(p.com_offset, 0.0);
            Some(p)
        }
        RobotKind::PointMass => {
            for (v, key) in [
                (r.yaw_inertia_com_kgm2, "yaw_inertia_com_kgm2"),
                (r.com_offset_m, "com_offset_m"),
                (r.half_track_m, "half_track_m"),
            ] {
                if v.is_some() {
                    return Err(ctx.err(
                        &format!("robot.{key}"),
                        "only unicycles have this; remove it for point masses",
                    ));
                }
            }
            default_shape_offset = Vector2::zeros();
            None
        }
    };
    let (shape_kind_, shape_offset) = match &r.shape {
        Some(s) => shape_kind(ctx, "robot.shape", s)?,
        None => (
            ShapeKind::Disc {
                radius: DEFAULT_RADIUS,
            },
            None,
        ),
    };
    let shape = BodyShape {
        kind: shape_kind_,
        offset: shape_offset.unwrap_or(default_shape_offset),
        angle: 0.0,
    };
    let n_params = if unicycle.is_some() { 3 } else { 1 };
    let theta_default = theta_from(
        ctx,
        "adaptation.theta_hat0",
        &f.adaptation.theta_hat0,
        n_params,
    )?;
    let mut models = Vec::with_capacity(n);
    let mut initial = Vec::with_capacity(n);
    let mut theta_hat0 = Vec::with_capacity(n);
    for (i, e) in f.robots.iter().enumerate() {
        let base = format!("robots[{i}]");
        let model = match (unicycle, e.mass_kg) {
            (Some(_), Some(_)) => return Err(ctx.err(&format!("{base}.mass_kg"), "per-robot mass is for point masses; a unicycle's mass properties come from [robot]")),
            (Some(p), None) => RobotModel::Unicycle(p),
            (None, m) => RobotModel::PointMass { mass: ctx.mass(&format!("{base}.mass_kg"), m.unwrap_or(r.mass_kg))? },
        };
        let want = if unicycle.is_some() { 3 } else { 2 };
        if e.pose.len() != want {
            return Err(ctx.err(
                &format!("{base}.pose"),
                format!(
                    "has {} values; expected {want} ({})",
                    e.pose.len(),
                    if want == 3 {
                        "x m, y m, psi rad"
                    } else {
                        "x m, y m"
                    }
                ),
            ));
        }
        let v = e.velocity.map(vec2).unwrap_or_default();
        let state = match model {
            RobotModel::Unicycle(p) => RobotState {
                position: Vector2::new(e.pose[0], e.pose[1]),
                heading: e.pose[2],
                // velocity = (u, ω) → ν = (u + bω, u − bω)
                nu: Vector2::new(v.x + p.half_track * v.y, v.x - p.half_track * v.y),
            },
            RobotModel::PointMass { .. } => RobotState {
                position: Vector2::new(e.pose[0], e.pose[1]),
                heading: 0.0,
                nu: v,
            },
        };
        let th = match &e.theta_hat0 {
            Some(t) => theta_from(ctx, &format!("{base}.theta_hat0"), t, n_params)?,
            None => theta_default,
        };
        models.push(model);
        initial.push(state);
        theta_hat0.push(th);
    }
    // coincident robots have no direction between them (the potentials' gradients and the
    // formation generator refuse them too)
    {
        let key = |i: usize| (initial[i].position.x, initial[i].position.y);
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&a, &b| {
            key(a)
                .partial_cmp(&key(b))
                .unwrap_or(std::cmp::Ordering::Equal)
        });
        if let Some(w) = order.windows(2).find(|w| key(w[0]) == key(w[1])) {
            let (a, b) = (w[0].min(w[1]), w[0].max(w[1]));
            return Err(ctx.err(
                &format!("robots[{b}].pose"),
                format!(
                    "puts robot {b} on robot {a} (both at ({}, {})); robots must start apart",
                    key(a).0,
                    key(a).1
                ),
            ));
        }
    }
    Ok(Robots {
        unicycle,
        n_params,
        models,
        shape,
        initial,
        theta_hat0,
    })
}

/// `[graph]` for `n` robots, and whether it lists its edges (messages then name an edge).
fn graph(ctx: &Ctx, f: &ScenarioFile, n: usize) -> Result<(Graph, bool), ScenarioError> {
    let Some(graph_section) = &f.graph else {
        return Err(ctx.err(
            "graph",
            "missing field `graph`: give a [graph] section (or a [formation] instead of [[robots]] and [graph])",
        ));
    };
    let edge_count = match graph_section {
        file::GraphSection::Complete { .. } => n * (n - 1) / 2,
        file::GraphSection::Ring { .. } | file::GraphSection::Path { .. } => n,
        file::GraphSection::Edges { edges } => edges.len(),
    };
    if edge_count > limits::MAX_EDGES {
        return Err(ctx.err(
            "graph",
            format!(
                "has {edge_count} edges; at most {} are accepted (limits::MAX_EDGES), so a complete graph can join at most 2,000 robots",
                limits::MAX_EDGES
            ),
        ));
    }
    let edges: Vec<(usize, usize, f64)> = match graph_section {
        file::GraphSection::Complete { spacing_m } => (0..n)
            .flat_map(|i| (i + 1..n).map(move |j| (i, j, *spacing_m)))
            .collect(),
        file::GraphSection::Ring { spacing_m } => {
            let mut e: Vec<_> = (0..n.saturating_sub(1))
                .map(|i| (i, i + 1, *spacing_m))
                .collect();
            if n > 2 {
                e.push((n - 1, 0, *spacing_m));
            }
            e
        }
        file::GraphSection::Path { spacing_m } => (0..n.saturating_sub(1))
            .map(|i| (i, i + 1, *spacing_m))
            .collect(),
        file::GraphSection::Edges { edges } => {
            edges.iter().map(|e| (e.i, e.j, e.spacing_m)).collect()
        }
    };
    let explicit = matches!(graph_section, file::GraphSection::Edges { .. });
    let graph = if f.references.is_empty() {
        Graph::new(n, &edges)
    } else {
        Graph::with_components(n, &edges)
    };
    let graph = graph.map_err(|e| {
        let field = match &e {
            GraphError::NoSuchRobot { edge, .. }
            | GraphError::SelfLoop { edge, .. }
            | GraphError::Duplicate { edge, .. }
            | GraphError::BadSpacing { edge, .. } => {
                if explicit {
                    format!("graph.edges[{edge}]")
                } else {
                    "graph.spacing_m".to_string()
                }
            }
            GraphError::Disconnected { .. } if explicit => "graph.edges".to_string(),
            GraphError::Disconnected { .. } => "graph".to_string(),
        };
        let reason = match &e {
            GraphError::NoSuchRobot {
                edge, i, j, missing, ..
            } => format!(
                "edge {edge} ({i}–{j}) names robot {missing}, which does not exist: there are {n} robots (indices 0 to {})",
                n - 1
            ),
            GraphError::Duplicate { .. } => format!(
                "{e}; edges are undirected, so each pair of robots may appear only once"
            ),
            _ => e.to_string(),
        };
        ctx.err(&field, reason)
    })?;
    if n > 1 && graph.edges().is_empty() {
        return Err(ctx.err("graph", "has no edges"));
    }
    Ok((graph, explicit))
}

/// `[potential]`: `J_ij` of each edge of `graph`.
fn potential(
    ctx: &Ctx,
    p: &file::PotentialSection,
    graph: &Graph,
) -> Result<Vec<PairPotential>, ScenarioError> {
    Ok(match p {
        file::PotentialSection::Paper {
            attraction,
            repulsion,
        } => {
            ctx.positive("potential.attraction", *attraction)?;
            if *repulsion <= *attraction {
                return Err(ctx.err("potential.repulsion", format!("is {repulsion}; it must exceed potential.attraction = {attraction} so that c = d²/ln(b/a) is positive")));
            }
            graph
                .edges()
                .iter()
                .map(|e| PairPotential::paper(*attraction, *repulsion, e.spacing))
                .collect()
        }
        file::PotentialSection::Barrier { gain } => {
            ctx.positive("potential.gain", *gain)?;
            graph
                .edges()
                .iter()
                .map(|e| PairPotential::Barrier {
                    gain: *gain,
                    spacing: e.spacing,
                })
                .collect()
        }
    })
}

/// `[controller]`: the law every robot runs (as a follower; leaders are marked later).
fn controller(
    ctx: &Ctx,
    c: &file::ControllerSection,
    unicycle: Option<&UnicycleParams>,
) -> Result<RobotController, ScenarioError> {
    let (k_w, k_r) = match unicycle {
        Some(_) => (
            ctx.positive(
                "controller.k_w",
                c.k_w.ok_or_else(|| {
                    ctx.err("controller.k_w", "is missing; the unicycle law needs it")
                })?,
            )?,
            ctx.positive(
                "controller.k_r",
                c.k_r.ok_or_else(|| {
                    ctx.err("controller.k_r", "is missing; the unicycle law needs it")
                })?,
            )?,
        ),
        None => {
            for (v, key) in [(c.k_w, "k_w"), (c.k_r, "k_r")] {
                if v.is_some() {
                    return Err(ctx.err(
                        &format!("controller.{key}"),
                        "only the unicycle law has this gain; remove it for point masses",
                    ));
                }
            }
            (0.0, 0.0)
        }
    };
    let gains = Gains {
        k_d: ctx.positive("controller.k_d", c.k_d)?,
        k_f: ctx.positive("controller.k_f", c.k_f)?,
        k_w,
        k_r,
    };
    let body = match unicycle {
        Some(p) => Body::Unicycle {
            half_track: p.half_track,
        },
        None => Body::PointMass,
    };
    Ok(RobotController {
        body,
        gains,
        variant: c.variant,
        is_leader: false,
        unicycle_law: unicycle_law(ctx, c, unicycle.is_some())?,
    })
}

/// `controller.unicycle_law` and the `aicardi_*` gains.
fn unicycle_law(
    ctx: &Ctx,
    c: &file::ControllerSection,
    unicycle: bool,
) -> Result<UnicycleLaw, ScenarioError> {
    let gains = [
        (c.aicardi_gamma, "aicardi_gamma"),
        (c.aicardi_k, "aicardi_k"),
        (c.aicardi_h, "aicardi_h"),
        (c.aicardi_lateral_m, "aicardi_lateral_m"),
    ];
    match c.unicycle_law {
        Some(file::UnicycleLawKind::Aicardi) => {
            if !unicycle {
                return Err(ctx.err(
                    "controller.unicycle_law",
                    "is \"aicardi\", a law for unicycles; point masses reach a pose with the paper's law (remove it)",
                ));
            }
            let d = AicardiGains::default();
            let [gamma, k, h] = [(0, d.gamma), (1, d.k), (2, d.h)].map(|(i, def)| {
                let (v, key) = gains[i];
                ctx.positive(&format!("controller.{key}"), v.unwrap_or(def))
            });
            let lateral = match c.aicardi_lateral_m {
                Some(v) => Some(ctx.positive("controller.aicardi_lateral_m", v)?),
                None => None,
            };
            Ok(UnicycleLaw::Aicardi(AicardiGains {
                gamma: gamma?,
                k: k?,
                h: h?,
                lateral,
            }))
        }
        Some(file::UnicycleLawKind::Paper) | None => {
            if let Some((_, key)) = gains.iter().find(|(v, _)| v.is_some()) {
                return Err(ctx.err(
                    &format!("controller.{key}"),
                    "is a gain of unicycle_law = \"aicardi\"; set that law or remove the gain",
                ));
            }
            if c.unicycle_law.is_some() && !unicycle {
                return Err(ctx.err(
                    "controller.unicycle_law",
                    "chooses the law of unicycles; remove it for point masses",
                ));
            }
            Ok(UnicycleLaw::Paper)
        }
    }
}

/// `[adaptation]`: the gains and the projection ball, which must hold every robot's `θ*`
/// and `θ̂(0)`.
fn adaptation(ctx: &Ctx, f: &ScenarioFile, robots: &Robots) -> Result<AdaptiveLaw, ScenarioError> {
    let a = &f.adaptation;
    let n_params = robots.n_params;
    let gamma = match &a.gamma {
        file::ScalarOrVec::Scalar(g) => {
            ctx.positive("adaptation.gamma", *g)?;
            let mut v = Theta::zeros();
            v.as_mut_slice()[..n_params].fill(*g);
            v
        }
        file::ScalarOrVec::Vec(g) => {
            let mut v = theta_from(ctx, "adaptation.gamma", g, n_params)?;
            for k in 0..n_params {
                v[k] = ctx.positive(&format!("adaptation.gamma[{k}]"), v[k])?;
            }
            v
        }
    };
    ctx.positive("adaptation.bound", a.bound)?;
    for (i, m) in robots.models.iter().enumerate() {
        let ts = m.theta_star().norm();
        if a.bound <= ts {
            return Err(ctx.err(
                "adaptation.bound",
                format!(
                    "is {}; (16) needs M_θ > |θ*|, and robot {i} has |θ*| = {ts:.6}",
                    a.bound
                ),
            ));
        }
        let th = robots.theta_hat0[i];
        if th.norm() > a.bound {
            let field = theta_hat0_field(f, i);
            return Err(ctx.err(
                &field,
                format!(
                    "|θ̂(0)| = {:.6} lies outside the projection ball |θ̂| ≤ M_θ = {}",
                    th.norm(),
                    a.bound
                ),
            ));
        }
    }
    let set = parameter_set(ctx, f, robots)?;
    let dead_zone = match a.dead_zone_mps {
        Some(d) => ctx.non_negative("adaptation.dead_zone_mps", d)?,
        None => 0.0,
    };
    Ok(AdaptiveLaw {
        gamma,
        bound: a.bound,
        enabled: a.enabled,
        set,
        dead_zone,
    })
}

/// Where robot `i`'s `θ̂(0)` is written: its own entry, else `[adaptation]`.
fn theta_hat0_field(f: &ScenarioFile, i: usize) -> String {
    if f.robots[i].theta_hat0.is_some() {
        format!("robots[{i}].theta_hat0")
    } else {
        "adaptation.theta_hat0".into()
    }
}

/// `[adaptation] theta_min` and `theta_max`: the box `θ̂` is kept in, which must hold every
/// robot's `θ*` (else the projection would keep the estimate from the truth) and `θ̂(0)`.
fn parameter_set(
    ctx: &Ctx,
    f: &ScenarioFile,
    robots: &Robots,
) -> Result<ParameterSet, ScenarioError> {
    let a = &f.adaptation;
    let (min, max) = match (&a.theta_min, &a.theta_max) {
        (None, None) => return Ok(ParameterSet::Ball),
        (Some(lo), Some(hi)) => (
            theta_from(ctx, "adaptation.theta_min", lo, robots.n_params)?,
            theta_from(ctx, "adaptation.theta_max", hi, robots.n_params)?,
        ),
        (Some(_), None) => {
            return Err(ctx.err(
                "adaptation.theta_min",
                "is given without adaptation.theta_max; a box needs both corners",
            ));
        }
        (None, Some(_)) => {
            return Err(ctx.err(
                "adaptation.theta_max",
                "is given without adaptation.theta_min; a box needs both corners",
            ));
        }
    };
    for k in 0..robots.n_params {
        if min[k] >= max[k] {
            return Err(ctx.err(
                &format!("adaptation.theta_max[{k}]"),
                format!(
                    "is {}, not above theta_min[{k}] = {}; the box must have room in every slot",
                    max[k], min[k]
                ),
            ));
        }
    }
    let outside = |t: &Theta| (0..robots.n_params).find(|&k| t[k] < min[k] || t[k] > max[k]);
    for (i, m) in robots.models.iter().enumerate() {
        let ts = m.theta_star();
        if let Some(k) = outside(&ts) {
            return Err(ctx.err(
                &format!("adaptation.theta_min[{k}]"),
                format!(
                    "the box [{}, {}] of slot {k} leaves out robot {i}'s true θ*[{k}] = {:.6}; the projection must keep the truth inside its set",
                    min[k], max[k], ts[k]
                ),
            ));
        }
        let th = robots.theta_hat0[i];
        if let Some(k) = outside(&th) {
            let field = theta_hat0_field(f, i);
            return Err(ctx.err(
                &field,
                format!("θ̂(0)[{k}] = {} lies outside the box [{}, {}] of adaptation.theta_min/theta_max", th[k], min[k], max[k]),
            ));
        }
    }
    Ok(ParameterSet::Box { min, max })
}

/// The virtual leaders and which robot tracks which.
struct Leaders {
    leaders: VirtualLeaders,
    leader_robots: Vec<usize>,
    leader_of: Vec<Option<usize>>,
}

/// `[reference]`, `[references]` and `[[leaders]]`: the virtual leaders, the robots that track
/// them, and (8) on every edge between two leaders of one reference.
fn leaders(
    ctx: &Ctx,
    f: &ScenarioFile,
    graph: &Graph,
    explicit: bool,
) -> Result<Leaders, ScenarioError> {
    let n = f.robots.len();
    // --- references
    let mut trajectories = vec![reference_trajectory(ctx, "reference", &f.reference)?];
    let mut reference_names: Vec<&str> = vec!["reference"];
    for (name, r) in &f.references {
        trajectories.push(reference_trajectory(ctx, &format!("references.{name}"), r)?);
        reference_names.push(name);
    }

    // --- leaders
    if f.leaders.is_empty() {
        // absent (now that it has a default) or `leaders = []`
        let absent = find_span(ctx.doc, "leaders").is_none();
        return Err(ctx.err(
            "leaders",
            if absent {
                "missing field `leaders`: at least one leader is needed ([[leaders]] with robot = index)"
            } else {
                "at least one leader is needed ([[leaders]] with robot = index)"
            },
        ));
    }
    if f.leaders.len() > n {
        return Err(ctx.err(
            "leaders",
            format!(
                "{} leaders for {n} robots; there can be at most one per robot (m ≤ N)",
                f.leaders.len()
            ),
        ));
    }
    let mut leader_of = vec![None; n];
    let mut leader_robots = Vec::new();
    let mut offsets = Vec::new();
    let mut family = Vec::new();
    for (k, l) in f.leaders.iter().enumerate() {
        if l.robot >= n {
            return Err(ctx.err(
                &format!("leaders[{k}].robot"),
                format!(
                    "is {}, which does not exist: there are {n} robots (indices 0 to {})",
                    l.robot,
                    n - 1
                ),
            ));
        }
        if let Some(prev) = leader_of[l.robot] {
            return Err(ctx.err(
                &format!("leaders[{k}].robot"),
                format!(
                    "robot {} already tracks virtual leader {}",
                    l.robot,
                    prev + 1
                ),
            ));
        }
        leader_of[l.robot] = Some(k);
        leader_robots.push(l.robot);
        offsets.push(vec2(l.offset_m));
        family.push(match &l.reference {
            None => 0,
            Some(name) => reference_names
                .iter()
                .position(|n| n == name)
                .filter(|&p| p > 0)
                .ok_or_else(|| {
                    ctx.err(
                        &format!("leaders[{k}].reference"),
                        format!(
                            "names `{name}`, but [references] has {}",
                            if f.references.is_empty() {
                                "no entries".to_string()
                            } else {
                                f.references
                                    .keys()
                                    .map(|k| format!("`{k}`"))
                                    .collect::<Vec<_>>()
                                    .join(", ")
                            }
                        ),
                    )
                })?,
        });
    }
    // several references make several formations: each connected part of the graph needs a leader
    if trajectories.len() > 1 {
        let comp = graph.components();
        let n_comp = comp.iter().copied().max().map_or(0, |c| c + 1);
        for c in 0..n_comp {
            if !leader_robots.iter().any(|&r| comp[r] == c) {
                let members: Vec<usize> = (0..n).filter(|&i| comp[i] == c).collect();
                return Err(ctx.err("graph", format!("robots {members:?} are connected to no leader: with several references, every part of the graph needs a leader")));
            }
        }
    }
    // (8): an edge between two leaders must match their virtual leaders' distance
    for (ei, e) in graph.edges().iter().enumerate() {
        if let (Some(a), Some(b)) = (leader_of[e.i], leader_of[e.j])
            && family[a] == family[b]
        {
            let dist = (offsets[a] - offsets[b]).norm();
            if (dist - e.spacing).abs() > COMPAT_TOL * (1.0 + e.spacing) {
                let (a, b) = (a.min(b), a.max(b));
                let edge = if explicit {
                    format!("graph.edges[{ei}]")
                } else {
                    "graph.spacing_m".to_string()
                };
                let round = |x: f64| (x * 1e9).round() / 1e9;
                return Err(ctx.err(&format!("leaders[{b}].offset_m"), format!(
                    "incompatible with the graph: robots {} and {} both lead and are neighbours, so (8) needs their virtual leaders d_ij = {} m apart ({edge}), but leaders[{a}].offset_m and leaders[{b}].offset_m put them {} m apart",
                    e.i, e.j, e.spacing, round(dist))));
            }
        }
    }

    Ok(Leaders {
        leaders: VirtualLeaders {
            trajectories,
            family,
            offsets,
        },
        leader_robots,
        leader_of,
    })
}

/// `[physics]`: the physics plant's step, contacts, disturbances, and its control period
/// (checked by [`control_period`]).
fn physics(
    ctx: &Ctx,
    p: &file::PhysicsSection,
    control_period: f64,
) -> Result<PhysicsConfig, ScenarioError> {
    ctx.non_negative("physics.friction", p.friction)?;
    if !(0.0..=1.0).contains(&p.restitution) {
        return Err(ctx.err(
            "physics.restitution",
            format!("is {}; it must lie in [0, 1]", p.restitution),
        ));
    }
    if let Some(l) = p.traction_limit_n {
        ctx.positive("physics.traction_limit_n", l)?;
    }
    let slip = match &p.slip {
        Some(s) => Some((
            ctx.positive("physics.slip.mu", s.mu)?,
            ctx.positive("physics.slip.gravity_mps2", s.gravity_mps2)?,
        )),
        None => None,
    };
    let noise = match &p.sensor_noise {
        Some(s) => Some((
            ctx.non_negative("physics.sensor_noise.position_m", s.position_m)?,
            ctx.non_negative("physics.sensor_noise.heading_rad", s.heading_rad)?,
            ctx.non_negative("physics.sensor_noise.velocity_mps", s.velocity_mps)?,
            s.seed,
        )),
        None => None,
    };
    Ok(PhysicsConfig {
        dt: p.dt_secs,
        steps_per_control: (control_period / p.dt_secs).round() as usize,
        friction: p.friction,
        restitution: p.restitution,
        traction_limit: p.traction_limit_n,
        slip,
        noise,
        concurrent_control: p.concurrent_control,
    })
}

/// `[[obstacles]]` for `n` robots.
fn obstacles(
    ctx: &Ctx,
    list: &[file::ObstacleEntry],
    n: usize,
) -> Result<Vec<Obstacle>, ScenarioError> {
    if list.len().saturating_mul(n) > limits::MAX_OBSTACLE_PAIRS {
        return Err(ctx.err(
            "obstacles",
            format!(
                "has {} obstacles for {n} robots; at most {} obstacle-robot pairs are accepted (limits::MAX_OBSTACLE_PAIRS)",
                list.len(),
                limits::MAX_OBSTACLE_PAIRS
            ),
        ));
    }
    let mut obstacles = Vec::with_capacity(list.len());
    for (k, o) in list.iter().enumerate() {
        let (kind, off) = shape_kind(ctx, &format!("obstacles[{k}].shape"), &o.shape)?;
        if off.is_some() {
            return Err(ctx.err(
                &format!("obstacles[{k}].shape.offset_m"),
                "obstacles are placed with position_m; offset_m is for robot shapes",
            ));
        }
        obstacles.push(Obstacle {
            name: o.name.clone().unwrap_or_else(|| format!("obstacle{k}")),
            kind,
            position: vec2(o.position_m),
            angle: o.angle_rad,
        });
    }
    Ok(obstacles)
}

/// What `[safety]` is checked against: the robots, the obstacles and the steps.
struct Scene<'a> {
    shape: &'a BodyShape,
    /// `b` of the unicycles (`None`: point masses).
    half_track: Option<f64>,
    robots: usize,
    obstacles: bool,
    duration: f64,
    /// `simulation.dt_secs`, s.
    dt: f64,
    /// The physics plant's control period, s.
    control_period: f64,
}

/// `[safety]` (see [`crate::safety`]).
fn safety(
    ctx: &Ctx,
    s: &file::SafetySection,
    scene: &Scene<'_>,
) -> Result<crate::safety::Safety, ScenarioError> {
    let (shape, duration) = (scene.shape, scene.duration);
    use crate::safety::{CbfConfig, ClassK, Filter, Safety};
    let finite_positive = |field: &str, v: f64| {
        if v.is_finite() {
            ctx.positive(field, v)
        } else {
            Err(ctx.err(field, format!("is {v}; it must be a finite number > 0")))
        }
    };
    let d = finite_positive(
        "safety.safety_distance_m",
        s.safety_distance_m
            .unwrap_or(2.0 * (shape.kind.bounding_radius() + shape.offset.norm())),
    )?;
    // default 5 s, or the whole run if shorter; a value written longer than the run is refused
    let deadlock_secs = finite_positive(
        "safety.deadlock_secs",
        s.deadlock_secs.unwrap_or(5.0f64.min(duration)),
    )?;
    if deadlock_secs > duration {
        return Err(ctx.err(
            "safety.deadlock_secs",
            format!("is {deadlock_secs} s, longer than the run ({duration} s): no robot could ever count as deadlocked"),
        ));
    }
    let goal_tolerance = finite_positive(
        "safety.goal_tolerance_m",
        s.goal_tolerance_m.unwrap_or(0.05),
    )?;
    let stall_distance = ctx.non_negative(
        "safety.stall_distance_m",
        s.stall_distance_m.unwrap_or(0.02),
    )?;
    let cbf_only = [
        ("gamma", s.gamma.is_some()),
        ("class_k", s.class_k.is_some()),
        ("obstacle_distance_m", s.obstacle_distance_m.is_some()),
        ("max_speed_mps", s.max_speed_mps.is_some()),
        ("sensing_radius_m", s.sensing_radius_m.is_some()),
        ("look_ahead_m", s.look_ahead_m.is_some()),
        ("solve_every", s.solve_every.is_some()),
        ("right_hand", s.right_hand.is_some()),
    ];
    let filter = match s.filter {
        file::SafetyFilterName::None => {
            if let Some((name, _)) = cbf_only.iter().find(|(_, set)| *set) {
                return Err(ctx.err(
                    &format!("safety.{name}"),
                    "is a parameter of the CBF filter, but `filter` is \"none\"; set `filter = \"cbf\"` or remove it",
                ));
            }
            Filter::None
        }
        file::SafetyFilterName::Cbf => {
            let max_speed =
                finite_positive("safety.max_speed_mps", s.max_speed_mps.unwrap_or(1.0))?;
            if max_speed > limits::MAX_SPEED_MPS {
                return Err(ctx.err(
                    "safety.max_speed_mps",
                    format!("is {max_speed} m/s; at most {} m/s", limits::MAX_SPEED_MPS),
                ));
            }
            let obstacle_distance = s.obstacle_distance_m.unwrap_or(0.5 * d);
            if !obstacle_distance.is_finite() {
                return Err(ctx.err("safety.obstacle_distance_m", "must be finite"));
            }
            let cbf = CbfConfig {
                gamma: finite_positive("safety.gamma", s.gamma.unwrap_or(1.0))?,
                class_k: s.class_k.unwrap_or(ClassK::Linear),
                safety_distance: d,
                obstacle_distance: ctx
                    .non_negative("safety.obstacle_distance_m", obstacle_distance)?,
                max_speed,
                sensing_radius: finite_positive(
                    "safety.sensing_radius_m",
                    s.sensing_radius_m.unwrap_or(1.0),
                )?,
                look_ahead: finite_positive(
                    "safety.look_ahead_m",
                    s.look_ahead_m
                        .unwrap_or(crate::control::kinematic::DEFAULT_LOOK_AHEAD),
                )?,
                solve_every: s.solve_every.unwrap_or_default(),
                right_hand: ctx.non_negative("safety.right_hand", s.right_hand.unwrap_or(0.0))?,
            };
            if let Some(b) = scene.half_track {
                let least = limits::MIN_LOOK_AHEAD_FRACTION * b;
                if cbf.look_ahead < least {
                    return Err(ctx.err(
                        "safety.look_ahead_m",
                        format!(
                            "is {:e} m; at least {least:e} m, {:e} of the half-track b = {b} m (limits::MIN_LOOK_AHEAD_FRACTION): the turn rate the filter hands back is nᵀv/ℓ, and below that it is the rounding of v, not the law, that turns the robot",
                            cbf.look_ahead,
                            limits::MIN_LOOK_AHEAD_FRACTION
                        ),
                    ));
                }
            }
            check_sampled_certificate(ctx, &cbf, scene)?;
            Filter::Cbf(cbf)
        }
    };
    Ok(Safety {
        filter,
        safety_distance: d,
        goal_tolerance,
        deadlock_secs,
        stall_distance,
    })
}

/// The CBF filter's certificate where a plant samples it: the kinematic plant at every step of
/// `simulation.dt_secs` (as the ideal plant with `solve_every = "control_period"`), the physics
/// plant once per control period, each holding the filtered velocity `v` over the step `dt`.
/// For a pair that both comply, `h` is convex in `p_i − p_j`, so
/// `h_{k+1} ≥ h_k + ∇hᵀΔp = h_k + 2 dpᵀ(v_i − v_j) dt ≥ h_k − γ(h_k) dt` (the discrete-time
/// barrier condition of Agrawal and Sreenath 2017, "Discrete control barrier functions for
/// safety-critical control of discrete systems with application to bipedal robot
/// navigation", with their `γ` our `γ dt`; an obstacle alike, the squared distance to a convex
/// set being convex). Linear `γ(h) = γ h`: `h_{k+1} ≥ (1 − γ dt) h_k`, non-negative from every
/// `h_k ≥ 0` only with `γ dt ≤ 1`, and with a margin only below 1: refused at `γ dt ≥ 1`.
/// Cubic `γ(h) = γ h³`: `h_{k+1} ≥ h_k (1 − γ dt h_k²)`, non-negative for `h_k` below
/// `1/√(γ dt)`; above it only the speed bound holds `h`, and it does so from any `h_k` at
/// least `h_reach = (D + 2 v_max dt)² − D²` (the most a pair can close in one step, each robot
/// at `v_max`; `(D_o + v_max dt)² − D_o²` for an obstacle). So the cubic is certified when
/// `γ dt h_reach² < 1`, refused otherwise. Refused only when the condition fails on every
/// sampled plant, at the shorter of the two steps (both quantities grow with `dt`); the ideal
/// plant's filter solved at every evaluation is continuous-time, but its dynamic layer breaks
/// `h ≥ 0` far sooner (README, *Safety filter*). Measured on the kinematic plant (16-robot
/// swap, `dt` = 1 ms): linear `h_min` −2·10⁻¹⁷ m² at `γ` = 1000 /s, −1.4·10⁻⁷ m² at 1010 /s;
/// cubic on a head-on pair at `v_max` (bound `γ` < 1.28·10⁹): `h ≥ 0` at 10⁹, −4.1·10⁻⁴ m² at
/// 10¹⁰.
fn check_sampled_certificate(
    ctx: &Ctx,
    cbf: &crate::safety::CbfConfig,
    scene: &Scene<'_>,
) -> Result<(), ScenarioError> {
    use crate::safety::ClassK;
    let pairs = scene.robots >= 2;
    if !pairs && !scene.obstacles {
        return Ok(()); // nothing to sense
    }
    let (dt, step) = if scene.dt <= scene.control_period {
        (scene.dt, "simulation.dt_secs")
    } else {
        (scene.control_period, "the physics control period")
    };
    let g = cbf.gamma;
    let (value, condition) = match cbf.class_k {
        ClassK::Linear => (g * dt, "γ·dt".to_string()),
        ClassK::Cubic => {
            let reach = |d: f64, step_m: f64| (d + step_m) * (d + step_m) - d * d;
            let v = cbf.max_speed * dt;
            let pair = if pairs {
                reach(cbf.safety_distance, 2.0 * v)
            } else {
                0.0
            };
            let obstacle = if scene.obstacles {
                reach(cbf.obstacle_distance, v)
            } else {
                0.0
            };
            let (h, of) = if pair >= obstacle {
                (
                    pair,
                    "(D + 2 v_max dt)² − D², the most a pair's h can fall in one step",
                )
            } else {
                (
                    obstacle,
                    "(D_o + v_max dt)² − D_o², the most an obstacle's h can fall in one step",
                )
            };
            (
                g * dt * h * h,
                format!("γ·dt·h_reach² (h_reach = {of} at the speed bound, {h:.3e} m²)"),
            )
        }
    };
    if value >= 1.0 {
        let (unit, rule) = match cbf.class_k {
            ClassK::Linear => ("/s", "h_{k+1} ≥ (1 − γ·dt)·h_k"),
            ClassK::Cubic => ("/(s·m⁴)", "h_{k+1} ≥ h_k·(1 − γ·dt·h_k²)"),
        };
        return Err(ctx.err(
            "safety.gamma",
            format!(
                "is {g} {unit}: {condition} = {value:.4} ≥ 1 with dt = {dt} s ({step}), the shorter of the steps at which the plants sample the filter (simulation.dt_secs = {} s: the kinematic plant, and the ideal plant with solve_every = \"control_period\"; the physics control period, {} s); the discrete-time barrier condition {rule} then lets a pair reach h ≤ 0 in one step (the ideal plant's continuous filter breaks h ≥ 0 sooner still, through its dynamic layer); γ must be below {:.4e} {unit}",
                scene.dt,
                scene.control_period,
                g / value
            ),
        ));
    }
    Ok(())
}

/// `[avoidance]`.
fn avoidance(ctx: &Ctx, av: &file::AvoidanceSection) -> Result<Avoidance, ScenarioError> {
    Ok(Avoidance {
        obstacle_gain: ctx.non_negative("avoidance.obstacle_gain", av.obstacle_gain)?,
        obstacle_range: ctx.positive("avoidance.obstacle_range_m", av.obstacle_range_m)?,
        robot_cutoff: ctx.non_negative("avoidance.robot_cutoff_m", av.robot_cutoff_m)?,
    })
}

/// The state at t = 0 is finite: the virtual leaders (a reference can be finite in every
/// number and still give NaN, e.g. a lemniscate of period 5e-324 s) and the robots placed
/// from them.
fn check_initial_state(ctx: &Ctx, m: &Model) -> Result<(), ScenarioError> {
    for k in 0..m.leader_robots.len() {
        let l = m.leaders.sample(k, 0.0);
        let finite = [
            l.position.x,
            l.position.y,
            l.velocity.x,
            l.velocity.y,
            l.heading,
            l.speed,
        ]
        .iter()
        .all(|v| v.is_finite());
        if !finite {
            return Err(ctx.err(
                "reference",
                format!(
                    "gives virtual leader {k} a non-finite state at t = 0 (position ({}, {}), heading {}); check the reference's parameters",
                    l.position.x, l.position.y, l.heading
                ),
            ));
        }
    }
    for (i, r) in m.initial.iter().enumerate() {
        if let Some(q) = r.first_non_finite() {
            return Err(ctx.err(
                &format!("robots[{i}].pose"),
                format!("gives robot {i} a non-finite {q} at t = 0"),
            ));
        }
    }
    Ok(())
}

/// At most `max` pairs of robots start within `radius` of each other (centre distance): the
/// non-neighbour repulsion evaluates every pair within `avoidance.robot_cutoff_m` at every step
/// ([`limits::MAX_CLOSE_PAIRS`]), the CBF filter every pair it senses within
/// `safety.sensing_radius_m` ([`limits::MAX_SENSED_PAIRS`]). Counted through the sorted grid,
/// stopping past the limit; never counted where all the pairs there are fit within it. A
/// refusal names `field`, its value `value` (m) and `why`.
fn check_close_pairs(
    ctx: &Ctx,
    m: &Model,
    field: &str,
    value: f64,
    radius: f64,
    max: usize,
    why: &str,
) -> Result<(), ScenarioError> {
    use std::ops::ControlFlow;
    let n = m.initial.len();
    if radius <= 0.0 || n * n.saturating_sub(1) / 2 <= max {
        return Ok(());
    }
    let points: Vec<Vector2<f64>> = m.initial.iter().map(|r| r.position).collect();
    let mut pairs = 0usize;
    let over = crate::geometry::grid::for_each_close_pair(&points, radius, |i, j| {
        if (points[i] - points[j]).norm_squared() < radius * radius {
            pairs += 1;
        }
        if pairs > max {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    });
    if over.is_break() {
        return Err(ctx.err(
            field,
            format!("is {value} m: more than {max} pairs of the {n} robots start within it, {why}"),
        ));
    }
    Ok(())
}

/// No two robots' collision shapes, and no robot's shape and an obstacle, overlap at the start
/// by more than [`limits::MAX_START_OVERLAP`] of the smaller shape's inner radius. The robots
/// are paired through a sorted grid of cells as wide as two bounding radii (O(N log N) and the
/// pairs that close), each obstacle against the robots whose bounding discs reach it (at most
/// [`limits::MAX_OBSTACLE_PAIRS`] cheap distance checks).
fn check_start_overlaps(ctx: &Ctx, m: &Model) -> Result<(), ScenarioError> {
    use crate::geometry::{self, PlacedShape};
    use std::ops::ControlFlow;
    let shapes: Vec<_> = m
        .shapes
        .iter()
        .map(|b| geometry::shared_shape(&b.kind))
        .collect();
    let pose = |i: usize| (m.initial[i].position, m.initial[i].heading);
    let centres: Vec<Vector2<f64>> = m
        .shapes
        .iter()
        .zip(&m.initial)
        .map(|(b, s)| b.centre(s.position, s.heading))
        .collect();
    let r_max = m
        .shapes
        .iter()
        .map(|b| b.kind.bounding_radius())
        .fold(0.0, f64::max);
    let limit_of = |a: &ShapeKind, b: &ShapeKind| {
        limits::MAX_START_OVERLAP * a.inner_radius().min(b.inner_radius())
    };
    let why =
        "a start this deep costs the physics plant's contact solver seconds to minutes per step";
    let found = geometry::for_each_close_pair(&centres, 2.0 * r_max, |i, j| {
        let (a, b) = (&m.shapes[i], &m.shapes[j]);
        let apart = (centres[i] - centres[j]).norm();
        if apart >= a.kind.bounding_radius() + b.kind.bounding_radius() {
            return ControlFlow::Continue(());
        }
        let depth = -geometry::robot_clearance(&shapes[i], a, pose(i), &shapes[j], b, pose(j));
        let limit = limit_of(&a.kind, &b.kind);
        if depth > limit {
            ControlFlow::Break((i, j, depth, apart, limit))
        } else {
            ControlFlow::Continue(())
        }
    });
    if let ControlFlow::Break((i, j, depth, apart, limit)) = found {
        return Err(ctx.err(
            &format!("robots[{j}].pose"),
            format!(
                "puts robot {j}'s collision shape {depth:.6} m deep into robot {i}'s at the start (their shapes' centres {apart:.6} m apart); shapes may overlap at the start by at most {limit:.6} m, {}% of the smaller shape's inner radius (limits::MAX_START_OVERLAP): {why}",
                limits::MAX_START_OVERLAP * 100.0
            ),
        ));
    }
    for (k, o) in m.obstacles.iter().enumerate() {
        let placed = PlacedShape::obstacle(o);
        let reach = o.kind.bounding_radius();
        for (i, b) in m.shapes.iter().enumerate() {
            if (centres[i] - o.position).norm() >= reach + b.kind.bounding_radius() {
                continue;
            }
            let depth = -geometry::obstacle_clearance(&shapes[i], b, pose(i), &placed);
            let limit = limit_of(&b.kind, &o.kind);
            if depth > limit {
                return Err(ctx.err(
                    &format!("robots[{i}].pose"),
                    format!(
                        "puts robot {i}'s collision shape {depth:.6} m deep into obstacles[{k}] (`{}`) at the start; a robot may overlap an obstacle at the start by at most {limit:.6} m, {}% of the smaller shape's inner radius (limits::MAX_START_OVERLAP): {why}",
                        o.name,
                        limits::MAX_START_OVERLAP * 100.0
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// `[simulation] integrator`, `rtol` and `atol` (with their command-line overrides).
fn integrator(
    ctx: &Ctx,
    sim: &file::SimulationSection,
    ov: &Overrides,
) -> Result<Integrator, ScenarioError> {
    let cap = match ov.max_tolerance {
        Some(c) if !(MAX_TOLERANCE_RANGE.0..=MAX_TOLERANCE_RANGE.1).contains(&c) => {
            return Err(ctx.err_flag(
                "simulation.rtol and simulation.atol",
                Some("the tolerance cap"),
                format!(
                    "is {c:e}; it must be from {:e} to {:e}, where both tolerances may lie",
                    MAX_TOLERANCE_RANGE.0, MAX_TOLERANCE_RANGE.1
                ),
            ));
        }
        c => c,
    };
    let pair = match sim.integrator.unwrap_or(IntegratorName::Rk4) {
        IntegratorName::Rk4 => {
            for (field, given) in [("simulation.rtol", sim.rtol), ("simulation.atol", sim.atol)] {
                if given.is_some() {
                    let flag = if ov.integrator.is_some() {
                        Some("--integrator")
                    } else {
                        None
                    };
                    return Err(ctx.err_flag(
                        field,
                        flag,
                        "is set, but the integrator is rk4 (fixed step), which has no tolerance: set simulation.integrator = \"dop853\" or \"dopri5\", or remove it",
                    ));
                }
            }
            return Ok(Integrator::Rk4);
        }
        IntegratorName::Dopri5 => Pair::Dopri5,
        IntegratorName::Dop853 => Pair::Dop853,
    };
    let check = |field: &str, flag: Option<&str>, v: f64, (lo, hi): (f64, f64)| {
        if v.is_nan() || v <= 0.0 {
            Err(ctx.err_flag(field, flag, format!("is {v}; a tolerance must be > 0")))
        } else if !(lo..=hi).contains(&v) {
            Err(ctx.err_flag(
                field,
                flag,
                format!("is {v:e}; it must be from {lo:e} to {hi:e}"),
            ))
        } else {
            Ok(v)
        }
    };
    let rtol = check(
        "simulation.rtol",
        ov.rtol.map(|_| "--rtol"),
        sim.rtol.unwrap_or(DEFAULT_RTOL),
        RTOL_RANGE,
    )?;
    let atol = check(
        "simulation.atol",
        ov.atol.map(|_| "--atol"),
        sim.atol.unwrap_or(rtol),
        ATOL_RANGE,
    )?;
    let (rtol, atol) = match cap {
        Some(c) => (rtol.min(c), atol.min(c)),
        None => (rtol, atol),
    };
    Ok(Integrator::Embedded {
        pair,
        tol: Tolerance { rtol, atol },
    })
}
