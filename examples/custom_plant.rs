//! A plant written outside the crate, through the public API only: the kinematic model of
//! Robotarium and IR-SIM (every robot moves with the velocity its law asks for) with an
//! actuation delay, the command reaching the wheels `delay` steps after it was computed, as on
//! a real robot whose controller runs on another computer.
//!
//! It implements [`flotilla::plant::Plant`] and runs through the crate's one run loop
//! ([`flotilla::app::run_plant_to_dir`], built on [`flotilla::sim::run_plant`]): the same
//! state checks and divergence stop, the same `trajectory.csv`, `metrics.json` and (with the
//! `rerun` feature) viewer recording as the crate's plants. With no delay it is the crate's
//! kinematic plant, bit for bit, which the example checks; then it shows what 20 ms and 100 ms
//! of delay do to the paper's formation on `paper_circle`.
//!
//! `cargo run --release --example custom_plant` (`FLOTILLA_EXAMPLE_SHORT=1`: 60 s). Writes
//! `out/custom_plant/delay_<ms>ms/{trajectory.csv,metrics.json}`.

use std::collections::VecDeque;
use std::path::Path;

use flotilla::adaptation::Theta;
use flotilla::plant::Execution;
use flotilla::plant::{
    Control, LoopState, Plant, PlantExtras, PlantReport, RobotModel, Robots, Sample, StepFailure,
};
use flotilla::scenario::{self, Model, Overrides};
use flotilla::sim::{self, PlantKind, RunOptions};
use nalgebra::Vector2;

/// The kinematic model with the command applied `delay` steps late (at rest before the first
/// command arrives).
struct DelayedKinematic {
    state: LoopState,
    /// `b` of each unicycle, `None` for a point mass.
    half_track: Vec<Option<f64>>,
    h: f64,
    steps: usize,
    per_output: usize,
    /// Commands computed and not yet applied, oldest first (`delay` of them).
    in_flight: VecDeque<Vec<Vector2<f64>>>,
    facing: Vec<Vector2<f64>>,
    theta_rates: Vec<Theta>,
    law_rates: Vec<f64>,
    zero_forces: Vec<Vector2<f64>>,
}

impl DelayedKinematic {
    fn new(robots: Robots<'_>, h: f64, delay: usize) -> Self {
        let state = robots.initial_state();
        let n = state.robots.len();
        let rest = vec![Vector2::zeros(); n];
        Self {
            half_track: robots
                .models
                .iter()
                .map(|m| match m {
                    RobotModel::Unicycle(p) => Some(p.half_track),
                    _ => None,
                })
                .collect(),
            h,
            steps: 0,
            per_output: (robots.output_every / h).round() as usize,
            in_flight: std::iter::repeat_n(rest, delay).collect(),
            facing: vec![Vector2::x(); n],
            theta_rates: vec![Theta::zeros(); n],
            law_rates: vec![0.0; state.law_state.len()],
            zero_forces: vec![Vector2::zeros(); n],
            state,
        }
    }
}

impl Plant for DelayedKinematic {
    fn name(&self) -> &str {
        "delayed_kinematic"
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
        self.steps < k * self.per_output
    }

    fn step(&mut self, control: &mut dyn Control) -> Result<(), StepFailure> {
        let t = self.time();
        let s = &mut self.state;
        for (f, r) in self.facing.iter_mut().zip(&s.robots) {
            let (sin, cos) = r.heading.sin_cos();
            *f = Vector2::new(cos, sin);
        }
        if control.sample_period().is_some() {
            control.update_sampled(t, &s.robots, &self.facing, &s.theta_hat, &s.law_state);
        }
        let mut nu_d = vec![Vector2::zeros(); s.robots.len()];
        if !control.desired_velocities(
            t,
            &s.robots,
            &self.facing,
            &s.theta_hat,
            &s.law_state,
            &mut nu_d,
            &mut self.theta_rates,
            &mut self.law_rates,
            Execution::Pool,
        ) {
            return Err(StepFailure::Other {
                time: t,
                reason: "this control gives no desired velocities".into(),
            });
        }
        self.in_flight.push_back(nu_d);
        let applied = self.in_flight.pop_front().expect("one command per step");
        for (i, r) in s.robots.iter_mut().enumerate() {
            let v = applied[i];
            match self.half_track[i] {
                Some(b) => {
                    // the exact arc of constant (u, ω) over the step
                    let (u, w) = (0.5 * (v.x + v.y), (v.x - v.y) / (2.0 * b));
                    let turn = w * self.h;
                    if turn.abs() < 1e-9 {
                        r.position += (u * self.h) * self.facing[i];
                    } else {
                        let (s1, c1) = (r.heading + turn).sin_cos();
                        let (s0, c0) = (self.facing[i].y, self.facing[i].x);
                        r.position += (u / w) * Vector2::new(s1 - s0, c0 - c1);
                    }
                    r.heading += turn;
                }
                None => r.position += self.h * v,
            }
            r.nu = v;
        }
        for (x, dx) in s.law_state.iter_mut().zip(&self.law_rates) {
            *x += self.h * dx;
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

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let short = std::env::var_os("FLOTILLA_EXAMPLE_SHORT").is_some();
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scenarios/paper_circle.toml");
    let model: Model = scenario::load(
        &path,
        Overrides {
            duration_secs: short.then_some(60.0),
            ..Default::default()
        },
    )?;
    let h = model.dt();

    // the crate's kinematic plant, for reference
    let builtin = sim::run(&model, PlantKind::Kinematic, &mut [], RunOptions::default());
    assert!(builtin.error.is_none(), "{:?}", builtin.error);

    println!(
        "{}: the paper's laws on a kinematic plant written outside the crate, {} s, step {h} s",
        model.name(),
        model.duration()
    );
    println!(
        "  {:<12} {:>22} {:>26} {:>20}",
        "delay", "tracking error [m]", "formation err, last qtr [m]", "min clearance [m]"
    );
    for delay_ms in [0usize, 20, 100] {
        let delay = ((delay_ms as f64 * 1e-3) / h).round() as usize;
        let dir = Path::new("out/custom_plant").join(format!("delay_{delay_ms}ms"));
        let files = flotilla::app::run_plant_to_dir(
            &model,
            model.controllers(),
            |robots| DelayedKinematic::new(robots, h, delay),
            &dir,
            &mut [],
            RunOptions::default(),
        )?;
        let r = &files.result;
        if let Some(e) = &r.error {
            return Err(format!("delay {delay_ms} ms: the run stopped: {e}").into());
        }
        let m = &r.metrics;
        assert_eq!(m.plant, "delayed_kinematic");
        if delay == 0 {
            // no delay: the crate's kinematic plant, to the bit
            assert_eq!(
                r.robots, builtin.robots,
                "no delay must be the built-in plant"
            );
        }
        let tracking = m.tracking_error_final.iter().copied().fold(0.0, f64::max);
        println!(
            "  {:<12} {:>22.6} {:>26.6} {:>20.6}",
            format!("{delay_ms} ms"),
            tracking,
            m.formation_error_max_abs_last_quarter,
            m.min_clearance
        );
        // the paper's claim survives a small delay: the leaders still track their references
        if delay_ms <= 20 {
            assert!(
                tracking < 0.05,
                "delay {delay_ms} ms: tracking error {tracking} m"
            );
        }
        println!("  wrote {}", files.trajectory.display());
    }
    println!("  (no delay reproduces the built-in kinematic plant bit for bit)");
    Ok(())
}
