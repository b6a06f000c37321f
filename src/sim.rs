//! The simulator: wires a [`Model`] to a plant, the controllers and the observers.
//!
//! One update, in this order (the plant decides how often the first three happen):
//!
//! ```text
//! scenario ─▶ world ─▶ sense ─▶ control ─▶ actuate ─▶ plant step ─▶ record
//!   Model     obstacles,  own state,  RobotController   forces      ideal: RK4 of the loop
//!             index of    neighbours,  ::command +      (τ)         physics: Rapier step +
//!             near robots leader       AdaptiveLaw::rate            constraint + θ̂ update
//! ```
//!
//! * Ideal plant: sense → control → actuate is the right-hand side of the closed-loop ODE,
//!   evaluated at each of RK4's four stages, or at every stage of an error-controlled pair
//!   ([`crate::plant::ode`]), whose outputs are interpolated by its dense output: observers see
//!   the interpolated state, and the commands and leaders evaluated at it.
//! * Physics plant: sense → control once per control period, the command held while the plant
//!   takes its physics steps, then `θ̂` advanced over the period.
//!
//! Observers see the state at every output time and never change it: a run with or without
//! them gives the same numbers to the bit.

use std::time::Instant;

use rayon::prelude::*;

use nalgebra::Vector2;

use crate::adaptation::Theta;
use crate::control::{
    Command, LocalField, NeighbourView, OwnView, PairTerm, RobotController, Variant,
};
use crate::metrics::{Metrics, MetricsAccumulator};
use crate::plant::ideal::{LoopState, Rk4};
use crate::plant::ode::{Embedded, Pair, StepStats, Tolerance};
use crate::plant::physics::{PhysicsPlant, PhysicsReport};
use crate::plant::warm::KeepWarm;
use crate::plant::{RobotDynamics, RobotModel, RobotState};
use crate::potential::PairPotential;
use crate::reference::LeaderState;
use crate::scenario::{Integrator, Model, limits};
use crate::world::World;

/// Which plant moves the robots.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PlantKind {
    /// The paper's model, RK4.
    Ideal,
    /// Rapier rigid bodies.
    Physics,
}

impl PlantKind {
    /// `ideal` / `physics`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Ideal => "ideal",
            Self::Physics => "physics",
        }
    }
}

/// What observers see at each output time.
#[derive(Debug, Clone, Copy)]
pub struct Snapshot<'a> {
    /// Simulated time, s.
    pub t: f64,
    /// Index of this output sample (0 at `t = 0`).
    pub index: usize,
    /// Robot states.
    pub robots: &'a [RobotState],
    /// Estimates.
    pub theta_hat: &'a [Theta],
    /// Virtual leaders at `t`.
    pub leaders: &'a [LeaderState],
    /// The controllers' commands at this state.
    pub commands: &'a [Command],
    /// Physics plant: what happened since the last output.
    pub physics: Option<&'a PhysicsReport>,
}

impl Snapshot<'_> {
    /// The force on robot `i` (`(F_R, F_L)` or the body force, N) that moved it to this
    /// state: on the physics plant the force applied over the last control period (saturated,
    /// and with concurrent control computed a period earlier); otherwise, and at `t = 0`, the
    /// law's command at this state.
    pub fn applied_force(&self, i: usize) -> Vector2<f64> {
        self.physics
            .and_then(|r| r.applied_forces.get(i).copied())
            .unwrap_or(self.commands[i].force)
    }
}

/// Error type observers may return.
pub type ObserverError = Box<dyn std::error::Error + Send + Sync>;

