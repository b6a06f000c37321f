//! The simulator: wires a [`Model`] to a plant ([`Plant`]), the controllers and the observers.
//!
//! Data flow through one update (the plant decides how often sense → control happens):
//!
//! ```text
//! scenario ─▶ world ─▶ sense ─▶ control ─▶ actuate ─▶ plant step ─▶ record
//!   Model     obstacles,  own state,  FormationLaw      forces      ideal: RK4 / a pair
//!             index of    neighbours,  ::command +      (τ)         physics: Rapier step +
//!             near robots leader       AdaptiveLaw::rate            constraint + θ̂ update
//! ```
//!
//! The run loop is one object, [`Simulation`] (stepped by hand, or to its end by [`run`],
//! [`run_with_laws`], [`run_plant`] and every door above them), the same for every plant:
//!
//! ```text
//! for each output time k · output_every (k = 0, 1, …):
//!     advance   plant.step(controllers) while the output lies ahead
//!     check     every step's state finite and within limits (else RunError, stop)
//!               and its every-step extremes into the metrics
//!     observe   plant.sample(k): the metrics and every observer see it
//! ```
//!
//! * Ideal plant: sense → control → model is the right-hand side of the closed-loop ODE,
//!   evaluated at each of RK4's four stages, or at every stage of an error-controlled pair
//!   (`crate::plant::ode`), whose outputs are interpolated by its dense output: observers see
//!   the interpolated state, and the commands and leaders evaluated at it.
//! * Physics plant: sense → control once per control period, the command held while the plant
//!   takes its physics steps, then `θ̂` advanced over the period.
//!
//! Observers see the state at every output time and never change it: a run with or without
//! them gives the same numbers to the bit.

use nalgebra::Vector2;

use crate::adaptation::Theta;
use crate::control::{Command, FormationLaw};
pub use crate::control_pass::{Controllers, LawLayout, LawSample};
use crate::metrics::Metrics;
pub use crate::parallel::PARALLEL_MIN_ROBOTS;
use crate::plant::ideal::Integration;
use crate::plant::{
    IdealPlant, KinematicPlant, PhysicsPlant, Plant, PlantExtras, RobotModel, RobotState, Robots,
};
use crate::reference::LeaderState;
use crate::scenario::{Integrator, Model, Step, limits};
pub use simulation::Simulation;

mod simulation;

/// Which of the crate's plants moves the robots (any other [`Plant`] runs through
/// [`run_plant`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum PlantKind {
    /// The paper's dynamic model as an ODE: RK4, or an error-controlled pair
    /// ([`IdealPlant`]).
    Ideal,
    /// Rapier rigid bodies ([`PhysicsPlant`]).
    Physics,
    /// Velocities as asked, no dynamics: Robotarium's and IR-SIM's model
    /// ([`KinematicPlant`]).
    Kinematic,
}

impl PlantKind {
    /// Every plant of the crate, in the order `compare` lists them.
    pub const ALL: [PlantKind; 3] = [Self::Ideal, Self::Physics, Self::Kinematic];

    /// `ideal` / `physics` / `kinematic`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Ideal => "ideal",
            Self::Physics => "physics",
            Self::Kinematic => "kinematic",
        }
    }

    /// Which of the scenario's steps this plant takes.
    pub fn step(self) -> Step {
        match self {
            Self::Physics => Step::Physics,
            Self::Ideal | Self::Kinematic => Step::Simulation,
        }
    }

    /// Whether this plant can run `model` in the step budget ([`Model::check_step`] of its
    /// step): every door checks it when the plant is chosen.
    ///
    /// ```
    /// use flotilla::sim::PlantKind;
    /// let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scenarios/paper_circle.toml");
    /// let model = flotilla::load(&path, flotilla::Overrides { duration_secs: Some(1.0), ..Default::default() })?;
    /// // a Rapier step of 1e-12 s: 1e12 steps for 1 s, which only the physics plant takes
    /// let mut tiny = flotilla::scenario::FieldOverrides::default();
    /// tiny.set("physics.dt_secs", 1e-12);
    /// let model = model.with_fields(&tiny)?;
    /// assert!(PlantKind::Kinematic.check(&model).is_ok());
    /// let refusal = PlantKind::Physics.check(&model).unwrap_err().to_string();
    /// assert!(refusal.contains("physics.dt_secs") && refusal.contains("at most 2e9 steps"), "{refusal}");
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    ///
    /// # Errors
    /// The refusal of the step this plant takes.
    pub fn check(self, model: &Model) -> Result<(), crate::scenario::ScenarioError> {
        model.check_step(self.step())
    }

    /// The plant of `model` built from `robots` (whose laws' initial state [`run_plant`]
    /// supplies): as the scenario's `[simulation]` (ideal, kinematic: its step) and `[physics]`
    /// say.
    pub fn build(self, model: &Model, robots: Robots<'_>) -> Box<dyn Plant> {
        match self {
            Self::Ideal => Box::new(ideal_plant_of(model, robots)),
            Self::Physics => Box::new(physics_plant_of(model, robots)),
            Self::Kinematic => Box::new(KinematicPlant::new(robots, model.dt())),
        }
    }
}

