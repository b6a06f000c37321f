//! The plants: what the robots physically are, and three ways of moving them.
//!
//! [`IdealPlant`] integrates the paper's model as an ODE (fixed-step RK4, or an error-controlled
//! pair, [`Pair`]); [`PhysicsPlant`] makes every robot a Rapier rigid body; [`KinematicPlant`]
//! sets the velocities to what the laws ask (ν = ν_d). All implement [`Plant`], as a plant of
//! one's own does, and share the robot models and states defined here.
//!
//! Dynamic unicycle (spec §2), in wheel linear velocities `ν = (v_R, v_L)` with traction forces
//! `τ = (F_R, F_L)`: `M ν̇ + C(ω) ν = τ`, `M = [[m11, m12], [m12, m11]]`,
//! `m11 = m/4 + J/(4b²)`, `m12 = m/4 − J/(4b²)`, `C(ω) = c ω [[0, 1], [−1, 0]]`,
//! `c = m d_c / (2b)`, `J = I_c + m d_c²` ((53)-(54) made physical). Point mass (spec §5):
//! `m v̇ = τ`.
//!
//! | code name         | symbol | unit  |
//! |-------------------|--------|-------|
//! | `mass`            | `m`    | kg    |
//! | `yaw_inertia_com` | `I_c`  | kg·m² |
//! | `com_offset`      | `d_c`  | m     |
//! | `half_track`      | `b`    | m     |

pub(crate) mod ideal;
pub(crate) mod kinematic;
pub(crate) mod ode;
pub(crate) mod physics;
mod report;
mod state;

use nalgebra::{Matrix2, Vector2};

use crate::adaptation::Theta;
pub use crate::parallel::Execution;
use crate::shape::BodyShape;

pub use ideal::{IdealPlant, Integration};
pub use kinematic::KinematicPlant;
pub use ode::{Pair, Tolerance};
pub use physics::{PhysicsConfig, PhysicsPlant, PhysicsReport};
pub use report::{
    ContactPoint, ContactRecord, Figure, IntegratorReport, Part, PlantExtras, PlantFigures,
    PlantReport,
};
pub use state::{LoopState, ROBOT_COMPONENTS, THETA_COMPONENTS};

/// The controllers as a plant sees them: the sense → control part of an update.
pub trait Control: Send {
    /// Each robot's force `τ` into `forces`, `θ̂̇` into `rates` and the rate of the laws'
    /// continuous state `law_state` into `law_rates`, from the sensed `robots` at `t`
    /// (`facing[i]` is `(cos ψ_i, sin ψ_i)` of `robots[i]`). `exec` says whether the pass may
    /// split its work over the pool.
    #[allow(clippy::too_many_arguments)]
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
    );

    /// What a kinematic plant needs instead of forces: each robot's desired velocity `ν_d`
    /// (unicycle wheel speeds `(v_R, v_L)`, or `ż_d` of a point mass) into `nu_d`, with the
    /// rates as in [`Control::forces`]. Returns `false` (the default) when this control has no
    /// velocity-level part, and then writes nothing.
    #[allow(clippy::too_many_arguments)]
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
        let _ = (
            t, robots, facing, theta_hat, law_state, nu_d, rates, law_rates, exec,
        );
        false
    }

    /// The control period at whose multiples the laws' sampled state must be updated
    /// ([`Control::update_sampled`]), s; `None` (the default): no sampled state.
    fn sample_period(&self) -> Option<f64> {
        None
    }

    /// Brings every robot's `θ̂` and continuous law state back into its admissible set after a
    /// step of the plant, each by its own law
    /// ([`FormationLaw::project_state`](crate::control::FormationLaw::project_state): for the
    /// paper's laws `θ̂` onto `|θ̂| ≤ M_θ`, the discrete-time counterpart of (16)). A plant calls
    /// it after each step it takes and on any state it interpolates; it returns whether
    /// anything moved. Nothing moves by default.
    fn project_state(&self, theta_hat: &mut [Theta], law_state: &mut [f64]) -> bool {
        let _ = (theta_hat, law_state);
        false
    }

    /// Updates the laws' sampled state at the start of the control period at `t`, from the
    /// sensed `robots` (nothing by default). The crate's control pass computes the commands at
    /// this sample in the same pass when its laws are functions of their views
    /// ([`FormationLaw::is_function_of_view`](crate::control::FormationLaw::is_function_of_view)),
    /// and hands them to the next evaluation from exactly these inputs, as every built-in plant
    /// makes right after: a plant of one's own gains most by doing the same.
    fn update_sampled(
        &mut self,
        t: f64,
        robots: &[RobotState],
        facing: &[Vector2<f64>],
        theta_hat: &[Theta],
        law_state: &[f64],
    ) {
        let _ = (t, robots, facing, theta_hat, law_state);
    }
}