/// Anything that watches a run (files, metrics, the viewer, tests).
pub trait Observer {
    /// Called at `t = 0` and every output time.
    fn observe(&mut self, s: &Snapshot<'_>) -> Result<(), ObserverError>;
}

/// A number for messages: four significant digits, in scientific notation when large.
fn short_number(v: f64) -> String {
    if v.abs() < 1e6 {
        format!("{v:.1}")
    } else {
        format!("{v:.3e}")
    }
}

/// A time rounded to the nanosecond, for messages (`0.47`, not `0.47000000000000003`).
fn round_time(t: f64) -> f64 {
    (t * 1e9).round() / 1e9
}

/// Why a run stopped early.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum RunError {
    /// The state became non-finite.
    #[error("robot {robot}'s {quantity} became non-finite at t = {} s", round_time(*time))]
    NonFinite {
        /// Robot index.
        robot: usize,
        /// Simulated time, s.
        time: f64,
        /// Which quantity.
        quantity: String,
    },
    /// A robot left any sensible scale: faster than [`limits::MAX_SPEED_MPS`] (a physics body
    /// at the engine's speed cap of 400 m/s, or gains that the steps cannot integrate) or
    /// farther than [`limits::MAX_POSITION_M`] from the origin.
    #[error(
        "robot {robot}'s {quantity} reached {} {unit} at t = {} s, beyond the {limit} {unit} that any sensible run stays within: the run diverged",
        short_number(*value),
        round_time(*time)
    )]
    Diverged {
        /// Robot index.
        robot: usize,
        /// Simulated time, s.
        time: f64,
        /// Which quantity (`speed`, `distance from the origin`).
        quantity: String,
        /// Its value, in `unit`.
        value: f64,
        /// The limit it passed, in `unit`.
        limit: f64,
        /// `m/s` or `m`.
        unit: &'static str,
    },
    /// The error-controlled integrator could not go on (its step fell too small, too many
    /// steps were rejected in a row, or the run took more steps than its budget).
    #[error("the {method} integrator stopped at t = {} s: {reason}", round_time(*time))]
    Integration {
        /// `dopri5` or `dop853`.
        method: String,
        /// Simulated time reached, s.
        time: f64,
        /// Why.
        reason: String,
    },
    /// An observer failed (e.g. a disk full).
    #[error("output failed at t = {time} s: {message}")]
    Output {
        /// Simulated time, s.
        time: f64,
        /// The observer's message.
        message: String,
    },
}

/// The result of a run.
#[derive(Debug, Clone)]
pub struct RunResult {
    /// Metrics (status says whether the run completed).
    pub metrics: Metrics,
    /// Final robot states.
    pub robots: Vec<RobotState>,
    /// Final estimates.
    pub theta_hat: Vec<Theta>,
    /// Set when the run stopped early.
    pub error: Option<RunError>,
}

/// From this many robots up the per-robot laws are evaluated in parallel (when the thread pool
/// has more than one thread). Below it they run on the calling thread. Between two parallel
/// passes a [`KeepWarm`] task keeps the other worker polling (waking a sleeping one costs
/// 50–80 µs on these 2-core machines). `flotilla bench` measured the physics plant at 1.55–1.60×
/// bare Rapier at 1,000 robots this way against 1.68–1.81× on one thread, and no clear gain at
/// 512 (README, "Benchmarks").
pub const PARALLEL_MIN_ROBOTS: usize = 1000;

/// Robots per parallel task (fewer tasks, less scheduling; enough of them to balance two cores).
const PARALLEL_CHUNK: usize = 64;

/// The sense → control part of an update, with its buffers allocated once (nothing is
/// allocated per evaluation).
///
/// Sensing includes each graph edge's [`PairTerm`], evaluated once per edge from the sensed
/// positions of its ends (both ends read it; see [`PairTerm::seen_from_other_end`]). Each
/// robot's law then reads only shared, already-sensed data and writes only its own command and
/// estimate rate, so the edges and the laws are evaluated in parallel (rayon,
/// [`PARALLEL_MIN_ROBOTS`] robots and more) with results bit-identical for any number of
/// threads: every robot's arithmetic is the same sequence of operations whichever thread runs
/// it, and nothing is reduced across robots. Call it from inside a rayon pool (the CLI builds the global pool with
/// `use_current_thread`, or use `ThreadPool::install`): from any other thread each parallel pass
/// also has to hand the work over and wake the caller up again.
pub struct Controllers<'m> {
    model: &'m Model,
    world: World,
    leaders: Vec<LeaderState>,
    /// Time at which `leaders` were sampled (NaN before the first): stages at the same time
    /// (RK4's two midpoints, an output after a step's end) sample the references once.
    leaders_t: f64,
    /// The distinct laws (with the body model they act on) and which one each robot runs, so
    /// that an evaluation reads a few bytes per robot instead of a copy of both (everything
    /// here is read once per evaluation, often after Rapier's step has emptied the caches).
    laws: Vec<(RobotController, RobotModel)>,
    robots: Vec<RobotSlot>,
    /// Neighbours of every robot, concatenated in graph order: robot `i`'s are
    /// `nbrs[nbr_start[i]..nbr_start[i + 1]]`.
    nbr_start: Vec<u32>,
    nbrs: Vec<Link>,
    /// Every edge's ends `(i, j)`, `i < j`, and its index into `potentials`.
    edges: Vec<EdgeSlot>,
    potentials: Vec<PairPotential>,
    /// Every edge's [`PairTerm`] at the state being evaluated, seen from its lower endpoint.
    edge_terms: Vec<PairTerm>,
    /// Whether any law reads its neighbours' velocities (else they are not gathered).
    any_neighbour_velocity: bool,
    /// Robot count from which the laws are evaluated in parallel.
    parallel_from: usize,
    positions: Vec<Vector2<f64>>,
    velocities: Vec<Vector2<f64>>,
    /// `(cos ψ_i, sin ψ_i)` of the state being evaluated.
    facing: Vec<Vector2<f64>>,
    /// Keeps the pool's other workers awake between parallel evaluations.
    warm: KeepWarm,
}

