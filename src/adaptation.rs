//! The B-MRAC adaptive law shared by every controller: (15) with the projection (16).
//!
//! `θ̂̇ = −σ θ̂ − Γ Yᵀ s`, with `σ = σ_eq = −θ̂ᵀ Γ Yᵀ s / |θ̂|²` when `|θ̂| ≥ M_θ` and
//! `σ_eq ≥ 0`, else `σ = 0` (spec errata 1–2). With `σ = σ_eq`, `θ̂ᵀ θ̂̇ = 0`: the estimate
//! slides along the sphere `|θ̂| = M_θ` and never leaves the ball.
//!
//! Estimates have three slots for every robot (`θ = (m11, m12, c)` for unicycles, `(m, 0, 0)` for
//! point masses): a regressor column that is identically zero keeps its slot at zero exactly.
//!
//! | code name   | symbol | unit                 |
//! |-------------|--------|----------------------|
//! | `theta_hat` | `θ̂`    | kg, kg, kg (see model) |
//! | `gamma`     | `Γ`    | diagonal, per slot   |
//! | `bound`     | `M_θ`  | norm of `θ̂`          |

use nalgebra::{Matrix2x3, Vector2, Vector3};

/// Parameter estimate `θ̂` (three slots).
pub type Theta = Vector3<f64>;

/// Regressor `Y` (2 × 3).
pub type Regressor = Matrix2x3<f64>;

/// The convex set the estimate is kept in.
///
/// ```
/// use flotilla::adaptation::{AdaptiveLaw, ParameterSet, Regressor, Theta};
/// use nalgebra::{Vector2, Vector3};
/// let law = AdaptiveLaw {
///     set: ParameterSet::Box { min: Theta::new(10.0, -5.0, 0.0), max: Theta::new(60.0, 5.0, 30.0) },
///     ..AdaptiveLaw::paper(Vector3::repeat(20.0), 50.0)
/// };
/// // at the lower face of m11, a rate that would push it out is stopped in that slot
/// let at_face = Theta::new(10.0, 0.0, 8.0);
/// let rate = law.rate(&at_face, &Regressor::identity(), &Vector2::new(1.0, 0.0));
/// assert_eq!(rate[0], 0.0);
/// // a discrete step out of the box is clamped back onto it
/// let mut out = Theta::new(9.0, 6.0, 8.0);
/// assert!(law.project(&mut out));
/// assert_eq!(out, Theta::new(10.0, 5.0, 8.0));
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum ParameterSet {
    /// The paper's ball `|θ̂| ≤ M_θ` ([`AdaptiveLaw::bound`]), by (16).
    #[default]
    Ball,
    /// A box of physically consistent parameters, `min ≤ θ̂ ≤ max` slot by slot (a positive
    /// mass, `m₁₁ > |m₁₂|` for a positive yaw inertia): the parameter projection of Ioannou
    /// and Sun, *Robust Adaptive Control* (1996), §4.4.2, on a box. A rate that would push a
    /// slot out through its face is set to 0 in that slot; since `Γ` is diagonal this is the
    /// projection in `Γ⁻¹`'s metric, so the Lyapunov argument of (15)-(16) holds with `θ*` in
    /// the box. The ball is not applied on top (the box is bounded).
    Box {
        /// Lower bound of each slot.
        min: Theta,
        /// Upper bound of each slot.
        max: Theta,
    },
}

/// Gains of the adaptive law (15)-(16).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdaptiveLaw {
    /// Diagonal of `Γ`.
    pub gamma: Vector3<f64>,
    /// `M_θ`, the bound on `|θ̂|` (must exceed `|θ*|`).
    pub bound: f64,
    /// `false` freezes `θ̂` at its initial value (for "adaptation off" comparisons).
    pub enabled: bool,
    /// The set `θ̂` is kept in: the paper's ball (the default), or a box.
    pub set: ParameterSet,
    /// `δ`, m/s: a dead zone on the tracking error, `θ̂̇ = 0` while `|s| ≤ δ` (0: none). The
    /// robust modification of Ioannou and Sun (1996), §8.5.4 (also Slotine and Li, *Applied
    /// Nonlinear Control*, 1991, §8.7): near a rest pose there is no excitation, and what `s`
    /// carries there (a contact, the constraint's projection) is not a parameter error.
    pub dead_zone: f64,
}

impl AdaptiveLaw {
    /// The paper's law: gains `gamma`, ball `|θ̂| ≤ bound`, no dead zone.
    pub fn paper(gamma: Vector3<f64>, bound: f64) -> Self {
        Self {
            gamma,
            bound,
            enabled: true,
            set: ParameterSet::Ball,
            dead_zone: 0.0,
        }
    }

