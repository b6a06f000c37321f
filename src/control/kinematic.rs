//! Velocity-level laws on the dynamic plants: [`Kinematic`] closes a [`KinematicLaw`] (what
//! Robotarium or IR-SIM users write: a desired velocity `ṗ_d`, or unicycle speeds
//! `(u_d, ω_d)`) with the paper's dynamic adaptive layer, so that it runs unchanged on the
//! ideal dynamic model and on Rapier, with the mass unknown to it.
//!
//! **Unicycles** (Section 4): `ṗ_d` becomes `(u_d, ω_d)` through the near-identity map of a point
//! a look-ahead `ℓ` ahead of P (Robotarium's single-integrator-to-unicycle map):
//! `u_d = h·ṗ_d`, `ω_d = (n·ṗ_d)/ℓ`, `h = (cos ψ, sin ψ)`, `n = (−sin ψ, cos ψ)`; then
//! `ν_d = (u_d + b ω_d, u_d − b ω_d)`, `s = ν − ν_d` (42) and
//! `τ = Y θ̂ − K_D s` (44) with `Y = [[ν̇_dR, ν̇_dL, ω ν_dL], [ν̇_dL, ν̇_dR, −ω ν_dR]]`, which makes
//! the error dynamics (45) `M_R ṡ + (C_R + K_D) s = Y θ̃`; `θ̂` moves by (15)-(16).
//!
//! **Point masses** (Section 3): `ż_d = ṗ_d`, `s = ż − ż_d` (9), `τ = Y θ̂ − K_D s` (13) with
//! `Y = [z̈_d, 0, 0]`.
//!
//! A velocity-level law gives `ν_d` but not its rate, which `Y` needs. The adapter estimates it
//! with a first-order filter of time constant `T_f` kept as the law's continuous state
//! (`ξ̇ = (ν_d − ξ)/T_f`, `ν̇_d ≈ (ν_d − ξ)/T_f`, a dirty derivative, exact as `T_f → 0`),
//! started at `ξ(0) = ν_d(0)`: it is integrated with the robot like any law state, and its two
//! numbers appear in `trajectory.csv` as `xi_0`, `xi_1`.
//!
//! **Lyapunov figures**: a velocity-level law has no potential unless it says so
//! ([`KinematicLaw::potential_gradient`]); without one the command's `grad` is NaN and so is the
//! unicycle `V` of (46) (its follower term needs `ψ_f`): the plot shows a gap, not a zero. The
//! point-mass `V` of (17) needs no gradient and is drawn as for any law.

use nalgebra::Vector2;

use crate::adaptation::Regressor;
use crate::control::{Body, Command, FormationLaw, LawState, LawView, StateVar};
use crate::reference::perp;

/// What a velocity-level law asks for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Velocity {
    /// `ṗ_d`, the desired world velocity of the robot's reference point, m/s.
    Point(Vector2<f64>),
    /// `(u_d, ω_d)`, unicycle forward speed (m/s) and turn rate (rad/s). On a point mass,
    /// `ṗ_d = u_d h` with `h` its (fixed) facing.
    Unicycle {
        /// `u_d`, m/s.
        speed: f64,
        /// `ω_d`, rad/s.
        turn_rate: f64,
    },
}

/// A velocity-level formation law: reads the same [`LawView`] as a [`FormationLaw`] (its own
/// state is not available: the adapter's filter uses it) and returns a velocity.
pub trait KinematicLaw: Send + Sync {
    /// Whether it reads its neighbours' velocities.
    fn reads_neighbour_velocities(&self) -> bool {
        false
    }

    /// Its sensing radius (see [`FormationLaw::sensing_radius`]), m.
    fn sensing_radius(&self) -> f64 {
        0.0
    }

    /// Whether its velocity is a function of the view alone (see
    /// [`FormationLaw::is_function_of_view`]); true by default.
    fn is_function_of_view(&self) -> bool {
        true
    }

