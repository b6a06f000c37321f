//! Pose regulation of unicycles: Aicardi et al.'s polar-coordinate law as the kinematic layer,
//! closed by the paper's dynamic adaptive layer (42)-(45) with (15)-(16).
//!
//! The paper's unicycle laws (36)-(39) are smooth and time-invariant; with the virtual leader at
//! rest (`u_r = ω_r = 0`) Brockett's condition says no such feedback stabilises a unicycle to a
//! pose. Aicardi, Casalino, Bicchi and Balestrino ("Closed loop steering of unicycle-like
//! vehicles via Lyapunov techniques", IEEE Robotics & Automation Magazine 2(1):27-35, 1995) write
//! the error in polar coordinates, which are singular at the goal, and there the law is smooth.
//! For a goal at `w` from P (`w = p_g − p`), with goal heading `ψ_g`:
//!
//! `e = |w|`, `φ = ∠w`, `α = φ − ψ`, `θ = φ − ψ_g` (both wrapped to `(−π, π]`);
//! `ė = −u cos α`, `α̇ = −ω + u sin α / e`, `θ̇ = u sin α / e`;
//! `u_d = γ e cos α`, `ω_d = k α + γ (cos α sin α / α)(α + h θ)`;
//! `V = ½(λ e² + α² + h θ²)`, `V̇ = −λ γ e² cos²α − k α² ≤ 0` (for any `λ > 0`),
//! so `e, α, θ → 0`: P reaches `p_g` with heading `ψ_g` (for `e > 0`; `e` never reaches 0 in
//! finite time). Near the goal `α` and `θ` are angles of a vector that vanishes, and `ω_d` does
//! not vanish with it; below `e ≈ ε` ([`TERMINAL_DISTANCE`], 0.1 mm) the turning law hands over
//! smoothly to `ω_T = k (ψ_g − ψ)` (leaders; 0 for followers): `ω_d = β ω_A + (1 − β) ω_T`,
//! `β = e²/(e² + ε²)`. The forward law `u_d = γ e cos α = γ w·h` is the same on both sides.
//!
//! **Leaders** whose virtual leader rests regulate to its pose: `w = (p_r − p) − (k_f/γ) g_env`,
//! `ψ_g = ψ_r`, where `g_env` is the sensed field of obstacles and non-neighbours (zero away
//! from them). The graph neighbours' pair terms are left out: they vanish in the formation, and
//! near the goal any shift of it swings `α` and `θ`; the followers' repulsion keeps them apart. While their
//! virtual leader moves, leaders track it with the paper's (36)-(37) unchanged: a reference
//! that comes to rest hands the residual tracking error to the regulator.
//!
//! **Followers** have no goal pose, only a place: the minimum of the formation potential.
//! `w = −(k_f/γ) g`, `h = 0` (no goal heading): `u_d = γ e cos α = −k_f g·h` is the paper's
//! (38) and `ω_d = k α + γ sin α cos α` turns the robot towards `−g` with Aicardi's
//! compensation of the line of sight's rotation, in place of (39); `J̇ = −k_f (g·h)² ≤ 0`
//! with the neighbours at rest.
//!
//! `ν̇_d` is analytic (no filter): the derivative along the kinematic closed loop `ṗ = u_d h`,
//! `ψ̇ = ω_d` (not along the measured motion, as erratum 7 does for the paper's laws: near the
//! goal `α̇` carries `u/e`, and with the measured `u` that became a loop gain the physics plant's
//! one-period-old measurements could not carry), with the goal's own rate from the Hessian of
//! the potential: `ẇ = −ṗ − (k_f/γ) H_env ṗ` (leaders), `ẇ = −(k_f/γ) ġ` (followers, `ġ = H ṗ`
//! plus the neighbours' motion in the "with neighbour velocity" variant);
//! `ė = w·ẇ/e`, `φ̇ = (w × ẇ)/e²`, `α̇ = φ̇ − ω_d`, `θ̇ = φ̇`. On the ideal plant `ν → ν_d`
//! and the two derivatives agree.
//!
//! | code name | symbol | unit  |
//! |-----------|--------|-------|
//! | `gamma`   | `γ`    | 1/s   |
//! | `k`       | `k`    | 1/s   |
//! | `h`       | `h`    | –     |
//! | `w`       | `w`    | m     |
//! | `e`       | `e`    | m     |
//! | `alpha`   | `α`    | rad   |
//! | `theta`   | `θ`    | rad   |

