//! The sense → control pass of an update, for every robot at once: what a plant calls through
//! [`Control`].
//!
//! ```text
//! sense    each robot's heading vector, position and world velocity; the non-neighbour index
//!          (and the sensing index, when a law declares a sensing radius)
//! edges    every graph edge's pair term and relative position, once (both ends read them)
//! control  each robot's law on its local view (LawView): its command, the rate of its
//!          continuous state, then its estimate's rate (by default (15)-(16))
//! ```

use nalgebra::Vector2;
use rayon::prelude::*;

use crate::adaptation::{AdaptiveLaw, Theta};
use crate::control::view::{EdgeSense, Link, SensingPass};
use crate::control::{
    Command, FormationLaw, LawState, LawView, LocalField, OwnView, PairTerm, RobotController,
};
use crate::geometry::NearLists;
use crate::geometry::sensing::SensingShapes;
use crate::parallel::{self, Execution, KeepWarm, PARALLEL_CHUNK, PARALLEL_MIN_ROBOTS};
use crate::plant::{Control, RobotModel, RobotState};
use crate::potential::PairPotential;
use crate::reference::LeaderState;
use crate::scenario::Model;
use crate::world::World;

/// Where each robot's law state lives in the flat vectors, and its names: what observers need
/// to show it (`trajectory.csv` columns, Rerun plots).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LawLayout {
    /// Each robot's continuous state names.
    pub continuous: Vec<Vec<String>>,
    /// Each robot's sampled state names.
    pub sampled: Vec<Vec<String>>,
    continuous_start: Vec<usize>,
    sampled_start: Vec<usize>,
}

impl LawLayout {
    fn of(specs: &[LawState]) -> Self {
        let starts = |len: &dyn Fn(&LawState) -> usize| {
            let mut v = Vec::with_capacity(specs.len() + 1);
            v.push(0);
            for s in specs {
                v.push(v[v.len() - 1] + len(s));
            }
            v
        };
        let names = |vars: &dyn Fn(&LawState) -> &[crate::control::StateVar]| {
            specs
                .iter()
                .map(|s| vars(s).iter().map(|v| v.name.clone()).collect())
                .collect()
        };
        Self {
            continuous: names(&|s| &s.continuous),
            sampled: names(&|s| &s.sampled),
            continuous_start: starts(&|s| s.continuous.len()),
            sampled_start: starts(&|s| s.sampled.len()),
        }
    }

    /// Robot `i`'s continuous state in the flat vector: its range.
    pub fn continuous_range(&self, i: usize) -> std::ops::Range<usize> {
        self.continuous_start[i]..self.continuous_start[i + 1]
    }

    /// Robot `i`'s sampled state in the flat vector: its range.
    pub fn sampled_range(&self, i: usize) -> std::ops::Range<usize> {
        self.sampled_start[i]..self.sampled_start[i + 1]
    }

    /// Length of the flat continuous state.
    pub fn continuous_len(&self) -> usize {
        self.continuous_start.last().copied().unwrap_or(0)
    }

    /// Length of the flat sampled state.
    pub fn sampled_len(&self) -> usize {
        self.sampled_start.last().copied().unwrap_or(0)
    }

    /// The robot whose continuous state holds flat index `k`.
    pub fn robot_of_continuous(&self, k: usize) -> usize {
        self.continuous_start.partition_point(|&s| s <= k) - 1
    }

    /// Every name, continuous then sampled, each once, in the order robots first declare them:
    /// the columns of `trajectory.csv`.
    pub fn columns(&self) -> Vec<String> {
        let mut cols: Vec<String> = Vec::new();
        for names in self.continuous.iter().chain(&self.sampled) {
            for n in names {
                if !cols.contains(n) {
                    cols.push(n.clone());
                }
            }
        }
        cols
    }

    /// Whether no robot's law has state of its own.
    pub fn is_empty(&self) -> bool {
        self.continuous_len() == 0 && self.sampled_len() == 0
    }
}

/// The laws' state at an output sample, for observers.
#[derive(Debug, Clone, Copy, Default)]
pub struct LawSample<'a> {
    /// Where each robot's state is and its names (`None`: no law has state).
    pub layout: Option<&'a LawLayout>,
    /// The continuous state, flat.
    pub continuous: &'a [f64],
    /// The sampled state, flat.
    pub sampled: &'a [f64],
}

