//! The kinematic plant: what Robotarium and IR-SIM simulate. Every robot moves with the
//! velocity its law asks for, exactly: `ν := ν_d` for unicycles (wheel speeds `(v_R, v_L)`),
//! `ṗ := ż_d` for point masses. There is no mass, no inertia and no force, so the dynamic
//! adaptive layer has nothing to do: `θ̂` stays at `θ̂(0)`.
//!
//! A step of `h` holds the velocity asked for at its start (zero-order hold, as a robot's motor
//! controller holds a command until the next one) and moves every robot exactly along it:
//!
//! ```text
//! sense    the robots' poses, and their velocities over the last step
//! control  ν_d (Control::desired_velocities) and the laws' state rates, once
//! move     unicycle: along the arc of u = (v_R + v_L)/2, ω = (v_R − v_L)/(2b) for h
//!          (a straight line when ω h is below 1e-9); point mass: p += h ż_d
//!          law state: += h · rate (explicit Euler), then each law's projection
//! ```
//!
//! The state's `ν` after a step is the velocity it was moved with, so a law that reads its
//! neighbours' velocities sees those of the last step. One evaluation of the laws per step
//! (RK4 takes four) is what makes this plant cheap: it is the yardstick of what dynamics and
//! rigid bodies change, not a more accurate model. The laws' forces are not used; `trajectory.csv`
//! reports the applied forces as zero.

use nalgebra::Vector2;

use crate::adaptation::Theta;
use crate::parallel::Execution;
use crate::plant::{
    Control, LoopState, Plant, PlantExtras, PlantReport, RobotModel, Robots, Sample, StepFailure,
};

/// `|ω h|` below which a step is taken as a straight line (the arc's closed form loses digits
/// to cancellation there, and the two agree to far better than `1e-9 · u h`).
const STRAIGHT_TURN: f64 = 1e-9;

/// The kinematic plant (see the module doc).
pub struct KinematicPlant {
    /// `b` of each unicycle; `None` for a point mass.
    half_track: Vec<Option<f64>>,
    h: f64,
    steps: usize,
    steps_per_output: usize,
    state: LoopState,
    facing: Vec<Vector2<f64>>,
    nu_d: Vec<Vector2<f64>>,
    /// `θ̂̇` as the laws give it (not used: there is no dynamic layer to adapt).
    theta_rates: Vec<Theta>,
    law_rates: Vec<f64>,
    /// No force acts on a kinematic robot.
    zero_forces: Vec<Vector2<f64>>,
}

impl KinematicPlant {
    /// The plant for `robots`, stepped by `h` (s), with an output due every
    /// `robots.output_every` seconds.
    pub fn new(robots: Robots<'_>, h: f64) -> Self {
        let state = robots.initial_state();
        let n = state.robots.len();
        Self {
            half_track: robots
                .models
                .iter()
                .map(|m| match m {
                    RobotModel::Unicycle(p) => Some(p.half_track),
                    RobotModel::PointMass { .. } => None,
                })
                .collect(),
            h,
            steps: 0,
            steps_per_output: (robots.output_every / h).round() as usize,
            facing: vec![Vector2::x(); n],
            nu_d: vec![Vector2::zeros(); n],
            theta_rates: vec![Theta::zeros(); n],
            law_rates: vec![0.0; state.law_state.len()],
            zero_forces: vec![Vector2::zeros(); n],
            state,
        }
    }
}

impl Plant for KinematicPlant {
    fn name(&self) -> &str {
        "kinematic"
    }

    fn time(&self) -> f64 {
        self.steps as f64 * self.h
    }

    fn state(&self) -> &LoopState {
        &self.state
    }

    fn nominal_step(&self) -> f64 {
        self.h
    }

    fn before_output(&self, k: usize) -> bool {
        self.steps < k * self.steps_per_output
    }

    fn step(&mut self, control: &mut dyn Control) -> Result<(), StepFailure> {
        let t = self.time();
        let h = self.h;
        let Self {
            half_track,
            state,
            facing,
            nu_d,
            theta_rates,
            law_rates,
            ..
        } = self;
        // sense
        for (f, r) in facing.iter_mut().zip(&state.robots) {
            let (s, c) = r.heading.sin_cos();
            *f = Vector2::new(c, s);
        }
        if control.sample_period().is_some() {
            control.update_sampled(t, &state.robots, facing, &state.theta_hat, &state.law_state);
        }
        // control
        if !control.desired_velocities(
            t,
            &state.robots,
            facing,
            &state.theta_hat,
            &state.law_state,
            nu_d,
            theta_rates,
            law_rates,
            Execution::Pool,
        ) {
            return Err(StepFailure::Other {
                time: t,
                reason: "the kinematic plant needs each robot's desired velocity, and this control gives forces only (implement Control::desired_velocities)".into(),
            });
        }
        // move
        for (i, r) in state.robots.iter_mut().enumerate() {
            let v = nu_d[i];
            match half_track[i] {
                Some(b) => {
                    let (u, w) = (0.5 * (v.x + v.y), (v.x - v.y) / (2.0 * b));
                    let turn = w * h;
                    if turn.abs() < STRAIGHT_TURN {
                        r.position += (u * h) * facing[i];
                    } else {
                        // exact arc: ∫ u (cos ψ, sin ψ) dt with ψ = ψ_0 + ω t
                        let (s1, c1) = (r.heading + turn).sin_cos();
                        let (s0, c0) = (facing[i].y, facing[i].x);
                        r.position += (u / w) * Vector2::new(s1 - s0, c0 - c1);
                    }
                    r.heading += turn;
                }
                None => r.position += h * v,
            }
            r.nu = v;
        }
        for (x, dx) in state.law_state.iter_mut().zip(law_rates.iter()) {
            *x += h * dx;
        }
        // the laws' projection (FormationLaw::project_state: an anti-windup clamp, a bound on
        // θ̂), which an explicit step can leave, as on the other plants; θ̂ does not move here,
        // so after the first step only laws with continuous state have anything to project
        if self.steps == 0 || !state.law_state.is_empty() {
            control.project_state(&mut state.theta_hat, &mut state.law_state);
        }
        self.steps += 1;
        Ok(())
    }

