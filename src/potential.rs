//! Artificial potentials of the paper: the pair potential `J_ij` between neighbours and the
//! tracking potential `J_ri` that ties a leader to its virtual leader.
//!
//! Every potential is a pure function of the relative position `z` (m) and gives its value,
//! gradient and Hessian. The total potential of robot `i` sees each undirected edge twice
//! (spec erratum 5), so `∇_{p_i} J = 2 Σ_j ∇J_ij(p_i − p_j) + ∇J_ri`; that sum lives in
//! [`crate::control`], not here.
//!
//! | code name     | paper symbol | unit / meaning                                       |
//! |---------------|--------------|------------------------------------------------------|
//! | `attraction`  | `a_ij`       | 1/s², quadratic attraction of the paper potential    |
//! | `repulsion`   | `b_ij`       | 1/s², height of the Gaussian repulsion               |
//! | `width`       | `c_ij`       | m², `d_ij² / ln(b/a)`, so that the minimum is at `d` |
//! | `spacing`     | `d_ij`       | m, desired distance of the pair                      |
//! | `gain`        | —            | strength of the Definition-1 barrier potential       |

use nalgebra::{Matrix2, Vector2};

/// Value, gradient and Hessian of a potential at one relative position.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PotentialEval {
    /// `J(z)`.
    pub value: f64,
    /// `∇J(z)`.
    pub gradient: Vector2<f64>,
    /// `∂²J/∂z²`.
    pub hessian: Matrix2<f64>,
}

/// A pair potential `J_ij(z)`, `z = p_i − p_j`, with its own spacing `d_ij`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PairPotential {
    /// The paper's example potential (Section 5, spec erratum 6):
    /// `J = (a/2)|z|² + (b c/2) exp(−|z|²/c)`, `c = d²/ln(b/a)`. Finite (`bc/2`) at `z = 0`:
    /// it repels softly and does **not** satisfy Definition 1.
    PaperSoft {
        /// `a`, 1/s².
        attraction: f64,
        /// `b`, 1/s²; must exceed `a`.
        repulsion: f64,
        /// `c = d²/ln(b/a)`, m².
        width: f64,
        /// `1/c`, kept so that evaluating the potential divides by nothing.
        inv_width: f64,
    },
    /// A potential that satisfies Definition 1: `J = (k/2)(x − 1 − ln x)`, `x = |z|²/d²`.
    /// Non-negative, unbounded as `|z| → 0` and `|z| → ∞`, unique minimum `0` at `|z| = d`.
    Barrier {
        /// `k`, the strength (m²/s² per unit of `x − 1 − ln x`).
        gain: f64,
        /// `d`, m.
        spacing: f64,
    },
}

impl PairPotential {
    /// The paper's potential for spacing `d`: `c = d²/ln(b/a)` (Section 5).
    pub fn paper(attraction: f64, repulsion: f64, spacing: f64) -> Self {
        let width = spacing * spacing / (repulsion / attraction).ln();
        Self::PaperSoft {
            attraction,
            repulsion,
            width,
            inv_width: 1.0 / width,
        }
    }

    /// Value of the potential at `z`.
    pub fn value(&self, z: Vector2<f64>) -> f64 {
        let r2 = z.norm_squared();
        match *self {
            Self::PaperSoft {
                attraction,
                repulsion,
                width,
                ..
            } => 0.5 * attraction * r2 + 0.5 * repulsion * width * (-r2 / width).exp(),
            Self::Barrier { gain, spacing } => {
                let x = r2 / (spacing * spacing);
                0.5 * gain * (x - 1.0 - x.ln())
            }
        }
    }

    /// Gradient only.
    pub fn gradient(&self, z: Vector2<f64>) -> Vector2<f64> {
        self.radial(z).0 * z
    }

    /// Both potentials are radial, `∇J = k z` and `∂²J/∂z² = k I + q z zᵀ`: returns `(k, q)`
    /// at `z`, the gradient and Hessian without forming them (what the controllers'
    /// per-neighbour loop needs, in a few multiplications).
    #[inline]
    pub fn radial(&self, z: Vector2<f64>) -> (f64, f64) {
        let r2 = z.norm_squared();
        match *self {
            Self::PaperSoft {
                attraction,
                repulsion,
                inv_width,
                ..
            } => {
                // erratum 6: ∇J = (a − b e^{−|z|²/c}) z
                let be = repulsion * (-r2 * inv_width).exp();
                (attraction - be, 2.0 * be * inv_width)
            }
            Self::Barrier { gain, spacing } => {
                // J = (k/2)(x − 1 − ln x), x = |z|²/d²: ∇J = (k/d²)(1 − 1/x) z
                let d2 = spacing * spacing;
                (gain / d2 * (1.0 - d2 / r2), 2.0 * gain / (r2 * r2))
            }
        }
    }

    /// Value, gradient and Hessian at `z`.
    pub fn eval(&self, z: Vector2<f64>) -> PotentialEval {
        let (k, q) = self.radial(z);
        PotentialEval {
            value: self.value(z),
            gradient: k * z,
            hessian: Matrix2::identity() * k + z * z.transpose() * q,
        }
    }