impl<'m> Controllers<'m> {
    /// For `model`.
    pub fn new(model: &'m Model) -> Self {
        let n = model.len();
        let mut nbr_start = Vec::with_capacity(n + 1);
        let mut nbrs = Vec::new();
        nbr_start.push(0);
        for i in 0..n {
            nbrs.extend(model.graph.neighbours(i).iter().map(|nb| Link {
                robot: index32(nb.robot),
                edge: index32(nb.edge),
            }));
            nbr_start.push(index32(nbrs.len()));
        }
        let mut laws = Vec::new();
        let robots = (0..n)
            .map(|i| RobotSlot {
                law: table_index(&mut laws, (model.controllers[i].clone(), model.robots[i])),
                leader: model.leader_of[i].map_or(NO_LEADER, index32),
            })
            .collect();
        let mut potentials = Vec::new();
        let edges = (model.graph.edges().iter().zip(&model.edge_potentials))
            .map(|(e, pot)| EdgeSlot {
                i: index32(e.i),
                j: index32(e.j),
                potential: table_index(&mut potentials, *pot),
            })
            .collect();
        let any_neighbour_velocity = model
            .controllers
            .iter()
            .any(|c| c.variant == Variant::WithNeighbourVelocity);
        Self {
            model,
            world: World::new(model),
            leaders: Vec::with_capacity(model.leader_robots.len()),
            leaders_t: f64::NAN,
            laws,
            robots,
            nbr_start,
            nbrs,
            edges,
            potentials,
            edge_terms: vec![PairTerm::default(); model.graph.edges().len()],
            any_neighbour_velocity,
            parallel_from: PARALLEL_MIN_ROBOTS,
            positions: vec![Vector2::zeros(); n],
            velocities: vec![Vector2::zeros(); n],
            facing: vec![Vector2::x(); n],
            warm: KeepWarm::default(),
        }
    }

    /// Evaluates the laws in parallel from `robots` robots up instead of
    /// [`PARALLEL_MIN_ROBOTS`] (the results are the same; only the speed differs).
    pub fn parallel_from(mut self, robots: usize) -> Self {
        self.parallel_from = robots;
        self
    }

    /// Virtual leaders at the last evaluated time.
    pub fn leaders(&self) -> &[LeaderState] {
        &self.leaders
    }

    /// Senses `robots` at `t` and evaluates every robot's law: commands into `cmds`, `θ̂̇` into
    /// `rates`.
    pub fn evaluate(
        &mut self,
        t: f64,
        robots: &[RobotState],
        theta_hat: &[Theta],
        cmds: &mut [Command],
        rates: &mut [Theta],
    ) {
        self.evaluate_sensed(t, robots, None, theta_hat, cmds, rates, |c, out| *out = c);
    }

    /// What a plant needs of [`Self::evaluate`]: each robot's force `τ` into `forces` and `θ̂̇`
    /// into `rates`, nothing else stored. `facing`, when given, is each robot's
    /// `(cos ψ, sin ψ)` (`facing[i]`, a unit vector along `robots[i].heading`), as the physics
    /// plant reads it from the bodies' rotations.
    pub fn forces(
        &mut self,
        t: f64,
        robots: &[RobotState],
        facing: Option<&[Vector2<f64>]>,
        theta_hat: &[Theta],
        forces: &mut [Vector2<f64>],
        rates: &mut [Theta],
    ) {
        self.evaluate_sensed(t, robots, facing, theta_hat, forces, rates, |c, out| {
            *out = c.force;
        });
    }

