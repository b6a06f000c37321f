//! The sense → control pass of an update, for every robot at once: what a plant calls through
//! [`Control`].
//!
//! ```text
//! sense    each robot's heading vector, position and world velocity; the non-neighbour index
//! edges    every graph edge's pair term, once (both ends read it)
//! control  each robot's law on its local view, then its adaptive law's rate (15)-(16)
//! ```

use nalgebra::Vector2;
use rayon::prelude::*;

use crate::adaptation::Theta;
use crate::control::{
    Command, FormationLaw, LocalField, NeighbourView, OwnView, PairTerm, RobotController,
};
use crate::parallel::{self, Execution, KeepWarm, PARALLEL_CHUNK, PARALLEL_MIN_ROBOTS};
use crate::plant::{Control, RobotModel, RobotState};
use crate::potential::PairPotential;
use crate::reference::LeaderState;
use crate::scenario::Model;
use crate::world::World;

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
pub struct Controllers<'m, L: FormationLaw = RobotController> {
    model: &'m Model,
    world: World,
    leaders: Vec<LeaderState>,
    /// Time at which `leaders` were sampled (NaN before the first): stages at the same time
    /// (RK4's two midpoints, an output after a step's end) sample the references once.
    leaders_t: f64,
    /// The distinct laws (with the body model they act on) and which one each robot runs, so
    /// that an evaluation reads a few bytes per robot instead of a copy of both (everything
    /// here is read once per evaluation, often after Rapier's step has emptied the caches).
    laws: Vec<(L, RobotModel)>,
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
    /// For `model`, with the paper's laws of its scenario.
    pub fn new(model: &'m Model) -> Self {
        Self::with_laws(model, &model.controllers)
    }
}

impl<'m, L: FormationLaw> Controllers<'m, L> {
    /// For `model`, robot `i` running `laws[i]` (one law per robot).
    ///
    /// # Panics
    /// If `laws` does not hold one law per robot.
    pub fn with_laws(model: &'m Model, laws: &[L]) -> Self {
        assert_eq!(laws.len(), model.len(), "one law per robot");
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
        let any_neighbour_velocity = laws.iter().any(FormationLaw::reads_neighbour_velocities);
        let mut table = Vec::new();
        let robots = (0..n)
            .map(|i| RobotSlot {
                law: table_index(&mut table, (laws[i].clone(), model.robots[i])),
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
        Self {
            model,
            world: World::new(
                &model.avoidance,
                &model.obstacles,
                &model.shapes,
                &model.graph,
                &model.edge_potentials,
            ),
            leaders: Vec::with_capacity(model.leader_robots.len()),
            leaders_t: f64::NAN,
            laws: table,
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
        self.evaluate_sensed(
            t,
            robots,
            None,
            theta_hat,
            cmds,
            rates,
            Execution::Pool,
            |c, out| *out = c,
        );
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
        self.evaluate_sensed(
            t,
            robots,
            facing,
            theta_hat,
            forces,
            rates,
            Execution::Pool,
            |c, out| *out = c.force,
        );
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
        exec: Execution,
        put: impl Fn(Command, &mut O) + Sync,
    ) {
        let model = self.model;
        let n = robots.len();
        let parallel = exec.splits(n, self.parallel_from);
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
        parallel::for_each_robot(0..n, &mut outs[..n], &mut rates[..n], chunk, &law);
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

impl<L: FormationLaw> Control for Controllers<'_, L> {
    #[inline]
    fn forces(
        &mut self,
        t: f64,
        robots: &[RobotState],
        facing: &[Vector2<f64>],
        theta_hat: &[Theta],
        forces: &mut [Vector2<f64>],
        rates: &mut [Theta],
        exec: Execution,
    ) {
        self.evaluate_sensed(
            t,
            robots,
            Some(facing),
            theta_hat,
            forces,
            rates,
            exec,
            |c, out| *out = c.force,
        );
    }
}
