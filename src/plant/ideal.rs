//! The ideal plant: the paper's closed loop integrated as one ODE, with fixed-step RK4 or an
//! error-controlled pair of [`crate::plant::ode`].
//!
//! The state is every robot's `(p, ψ, ν)` together with every estimate `θ̂` (estimates are
//! controller state, integrated with the plant). The right-hand side ([`IdealPlant`]'s
//! `closed_loop`) is, at every stage:
//!
//! ```text
//! sense    (cos ψ, sin ψ) of every robot
//! control  the controllers' forces τ and estimate rates θ̂̇ at this state (Control::forces)
//! model    ṗ, ψ̇, ν̇ of (53)-(54) (RobotDynamics::rate_facing)
//! ```
//!
//! so the controller sees the continuous loop, not a held command. After each RK4 step `θ̂` is
//! kept in the ball of (16) (the continuous law holds it there; a step can overshoot).

use nalgebra::Vector2;

use crate::parallel::Execution;
use crate::plant::ode::{Embedded, Pair, StepStats, Tolerance};
use crate::plant::{
    Control, IntegratorReport, LoopState, Plant, PlantExtras, PlantReport, RobotDynamics, Robots,
    Sample, StepFailure,
};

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
        for (i, x) in state.law_state.iter_mut().enumerate() {
            let (a, b, c, d) = (
                k1.law_state[i],
                k2.law_state[i],
                k3.law_state[i],
                k4.law_state[i],
            );
            *x += w * (a + 2.0 * b + 2.0 * c + d);
        }
    }
}

/// How the ideal plant integrates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Integration {
    /// Fixed-step RK4 with this step, s.
    Rk4 {
        /// The step, s.
        dt: f64,
    },
    /// An error-controlled pair with dense output.
    Embedded {
        /// Which pair.
        pair: Pair,
        /// Its tolerances.
        tol: Tolerance,
        /// The step of fixed-step RK4 that the scenario names: the run takes at most
        /// `duration / rk4_dt` steps (past that error control does not pay), s.
        rk4_dt: f64,
        /// The run's end, s.
        t_end: f64,
    },
}

/// The ideal plant (see the module doc).
pub struct IdealPlant {
    dynamics: Vec<RobotDynamics>,
    output_every: f64,
    state: LoopState,
    /// `(cos ψ_i, sin ψ_i)` and `τ_i` of the stage being evaluated.
    facing: Vec<Vector2<f64>>,
    forces: Vec<Vector2<f64>>,
    method: Method,
}

// one per plant, built once: the size of a variant costs nothing
#[allow(clippy::large_enum_variant)]
enum Method {
    Rk4 {
        rk4: Rk4,
        dt: f64,
        /// Steps taken.
        steps: usize,
        steps_per_output: usize,
    },
    Embedded(Box<EmbeddedRun>),
}

/// An error-controlled integration with its buffers allocated once.
struct EmbeddedRun {
    pair: Pair,
    tol: Tolerance,
    rk4_dt: f64,
    t_end: f64,
    /// Steps allowed (accepted and rejected).
    budget: u64,
    /// Created at the first step (its first step size is chosen from an evaluation).
    integ: Option<Embedded>,
    /// A stage's state and rate in [`LoopState`] form.
    stage: LoopState,
    rate: LoopState,
    /// Sampling instants of the laws' sampled state done so far.
    samples_done: u64,
    /// The dense output at a sample time, flat and as a state.
    out: Vec<f64>,
    out_state: LoopState,
}

/// The laws' projection ([`Control::project_state`]) on a flat state `y`, through `stage`
/// (the flat form is copied exactly both ways); whether anything moved.
fn project_flat(control: &dyn Control, y: &mut [f64], stage: &mut LoopState) -> bool {
    stage.read_flat(y);
    let moved = control.project_state(&mut stage.theta_hat, &mut stage.law_state);
    if moved {
        stage.write_flat(y);
    }
    moved
}

/// `ẋ = f(t, x)`: sense, control and adapt at `x`, then the robots' model (53)-(54).
#[allow(clippy::too_many_arguments)]
fn closed_loop(
    control: &mut dyn Control,
    dynamics: &[RobotDynamics],
    facing: &mut [Vector2<f64>],
    forces: &mut [Vector2<f64>],
    t: f64,
    x: &LoopState,
    dx: &mut LoopState,
) {
    // each heading's (cos, sin) once, for the laws and the model (`sin_cos`: the bits the
    // laws would compute themselves)
    for (f, r) in facing.iter_mut().zip(&x.robots) {
        let (s, c) = r.heading.sin_cos();
        *f = Vector2::new(c, s);
    }
    control.forces(
        t,
        &x.robots,
        facing,
        &x.theta_hat,
        &x.law_state,
        forces,
        &mut dx.theta_hat,
        &mut dx.law_state,
        Execution::Pool,
    );
    for (i, (d, dynamics)) in dx.robots.iter_mut().zip(dynamics).enumerate() {
        *d = dynamics.rate_facing(&x.robots[i], facing[i], forces[i]);
    }
}

