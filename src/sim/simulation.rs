//! [`Simulation`]: a run you can step. It owns the one mutable state of a run (the plant with
//! the robots, `θ̂` and the laws' continuous state; the controllers with the laws' sampled
//! state; the metrics gathered so far) and the run's schedule, which it writes once for every
//! plant:
//!
//! ```text
//! Simulation::step():
//!     observe   every output sample k · output_every that the state has reached
//!               (t = 0 first): the commands at it, the metrics, every observer
//!     advance   one plant step (Plant::step: the plant evaluates the laws where it needs them)
//!     stop      if RunOptions::stop is raised
//!     check     the state finite and within limits (else RunError, stop), and its
//!               every-step extremes into the metrics
//!     observe   every output sample reached by the step
//! ```
//!
//! [`crate::sim::run`] and every other entry point (the CLI, studies, `compare`, the Python
//! package) is `Simulation::run`: the loop above until the last output sample, then
//! [`Simulation::finish`]. Stepping by hand gives the same numbers to the bit, however the
//! steps are grouped ([`Simulation::step`], [`Simulation::advance_to`]).

use std::time::Instant;

use crate::adaptation::Theta;
use crate::control::{Command, FormationLaw, LawView};
use crate::control_pass::{Controllers, LawSample};
use crate::metrics::MetricsAccumulator;
use crate::parallel::PARALLEL_MIN_ROBOTS;
use crate::plant::{LoopState, Plant, Robots, StepFailure};
use crate::reference::LeaderState;
use crate::scenario::{Model, limits};

use super::{
    Observer, PlantKind, RunError, RunOptions, RunResult, Snapshot, check_law_state, check_state,
    robots_of,
};

/// A run of a [`Model`] that the caller steps: built from the model, a plant and the laws,
/// advanced by [`Self::step`] or [`Self::advance_to`] (or to its end by [`Self::run`]), read
/// between steps ([`Self::state`], [`Self::views`], [`Self::leaders`]), and closed by
/// [`Self::finish`] into the same [`RunResult`] as [`crate::sim::run`]'s.
///
/// The paper's scenario stepped a second at a time, then to its end: the same final state, to
/// the bit, as one call of [`crate::sim::run`].
///
/// ```
/// use flotilla::sim::{self, PlantKind, Simulation};
/// let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scenarios/paper_circle.toml");
/// let model = flotilla::load(&path, flotilla::Overrides { duration_secs: Some(3.0), ..Default::default() })?;
/// let mut sim = Simulation::new(&model, PlantKind::Physics);
/// while !sim.is_done() {
///     sim.advance_to(sim.time() + 1.0)?;
///     // every robot's view, as its law sees it now
///     let mut nearest = f64::INFINITY;
///     sim.views(|_, view| {
///         for nb in view.neighbours() {
///             nearest = nearest.min(nb.relative_position.norm());
///         }
///     });
///     assert!(nearest > 0.2, "t = {}: {nearest}", sim.time());
/// }
/// let stepped = sim.finish();
/// let whole = sim::run(&model, PlantKind::Physics, &mut [], Default::default());
/// assert_eq!(stepped.robots, whole.robots);
/// assert_eq!(stepped.theta_hat, whole.theta_hat);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub struct Simulation<'a> {
    core: Box<dyn Stepper + 'a>,
}