/// A closure `(t, sensed, facing, θ̂, forces, θ̂̇)` is a [`Control`] too (tests, held
/// commands); it never splits its work and keeps no law state (its rates are zero).
impl<F> Control for F
where
    F: FnMut(f64, &[RobotState], &[Vector2<f64>], &[Theta], &mut [Vector2<f64>], &mut [Theta])
        + Send,
{
    fn forces(
        &mut self,
        t: f64,
        robots: &[RobotState],
        facing: &[Vector2<f64>],
        theta_hat: &[Theta],
        _law_state: &[f64],
        forces: &mut [Vector2<f64>],
        rates: &mut [Theta],
        law_rates: &mut [f64],
        _exec: Execution,
    ) {
        self(t, robots, facing, theta_hat, forces, rates);
        law_rates.fill(0.0);
    }
}

/// What every plant is built from: the robots' bodies and where they start.
#[derive(Debug, Clone, Copy)]
pub struct Robots<'a> {
    /// Physical model of each robot.
    pub models: &'a [RobotModel],
    /// Collision shape of each robot.
    pub shapes: &'a [BodyShape],
    /// Initial state of each robot.
    pub initial: &'a [RobotState],
    /// `θ̂(0)` of each robot.
    pub theta_hat0: &'a [Theta],
    /// The laws' continuous state at `t = 0`, every robot's after the previous one's (empty
    /// for the paper's laws).
    pub law_state0: &'a [f64],
    /// Time between output samples, s: a plant's steps must land on every multiple of it.
    pub output_every: f64,
}

impl Robots<'_> {
    /// The closed loop's state at `t = 0`.
    pub fn initial_state(&self) -> LoopState {
        LoopState {
            robots: self.initial.to_vec(),
            theta_hat: self.theta_hat0.to_vec(),
            law_state: self.law_state0.to_vec(),
        }
    }
}

/// The state at an output time, and what the plant shows with it.
#[derive(Debug, Clone, Copy)]
pub struct Sample<'a> {
    /// Robots, estimates and the laws' continuous state.
    pub state: &'a LoopState,
    /// The plant's extension data (forces applied, contact points).
    pub extras: PlantExtras<'a>,
}

/// Why a plant could not take its next step.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum StepFailure {
    /// An error-controlled pair could not go on.
    Integration {
        /// `dopri5` or `dop853`.
        method: &'static str,
        /// Simulated time reached, s.
        time: f64,
        /// Why.
        reason: String,
    },
    /// The step was too large for the plant to resolve what happened in it: two shapes that
    /// overlap deeper than the plant can separate, or that could pass through each other within
    /// one step. Whatever the run reported from then on would not be physics.
    Unresolved {
        /// Simulated time at the end of the step, s.
        time: f64,
        /// What was seen, and which step would resolve it.
        reason: String,
    },
    /// A command the plant was handed is not finite (a NaN or infinite force): the plant does
    /// not act on it. `quantity` names it with its value.
    NonFinite {
        /// Robot index.
        robot: usize,
        /// Simulated time of the command, s.
        time: f64,
        /// What, with its value (`commanded force (NaN, 0) N`).
        quantity: String,
    },
    /// Any other reason a plant cannot go on (a plant written outside the crate says why here;
    /// the kinematic plant: a control without a velocity-level part).
    Other {
        /// Simulated time reached, s.
        time: f64,
        /// Why.
        reason: String,
    },
}

