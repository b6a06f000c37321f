//! The formation controllers of the paper, decentralized by type, and the interface of laws of
//! one's own.
//!
//! Every law implements [`FormationLaw`] (dyn-compatible) and is evaluated on its robot's
//! [`LawView`]: index, time, own state, each neighbour by index with its relative
//! position, velocity and pair term, the robots and obstacles within its sensing radius, the
//! summed field, its virtual leader and its state ([`LawState`]: continuous state integrated
//! with the plant, sampled state updated once per control period; `θ̂` is continuous state whose
//! rate is [`FormationLaw::estimate_rate`] and whose bound is [`FormationLaw::project_state`], by
//! default the paper's (15)-(16)). [`Kinematic`] closes a
//! velocity-level law with the paper's dynamic adaptive layer.
//!
//! A [`RobotController`] is a constant description of robot `i`'s law. Its
//! [`RobotController::command`] reads only a local view: the robot itself ([`OwnView`]), its graph
//! neighbours ([`NeighbourView`]: the pair potential's gradient and Hessian at the relative
//! position `p_i − p_j` ([`PairTerm`]), and velocities only in the "with neighbour velocity"
//! variants), its own virtual leader ([`LeaderState`]) and the field of nearby obstacles and
//! non-neighbour robots sensed around it ([`LocalField`]). It returns the wheel or body force
//! and the regressor and error that the adaptive law (15) needs; it never integrates anything.
//!
//! Potential gradient of robot `i` (spec errata 5, 9):
//! `g = ∇_{p_i} J = 2 Σ_{j∈N_i} ∇J_ij(p_i − p_j) + 2 (p_i − p_ri)` (the last term for leaders).
//!
//! **Holonomic robots** (Section 3, spec §5): `ż_d = −k_f g + ż_r` (11), `s = ż − ż_d` (9),
//! `τ = Y θ̂ − K_D s` (13)/(24) with `Y = z̈_d` (3.1, (12) sign as in erratum 1) or `Y = z̈_r`
//! for leaders and `0` for followers (3.2, (23)).
//!
//! **Unicycles** (Section 4, spec §4): `u_d = −k_f e_f + u_r cos(ψ_r − ψ)` (36),
//! `ω_d = ω_r + k_r u_r ((p_r − p)·n) + k_w sin(ψ_r − ψ)` ((37), erratum 3) for leaders;
//! `u_d = −k_f e_f` (38), `ω_d = k_w sin(ψ_f − ψ)` ((39), erratum 4) for followers;
//! `ν_d = (u_d + b ω_d, u_d − b ω_d)`, `s = ν − ν_d` (42), `τ = Y θ̂ − K_D s` (44) with
//! `Y = [[ν̇_dR, ν̇_dL, ω ν_dL], [ν̇_dL, ν̇_dR, −ω ν_dR]]`. `ν̇_d` is the total derivative along
//! the robot's own motion and its leader's (erratum 7), plus its neighbours' when their
//! velocities are known.
//!
//! | code name    | symbol          | unit     |
//! |--------------|-----------------|----------|
//! | `k_d`        | `K_D`           | N·s/m    |
//! | `k_f`        | `k_f`           | m/s per unit of ∇J (1/s for J in m²) |
//! | `k_w`        | `k_w`           | rad/s    |
//! | `k_r`        | `k_r`           | rad/m²   |
//! | `grad`       | `g = ∇_{p_i} J` | m        |
//! | `nu_d`       | `ν_d`           | m/s      |
//! | `nu_d_dot`   | `ν̇_d`           | m/s²     |
//! | `s`          | `s`             | m/s      |
//! | `force`      | `τ`             | N        |

pub(crate) mod kinematic;
pub(crate) mod pose;
pub(crate) mod view;

use nalgebra::{Matrix2, Vector2};

use crate::adaptation::{AdaptiveLaw, Regressor, Theta};

use crate::potential::{self, PairPotential};
use crate::reference::{LeaderState, perp};
pub use kinematic::{Kinematic, KinematicLaw, Velocity};
pub use pose::{AicardiGains, TERMINAL_LATERAL, UnicycleLaw};
pub use view::{LawView, Neighbours, SensedEntry, SensedId};