impl LawSample<'_> {
    /// Robot `i`'s named values, continuous then sampled.
    pub fn of(&self, i: usize) -> Vec<(&str, f64)> {
        let Some(l) = self.layout else {
            return Vec::new();
        };
        let c = (l.continuous[i].iter()).zip(&self.continuous[l.continuous_range(i)]);
        let s = (l.sampled[i].iter()).zip(&self.sampled[l.sampled_range(i)]);
        c.chain(s).map(|(n, v)| (n.as_str(), *v)).collect()
    }
}

/// What every robot's view in one pass has in common, looked up once per pass.
#[derive(Clone, Copy)]
struct PassFlags {
    sense_all: bool,
    world_empty: bool,
    has_state: bool,
    sensing: bool,
    /// This evaluation is at the full state of the last sampled-state update (see
    /// [`Controllers::sample`]).
    at_sample: bool,
}

/// The index of sensed entries, built when some law declares a sensing radius.
struct Sensing {
    shapes: SensingShapes,
    near: NearLists,
    /// The near lists' reach: the largest radius plus twice the largest shape reach, m.
    reach: f64,
    radii: Vec<f64>,
}

/// The sense → control part of an update, with its buffers allocated once (nothing is
/// allocated per evaluation of laws without state).
///
/// Sensing includes each graph edge's [`PairTerm`] and relative position, evaluated once per
/// edge from the sensed positions of its ends (both ends read them; see
/// [`PairTerm::seen_from_other_end`]). Each robot's law then reads only shared, already-sensed
/// data and writes only its own command and rates, so the edges and the laws are evaluated in
/// parallel (rayon, [`PARALLEL_MIN_ROBOTS`] robots and more) with results bit-identical for any
/// number of threads: every robot's arithmetic is the same sequence of operations whichever
/// thread runs it, and nothing is reduced across robots. Call it from inside a rayon pool (the
/// CLI builds the global pool with `use_current_thread`, or use `ThreadPool::install`): from
/// any other thread each parallel pass also has to hand the work over and wake the caller up
/// again.
///
/// Every robot runs its own law object, `laws[i]`: equal laws are not merged (a law's
/// `PartialEq`, if it has one, is never consulted).
pub struct Controllers<'m, L: FormationLaw = RobotController> {
    model: Shared<'m, Model>,
    /// The scenario's `[adaptation]` (15)-(16), which every view carries.
    adaptation: AdaptiveLaw,
    world: World,
    leaders: Vec<LeaderState>,
    /// Time at which `leaders` were sampled (NaN before the first): stages at the same time
    /// (RK4's two midpoints, an output after a step's end) sample the references once.
    leaders_t: f64,
    laws: Shared<'m, [L]>,
    /// The distinct body models (the crate's own type, whose equality is exact) and which one
    /// each robot has, so that an evaluation reads a few bytes per robot.
    bodies: Vec<RobotModel>,
    robots: Vec<RobotSlot>,
    /// Neighbours of every robot, concatenated in graph order: robot `i`'s are
    /// `nbrs[nbr_start[i]..nbr_start[i + 1]]`.
    nbr_start: Vec<u32>,
    nbrs: Vec<Link>,
    /// Every edge's ends `(i, j)`, `i < j`, and its index into `potentials`.
    edges: Vec<EdgeSlot>,
    potentials: Vec<PairPotential>,
    /// Every edge's [`PairTerm`] and `z` at the state being evaluated, seen from its lower
    /// endpoint.
    edge_terms: Vec<EdgeSense>,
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
    layout: LawLayout,
    /// The continuous state at `t = 0` as the laws declare it.
    declared0: Vec<f64>,
    /// The sampled state, and its next value while it is updated.
    sampled: Vec<f64>,
    sampled_next: Vec<f64>,
    /// Rates of the continuous state for the entry points that do not return them.
    scratch_rates: Vec<f64>,
    sensing: Option<Sensing>,
    /// The time (its bits) and robots of the last sampled-state update, until the next
    /// evaluation compares its own with them: an evaluation at exactly that state is told so
    /// (`LawView::at_sample`), so that a law may reuse what it computed at the sample. Only
    /// when some law is not a function of its view; otherwise `held` serves that evaluation.
    sample: Option<(u64, Vec<RobotState>)>,
    /// Whether every law is a function of its view ([`FormationLaw::is_function_of_view`]):
    /// then the sampled-state update also computes the commands at the sample, into `held`.
    function_of_view: bool,
    held: Option<Held>,
}

/// What one evaluation of the laws is made from: the time, the sensed robots and their
/// heading vectors (when the plant hands them over), the estimates and the laws' continuous
/// state.
#[derive(Clone, Copy)]
struct Inputs<'a> {
    t: f64,
    robots: &'a [RobotState],
    facing: Option<&'a [Vector2<f64>]>,
    theta_hat: &'a [Theta],
    law_state: &'a [f64],
}