    /// Senses, evaluates every law and hands each robot's command to `put` with its slot of
    /// `outs`.
    #[allow(clippy::too_many_arguments)]
    fn evaluate_sensed<O: Send>(
        &mut self,
        t: f64,
        robots: &[RobotState],
        facing: Option<&[Vector2<f64>]>,
        theta_hat: &[Theta],
        outs: &mut [O],
        rates: &mut [Theta],
        put: impl Fn(Command, &mut O) + Sync,
    ) {
        let model = self.model;
        let n = robots.len();
        let parallel = n >= self.parallel_from
            && rayon::current_num_threads() > 1
            && !crate::plant::warm::on_the_side();
        if parallel {
            self.warm.period_starts();
        }
        if t.to_bits() != self.leaders_t.to_bits() {
            model.leaders.sample_all(t, &mut self.leaders);
            self.leaders_t = t;
        }
        let heading_vec = |i: usize| match facing {
            Some(given) => given[i],
            None => {
                let (s, c) = robots[i].heading.sin_cos();
                Vector2::new(c, s)
            }
        };
        let (laws, slots) = (&self.laws, &self.robots);
        let world_velocity = |i: usize, f: Vector2<f64>| match &laws[slots[i].law as usize].1 {
            RobotModel::Unicycle(m) => robots[i].speed_turn(m.half_track).0 * f,
            RobotModel::PointMass { .. } => robots[i].nu,
        };
        // sense every robot first only where laws read the others' motion (neighbour
        // velocities, the non-neighbour index); otherwise each law senses its own robot and its
        // neighbours' positions in the one parallel pass below
        let sense_all = self.any_neighbour_velocity || self.world.has_robot_repulsion();
        if sense_all {
            let sense = |(i, (f, (p, v))): Sensed<'_>| {
                *f = heading_vec(i);
                *p = robots[i].position;
                *v = world_velocity(i, *f);
            };
            let (fs, ps, vs) = (
                &mut self.facing[..n],
                &mut self.positions[..n],
                &mut self.velocities[..n],
            );
            if parallel {
                fs.par_iter_mut()
                    .zip(ps.par_iter_mut().zip(vs))
                    .with_min_len(PARALLEL_CHUNK)
                    .enumerate()
                    .for_each(sense);
            } else {
                fs.iter_mut()
                    .zip(ps.iter_mut().zip(vs))
                    .enumerate()
                    .for_each(sense);
            }
            self.world.update_index(&self.positions);
        }
        // every edge's pair term once, from the sensed positions of its ends: both ends' laws
        // read it (an edge evaluated by each end would give the same bits twice)
        let potentials = &self.potentials;
        let pair_term = |(term, e): (&mut PairTerm, &EdgeSlot)| {
            let z = robots[e.i as usize].position - robots[e.j as usize].position;
            *term = PairTerm::at(&potentials[e.potential as usize], z);
        };
        if parallel {
            self.edge_terms
                .par_iter_mut()
                .zip(&self.edges)
                .with_min_len(PARALLEL_CHUNK)
                .for_each(pair_term);
        } else {
            self.edge_terms
                .iter_mut()
                .zip(&self.edges)
                .for_each(pair_term);
        }
        // control: one law per robot, each writing only its own outputs
        let this = &*self;
        let world_empty = this.world.is_empty();
        let with_velocity = this.any_neighbour_velocity;
        let law = |i: usize, out: &mut O, rate: &mut Theta| {
            let r = &robots[i];
            let slot = this.robots[i];
            let (law, body) = &this.laws[slot.law as usize];
            let (f, v) = if sense_all {
                (this.facing[i], this.velocities[i])
            } else {
                let f = heading_vec(i);
                (f, world_velocity(i, f))
            };
            let own = OwnView {
                position: r.position,
                heading: r.heading,
                facing: f,
                velocity: v,
                nu: r.nu,
                turn_rate: r.turn_rate(body),
            };
            let links = this.nbr_start[i] as usize..this.nbr_start[i + 1] as usize;
            let nbrs = this.nbrs[links].iter().map(|nb| {
                let (j, term) = (nb.robot as usize, this.edge_terms[nb.edge as usize]);
                NeighbourView {
                    // the edge's term is at p_lower − p_higher
                    term: if i < j {
                        term
                    } else {
                        term.seen_from_other_end()
                    },
                    velocity: if with_velocity {
                        this.velocities[j]
                    } else {
                        Vector2::zeros()
                    },
                }
            });
            let leader = (slot.leader != NO_LEADER).then(|| &this.leaders[slot.leader as usize]);
            let mut field = LocalField::default();
            if !world_empty {
                field = this.world.obstacle_field(i, r.position, f);
                this.world
                    .add_robot_repulsion(i, &this.positions, &this.velocities, &mut field);
            }
            let cmd = law.command(&own, nbrs, leader, &field, &theta_hat[i]);
            *rate = model.adaptation.rate(&theta_hat[i], &cmd.regressor, &cmd.s);
            put(cmd, out);
        };
        let chunk = if parallel { PARALLEL_CHUNK } else { n.max(1) };
        for_each_robot(0..n, &mut outs[..n], &mut rates[..n], chunk, &law);
    }
}