use nalgebra::{Matrix2, Vector2};

use crate::adaptation::{Regressor, Theta};
use crate::control::{Command, LocalField, NeighbourView, OwnView, RobotController, Variant};
use crate::reference::{LeaderState, REST_SPEED};

/// Gains of Aicardi et al.'s law.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AicardiGains {
    /// `γ`, 1/s: `u_d = γ e cos α` (Aicardi et al.'s simulations: 3; default 1).
    pub gamma: f64,
    /// `k`, 1/s: the turning gain on `α` (Aicardi et al.: 6; default 3.5).
    pub k: f64,
    /// `h`, dimensionless: the weight of `θ` (Aicardi et al.: 1; default 3).
    pub h: f64,
    /// `ε_L`, m: with it the terminal blend weighs `q = (w·h)² + e⁴/ε_L²` instead of `e²`
    /// ([`TERMINAL_LATERAL`] says why; `None`, the default, keeps `β = e²/(e² + ε²)`).
    pub lateral: Option<f64>,
}

impl Default for AicardiGains {
    /// `γ = 1`, `k = 3.5`, `h = 3`. Near the goal `α̇ ≈ −k α − γ h θ`, `θ̇ ≈ γ α`: the angles
    /// fall at the roots of `λ² + k λ + γ² h`, here 1.5/s and 2/s, faster than `e` (at `γ`), so
    /// the heading is settled before `e` reaches `TERMINAL_DISTANCE`. (Aicardi et al.'s
    /// `(3, 6, 1)` has a slow angle mode at 0.17 γ: the heading would lag the position.)
    fn default() -> Self {
        Self {
            gamma: 1.0,
            k: 3.5,
            h: 3.0,
            lateral: None,
        }
    }
}

/// The kinematic layer of a unicycle formation.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum UnicycleLaw {
    /// The paper's (36)-(39) (the default).
    #[default]
    Paper,
    /// Aicardi et al.'s pose regulation (see the module doc).
    Aicardi(AicardiGains),
}

/// Below this `e` (m) the goal's direction is not defined: only the terminal law acts.
pub const MIN_DISTANCE: f64 = 1e-12;

/// `ε`, m: below it the turning law hands over from Aicardi et al.'s `ω_A` to the terminal
/// `ω_T` (module doc). `ω_A` does not vanish with `e`, and near the goal it reads the angles of
/// a vanishing vector: a lateral shift `δ` of P turns `α` by `δ/e`. Without the hand-over a run
/// of `unicycle_pose_aicardi` diverged on the ideal plant at `e ≈ 1e-10 m` (the rounding of the
/// positions), and with `ε = 1e-6 m` on the physics plant at `e ≈ 4e-5 m`: Rapier integrates
/// P's position over a step before the constraint impulse removes its lateral velocity, so P
/// creeps sideways by ~`d_c ω̇ dt²` a step (our reading), which `α` amplifies by `1/e`. At
/// 0.1 mm it no longer mattered there. With gains whose angle modes are faster than `γ`
/// ([`AicardiGains::default`]) the robot arrives aligned (`α`, `θ` small), so what is left
/// across its heading, `e sin α`, is far below `ε`; it then decays as `(e/ε)²` only. A robot
/// handed a goal that is already within `ε` and beside it (a tracking residual when the
/// reference stops) rests where `β ω_A` balances `(1 − β) ω_T`: `|ψ_g − ψ| ≈ (e/ε)² π/2`.
/// (1 mm left 2.6 mrad in `unicycle_park`.)
pub const TERMINAL_DISTANCE: f64 = 1e-4;