    /// The distance at which the potential has its minimum (`d_ij`).
    pub fn spacing(&self) -> f64 {
        match *self {
            Self::PaperSoft {
                attraction,
                repulsion,
                width,
                ..
            } => (width * (repulsion / attraction).ln()).sqrt(),
            Self::Barrier { spacing, .. } => spacing,
        }
    }
}

/// The tracking potential `J_ri = |p_i − p_ri|²` (spec erratum 9: no ½).
pub fn tracking(e: Vector2<f64>) -> PotentialEval {
    PotentialEval {
        value: e.norm_squared(),
        gradient: 2.0 * e,
        hessian: Matrix2::identity() * 2.0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Central differences with step h have error O(h²·J''') ≈ 1e-10 relative for h = 1e-5 on
    /// these smooth functions; 1e-6 relative (plus an absolute floor) leaves room for rounding.
    const FD_STEP: f64 = 1e-5;
    const FD_REL_TOL: f64 = 1e-6;

    fn fd_check(p: &PairPotential, z: Vector2<f64>) {
        let ev = p.eval(z);
        let scale_g = 1.0 + ev.gradient.norm();
        let scale_h = 1.0 + ev.hessian.norm();
        for k in 0..2 {
            let mut dz = Vector2::zeros();
            dz[k] = FD_STEP;
            let g_fd = (p.value(z + dz) - p.value(z - dz)) / (2.0 * FD_STEP);
            assert!(
                (g_fd - ev.gradient[k]).abs() < FD_REL_TOL * scale_g * (1.0 + ev.value.abs()),
                "gradient[{k}] {} vs fd {g_fd} at {z:?} for {p:?}",
                ev.gradient[k]
            );
            let h_fd = (p.gradient(z + dz) - p.gradient(z - dz)) / (2.0 * FD_STEP);
            for r in 0..2 {
                assert!(
                    (h_fd[r] - ev.hessian[(r, k)]).abs() < FD_REL_TOL * scale_h * scale_g,
                    "hessian[{r},{k}] {} vs fd {} at {z:?} for {p:?}",
                    ev.hessian[(r, k)],
                    h_fd[r]
                );
            }
        }
        assert!((ev.gradient - p.gradient(z)).norm() <= 1e-12 * scale_g);
        assert!((ev.hessian - ev.hessian.transpose()).norm() <= 1e-12 * scale_h);
    }

    proptest! {
        #[test]
        fn paper_potential_matches_finite_differences(
            x in -2.0f64..2.0, y in -2.0f64..2.0, d in 0.1f64..1.5, a in 0.001f64..1.0, ratio in 2.0f64..2000.0,
        ) {
            prop_assume!(x.hypot(y) > 1e-3);
            fd_check(&PairPotential::paper(a, a * ratio, d), Vector2::new(x, y));
        }

        #[test]
        fn barrier_potential_matches_finite_differences(
            x in -2.0f64..2.0, y in -2.0f64..2.0, d in 0.1f64..1.5, k in 0.01f64..10.0,
        ) {
            prop_assume!(x.hypot(y) > 0.05);
            fd_check(&PairPotential::Barrier { gain: k, spacing: d }, Vector2::new(x, y));
        }

        #[test]
        fn tracking_potential_matches_finite_differences(x in -5.0f64..5.0, y in -5.0f64..5.0) {
            let z = Vector2::new(x, y);
            let ev = tracking(z);
            for k in 0..2 {
                let mut dz = Vector2::zeros();
                dz[k] = FD_STEP;
                let g_fd = (tracking(z + dz).value - tracking(z - dz).value) / (2.0 * FD_STEP);
                prop_assert!((g_fd - ev.gradient[k]).abs() < 1e-8 * (1.0 + z.norm()));
            }
        }

        #[test]
        fn both_potentials_have_their_minimum_at_the_spacing(d in 0.1f64..2.0, dir in 0.0f64..std::f64::consts::TAU) {
            let u = Vector2::new(dir.cos(), dir.sin());
            for p in [PairPotential::paper(0.01, 10.0, d), PairPotential::Barrier { gain: 1.0, spacing: d }] {
                prop_assert!(p.gradient(d * u).norm() < 1e-9, "{p:?}");
                prop_assert!((p.spacing() - d).abs() < 1e-12);
                // strictly larger a little inside and a little outside
                prop_assert!(p.value(0.9 * d * u) > p.value(d * u));
                prop_assert!(p.value(1.1 * d * u) > p.value(d * u));
            }
        }
    }

    #[test]
    fn paper_potential_is_bounded_at_zero_but_barrier_is_not() {
        let paper = PairPotential::paper(0.01, 10.0, 0.3);
        let PairPotential::PaperSoft {
            repulsion, width, ..
        } = paper
        else {
            unreachable!()
        };
        let at_zero = paper.value(Vector2::new(1e-9, 0.0));
        assert!((at_zero - 0.5 * repulsion * width).abs() < 1e-12);
        let barrier = PairPotential::Barrier {
            gain: 1.0,
            spacing: 0.3,
        };
        assert!(barrier.value(Vector2::new(1e-6, 0.0)) > 10.0);
        assert!(barrier.value(Vector2::new(1e6, 0.0)) > 1e6);
    }
}