/// Which law robot `i` runs and which virtual leader it tracks ([`NO_LEADER`]: none).
#[derive(Debug, Clone, Copy)]
struct RobotSlot {
    law: u32,
    leader: u32,
}

const NO_LEADER: u32 = u32::MAX;

/// A neighbour and the edge to it.
#[derive(Debug, Clone, Copy)]
struct Link {
    robot: u32,
    edge: u32,
}

/// An edge's ends (`i < j`) and its potential's index.
#[derive(Debug, Clone, Copy)]
struct EdgeSlot {
    i: u32,
    j: u32,
    potential: u32,
}

/// Distinct entries kept in a table before it stops looking for equal ones (the look-up is
/// linear; scenarios have a handful of distinct laws and potentials).
const TABLE_SEARCH_LIMIT: usize = 64;

/// The index of `item` in `table`, appended if it is not there.
fn table_index<T: PartialEq>(table: &mut Vec<T>, item: T) -> u32 {
    let found = if table.len() <= TABLE_SEARCH_LIMIT {
        table.iter().rposition(|t| *t == item)
    } else {
        None
    };
    index32(found.unwrap_or_else(|| {
        table.push(item);
        table.len() - 1
    }))
}

fn index32(i: usize) -> u32 {
    u32::try_from(i).expect("fewer than 2^32 robots and edges")
}

/// Robot `i` and where its sensed heading vector, position and world velocity go.
type Sensed<'a> = (
    usize,
    (
        &'a mut Vector2<f64>,
        (&'a mut Vector2<f64>, &'a mut Vector2<f64>),
    ),
);

/// Calls `law(i, output, rate)` for every robot `i` in `robots`, splitting the range in halves
/// (each half with its own part of `outs` and `rates`) and running the halves with
/// `rayon::join` down to `chunk` robots; serial when `chunk` covers the whole range. Nothing is
/// allocated.
fn for_each_robot<O: Send, F>(
    robots: std::ops::Range<usize>,
    outs: &mut [O],
    rates: &mut [Theta],
    chunk: usize,
    law: &F,
) where
    F: Fn(usize, &mut O, &mut Theta) + Sync,
{
    let (lo, hi) = (robots.start, robots.end);
    if hi - lo <= chunk {
        for (k, (out, rate)) in outs.iter_mut().zip(rates.iter_mut()).enumerate() {
            law(lo + k, out, rate);
        }
        return;
    }
    let mid = lo + (hi - lo) / 2;
    let (cl, cr) = outs.split_at_mut(mid - lo);
    let (rl, rr) = rates.split_at_mut(mid - lo);
    rayon::join(
        || for_each_robot(lo..mid, cl, rl, chunk, law),
        || for_each_robot(mid..hi, cr, rr, chunk, law),
    );
}

/// The state at `time` is finite and within [`limits`]' scale, or why the run must stop.
fn check_state(robots: &[RobotState], theta: &[Theta], time: f64) -> Result<(), RunError> {
    for (i, r) in robots.iter().enumerate() {
        let non_finite = |quantity: String| RunError::NonFinite {
            robot: i,
            time,
            quantity,
        };
        if let Some(q) = r.first_non_finite() {
            return Err(non_finite(q.to_string()));
        }
        if let Some(k) = theta[i].iter().position(|v| !v.is_finite()) {
            return Err(non_finite(format!("theta_hat[{k}]")));
        }
        let diverged = |quantity: &str, value: f64, limit: f64, unit| RunError::Diverged {
            robot: i,
            time,
            quantity: quantity.to_string(),
            value,
            limit,
            unit,
        };
        // ν is the velocity of a point mass, the wheel speeds of a unicycle
        let speed = r.nu.x.abs().max(r.nu.y.abs());
        if speed > limits::MAX_SPEED_MPS {
            return Err(diverged("speed", speed, limits::MAX_SPEED_MPS, "m/s"));
        }
        let distance = r.position.norm();
        if distance > limits::MAX_POSITION_M {
            return Err(diverged(
                "distance from the origin",
                distance,
                limits::MAX_POSITION_M,
                "m",
            ));
        }
    }
    Ok(())
}