/// A plant: owns the closed loop's state and advances it, one step at a time.
///
/// A step is the plant's own unit: one RK4 step of the loop, one accepted step of an
/// error-controlled pair, one control period of the physics plant, one zero-order-hold step of
/// the kinematic plant. Between output times the run loop ([`crate::sim::run_plant`]) steps
/// the plant while [`Plant::before_output`] says the next output lies ahead, checks the state
/// after every step (finite, within [`crate::scenario::limits`]), then asks for the
/// [`Plant::sample`] at the output time: the same checks, metrics and observers for every
/// plant. The trait is object-safe: `Box<dyn Plant>` is a plant.
///
/// A plant written outside the crate (see `examples/custom_plant.rs`):
///
/// ```
/// use flotilla::plant::{Control, LoopState, Plant, PlantReport, Robots, Sample, StepFailure};
/// use flotilla::plant::{PlantExtras, RobotModel};
/// use flotilla::plant::Execution;
/// use nalgebra::Vector2;
///
/// /// Point masses moved by explicit Euler: `p += h v`, `v += h τ/m`.
/// struct Euler { state: LoopState, masses: Vec<f64>, h: f64, steps: usize, per_output: usize,
///                forces: Vec<Vector2<f64>>, rates: LoopState }
///
/// impl Euler {
///     fn new(r: Robots<'_>, h: f64) -> Self {
///         let state = r.initial_state();
///         let masses = r.models.iter().map(RobotModel::mass).collect();
///         let n = state.robots.len();
///         Self { rates: LoopState::zeros_like(&state), state, masses, h, steps: 0,
///                per_output: (r.output_every / h).round() as usize,
///                forces: vec![Vector2::zeros(); n] }
///     }
/// }
///
/// impl Plant for Euler {
///     fn name(&self) -> &str { "euler" }
///     fn time(&self) -> f64 { self.steps as f64 * self.h }
///     fn state(&self) -> &LoopState { &self.state }
///     fn nominal_step(&self) -> f64 { self.h }
///     fn before_output(&self, k: usize) -> bool { self.steps < k * self.per_output }
///     fn step(&mut self, control: &mut dyn Control) -> Result<(), StepFailure> {
///         let (t, facing) = (self.time(), vec![Vector2::x(); self.state.robots.len()]);
///         let (s, d) = (&mut self.state, &mut self.rates);
///         control.forces(t, &s.robots, &facing, &s.theta_hat, &s.law_state,
///                        &mut self.forces, &mut d.theta_hat, &mut d.law_state,
///                        Execution::Serial);
///         for (i, r) in s.robots.iter_mut().enumerate() {
///             r.position += self.h * r.nu;
///             r.nu += self.h * self.forces[i] / self.masses[i];
///             s.theta_hat[i] += self.h * d.theta_hat[i];
///         }
///         for (x, dx) in s.law_state.iter_mut().zip(&d.law_state) { *x += self.h * dx; }
///         self.steps += 1;
///         Ok(())
///     }
///     fn sample(&mut self, _k: usize, _c: &mut dyn Control) -> Sample<'_> {
///         Sample { state: &self.state, extras: PlantExtras::default() }
///     }
///     fn finish(&mut self) -> PlantReport { PlantReport::default() }
/// }
///
/// let model = flotilla::load("assets/scenarios/holonomic_square.toml".as_ref(),
///                            flotilla::Overrides { duration_secs: Some(2.0),
///                                                  ..Default::default() })?;
/// let r = flotilla::sim::run_plant(&model, model.controllers(), |robots| Euler::new(robots, 1e-3),
///                                  &mut [], Default::default());
/// assert!(r.error.is_none());
/// assert_eq!(r.metrics.plant, "euler");
/// # Ok::<(), flotilla::ScenarioError>(())
/// ```
pub trait Plant: Send {
    /// The plant's name, as `metrics.json`'s `plant` and the viewer show it (`ideal`,
    /// `physics`, `kinematic`, or a plant's own).
    fn name(&self) -> &str;
    /// Time of [`Plant::state`], s.
    fn time(&self) -> f64;
    /// The state at [`Plant::time`].
    fn state(&self) -> &LoopState;
    /// The step reported as the metrics' `dt_secs` (before the run; a plant whose step varies
    /// reports its mean in [`PlantReport::mean_step`]), s.
    fn nominal_step(&self) -> f64;
    /// Whether output sample `k` (at `k · output_every`) lies after the state: step first.
    fn before_output(&self, k: usize) -> bool;
    /// One step, with `control` evaluated where the plant needs it.
    fn step(&mut self, control: &mut dyn Control) -> Result<(), StepFailure>;
    /// The state at output sample `k`, which no longer lies after the state: the state itself,
    /// or (error-controlled pair) its dense output.
    fn sample(&mut self, k: usize, control: &mut dyn Control) -> Sample<'_>;
    /// What the plant reports for the metrics, at the end ([`Plant::state`] stays the final
    /// state).
    fn finish(&mut self) -> PlantReport;
}

