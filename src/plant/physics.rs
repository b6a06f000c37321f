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
//!            of every pair the broad phase brought close, from parry distance queries
//! adapt      θ̂ += T θ̂̇ (the rate of (15)-(16) held over the period T)
//! ```
//!
//! The body's frame origin is P; its mass properties are set explicitly (mass `m`, centre of
//! mass at `(d_c, 0)`, inertia `I_c` about it) and its collider carries no mass, so with no
//! contact its reduced dynamics are exactly spec §2. This module is the only place that speaks
//! Rapier; every conversion between glam and nalgebra happens here.

use std::collections::BTreeMap;
use std::sync::mpsc::{Receiver, channel};

use nalgebra::Vector2;
use parry2d_f64::query;
use rand::Rng;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use rapier2d_f64::prelude::*;
use serde::Serialize;

use crate::adaptation::Theta;
use crate::geometry::shared_shape;
use crate::metrics::Metrics;
use crate::plant::ideal::LoopState;
use crate::plant::{RobotModel, RobotState};
use crate::scenario::Model;

const OBSTACLE_TAG: u128 = 1 << 64;

fn gv(v: Vector2<f64>) -> Vector {
    Vector::new(v.x, v.y)
}

fn nv(v: Vector) -> Vector2<f64> {
    Vector2::new(v.x, v.y)
}

/// What a collider belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Part {
    /// Robot index.
    Robot(usize),
    /// Obstacle index.
    Obstacle(usize),
}

/// One contact episode: two shapes that touch (penetration ≥ 0) from `start` on.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ContactRecord {
    /// First part.
    pub a: Part,
    /// Second part.
    pub b: Part,
    /// Time the episode started, s.
    pub start_secs: f64,
    /// Deepest penetration during the episode, m.
    pub max_penetration_m: f64,
}

/// A contact point, for the viewer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactPoint {
    /// World position, m.
    pub position: Vector2<f64>,
    /// Penetration depth (≥ 0), m.
    pub depth: f64,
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
    /// Smallest clearance of any pair the broad phase brought close, m.
    pub min_clearance_close_pairs: f64,
    /// Largest `|v_P·n|` left after the constraint, over all robots and steps, m/s.
    pub max_lateral_velocity: f64,
    /// Sideways distance slid because friction could not give the constraint impulse, m.
    pub slip_distance: f64,
    /// Physics steps in which some wheel force was saturated.
    pub saturated_steps: usize,
    /// Physics steps taken.
    pub steps: usize,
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