/// Options of a run.
#[derive(Default)]
pub struct RunOptions {
    /// Progress bar to advance (one tick per output sample).
    pub progress: Option<indicatif::ProgressBar>,
    /// Evaluate the laws in parallel from this many robots up (default
    /// [`PARALLEL_MIN_ROBOTS`]).
    pub parallel_from: Option<usize>,
}

/// Runs `model` on `plant`, showing each output sample to `observers`.
pub fn run(
    model: &Model,
    plant: PlantKind,
    observers: &mut [&mut dyn Observer],
    opts: RunOptions,
) -> RunResult {
    let started = Instant::now();
    let n = model.len();
    let mut ctrl =
        Controllers::new(model).parallel_from(opts.parallel_from.unwrap_or(PARALLEL_MIN_ROBOTS));
    let mut cmds = vec![Command::default(); n];
    let mut rates = vec![Theta::zeros(); n];
    let mut forces = vec![Vector2::zeros(); n];
    let mut state = LoopState {
        robots: model.initial.clone(),
        theta_hat: model.theta_hat0.clone(),
    };
    let (update_dt, plant_dt) = match plant {
        PlantKind::Ideal => (model.dt, model.dt),
        PlantKind::Physics => (
            model.physics.dt * model.physics.steps_per_control as f64,
            model.physics.dt,
        ),
    };
    let mut acc = MetricsAccumulator::new(model, plant.name(), plant_dt);
    let updates_per_output = (model.output_every / update_dt).round() as usize;
    let n_outputs = model.output_count();
    let mut rk4 = Rk4::new(&state);
    let dynamics: Vec<RobotDynamics> = model.robots.iter().map(RobotDynamics::new).collect();
    let mut facing = vec![Vector2::x(); n];
    let mut physics = match plant {
        PlantKind::Physics => Some(PhysicsPlant::new(model)),
        PlantKind::Ideal => None,
    };
    let mut error = None;
    let mut physics_report = PhysicsReport::new();

    let mut emit = |k: usize,
                    t: f64,
                    state: &LoopState,
                    ctrl: &mut Controllers,
                    cmds: &mut [Command],
                    rates: &mut [Theta],
                    report: Option<&PhysicsReport>,
                    acc: &mut MetricsAccumulator|
     -> Result<(), RunError> {
        ctrl.evaluate(t, &state.robots, &state.theta_hat, cmds, rates);
        acc.observe(t, &state.robots, &state.theta_hat, ctrl.leaders());
        let snap = Snapshot {
            t,
            index: k,
            robots: &state.robots,
            theta_hat: &state.theta_hat,
            leaders: ctrl.leaders(),
            commands: cmds,
            physics: report,
        };
        for o in observers.iter_mut() {
            o.observe(&snap).map_err(|e| RunError::Output {
                time: t,
                message: e.to_string(),
            })?;
        }
        Ok(())
    };

    if let Err(e) = emit(
        0, 0.0, &state, &mut ctrl, &mut cmds, &mut rates, None, &mut acc,
    ) {
        error = Some(e);
    }
    let embedded = match (plant, model.integrator) {
        (PlantKind::Ideal, Integrator::Embedded { pair, tol }) => Some((pair, tol)),
        _ => None,
    };
    if let Some((pair, tol)) = embedded
        && error.is_none()
    {
        let mut emit_at =
            |k: usize, t: f64, s: &LoopState, c: &mut Controllers, a: &mut MetricsAccumulator| {
                emit(k, t, s, c, &mut cmds, &mut rates, None, a)
            };
        let (stats, e) = run_embedded(
            model,
            EmbeddedRun { pair, tol },
            &mut state,
            &mut ctrl,
            &mut acc,
            opts.progress.as_ref(),
            &mut emit_at,
        );
        error = e;
        let m = acc.metrics_mut();
        m.dt_secs = m.t_end_secs / stats.accepted.max(1) as f64;
        m.integrator = Some(crate::metrics::IntegratorReport {
            method: pair.name().to_string(),
            rtol: tol.rtol,
            atol: tol.atol,
            accepted_steps: stats.accepted,
            rejected_steps: stats.rejected,
            evaluations: stats.evaluations,
            min_step_secs: stats.min_step,
            max_step_secs: stats.max_step,
        });
    }
    let n_outputs = if embedded.is_some() { 0 } else { n_outputs };
    let mut update = 0usize;
    'outer: for k in 1..=n_outputs {
        if error.is_some() {
            break;
        }
        for _ in 0..updates_per_output {
            let t = update as f64 * update_dt;
            match &mut physics {
                None => {
                    let dynamics = &dynamics;
                    let facing = &mut facing;
                    rk4.step(t, update_dt, &mut state, |tt, x, dx| {
                        // each heading's (cos, sin) once, for the laws and the model
                        sense_facing(&x.robots, facing);
                        let rates = &mut dx.theta_hat;
                        ctrl.forces(
                            tt,
                            &x.robots,
                            Some(facing),
                            &x.theta_hat,
                            &mut forces,
                            rates,
                        );
                        for i in 0..x.robots.len() {
                            dx.robots[i] =
                                dynamics[i].rate_facing(&x.robots[i], facing[i], forces[i]);
                        }
                    });
                    // (16) holds the bound in continuous time; an RK4 step can overshoot it
                    for th in &mut state.theta_hat {
                        crate::adaptation::keep_in_ball(th, model.adaptation.bound);
                    }
                }
                Some(p) => {
                    p.advance(
                        t,
                        &mut state,
                        &mut physics_report,
                        |tt, sensed, facing, theta, forces, th_rates| {
                            ctrl.forces(tt, sensed, Some(facing), theta, forces, th_rates);
                        },
                    );
                }
            }
            update += 1;
            let t_new = update as f64 * update_dt;
            if let Err(e) = check_state(&state.robots, &state.theta_hat, t_new) {
                error = Some(e);
                break 'outer;
            }
            acc.observe_step(&state.robots, &state.theta_hat, None);
        }
        let t = k as f64 * model.output_every;
        let report = physics.as_ref().map(|_| &physics_report);
        if let Err(e) = emit(
            k, t, &state, &mut ctrl, &mut cmds, &mut rates, report, &mut acc,
        ) {
            error = Some(e);
        }
        if let Some(pb) = &opts.progress {
            pb.inc(1);
        }
    }
    if let Some(p) = &physics {
        p.fill_metrics(acc.metrics_mut(), &physics_report);
    }
    let mut metrics = acc.finish();
    if let Some(e) = &error {
        metrics.status = format!("stopped: {e}");
    }
    metrics.wall_time_secs = started.elapsed().as_secs_f64();
    RunResult {
        metrics,
        robots: state.robots,
        theta_hat: state.theta_hat,
        error,
    }
}