/// The laws' sampled state updated at `t` from the state `x` (see
/// [`crate::control::LawState`]).
fn sample_laws(control: &mut dyn Control, facing: &mut [Vector2<f64>], t: f64, x: &LoopState) {
    for (f, r) in facing.iter_mut().zip(&x.robots) {
        let (s, c) = r.heading.sin_cos();
        *f = Vector2::new(c, s);
    }
    control.update_sampled(t, &x.robots, facing, &x.theta_hat, &x.law_state);
}

impl IdealPlant {
    /// The plant for `robots`, integrated by `integration`, with an output due every
    /// `robots.output_every` seconds.
    pub fn new(robots: Robots<'_>, integration: Integration) -> Self {
        let output_every = robots.output_every;
        let state = robots.initial_state();
        let n = state.robots.len();
        let method = match integration {
            Integration::Rk4 { dt } => Method::Rk4 {
                rk4: Rk4::new(&state),
                dt,
                steps: 0,
                steps_per_output: (output_every / dt).round() as usize,
            },
            Integration::Embedded {
                pair,
                tol,
                rk4_dt,
                t_end,
            } => Method::Embedded(Box::new(EmbeddedRun {
                pair,
                tol,
                rk4_dt,
                t_end,
                budget: (t_end / rk4_dt).ceil() as u64,
                integ: None,
                samples_done: 0,
                stage: state.clone(),
                rate: LoopState::zeros_like(&state),
                out: vec![0.0; state.flat_len()],
                out_state: state.clone(),
            })),
        };
        Self {
            dynamics: robots.models.iter().map(RobotDynamics::new).collect(),
            output_every,
            state,
            facing: vec![Vector2::x(); n],
            forces: vec![Vector2::zeros(); n],
            method,
        }
    }
}

impl Plant for IdealPlant {
    fn name(&self) -> &str {
        "ideal"
    }

    fn time(&self) -> f64 {
        match &self.method {
            Method::Rk4 { dt, steps, .. } => *steps as f64 * dt,
            Method::Embedded(e) => e.integ.as_ref().map_or(0.0, Embedded::t),
        }
    }

    fn state(&self) -> &LoopState {
        &self.state
    }

    fn nominal_step(&self) -> f64 {
        match &self.method {
            Method::Rk4 { dt, .. } => *dt,
            Method::Embedded(e) => e.rk4_dt,
        }
    }

    fn before_output(&self, k: usize) -> bool {
        match &self.method {
            Method::Rk4 {
                steps,
                steps_per_output,
                ..
            } => *steps < k * steps_per_output,
            Method::Embedded(_) => k as f64 * self.output_every > self.time(),
        }
    }

