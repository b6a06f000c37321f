//! The physics plant: every robot a Rapier rigid body, driven by wheel forces, held to the
//! nonholonomic constraint at velocity level, colliding with real shapes.
//!
//! One control period (the command held for `steps_per_control` physics steps):
//!
//! ```text
//! sense      pose of P (the body origin); u = v_P·h and ω from the body's velocities
//!            (+ seeded sensor noise if configured)
//! control    the same RobotController / AdaptiveLaw code as the ideal plant
//! repeat steps_per_control times:
//!   actuate  F_R along h at the right wheel P − b n, F_L at the left wheel P + b n
//!            (point masses: the force at the centre of mass); saturation if configured
//!   step     PhysicsPipeline::step (contacts, friction, restitution)
//!   enforce  impulse J n at P with J = −(v_P·n) / (1/m + (r×n)²/I_c), r = P − c, so that P's
//!            lateral velocity is exactly zero; with slip on, |J| ≤ μ m g dt and the rest slides
//!   contact  touching pairs from the narrow phase (first time, deepest penetration), clearance
//!            of every robot pair the broad phase brought close, from parry distance queries
//!            (skipped for a pair whose bounding discs are already farther apart than the
//!            smallest clearance so far: it cannot lower it)
//! adapt      θ̂ += T θ̂̇ (the rate of (15)-(16) held over the period T)
//! ```
//!
//! The body's frame origin is P; its mass properties are set explicitly (mass `m`, centre of
//! mass at `(d_c, 0)`, inertia `I_c` about it) and its collider carries no mass, so with no
//! contact its reduced dynamics are exactly spec §2. This module is the only place that speaks
//! Rapier; every conversion between glam and nalgebra happens here.
//!
//! Cost: each physics step is linear in the number of robots plus the pairs the broad phase
//! reports, and allocates nothing once the buffers have grown (the heading of each body is read
//! once per step and shared by the constraint, the next actuation and the sensing; contact
//! episodes are kept only for the pairs that currently touch).

use std::sync::atomic::{AtomicUsize, Ordering};

use nalgebra::Vector2;
use rand::Rng;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use rapier2d_f64::prelude::*;

use crate::adaptation::Theta;
use crate::geometry::{shared_shape, signed_distance};
use crate::parallel::{self, CONCURRENT_MIN_ROBOTS, Execution, KeepWarm};
use crate::plant::{
    ContactPoint, ContactRecord, Control, Figure, LoopState, Part, Plant, PlantExtras,
    PlantFigures, PlantReport, RobotModel, RobotState, Robots, Sample, StepFailure,
};
use crate::shape::Obstacle;

const OBSTACLE_TAG: u128 = 1 << 64;

/// A contact deeper than this fraction of the smaller robot's bounding radius stops the run:
/// Rapier separates overlapping shapes over several steps, and a step that lets two robots sink
/// this far into each other (or into an obstacle) has stopped simulating contact. Robots whose
/// controllers keep them apart never come near it: of the shipped scenarios at their own step,
/// the deepest contact (`unicycle_pose`) is 4.7·10⁻⁵ m, 0.04 % of its robots' 0.125-m radius.
pub const MAX_PENETRATION_FRACTION: f64 = 0.5;

fn gv(v: Vector2<f64>) -> Vector {
    Vector::new(v.x, v.y)
}

fn nv(v: Vector) -> Vector2<f64> {
    Vector2::new(v.x, v.y)
}

/// Physics-plant settings after validation.
#[derive(Debug, Clone, PartialEq)]
pub struct PhysicsConfig {
    /// Rapier step, s.
    pub dt: f64,
    /// Physics steps per control update (≥ 1).
    pub steps_per_control: usize,
    /// Coulomb friction.
    pub friction: f64,
    /// Restitution.
    pub restitution: f64,
    /// Traction saturation, N.
    pub traction_limit: Option<f64>,
    /// `(μ, g)` of wheel slip.
    pub slip: Option<(f64, f64)>,
    /// Sensor noise: `(σ_position, σ_heading, σ_velocity, seed)`.
    pub noise: Option<(f64, f64, f64, u64)>,
    /// Commands computed during the previous control period, from its sample (one period of
    /// computation delay), while the engine steps.
    pub concurrent_control: bool,
}

impl PhysicsConfig {
    /// The control period `T`: `steps_per_control` Rapier steps, s.
    pub fn control_period(&self) -> f64 {
        self.dt * self.steps_per_control as f64
    }
}