/// What a pass reads and does not own: borrowed for a run (the caller's model and laws), or
/// shared, for a [`crate::sim::Simulation`] that owns its run.
pub(crate) enum Shared<'a, T: ?Sized> {
    Borrowed(&'a T),
    Owned(std::sync::Arc<T>),
}

impl<T: ?Sized> std::ops::Deref for Shared<'_, T> {
    type Target = T;

    #[inline]
    fn deref(&self) -> &T {
        match self {
            Self::Borrowed(x) => x,
            Self::Owned(x) => x,
        }
    }
}

/// Are the two robot states the same, every number to the bit?
fn same_robots(a: &[RobotState], b: &[RobotState]) -> bool {
    a.len() == b.len()
        && a.iter().zip(b).all(|(a, b)| {
            [a.position.x, a.position.y, a.heading, a.nu.x, a.nu.y]
                .iter()
                .zip([b.position.x, b.position.y, b.heading, b.nu.x, b.nu.y])
                .all(|(x, y)| x.to_bits() == y.to_bits())
        })
}

/// `buf` cut into `n` consecutive slices, robot `i`'s `len(i)` long.
fn per_robot(mut buf: &mut [f64], n: usize, len: impl Fn(usize) -> usize) -> Vec<&mut [f64]> {
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let (mine, rest) = std::mem::take(&mut buf).split_at_mut(len(i));
        out.push(mine);
        buf = rest;
    }
    out
}

/// A robot's slices of the sampled state, and of `θ̂`'s and the law state's rates.
type HoldSlot<'a> = (&'a mut [f64], (&'a mut Theta, &'a mut [f64]));

/// Every robot's command at the last sampled-state update, with what it was computed from
/// (the sample's time, robots, heading vectors, `θ̂` and law state): an evaluation from the
/// same inputs, to the bit, is handed these instead of evaluating the laws again (see
/// [`FormationLaw::is_function_of_view`]).
#[derive(Default)]
struct Held {
    t: u64,
    robots: Vec<RobotState>,
    facing: Option<Vec<Vector2<f64>>>,
    theta_hat: Vec<Theta>,
    law_state: Vec<f64>,
    cmds: Vec<Command>,
    rates: Vec<Theta>,
    law_rates: Vec<f64>,
}

impl Held {
    /// Are these the inputs the commands were computed from, to the bit?
    fn is_from(&self, at: &Inputs<'_>) -> bool {
        fn same<'a>(
            a: impl IntoIterator<Item = &'a f64>,
            b: impl IntoIterator<Item = &'a f64>,
        ) -> bool {
            a.into_iter()
                .map(|x| x.to_bits())
                .eq(b.into_iter().map(|x| x.to_bits()))
        }
        self.t == at.t.to_bits()
            && same_robots(&self.robots, at.robots)
            && match (&self.facing, at.facing) {
                (None, None) => true,
                (Some(a), Some(b)) => same(
                    a.iter().flat_map(|p| p.as_slice()),
                    b.iter().flat_map(|p| p.as_slice()),
                ),
                _ => false,
            }
            && same(
                self.theta_hat.iter().flat_map(|th| th.as_slice()),
                at.theta_hat.iter().flat_map(|th| th.as_slice()),
            )
            && same(&self.law_state, at.law_state)
    }
}

impl<'m> Controllers<'m> {
    /// For `model`, with the paper's laws of its scenario.
    pub fn new(model: &'m Model) -> Self {
        Self::with_laws(model, model.controllers())
    }
}

impl<'m, L: FormationLaw> Controllers<'m, L> {
    /// For `model`, robot `i` running `laws[i]` (one law per robot).
    ///
    /// # Panics
    /// If `laws` does not hold one law per robot.
    pub fn with_laws(model: &'m Model, laws: &'m [L]) -> Self {
        Self::of(Shared::Borrowed(model), Shared::Borrowed(laws))
    }

    /// [`Self::with_laws`] for a model and laws it shares (a [`crate::sim::Simulation`] that
    /// owns its run).
    ///
    /// # Panics
    /// If `laws` does not hold one law per robot.
    pub fn sharing(model: std::sync::Arc<Model>, laws: std::sync::Arc<[L]>) -> Self {
        Self::of(Shared::Owned(model), Shared::Owned(laws))
    }