impl<P: Plant + ?Sized> Plant for Box<P> {
    fn name(&self) -> &str {
        (**self).name()
    }
    fn time(&self) -> f64 {
        (**self).time()
    }
    fn state(&self) -> &LoopState {
        (**self).state()
    }
    fn nominal_step(&self) -> f64 {
        (**self).nominal_step()
    }
    fn before_output(&self, k: usize) -> bool {
        (**self).before_output(k)
    }
    fn step(&mut self, control: &mut dyn Control) -> Result<(), StepFailure> {
        (**self).step(control)
    }
    fn sample(&mut self, k: usize, control: &mut dyn Control) -> Sample<'_> {
        (**self).sample(k, control)
    }
    fn finish(&mut self) -> PlantReport {
        (**self).finish()
    }
}

/// Physical parameters of a dynamic unicycle (spec §2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UnicycleParams {
    /// `m`, kg.
    pub mass: f64,
    /// `I_c`, yaw inertia about the centre of mass, kg·m².
    pub yaw_inertia_com: f64,
    /// `d_c`, distance of the centre of mass ahead of P, m.
    pub com_offset: f64,
    /// `b`, half the wheel track, m.
    pub half_track: f64,
}

impl UnicycleParams {
    /// `J = I_c + m d_c²`, yaw inertia about P.
    pub fn yaw_inertia_p(&self) -> f64 {
        self.yaw_inertia_com + self.mass * self.com_offset * self.com_offset
    }

    /// `θ* = (m11, m12, c)`, the true parameters that the adaptive law estimates.
    pub fn theta_star(&self) -> Theta {
        let (m, b) = (self.mass, self.half_track);
        let j = self.yaw_inertia_p();
        Theta::new(
            m / 4.0 + j / (4.0 * b * b),
            m / 4.0 - j / (4.0 * b * b),
            m * self.com_offset / (2.0 * b),
        )
    }
}

/// A robot's physical model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RobotModel {
    /// Dynamic unicycle.
    Unicycle(UnicycleParams),
    /// Planar point mass of mass `m` (kg): `θ* = (m, 0, 0)`.
    PointMass {
        /// `m`, kg.
        mass: f64,
    },
}

impl RobotModel {
    /// `θ*` in the three estimate slots.
    pub fn theta_star(&self) -> Theta {
        match self {
            Self::Unicycle(p) => p.theta_star(),
            Self::PointMass { mass } => Theta::new(*mass, 0.0, 0.0),
        }
    }