/// Below this `|∇J|` a follower does not turn (erratum 4).
pub const FOLLOWER_TURN_DEADBAND: f64 = 1e-9;

/// Which information about neighbours the law uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Variant {
    /// Section 3.1 (and its unicycle counterpart): neighbours' velocities are known.
    WithNeighbourVelocity,
    /// Section 3.2 (and the paper's simulated unicycle case): relative positions only.
    WithoutNeighbourVelocity,
}

/// Gains of one robot's law.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gains {
    /// `K_D` (paper: 100).
    pub k_d: f64,
    /// `k_f` (paper: 1).
    pub k_f: f64,
    /// `k_w`, unicycles only (paper: 0.1).
    pub k_w: f64,
    /// `k_r`, unicycles only (paper: 100).
    pub k_r: f64,
}

/// The robot type, as the controller knows it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Body {
    /// A unicycle with half-track `b` (m), wheel velocities `ν = (v_R, v_L)`.
    Unicycle {
        /// `b`, m.
        half_track: f64,
    },
    /// A planar point mass.
    PointMass,
}

/// What robot `i` measures about itself.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct OwnView {
    /// `p_i`, m (P, the axle midpoint, for unicycles).
    pub position: Vector2<f64>,
    /// `ψ_i`, rad (unused for point masses).
    pub heading: f64,
    /// `h_i = (cos ψ_i, sin ψ_i)`, the heading as a unit vector (unused for point masses). The
    /// sensing side supplies it (the physics plant straight from the body's rotation), so the
    /// law evaluates no trigonometric function for it.
    pub facing: Vector2<f64>,
    /// `ṗ_i` in the world frame, m/s.
    pub velocity: Vector2<f64>,
    /// `ν = (v_R, v_L)` for unicycles, m/s; `ż` for point masses.
    pub nu: Vector2<f64>,
    /// `ω_i`, rad/s (measured yaw rate; 0 for point masses).
    pub turn_rate: f64,
}

/// One edge's share of `∇_{p_i} J` and `∂²J/∂p_i²`: `2 ∇J_ij(z)` and `2 ∂²J_ij(z)` at the
/// relative position `z = p_i − p_j` (doubled because `J` counts each edge twice, erratum 5).
///
/// Both ends of an edge evaluate the same function of the same measurement (`z_ji = −z_ij`
/// exactly), so [`crate::sim::Controllers`] evaluates it once per edge, at `z` from the lower
/// endpoint, and hands the other end [`PairTerm::seen_from_other_end`]: the numbers are, to the
/// bit, the ones each end would have computed on its own.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PairTerm {
    /// `2 ∇J_ij(z) = 2 k z`, m.
    pub grad: Vector2<f64>,
    /// `2 ∂²J_ij(z) = 2 (k I + q z zᵀ)` as `(xx, xy, yy)` (symmetric).
    pub hess: [f64; 3],
}

impl PairTerm {
    /// The term of potential `pot` at `z = p_i − p_j`.
    #[inline]
    pub fn at(pot: &PairPotential, z: Vector2<f64>) -> Self {
        let (k, q) = pot.radial(z);
        let (qx, qy) = (q * z.x, q * z.y);
        // erratum 5: each edge counted twice
        Self {
            grad: Vector2::new(2.0 * k * z.x, 2.0 * k * z.y),
            hess: [2.0 * (k + qx * z.x), 2.0 * (qx * z.y), 2.0 * (k + qy * z.y)],
        }
    }

    /// The same edge seen from `p_j`: `z → −z` flips the gradient's sign (`k` depends on `|z|`
    /// only) and leaves the Hessian as it is, exactly.
    #[inline]
    pub fn seen_from_other_end(self) -> Self {
        Self {
            grad: -self.grad,
            hess: self.hess,
        }
    }
}