/// `ε_L`, m, suggested for `controller.aicardi_lateral_m` (opt-in, [`AicardiGains::lateral`]):
/// the scale of the blend's second term, `β = q/(q + ε²)`,
/// `q = (w·h)² + e⁴/ε_L²`. With `β = e²/(e² + ε²)` (`q = e²`) a robot that arrived within `ε`
/// beside its goal (`α ≈ ±π/2`, so `u_d ≈ 0`) rested where `β ω_A` balances `(1 − β) ω_T`,
/// `|ψ_g − ψ| ≈ β/(1 − β) · π/2`: 32 mrad at `e = 14 µm` on the ideal plant with `θ̂ = θ*`
/// (issue 35: 0 of 59 random starts converged there, 59 of 59 on the kinematic plant, which
/// arrives aligned). Beside the goal `q` is `e⁴/ε_L²`, so `β ≈ e⁴/(ε ε_L)²` and the heading is
/// reached to `β π/2` (6 µrad at 14 µm; under 1 mrad below 50 µm); ahead of or behind it
/// `q ≈ e²` as before; and beyond `√(ε ε_L)` (0.3 mm) `β → 1` whatever `α`. With `θ̂ = θ*`
/// held it took the ideal plant from 0 to 59 of 59 random starts. Opt-in:
/// `unicycle_pose_aicardi` sets it, `unicycle_park` does not (there it left a leader 60 mrad
/// off on Rapier, 2.6 mrad without).
pub const TERMINAL_LATERAL: f64 = 1e-3;

/// `x` wrapped to `(−π, π]`.
#[inline]
fn wrap(x: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    let y = x.rem_euclid(TAU);
    if y > PI { y - TAU } else { y }
}

/// `f(α) = sin α cos α / α` and `f′(α)`, with their series near 0.
#[inline]
fn f_and_slope(alpha: f64) -> (f64, f64) {
    if alpha.abs() < 1e-4 {
        let a2 = alpha * alpha;
        // sin 2α / 2α = 1 − (2/3) α² + (2/15) α⁴
        (
            1.0 - 2.0 / 3.0 * a2,
            -4.0 / 3.0 * alpha + 8.0 / 15.0 * a2 * alpha,
        )
    } else {
        let (s2, c2) = (2.0 * alpha).sin_cos();
        (
            s2 / (2.0 * alpha),
            (2.0 * alpha * c2 - s2) / (2.0 * alpha * alpha),
        )
    }
}

