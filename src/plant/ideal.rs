//! The ideal plant: the paper's closed loop integrated as one ODE with fixed-step RK4.
//!
//! The state is every robot's `(p, ψ, ν)` together with every estimate `θ̂` (estimates are
//! controller state, integrated with the plant). The right-hand side — sense, control, adapt,
//! model — is supplied by the simulator and evaluated at each of RK4's four stages, so the
//! controller sees the continuous loop, not a held command.

use crate::adaptation::Theta;
use crate::plant::RobotState;

/// Everything the closed-loop ODE integrates.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LoopState {
    /// Physical state of each robot.
    pub robots: Vec<RobotState>,
    /// `θ̂` of each robot.
    pub theta_hat: Vec<Theta>,
}

/// `f64`s per robot in [`LoopState::write_flat`]'s layout: `x, y, ψ, ν_0, ν_1`.
pub const ROBOT_COMPONENTS: usize = 5;
/// `f64`s per estimate: `θ̂_0, θ̂_1, θ̂_2`.
pub const THETA_COMPONENTS: usize = 3;

impl LoopState {
    /// Buffers shaped like `other`, all zero.
    pub fn zeros_like(other: &Self) -> Self {
        Self {
            robots: vec![RobotState::default(); other.robots.len()],
            theta_hat: vec![Theta::zeros(); other.theta_hat.len()],
        }
    }

    /// Length of the flat form: 5 numbers per robot, then 3 per estimate.
    pub fn flat_len(&self) -> usize {
        ROBOT_COMPONENTS * self.robots.len() + THETA_COMPONENTS * self.theta_hat.len()
    }

    /// Writes the flat form into `out` (length [`Self::flat_len`]): every robot's
    /// `(x, y, ψ, ν_0, ν_1)`, then every `θ̂`.
    pub fn write_flat(&self, out: &mut [f64]) {
        let (rs, ts) = out.split_at_mut(ROBOT_COMPONENTS * self.robots.len());
        for (o, r) in rs.chunks_exact_mut(ROBOT_COMPONENTS).zip(&self.robots) {
            o.copy_from_slice(&[r.position.x, r.position.y, r.heading, r.nu.x, r.nu.y]);
        }
        for (o, t) in ts.chunks_exact_mut(THETA_COMPONENTS).zip(&self.theta_hat) {
            o.copy_from_slice(t.as_slice());
        }
    }

    /// Reads the flat form of [`Self::write_flat`] (the shape stays).
    pub fn read_flat(&mut self, y: &[f64]) {
        let (rs, ts) = y.split_at(ROBOT_COMPONENTS * self.robots.len());
        for (r, v) in self
            .robots
            .iter_mut()
            .zip(rs.chunks_exact(ROBOT_COMPONENTS))
        {
            r.position.x = v[0];
            r.position.y = v[1];
            r.heading = v[2];
            r.nu.x = v[3];
            r.nu.y = v[4];
        }
        for (t, v) in self
            .theta_hat
            .iter_mut()
            .zip(ts.chunks_exact(THETA_COMPONENTS))
        {
            t.copy_from_slice(v);
        }
    }

    /// `self = base + h · rate`.
    fn set_axpy(&mut self, base: &Self, h: f64, rate: &Self) {
        for ((o, b), r) in self.robots.iter_mut().zip(&base.robots).zip(&rate.robots) {
            o.position = b.position + h * r.position;
            o.heading = b.heading + h * r.heading;
            o.nu = b.nu + h * r.nu;
        }
        for ((o, b), r) in self
            .theta_hat
            .iter_mut()
            .zip(&base.theta_hat)
            .zip(&rate.theta_hat)
        {
            *o = b + h * r;
        }
    }
}

/// Fixed-step classical Runge–Kutta with its stage buffers allocated once.
#[derive(Debug, Clone, Default)]
pub struct Rk4 {
    k: [LoopState; 4],
    stage: LoopState,
}

impl Rk4 {
    /// Buffers shaped like `state`.
    pub fn new(state: &LoopState) -> Self {
        Self {
            k: std::array::from_fn(|_| LoopState::zeros_like(state)),
            stage: LoopState::zeros_like(state),
        }
    }

    /// Advances `state` from `t` to `t + dt`; `rhs(t, x, ẋ)` writes the closed-loop rate.
    pub fn step<F>(&mut self, t: f64, dt: f64, state: &mut LoopState, mut rhs: F)
    where
        F: FnMut(f64, &LoopState, &mut LoopState),
    {
        let [k1, k2, k3, k4] = &mut self.k;
        rhs(t, state, k1);
        self.stage.set_axpy(state, 0.5 * dt, k1);
        rhs(t + 0.5 * dt, &self.stage, k2);
        self.stage.set_axpy(state, 0.5 * dt, k2);
        rhs(t + 0.5 * dt, &self.stage, k3);
        self.stage.set_axpy(state, dt, k3);
        rhs(t + dt, &self.stage, k4);
        let w = dt / 6.0;
        for (i, x) in state.robots.iter_mut().enumerate() {
            let (a, b, c, d) = (&k1.robots[i], &k2.robots[i], &k3.robots[i], &k4.robots[i]);
            x.position += w * (a.position + 2.0 * b.position + 2.0 * c.position + d.position);
            x.heading += w * (a.heading + 2.0 * b.heading + 2.0 * c.heading + d.heading);
            x.nu += w * (a.nu + 2.0 * b.nu + 2.0 * c.nu + d.nu);
        }
        for (i, x) in state.theta_hat.iter_mut().enumerate() {
            *x += w
                * (k1.theta_hat[i]
                    + 2.0 * k2.theta_hat[i]
                    + 2.0 * k3.theta_hat[i]
                    + k4.theta_hat[i]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector2;

    /// On ẋ = v, v̇ = −x (a harmonic oscillator in `position.x`/`nu.x`), RK4's global error
    /// falls by 2⁴ when the step halves.
    #[test]
    fn rk4_is_fourth_order_on_an_oscillator() {
        let run = |dt: f64| {
            let mut s = LoopState {
                robots: vec![RobotState {
                    position: Vector2::new(1.0, 0.0),
                    heading: 0.0,
                    nu: Vector2::zeros(),
                }],
                theta_hat: vec![Theta::zeros()],
            };
            let mut rk = Rk4::new(&s);
            let n = (10.0 / dt).round() as usize;
            for k in 0..n {
                rk.step(k as f64 * dt, dt, &mut s, |_, x, d| {
                    d.robots[0].position = x.robots[0].nu;
                    d.robots[0].nu = -x.robots[0].position;
                    d.robots[0].heading = 0.0;
                    d.theta_hat[0] = Theta::zeros();
                });
            }
            (s.robots[0].position.x - 10f64.cos()).abs()
        };
        let ratio = run(0.1) / run(0.05);
        assert!((14.0..18.0).contains(&ratio), "{ratio}");
    }
}