impl std::fmt::Display for PlantKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A plant name that is none of the crate's.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown plant `{0}`: the plants are ideal, physics and kinematic")]
pub struct UnknownPlant(pub String);

impl std::str::FromStr for PlantKind {
    type Err = UnknownPlant;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|p| p.name() == s)
            .ok_or_else(|| UnknownPlant(s.to_string()))
    }
}

/// What observers see at each output time.
#[derive(Debug, Clone, Copy)]
pub struct Snapshot<'a> {
    /// Simulated time, s.
    pub t: f64,
    /// Index of this output sample (0 at `t = 0`).
    pub index: usize,
    /// Robot states.
    pub robots: &'a [RobotState],
    /// Estimates.
    pub theta_hat: &'a [Theta],
    /// Virtual leaders at `t`.
    pub leaders: &'a [LeaderState],
    /// The controllers' commands at this state.
    pub commands: &'a [Command],
    /// What the plant shows beside the state (forces applied, contact points).
    pub plant: PlantExtras<'a>,
    /// The laws' own state (empty for the paper's laws).
    pub law: LawSample<'a>,
}

impl Snapshot<'_> {
    /// The force on robot `i` (`(F_R, F_L)` or the body force, N) that moved it to this
    /// state: what the plant says acted ([`PlantExtras::applied_forces`]: on the physics plant
    /// the force over the last control period, saturated, and with concurrent control computed
    /// a period earlier; none on the kinematic plant); otherwise, and at `t = 0`, the law's
    /// command at this state.
    pub fn applied_force(&self, i: usize) -> Vector2<f64> {
        self.plant
            .applied_forces
            .and_then(|f| f.get(i).copied())
            .unwrap_or(self.commands[i].force)
    }
}

/// Error type observers may return.
pub type ObserverError = Box<dyn std::error::Error + Send + Sync>;