/// Which pair and tolerances an error-controlled run uses.
#[derive(Debug, Clone, Copy)]
struct EmbeddedRun {
    pair: Pair,
    tol: Tolerance,
}

/// The closed loop's right-hand side on the flat state of [`LoopState::write_flat`], with its
/// buffers allocated once.
struct FlatLoop {
    state: LoopState,
    rate: LoopState,
    forces: Vec<Vector2<f64>>,
    facing: Vec<Vector2<f64>>,
    dynamics: Vec<RobotDynamics>,
}

/// `(cos ψ_i, sin ψ_i)` of every robot (`sin_cos`: the bits the laws would compute themselves).
fn sense_facing(robots: &[RobotState], facing: &mut [Vector2<f64>]) {
    for (f, r) in facing.iter_mut().zip(robots) {
        let (s, c) = r.heading.sin_cos();
        *f = Vector2::new(c, s);
    }
}

impl FlatLoop {
    fn new(model: &Model, like: &LoopState) -> Self {
        Self {
            state: like.clone(),
            rate: LoopState::zeros_like(like),
            forces: vec![Vector2::zeros(); like.robots.len()],
            facing: vec![Vector2::x(); like.robots.len()],
            dynamics: model.robots.iter().map(RobotDynamics::new).collect(),
        }
    }