/// What the physics plant reports to observers and metrics.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PhysicsReport {
    /// Every contact episode so far.
    pub contacts: Vec<ContactRecord>,
    /// Rapier collision-start events so far (speculative contacts included).
    pub collision_events: usize,
    /// Contact points touching at the last step.
    pub contact_points: Vec<ContactPoint>,
    /// Smallest signed clearance of any pair the broad phase brought close (negative: the
    /// deepest overlap), m.
    pub min_clearance_close_pairs: f64,
    /// Largest `|v_P·n|` left after the constraint, over all robots and steps, m/s.
    pub max_lateral_velocity: f64,
    /// Sideways distance slid because friction could not give the constraint impulse, m.
    pub slip_distance: f64,
    /// Physics steps in which some wheel force was saturated.
    pub saturated_steps: usize,
    /// Physics steps taken.
    pub steps: usize,
    /// The wheel (or body) forces that acted over the last control period, per robot: the
    /// commands after saturation, and with concurrent control the previous period's, N.
    pub applied_forces: Vec<Vector2<f64>>,
}

impl PhysicsReport {
    /// An empty report.
    pub fn new() -> Self {
        Self {
            min_clearance_close_pairs: f64::INFINITY,
            ..Self::default()
        }
    }
}

/// A pair of parts that touches now: its episode in [`PhysicsReport::contacts`].
#[derive(Debug, Clone, Copy)]
struct Touch {
    key: (Part, Part),
    episode: usize,
    /// Still touching at the step being processed.
    seen: bool,
}

/// Counts Rapier's collision-start events (no channel, no allocation).
#[derive(Debug, Default)]
struct StartCounter(AtomicUsize);

impl EventHandler for StartCounter {
    fn handle_collision_event(
        &self,
        _bodies: &RigidBodySet,
        _colliders: &ColliderSet,
        event: CollisionEvent,
        _contact_pair: Option<&ContactPair>,
    ) {
        if event.started() {
            self.0.fetch_add(1, Ordering::Relaxed);
        }
    }

    fn handle_contact_force_event(
        &self,
        _dt: Real,
        _bodies: &RigidBodySet,
        _colliders: &ColliderSet,
        _contact_pair: &ContactPair,
        _total_force_magnitude: Real,
    ) {
    }

    fn handle_soft_body_tear_event(&self, _soft_bodies: &SoftBodySet, _event: &SoftBodyTearEvent) {}
}

/// The body's heading: `(cos ψ, sin ψ)` read once after each step straight from Rapier's
/// rotation (a unit complex number), and the continuous angle `ψ` (not wrapped to (−π, π])
/// advanced by the step's turn. No trigonometric function per step in the usual case.
#[derive(Debug, Clone, Copy, Default)]
struct Heading {
    cos: f64,
    sin: f64,
    psi: f64,
}

impl Heading {
    /// The body's rotation, taken to be the angle `psi` (the scenario's initial heading).
    fn start(b: &RigidBody, psi: f64) -> Self {
        let r = b.rotation();
        Self {
            cos: r.re,
            sin: r.im,
            psi,
        }
    }

    /// The heading of `b` after a step from `self`: `ψ` grows by the angle between the two
    /// rotations, so it stays continuous across ±π.
    fn follow(self, b: &RigidBody) -> Self {
        let r = b.rotation();
        let (c, s) = (
            self.cos * r.re + self.sin * r.im,
            self.cos * r.im - self.sin * r.re,
        );
        Self {
            cos: r.re,
            sin: r.im,
            psi: self.psi + turn_angle(c, s),
        }
    }
}

/// `atan2(s, c)`, the angle of the rotation `(c, s)` in (−π, π], for the small turns of one
/// step by the Taylor series of `atan(s/c)` (a few multiplications instead of a libm call of
/// some 250 instructions); `atan2` itself for turns over `atan(1/8) ≈ 7°` per step. Where the
/// series is used (`|x| ≤ 1/8`) the first term left out, `x¹⁷/17`, is below `2e-17 |x|`: under
/// half an ulp of the result.
fn turn_angle(c: f64, s: f64) -> f64 {
    if c > 0.0 && s.abs() <= 0.125 * c {
        let x = s / c;
        let x2 = x * x;
        // atan x = x − x³/3 + x⁵/5 − … − x¹⁵/15, in Horner form
        let tail = 1.0 / 9.0 + x2 * (-1.0 / 11.0 + x2 * (1.0 / 13.0 - x2 / 15.0));
        x * (1.0 + x2 * (-1.0 / 3.0 + x2 * (1.0 / 5.0 + x2 * (-1.0 / 7.0 + x2 * tail))))
    } else {
        s.atan2(c)
    }
}

/// Seeded Gaussian noise on what the controllers sense.
struct SensorNoise {
    /// Standard deviations: position (m), heading (rad), velocity (m/s).
    sigma: (f64, f64, f64),
    rng: ChaCha8Rng,
}

impl SensorNoise {
    fn sample(&mut self, sigma: f64) -> f64 {
        let z: f64 = self.rng.sample(StandardNormal);
        sigma * z
    }
}