/// Anything that watches a run (files, metrics, the viewer, tests). `Send`, so that a
/// [`Simulation`] holding observers can be moved to another thread.
pub trait Observer: Send {
    /// Called at `t = 0` and every output time.
    fn observe(&mut self, s: &Snapshot<'_>) -> Result<(), ObserverError>;
}

/// An observer borrowed is an observer (a [`Simulation`] holds its observers boxed).
impl<O: Observer + ?Sized> Observer for &mut O {
    fn observe(&mut self, s: &Snapshot<'_>) -> Result<(), ObserverError> {
        (**self).observe(s)
    }
}

/// A number for messages: four significant digits, in scientific notation when large.
fn short_number(v: f64) -> String {
    if v.abs() < 1e6 {
        format!("{v:.1}")
    } else {
        format!("{v:.3e}")
    }
}

/// A time rounded to the nanosecond, for messages (`0.47`, not `0.47000000000000003`).
fn round_time(t: f64) -> f64 {
    (t * 1e9).round() / 1e9
}

/// Why a run stopped early.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum RunError {
    /// The state became non-finite.
    #[error("robot {robot}'s {quantity} became non-finite at t = {} s", round_time(*time))]
    NonFinite {
        /// Robot index.
        robot: usize,
        /// Simulated time, s.
        time: f64,
        /// Which quantity.
        quantity: String,
    },
    /// A robot left any sensible scale: faster than [`limits::MAX_SPEED_MPS`] (a physics body
    /// at the engine's speed cap of 400 m/s, or gains that the steps cannot integrate) or
    /// farther than [`limits::MAX_POSITION_M`] from the origin.
    #[error(
        "robot {robot}'s {quantity} reached {} {unit} at t = {} s, beyond the {limit} {unit} that any sensible run stays within: the run diverged",
        short_number(*value),
        round_time(*time)
    )]
    Diverged {
        /// Robot index.
        robot: usize,
        /// Simulated time, s.
        time: f64,
        /// Which quantity (`speed`, `distance from the origin`).
        quantity: String,
        /// Its value, in `unit`.
        value: f64,
        /// The limit it passed, in `unit`.
        limit: f64,
        /// `m/s` or `m`.
        unit: &'static str,
    },
    /// The error-controlled integrator could not go on (its step fell too small, too many
    /// steps were rejected in a row, or the run took more steps than its budget).
    #[error("the {method} integrator stopped at t = {} s: {reason}", round_time(*time))]
    Integration {
        /// `dopri5` or `dop853`.
        method: String,
        /// Simulated time reached, s.
        time: f64,
        /// Why.
        reason: String,
    },
    /// The physics step was too large to resolve a contact (see
    /// [`crate::plant::StepFailure::Unresolved`]).
    #[error(
        "the physics plant could not resolve its step at t = {} s: {reason}",
        round_time(*time)
    )]
    Unresolved {
        /// Simulated time at the end of the step, s.
        time: f64,
        /// What was seen, and which step would resolve it.
        reason: String,
    },
    /// The plant could not go on, for a reason of its own (see
    /// [`crate::plant::StepFailure::Other`]).
    #[error("the {plant} plant stopped at t = {} s: {reason}", round_time(*time))]
    Plant {
        /// The plant's name.
        plant: String,
        /// Simulated time reached, s.
        time: f64,
        /// Why.
        reason: String,
    },
    /// An observer failed (e.g. a disk full).
    #[error("output failed at t = {time} s: {message}")]
    Output {
        /// Simulated time, s.
        time: f64,
        /// The observer's message.
        message: String,
    },
    /// [`Simulation::finish`] was called before the run's end.
    #[error("closed before its end, at t = {} s", round_time(*time))]
    Closed {
        /// Simulated time reached, s.
        time: f64,
    },
    /// [`RunOptions::stop`] was raised (a Ctrl-C in the caller, a study being stopped).
    #[error("stopped on request at t = {} s", round_time(*time))]
    Interrupted {
        /// Simulated time reached, s.
        time: f64,
    },
}

/// The result of a run.
#[derive(Debug, Clone)]
#[non_exhaustive]
pub struct RunResult {
    /// Metrics (status says whether the run completed).
    pub metrics: Metrics,
    /// Final robot states.
    pub robots: Vec<RobotState>,
    /// Final estimates.
    pub theta_hat: Vec<Theta>,
    /// The laws' final continuous state, flat (see [`LawLayout`]; empty for the paper's laws).
    pub law_state: Vec<f64>,
    /// The laws' final sampled state, flat.
    pub law_sampled: Vec<f64>,
    /// Set when the run stopped early.
    pub error: Option<RunError>,
}

/// The state at `time` is finite and within [`limits`]' scale, or why the run must stop.
fn check_state(robots: &[RobotState], theta: &[Theta], time: f64) -> Result<(), RunError> {
    for (i, r) in robots.iter().enumerate() {
        let non_finite = |quantity: String| RunError::NonFinite {
            robot: i,
            time,
            quantity,
        };
        if let Some(q) = r.first_non_finite() {
            return Err(non_finite(q.to_string()));
        }
        if let Some(k) = theta[i].iter().position(|v| !v.is_finite()) {
            return Err(non_finite(format!("theta_hat[{k}]")));
        }
        let diverged = |quantity: &str, value: f64, limit: f64, unit| RunError::Diverged {
            robot: i,
            time,
            quantity: quantity.to_string(),
            value,
            limit,
            unit,
        };
        // ν is the velocity of a point mass, the wheel speeds of a unicycle
        let speed = r.nu.x.abs().max(r.nu.y.abs());
        if speed > limits::MAX_SPEED_MPS {
            return Err(diverged("speed", speed, limits::MAX_SPEED_MPS, "m/s"));
        }
        let distance = r.position.norm();
        if distance > limits::MAX_POSITION_M {
            return Err(diverged(
                "distance from the origin",
                distance,
                limits::MAX_POSITION_M,
                "m",
            ));
        }
    }
    Ok(())
}