    /// The velocity it asks for at this view.
    fn velocity(&self, view: &LawView<'_>) -> Velocity;

    /// `∇_{p_i}` of the potential the law descends, if it has one (the Lyapunov figures read
    /// it); `None` by default: no potential, `grad` is NaN.
    fn potential_gradient(&self, view: &LawView<'_>) -> Option<Vector2<f64>> {
        let _ = view;
        None
    }

    /// [`Self::velocity`] and [`Self::potential_gradient`] at one view, which is what the
    /// adapter asks for at each evaluation; override it when the two share their work (the
    /// paper's law computes both from one pass over its neighbours).
    fn velocity_and_gradient(&self, view: &LawView<'_>) -> (Velocity, Option<Vector2<f64>>) {
        (self.velocity(view), self.potential_gradient(view))
    }
}

/// A [`KinematicLaw`] closed by the paper's dynamic adaptive layer (see the module doc).
///
/// ```
/// use flotilla::control::{Kinematic, KinematicLaw, LawView, Velocity};
/// use flotilla::sim::{self, PlantKind, RunOptions};
///
/// /// Consensus on the sensed relative positions, leaders following their reference.
/// struct Consensus;
/// impl KinematicLaw for Consensus {
///     fn velocity(&self, view: &LawView<'_>) -> Velocity {
///         let mut v = -view.neighbours().map(|n| n.relative_position).sum::<nalgebra::Vector2<f64>>();
///         if let Some(r) = view.leader {
///             v += r.velocity - (view.own.position - r.position);
///         }
///         Velocity::Point(0.5 * v)
///     }
/// }
///
/// let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scenarios/paper_circle.toml");
/// let model = flotilla::load(&path, flotilla::Overrides { duration_secs: Some(2.0), ..Default::default() })?;
/// let laws: Vec<_> = model.controllers().iter()
///     .map(|c| Kinematic::new(Consensus, c.body, c.gains.k_d))
///     .collect();
/// for plant in [PlantKind::Ideal, PlantKind::Physics] {
///     let r = sim::run_with_laws(&model, &laws, plant, &mut [], RunOptions::default());
///     assert!(r.error.is_none(), "{:?}", r.error);
/// }
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct Kinematic<K> {
    /// The velocity-level law.
    pub law: K,
    /// The robot type it drives.
    pub body: Body,
    /// `K_D`, N·s/m.
    pub k_d: f64,
    /// `ℓ`, the look-ahead of the `ṗ_d → (u_d, ω_d)` map on unicycles, m.
    pub look_ahead: f64,
    /// `T_f`, the time constant of the `ν̇_d` filter, s.
    pub filter: f64,
}

/// Default `ℓ` (Robotarium's projection distance), m.
pub const DEFAULT_LOOK_AHEAD: f64 = 0.05;
/// Default `T_f`, s.
pub const DEFAULT_FILTER: f64 = 0.02;

impl<K: KinematicLaw> Kinematic<K> {
    /// `law` on `body` with gain `K_D`, `DEFAULT_LOOK_AHEAD` and `DEFAULT_FILTER`.
    pub fn new(law: K, body: Body, k_d: f64) -> Self {
        Self {
            law,
            body,
            k_d,
            look_ahead: DEFAULT_LOOK_AHEAD,
            filter: DEFAULT_FILTER,
        }
    }

    /// `ν_d` (unicycles) or `ż_d` (point masses) at this view.
    fn nu_d(&self, view: &LawView<'_>) -> Vector2<f64> {
        self.nu_d_of(view, self.law.velocity(view))
    }

    /// `ν_d` (unicycles) or `ż_d` (point masses) for the law's velocity `v` at this view.
    fn nu_d_of(&self, view: &LawView<'_>, v: Velocity) -> Vector2<f64> {
        let h = view.own.facing;
        match self.body {
            Body::Unicycle { half_track: b } => {
                let (u_d, w_d) = match v {
                    Velocity::Point(p) => (h.dot(&p), perp(h).dot(&p) / self.look_ahead),
                    Velocity::Unicycle { speed, turn_rate } => (speed, turn_rate),
                };
                Vector2::new(u_d + b * w_d, u_d - b * w_d)
            }
            Body::PointMass => match v {
                Velocity::Point(p) => p,
                Velocity::Unicycle { speed, .. } => speed * h,
            },
        }
    }
}

impl<K: KinematicLaw> FormationLaw for Kinematic<K> {
    fn reads_neighbour_velocities(&self) -> bool {
        self.law.reads_neighbour_velocities()
    }

    fn sensing_radius(&self) -> f64 {
        self.law.sensing_radius()
    }

    fn is_function_of_view(&self) -> bool {
        self.law.is_function_of_view()
    }

    fn state(&self) -> LawState {
        LawState {
            continuous: vec![StateVar::new("xi_0", 0.0), StateVar::new("xi_1", 0.0)],
            sampled: Vec::new(),
        }
    }

    fn init_state(&self, view: &LawView<'_>, state: &mut [f64]) {
        // ξ(0) = ν_d(0): the filter starts settled
        state.copy_from_slice(self.nu_d(view).as_slice());
    }

    fn command(&self, view: &LawView<'_>, state_rate: &mut [f64]) -> Command {
        let own = view.own;
        let (v, grad) = self.law.velocity_and_gradient(view);
        let nu_d = self.nu_d_of(view, v);
        let xi = Vector2::new(view.state[0], view.state[1]);
        let nu_d_dot = (nu_d - xi) / self.filter; // dirty derivative of ν_d
        state_rate.copy_from_slice(nu_d_dot.as_slice());
        let grad = grad.unwrap_or(Vector2::repeat(f64::NAN));
        let (s, y) = match self.body {
            Body::Unicycle { .. } => {
                let w = own.turn_rate;
                let y = Regressor::new(
                    nu_d_dot.x,
                    nu_d_dot.y,
                    w * nu_d.y,
                    nu_d_dot.y,
                    nu_d_dot.x,
                    -w * nu_d.x,
                );
                (own.nu - nu_d, y) // (42)
            }
            Body::PointMass => {
                let mut y = Regressor::zeros();
                y.set_column(0, &nu_d_dot);
                (own.velocity - nu_d, y) // (9)
            }
        };
        Command {
            force: y * view.theta_hat - self.k_d * s, // (44) / (13)
            regressor: y,
            s,
            nu_d,
            grad,
        }
    }
}