#[derive(Debug, Clone, Copy)]
struct PairTrack {
    touching: bool,
    episode: usize,
    seen_at_step: usize,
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
    bodies: RigidBodySet,
    colliders: ColliderSet,
    params: IntegrationParameters,
    pipeline: PhysicsPipeline,
    islands: IslandManager,
    broad_phase: BroadPhaseBvh,
    narrow_phase: NarrowPhase,
    impulse_joints: ImpulseJointSet,
    multibody_joints: MultibodyJointSet,
    soft_bodies: SoftBodySet,
    ccd: CCDSolver,
    events: ChannelEventCollector,
    collision_rx: Receiver<CollisionEvent>,
    _force_rx: Receiver<ContactForceEvent>,
    _tear_rx: Receiver<SoftBodyTearEvent>,
    handles: Vec<RigidBodyHandle>,
    models: Vec<RobotModel>,
    steps_per_control: usize,
    traction_limit: Option<f64>,
    slip: Option<(f64, f64)>,
    noise: Option<SensorNoise>,
    sensed: Vec<RobotState>,
    forces: Vec<Vector2<f64>>,
    rates: Vec<Theta>,
    pairs: BTreeMap<(Part, Part), PairTrack>,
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
    /// Builds the world for `model`: one dynamic body per robot at its initial state, fixed
    /// colliders for obstacles.
    pub fn new(model: &Model) -> Self {
        let cfg = &model.physics;
        let mut bodies = RigidBodySet::new();
        let mut colliders = ColliderSet::new();
        let mut handles = Vec::with_capacity(model.len());
        for (i, (m, s0)) in model.robots.iter().zip(&model.initial).enumerate() {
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
            let shape = &model.shapes[i];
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
        for (k, o) in model.obstacles.iter().enumerate() {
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
        let (col_tx, collision_rx) = channel();
        let (force_tx, force_rx) = channel();
        let (tear_tx, tear_rx) = channel();
        let noise = cfg.noise.map(|(sp, sh, sv, seed)| SensorNoise {
            sigma: (sp, sh, sv),
            rng: ChaCha8Rng::seed_from_u64(seed),
        });
        let n = model.len();
        Self {
            bodies,
            colliders,
            params,
            pipeline: PhysicsPipeline::new(),
            islands: IslandManager::new(),
            broad_phase: BroadPhaseBvh::new(),
            narrow_phase: NarrowPhase::new(),
            impulse_joints: ImpulseJointSet::new(),
            multibody_joints: MultibodyJointSet::new(),
            soft_bodies: SoftBodySet::new(),
            ccd: CCDSolver::new(),
            events: ChannelEventCollector::new(col_tx, force_tx, tear_tx),
            collision_rx,
            _force_rx: force_rx,
            _tear_rx: tear_rx,
            handles,
            models: model.robots.clone(),
            steps_per_control: cfg.steps_per_control,
            traction_limit: cfg.traction_limit,
            slip: cfg.slip,
            noise,
            sensed: vec![RobotState::default(); n],
            forces: vec![Vector2::zeros(); n],
            rates: vec![Theta::zeros(); n],
            pairs: BTreeMap::new(),
        }
    }

    /// The true state of every robot, read from the bodies.
    pub fn read_states(&self, out: &mut [RobotState]) {
        for (i, &h) in self.handles.iter().enumerate() {
            let b = &self.bodies[h];
            let p = b.translation();
            let psi = b.rotation().angle();
            out[i] = match &self.models[i] {
                RobotModel::Unicycle(m) => {
                    let v_p = b.velocity_at_point(p);
                    let hd = Vector::new(psi.cos(), psi.sin());
                    let u = v_p.dot(hd);
                    let w = b.angvel();
                    RobotState {
                        position: nv(p),
                        heading: psi,
                        nu: Vector2::new(u + m.half_track * w, u - m.half_track * w),
                    }
                }
                RobotModel::PointMass { .. } => RobotState {
                    position: nv(p),
                    heading: 0.0,
                    nu: nv(b.linvel()),
                },
            };
        }
    }

    /// Unwraps the heading read from the body (Rapier keeps it in (−π, π]) onto the
    /// continuous heading of the previous state.
    fn unwrap_headings(prev: &[RobotState], now: &mut [RobotState]) {
        for (p, n) in prev.iter().zip(now.iter_mut()) {
            let d = n.heading - p.heading;
            n.heading = p.heading
                + (d + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI)
                - std::f64::consts::PI;
        }
    }

    /// One control period from `t`: sense, `control(t, sensed, θ̂, forces, θ̂̇)`, then
    /// `steps_per_control` physics steps, then `θ̂` advanced. `state` holds the true state
    /// before and after.
    pub fn advance<F>(
        &mut self,
        t: f64,
        state: &mut LoopState,
        report: &mut PhysicsReport,
        mut control: F,
    ) where
        F: FnMut(f64, &[RobotState], &[Theta], &mut [Vector2<f64>], &mut [Theta]),
    {
        // sense
        self.sensed.copy_from_slice(&state.robots);
        if let Some(noise) = &mut self.noise {
            let (sp, sh, sv) = noise.sigma;
            for s in &mut self.sensed {
                s.position += Vector2::new(noise.sample(sp), noise.sample(sp));
                s.heading += noise.sample(sh);
                s.nu += Vector2::new(noise.sample(sv), noise.sample(sv));
            }
        }
        // control
        control(
            t,
            &self.sensed,
            &state.theta_hat,
            &mut self.forces,
            &mut self.rates,
        );
        let mut saturated = false;
        if let Some(lim) = self.traction_limit {
            for f in &mut self.forces {
                let c = f.map(|x| x.clamp(-lim, lim));
                saturated |= c != *f;
                *f = c;
            }
        }
        let mut substep = 0usize;
        for _ in 0..self.steps_per_control {
            self.actuate();
            self.pipeline.step(
                Vector::ZERO,
                &self.params,
                &mut self.islands,
                &mut self.broad_phase,
                &mut self.narrow_phase,
                &mut self.bodies,
                &mut self.colliders,
                &mut self.impulse_joints,
                &mut self.multibody_joints,
                &mut self.soft_bodies,
                &mut self.ccd,
                &(),
                &self.events,
            );
            self.enforce_constraint(report);
            report.steps += 1;
            if saturated {
                report.saturated_steps += 1;
            }
            substep += 1;
            self.track_contacts(t + substep as f64 * self.params.dt, report);
        }
        // adapt: (15)-(16) held over the period
        let period = self.params.dt * self.steps_per_control as f64;
        for (th, r) in state.theta_hat.iter_mut().zip(&self.rates) {
            *th += period * r;
        }
        let prev = std::mem::take(&mut state.robots);
        let mut now = prev.clone();
        self.read_states(&mut now);
        Self::unwrap_headings(&prev, &mut now);
        state.robots = now;
    }

    fn actuate(&mut self) {
        for (i, &h) in self.handles.iter().enumerate() {
            let b = &mut self.bodies[h];
            b.reset_forces(false);
            b.reset_torques(false);
            let f = self.forces[i];
            match &self.models[i] {
                RobotModel::Unicycle(m) => {
                    let p = b.translation();
                    let psi = b.rotation().angle();
                    let hd = Vector::new(psi.cos(), psi.sin());
                    let n = Vector::new(-hd.y, hd.x);
                    b.add_force_at_point(hd * f.x, p - n * m.half_track, true); // F_R, right wheel
                    b.add_force_at_point(hd * f.y, p + n * m.half_track, true); // F_L, left wheel
                }
                RobotModel::PointMass { .. } => b.add_force(gv(f), true),
            }
        }
    }

    fn enforce_constraint(&mut self, report: &mut PhysicsReport) {
        let dt = self.params.dt;
        for (i, &h) in self.handles.iter().enumerate() {
            let RobotModel::Unicycle(m) = &self.models[i] else {
                continue;
            };
            let b = &mut self.bodies[h];
            let p = b.translation();
            let psi = b.rotation().angle();
            let n = Vector::new(-psi.sin(), psi.cos());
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
        }
    }

    fn track_contacts(&mut self, t_step: f64, report: &mut PhysicsReport) {
        while let Ok(ev) = self.collision_rx.try_recv() {
            if ev.started() {
                report.collision_events += 1;
            }
        }
        report.contact_points.clear();
        let step = report.steps;
        for pair in self.narrow_phase.contact_pairs() {
            let (c1, c2) = (
                &self.colliders[pair.collider1],
                &self.colliders[pair.collider2],
            );
            let (a, b) = (part_of(c1), part_of(c2));
            let key = (a.min(b), a.max(b));
            if let (Part::Robot(_), Part::Robot(_)) = key
                && let Ok(d) = query::distance(c1.position(), c1.shape(), c2.position(), c2.shape())
            {
                report.min_clearance_close_pairs = report.min_clearance_close_pairs.min(d.distance);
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
            let track = self.pairs.entry(key).or_insert(PairTrack {
                touching: false,
                episode: usize::MAX,
                seen_at_step: step,
            });
            track.seen_at_step = step;
            match deepest {
                Some(depth) if !track.touching => {
                    track.touching = true;
                    track.episode = report.contacts.len();
                    report.contacts.push(ContactRecord {
                        a: key.0,
                        b: key.1,
                        start_secs: t_step,
                        max_penetration_m: depth,
                    });
                }
                Some(depth) => {
                    if let Some(rec) = report.contacts.get_mut(track.episode) {
                        rec.max_penetration_m = rec.max_penetration_m.max(depth);
                    }
                }
                None => track.touching = false,
            }
        }
        // pairs that left the narrow phase are no longer touching
        for tr in self.pairs.values_mut() {
            if tr.seen_at_step != step {
                tr.touching = false;
            }
        }
    }

    /// Writes the plant's figures into `metrics`.
    pub fn fill_metrics(&self, metrics: &mut Metrics, report: &PhysicsReport) {
        metrics.contact_count = Some(report.contacts.len());
        metrics.contacts = serde_json::to_value(&report.contacts).ok();
        metrics.every_step.min_clearance = metrics
            .every_step
            .min_clearance
            .min(report.min_clearance_close_pairs);
        metrics.physics = Some(serde_json::json!({
            "physics_steps": report.steps,
            "collision_events": report.collision_events,
            "max_lateral_velocity_after_constraint_mps": report.max_lateral_velocity,
            "slip_distance_m": report.slip_distance,
            "saturated_steps": report.saturated_steps,
            "steps_per_control": self.steps_per_control,
        }));
    }
}