    /// `ẏ = f(t, y)`: sense, control and adapt at `y`, then the robots' model (53)-(54).
    fn eval(&mut self, ctrl: &mut Controllers, t: f64, y: &[f64], dy: &mut [f64]) {
        self.state.read_flat(y);
        let Self {
            state,
            rate,
            forces,
            facing,
            dynamics,
        } = self;
        sense_facing(&state.robots, facing);
        ctrl.forces(
            t,
            &state.robots,
            Some(facing),
            &state.theta_hat,
            forces,
            &mut rate.theta_hat,
        );
        for (i, (r, d)) in rate.robots.iter_mut().zip(dynamics.iter()).enumerate() {
            *r = d.rate_facing(&state.robots[i], facing[i], forces[i]);
        }
        rate.write_flat(dy);
    }
}

/// What an error-controlled run does with an output sample: `(index, t, state, controllers,
/// metrics)`.
type EmitFn<'a> = dyn FnMut(usize, f64, &LoopState, &mut Controllers, &mut MetricsAccumulator) -> Result<(), RunError>
    + 'a;

/// The ideal plant with an error-controlled pair: steps as long as the tolerance allows, the
/// output samples interpolated by the dense output (so the 1 s grid does not cap the step),
/// the every-step extremes taken at every accepted step. Stops with
/// [`RunError::Integration`] when the pair cannot go on or the run takes more steps than
/// fixed-step RK4 at the scenario's `dt_secs` would (`duration / dt`): past that, the
/// right-hand side is too stiff or too rough there for error control to pay.
fn run_embedded(
    model: &Model,
    how: EmbeddedRun,
    state: &mut LoopState,
    ctrl: &mut Controllers,
    acc: &mut MetricsAccumulator,
    progress: Option<&indicatif::ProgressBar>,
    emit: &mut EmitFn<'_>,
) -> (StepStats, Option<RunError>) {
    let n_outputs = model.output_count();
    let t_end = n_outputs as f64 * model.output_every;
    let budget = (model.duration / model.dt).ceil() as u64;
    let mut ev = FlatLoop::new(model, state);
    let mut y = vec![0.0; state.flat_len()];
    state.write_flat(&mut y);
    let mut out = y.clone();
    let mut out_state = state.clone();
    let mut integ = Embedded::new(
        how.pair,
        how.tol,
        0.0,
        &y,
        t_end,
        &mut |t, y: &[f64], dy: &mut [f64]| ev.eval(ctrl, t, y, dy),
    );
    let stop = |time: f64, reason: String| RunError::Integration {
        method: how.pair.name().to_string(),
        time,
        reason,
    };
    let mut k = 1usize;
    while k <= n_outputs {
        let st = integ.stats();
        if st.accepted + st.rejected >= budget {
            let e = stop(
                integ.t(),
                format!(
                    "{} steps ({} rejected) are as many as fixed-step RK4 at dt_secs = {} s would take for the whole run; at rtol = {:e} the right-hand side is too stiff or too rough here for error control (use integrator = \"rk4\" or a looser rtol)",
                    st.accepted + st.rejected,
                    st.rejected,
                    model.dt,
                    how.tol.rtol
                ),
            );
            return (integ.stats(), Some(e));
        }
        if let Err(e) = integ.step(t_end, t_end, &mut |t, y: &[f64], dy: &mut [f64]| {
            ev.eval(ctrl, t, y, dy)
        }) {
            return (integ.stats(), Some(stop(integ.t(), e.to_string())));
        }
        state.read_flat(integ.y());
        if let Err(e) = check_state(&state.robots, &state.theta_hat, integ.t()) {
            return (integ.stats(), Some(e));
        }
        acc.observe_step(&state.robots, &state.theta_hat, None);
        // the output samples in this step, from its dense output (the step's end exactly)
        while k <= n_outputs {
            let tk = k as f64 * model.output_every;
            if tk > integ.t() {
                break;
            }
            let sample = if tk == integ.t() {
                &*state
            } else {
                integ.dense_at(tk, &mut out, &mut |t, y: &[f64], dy: &mut [f64]| {
                    ev.eval(ctrl, t, y, dy)
                });
                out_state.read_flat(&out);
                &out_state
            };
            if let Err(e) = emit(k, tk, sample, ctrl, acc) {
                return (integ.stats(), Some(e));
            }
            if let Some(pb) = progress {
                pb.inc(1);
            }
            k += 1;
        }
    }
    (integ.stats(), None)
}

/// World velocity of each robot (for observers).
pub fn world_velocities(model: &Model, robots: &[RobotState]) -> Vec<Vector2<f64>> {
    robots
        .iter()
        .zip(&model.robots)
        .map(|(r, m): (&RobotState, &RobotModel)| r.world_velocity(m))
        .collect()
}