/// The laws' continuous state at `time` is finite, or which robot's is not.
#[inline]
fn check_law_state(layout: &LawLayout, state: &[f64], time: f64) -> Result<(), RunError> {
    if state.is_empty() {
        return Ok(());
    }
    match state.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(k) => {
            let robot = layout.robot_of_continuous(k);
            let name = &layout.continuous[robot][k - layout.continuous_range(robot).start];
            Err(RunError::NonFinite {
                robot,
                time,
                quantity: format!("law state {name}"),
            })
        }
    }
}

/// Called once per output sample a run has done after the first (a progress bar's `inc(1)`);
/// shared, so that one bar can count several runs.
pub type Progress = std::sync::Arc<dyn Fn() + Send + Sync>;

/// Options of a run.
#[derive(Default)]
pub struct RunOptions {
    /// Told of every output sample done (one call per sample after `t = 0`).
    pub progress: Option<Progress>,
    /// Evaluate the laws in parallel from this many robots up (default
    /// [`PARALLEL_MIN_ROBOTS`]).
    pub parallel_from: Option<usize>,
    /// Looked at after every plant step: once it is `true` the run stops there, with
    /// [`RunError::Interrupted`] (the samples so far are kept, as for any early stop).
    pub stop: Option<StopFlag>,
}

/// A flag another thread raises to stop a run or a study ([`RunOptions::stop`],
/// `study::StudyOptions::stop`).
pub type StopFlag = std::sync::Arc<std::sync::atomic::AtomicBool>;

/// The robots of `model` as a plant is built from them (with laws without state of their own).
pub fn robots_of(model: &Model) -> Robots<'_> {
    Robots {
        models: model.robots(),
        shapes: model.shapes(),
        initial: model.initial(),
        theta_hat0: model.theta_hat0(),
        law_state0: &[],
        output_every: model.output_every(),
    }
}

/// The ideal plant of `model`, integrated as its `[simulation]` says.
pub fn ideal_plant(model: &Model) -> IdealPlant {
    ideal_plant_of(model, robots_of(model))
}

/// [`ideal_plant`] of `robots`.
fn ideal_plant_of(model: &Model, robots: Robots<'_>) -> IdealPlant {
    let integration = match model.integrator() {
        Integrator::Rk4 => Integration::Rk4 { dt: model.dt() },
        Integrator::Embedded { pair, tol } => Integration::Embedded {
            pair,
            tol,
            rk4_dt: model.dt(),
            t_end: model.output_count() as f64 * model.output_every(),
        },
    };
    IdealPlant::new(robots, integration)
}

/// The physics plant of `model`: its `[physics]`, bodies and obstacles.
pub fn physics_plant(model: &Model) -> PhysicsPlant {
    physics_plant_of(model, robots_of(model))
}

/// [`physics_plant`] of `robots`.
fn physics_plant_of(model: &Model, robots: Robots<'_>) -> PhysicsPlant {
    PhysicsPlant::new(model.physics(), robots, model.obstacles())
}

/// Runs `model` on `plant` with the paper's laws of its scenario, showing each output sample
/// to `observers`.
///
/// The paper's scenario for 20 s on each plant, kept in memory by a
/// [`MemoryObserver`](crate::recording::MemoryObserver), with the metrics of `metrics.json`:
///
/// ```
/// use flotilla::recording::MemoryObserver;
/// use flotilla::sim::{self, PlantKind};
/// let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scenarios/paper_circle.toml");
/// let model = flotilla::load(&path, flotilla::Overrides { duration_secs: Some(20.0), ..Default::default() })?;
/// for plant in [PlantKind::Ideal, PlantKind::Physics, PlantKind::Kinematic] {
///     let mut memory = MemoryObserver::default();
///     let r = sim::run(&model, plant, &mut [&mut memory], Default::default());
///     assert!(r.error.is_none() && r.metrics.status.is_completed());
///     assert_eq!(memory.t.len(), model.output_count() + 1); // t = 0 and every output_every
///     // the robots stay apart, and the estimates inside the projection's bound (16)
///     assert!(r.metrics.min_center_distance > 0.2, "{plant:?}");
///     assert!(r.metrics.theta_norm_max <= model.adaptation().bound * (1.0 + 1e-12));
/// }
/// # Ok::<(), flotilla::ScenarioError>(())
/// ```
pub fn run(
    model: &Model,
    plant: PlantKind,
    observers: &mut [&mut dyn Observer],
    opts: RunOptions,
) -> RunResult {
    // the plant as it is: the scenario's laws are chosen in one place, `run_wrapped`
    run_wrapped(model, plant, Box::new(|p| p), observers, opts)
}