    /// `θ̂̇` from (15)-(16) (or the box's projection, and the dead zone, where set).
    pub fn rate(&self, theta_hat: &Theta, y: &Regressor, s: &Vector2<f64>) -> Theta {
        if !self.enabled || (self.dead_zone > 0.0 && s.norm() <= self.dead_zone) {
            return Theta::zeros();
        }
        let g_yt_s = self.gamma.component_mul(&(y.transpose() * s)); // Γ Yᵀ s
        if let ParameterSet::Box { min, max } = &self.set {
            let mut r = -g_yt_s;
            for k in 0..3 {
                if (theta_hat[k] >= max[k] && r[k] > 0.0) || (theta_hat[k] <= min[k] && r[k] < 0.0)
                {
                    r[k] = 0.0;
                }
            }
            return r;
        }
        let norm2 = theta_hat.norm_squared();
        let mut sigma = 0.0;
        if norm2 >= self.bound * self.bound && norm2 > 0.0 {
            let sigma_eq = -theta_hat.dot(&g_yt_s) / norm2;
            if sigma_eq >= 0.0 {
                sigma = sigma_eq; // (16): projection keeps |θ̂| ≤ M_θ
            }
        }
        -sigma * theta_hat - g_yt_s
    }
}

impl AdaptiveLaw {
    /// Brings `theta_hat` back into [`Self::set`] after a discrete step left it: radially onto
    /// the ball ([`keep_in_ball`]), or slot by slot onto the box. Inside, nothing moves, to the
    /// bit. Returns whether it moved.
    pub fn project(&self, theta_hat: &mut Theta) -> bool {
        match &self.set {
            ParameterSet::Ball => keep_in_ball(theta_hat, self.bound),
            ParameterSet::Box { min, max } => {
                let before = *theta_hat;
                for k in 0..3 {
                    // NaN stays NaN, for the run's check to stop on it
                    if theta_hat[k] < min[k] {
                        theta_hat[k] = min[k];
                    } else if theta_hat[k] > max[k] {
                        theta_hat[k] = max[k];
                    }
                }
                *theta_hat != before
            }
        }
    }
}