/// Rapier world and everything the plant keeps between steps.
pub struct PhysicsPlant {
    /// Rapier's bodies, colliders, pipeline and parameters.
    world: PhysicsWorld,
    events: StartCounter,
    handles: Vec<RigidBodyHandle>,
    /// Heading of each body at its current pose.
    headings: Vec<Heading>,
    /// Bounding radius of each robot's collider about its own origin, m.
    radii: Vec<f64>,
    models: Vec<RobotModel>,
    steps_per_control: usize,
    traction_limit: Option<f64>,
    slip: Option<(f64, f64)>,
    noise: Option<SensorNoise>,
    sensed: Vec<RobotState>,
    /// `(cos ψ, sin ψ)` of what the controllers sense.
    facing: Vec<Vector2<f64>>,
    forces: Vec<Vector2<f64>>,
    rates: Vec<Theta>,
    /// With concurrent control: the commands and rates computed during this period, from its
    /// sample, for the next one.
    next_forces: Vec<Vector2<f64>>,
    next_rates: Vec<Theta>,
    /// The rates of the laws' continuous state for this period, and (concurrent control) the
    /// next one's.
    law_rates: Vec<f64>,
    next_law_rates: Vec<f64>,
    concurrent: bool,
    /// With concurrent control: keeps the worker that computes the next commands awake (taken
    /// out while a period runs).
    warm: Option<KeepWarm>,
    /// Whether a first command exists (concurrent control computes the first one in place).
    primed: bool,
    /// Pairs touching now, sorted by key.
    touching: Vec<Touch>,
    /// State read from the bodies at the end of a period (reused).
    now: Vec<RobotState>,
    /// The first step that could not be resolved: its time and what was seen.
    unresolved: Option<(f64, String)>,
    /// The first robot whose commanded force was not finite, the period's start and the force:
    /// the period is not stepped, and the run stops on it.
    non_finite_force: Option<(usize, f64, Vector2<f64>)>,
    /// The closed loop's state at the end of the last period.
    state: LoopState,
    /// What happened so far.
    report: PhysicsReport,
    /// The control period `T`, s.
    period: f64,
    /// Control periods taken.
    periods: usize,
    /// Control periods per output interval.
    periods_per_output: usize,
}

fn part_of(co: &Collider) -> Part {
    if co.user_data >= OBSTACLE_TAG {
        Part::Obstacle((co.user_data - OBSTACLE_TAG) as usize)
    } else {
        Part::Robot(co.user_data as usize)
    }
}

fn collider_for(kind: &crate::shape::ShapeKind) -> ColliderBuilder {
    ColliderBuilder::new(shared_shape(kind))
}

impl PhysicsPlant {
    /// Builds the world: one dynamic body per robot at its initial state, fixed colliders for
    /// `obstacles`; one control period is `cfg.steps_per_control` steps of `cfg.dt`, and an
    /// output is due every `robots.output_every` seconds.
    pub fn new(cfg: &PhysicsConfig, robots: Robots<'_>, obstacles: &[Obstacle]) -> Self {
        let output_every = robots.output_every;
        let mut bodies = RigidBodySet::new();
        let mut colliders = ColliderSet::new();
        let mut handles = Vec::with_capacity(robots.models.len());
        for (i, (m, s0)) in robots.models.iter().zip(robots.initial).enumerate() {
            let h = Vector2::new(s0.heading.cos(), s0.heading.sin());
            let (builder, local_com, inertia) = match m {
                RobotModel::Unicycle(p) => {
                    let (u, w) = s0.speed_turn(p.half_track);
                    // velocity of the centre of mass from that of P: v_c = u h + ω × (d_c h)
                    let v_c = u * h + w * p.com_offset * Vector2::new(-h.y, h.x);
                    (
                        RigidBodyBuilder::dynamic()
                            .rotation(s0.heading)
                            .linvel(gv(v_c))
                            .angvel(w),
                        Vector2::new(p.com_offset, 0.0),
                        p.yaw_inertia_com,
                    )
                }
                RobotModel::PointMass { .. } => (
                    RigidBodyBuilder::dynamic()
                        .lock_rotations()
                        .linvel(gv(s0.nu)),
                    Vector2::zeros(),
                    1.0,
                ),
            };
            let rb = builder
                .translation(gv(s0.position))
                .can_sleep(false)
                .allow_fast_rotation(true)
                .additional_mass_properties(MassProperties::new(gv(local_com), m.mass(), inertia))
                .build();
            let handle = bodies.insert(rb);
            let shape = &robots.shapes[i];
            let co = collider_for(&shape.kind)
                .translation(gv(shape.offset))
                .rotation(shape.angle)
                .density(0.0)
                .friction(cfg.friction)
                .restitution(cfg.restitution)
                .active_events(ActiveEvents::COLLISION_EVENTS)
                .user_data(i as u128);
            colliders.insert_with_parent(co, handle, &mut bodies);
            bodies[handle].recompute_mass_properties_from_colliders(&colliders);
            handles.push(handle);
        }
        for (k, o) in obstacles.iter().enumerate() {
            let co = collider_for(&o.kind)
                .translation(gv(o.position))
                .rotation(o.angle)
                .friction(cfg.friction)
                .restitution(cfg.restitution)
                .user_data(OBSTACLE_TAG + k as u128);
            colliders.insert(co);
        }
        let params = IntegrationParameters {
            dt: cfg.dt,
            // exact contact data every step (no recycling of stale manifolds)
            contact_recycling: false,
            ..IntegrationParameters::default()
        };
        let noise = cfg.noise.map(|(sp, sh, sv, seed)| SensorNoise {
            sigma: (sp, sh, sv),
            rng: ChaCha8Rng::seed_from_u64(seed),
        });
        let n = robots.models.len();
        let headings = handles
            .iter()
            .zip(robots.initial)
            .map(|(&h, s0)| Heading::start(&bodies[h], s0.heading))
            .collect();
        let period = cfg.control_period();
        Self {
            world: PhysicsWorld {
                gravity: Vector::ZERO,
                integration_parameters: params,
                bodies,
                colliders,
                ..PhysicsWorld::default()
            },
            events: StartCounter::default(),
            handles,
            headings,
            radii: robots
                .shapes
                .iter()
                .map(|s| s.kind.bounding_radius())
                .collect(),
            models: robots.models.to_vec(),
            steps_per_control: cfg.steps_per_control,
            traction_limit: cfg.traction_limit,
            slip: cfg.slip,
            noise,
            sensed: vec![RobotState::default(); n],
            facing: vec![Vector2::x(); n],
            forces: vec![Vector2::zeros(); n],
            rates: vec![Theta::zeros(); n],
            next_forces: vec![Vector2::zeros(); n],
            next_rates: vec![Theta::zeros(); n],
            law_rates: vec![0.0; robots.law_state0.len()],
            next_law_rates: vec![0.0; robots.law_state0.len()],
            concurrent: cfg.concurrent_control,
            warm: Some(KeepWarm::default()),
            primed: false,
            touching: Vec::new(),
            now: vec![RobotState::default(); n],
            unresolved: None,
            non_finite_force: None,
            state: robots.initial_state(),
            report: PhysicsReport::new(),
            period,
            periods: 0,
            periods_per_output: (output_every / period).round() as usize,
        }
    }