/// What [`run_wrapped`] puts around the plant: given the plant the scenario's run would step,
/// the plant the run loop steps instead (it may borrow, for `'w`).
pub type PlantWrapper<'w> = Box<dyn FnOnce(Box<dyn Plant>) -> Box<dyn Plant + 'w> + 'w>;

/// [`run`], with the plant wrapped: `wrap` gets the plant that [`PlantKind::build`] makes and
/// returns the plant the run loop steps. For a wrapper that watches the run as it goes (a
/// signal check between steps, a log of every step) and delegates everything else, which
/// leaves the run as [`run`] makes it, to the bit. The Python package stops runs on Ctrl-C
/// this way.
///
/// [`run`] is this with the plant as it is. Not generic (the wrapper may borrow, for `'w`):
/// the run loop and the scenario's laws are the ones compiled into this crate, the same
/// machine code as [`run`]'s, whatever crate calls it (a generic entry
/// point such as [`run_plant`] is compiled again in the caller's crate, where the compiler
/// may inline it otherwise: 3 % more instructions on `paper_circle` in a Python extension).
///
/// ```
/// use flotilla::plant::{Control, LoopState, Plant, PlantReport, Sample, StepFailure};
/// use flotilla::sim::{self, PlantKind, RunOptions};
///
/// /// Counts the steps of the plant it wraps, and changes nothing.
/// struct Counted<'c> {
///     inner: Box<dyn Plant>,
///     steps: &'c mut u64,
/// }
///
/// impl Plant for Counted<'_> {
///     fn name(&self) -> &str { self.inner.name() }
///     fn time(&self) -> f64 { self.inner.time() }
///     fn state(&self) -> &LoopState { self.inner.state() }
///     fn nominal_step(&self) -> f64 { self.inner.nominal_step() }
///     fn before_output(&self, k: usize) -> bool { self.inner.before_output(k) }
///     fn step(&mut self, control: &mut dyn Control) -> Result<(), StepFailure> {
///         *self.steps += 1;
///         self.inner.step(control)
///     }
///     fn sample(&mut self, k: usize, control: &mut dyn Control) -> Sample<'_> {
///         self.inner.sample(k, control)
///     }
///     fn finish(&mut self) -> PlantReport { self.inner.finish() }
/// }
///
/// let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scenarios/paper_circle.toml");
/// let model = flotilla::load(&path, flotilla::Overrides { duration_secs: Some(2.0), ..Default::default() })?;
/// let mut steps = 0;
/// let watched = sim::run_wrapped(
///     &model,
///     PlantKind::Ideal,
///     Box::new(|inner| Box::new(Counted { inner, steps: &mut steps })),
///     &mut [],
///     RunOptions::default(),
/// );
/// let plain = sim::run(&model, PlantKind::Ideal, &mut [], RunOptions::default());
/// // the same run, to the bit, and every step of it seen
/// assert_eq!((&watched.robots, &watched.theta_hat), (&plain.robots, &plain.theta_hat));
/// assert_eq!(steps, 2000); // 2 s at dt = 1 ms
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn run_wrapped<'w>(
    model: &'w Model,
    plant: PlantKind,
    wrap: PlantWrapper<'w>,
    observers: &'w mut [&mut dyn Observer],
    opts: RunOptions,
) -> RunResult {
    Simulation::wrapped(model, plant, wrap, reborrow(observers), opts).run()
}

/// The observers of a slice, as a [`Simulation`] holds them.
fn reborrow<'a>(observers: &'a mut [&mut dyn Observer]) -> Vec<&'a mut dyn Observer> {
    observers
        .iter_mut()
        .map(|o| &mut **o as &mut dyn Observer)
        .collect()
}

/// Runs `model` on `plant` with robot `i` running `laws[i]` (one law per robot): a law of
/// one's own ([`FormationLaw`]) on either plant, everything else as the scenario says. Mixed
/// law types run as `&[Box<dyn FormationLaw>]`.
///
/// The laws' own state ([`crate::control::LawState`]) starts as they declare it (and
/// [`FormationLaw::init_state`] sets it), is integrated by the plant and shown to observers
/// in [`Snapshot::law`].
///
/// # Panics
/// If `laws` does not hold one law per robot.
pub fn run_with_laws<L: FormationLaw>(
    model: &Model,
    laws: &[L],
    plant: PlantKind,
    observers: &mut [&mut dyn Observer],
    opts: RunOptions,
) -> RunResult {
    run_plant(
        model,
        laws,
        |robots| plant.build(model, robots),
        observers,
        opts,
    )
}