/// What a [`Simulation`] is, whatever its laws' type and its plant: the loop is compiled for
/// each pair, and called through this.
trait Stepper: Send {
    fn step(&mut self) -> Result<(), RunError>;
    fn run_to_end(&mut self);
    fn is_done(&self) -> bool;
    fn time(&self) -> f64;
    fn state(&self) -> &LoopState;
    fn sampled(&self) -> &[f64];
    fn leaders(&self) -> &[LeaderState];
    fn views(&mut self, f: &mut dyn FnMut(usize, &LawView<'_>));
    fn finish(self: Box<Self>) -> RunResult;
}

impl<'a> Simulation<'a> {
    /// `model` on `plant` with the scenario's own laws (the paper's, or its kinematic part
    /// behind the scenario's `[safety]` filter), as [`crate::sim::run`] runs it.
    pub fn new(model: &'a Model, plant: PlantKind) -> Self {
        Self::wrapped(
            model,
            plant,
            Box::new(|p| p),
            Vec::new(),
            RunOptions::default(),
        )
    }

    /// [`Self::new`] with the plant wrapped, observers and options: the crate's own compiled
    /// loop and laws whatever crate calls it ([`crate::sim::run_wrapped`]).
    pub fn wrapped(
        model: &'a Model,
        plant: PlantKind,
        wrap: super::PlantWrapper<'a>,
        observers: Vec<&'a mut dyn Observer>,
        opts: RunOptions,
    ) -> Self {
        let build = |robots: Robots<'_>| wrap(plant.build(model, robots));
        match model.filtered_laws() {
            Some(laws) => Self::with_plant(model, laws, build, observers, opts),
            None => Self::with_plant(model, model.controllers(), build, observers, opts),
        }
    }

    /// `model` on `plant`, robot `i` running `laws[i]` (as [`crate::sim::run_with_laws`]).
    ///
    /// # Panics
    /// If `laws` does not hold one law per robot.
    pub fn with_laws<L: FormationLaw>(model: &'a Model, laws: &'a [L], plant: PlantKind) -> Self {
        Self::with_plant(
            model,
            laws,
            |robots| plant.build(model, robots),
            Vec::new(),
            RunOptions::default(),
        )
    }

    /// `model` on the plant that `build` makes from its robots (with the laws' initial state),
    /// robot `i` running `laws[i]`, shown to `observers` at every output sample (as
    /// [`crate::sim::run_plant`]).
    ///
    /// # Panics
    /// If `laws` does not hold one law per robot.
    pub fn with_plant<L, P, B>(
        model: &'a Model,
        laws: &'a [L],
        build: B,
        observers: Vec<&'a mut dyn Observer>,
        opts: RunOptions,
    ) -> Self
    where
        L: FormationLaw,
        P: Plant + 'a,
        B: FnOnce(Robots<'_>) -> P,
    {
        let observers = (observers.into_iter())
            .map(|o| Box::new(o) as Box<dyn Observer + 'a>)
            .collect();
        Self::of(
            model,
            Controllers::with_laws(model, laws),
            build,
            observers,
            opts,
        )
    }

    /// A simulation that owns its run, so that it can be kept (`'static`): `model` and `laws`
    /// shared, the plant that `build` makes, observers of its own; otherwise as
    /// [`Self::with_plant`]. The Python package's `flotilla.Simulation` is one.
    ///
    /// # Panics
    /// If `laws` does not hold one law per robot.
    pub fn owning<L, P, B>(
        model: std::sync::Arc<Model>,
        laws: std::sync::Arc<[L]>,
        build: B,
        observers: Vec<Box<dyn Observer>>,
        opts: RunOptions,
    ) -> Simulation<'static>
    where
        L: FormationLaw + 'static,
        P: Plant + 'static,
        B: FnOnce(Robots<'_>) -> P,
    {
        let ctrl = Controllers::sharing(std::sync::Arc::clone(&model), laws);
        Simulation::of(&model, ctrl, build, observers, opts)
    }

    fn of<L, P, B>(
        model: &Model,
        ctrl: Controllers<'a, L>,
        build: B,
        observers: Vec<Box<dyn Observer + 'a>>,
        opts: RunOptions,
    ) -> Self
    where
        L: FormationLaw,
        P: Plant + 'a,
        B: FnOnce(Robots<'_>) -> P,
    {
        let started = Instant::now();
        let mut ctrl = ctrl.parallel_from(opts.parallel_from.unwrap_or(PARALLEL_MIN_ROBOTS));
        let law0 = ctrl.initial_law_state(model.initial(), model.theta_hat0());
        let plant = build(Robots {
            law_state0: &law0,
            ..robots_of(model)
        });
        let n = model.len();
        let law_len = ctrl.layout().continuous_len();
        // a plant whose step the scenario's budget does not allow (a door checks the crate's
        // plants before anything is written: PlantKind::check) runs no step
        let error = limits::step_budget(model.duration(), plant.nominal_step(), n).map(|why| {
            RunError::Plant {
                plant: plant.name().to_string(),
                time: 0.0,
                reason: format!(
                    "refused before its first step: its step of {} s {why}",
                    plant.nominal_step()
                ),
            }
        });
        Self {
            core: Box::new(Run {
                acc: MetricsAccumulator::new(model, plant.name(), plant.nominal_step()),
                output_every: model.output_every(),
                plant,
                ctrl,
                observers,
                opts,
                cmds: vec![Command::default(); n],
                rates: vec![Theta::zeros(); n],
                law_rates: vec![0.0; law_len],
                next_output: 0,
                last_output: model.output_count(),
                error,
                started,
            }),
        }
    }

    /// One step of the plant (its own unit: an RK4 step, an accepted step of an error-controlled
    /// pair, a control period of the physics plant, a step of the kinematic plant), with the
    /// output samples before and after it shown to the metrics and observers. Once the last
    /// output sample is seen, or the run has stopped, it does nothing.
    ///
    /// # Errors
    /// Why the run stopped at this step (the same error [`Self::finish`] reports).
    pub fn step(&mut self) -> Result<(), RunError> {
        self.core.step()
    }

    /// Steps until the plant's time reaches `t` (s), or the run ends. A step is the plant's
    /// own: the state lands on `t` when `t` is a multiple of the plant's step (every output
    /// time is), otherwise on the first step end after it.
    ///
    /// # Errors
    /// Why the run stopped on the way.
    pub fn advance_to(&mut self, t: f64) -> Result<(), RunError> {
        while !self.core.is_done() && self.core.time() < t {
            self.core.step()?;
        }
        Ok(())
    }

    /// Steps to the end of the run and gives its result (as [`crate::sim::run`]): the same
    /// steps and samples as [`Self::step`] until [`Self::is_done`].
    pub fn run(mut self) -> RunResult {
        self.core.run_to_end();
        self.finish()
    }

    /// Whether the run is over: its last output sample seen, or stopped by an error.
    pub fn is_done(&self) -> bool {
        self.core.is_done()
    }

    /// Time of [`Self::state`], s.
    pub fn time(&self) -> f64 {
        self.core.time()
    }

    /// The robots, `θ̂` and the laws' continuous state at [`Self::time`].
    pub fn state(&self) -> &LoopState {
        self.core.state()
    }

    /// The laws' sampled state (flat, as [`crate::sim::LawLayout`] lays it out).
    pub fn law_sampled(&self) -> &[f64] {
        self.core.sampled()
    }

    /// The virtual leaders where the laws last evaluated them.
    pub fn leaders(&self) -> &[LeaderState] {
        self.core.leaders()
    }

    /// Calls `f(i, view)` with every robot's view at [`Self::state`], as its law would see it
    /// there (its own state, its neighbours, its leader, what it senses); the state does not
    /// change.
    pub fn views(&mut self, mut f: impl FnMut(usize, &LawView<'_>)) {
        self.core.views(&mut f)
    }

    /// The result: the metrics, the final state, and why the run stopped if it did. A run
    /// finished before its end shows the output samples its state has reached and reports
    /// [`RunError::Closed`] at its time.
    pub fn finish(self) -> RunResult {
        self.core.finish()
    }
}

/// A run of laws `L` on plant `P` (see [`Simulation`]).
struct Run<'a, L: FormationLaw, P> {
    /// Time between output samples, s.
    output_every: f64,
    plant: P,
    ctrl: Controllers<'a, L>,
    observers: Vec<Box<dyn Observer + 'a>>,
    opts: RunOptions,
    acc: MetricsAccumulator,
    cmds: Vec<Command>,
    rates: Vec<Theta>,
    law_rates: Vec<f64>,
    /// The output sample seen next (`last_output + 1` once every one is seen).
    next_output: usize,
    /// The index of the run's last output sample (`Model::output_count`).
    last_output: usize,
    error: Option<RunError>,
    started: Instant,
}

impl<L: FormationLaw, P: Plant> Run<'_, L, P> {
    /// Shows every output sample the state has reached to the metrics and observers.
    fn observe_due(&mut self) -> Result<(), RunError> {
        let last = self.last_output;
        while self.next_output <= last && !self.plant.before_output(self.next_output) {
            let k = self.next_output;
            self.next_output += 1;
            self.observe(k)?;
        }
        Ok(())
    }

    /// Output sample `k`: the commands at it, the metrics, every observer, the progress.
    fn observe(&mut self, k: usize) -> Result<(), RunError> {
        let t = k as f64 * self.output_every;
        let Self {
            plant,
            ctrl,
            observers,
            acc,
            cmds,
            rates,
            law_rates,
            ..
        } = self;
        let sample = plant.sample(k, ctrl);
        let state = sample.state;
        ctrl.evaluate_with_state(
            t,
            &state.robots,
            &state.theta_hat,
            &state.law_state,
            cmds,
            rates,
            law_rates,
        );
        acc.observe(t, &state.robots, &state.theta_hat, ctrl.leaders());
        let snap = Snapshot {
            t,
            index: k,
            robots: &state.robots,
            theta_hat: &state.theta_hat,
            leaders: ctrl.leaders(),
            commands: cmds,
            plant: sample.extras,
            law: LawSample {
                layout: (!ctrl.layout().is_empty()).then(|| ctrl.layout()),
                continuous: &state.law_state,
                sampled: ctrl.sampled(),
            },
        };
        for o in observers.iter_mut() {
            o.observe(&snap).map_err(|e| RunError::Output {
                time: t,
                message: e.to_string(),
            })?;
        }
        if k > 0
            && let Some(tick) = &self.opts.progress
        {
            tick();
        }
        Ok(())
    }

    /// One plant step, the stop flag, and the checks of its state.
    fn advance(&mut self) -> Result<(), RunError> {
        self.plant.step(&mut self.ctrl).map_err(|f| match f {
            StepFailure::Integration {
                method,
                time,
                reason,
            } => RunError::Integration {
                method: method.to_string(),
                time,
                reason,
            },
            StepFailure::Unresolved { time, reason } => RunError::Unresolved { time, reason },
            StepFailure::NonFinite {
                robot,
                time,
                quantity,
            } => RunError::NonFinite {
                robot,
                time,
                quantity,
            },
            StepFailure::Other { time, reason } => RunError::Plant {
                plant: self.plant.name().to_string(),
                time,
                reason,
            },
        })?;
        if let Some(stop) = &self.opts.stop
            && stop.load(std::sync::atomic::Ordering::Relaxed)
        {
            return Err(RunError::Interrupted {
                time: self.plant.time(),
            });
        }
        // finiteness (and scale), then the every-step extremes
        let state = self.plant.state();
        let time = self.plant.time();
        check_state(&state.robots, &state.theta_hat, time)
            .and_then(|()| check_law_state(self.ctrl.layout(), &state.law_state, time))?;
        self.acc.observe_step(&state.robots, &state.theta_hat, None);
        Ok(())
    }

    /// Every output sample from the next one to the last, each after the steps up to it.
    fn drive(&mut self) -> Result<(), RunError> {
        for k in self.next_output..=self.last_output {
            while self.plant.before_output(k) {
                self.advance()?;
            }
            self.next_output = k + 1;
            self.observe(k)?;
        }
        Ok(())
    }

    /// Keeps the first error that stopped the run.
    fn stopped(&mut self, r: Result<(), RunError>) -> Result<(), RunError> {
        if let Err(e) = &r {
            self.error = Some(e.clone());
        }
        r
    }
}

impl<L: FormationLaw, P: Plant> Stepper for Run<'_, L, P> {
    fn step(&mut self) -> Result<(), RunError> {
        if let Some(e) = &self.error {
            return Err(e.clone());
        }
        let r = self.observe_due();
        self.stopped(r)?;
        if self.next_output > self.last_output {
            return Ok(());
        }
        let r = self.advance().and_then(|()| self.observe_due());
        self.stopped(r)
    }

    fn run_to_end(&mut self) {
        if self.error.is_none() {
            let r = self.drive();
            let _ = self.stopped(r);
        }
    }

    fn is_done(&self) -> bool {
        self.error.is_some() || self.next_output > self.last_output
    }

    fn time(&self) -> f64 {
        self.plant.time()
    }

    fn state(&self) -> &LoopState {
        self.plant.state()
    }

    fn sampled(&self) -> &[f64] {
        self.ctrl.sampled()
    }

    fn leaders(&self) -> &[LeaderState] {
        self.ctrl.leaders()
    }

    fn views(&mut self, f: &mut dyn FnMut(usize, &LawView<'_>)) {
        let state = self.plant.state();
        self.ctrl.for_each_view(
            self.plant.time(),
            &state.robots,
            &state.theta_hat,
            &state.law_state,
            f,
        );
    }

    fn finish(self: Box<Self>) -> RunResult {
        let mut run = *self;
        if run.error.is_none() {
            // the samples the state has reached (`t = 0` of a simulation never stepped)
            let r = run.observe_due();
            let _ = run.stopped(r);
        }
        if !run.is_done() {
            run.error = Some(RunError::Closed {
                time: run.plant.time(),
            });
        }
        let report = run.plant.finish();
        let state = run.plant.state().clone();
        run.acc.absorb(&report);
        run.acc.absorb_laws(run.ctrl.layout(), run.ctrl.sampled());
        if let Some(e) = &run.error {
            run.acc.stopped(&e.to_string());
        }
        let mut metrics = run.acc.finish();
        metrics.wall_time_secs = run.started.elapsed().as_secs_f64();
        RunResult {
            metrics,
            robots: state.robots,
            theta_hat: state.theta_hat,
            law_state: state.law_state,
            law_sampled: run.ctrl.sampled().to_vec(),
            error: run.error,
        }
    }
}