/// `(u_d, u̇_d, ω_d, ω̇_d)` of Aicardi et al.'s law for the goal vector `w`, goal heading `goal`
/// (`None`: position only, `h = 0`) and the robot's heading `psi`, with the terminal blend of
/// the module doc: `ω_d = β ω_A + (1 − β) ω_T`, `β = e²/(e² + ε²)`, `ω_T = k (ψ_g − ψ)` (0
/// without a goal heading), `ε = eps` (m). The rates are taken along the
/// kinematic closed loop `ṗ = u_d h`, `ψ̇ = ω_d`, on which the goal moves as
/// `ẇ = w_dot_per_speed · u_d + w_dot_rest`.
#[inline]
pub fn aicardi(
    g: &AicardiGains,
    w: Vector2<f64>,
    w_dot_per_speed: Vector2<f64>,
    w_dot_rest: Vector2<f64>,
    psi: f64,
    goal: Option<f64>,
    eps: f64,
) -> (f64, f64, f64, f64) {
    // the terminal turning law: to the goal heading, smooth at e = 0
    let w_t = goal.map_or(0.0, |psi_g| g.k * wrap(psi_g - psi));
    let e = w.norm();
    if e < MIN_DISTANCE {
        let w_t_dot = if goal.is_some() { -g.k * w_t } else { 0.0 };
        return (0.0, 0.0, w_t, w_t_dot);
    }
    let phi = w.y.atan2(w.x);
    let alpha = wrap(phi - psi);
    let (h, theta) = match goal {
        Some(psi_g) => (g.h, wrap(phi - psi_g)),
        None => (0.0, 0.0),
    };
    let (sin_a, cos_a) = alpha.sin_cos();
    let (f, f_slope) = f_and_slope(alpha);
    let sum = alpha + h * theta;
    let u_d = g.gamma * e * cos_a;
    let w_a = g.k * alpha + g.gamma * f * sum;
    // the blend's weight from q = (w·h)² + e⁴/ε_L² (module doc): a robot beside its goal
    // within ~√(ε ε_L) turns to the goal heading instead of balancing ω_A against ω_T
    let (e2, eps2) = (e * e, eps * eps);
    let along = e * cos_a; // w·h
    let q = match g.lateral {
        Some(l) => along * along + e2 * e2 / (l * l),
        None => e2,
    };
    let beta = q / (q + eps2);
    let w_d = beta * w_a + (1.0 - beta) * w_t;
    // rates along ṗ = u_d h, ψ̇ = ω_d: no measured velocity enters (near the goal α̇ carries
    // u/e, and the measured u, one control period old on the physics plant, made that a
    // loop gain of ~1e6 N·s/m that diverged there)
    let w_dot = w_dot_per_speed * u_d + w_dot_rest;
    let e_dot = w.dot(&w_dot) / e;
    let phi_dot = (w.x * w_dot.y - w.y * w_dot.x) / (e * e);
    let alpha_dot = phi_dot - w_d;
    let theta_dot = if goal.is_some() { phi_dot } else { 0.0 }; // goal at rest: ψ̇_g = 0
    let u_d_dot = g.gamma * (e_dot * cos_a - e * sin_a * alpha_dot);
    let w_a_dot =
        g.k * alpha_dot + g.gamma * (f_slope * alpha_dot * sum + f * (alpha_dot + h * theta_dot));
    let w_t_dot = if goal.is_some() { -g.k * w_d } else { 0.0 };
    // q̇ = 2 (w·h)(ẇ·h + w·ḣ) + 4 e³ ė / ε_L², ḣ = ω_d h⊥ (w·h⊥ = e sin α)
    let q_dot = match g.lateral {
        Some(l) => {
            let h_dir = Vector2::new(psi.cos(), psi.sin());
            2.0 * along * (w_dot.dot(&h_dir) + w_d * e * sin_a) + 4.0 * e2 * e * e_dot / (l * l)
        }
        None => 2.0 * e * e_dot,
    };
    let beta_dot = eps2 * q_dot / ((q + eps2) * (q + eps2));
    let w_d_dot = beta_dot * (w_a - w_t) + beta * w_a_dot + (1.0 - beta) * w_t_dot;
    (u_d, u_d_dot, w_d, w_d_dot)
}

/// Whether a virtual leader rests (its speed and turn rate below [`REST_SPEED`]).
#[inline]
pub fn rests(r: &LeaderState) -> bool {
    r.speed.abs() < REST_SPEED && r.turn_rate.abs() < REST_SPEED
}