    /// What happened so far: contacts, constraint, slip, saturation.
    pub fn report(&self) -> &PhysicsReport {
        &self.report
    }

    /// The true state of every robot, read from the bodies.
    pub fn read_states(&self, out: &mut [RobotState]) {
        for (i, &h) in self.handles.iter().enumerate() {
            out[i] = Self::state_of(&self.models[i], &self.world.bodies[h], self.headings[i]);
        }
    }

    /// The state of a robot of model `m` with body `b` whose heading is `hdg`.
    fn state_of(m: &RobotModel, b: &RigidBody, hdg: Heading) -> RobotState {
        let p = b.translation();
        match m {
            RobotModel::Unicycle(m) => {
                let v_p = b.velocity_at_point(p);
                let hd = Vector::new(hdg.cos, hdg.sin);
                let u = v_p.dot(hd);
                let w = b.angvel();
                RobotState {
                    position: nv(p),
                    heading: hdg.psi,
                    nu: Vector2::new(u + m.half_track * w, u - m.half_track * w),
                }
            }
            RobotModel::PointMass { .. } => RobotState {
                position: nv(p),
                heading: 0.0,
                nu: nv(b.linvel()),
            },
        }
    }

    /// One control period from `t`: sense, `control` (forces and `θ̂̇`), then
    /// `steps_per_control` physics steps, then `θ̂` advanced. `state` holds the true state
    /// before and after; `facing[i]` is `(cos ψ, sin ψ)` of `sensed[i]` (read from the body's
    /// rotation when sensing is exact).
    ///
    /// With `physics.concurrent_control` the steps use the commands and rates computed during
    /// the previous period (from its sample; the first period computes its own first), while
    /// `control` computes the next period's on another rayon worker (kept polling between
    /// periods by [`KeepWarm`]; `control` is told [`Execution::Serial`] there). The results
    /// do not depend on the scheduling: with one thread the two simply run one after the other.
    fn advance(
        &mut self,
        t: f64,
        state: &mut LoopState,
        report: &mut PhysicsReport,
        control: &mut dyn Control,
    ) {
        self.sense(&state.robots);
        if control.sample_period().is_some() {
            // the laws' sampled state, once per period, from what they sense at its start
            let sensed = if self.noise.is_some() {
                &self.sensed
            } else {
                &state.robots
            };
            control.update_sampled(t, sensed, &self.facing, &state.theta_hat, &state.law_state);
        }
        let mut now = std::mem::take(&mut self.now);
        // this period's commands: computed now from this sample, or (concurrent control after
        // the first period) the ones computed during the previous period
        if !self.concurrent || !self.primed {
            let sensed = if self.noise.is_some() {
                &self.sensed
            } else {
                &state.robots
            };
            control.forces(
                t,
                sensed,
                &self.facing,
                &state.theta_hat,
                &state.law_state,
                &mut self.forces,
                &mut self.rates,
                &mut self.law_rates,
                Execution::Pool,
            );
        } else {
            std::mem::swap(&mut self.forces, &mut self.next_forces);
            std::mem::swap(&mut self.rates, &mut self.next_rates);
            std::mem::swap(&mut self.law_rates, &mut self.next_law_rates);
        }
        if !self.concurrent {
            self.step_period(t, report, &mut now);
        } else {
            self.primed = true;
            // the next period's commands, from this sample, while the engine steps
            let facing = std::mem::take(&mut self.facing);
            let noisy = std::mem::take(&mut self.sensed);
            let mut next_forces = std::mem::take(&mut self.next_forces);
            let mut next_rates = std::mem::take(&mut self.next_rates);
            let mut next_law_rates = std::mem::take(&mut self.next_law_rates);
            let sensed = if self.noise.is_some() {
                &noisy
            } else {
                &state.robots
            };
            let theta_hat = &state.theta_hat;
            let law_state = &state.law_state;
            let warm = self.warm.take().unwrap_or_default();
            parallel::side_by_side(
                state.robots.len() >= CONCURRENT_MIN_ROBOTS,
                &warm,
                || self.step_period(t, report, &mut now),
                |exec| {
                    control.forces(
                        t,
                        sensed,
                        &facing,
                        theta_hat,
                        law_state,
                        &mut next_forces,
                        &mut next_rates,
                        &mut next_law_rates,
                        exec,
                    )
                },
            );
            self.warm = Some(warm);
            self.facing = facing;
            self.sensed = noisy;
            self.next_forces = next_forces;
            self.next_rates = next_rates;
            self.next_law_rates = next_law_rates;
        }
        // adapt: (15)-(16) held over the period, and the laws' continuous state the same
        // explicit step
        let period = self.period;
        for (th, r) in state.theta_hat.iter_mut().zip(&self.rates) {
            *th += period * r;
        }
        for (x, r) in state.law_state.iter_mut().zip(&self.law_rates) {
            *x += period * r;
        }
        // the laws' projection, e.g. (16), keeps |θ̂| ≤ M_θ in continuous time; an explicit step
        // over a period can leave the ball (by far, when Y is large), so the step ends on it
        control.project_state(&mut state.theta_hat, &mut state.law_state);
        if self.steps_per_control == 0 {
            self.read_states(&mut now);
        }
        // `now` becomes the state; the previous state's buffer is reused next period
        self.now = std::mem::replace(&mut state.robots, now);
    }