    /// Mass, kg.
    pub fn mass(&self) -> f64 {
        match self {
            Self::Unicycle(p) => p.mass,
            Self::PointMass { mass } => *mass,
        }
    }
}

/// The physical state of one robot.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RobotState {
    /// Position of P (unicycle) or of the mass, m.
    pub position: Vector2<f64>,
    /// `ψ`, rad (point masses keep 0).
    pub heading: f64,
    /// `ν = (v_R, v_L)` for unicycles, world velocity `(v_x, v_y)` for point masses, m/s.
    pub nu: Vector2<f64>,
}

impl crate::geometry::Pose for RobotState {
    fn position(&self) -> Vector2<f64> {
        self.position
    }

    fn heading(&self) -> f64 {
        self.heading
    }
}

impl RobotState {
    /// `(u, ω)` of a unicycle with half-track `b`.
    pub fn speed_turn(&self, half_track: f64) -> (f64, f64) {
        (
            0.5 * (self.nu.x + self.nu.y),
            (self.nu.x - self.nu.y) / (2.0 * half_track),
        )
    }

    /// World velocity of the robot's reference point.
    pub fn world_velocity(&self, model: &RobotModel) -> Vector2<f64> {
        match model {
            RobotModel::Unicycle(p) => {
                let (u, _) = self.speed_turn(p.half_track);
                u * Vector2::new(self.heading.cos(), self.heading.sin())
            }
            RobotModel::PointMass { .. } => self.nu,
        }
    }

    /// Yaw rate (0 for point masses).
    pub fn turn_rate(&self, model: &RobotModel) -> f64 {
        match model {
            RobotModel::Unicycle(p) => self.speed_turn(p.half_track).1,
            RobotModel::PointMass { .. } => 0.0,
        }
    }

    /// Name of the first non-finite quantity, if any.
    pub fn first_non_finite(&self) -> Option<&'static str> {
        if !self.position.x.is_finite() {
            Some("x")
        } else if !self.position.y.is_finite() {
            Some("y")
        } else if !self.heading.is_finite() {
            Some("psi")
        } else if !self.nu.x.is_finite() {
            Some("velocity[0]")
        } else if !self.nu.y.is_finite() {
            Some("velocity[1]")
        } else {
            None
        }
    }
}

/// A robot's model (53)-(54) with its constant matrices computed once: the ideal plant's
/// right-hand side evaluates [`state_rate`]'s exact arithmetic without rebuilding `θ*` and
/// `M⁻¹` at every evaluation (the same bits: the same operations on the same numbers).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RobotDynamics {
    /// Dynamic unicycle: `b`, `c = θ*_2` and `M⁻¹`.
    Unicycle {
        /// `b`, m.
        half_track: f64,
        /// `c = m d_c / (2b)`, kg.
        c: f64,
        /// `M⁻¹`, 1/kg.
        m_inv: Matrix2<f64>,
    },
    /// Point mass of mass `m`, kg.
    PointMass {
        /// `m`, kg.
        mass: f64,
    },
}

impl RobotDynamics {
    /// For `model`.
    pub fn new(model: &RobotModel) -> Self {
        match model {
            RobotModel::Unicycle(p) => {
                let th = p.theta_star();
                let det = th.x * th.x - th.y * th.y;
                Self::Unicycle {
                    half_track: p.half_track,
                    c: th.z,
                    m_inv: Matrix2::new(th.x, -th.y, -th.y, th.x) / det,
                }
            }
            RobotModel::PointMass { mass } => Self::PointMass { mass: *mass },
        }
    }

    /// [`state_rate`] of this robot.
    #[inline]
    pub fn rate(&self, state: &RobotState, force: Vector2<f64>) -> RobotState {
        let (s, c) = state.heading.sin_cos();
        self.rate_facing(state, Vector2::new(c, s), force)
    }