    fn sample(&mut self, _k: usize, _control: &mut dyn Control) -> Sample<'_> {
        Sample {
            state: &self.state,
            extras: PlantExtras::default().with_applied_forces(&self.zero_forces),
        }
    }

    fn finish(&mut self) -> PlantReport {
        PlantReport::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::{RobotState, UnicycleParams};
    use crate::shape::BodyShape;

    /// A unicycle asked for constant wheel speeds drives the circle of radius `u/ω` through
    /// its start, whatever the step: the arc is exact, not an Euler approximation.
    #[test]
    fn a_unicycle_follows_its_arc_exactly_at_any_step() {
        let b = 0.1;
        let (vr, vl) = (0.6, 0.4); // u = 0.5 m/s, ω = 1 rad/s: a circle of radius 0.5 m
        let params = UnicycleParams {
            mass: 1.0,
            yaw_inertia_com: 0.01,
            com_offset: 0.0,
            half_track: b,
        };
        let models = [RobotModel::Unicycle(params)];
        let shapes = [BodyShape::disc(0.05)];
        let initial = [RobotState::default()];
        let theta0 = [Theta::zeros()];
        for h in [0.5, 0.1, 1e-3] {
            let robots = Robots {
                models: &models,
                shapes: &shapes,
                initial: &initial,
                theta_hat0: &theta0,
                law_state0: &[],
                output_every: 1.0,
            };
            let mut plant = KinematicPlant::new(robots, h);
            let mut control = Wheels(Vector2::new(vr, vl));
            let steps = (2.0 / h).round() as usize;
            for _ in 0..steps {
                plant.step(&mut control).expect("a step");
            }
            let r = &plant.state().robots[0];
            let t = steps as f64 * h;
            // centre (0, 0.5): p(t) = (0.5 sin t, 0.5 − 0.5 cos t), ψ = t
            let want = Vector2::new(0.5 * t.sin(), 0.5 - 0.5 * t.cos());
            assert!(
                (r.position - want).norm() < 1e-12,
                "h = {h}: {:?}",
                r.position
            );
            assert!((r.heading - t).abs() < 1e-12);
            assert_eq!(r.nu, Vector2::new(vr, vl));
        }
    }

    /// A control with no velocity-level part cannot drive the plant: the step says so.
    #[test]
    fn a_force_only_control_is_refused_with_a_reason() {
        let models = [RobotModel::PointMass { mass: 1.0 }];
        let shapes = [BodyShape::disc(0.05)];
        let initial = [RobotState::default()];
        let theta0 = [Theta::zeros()];
        let robots = Robots {
            models: &models,
            shapes: &shapes,
            initial: &initial,
            theta_hat0: &theta0,
            law_state0: &[],
            output_every: 0.1,
        };
        let mut plant = KinematicPlant::new(robots, 0.01);
        let mut forces_only =
            |_: f64,
             _: &[RobotState],
             _: &[Vector2<f64>],
             _: &[Theta],
             f: &mut [Vector2<f64>],
             _: &mut [Theta]| f.fill(Vector2::zeros());
        match plant.step(&mut forces_only) {
            Err(StepFailure::Other { time, reason }) => {
                assert_eq!(time, 0.0);
                assert!(reason.contains("desired velocity"), "{reason}");
            }
            other => panic!("expected a refusal, got {other:?}"),
        }
    }

    /// Constant wheel speeds.
    struct Wheels(Vector2<f64>);

    impl Control for Wheels {
        fn forces(
            &mut self,
            _: f64,
            _: &[RobotState],
            _: &[Vector2<f64>],
            _: &[Theta],
            _: &[f64],
            _: &mut [Vector2<f64>],
            _: &mut [Theta],
            _: &mut [f64],
            _: Execution,
        ) {
            unreachable!("a kinematic plant asks for velocities")
        }

        fn desired_velocities(
            &mut self,
            _: f64,
            _: &[RobotState],
            _: &[Vector2<f64>],
            _: &[Theta],
            _: &[f64],
            nu_d: &mut [Vector2<f64>],
            _: &mut [Theta],
            _: &mut [f64],
            _: Execution,
        ) -> bool {
            nu_d.fill(self.0);
            true
        }
    }
}