/// What robot `i` knows of one neighbour `j ∈ N_i` (an item of [`LawView::neighbours`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct NeighbourView {
    /// `j`, the neighbour's index in the scenario.
    pub index: usize,
    /// `z = p_i − p_j`, the sensed relative position, m.
    pub relative_position: Vector2<f64>,
    /// The edge's term at `z`, the paper's pair potential's share of `∇_{p_i} J` (erratum 5).
    pub term: PairTerm,
    /// `ṗ_j`, m/s: sensed only when some law [reads neighbour
    /// velocities](FormationLaw::reads_neighbour_velocities), zero otherwise.
    pub velocity: Vector2<f64>,
}

impl NeighbourView {
    /// `|p_i − p_j|`, m.
    #[inline]
    pub fn distance(&self) -> f64 {
        self.relative_position.norm()
    }
}

/// The sensed field of everything that is not a graph neighbour (obstacles, nearby robots):
/// gradient and Hessian of its potential at `p_i`, and its rate along the others' motion.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LocalField {
    /// `∇_{p_i} J_env`, m.
    pub gradient: Vector2<f64>,
    /// `∂²J_env/∂p_i²`.
    pub hessian: Matrix2<f64>,
    /// Part of `d/dt ∇_{p_i} J_env` from the motion of others (zero for fixed obstacles or when
    /// the others' velocities are not known).
    pub rate_from_others: Vector2<f64>,
}

/// A force command and what the adaptive law needs from it.
///
/// `s` and `grad` also feed the Lyapunov figures ([`crate::lyapunov`]): `V` of (17)/(46) is a
/// function of the state, the estimates and each command's `s`, and (unicycle followers, (46))
/// of `grad` through `ψ_f`. A law with no potential leaves `grad` at its default, NaN: the
/// Lyapunov value of such a sample is then NaN (a gap in the plot), never a silent zero.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    /// `τ`: `(F_R, F_L)` wheel traction forces for unicycles, world force for point masses, N.
    pub force: Vector2<f64>,
    /// `Y`.
    pub regressor: Regressor,
    /// `s`.
    pub s: Vector2<f64>,
    /// `ν_d` (unicycles) or `ż_d` (point masses).
    pub nu_d: Vector2<f64>,
    /// `g = ∇_{p_i} J`, or NaN for a law that has no potential (the default).
    pub grad: Vector2<f64>,
}

impl Default for Command {
    /// No force, `Y = 0`, `s = 0`, `ν_d = 0`, and `grad` NaN (no potential: see [`Command`]).
    fn default() -> Self {
        Self {
            force: Vector2::zeros(),
            regressor: Regressor::zeros(),
            s: Vector2::zeros(),
            nu_d: Vector2::zeros(),
            grad: Vector2::repeat(f64::NAN),
        }
    }
}

/// Robot `i`'s law: constant description, evaluated on a local view.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotController {
    /// Robot type.
    pub body: Body,
    /// Gains.
    pub gains: Gains,
    /// Which neighbour information is used.
    pub variant: Variant,
    /// Whether this robot tracks a virtual leader.
    pub is_leader: bool,
    /// The kinematic layer of unicycles: the paper's (36)-(39) or pose regulation (`pose`).
    pub unicycle_law: UnicycleLaw,
}

/// One named number of a law's own state, with its value at `t = 0`.
#[derive(Debug, Clone, PartialEq)]
pub struct StateVar {
    /// Its name: the column of `trajectory.csv` and the Rerun plot it appears under.
    pub name: String,
    /// Its value at `t = 0`.
    pub initial: f64,
}

impl StateVar {
    /// `name`, starting at `initial`.
    pub fn new(name: impl Into<String>, initial: f64) -> Self {
        Self {
            name: name.into(),
            initial,
        }
    }
}

/// A law's own state (besides `θ̂`): what [`FormationLaw::state`] declares.
///
/// * **continuous** state `x_c` has a rate, written by [`FormationLaw::command`], and is
///   integrated with the robot by whatever integrates the plant: at RK4's stages and every
///   stage of an error-controlled pair on the ideal plant (so it is part of the error control
///   and of the dense output), by one step over each control period on the physics plant (as
///   `θ̂` is).
/// * **sampled** state `x_s` is updated once per control period by
///   [`FormationLaw::update_sampled`] (at `t_k = k · dt_secs` on the ideal plant, at the start of
///   each control period on the physics plant) and held in between.
///
/// Both appear in `trajectory.csv` and in Rerun under their names.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LawState {
    /// Continuous state, in the order of [`LawView::state`] and of the rate slice.
    pub continuous: Vec<StateVar>,
    /// Sampled state, in the order of [`LawView::sampled`].
    pub sampled: Vec<StateVar>,
}

