//! The closed loop's state, owned by whichever plant advances it: every robot's `(p, ψ, ν)`,
//! every estimate `θ̂` and the laws' continuous state.

use crate::adaptation::Theta;
use crate::plant::RobotState;

/// Everything the closed-loop ODE integrates.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LoopState {
    /// Physical state of each robot.
    pub robots: Vec<RobotState>,
    /// `θ̂` of each robot.
    pub theta_hat: Vec<Theta>,
    /// The laws' continuous state (every robot's after the previous one's; empty for the
    /// paper's laws), integrated with the robots.
    pub law_state: Vec<f64>,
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
            law_state: vec![0.0; other.law_state.len()],
        }
    }

    /// Length of the flat form: 5 numbers per robot, then 3 per estimate, then the law state.
    pub fn flat_len(&self) -> usize {
        ROBOT_COMPONENTS * self.robots.len()
            + THETA_COMPONENTS * self.theta_hat.len()
            + self.law_state.len()
    }

    /// Writes the flat form into `out` (length [`Self::flat_len`]): every robot's
    /// `(x, y, ψ, ν_0, ν_1)`, then every `θ̂`, then the law state.
    pub fn write_flat(&self, out: &mut [f64]) {
        let (rest, ls) = out.split_at_mut(out.len() - self.law_state.len());
        ls.copy_from_slice(&self.law_state);
        let (rs, ts) = rest.split_at_mut(ROBOT_COMPONENTS * self.robots.len());
        for (o, r) in rs.chunks_exact_mut(ROBOT_COMPONENTS).zip(&self.robots) {
            o.copy_from_slice(&[r.position.x, r.position.y, r.heading, r.nu.x, r.nu.y]);
        }
        for (o, t) in ts.chunks_exact_mut(THETA_COMPONENTS).zip(&self.theta_hat) {
            o.copy_from_slice(t.as_slice());
        }
    }

    /// Reads the flat form of [`Self::write_flat`] (the shape stays).
    pub fn read_flat(&mut self, y: &[f64]) {
        let (rest, ls) = y.split_at(y.len() - self.law_state.len());
        self.law_state.copy_from_slice(ls);
        let (rs, ts) = rest.split_at(ROBOT_COMPONENTS * self.robots.len());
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
    pub(crate) fn set_axpy(&mut self, base: &Self, h: f64, rate: &Self) {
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
        if !self.law_state.is_empty() {
            for ((o, b), r) in (self.law_state.iter_mut())
                .zip(&base.law_state)
                .zip(&rate.law_state)
            {
                *o = b + h * r;
            }
        }
    }
}