impl RobotController {
    /// The law of the module doc on robot `i`'s local view (unicycles, half-track `b`).
    #[allow(clippy::too_many_arguments)]
    #[inline(never)] // off the paper law's path: the control pass inlines that one
    pub(super) fn pose_regulation(
        &self,
        gains: &AicardiGains,
        own: &OwnView,
        neighbours: impl IntoIterator<Item = NeighbourView>,
        leader: Option<&LeaderState>,
        env: &LocalField,
        theta_hat: &Theta,
        b: f64,
    ) -> Command {
        let k_f = self.gains.k_f;
        let h = own.facing;
        let c = k_f / gains.gamma;
        let (u_d, u_d_dot, w_d, w_d_dot, grad) = match leader {
            Some(r) if !rests(r) => {
                // tracking: the paper's (36)-(37), unchanged
                return self.unicycle(own, neighbours, Some(r), env, theta_hat, b);
            }
            Some(r) => {
                // the neighbours' pair terms are left out: they are zero in the formation, and
                // near the goal any shift of it swings α and θ (a follower passing within its
                // spacing turned a leader at rest by 0.9 rad); obstacles and non-neighbours stay
                let mut g_all = env.gradient;
                for nb in neighbours {
                    g_all += nb.term.grad;
                }
                let w = (r.position - own.position) - c * env.gradient;
                // ẇ = −ṗ − c H_env ṗ − c ġ_env,others with ṗ = u_d h
                let per_speed = -h - c * (env.hessian * h);
                let (a, b_, cc, d) = aicardi(
                    gains,
                    w,
                    per_speed,
                    -c * env.rate_from_others,
                    own.heading,
                    Some(r.heading),
                    TERMINAL_DISTANCE,
                );
                // the Lyapunov figures read the paper's g, tracking term included (erratum 9)
                let grad = g_all + 2.0 * (own.position - r.position);
                (a, b_, cc, d, grad)
            }
            None => {
                // g, ∂g/∂p_i and the part of ġ from the neighbours' motion, as in (38)-(39)
                let use_nv = self.variant == Variant::WithNeighbourVelocity;
                let mut g = env.gradient;
                let mut hess = env.hessian;
                let mut others = if use_nv {
                    env.rate_from_others
                } else {
                    Vector2::zeros()
                };
                for nb in neighbours {
                    let t = nb.term;
                    let h_ij = Matrix2::new(t.hess[0], t.hess[1], t.hess[1], t.hess[2]);
                    g += t.grad;
                    hess += h_ij;
                    if use_nv {
                        others -= h_ij * nb.velocity; // ∂g/∂p_j = −2 ∂²J_ij
                    }
                }
                let (a, b_, cc, d) = aicardi(
                    gains,
                    -c * g,
                    -c * (hess * h),
                    -c * others,
                    own.heading,
                    None,
                    // followers have no goal heading: in the zone ω_T = 0 and what is left across
                    // their heading stays (1.7 mm in unicycle_park on the ideal plant); a
                    // smaller ε made them unstable on the physics plant (1e-5 and 1e-6 tried)
                    TERMINAL_DISTANCE,
                );
                (a, b_, cc, d, g)
            }
        };
        close(
            own,
            theta_hat,
            self.gains.k_d,
            b,
            [u_d, u_d_dot, w_d, w_d_dot],
            grad,
        )
    }
}