    /// What the controllers sense of `robots`: the heading vectors, and a noisy copy of the
    /// states when sensor noise is on.
    fn sense(&mut self, robots: &[RobotState]) {
        match &mut self.noise {
            None => {
                for (f, h) in self.facing.iter_mut().zip(&self.headings) {
                    *f = Vector2::new(h.cos, h.sin);
                }
            }
            Some(noise) => {
                self.sensed.copy_from_slice(robots);
                let (sp, sh, sv) = noise.sigma;
                for s in &mut self.sensed {
                    s.position += Vector2::new(noise.sample(sp), noise.sample(sp));
                    s.heading += noise.sample(sh);
                    s.nu += Vector2::new(noise.sample(sv), noise.sample(sv));
                }
                for (f, s) in self.facing.iter_mut().zip(&self.sensed) {
                    let (sin, cos) = s.heading.sin_cos();
                    *f = Vector2::new(cos, sin);
                }
            }
        }
    }

    /// The physics steps of one period with `self.forces` (saturated first): actuate, Rapier
    /// step, constraint, contacts; the last step reads the state into `now`.
    fn step_period(&mut self, t: f64, report: &mut PhysicsReport, now: &mut [RobotState]) {
        // a NaN or infinite force would be dropped by the engine (the robot held still), so the
        // run would look finite: it stops here, naming the robot and the force
        if let Some(i) = (self.forces.iter()).position(|f| !(f.x.is_finite() && f.y.is_finite())) {
            self.non_finite_force = Some((i, t, self.forces[i]));
            self.read_states(now);
            return;
        }
        let mut saturated = false;
        if let Some(lim) = self.traction_limit {
            for f in &mut self.forces {
                let c = f.map(|x| x.clamp(-lim, lim));
                saturated |= c != *f;
                *f = c;
            }
        }
        report.applied_forces.clear();
        report.applied_forces.extend_from_slice(&self.forces);
        for substep in 0..self.steps_per_control {
            self.actuate();
            self.world.step_with_events(&(), &self.events);
            // the last step also reads the state, in the same pass over the bodies
            let last = substep + 1 == self.steps_per_control;
            self.enforce_constraint(report, last.then_some(&mut *now));
            report.steps += 1;
            if saturated {
                report.saturated_steps += 1;
            }
            self.track_contacts(
                t + (substep + 1) as f64 * self.world.integration_parameters.dt,
                report,
            );
        }
    }