/// Runs `model` on the plant that `build` makes from its robots, robot `i` running `laws[i]`:
/// any [`Plant`], the crate's or one's own, through the one run loop (the same state checks,
/// divergence stop, output sampling, metrics and observers for every plant). `build` gets the
/// robots with the laws' initial state ([`Robots::law_state0`]) and the output interval.
///
/// # Panics
/// If `laws` does not hold one law per robot.
pub fn run_plant<'a, L, P, B>(
    model: &'a Model,
    laws: &'a [L],
    build: B,
    observers: &'a mut [&mut dyn Observer],
    opts: RunOptions,
) -> RunResult
where
    L: FormationLaw,
    P: Plant + 'a,
    B: FnOnce(Robots<'_>) -> P,
{
    Simulation::with_plant(model, laws, build, reborrow(observers), opts).run()
}

/// World velocity of each robot (for observers).
pub fn world_velocities(model: &Model, robots: &[RobotState]) -> Vec<Vector2<f64>> {
    robots
        .iter()
        .zip(model.robots())
        .map(|(r, m): (&RobotState, &RobotModel)| r.world_velocity(m))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::{Control, LoopState, PlantReport, Sample, StepFailure};

    fn paper(duration: f64) -> Model {
        let text = include_str!("../../assets/scenarios/paper_circle.toml");
        crate::scenario::parse(
            text,
            std::path::Path::new("paper_circle.toml"),
            crate::Overrides {
                duration_secs: Some(duration),
                ..Default::default()
            },
        )
        .expect("the paper scenario")
    }

    /// A plant that moves robot 0 by 1 m per step along x, two steps per output, and whose
    /// state turns non-finite or whose step fails at a chosen step.
    struct Walker {
        state: LoopState,
        steps: usize,
        nan_at: Option<usize>,
        fail_at: Option<usize>,
        log: Vec<String>,
    }

    impl Walker {
        fn new(m: &Model) -> Self {
            Self {
                state: robots_of(m).initial_state(),
                steps: 0,
                nan_at: None,
                fail_at: None,
                log: Vec::new(),
            }
        }
    }

    impl Plant for Walker {
        fn name(&self) -> &str {
            "walker"
        }
        fn time(&self) -> f64 {
            self.steps as f64 * 0.5
        }
        fn state(&self) -> &LoopState {
            &self.state
        }
        fn nominal_step(&self) -> f64 {
            0.5
        }
        fn before_output(&self, k: usize) -> bool {
            self.steps < 2 * k
        }
        fn step(&mut self, _control: &mut dyn Control) -> Result<(), StepFailure> {
            if self.fail_at == Some(self.steps + 1) {
                return Err(StepFailure::Integration {
                    method: "walker",
                    time: self.time(),
                    reason: "asked to".into(),
                });
            }
            self.steps += 1;
            self.state.robots[0].position.x += 1.0;
            if self.nan_at == Some(self.steps) {
                self.state.theta_hat[1].y = f64::NAN;
            }
            self.log.push(format!("step {}", self.steps));
            Ok(())
        }
        fn sample(&mut self, k: usize, _control: &mut dyn Control) -> Sample<'_> {
            self.log.push(format!("sample {k}"));
            Sample {
                state: &self.state,
                extras: PlantExtras::default(),
            }
        }
        fn finish(&mut self) -> PlantReport {
            PlantReport::default()
        }
    }

    /// Records what it sees; fails at a chosen sample.
    #[derive(Default)]
    struct Seen {
        samples: Vec<(usize, f64, f64)>,
        fail_at: Option<usize>,
    }

    impl Observer for Seen {
        fn observe(&mut self, s: &Snapshot<'_>) -> Result<(), ObserverError> {
            if self.fail_at == Some(s.index) {
                return Err("disk full".into());
            }
            self.samples.push((s.index, s.t, s.robots[0].position.x));
            Ok(())
        }
    }

    fn drive_walker(m: &Model, plant: Walker, seen: &mut Seen) -> RunResult {
        run_plant(
            m,
            m.controllers(),
            |_| plant,
            &mut [seen],
            RunOptions::default(),
        )
    }

    #[test]
    fn the_loop_steps_up_to_each_output_then_observes_it() {
        let m = paper(3.0);
        let mut seen = Seen::default();
        let r = drive_walker(&m, Walker::new(&m), &mut seen);
        assert!(r.error.is_none());
        let x0 = m.initial()[0].position.x;
        // outputs 0..=3 at 1-s intervals, two steps of 1 m before each one after the first
        let want: Vec<_> = (0..=3)
            .map(|k| (k, k as f64, x0 + 2.0 * k as f64))
            .collect();
        assert_eq!(seen.samples, want);
        assert_eq!(r.robots[0].position.x, x0 + 6.0);
        assert_eq!(r.metrics.status, crate::metrics::Status::Completed);
        assert_eq!(r.metrics.t_end_secs, 3.0);
        assert_eq!(r.metrics.dt_secs, 0.5);
    }

    #[test]
    fn a_non_finite_state_stops_the_run_at_its_step_and_nothing_later_is_observed() {
        let m = paper(3.0);
        let mut plant = Walker::new(&m);
        plant.nan_at = Some(3);
        let mut seen = Seen::default();
        let r = drive_walker(&m, plant, &mut seen);
        assert_eq!(
            r.error,
            Some(RunError::NonFinite {
                robot: 1,
                time: 1.5,
                quantity: "theta_hat[1]".into()
            })
        );
        // samples 0 and 1 were seen, sample 2 (after step 4) never
        assert_eq!(seen.samples.iter().map(|s| s.0).collect::<Vec<_>>(), [0, 1]);
        assert!(
            r.metrics
                .status
                .to_string()
                .starts_with("stopped: robot 1's theta_hat[1] became non-finite at t = 1.5 s"),
            "{}",
            r.metrics.status
        );
    }

    #[test]
    fn a_failed_step_and_a_failed_observer_are_run_errors() {
        let m = paper(3.0);
        let mut plant = Walker::new(&m);
        plant.fail_at = Some(4);
        let r = drive_walker(&m, plant, &mut Seen::default());
        assert_eq!(
            r.error,
            Some(RunError::Integration {
                method: "walker".into(),
                time: 1.5,
                reason: "asked to".into()
            })
        );
        let mut seen = Seen {
            fail_at: Some(2),
            ..Seen::default()
        };
        let r = drive_walker(&m, Walker::new(&m), &mut seen);
        assert_eq!(
            r.error,
            Some(RunError::Output {
                time: 2.0,
                message: "disk full".into()
            })
        );
        // the run stopped there: no step was taken for sample 3
        assert_eq!(r.robots[0].position.x, m.initial()[0].position.x + 4.0);
    }

    #[test]
    fn a_diverging_robot_is_stopped_with_its_speed() {
        let m = paper(3.0);
        let mut state = robots_of(&m).initial_state();
        state.robots[2].nu.x = 2.0 * limits::MAX_SPEED_MPS;
        let e = check_state(&state.robots, &state.theta_hat, 0.25).expect_err("too fast");
        assert!(
            matches!(e, RunError::Diverged { robot: 2, time: 0.25, ref quantity, .. } if quantity == "speed"),
            "{e:?}"
        );
        assert!(check_state(m.initial(), m.theta_hat0(), 0.0).is_ok());
    }

    /// Both plants through the one loop: the same output times, and the ideal plant's run of
    /// the paper scenario ends where its own steps put it.
    #[test]
    fn both_plants_give_one_sample_per_output_time() {
        let m = paper(2.0);
        for kind in PlantKind::ALL {
            let mut seen = Seen::default();
            let r = run(&m, kind, &mut [&mut seen], RunOptions::default());
            assert!(r.error.is_none(), "{kind:?}");
            let times: Vec<f64> = seen.samples.iter().map(|s| s.1).collect();
            assert_eq!(times, [0.0, 1.0, 2.0], "{kind:?}");
        }
        // the ideal plant is deterministic and its loop adds nothing: stepping it by hand
        // gives the run's final state to the bit
        let mut plant = ideal_plant(&m);
        let mut ctrl = Controllers::new(&m);
        while plant.before_output(2) {
            plant.step(&mut ctrl).expect("rk4 step");
        }
        let r = run(&m, PlantKind::Ideal, &mut [], RunOptions::default());
        assert_eq!(plant.state().robots, r.robots);
        assert_eq!(plant.time(), 2.0);
    }
}