/// A robot's formation law, evaluated on its local view: what a researcher implements to run
/// their own law on both plants ([`crate::sim::run_with_laws`]; `examples/custom_law.rs` and
/// the `law_*` examples).
///
/// The law reads its robot's [`LawView`] (index, time, own state, each neighbour by index with
/// its relative position, the sensed robots and obstacles, its virtual leader, `θ̂` and its
/// own state) and returns the force with what its adaptive law needs. The trait is
/// dyn-compatible: a formation may mix law types as `Box<dyn FormationLaw>`, one per robot, and
/// every robot runs its own law object (no two robots' laws are ever merged).
///
/// `θ̂` is continuous law state like any other: its rate is [`FormationLaw::estimate_rate`]
/// and its bound in discrete time is [`FormationLaw::project_state`], by default the paper's
/// (15)-(16) on the command's `Y` and `s` with `|θ̂| ≤ M_θ` (so a law that returns `Y = 0`
/// keeps `θ̂` where it starts). A law may bring its own estimator (its own rate and bound, or
/// no bound) or none (a zero rate) by overriding the two, and keep other state
/// ([`LawState`]). The plants integrate `θ̂` with the robots and write it as
/// `theta_hat_*` whichever law runs.
///
/// The law itself is `&self`: the ideal plant evaluates it at the stages of its integrator, not
/// in time order, so whatever changes in time lives in its declared state.
///
/// ```
/// use flotilla::control::{Command, FormationLaw, LawState, LawView, StateVar};
/// use flotilla::sim::{self, PlantKind, RunOptions};
/// use nalgebra::Vector2;
///
/// /// Point masses: `τ = −k_p (p_i − p_j − d) − k_i ∫(p_i − p_j − d) − k_v ṗ_i`, `j` the first
/// /// neighbour (integral action: the integral is continuous state).
/// struct Pi { d: Vector2<f64> }
///
/// impl FormationLaw for Pi {
///     fn state(&self) -> LawState {
///         LawState {
///             continuous: vec![StateVar::new("int_x", 0.0), StateVar::new("int_y", 0.0)],
///             ..LawState::default()
///         }
///     }
///     fn command(&self, view: &LawView<'_>, rate: &mut [f64]) -> Command {
///         let e = view.neighbours().next().map_or(Vector2::zeros(), |n| n.relative_position - self.d);
///         rate.copy_from_slice(e.as_slice()); // d/dt ∫e = e
///         let int = Vector2::new(view.state[0], view.state[1]);
///         Command { force: -2.0 * e - 0.5 * int - 3.0 * view.own.velocity, ..Command::default() }
///     }
/// }
///
/// let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scenarios/holonomic_square.toml");
/// let model = flotilla::load(&path, flotilla::Overrides { duration_secs: Some(1.0), ..Default::default() })?;
/// let laws: Vec<Box<dyn FormationLaw>> =
///     (0..model.len()).map(|_| Box::new(Pi { d: Vector2::new(1.0, 0.0) }) as Box<dyn FormationLaw>).collect();
/// for plant in [PlantKind::Ideal, PlantKind::Physics] {
///     let r = sim::run_with_laws(&model, &laws, plant, &mut [], RunOptions::default());
///     assert!(r.error.is_none(), "{:?}", r.error);
///     assert_eq!(r.law_state.len(), 2 * model.len());
/// }
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub trait FormationLaw: Send + Sync {
    /// Whether the law reads its neighbours' velocities (they are sensed only if some law does;
    /// otherwise [`NeighbourView::velocity`] is zero).
    fn reads_neighbour_velocities(&self) -> bool {
        false
    }

    /// The radius within which the law sees other robots and obstacles as
    /// [`SensedEntry`]s (closest-point distance between shapes), m; 0 (the default): none.
    fn sensing_radius(&self) -> f64 {
        0.0
    }

    /// Whether the command is a function of the view alone: true by default, as the law is
    /// `&self`. Then, where the laws keep sampled state, the control pass computes each
    /// robot's command at a control period's sample in the same pass as its sampled-state
    /// update (one view for both), and hands it to an evaluation at exactly that sample (time,
    /// every robot's state, `θ̂` and law state equal to the bit: every plant's first evaluation
    /// of the period) instead of calling [`Self::command`] again. A law that must see every
    /// evaluation (one that gathers its robots' views for one batched call, as the Python
    /// laws do) returns false.
    fn is_function_of_view(&self) -> bool {
        true
    }

    /// The law's own state (none by default), asked once when the run is set up.
    fn state(&self) -> LawState {
        LawState::default()
    }

    /// Sets the continuous state at `t = 0` from the first view (`state` holds the declared
    /// initial values on entry, as does `view.state`). Keeps them by default.
    fn init_state(&self, view: &LawView<'_>, state: &mut [f64]) {
        let _ = (view, state);
    }

    /// The command at this view; writes the rate of the continuous state into `state_rate`
    /// (as long as [`LawState::continuous`]; nothing to write without continuous state).
    fn command(&self, view: &LawView<'_>, state_rate: &mut [f64]) -> Command;

    /// `θ̂̇` at this view, given the law's command there: by default the paper's adaptive law
    /// (15) with the projection (16) of the scenario's `[adaptation]`, on `command.regressor`
    /// and `command.s`.
    #[inline]
    fn estimate_rate(&self, view: &LawView<'_>, command: &Command) -> Theta {
        view.adaptation
            .rate(view.theta_hat, &command.regressor, &command.s)
    }

    /// Brings `θ̂` and the continuous state back into their admissible set after every step
    /// of the plant (each RK4 step, each accepted step of an error-controlled pair and its
    /// dense output, each physics control period): the discrete-time counterpart of a
    /// projection such as (16), which holds its bound only in continuous time. Returns whether
    /// anything moved (an error-controlled pair then evaluates the rate there anew).
    ///
    /// By default the scenario's `[adaptation]` set ([`AdaptiveLaw::project`]): the paper's,
    /// `θ̂` radially onto `|θ̂| ≤ M_θ` ([`crate::adaptation::keep_in_ball`]; inside the ball
    /// nothing moves, to the bit), or onto a box; the rest of the state as it is. With [`FormationLaw::estimate_rate`] this is
    /// all of the paper's estimator: a law with an estimator of its own overrides both (its
    /// own bound, or none), and a law with no estimator returns a zero rate and keeps `θ̂` at
    /// `θ̂(0)`. An anti-windup clamp of an integral is written here too.
    ///
    /// ```
    /// use flotilla::adaptation::{keep_in_ball, AdaptiveLaw, Theta};
    /// use flotilla::control::{Command, FormationLaw, LawView};
    /// use flotilla::sim::{self, PlantKind, RunOptions};
    ///
    /// /// Holds its robot still and estimates nothing; `θ̂` kept in a ball of its own, 1 kg.
    /// struct Hold;
    /// impl FormationLaw for Hold {
    ///     fn command(&self, view: &LawView<'_>, _rate: &mut [f64]) -> Command {
    ///         Command { force: -100.0 * view.own.velocity, ..Command::default() }
    ///     }
    ///     fn estimate_rate(&self, _view: &LawView<'_>, _command: &Command) -> Theta {
    ///         Theta::zeros()
    ///     }
    ///     fn project_state(&self, _a: &AdaptiveLaw, theta_hat: &mut Theta, _s: &mut [f64]) -> bool {
    ///         keep_in_ball(theta_hat, 1.0)
    ///     }
    /// }
    ///
    /// let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scenarios/holonomic_square.toml");
    /// let model = flotilla::load(&path, flotilla::Overrides { duration_secs: Some(1.0), ..Default::default() })?;
    /// let laws: Vec<Hold> = (0..model.len()).map(|_| Hold).collect();
    /// let r = sim::run_with_laws(&model, &laws, PlantKind::Ideal, &mut [], RunOptions::default());
    /// // θ̂(0) = 5 kg is outside this law's ball: the first step ends on it
    /// assert!(r.theta_hat.iter().all(|t| (t.norm() - 1.0).abs() < 1e-12));
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    #[inline]
    fn project_state(
        &self,
        adaptation: &AdaptiveLaw,
        theta_hat: &mut Theta,
        state: &mut [f64],
    ) -> bool {
        let _ = state;
        adaptation.project(theta_hat)
    }

    /// Updates the sampled state once per control period (see [`LawState`]): `sampled` holds
    /// the values of [`LawView::sampled`] on entry. Nothing by default.
    fn update_sampled(&self, view: &LawView<'_>, sampled: &mut [f64]) {
        let _ = (view, sampled);
    }
}

impl<L: FormationLaw + ?Sized> FormationLaw for Box<L> {
    #[inline]
    fn reads_neighbour_velocities(&self) -> bool {
        (**self).reads_neighbour_velocities()
    }
    #[inline]
    fn sensing_radius(&self) -> f64 {
        (**self).sensing_radius()
    }
    fn is_function_of_view(&self) -> bool {
        (**self).is_function_of_view()
    }
    fn state(&self) -> LawState {
        (**self).state()
    }
    fn init_state(&self, view: &LawView<'_>, state: &mut [f64]) {
        (**self).init_state(view, state)
    }
    #[inline]
    fn command(&self, view: &LawView<'_>, state_rate: &mut [f64]) -> Command {
        (**self).command(view, state_rate)
    }
    #[inline]
    fn estimate_rate(&self, view: &LawView<'_>, command: &Command) -> Theta {
        (**self).estimate_rate(view, command)
    }
    #[inline]
    fn project_state(
        &self,
        adaptation: &AdaptiveLaw,
        theta_hat: &mut Theta,
        state: &mut [f64],
    ) -> bool {
        (**self).project_state(adaptation, theta_hat, state)
    }
    fn update_sampled(&self, view: &LawView<'_>, sampled: &mut [f64]) {
        (**self).update_sampled(view, sampled)
    }
}

/// The paper's laws (Sections 3 and 4), reading the pair terms of the view.
impl FormationLaw for RobotController {
    #[inline]
    fn reads_neighbour_velocities(&self) -> bool {
        self.variant == Variant::WithNeighbourVelocity
    }

    #[inline(always)]
    fn command(&self, view: &LawView<'_>, _state_rate: &mut [f64]) -> Command {
        RobotController::command(
            self,
            view.own,
            view.neighbours(),
            view.leader,
            view.field,
            view.theta_hat,
        )
    }
}

/// `g`, `∂g/∂p_i` and `ġ` of robot `i` (see the module doc).
struct Field {
    g: Vector2<f64>,
    g_dot: Vector2<f64>,
}

impl RobotController {
    // always: inlined into the control pass with `unicycle`/`holonomic` (out of line they cost
    // the paper run +7 % instructions, measured when pose regulation made `command` larger)
    #[inline(always)]
    fn field(
        &self,
        own: &OwnView,
        neighbours: impl IntoIterator<Item = NeighbourView>,
        leader: Option<&LeaderState>,
        env: &LocalField,
        own_velocity: Vector2<f64>,
    ) -> Field {
        let use_nv = self.variant == Variant::WithNeighbourVelocity;
        let mut g = env.gradient;
        let mut h_ii = env.hessian;
        let mut g_dot_others = if use_nv {
            env.rate_from_others
        } else {
            Vector2::zeros()
        };
        // Σ_j over the neighbours in scalars (each term already doubled, erratum 5)
        let (mut gx, mut gy) = (0.0, 0.0);
        let (mut hxx, mut hxy, mut hyy) = (0.0, 0.0, 0.0);
        for nb in neighbours {
            let PairTerm {
                grad,
                hess: [h_xx, h_xy, h_yy],
            } = nb.term;
            gx += grad.x;
            gy += grad.y;
            hxx += h_xx;
            hxy += h_xy;
            hyy += h_yy;
            if use_nv {
                // ∂g/∂p_j = −2 ∂²J_ij
                let v = nb.velocity;
                g_dot_others.x -= h_xx * v.x + h_xy * v.y;
                g_dot_others.y -= h_xy * v.x + h_yy * v.y;
            }
        }
        g += Vector2::new(gx, gy);
        h_ii += Matrix2::new(hxx, hxy, hxy, hyy);
        if let Some(r) = leader {
            let ev = potential::tracking(own.position - r.position); // erratum 9
            g += ev.gradient;
            h_ii += ev.hessian;
            g_dot_others -= 2.0 * r.velocity; // the leader's own motion inside J_ri
        }
        Field {
            g,
            g_dot: h_ii * own_velocity + g_dot_others,
        }
    }

    /// Evaluates the law on the local view. `leader` must be `Some` exactly for leaders.
    #[inline(always)]
    pub fn command(
        &self,
        own: &OwnView,
        neighbours: impl IntoIterator<Item = NeighbourView>,
        leader: Option<&LeaderState>,
        env: &LocalField,
        theta_hat: &Theta,
    ) -> Command {
        let leader = if self.is_leader { leader } else { None };
        match self.body {
            Body::PointMass => self.holonomic(own, neighbours, leader, env, theta_hat),
            Body::Unicycle { half_track } => match &self.unicycle_law {
                UnicycleLaw::Paper => {
                    self.unicycle(own, neighbours, leader, env, theta_hat, half_track)
                }
                UnicycleLaw::Aicardi(g) => {
                    self.pose_regulation(g, own, neighbours, leader, env, theta_hat, half_track)
                }
            },
        }
    }

    #[inline(always)]
    fn holonomic(
        &self,
        own: &OwnView,
        neighbours: impl IntoIterator<Item = NeighbourView>,
        leader: Option<&LeaderState>,
        env: &LocalField,
        theta_hat: &Theta,
    ) -> Command {
        let Gains { k_d, k_f, .. } = self.gains;
        let f = self.field(own, neighbours, leader, env, own.velocity);
        // (11)
        let mut z_d_dot = -k_f * f.g;
        let mut z_r_ddot = Vector2::zeros();
        if let Some(r) = leader {
            z_d_dot += r.velocity;
            z_r_ddot = r.accel;
        }
        let s = own.velocity - z_d_dot; // (9)
        let y_col = match self.variant {
            // 3.1: Y = z̈_d = −k_f (d/dt)∇J + z̈_r ((12), sign as in erratum 1)
            Variant::WithNeighbourVelocity => -k_f * f.g_dot + z_r_ddot,
            // 3.2: Y = z̈_r for leaders, 0 for followers (23)
            Variant::WithoutNeighbourVelocity => z_r_ddot,
        };
        let mut y = Regressor::zeros();
        y.set_column(0, &y_col);
        Command {
            force: y * theta_hat - k_d * s, // (13)/(24)
            regressor: y,
            s,
            nu_d: z_d_dot,
            grad: f.g,
        }
    }

    #[inline(always)]
    fn unicycle(
        &self,
        own: &OwnView,
        neighbours: impl IntoIterator<Item = NeighbourView>,
        leader: Option<&LeaderState>,
        env: &LocalField,
        theta_hat: &Theta,
        b: f64,
    ) -> Command {
        let Gains { k_d, k_f, k_w, k_r } = self.gains;
        let h = own.facing;
        let n = perp(h);
        let w = own.turn_rate;
        let u = 0.5 * (own.nu.x + own.nu.y);
        // erratum 7: the robot's own motion is ṗ_i = u_i h_i
        let f = self.field(own, neighbours, leader, env, u * h);
        let (g, g_dot) = (f.g, f.g_dot);
        let e_f = g.dot(&h);
        let e_f_dot = g_dot.dot(&h) + w * g.dot(&n); // ḣ = ω n
        let (u_d, u_d_dot, w_d, w_d_dot);
        if let Some(r) = leader {
            let dpsi = r.heading - own.heading;
            let (sin_d, cos_d) = dpsi.sin_cos();
            let dpsi_dot = r.turn_rate - w;
            // (36)
            u_d = -k_f * e_f + r.speed * cos_d;
            u_d_dot = -k_f * e_f_dot + r.speed_rate * cos_d - r.speed * sin_d * dpsi_dot;
            // (37), sign as in erratum 3
            let rel = r.position - own.position;
            let e_bar = rel.dot(&n);
            let e_bar_dot = r.velocity.dot(&n) - w * rel.dot(&h); // ṗ_i·n = 0, ṅ = −ω h
            w_d = r.turn_rate + k_r * r.speed * e_bar + k_w * sin_d;
            w_d_dot = r.turn_accel
                + k_r * (r.speed_rate * e_bar + r.speed * e_bar_dot)
                + k_w * cos_d * dpsi_dot;
        } else {
            // (38)
            u_d = -k_f * e_f;
            u_d_dot = -k_f * e_f_dot;
            // (39), erratum 4: ω_d = k_w sin(ψ_f − ψ) = −k_w (g·n)/|g|
            let gn = g.norm();
            if gn < FOLLOWER_TURN_DEADBAND {
                w_d = 0.0;
                w_d_dot = 0.0;
            } else {
                let g_n = g.dot(&n);
                let g_n_dot = g_dot.dot(&n) - w * e_f;
                w_d = -k_w * g_n / gn;
                w_d_dot = -k_w * (g_n_dot / gn - g_n * g.dot(&g_dot) / (gn * gn * gn));
            }
        }
        let nu_d = Vector2::new(u_d + b * w_d, u_d - b * w_d);
        let nu_d_dot = Vector2::new(u_d_dot + b * w_d_dot, u_d_dot - b * w_d_dot);
        let s = own.nu - nu_d; // (42)
        let y = Regressor::new(
            nu_d_dot.x,
            nu_d_dot.y,
            w * nu_d.y,
            nu_d_dot.y,
            nu_d_dot.x,
            -w * nu_d.x,
        );
        Command {
            force: y * theta_hat - k_d * s, // (44), R^T B = I in wheel coordinates
            regressor: y,
            s,
            nu_d,
            grad: g,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn potentials(d: f64) -> [PairPotential; 2] {
        [
            PairPotential::paper(0.01, 10.0, d),
            PairPotential::Barrier {
                gain: 1.0,
                spacing: d,
            },
        ]
    }

    proptest! {
        /// The edge pass hands the higher endpoint the lower one's term, flipped: that must be,
        /// to the bit, what it would compute at its own relative position `−z`.
        #[test]
        fn the_other_end_sees_exactly_its_own_term(
            x in -2.0f64..2.0, y in -2.0f64..2.0, d in 0.1f64..1.5,
        ) {
            prop_assume!(x.hypot(y) > 1e-3);
            let z = Vector2::new(x, y);
            for pot in potentials(d) {
                let mine = PairTerm::at(&pot, z).seen_from_other_end();
                let theirs = PairTerm::at(&pot, -z);
                prop_assert_eq!(mine.grad.x.to_bits(), theirs.grad.x.to_bits());
                prop_assert_eq!(mine.grad.y.to_bits(), theirs.grad.y.to_bits());
                for k in 0..3 {
                    prop_assert_eq!(mine.hess[k].to_bits(), theirs.hess[k].to_bits());
                }
            }
        }

        /// `PairTerm` is twice the potential's own gradient and Hessian (erratum 5).
        #[test]
        fn the_term_is_twice_the_potentials_derivatives(
            x in -2.0f64..2.0, y in -2.0f64..2.0, d in 0.1f64..1.5,
        ) {
            prop_assume!(x.hypot(y) > 1e-3);
            let z = Vector2::new(x, y);
            for pot in potentials(d) {
                let t = PairTerm::at(&pot, z);
                let ev = pot.eval(z);
                let scale = 1.0 + ev.gradient.norm() + ev.hessian.norm();
                prop_assert!((t.grad - 2.0 * ev.gradient).norm() < 1e-12 * scale);
                let h = Matrix2::new(t.hess[0], t.hess[1], t.hess[1], t.hess[2]);
                prop_assert!((h - 2.0 * ev.hessian).norm() < 1e-12 * scale, "{h} vs {}", ev.hessian);
            }
        }
    }
}