    fn actuate(&mut self) {
        for (i, &h) in self.handles.iter().enumerate() {
            let b = &mut self.world.bodies[h];
            b.reset_forces(false);
            b.reset_torques(false);
            let f = self.forces[i];
            match &self.models[i] {
                RobotModel::Unicycle(m) => {
                    let p = b.translation();
                    let hdg = self.headings[i];
                    let hd = Vector::new(hdg.cos, hdg.sin);
                    let n = Vector::new(-hd.y, hd.x);
                    b.add_force_at_point(hd * f.x, p - n * m.half_track, true); // F_R, right wheel
                    b.add_force_at_point(hd * f.y, p + n * m.half_track, true); // F_L, left wheel
                }
                RobotModel::PointMass { .. } => b.add_force(gv(f), true),
            }
        }
    }

    /// Holds every unicycle's P to zero lateral velocity; with `states`, also reads every
    /// robot's state afterwards (what [`Self::read_states`] gives).
    fn enforce_constraint(
        &mut self,
        report: &mut PhysicsReport,
        mut states: Option<&mut [RobotState]>,
    ) {
        let dt = self.world.integration_parameters.dt;
        for (i, &h) in self.handles.iter().enumerate() {
            let model = &self.models[i];
            let RobotModel::Unicycle(m) = model else {
                if let Some(out) = states.as_deref_mut() {
                    out[i] = Self::state_of(model, &self.world.bodies[h], self.headings[i]);
                }
                continue;
            };
            let b = &mut self.world.bodies[h];
            let p = b.translation();
            let hdg = self.headings[i].follow(b);
            self.headings[i] = hdg;
            let n = Vector::new(-hdg.sin, hdg.cos);
            let v_lat = b.velocity_at_point(p).dot(n);
            let r = p - b.center_of_mass();
            let rxn = r.perp_dot(n);
            // lateral velocity change of P per unit impulse along n at P
            let k = 1.0 / m.mass + rxn * rxn / m.yaw_inertia_com;
            let mut j = -v_lat / k;
            if let Some((mu, g)) = self.slip {
                let j_max = mu * m.mass * g * dt;
                if j.abs() > j_max {
                    j = j.clamp(-j_max, j_max);
                }
            }
            b.apply_impulse_at_point(n * j, p, true);
            let residual = b.velocity_at_point(p).dot(n);
            if self.slip.is_some() {
                report.slip_distance += residual.abs() * dt;
            } else {
                report.max_lateral_velocity = report.max_lateral_velocity.max(residual.abs());
            }
            if let Some(out) = states.as_deref_mut() {
                out[i] = Self::state_of(model, b, hdg);
            }
        }
    }

    /// The first sign that this step was too large for the pair `key`: a penetration
    /// `depth` beyond [`MAX_PENETRATION_FRACTION`] of the smaller robot's radius, or two robots
    /// close enough to touch whose relative speed covers that radius within one step (the
    /// engine would let them pass through each other).
    fn check_resolved(
        &self,
        key: (Part, Part),
        depth: f64,
        c1: &Collider,
        c2: &Collider,
        t_step: f64,
    ) -> Option<(f64, String)> {
        let dt = self.world.integration_parameters.dt;
        let (radius, what) = match key {
            (Part::Robot(i), Part::Robot(j)) => (
                self.radii[i].min(self.radii[j]),
                format!("robots {i} and {j}"),
            ),
            (Part::Robot(i), Part::Obstacle(o)) | (Part::Obstacle(o), Part::Robot(i)) => {
                (self.radii[i], format!("robot {i} and obstacle {o}"))
            }
            (Part::Obstacle(_), Part::Obstacle(_)) => return None,
        };
        let limit = MAX_PENETRATION_FRACTION * radius;
        let hint = format!(
            "the physics step of {dt} s is too large for this scenario's speeds and gains; run it with a smaller step (--dt {} or less)",
            dt / 2.0
        );
        if depth > limit {
            return Some((
                t_step,
                format!(
                    "{what} overlap by {depth:.4} m, more than the {limit:.4} m limit ({MAX_PENETRATION_FRACTION} × the smaller bounding radius): {hint}"
                ),
            ));
        }
        if let (Part::Robot(_), Part::Robot(_)) = key {
            let speed = |c: &Collider| {
                c.parent()
                    .and_then(|h| self.world.bodies.get(h))
                    .map_or(Vector::ZERO, |b| b.linvel())
            };
            let gap = (c1.translation() - c2.translation()).length();
            let closing = (speed(c1) - speed(c2)).length() * dt;
            // only pairs that could touch within this step: their bounding discs are closer
            // than the distance covered
            let reach = gap - self.radius_of(key.0) - self.radius_of(key.1);
            if closing > limit && reach < closing {
                return Some((
                    t_step,
                    format!(
                        "{what} are {:.4} m apart and close at {:.4} m per step, more than the {limit:.4} m limit ({MAX_PENETRATION_FRACTION} × the smaller bounding radius): they could pass through each other; {hint}",
                        reach.max(0.0),
                        closing
                    ),
                ));
            }
        }
        None
    }