/// (42)-(44) on `(u_d, u̇_d, ω_d, ω̇_d)`, as for the paper's unicycle laws.
#[inline]
fn close(
    own: &OwnView,
    theta_hat: &Theta,
    k_d: f64,
    b: f64,
    [u_d, u_d_dot, w_d, w_d_dot]: [f64; 4],
    grad: Vector2<f64>,
) -> Command {
    let w = own.turn_rate;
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
        force: y * theta_hat - k_d * s, // (44)
        regressor: y,
        s,
        nu_d,
        grad,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The closed loop `ṗ = u_d h`, `ψ̇ = ω_d` with `w = p_g − p`: `V` never rises and the pose
    /// is reached, from behind, beside and facing away (Euler at 1 ms for 40 s).
    #[test]
    fn the_kinematic_loop_reaches_the_pose_and_v_falls() {
        let g = AicardiGains::default();
        for start in [
            [-1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [1.0, 0.0, 0.0],
            [-0.5, -0.5, std::f64::consts::PI],
            [0.0, 0.3, 1.0],
        ] {
            let (mut p, mut psi) = (Vector2::new(start[0], start[1]), start[2]);
            let v = |p: Vector2<f64>, psi: f64| {
                let w = -p;
                let phi = w.y.atan2(w.x);
                let (a, t) = (wrap(phi - psi), wrap(phi));
                0.5 * (w.norm_squared() + a * a + g.h * t * t)
            };
            let mut v_prev = v(p, psi);
            let dt = 1e-3;
            for _ in 0..40_000 {
                let h = Vector2::new(psi.cos(), psi.sin());
                let (u, _, om, _) = aicardi(
                    &g,
                    -p,
                    -h,
                    Vector2::zeros(),
                    psi,
                    Some(0.0),
                    TERMINAL_DISTANCE,
                );
                p += dt * u * h;
                psi += dt * om;
                let v_now = v(p, psi);
                // V̇ ≤ 0 up to the Euler step's error, while Aicardi et al.'s law acts alone
                // (below ε the angles of a vanishing w are not the error any more)
                if p.norm() > 100.0 * TERMINAL_DISTANCE {
                    assert!(v_now <= v_prev + 1e-9, "{start:?}: V {v_prev} -> {v_now}");
                }
                v_prev = v_now;
            }
            // within 10 µm (a hundredth of the 1 mm target): the residual across the heading
            // left at e ≈ ε decays as (e/ε)² only
            assert!(p.norm() < 1e-5, "{start:?}: p = {:e}", p.norm());
            // within 0.1 mrad (a tenth of the target): with the goal beside it at e, the blend
            // rests where β ω_A balances (1 − β) ω_T, |ψ_g − ψ| ≈ (e/ε)² π/2 (from behind: 6 µrad)
            assert!(wrap(psi).abs() < 1e-4, "{start:?}: ψ = {psi}");
        }
    }

    /// `u̇_d`, `ω̇_d` agree with central differences along the kinematic closed loop
    /// `ṗ = u_d h`, `ψ̇ = ω_d`, with a goal that moves with the robot (`ẇ = A u_d + b`).
    #[test]
    fn the_rates_match_finite_differences() {
        let plain = AicardiGains::default();
        let lateral = AicardiGains {
            lateral: Some(TERMINAL_LATERAL),
            ..plain
        };
        let a = Vector2::new(-1.2, 0.3);
        let b = Vector2::new(0.05, -0.02);
        let goal = Vector2::new(1.0, 0.5);
        for (p0, psi0, goal_heading, gains) in [
            (Vector2::new(0.2, -0.4), 0.5, Some(0.3), plain),
            (Vector2::new(0.2, -0.4), 0.5, Some(0.3), lateral),
            (Vector2::new(1.3, 0.9), 2.9, Some(-1.0), plain),
            (Vector2::new(1.3, 0.9), 2.9, Some(-1.0), lateral),
            (Vector2::new(0.7, 0.1), -0.4, None, plain),
            (Vector2::new(0.7, 0.1), -0.4, None, lateral),
            // in the terminal zone, beside and ahead of the goal (the blend's rates)
            (goal - Vector2::new(0.0, 2e-4), 0.1, Some(0.3), plain),
            (goal - Vector2::new(0.0, 2e-4), 0.1, Some(0.3), lateral),
            (goal - Vector2::new(3e-5, 1e-5), 1.2, Some(-0.2), plain),
            (goal - Vector2::new(3e-5, 1e-5), 1.2, Some(-0.2), lateral),
            (goal - Vector2::new(1e-4, 4e-4), 0.4, None, plain),
            (goal - Vector2::new(1e-4, 4e-4), 0.4, None, lateral),
        ] {
            // w drifts with the robot's own motion and with time: w(t) = goal − p + A-part
            let eval = |p: Vector2<f64>, psi: f64, t: f64| {
                let h = Vector2::new(psi.cos(), psi.sin());
                let w = goal - p + 0.2 * (p - p0) + t * b;
                let per_speed = -h + 0.2 * h;
                let _ = a;
                aicardi(
                    &gains,
                    w,
                    per_speed,
                    b,
                    psi,
                    goal_heading,
                    TERMINAL_DISTANCE,
                )
            };
            let m = eval(p0, psi0, 0.0);
            let h0 = Vector2::new(psi0.cos(), psi0.sin());
            let dt = 1e-6;
            let at = |t: f64| eval(p0 + t * m.0 * h0, psi0 + t * m.2, t);
            let (lo, hi) = (at(-dt), at(dt));
            let scale = 1.0 + m.1.abs() + m.3.abs();
            assert!(
                ((hi.0 - lo.0) / (2.0 * dt) - m.1).abs() < 1e-5 * scale,
                "u̇ {m:?}"
            );
            assert!(
                ((hi.2 - lo.2) / (2.0 * dt) - m.3).abs() < 1e-5 * scale,
                "ω̇ {m:?}"
            );
        }
    }

    #[test]
    fn f_is_continuous_at_the_series_switch() {
        for a in [1e-4, -1e-4] {
            let (f1, s1) = f_and_slope(a * (1.0 - 1e-9));
            let (f2, s2) = f_and_slope(a * (1.0 + 1e-9));
            assert!((f1 - f2).abs() < 1e-12 && (s1 - s2).abs() < 1e-8);
        }
    }
}