    /// [`Self::rate`] with `facing = (cos ψ, sin ψ)` already computed (the sensing side of the
    /// same evaluation has it; `sin_cos` gives the bits of `sin` and `cos`).
    #[inline]
    pub fn rate_facing(
        &self,
        state: &RobotState,
        facing: Vector2<f64>,
        force: Vector2<f64>,
    ) -> RobotState {
        match *self {
            Self::Unicycle {
                half_track,
                c,
                m_inv,
            } => {
                let (u, w) = state.speed_turn(half_track);
                let c_nu = c * w * Vector2::new(state.nu.y, -state.nu.x);
                RobotState {
                    position: u * facing, // (54)
                    heading: w,
                    nu: m_inv * (force - c_nu), // (53)
                }
            }
            Self::PointMass { mass } => RobotState {
                position: state.nu,
                heading: 0.0,
                nu: force / mass,
            },
        }
    }
}

/// Rate of change of a robot's state under the force `τ` (the ideal model).
pub fn state_rate(model: &RobotModel, state: &RobotState, force: Vector2<f64>) -> RobotState {
    match model {
        RobotModel::Unicycle(p) => {
            let th = p.theta_star();
            let (u, w) = state.speed_turn(p.half_track);
            let m = Matrix2::new(th.x, th.y, th.y, th.x);
            // C(ω) ν = c ω (v_L, −v_R)
            let c_nu = th.z * w * Vector2::new(state.nu.y, -state.nu.x);
            let det = th.x * th.x - th.y * th.y;
            let m_inv = Matrix2::new(th.x, -th.y, -th.y, th.x) / det;
            debug_assert!((m * m_inv - Matrix2::identity()).norm() < 1e-9);
            RobotState {
                position: u * Vector2::new(state.heading.cos(), state.heading.sin()), // (54)
                heading: w,
                nu: m_inv * (force - c_nu), // (53)
            }
        }
        RobotModel::PointMass { mass } => RobotState {
            position: state.nu,
            heading: 0.0,
            nu: force / *mass,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The paper's robot (spec §2 table) gives back (53)'s numbers.
    #[test]
    fn paper_robot_has_the_papers_matrices() {
        let p = UnicycleParams {
            mass: 45.76,
            yaw_inertia_com: 0.4232 - 45.76 * (0.2 * 7.94 / 45.76f64).powi(2),
            com_offset: 0.2 * 7.94 / 45.76,
            half_track: 0.1,
        };
        let th = p.theta_star();
        assert!((th - Theta::new(22.02, 0.86, 7.94)).norm() < 1e-12, "{th}");
        assert!((p.com_offset - 0.034703).abs() < 1e-6);
        assert!((p.yaw_inertia_com - 0.368092).abs() < 1e-6);
    }

    /// With no force, `m(u̇ − d_c ω²) = 0` and `J ω̇ + m d_c u ω = 0` (spec §2 in (u, ω)).
    #[test]
    fn unforced_unicycle_obeys_the_uw_form() {
        let p = UnicycleParams {
            mass: 45.76,
            yaw_inertia_com: 0.368092,
            com_offset: 0.034703,
            half_track: 0.1,
        };
        let model = RobotModel::Unicycle(p);
        let s = RobotState {
            position: Vector2::zeros(),
            heading: 0.3,
            nu: Vector2::new(0.7, 0.2),
        };
        let d = state_rate(&model, &s, Vector2::zeros());
        let (u, w) = s.speed_turn(0.1);
        let u_dot = 0.5 * (d.nu.x + d.nu.y);
        let w_dot = (d.nu.x - d.nu.y) / 0.2;
        assert!((u_dot - p.com_offset * w * w).abs() < 1e-12);
        assert!((p.yaw_inertia_p() * w_dot + p.mass * p.com_offset * u * w).abs() < 1e-12);
    }
}