    /// Bounding radius of a robot part (0 for an obstacle), m.
    fn radius_of(&self, p: Part) -> f64 {
        match p {
            Part::Robot(i) => self.radii[i],
            Part::Obstacle(_) => 0.0,
        }
    }

    fn track_contacts(&mut self, t_step: f64, report: &mut PhysicsReport) {
        report.collision_events += self.events.0.swap(0, Ordering::Relaxed);
        report.contact_points.clear();
        for tr in &mut self.touching {
            tr.seen = false;
        }
        for pair in self.world.narrow_phase.contact_pairs() {
            let (c1, c2) = (
                &self.world.colliders[pair.collider1],
                &self.world.colliders[pair.collider2],
            );
            let (a, b) = (part_of(c1), part_of(c2));
            let key = (a.min(b), a.max(b));
            if let (Part::Robot(i), Part::Robot(j)) = key {
                // the bounding discs give a lower bound on the clearance: skip the exact query
                // when it cannot lower the smallest clearance so far (the margin covers rounding)
                let bound =
                    (c1.translation() - c2.translation()).length() - self.radii[i] - self.radii[j];
                if bound <= report.min_clearance_close_pairs + 1e-9 * (1.0 + bound.abs()) {
                    // signed: an overlap is its negative depth, not 0
                    let d = signed_distance(c1.position(), c1.shape(), c2.position(), c2.shape());
                    if !d.is_nan() {
                        report.min_clearance_close_pairs = report.min_clearance_close_pairs.min(d);
                    }
                }
            }
            let mut deepest: Option<f64> = None;
            for m in pair.manifolds() {
                for pt in &m.points {
                    if pt.dist <= 0.0 {
                        deepest = Some(deepest.map_or(-pt.dist, |d: f64| d.max(-pt.dist)));
                        report.contact_points.push(ContactPoint {
                            position: nv(c1.position() * pt.local_p1),
                            depth: -pt.dist,
                        });
                    }
                }
            }
            if self.unresolved.is_none() {
                self.unresolved = self.check_resolved(key, deepest.unwrap_or(0.0), c1, c2, t_step);
            }
            let Some(depth) = deepest else {
                // not touching: dropped from `touching` below if it was
                continue;
            };
            match self.touching.binary_search_by(|tr| tr.key.cmp(&key)) {
                Ok(k) => {
                    let tr = &mut self.touching[k];
                    tr.seen = true;
                    if let Some(rec) = report.contacts.get_mut(tr.episode) {
                        rec.max_penetration_m = rec.max_penetration_m.max(depth);
                    }
                }
                Err(k) => {
                    self.touching.insert(
                        k,
                        Touch {
                            key,
                            episode: report.contacts.len(),
                            seen: true,
                        },
                    );
                    report.contacts.push(ContactRecord {
                        a: key.0,
                        b: key.1,
                        start_secs: t_step,
                        max_penetration_m: depth,
                    });
                }
            }
        }
        // pairs that stopped touching or left the narrow phase end their episode
        self.touching.retain(|tr| tr.seen);
    }
}

impl Plant for PhysicsPlant {
    fn name(&self) -> &str {
        "physics"
    }

    fn time(&self) -> f64 {
        self.periods as f64 * self.period
    }

    fn state(&self) -> &LoopState {
        &self.state
    }

    fn nominal_step(&self) -> f64 {
        self.world.integration_parameters.dt
    }

    fn before_output(&self, k: usize) -> bool {
        self.periods < k * self.periods_per_output
    }

    /// One control period: sense, control, the physics steps, adapt.
    fn step(&mut self, control: &mut dyn Control) -> Result<(), StepFailure> {
        let t = self.time();
        let mut state = std::mem::take(&mut self.state);
        let mut report = std::mem::take(&mut self.report);
        self.advance(t, &mut state, &mut report, control);
        self.state = state;
        self.report = report;
        self.periods += 1;
        if let Some((robot, time, f)) = self.non_finite_force.take() {
            return Err(StepFailure::NonFinite {
                robot,
                time,
                quantity: format!("commanded force ({}, {}) N", f.x, f.y),
            });
        }
        match self.unresolved.take() {
            Some((time, reason)) => Err(StepFailure::Unresolved { time, reason }),
            None => Ok(()),
        }
    }