    fn step(&mut self, control: &mut dyn Control) -> Result<(), StepFailure> {
        let Self {
            dynamics,
            state,
            facing,
            forces,
            method,
            ..
        } = self;
        match method {
            Method::Rk4 { rk4, dt, steps, .. } => {
                if control.sample_period().is_some() {
                    // sampled law state: once per step, at its start
                    sample_laws(control, facing, *steps as f64 * *dt, state);
                }
                rk4.step(*steps as f64 * *dt, *dt, state, |t, x, dx| {
                    closed_loop(control, dynamics, facing, forces, t, x, dx);
                });
                // the laws' projection, e.g. (16), holds its bound in continuous time; an RK4
                // step can overshoot it
                control.project_state(&mut state.theta_hat, &mut state.law_state);
                *steps += 1;
                Ok(())
            }
            Method::Embedded(e) => {
                let EmbeddedRun {
                    pair,
                    tol,
                    rk4_dt,
                    t_end,
                    budget,
                    integ,
                    stage,
                    rate,
                    samples_done,
                    ..
                } = &mut **e;
                // sampled law state: at every multiple of the control period, where the steps
                // are made to end (the right-hand side changes there)
                let period = control.sample_period();
                let mut resampled = false;
                if let Some(p) = period {
                    let now = integ.as_ref().map_or(0.0, Embedded::t);
                    if now >= *samples_done as f64 * p {
                        sample_laws(control, facing, now, state);
                        *samples_done += 1;
                        resampled = true;
                    }
                }
                let stop = period.map_or(*t_end, |p| (*samples_done as f64 * p).min(*t_end));
                let mut rhs = |t: f64, y: &[f64], dy: &mut [f64]| {
                    stage.read_flat(y);
                    closed_loop(control, dynamics, facing, forces, t, stage, rate);
                    rate.write_flat(dy);
                };
                let integ = match integ {
                    Some(i) => i,
                    None => {
                        let mut y = vec![0.0; state.flat_len()];
                        state.write_flat(&mut y);
                        integ.insert(Embedded::new(*pair, *tol, 0.0, &y, *t_end, &mut rhs))
                    }
                };
                if resampled {
                    // the first stage was evaluated with the sampled state before the update
                    integ.edit_state(|_| true, &mut rhs);
                }
                let fail = |time: f64, reason: String| StepFailure::Integration {
                    method: pair.name(),
                    time,
                    reason,
                };
                let st = integ.stats();
                // steps cut at the sampling instants do not count against the budget
                if st.accepted + st.rejected >= *budget + *samples_done {
                    return Err(fail(
                        integ.t(),
                        format!(
                            "{} steps ({} rejected) are as many as fixed-step RK4 at dt_secs = {} s would take for the whole run; at rtol = {:e} the right-hand side is too stiff or too rough here for error control (use integrator = \"rk4\" or a looser rtol)",
                            st.accepted + st.rejected,
                            st.rejected,
                            rk4_dt,
                            tol.rtol
                        ),
                    ));
                }
                if let Err(err) = integ.step(stop, *t_end, &mut rhs) {
                    return Err(fail(integ.t(), err.to_string()));
                }
                // the laws' projection, e.g. (16), holds its bound in continuous time; a step can
                // overshoot it by its local error, so the step ends on it (as RK4's does)
                if project_flat(&*control, integ.y_mut(), stage) {
                    integ.refresh(&mut |t: f64, y: &[f64], dy: &mut [f64]| {
                        stage.read_flat(y);
                        closed_loop(control, dynamics, facing, forces, t, stage, rate);
                        rate.write_flat(dy);
                    });
                }
                state.read_flat(integ.y());
                Ok(())
            }
        }
    }

    fn sample(&mut self, k: usize, control: &mut dyn Control) -> Sample<'_> {
        let tk = k as f64 * self.output_every;
        let Self {
            dynamics,
            state,
            facing,
            forces,
            method,
            ..
        } = self;
        let state = match method {
            Method::Embedded(e) if e.integ.as_ref().is_some_and(|i| tk != i.t()) => {
                let EmbeddedRun {
                    integ,
                    stage,
                    rate,
                    out,
                    out_state,
                    ..
                } = &mut **e;
                let integ = integ.as_mut().expect("checked above");
                integ.dense_at(tk, out, &mut |t: f64, y: &[f64], dy: &mut [f64]| {
                    stage.read_flat(y);
                    closed_loop(control, dynamics, facing, forces, t, stage, rate);
                    rate.write_flat(dy);
                });
                out_state.read_flat(out);
                // the interpolant between two bounded ends can bulge past the bound
                control.project_state(&mut out_state.theta_hat, &mut out_state.law_state);
                &*out_state
            }
            _ => &*state,
        };
        Sample {
            state,
            extras: PlantExtras::default(),
        }
    }

    fn finish(&mut self) -> PlantReport {
        let mut report = PlantReport::default();
        if let Method::Embedded(e) = &self.method {
            let stats = e.integ.as_ref().map_or(
                StepStats {
                    accepted: 0,
                    rejected: 0,
                    evaluations: 0,
                    min_step: f64::INFINITY,
                    max_step: 0.0,
                },
                Embedded::stats,
            );
            report.integrator = Some(IntegratorReport {
                method: e.pair.name().to_string(),
                rtol: e.tol.rtol,
                atol: e.tol.atol,
                accepted_steps: stats.accepted,
                rejected_steps: stats.rejected,
                evaluations: stats.evaluations,
                min_step_secs: stats.min_step,
                max_step_secs: stats.max_step,
            });
        }
        report
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::adaptation::Theta;
    use nalgebra::Vector2;

    /// On ẋ = v, v̇ = −x (a harmonic oscillator in `position.x`/`nu.x`), RK4's global error
    /// falls by 2⁴ when the step halves.
    #[test]
    fn rk4_is_fourth_order_on_an_oscillator() {
        let run = |dt: f64| {
            let mut s = LoopState {
                robots: vec![crate::plant::RobotState {
                    position: Vector2::new(1.0, 0.0),
                    heading: 0.0,
                    nu: Vector2::zeros(),
                }],
                theta_hat: vec![Theta::zeros()],
                law_state: Vec::new(),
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