/// Moves `theta_hat` radially onto the ball `|θ̂| ≤ bound` if a discrete update left it: the
/// discrete-time counterpart of (16), which only holds the bound in continuous time. Inside
/// the ball `theta_hat` is left exactly as it is. Returns whether it moved.
pub fn keep_in_ball(theta_hat: &mut Theta, bound: f64) -> bool {
    let norm = theta_hat.norm();
    if norm > bound && norm.is_finite() {
        let before = *theta_hat;
        *theta_hat *= bound / norm;
        return *theta_hat != before;
    }
    if norm == f64::INFINITY && theta_hat.iter().all(|x| x.is_finite()) {
        // finite numbers whose squares overflow (|θ̂| ≈ 1e200): scaled first, so that the
        // bound holds here too (a non-finite θ̂ is left to stop the run)
        let big = theta_hat.amax();
        *theta_hat /= big;
        *theta_hat *= bound / theta_hat.norm();
        return true;
    }
    false
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Issue 34, item 4: an estimate whose norm overflows (every number finite) is projected
    /// as any other; the projection was skipped and |θ̂| reached 1.4e202 against a bound of 50.
    #[test]
    fn an_estimate_whose_norm_overflows_is_brought_back_onto_the_ball() {
        for big in [
            Theta::new(1e200, -3e200, 0.0),
            Theta::new(f64::MAX, f64::MAX, f64::MAX),
        ] {
            let mut t = big;
            assert_eq!(t.norm(), f64::INFINITY);
            assert!(keep_in_ball(&mut t, 50.0));
            assert!((t.norm() - 50.0).abs() < 1e-12, "{t}");
            // along the same direction
            assert!((t.normalize() - big.unscale(big.amax()).normalize()).norm() < 1e-15);
        }
        let mut nan = Theta::new(f64::NAN, 1.0, 0.0);
        assert!(!keep_in_ball(&mut nan, 50.0));
    }

    #[test]
    fn a_step_out_of_the_ball_ends_on_it_and_inside_nothing_moves() {
        let mut t = Theta::new(30.0, 40.0, 0.0);
        assert!(keep_in_ball(&mut t, 25.0));
        assert!((t.norm() - 25.0).abs() < 1e-12);
        assert!((t.x / t.y - 0.75).abs() < 1e-12, "radially");
        let inside = Theta::new(1.0, 2.0, 3.0);
        let mut u = inside;
        assert!(!keep_in_ball(&mut u, 50.0));
        assert_eq!(u.map(f64::to_bits), inside.map(f64::to_bits));
    }
    use proptest::prelude::*;

    proptest! {
        /// On or outside the bound the law never increases |θ̂|; inside it is the plain gradient law.
        #[test]
        fn projection_never_pushes_outward(
            th in prop::array::uniform3(-60.0f64..60.0),
            y in prop::array::uniform6(-5.0f64..5.0),
            s in prop::array::uniform2(-5.0f64..5.0),
        ) {
            let law = AdaptiveLaw::paper(Vector3::new(20.0, 5.0, 1.0), 50.0);
            let th = Theta::from(th);
            let y = Regressor::from_row_slice(&y);
            let s = Vector2::from(s);
            let rate = law.rate(&th, &y, &s);
            let plain = -law.gamma.component_mul(&(y.transpose() * s));
            if th.norm() >= 50.0 {
                prop_assert!(th.dot(&rate) <= 1e-9 * (1.0 + th.norm() * rate.norm()));
            } else {
                prop_assert_eq!(rate, plain);
            }
        }
    }

    #[test]
    fn estimate_stays_in_the_ball_under_a_constant_push() {
        let law = AdaptiveLaw::paper(Vector3::new(20.0, 20.0, 20.0), 50.0);
        let y = Regressor::new(1.0, 0.5, 0.0, 0.0, 1.0, 0.2);
        let s = Vector2::new(-1.0, -1.0); // drives θ̂ outward along +Yᵀ
        let mut th = Theta::new(10.0, 0.0, 0.0);
        let dt = 1e-4;
        let mut max_norm: f64 = 0.0;
        for _ in 0..200_000 {
            th += dt * law.rate(&th, &y, &s);
            max_norm = max_norm.max(th.norm());
        }
        // Euler overshoots the sphere by at most one step's radial growth: dt·|ΓYᵀs| ≈ 6e-3
        assert!(max_norm <= 50.0 + 1e-2, "{max_norm}");
        assert!(
            max_norm > 49.9,
            "the push should reach the bound: {max_norm}"
        );
    }

    #[test]
    fn disabled_law_freezes_the_estimate() {
        let law = AdaptiveLaw {
            enabled: false,
            ..AdaptiveLaw::paper(Vector3::repeat(20.0), 50.0)
        };
        let r = law.rate(
            &Theta::new(1.0, 2.0, 3.0),
            &Regressor::repeat(1.0),
            &Vector2::new(1.0, 1.0),
        );
        assert_eq!(r, Theta::zeros());
    }

    /// Issue 35: the box keeps every slot inside at every step (a rate pushing out through a
    /// face is stopped there, a discrete step out is clamped back), and the dead zone stops
    /// adaptation while |s| ≤ δ.
    #[test]
    fn the_box_holds_every_slot_and_the_dead_zone_stops_adaptation() {
        let min = Theta::new(5.0, -5.0, 0.0);
        let max = Theta::new(60.0, 5.0, 30.0);
        let law = AdaptiveLaw {
            set: ParameterSet::Box { min, max },
            ..AdaptiveLaw::paper(Vector3::repeat(20.0), 50.0)
        };
        let y = Regressor::new(1.0, 0.5, -2.0, 0.3, 1.0, 0.7);
        // at the lower face of slot 0, a rate outward is stopped, the others flow
        let at_face = Theta::new(5.0, 0.0, 10.0);
        let s = Vector2::new(3.0, 1.0);
        let free = AdaptiveLaw::paper(Vector3::repeat(20.0), 50.0).rate(&at_face, &y, &s);
        let r = law.rate(&at_face, &y, &s);
        assert!(free[0] < 0.0, "{free}");
        assert_eq!(r[0], 0.0);
        assert_eq!((r[1], r[2]), (free[1], free[2]));
        // Euler steps of any size never leave the box, once projected
        let mut th = Theta::new(22.0, 0.9, 8.0);
        for k in 0..2000 {
            let s = Vector2::new(
                (k as f64 * 0.37).sin() * 40.0,
                (k as f64 * 0.11).cos() * 40.0,
            );
            th += 0.05 * law.rate(&th, &y, &s);
            law.project(&mut th);
            for j in 0..3 {
                assert!(min[j] <= th[j] && th[j] <= max[j], "step {k}: {th}");
            }
        }
        // inside, projection leaves θ̂ to the bit
        let mut inside = Theta::new(22.0, 0.9, 8.0);
        assert!(!law.project(&mut inside));
        assert_eq!(inside, Theta::new(22.0, 0.9, 8.0));
        // the dead zone
        let dz = AdaptiveLaw {
            dead_zone: 0.01,
            ..law
        };
        assert_eq!(
            dz.rate(&inside, &y, &Vector2::new(0.006, 0.008)),
            Theta::zeros()
        );
        assert_ne!(
            dz.rate(&inside, &y, &Vector2::new(0.006, 0.0081)),
            Theta::zeros()
        );
    }
}