    fn sample(&mut self, _k: usize, _control: &mut dyn Control) -> Sample<'_> {
        // nothing has happened before the first period
        let extras = if self.periods > 0 {
            PlantExtras::default()
                .with_applied_forces(&self.report.applied_forces)
                .with_contact_points(&self.report.contact_points)
        } else {
            PlantExtras::default()
        };
        Sample {
            state: &self.state,
            extras,
        }
    }

    fn finish(&mut self) -> PlantReport {
        let r = &self.report;
        PlantReport {
            contacts: Some(r.contacts.clone()),
            min_clearance: Some(r.min_clearance_close_pairs),
            figures: Some(
                PlantFigures::new("physics")
                    .with("physics_steps", Figure::Count(r.steps as u64))
                    .with("collision_events", Figure::Count(r.collision_events as u64))
                    .with(
                        "max_lateral_velocity_after_constraint_mps",
                        Figure::Value(r.max_lateral_velocity),
                    )
                    .with("slip_distance_m", Figure::Value(r.slip_distance))
                    .with("saturated_steps", Figure::Count(r.saturated_steps as u64))
                    .with(
                        "steps_per_control",
                        Figure::Count(self.steps_per_control as u64),
                    )
                    .with("concurrent_control", Figure::Flag(self.concurrent)),
            ),
            ..PlantReport::default()
        }
    }
}

/// The force along its heading that the bare world puts on every body, N.
const BARE_FORCE_N: f64 = 1e-5;

/// A Rapier world with the same bodies and colliders as the physics plant and nothing else:
/// per step one force along the heading and one projection of the velocity onto it per body.
/// The benchmarks' yardstick: what Rapier alone costs for these robots.
pub struct BareWorld {
    world: PhysicsWorld,
    handles: Vec<RigidBodyHandle>,
}

impl BareWorld {
    /// The bodies of `robots` at their initial poses, at rest, stepped by `dt`.
    pub fn new(robots: Robots<'_>, dt: f64) -> Self {
        let mut world = PhysicsWorld {
            gravity: Vector::ZERO,
            integration_parameters: IntegrationParameters {
                dt,
                contact_recycling: false,
                ..IntegrationParameters::default()
            },
            ..PhysicsWorld::default()
        };
        let mut handles = Vec::with_capacity(robots.models.len());
        for (i, s) in robots.initial.iter().enumerate() {
            let (builder, local_com, inertia) = match robots.models[i] {
                RobotModel::Unicycle(p) => (
                    RigidBodyBuilder::dynamic().rotation(s.heading),
                    Vector::new(p.com_offset, 0.0),
                    p.yaw_inertia_com,
                ),
                RobotModel::PointMass { .. } => (
                    RigidBodyBuilder::dynamic().lock_rotations(),
                    Vector::ZERO,
                    1.0,
                ),
            };
            let shape = &robots.shapes[i];
            let (h, _) = world.insert(
                builder
                    .translation(gv(s.position))
                    .can_sleep(false)
                    .additional_mass_properties(MassProperties::new(
                        local_com,
                        robots.models[i].mass(),
                        inertia,
                    )),
                collider_for(&shape.kind)
                    .translation(gv(shape.offset))
                    .rotation(shape.angle)
                    .density(0.0),
            );
            handles.push(h);
        }
        Self { world, handles }
    }

    /// One step.
    pub fn step(&mut self) {
        for &h in &self.handles {
            let b = &mut self.world.bodies[h];
            b.reset_forces(false);
            let r = b.rotation();
            // tiny, so that in the paper scenario (converging headings) the bodies do not drift
            // into contact over the benchmark's ~10⁵ steps: Rapier's cost does not depend on
            // the size of the force, but contacts would add work the controlled robots never have
            b.add_force(Vector::new(r.re, r.im) * BARE_FORCE_N, true);
        }
        self.world.step();
        for &h in &self.handles {
            let b = &mut self.world.bodies[h];
            let r = b.rotation();
            let n = Vector::new(-r.im, r.re);
            let v = b.linvel();
            b.set_linvel(v - n * v.dot(n), false);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::turn_angle;
    use proptest::prelude::*;

    proptest! {
        /// The series branch agrees with libm's `atan2` to within an ulp or two of the angle,
        /// and the whole function everywhere on the circle.
        #[test]
        fn turn_angle_is_atan2(a in -std::f64::consts::PI..std::f64::consts::PI, r in 0.5f64..2.0) {
            let (s, c) = (r * a.sin(), r * a.cos());
            let exact = s.atan2(c);
            let got = turn_angle(c, s);
            prop_assert!((got - exact).abs() <= 4.0 * f64::EPSILON * exact.abs().max(1e-300),
                "a = {a}: {got} vs {exact}");
        }

        #[test]
        fn small_turns_take_the_series(a in -0.124f64..0.124) {
            let (s, c) = a.sin_cos();
            let got = turn_angle(c, s);
            prop_assert!((got - s.atan2(c)).abs() <= 2.0 * f64::EPSILON * a.abs(), "a = {a}");
        }
    }
}