    fn of(model: Shared<'m, Model>, laws: Shared<'m, [L]>) -> Self {
        assert_eq!(laws.len(), model.len(), "one law per robot");
        let n = model.len();
        let mut nbr_start = Vec::with_capacity(n + 1);
        let mut nbrs = Vec::new();
        nbr_start.push(0);
        for i in 0..n {
            nbrs.extend(model.graph().neighbours(i).iter().map(|nb| Link {
                robot: index32(nb.robot),
                edge: index32(nb.edge),
            }));
            nbr_start.push(index32(nbrs.len()));
        }
        let any_neighbour_velocity = laws.iter().any(FormationLaw::reads_neighbour_velocities);
        let mut bodies = Vec::new();
        let robots = (0..n)
            .map(|i| RobotSlot {
                body: table_index(&mut bodies, model.robots()[i]),
                leader: model.leader_of()[i].map_or(NO_LEADER, index32),
            })
            .collect();
        let mut potentials = Vec::new();
        let edges = (model.graph().edges().iter().zip(model.edge_potentials()))
            .map(|(e, pot)| EdgeSlot {
                i: index32(e.i),
                j: index32(e.j),
                potential: table_index(&mut potentials, *pot),
            })
            .collect();
        let function_of_view = laws.iter().all(FormationLaw::is_function_of_view);
        let specs: Vec<LawState> = laws.iter().map(FormationLaw::state).collect();
        let layout = LawLayout::of(&specs);
        let declared0 = specs
            .iter()
            .flat_map(|s| s.continuous.iter().map(|v| v.initial))
            .collect();
        let sampled: Vec<f64> = specs
            .iter()
            .flat_map(|s| s.sampled.iter().map(|v| v.initial))
            .collect();
        let radii: Vec<f64> = laws.iter().map(|l| l.sensing_radius().max(0.0)).collect();
        let radius_max = radii.iter().copied().fold(0.0, f64::max);
        let sensing = (radius_max > 0.0).then(|| {
            let shapes = SensingShapes::new(model.shapes(), model.obstacles());
            let reach = radius_max + 2.0 * shapes.max_reach();
            Sensing {
                shapes,
                near: NearLists::default(),
                reach,
                radii,
            }
        });
        let world = World::new(
            model.avoidance(),
            model.obstacles(),
            model.shapes(),
            model.graph(),
            model.edge_potentials(),
        );
        let edge_terms = vec![EdgeSense::default(); model.graph().edges().len()];
        Self {
            adaptation: *model.adaptation(),
            leaders: Vec::with_capacity(model.leader_robots().len()),
            model,
            world,
            leaders_t: f64::NAN,
            laws,
            bodies,
            robots,
            nbr_start,
            nbrs,
            edges,
            potentials,
            edge_terms,
            any_neighbour_velocity,
            parallel_from: PARALLEL_MIN_ROBOTS,
            positions: vec![Vector2::zeros(); n],
            velocities: vec![Vector2::zeros(); n],
            facing: vec![Vector2::x(); n],
            warm: KeepWarm::default(),
            scratch_rates: vec![0.0; layout.continuous_len()],
            sample: None,
            function_of_view,
            held: None,
            sampled_next: sampled.clone(),
            sampled,
            declared0,
            layout,
            sensing,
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

    /// Where each robot's law state lives, and its names.
    pub fn layout(&self) -> &LawLayout {
        &self.layout
    }

    /// The laws' sampled state, flat (see [`Self::layout`]).
    pub fn sampled(&self) -> &[f64] {
        &self.sampled
    }

    /// The laws' continuous state at `t = 0` for the robots at `robots` with estimates
    /// `theta_hat`: the declared initial values, as each law's
    /// [`FormationLaw::init_state`] sets them from its first view.
    pub fn initial_law_state(&mut self, robots: &[RobotState], theta_hat: &[Theta]) -> Vec<f64> {
        let declared = self.declared0.clone();
        if declared.is_empty() {
            return declared;
        }
        let mut out = declared.clone();
        self.prepare(0.0, robots, None, Execution::Serial);
        let at = Inputs {
            t: 0.0,
            robots,
            facing: None,
            theta_hat,
            law_state: &declared,
        };
        let flags = self.flags();
        for i in 0..robots.len() {
            let range = self.layout.continuous_range(i);
            self.with_view(flags, &at, i, |law, view| {
                law.init_state(view, &mut out[range]);
            });
        }
        out
    }

    /// Calls `f(i, view)` with robot `i`'s view at `t` of `robots` with estimates `theta_hat`
    /// and the laws' continuous state `law_state`: what its law would see there. No law is
    /// called.
    pub fn for_each_view(
        &mut self,
        t: f64,
        robots: &[RobotState],
        theta_hat: &[Theta],
        law_state: &[f64],
        f: &mut dyn FnMut(usize, &LawView<'_>),
    ) {
        self.prepare(t, robots, None, Execution::Serial);
        let at = Inputs {
            t,
            robots,
            facing: None,
            theta_hat,
            law_state,
        };
        let flags = self.flags();
        for i in 0..robots.len() {
            self.with_view(flags, &at, i, |_, view| f(i, view));
        }
    }

    /// Senses `robots` at `t` and evaluates every robot's law: commands into `cmds`, `θ̂̇` into
    /// `rates`. Laws with continuous state see it at its initial value (see
    /// [`Self::evaluate_with_state`]).
    pub fn evaluate(
        &mut self,
        t: f64,
        robots: &[RobotState],
        theta_hat: &[Theta],
        cmds: &mut [Command],
        rates: &mut [Theta],
    ) {
        let declared = std::mem::take(&mut self.declared0);
        let mut scratch = std::mem::take(&mut self.scratch_rates);
        self.evaluate_with_state(t, robots, theta_hat, &declared, cmds, rates, &mut scratch);
        self.declared0 = declared;
        self.scratch_rates = scratch;
    }

    /// [`Self::evaluate`] at the laws' continuous state `law_state` (see [`Self::layout`]),
    /// its rates into `law_rates`.
    #[allow(clippy::too_many_arguments)]
    pub fn evaluate_with_state(
        &mut self,
        t: f64,
        robots: &[RobotState],
        theta_hat: &[Theta],
        law_state: &[f64],
        cmds: &mut [Command],
        rates: &mut [Theta],
        law_rates: &mut [f64],
    ) {
        self.evaluate_sensed(
            t,
            robots,
            None,
            theta_hat,
            law_state,
            cmds,
            rates,
            law_rates,
            Execution::Pool,
            |c, out| *out = c,
        );
    }

    /// What a plant needs of [`Self::evaluate`]: each robot's force `τ` into `forces` and `θ̂̇`
    /// into `rates`, nothing else stored. `facing`, when given, is each robot's
    /// `(cos ψ, sin ψ)` (`facing[i]`, a unit vector along `robots[i].heading`), as the physics
    /// plant reads it from the bodies' rotations. Laws with continuous state see it at its
    /// initial value.
    pub fn forces(
        &mut self,
        t: f64,
        robots: &[RobotState],
        facing: Option<&[Vector2<f64>]>,
        theta_hat: &[Theta],
        forces: &mut [Vector2<f64>],
        rates: &mut [Theta],
    ) {
        let declared = std::mem::take(&mut self.declared0);
        let mut scratch = std::mem::take(&mut self.scratch_rates);
        self.evaluate_sensed(
            t,
            robots,
            facing,
            theta_hat,
            &declared,
            forces,
            rates,
            &mut scratch,
            Execution::Pool,
            |c, out| *out = c.force,
        );
        self.declared0 = declared;
        self.scratch_rates = scratch;
    }

    /// Updates every law's sampled state at `t` ([`FormationLaw::update_sampled`]), each from
    /// its view of `robots`.
    pub fn update_sampled_state(
        &mut self,
        t: f64,
        robots: &[RobotState],
        facing: Option<&[Vector2<f64>]>,
        theta_hat: &[Theta],
        law_state: &[f64],
    ) {
        if self.sampled.is_empty() {
            return;
        }
        let at = Inputs {
            t,
            robots,
            facing,
            theta_hat,
            law_state,
        };
        if self.function_of_view {
            self.update_and_hold(&at);
            return;
        }
        self.prepare(t, robots, facing, Execution::Serial);
        let mut next = std::mem::take(&mut self.sampled_next);
        next.copy_from_slice(&self.sampled);
        let flags = self.flags();
        for i in 0..robots.len() {
            let range = self.layout.sampled_range(i);
            self.with_view(flags, &at, i, |law, view| {
                law.update_sampled(view, &mut next[range]);
            });
        }
        self.sampled_next = std::mem::replace(&mut self.sampled, next);
        // only sensing laws are told (the filter is one): the others pay no copy
        if self.sensing.is_some() {
            let (bits, kept) = self.sample.get_or_insert_with(|| (0, Vec::new()));
            *bits = t.to_bits();
            kept.clear();
            kept.extend_from_slice(robots);
        }
    }

    /// [`Self::update_sampled_state`] for laws that are functions of their views: each robot's
    /// sampled-state update and then its command at the sample, from one view (the command's
    /// with the updated sampled state), in parallel like an evaluation; the commands are held
    /// for the evaluation at the sample (see [`Held`]).
    fn update_and_hold(&mut self, at: &Inputs<'_>) {
        let Inputs {
            t,
            robots,
            facing,
            theta_hat,
            law_state,
        } = *at;
        let n = robots.len();
        let parallel = self.prepare(t, robots, facing, Execution::Pool);
        let mut held = self.held.take().unwrap_or_default();
        held.t = t.to_bits();
        held.robots.clear();
        held.robots.extend_from_slice(robots);
        held.facing = facing.map(|f| {
            let mut v = held.facing.take().unwrap_or_default();
            v.clear();
            v.extend_from_slice(f);
            v
        });
        held.theta_hat.clear();
        held.theta_hat.extend_from_slice(theta_hat);
        held.law_state.clear();
        held.law_state.extend_from_slice(law_state);
        held.cmds.resize(n, Command::default());
        held.rates.resize(n, Theta::zeros());
        held.law_rates.resize(self.layout.continuous_len(), 0.0);
        let mut next = std::mem::take(&mut self.sampled_next);
        next.copy_from_slice(&self.sampled);
        // each robot's slices of the sampled state, of θ̂'s rates and of the state's rates
        let layout = &self.layout;
        let mut slots: Vec<HoldSlot<'_>> =
            per_robot(&mut next, n, |i| layout.sampled_range(i).len())
                .into_iter()
                .zip(
                    held.rates[..n]
                        .iter_mut()
                        .zip(per_robot(&mut held.law_rates, n, |i| {
                            layout.continuous_range(i).len()
                        })),
                )
                .collect();
        let this = &*self;
        let flags = PassFlags {
            at_sample: true,
            ..this.flags()
        };
        let chunk = if parallel { PARALLEL_CHUNK } else { n.max(1) };
        parallel::for_each_robot(
            0..n,
            &mut held.cmds[..n],
            &mut slots,
            chunk,
            &|i, cmd: &mut Command, (sampled, (rate, state_rate))| {
                this.with_view(flags, at, i, |law, view| {
                    law.update_sampled(view, sampled);
                    let view = view.with_state(view.state, sampled);
                    *cmd = law.command(&view, state_rate);
                    **rate = law.estimate_rate(&view, cmd);
                });
            },
        );
        drop(slots);
        self.sampled_next = std::mem::replace(&mut self.sampled, next);
        self.held = Some(held);
    }

    /// Sense: the leaders at `t`, every robot's heading vector, position and world velocity
    /// where some law reads the others' motion, the indices, and every edge's term. Whether the
    /// laws' pass splits its work.
    #[inline(always)]
    fn prepare(
        &mut self,
        t: f64,
        robots: &[RobotState],
        facing: Option<&[Vector2<f64>]>,
        exec: Execution,
    ) -> bool {
        let model = &*self.model;
        let n = robots.len();
        let parallel = exec.splits(n, self.parallel_from);
        if parallel {
            self.warm.period_starts();
        }
        if t.to_bits() != self.leaders_t.to_bits() {
            model.leaders().sample_all(t, &mut self.leaders);
            self.leaders_t = t;
        }
        if self.sense_all() {
            let (bodies, slots) = (&self.bodies, &self.robots);
            let sense = |(i, (f, (p, v))): Sensed<'_>| {
                *f = heading_vec(robots, facing, i);
                *p = robots[i].position;
                *v = world_velocity(&bodies[slots[i].body as usize], &robots[i], *f);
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
            if let Some(s) = &mut self.sensing {
                s.near.reset(s.reach);
            }
        }
        // every edge's pair term once, from the sensed positions of its ends: both ends' laws
        // read it (an edge evaluated by each end would give the same bits twice)
        let potentials = &self.potentials;
        let pair_term = |(sense, e): (&mut EdgeSense, &EdgeSlot)| {
            let z = robots[e.i as usize].position - robots[e.j as usize].position;
            sense.term = PairTerm::at(&potentials[e.potential as usize], z);
            sense.z = z;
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
        parallel
    }

    /// Whether every robot is sensed before the laws run: where laws read the others' motion
    /// (neighbour velocities, the non-neighbour index, sensed entries); otherwise each law
    /// senses its own robot and its neighbours' positions in the one parallel pass.
    #[inline]
    fn sense_all(&self) -> bool {
        self.any_neighbour_velocity || self.world.has_robot_repulsion() || self.sensing.is_some()
    }

    /// The flags of a pass.
    #[inline]
    fn flags(&self) -> PassFlags {
        PassFlags {
            sense_all: self.sense_all(),
            world_empty: self.world.is_empty(),
            has_state: !self.layout.is_empty(),
            sensing: self.sensing.is_some(),
            at_sample: false,
        }
    }

    /// Calls `f` with robot `i`'s law and its view (after [`Self::prepare`]; `flags` from
    /// [`Self::flags`]).
    #[inline(always)]
    fn with_view<R>(
        &self,
        flags: PassFlags,
        at: &Inputs<'_>,
        i: usize,
        f: impl FnOnce(&L, &LawView<'_>) -> R,
    ) -> R {
        let Inputs {
            t,
            robots,
            facing,
            theta_hat,
            law_state,
        } = *at;
        let r = &robots[i];
        let slot = self.robots[i];
        let body = &self.bodies[slot.body as usize];
        let (fv, v) = if flags.sense_all {
            (self.facing[i], self.velocities[i])
        } else {
            let fv = heading_vec(robots, facing, i);
            (fv, world_velocity(body, r, fv))
        };
        let own = OwnView {
            position: r.position,
            heading: r.heading,
            facing: fv,
            velocity: v,
            nu: r.nu,
            turn_rate: r.turn_rate(body),
        };
        let links = &self.nbrs[self.nbr_start[i] as usize..self.nbr_start[i + 1] as usize];
        let leader = (slot.leader != NO_LEADER).then(|| &self.leaders[slot.leader as usize]);
        let mut field = LocalField::default();
        if !flags.world_empty {
            field = self.world.obstacle_field(i, r.position, fv);
            self.world
                .add_robot_repulsion(i, &self.positions, &self.velocities, &mut field);
        }
        let (state, sampled): (&[f64], &[f64]) = if flags.has_state {
            (
                &law_state[self.layout.continuous_range(i)],
                &self.sampled[self.layout.sampled_range(i)],
            )
        } else {
            (&[], &[])
        };
        let sensing = flags
            .sensing
            .then_some(())
            .and(self.sensing.as_ref())
            .and_then(|s| {
                (s.radii[i] > 0.0).then_some(SensingPass {
                    shapes: &s.shapes,
                    near: &s.near,
                    positions: &self.positions,
                    robots,
                    velocities: &self.velocities,
                    links,
                    radius: s.radii[i],
                    at_sample: flags.at_sample,
                })
            });
        let view = LawView::of_pass(
            i,
            t,
            &own,
            leader,
            &field,
            &theta_hat[i],
            state,
            sampled,
            &self.adaptation,
            links,
            &self.edge_terms,
            self.any_neighbour_velocity.then_some(&self.velocities[..]),
            sensing,
        );
        f(&self.laws[i], &view)
    }

    /// Is this evaluation at exactly the time and robots of the last sampled-state update, to
    /// the bit? Asked once per update: the next evaluation, whatever it is, answers it.
    fn at_sample(&mut self, t: f64, robots: &[RobotState]) -> bool {
        let Some((bits, kept)) = self.sample.as_mut() else {
            return false;
        };
        let same = *bits == t.to_bits() && same_robots(kept, robots);
        *bits = f64::NAN.to_bits(); // answered: the next update sets it again
        same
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
        law_state: &[f64],
        outs: &mut [O],
        rates: &mut [Theta],
        law_rates: &mut [f64],
        exec: Execution,
        put: impl Fn(Command, &mut O) + Sync,
    ) {
        let n = robots.len();
        let at = Inputs {
            t,
            robots,
            facing,
            theta_hat,
            law_state,
        };
        if let Some(h) = &self.held
            && h.is_from(&at)
        {
            // the commands computed with the sampled-state update at this very sample
            for ((c, out), (r, held)) in h
                .cmds
                .iter()
                .zip(&mut outs[..n])
                .zip(rates[..n].iter_mut().zip(&h.rates))
            {
                put(*c, out);
                *r = *held;
            }
            law_rates.copy_from_slice(&h.law_rates);
            return;
        }
        let parallel = self.prepare(t, robots, facing, exec);
        let at_sample = self.at_sample(t, robots);
        // control: one law per robot, each writing only its own outputs
        let this = &*self;
        let flags = PassFlags {
            at_sample,
            ..this.flags()
        };
        let law = |i: usize, out: &mut O, rate: &mut Theta, state_rate: &mut [f64]| {
            this.with_view(flags, &at, i, |law, view| {
                let cmd = law.command(view, state_rate);
                *rate = law.estimate_rate(view, &cmd);
                put(cmd, out);
            });
        };
        let chunk = if parallel { PARALLEL_CHUNK } else { n.max(1) };
        if this.layout.continuous_len() == 0 {
            parallel::for_each_robot(0..n, &mut outs[..n], &mut rates[..n], chunk, &|i, o, r| {
                law(i, o, r, &mut [])
            });
        } else {
            // each robot's rates with its slice of the continuous state's rates
            let mut split: Vec<(&mut Theta, &mut [f64])> = rates[..n]
                .iter_mut()
                .zip(per_robot(law_rates, n, |i| {
                    this.layout.continuous_range(i).len()
                }))
                .collect();
            parallel::for_each_robot(0..n, &mut outs[..n], &mut split, chunk, &|i, o, rs| {
                law(i, o, rs.0, rs.1)
            });
        }
    }
}

/// `(cos ψ_i, sin ψ_i)`: the given one, else from the heading.
#[inline]
fn heading_vec(robots: &[RobotState], facing: Option<&[Vector2<f64>]>, i: usize) -> Vector2<f64> {
    match facing {
        Some(given) => given[i],
        None => {
            let (s, c) = robots[i].heading.sin_cos();
            Vector2::new(c, s)
        }
    }
}

/// `ṗ_i` in the world frame, from the heading vector `f`.
#[inline]
fn world_velocity(body: &RobotModel, r: &RobotState, f: Vector2<f64>) -> Vector2<f64> {
    match body {
        RobotModel::Unicycle(m) => r.speed_turn(m.half_track).0 * f,
        RobotModel::PointMass { .. } => r.nu,
    }
}

/// Which body model robot `i` has and which virtual leader it tracks ([`NO_LEADER`]: none).
#[derive(Debug, Clone, Copy)]
struct RobotSlot {
    body: u32,
    leader: u32,
}

const NO_LEADER: u32 = u32::MAX;

/// An edge's ends (`i < j`) and its potential's index.
#[derive(Debug, Clone, Copy)]
struct EdgeSlot {
    i: u32,
    j: u32,
    potential: u32,
}

/// Distinct entries kept in a table before it stops looking for equal ones (the look-up is
/// linear; scenarios have a handful of distinct bodies and potentials).
const TABLE_SEARCH_LIMIT: usize = 64;

/// The index of `item` in `table`, appended if it is not there (for the crate's own value
/// types, whose equality is exact).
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

impl<L: FormationLaw> Control for Controllers<'_, L> {
    #[inline]
    fn forces(
        &mut self,
        t: f64,
        robots: &[RobotState],
        facing: &[Vector2<f64>],
        theta_hat: &[Theta],
        law_state: &[f64],
        forces: &mut [Vector2<f64>],
        rates: &mut [Theta],
        law_rates: &mut [f64],
        exec: Execution,
    ) {
        self.evaluate_sensed(
            t,
            robots,
            Some(facing),
            theta_hat,
            law_state,
            forces,
            rates,
            law_rates,
            exec,
            |c, out| *out = c.force,
        );
    }

    #[inline]
    fn desired_velocities(
        &mut self,
        t: f64,
        robots: &[RobotState],
        facing: &[Vector2<f64>],
        theta_hat: &[Theta],
        law_state: &[f64],
        nu_d: &mut [Vector2<f64>],
        rates: &mut [Theta],
        law_rates: &mut [f64],
        exec: Execution,
    ) -> bool {
        self.evaluate_sensed(
            t,
            robots,
            Some(facing),
            theta_hat,
            law_state,
            nu_d,
            rates,
            law_rates,
            exec,
            |c, out| *out = c.nu_d,
        );
        true
    }

    fn sample_period(&self) -> Option<f64> {
        (!self.sampled.is_empty()).then_some(self.model.dt())
    }

    fn project_state(&self, theta_hat: &mut [Theta], law_state: &mut [f64]) -> bool {
        let adaptation = &self.adaptation;
        let mut moved = false;
        for (i, (law, th)) in self.laws.iter().zip(theta_hat).enumerate() {
            let state = &mut law_state[self.layout.continuous_range(i)];
            moved |= law.project_state(adaptation, th, state);
        }
        moved
    }

    fn update_sampled(
        &mut self,
        t: f64,
        robots: &[RobotState],
        facing: &[Vector2<f64>],
        theta_hat: &[Theta],
        law_state: &[f64],
    ) {
        self.update_sampled_state(t, robots, Some(facing), theta_hat, law_state);
    }
}
