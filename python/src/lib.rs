//! `flotilla._flotilla`: the native part of the `flotilla` Python package (PyO3, rust-numpy).
//!
//! Thin on purpose: a scenario is loaded by [`flotilla::scenario::load_with`] / [`parse_with`]
//! with the fields set by path ([`FieldOverrides`]), a run is [`flotilla::sim::run_plant`] with the
//! scenario's own laws, exactly as `flotilla run` runs it, and what the run shows at each output
//! time is copied into flat arrays that become numpy arrays ([`outcome`]). A law written in
//! Python, and a run stepped from Python ([`Simulation`]), go through the same loop with the
//! laws of [`law`]. Everything else (the `Result` class, `to_pandas`, the metrics as a dict) is
//! Python, in `flotilla/__init__.py`.
//!
//! A run releases the GIL. On the main thread it looks for a pending signal (Ctrl-C) every
//! [`SIGNAL_EVERY`] of wall time, checked between plant steps: the plant it runs is wrapped in
//! [`Interruptible`], which only delegates, so the numbers are those of the CLI's run to the bit.
//!
//! [`parse_with`]: flotilla::scenario::parse_with

mod law;
mod outcome;

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::{Duration, Instant};

use flotilla::plant::{Control, LoopState, Plant, PlantReport, Sample, StepFailure};
use flotilla::scenario::{self, FieldOverrides, FieldValue, Model, Overrides, ScenarioError};
use flotilla::sim::{self, Observer, PlantKind, RunOptions};
use outcome::{Finished, Recorder, kind_name, parameters, result_dict};
use pyo3::exceptions::{PyOSError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};

/// How often a run on the main thread looks for a pending signal, wall time.
const SIGNAL_EVERY: Duration = Duration::from_millis(50);
/// Plant steps between two looks at the clock (an `Instant::now` per step would cost about 1%
/// of the paper scenario's step).
const STEPS_PER_CLOCK: u32 = 16;

/// A validated scenario ([`Model`]): immutable; a changed setting is a new one
/// (`with_overrides`).
#[pyclass(frozen, module = "flotilla._flotilla")]
struct Scenario {
    model: Arc<Model>,
}

#[pymethods]
impl Scenario {
    /// The scenario's name.
    #[getter]
    fn name(&self) -> &str {
        self.model.name()
    }

    /// The file it was read from (or the name given to its text).
    #[getter]
    fn source(&self) -> PathBuf {
        self.model.source().to_path_buf()
    }

    /// `unicycle` or `point_mass`.
    #[getter]
    fn kind(&self) -> &'static str {
        kind_name(self.model.kind())
    }

    /// Number of robots.
    #[getter]
    fn robots(&self) -> usize {
        self.model.len()
    }

    /// Number of estimated parameters per robot (3 for unicycles, 1 for point masses).
    #[getter]
    fn parameters(&self) -> usize {
        parameters(self.model.kind())
    }

    /// The robot of each virtual leader.
    #[getter]
    fn leader_robots(&self) -> Vec<usize> {
        self.model.leader_robots().to_vec()
    }

    /// Run length, s.
    #[getter]
    fn duration_secs(&self) -> f64 {
        self.model.duration()
    }

    /// The ideal plant's step, s.
    #[getter]
    fn dt_secs(&self) -> f64 {
        self.model.dt()
    }

    /// The physics plant's step, s.
    #[getter]
    fn physics_dt_secs(&self) -> f64 {
        self.model.physics().dt
    }

    /// Output interval, s.
    #[getter]
    fn output_every_secs(&self) -> f64 {
        self.model.output_every()
    }

    /// Number of output samples, `t = 0` included.
    #[getter]
    fn samples(&self) -> usize {
        self.model.output_count() + 1
    }

    /// The scenario with more fields set by path (a dict, as `flotilla.load` takes), validated
    /// again from the text as written, on top of the overrides it was loaded with.
    fn with_overrides(&self, py: Python<'_>, overrides: &Bound<'_, PyAny>) -> PyResult<Self> {
        // numpy values and pairs made plain by the package's own helper
        let pairs: Vec<(String, Bound<'_, PyAny>)> = py
            .import("flotilla")?
            .getattr("_pairs")?
            .call1((overrides,))?
            .extract()?;
        let fields = overrides_of(&pairs)?;
        self.model
            .with_fields(&fields)
            .map(|m| Self { model: Arc::new(m) })
            .map_err(|e| scenario_error(py, &e))
    }

    fn __repr__(&self) -> String {
        format!(
            "Scenario({:?}: {} {} robots, {} s, source {:?})",
            self.model.name(),
            self.model.len(),
            kind_name(self.model.kind()),
            self.model.duration(),
            self.model.source().display().to_string()
        )
    }
}

/// A Python value as the value of a field: bool, int, float, str, list / tuple, dict.
fn field_value(v: &Bound<'_, PyAny>, path: &str) -> PyResult<FieldValue> {
    if v.is_instance_of::<PyBool>() {
        return Ok(FieldValue::Bool(v.extract()?));
    }
    if v.is_instance_of::<PyInt>() {
        return v.extract::<i64>().map(FieldValue::Integer).map_err(|_| {
            PyValueError::new_err(format!(
                "overrides[{path:?}]: the integer {v} does not fit in 64 bits"
            ))
        });
    }
    if v.is_instance_of::<PyFloat>() {
        return Ok(FieldValue::Float(v.extract()?));
    }
    if v.is_instance_of::<PyString>() {
        return Ok(FieldValue::String(v.extract()?));
    }
    if v.is_instance_of::<PyList>() || v.is_instance_of::<PyTuple>() {
        let mut items = Vec::new();
        for (i, item) in v.try_iter()?.enumerate() {
            items.push(field_value(&item?, &format!("{path}[{i}]"))?);
        }
        return Ok(FieldValue::Array(items));
    }
    if let Ok(d) = v.cast::<PyDict>() {
        let mut table = Vec::new();
        for (k, item) in d.iter() {
            let key: String = k.extract().map_err(|_| {
                PyTypeError::new_err(format!("overrides[{path:?}]: a table's keys are strings"))
            })?;
            let value = field_value(&item, &format!("{path}.{key}"))?;
            table.push((key, value));
        }
        return Ok(FieldValue::Table(table));
    }
    Err(PyTypeError::new_err(format!(
        "overrides[{path:?}]: a field takes a bool, int, float, str, list or dict, not {}",
        v.get_type().name()?
    )))
}

fn overrides_of(pairs: &[(String, Bound<'_, PyAny>)]) -> PyResult<FieldOverrides> {
    let mut fields = FieldOverrides::default();
    for (path, v) in pairs {
        fields.set(path.clone(), field_value(v, path)?);
    }
    Ok(fields)
}

/// A refusal's file, field, line and column, and reason.
type Parts<'e> = (
    Option<&'e Path>,
    Option<&'e str>,
    Option<(usize, usize)>,
    String,
);

/// `flotilla.ScenarioError` (defined in Python, `flotilla/_errors.py`) for `e`: its message is
/// the CLI's (`flotilla check` prints `error: ` and then this), its attributes the parts.
fn scenario_error(py: Python<'_>, e: &ScenarioError) -> PyErr {
    let (file, field, line_col, reason): Parts<'_> = match e {
        ScenarioError::Io { file, reason } => (Some(file), None, None, reason.clone()),
        ScenarioError::Parse { file, message } => {
            (Some(file), None, parse_position(message), message.clone())
        }
        ScenarioError::Invalid {
            file,
            field,
            line_col,
            reason,
        } => (Some(file), Some(field), *line_col, reason.clone()),
        other => (None, None, None, other.to_string()),
    };
    let made = py
        .import("flotilla._errors")
        .and_then(|m| m.getattr("ScenarioError"))
        .and_then(|cls| {
            cls.call1((
                e.to_string(),
                file.map(Path::to_path_buf),
                field,
                line_col.map(|l| l.0),
                line_col.map(|l| l.1),
                reason,
            ))
        });
    match made {
        Ok(obj) => PyErr::from_value(obj),
        Err(err) => err,
    }
}

/// The plant named `name` (`ValueError` if none is), checked for `model`
/// (`flotilla.ScenarioError` if it cannot take the scenario's steps, as the CLI refuses it).
fn plant_for(py: Python<'_>, name: &str, model: &Model) -> PyResult<PlantKind> {
    let kind: PlantKind = name
        .parse()
        .map_err(|e: sim::UnknownPlant| PyValueError::new_err(e.to_string()))?;
    kind.check(model).map_err(|e| scenario_error(py, &e))?;
    Ok(kind)
}

/// Line and column in the TOML parser's message (`TOML parse error at line 3, column 7`).
fn parse_position(message: &str) -> Option<(usize, usize)> {
    let rest = &message[message.find("at line ")? + "at line ".len()..];
    let (line, rest) = rest.split_once(", column ")?;
    let column: String = rest.chars().take_while(char::is_ascii_digit).collect();
    Some((line.trim().parse().ok()?, column.parse().ok()?))
}

/// Reads and validates a scenario file, with fields set by path.
#[pyfunction]
fn load_file(
    py: Python<'_>,
    path: PathBuf,
    overrides: Vec<(String, Bound<'_, PyAny>)>,
) -> PyResult<Scenario> {
    let fields = overrides_of(&overrides)?;
    scenario::load_with(&path, Overrides::default(), &fields)
        .map(|m| Scenario { model: Arc::new(m) })
        .map_err(|e| scenario_error(py, &e))
}

/// Validates scenario text (`name` is the file name its messages give), with fields set by
/// path.
#[pyfunction]
fn load_text(
    py: Python<'_>,
    text: &str,
    name: PathBuf,
    overrides: Vec<(String, Bound<'_, PyAny>)>,
) -> PyResult<Scenario> {
    let fields = overrides_of(&overrides)?;
    scenario::parse_with(text, &name, Overrides::default(), &fields)
        .map(|m| Scenario { model: Arc::new(m) })
        .map_err(|e| scenario_error(py, &e))
}

/// Whether a run must stop: a signal is pending (the main thread only: Python handles signals
/// there). The handler's exception (`KeyboardInterrupt` for Ctrl-C) is kept to raise.
struct Stop {
    on_main_thread: bool,
    raised: Mutex<Option<PyErr>>,
}

impl Stop {
    fn new(py: Python<'_>) -> PyResult<Self> {
        let threading = py.import("threading")?;
        let main = threading.call_method0("main_thread")?;
        let current = threading.call_method0("current_thread")?;
        Ok(Self {
            on_main_thread: main.is(&current),
            raised: Mutex::new(None),
        })
    }

    /// Runs Python's signal handlers; true when one raised.
    fn requested(&self) -> bool {
        if !self.on_main_thread {
            return false;
        }
        match Python::attach(|py| py.check_signals()) {
            Ok(()) => false,
            Err(e) => {
                if let Ok(mut r) = self.raised.lock() {
                    *r = Some(e);
                }
                true
            }
        }
    }

    fn take(&self) -> Option<PyErr> {
        self.raised.lock().ok().and_then(|mut r| r.take())
    }
}

/// A plant that stops with [`StepFailure::Other`] when [`Stop::requested`] says so; otherwise
/// every call goes to the plant it wraps, unchanged.
struct Interruptible<'s> {
    inner: Box<dyn Plant>,
    stop: &'s Stop,
    steps: u32,
    last_look: Instant,
}

/// What [`StepFailure::Other`] says when a signal stops a run.
const INTERRUPTED: &str = "interrupted (a signal, Ctrl-C)";

impl Plant for Interruptible<'_> {
    fn name(&self) -> &str {
        self.inner.name()
    }

    fn time(&self) -> f64 {
        self.inner.time()
    }

    fn state(&self) -> &LoopState {
        self.inner.state()
    }

    fn nominal_step(&self) -> f64 {
        self.inner.nominal_step()
    }

    fn before_output(&self, k: usize) -> bool {
        self.inner.before_output(k)
    }

    fn step(&mut self, control: &mut dyn Control) -> Result<(), StepFailure> {
        self.steps = self.steps.wrapping_add(1);
        if self.steps.is_multiple_of(STEPS_PER_CLOCK) && self.last_look.elapsed() >= SIGNAL_EVERY {
            self.last_look = Instant::now();
            if self.stop.requested() {
                return Err(StepFailure::Other {
                    time: self.inner.time(),
                    reason: INTERRUPTED.into(),
                });
            }
        }
        self.inner.step(control)
    }

    fn sample(&mut self, k: usize, control: &mut dyn Control) -> Sample<'_> {
        self.inner.sample(k, control)
    }

    fn finish(&mut self) -> PlantReport {
        self.inner.finish()
    }
}

/// Runs `model` on `plant` with the scenario's laws (the paper's, or its CBF-filtered ones), as
/// `flotilla run` does, or with a law written in Python (`law`), the plant wrapped in
/// [`Interruptible`].
fn run_model(
    model: &Model,
    plant: PlantKind,
    stop: &Stop,
    extra: &mut [&mut dyn Observer],
    rec: &mut Recorder,
    law: Option<&Arc<law::Batch>>,
) -> sim::RunResult {
    let mut obs: Vec<&mut dyn Observer> = Vec::with_capacity(extra.len() + 1);
    obs.push(rec);
    for o in extra.iter_mut() {
        obs.push(&mut **o);
    }
    let build = |robots: flotilla::plant::Robots<'_>| {
        let output_every = robots.output_every;
        let inner = plant.build(model, robots);
        Interruptible {
            inner: match law {
                Some(b) => Box::new(law::Batched {
                    inner,
                    batch: Arc::clone(b),
                    output_every,
                }),
                None => inner,
            },
            stop,
            steps: 0,
            last_look: Instant::now(),
        }
    };
    if let Some(b) = law {
        let n = model.len();
        let opts = RunOptions::default();
        return match b.kind() {
            law::Kind::Force => {
                let laws: Vec<law::ForceLaw> =
                    (0..n).map(|_| law::ForceLaw(Arc::clone(b))).collect();
                sim::run_plant(model, &laws, build, &mut obs, opts)
            }
            law::Kind::Velocity => {
                let laws: Vec<_> = (0..n)
                    .map(|i| model.guarded(law::VelocityLaw(Arc::clone(b)), i))
                    .collect();
                if !b.stepped() {
                    // the first velocities, which the adapter's filter starts from
                    let mut ctrl = sim::Controllers::with_laws(model, &laws);
                    let declared = vec![0.0; ctrl.layout().continuous_len()];
                    b.prime(|f| {
                        ctrl.for_each_view(0.0, model.initial(), model.theta_hat0(), &declared, f)
                    });
                }
                sim::run_plant(model, &laws, build, &mut obs, opts)
            }
        };
    }
    // the scenario's own laws: the crate's compiled run, as the CLI runs it (`run_wrapped` is
    // not generic, so the loop and the laws are not compiled again here)
    let wrap = move |inner: Box<dyn Plant>| -> Box<dyn Plant + '_> {
        Box::new(Interruptible {
            inner,
            stop,
            steps: 0,
            last_look: Instant::now(),
        })
    };
    sim::run_wrapped(
        model,
        plant,
        Box::new(wrap),
        &mut obs,
        RunOptions::default(),
    )
}

/// Runs a scenario on a plant and returns its samples and metrics (see `flotilla.run`).
// the arguments are Python's keyword arguments, each with its default
#[allow(clippy::too_many_arguments)]
#[pyfunction]
#[pyo3(signature = (scenario, plant = "ideal", rerun = None, law = None, law_kind = "force", neighbour_velocities = false, sensing_radius = 0.0))]
fn run<'py>(
    py: Python<'py>,
    scenario: &Scenario,
    plant: &str,
    rerun: Option<PathBuf>,
    law: Option<Py<PyAny>>,
    law_kind: &str,
    neighbour_velocities: bool,
    sensing_radius: f64,
) -> PyResult<Bound<'py, PyDict>> {
    let kind = plant_for(py, plant, &scenario.model)?;
    #[cfg(not(feature = "rerun"))]
    if rerun.is_some() {
        return Err(PyValueError::new_err(
            "rerun: this flotilla was built without Rerun support (the `rerun` cargo feature of python/Cargo.toml); rebuild with it: pip install ./python --config-settings=build-args=\"--features rerun\"",
        ));
    }
    let model = Arc::clone(&scenario.model);
    let batch = match law {
        Some(f) => {
            if !f.bind(py).is_callable() {
                return Err(PyTypeError::new_err(
                    "law: must be a callable taking the views (a dict of numpy arrays)",
                ));
            }
            let law_kind = law::Kind::parse(law_kind)?;
            law::Kind::check_plant(law_kind, kind)?;
            let reads = law::reads(neighbour_velocities, sensing_radius)?;
            Some(law::Batch::new(&model, f, law_kind, reads))
        }
        None => None,
    };
    let stop = Stop::new(py)?;
    let finished = py.detach(|| {
        in_own_pool(stop.on_main_thread, || {
            run_detached(&model, kind, &stop, rerun.as_deref(), batch.as_ref())
        })
    });
    if let Some(e) = stop.take() {
        return Err(e);
    }
    if let Some(e) = batch.as_ref().and_then(|b| b.take_error()) {
        return Err(e);
    }
    let f = finished.map_err(PyValueError::new_err)?;
    result_dict(py, &model, kind, f, batch.as_ref().map(|b| b.calls()))
}

/// Runs `f`; on Python's main thread, as worker 0 of a rayon pool of that thread's own, as the
/// CLI runs on its global pool (`use_current_thread`): the parallel passes of a large formation
/// then start and end on this thread, instead of handing every pass to the global pool's
/// workers and waiting to be woken (the 1,000-robot swarm on physics took 0.25 s instead of
/// 0.18 s from Python that way). The pool has `RAYON_NUM_THREADS` threads, else one per core;
/// it is built at the main thread's first run and kept for the process's life: rayon cannot
/// release a pool that holds its builder's thread, so other threads (a user's threads, each
/// `flotilla.Simulation`'s) do not get one of their own, which would leave a pool behind for
/// every thread that ever ran; they use the global pool as before. The results are the same
/// bits either way.
fn in_own_pool<R>(main_thread: bool, f: impl FnOnce() -> R + Send) -> R
where
    R: Send,
{
    static MAIN_POOL: std::sync::OnceLock<Option<rayon::ThreadPool>> = std::sync::OnceLock::new();
    if !main_thread {
        return f();
    }
    // a pool built with `use_current_thread` belongs to the thread that built it: only the
    // main thread ever gets here (its identity does not change), so it is that thread's
    let pool = MAIN_POOL.get_or_init(|| {
        rayon::ThreadPoolBuilder::new()
            .use_current_thread()
            .build()
            .ok()
    });
    match pool {
        Some(p) => p.install(f),
        None => f(),
    }
}

/// The run, without the GIL. `Err` only for a recording that could not be started.
fn run_detached(
    model: &Model,
    kind: PlantKind,
    stop: &Stop,
    rerun: Option<&Path>,
    law: Option<&Arc<law::Batch>>,
) -> Result<Finished, String> {
    let mut rec = Recorder::new(model);
    #[cfg(feature = "rerun")]
    let (result, viewer_error) = {
        use flotilla::viewer::{Layout, Sink, Viewer};
        // written to FILE.partial and renamed once complete: an interrupted run leaves no file
        let partial = rerun.map(flotilla::internals::partial_path);
        let viewer = match &partial {
            Some(p) => Some(
                Viewer::new(Sink::Save(p.clone()), &Layout::run(model))
                    .map_err(|e| format!("rerun: {e}"))?,
            ),
            None => None,
        };
        let mut rr = viewer.as_ref().map(|v| v.observer(model, "", false));
        let mut extra: Vec<&mut dyn Observer> = Vec::new();
        if let Some(o) = rr.as_mut() {
            extra.push(o);
        }
        let result = run_model(model, kind, stop, &mut extra, &mut rec, law);
        drop(extra);
        drop(rr);
        let mut viewer_error = None;
        if let (Some(v), Some(p), Some(target)) = (viewer, &partial, rerun) {
            let interrupted = stop.raised.lock().map(|r| r.is_some()).unwrap_or(false);
            match v.finish() {
                Ok(()) if !interrupted => {
                    if let Err(e) = std::fs::rename(p, target) {
                        viewer_error = Some(format!("rerun: {}: {e}", target.display()));
                    }
                }
                Ok(()) => {
                    let _ = std::fs::remove_file(p);
                }
                Err(e) => {
                    let _ = std::fs::remove_file(p);
                    viewer_error = Some(format!("rerun: {e}"));
                }
            }
        }
        (result, viewer_error)
    };
    #[cfg(not(feature = "rerun"))]
    let _ = rerun;
    #[cfg(not(feature = "rerun"))]
    let (result, viewer_error) = (run_model(model, kind, stop, &mut [], &mut rec, law), None);
    Finished::of(rec, result, viewer_error)
}

/// A run driven step by step from Python (`flotilla.Simulation`): a thin wrapper of the core's
/// [`sim::Simulation`], which it owns. Each `step(commands)` hands the law's answer to the batch,
/// which holds it over the step ([`law::Batch::hold`]), and takes one plant step; `observe()`
/// gathers the views at the state the next step starts from. The core's simulation is built at
/// the first step, so that a law state set from the first view (the velocity adapter's filter,
/// `ξ(0) = ν_d(0)`) starts from the first commands.
#[pyclass(module = "flotilla._flotilla")]
struct Simulation {
    model: Arc<Model>,
    kind: PlantKind,
    batch: Arc<law::Batch>,
    /// Built at the first step (behind a lock only so that the object may be used from any
    /// thread: every method takes it mutably, one at a time).
    run: Mutex<Option<sim::Simulation<'static>>>,
    /// What the run's samples go to (shared with the run's observer).
    recorder: Arc<Mutex<Recorder>>,
    /// The views at the start of the next step, once asked for.
    pending: Option<Py<PyDict>>,
    finished: Option<Box<Finished>>,
    steps: u64,
}

/// The Python side's recorder, as a run's observer.
struct Recording(Arc<Mutex<Recorder>>);

impl Observer for Recording {
    fn observe(&mut self, s: &sim::Snapshot<'_>) -> Result<(), sim::ObserverError> {
        match self.0.lock() {
            Ok(mut r) => r.observe(s),
            Err(_) => Err("the recorder's lock was poisoned".into()),
        }
    }
}

impl Simulation {
    /// The laws of the batch, one per robot (a velocity law behind the scenario's filter).
    fn laws_of(&self) -> StepLaws {
        let n = self.model.len();
        match self.batch.kind() {
            law::Kind::Force => StepLaws::Force(
                (0..n)
                    .map(|_| law::ForceLaw(Arc::clone(&self.batch)))
                    .collect(),
            ),
            law::Kind::Velocity => StepLaws::Velocity(
                (0..n)
                    .map(|i| {
                        self.model
                            .guarded(law::VelocityLaw(Arc::clone(&self.batch)), i)
                    })
                    .collect(),
            ),
        }
    }

    /// The core's simulation, built from the commands held for the first step.
    fn build(&self) -> sim::Simulation<'static> {
        let kind = self.kind;
        let (model, batch) = (Arc::clone(&self.model), Arc::clone(&self.batch));
        let build = move |robots: flotilla::plant::Robots<'_>| law::Batched {
            output_every: robots.output_every,
            inner: kind.build(&model, robots),
            batch,
        };
        let observers: Vec<Box<dyn Observer>> =
            vec![Box::new(Recording(Arc::clone(&self.recorder)))];
        let (model, opts) = (Arc::clone(&self.model), RunOptions::default());
        match self.laws_of() {
            StepLaws::Force(l) => sim::Simulation::owning(model, l, build, observers, opts),
            StepLaws::Velocity(l) => sim::Simulation::owning(model, l, build, observers, opts),
        }
    }

    /// The views at the start of the next step (the run's state, or before the first step the
    /// scenario's start), as the dict a law gets; `None` once the run is over.
    fn views_now(&mut self, py: Python<'_>) -> PyResult<Option<Py<PyDict>>> {
        if self.finished.is_some() {
            return Ok(None);
        }
        if let Some(d) = &self.pending {
            return Ok(Some(d.clone_ref(py)));
        }
        let batch = Arc::clone(&self.batch);
        match self.run.get_mut().unwrap_or_else(PoisonError::into_inner) {
            Some(run) => run.views(|_, view| batch.gather(view)),
            None => {
                let m = &*self.model;
                let declared = |layout: &sim::LawLayout| vec![0.0; layout.continuous_len()];
                let mut gather =
                    |_: usize, view: &flotilla::control::LawView<'_>| batch.gather(view);
                match self.laws_of() {
                    StepLaws::Force(l) => {
                        let mut c = sim::Controllers::with_laws(m, &l);
                        let s = declared(c.layout());
                        c.for_each_view(0.0, m.initial(), m.theta_hat0(), &s, &mut gather);
                    }
                    StepLaws::Velocity(l) => {
                        let mut c = sim::Controllers::with_laws(m, &l);
                        let s = declared(c.layout());
                        c.for_each_view(0.0, m.initial(), m.theta_hat0(), &s, &mut gather);
                    }
                }
            }
        }
        let d = self.batch.gathered_views(py)?.unbind();
        self.pending = Some(d.clone_ref(py));
        Ok(Some(d))
    }

    /// Ends the run where it is and keeps its result.
    fn conclude(&mut self) -> PyResult<()> {
        let taken = self
            .run
            .get_mut()
            .unwrap_or_else(PoisonError::into_inner)
            .take();
        let run = match taken {
            Some(r) => r,
            None => self.build(),
        };
        let result = run.finish();
        let rec = self
            .recorder
            .lock()
            .map_err(|_| PyValueError::new_err("simulation: its recorder failed"))?
            .clone();
        let f = Finished::of(rec, result, None).map_err(PyValueError::new_err)?;
        self.finished = Some(Box::new(f));
        self.pending = None;
        Ok(())
    }
}

/// The laws of a stepped run, of the kind its commands are.
enum StepLaws {
    Force(Arc<[law::ForceLaw]>),
    Velocity(Arc<[flotilla::safety::Guarded<law::VelocityLaw>]>),
}

#[pymethods]
impl Simulation {
    #[new]
    #[pyo3(signature = (scenario, plant = "ideal", law_kind = "force", neighbour_velocities = false, sensing_radius = 0.0))]
    fn new(
        py: Python<'_>,
        scenario: &Scenario,
        plant: &str,
        law_kind: &str,
        neighbour_velocities: bool,
        sensing_radius: f64,
    ) -> PyResult<Self> {
        let kind = plant_for(py, plant, &scenario.model)?;
        let model = Arc::clone(&scenario.model);
        let law_kind = law::Kind::parse(law_kind)?;
        law::Kind::check_plant(law_kind, kind)?;
        let reads = law::reads(neighbour_velocities, sensing_radius)?;
        Ok(Self {
            batch: law::Batch::held(&model, law_kind, reads),
            recorder: Arc::new(Mutex::new(Recorder::new(&model))),
            model,
            kind,
            run: Mutex::new(None),
            pending: None,
            finished: None,
            steps: 0,
        })
    }

    /// The views at the start of the next step (what a law gets), or None once the run is over.
    fn observe(&mut self, py: Python<'_>) -> PyResult<Option<Py<PyDict>>> {
        self.views_now(py)
    }

    /// Holds `commands` (a law's answer) over the next step, takes it, and returns the views at
    /// the start of the step after (None once the run is over).
    fn step(
        &mut self,
        py: Python<'_>,
        commands: &Bound<'_, PyAny>,
    ) -> PyResult<Option<Py<PyDict>>> {
        if self.finished.is_some() {
            return Err(PyValueError::new_err(
                "simulation: the run is over (Simulation.done); its result is Simulation.result()",
            ));
        }
        let answers = self.batch.read_answer(py, commands)?;
        self.batch.hold(answers);
        if self.run.get_mut().map_or(true, |r| r.is_none()) {
            let built = self.build();
            *self.run.get_mut().unwrap_or_else(PoisonError::into_inner) = Some(built);
        }
        let slot = self.run.get_mut().unwrap_or_else(PoisonError::into_inner);
        let Some(run) = slot.as_mut() else {
            return Err(PyValueError::new_err(
                "simulation: its run could not be built",
            ));
        };
        let stopped = run.step().is_err();
        self.steps += 1;
        self.pending = None;
        if stopped || run.is_done() {
            self.conclude()?;
        }
        self.views_now(py)
    }

    /// Simulated time of the next step's start, s (the run's end once it is over).
    #[getter]
    fn t(&self) -> f64 {
        if self.finished.is_some() {
            return self.model.duration();
        }
        let run = self.run.lock().unwrap_or_else(PoisonError::into_inner);
        run.as_ref().map_or(0.0, |r| r.time())
    }

    /// Steps taken.
    #[getter]
    fn steps(&self) -> u64 {
        self.steps
    }

    /// Whether the run is over.
    #[getter]
    fn done(&self) -> bool {
        self.finished.is_some()
    }

    /// Ends the run where it is (a run that is over stays as it is).
    fn close(&mut self) -> PyResult<()> {
        if self.finished.is_none() {
            self.conclude()?;
        }
        Ok(())
    }

    /// The run's samples and metrics (the dict `flotilla.Result` is made from); the run must be
    /// over (`done`, or `close()` first).
    fn result<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        // kept: the result can be asked for again
        let Some(f) = self.finished.as_deref().cloned() else {
            return Err(PyValueError::new_err(
                "simulation: the run is not over; step it to its end or close() it first",
            ));
        };
        let calls = self.batch.calls();
        result_dict(py, &self.model, self.kind, f, Some(calls))
    }
}

/// Runs `work` on a thread of its own without the GIL while this one looks for Ctrl-C (on the
/// main thread): a signal raises `flag`, which `work` watches to stop, and is raised here once
/// `work` has returned. `what` names the work in the message of a panic.
fn watching<R: Send>(
    py: Python<'_>,
    flag: &sim::StopFlag,
    what: &str,
    work: impl FnOnce() -> R + Send,
) -> PyResult<R> {
    let stop = Stop::new(py)?;
    let r = py.detach(|| {
        std::thread::scope(|sc| {
            let h = sc.spawn(work);
            while !h.is_finished() {
                std::thread::sleep(SIGNAL_EVERY / 5);
                if stop.requested() {
                    flag.store(true, std::sync::atomic::Ordering::Relaxed);
                }
            }
            h.join()
        })
    });
    if let Some(e) = stop.take() {
        return Err(e);
    }
    r.map_err(|_| PyValueError::new_err(format!("{what}: its thread panicked")))
}

/// Runs a study (a study file, or its text named `name`) into `out`, as `flotilla study FILE
/// --out OUT --jobs JOBS` does; returns (runs, ran now, failed, files written).
#[pyfunction]
#[pyo3(signature = (source, is_text, name, out, jobs = 0))]
fn study(
    py: Python<'_>,
    source: &str,
    is_text: bool,
    name: PathBuf,
    out: PathBuf,
    jobs: usize,
) -> PyResult<(u64, u64, u64, Vec<PathBuf>)> {
    use flotilla::study;
    let refused = |e: study::StudyError| PyValueError::new_err(e.to_string());
    if jobs > 0 {
        study::check_jobs(jobs).map_err(refused)?;
    }
    let s = if is_text {
        study::parse(source, &name, false)
    } else {
        study::load(Path::new(source), false)
    }
    .map_err(refused)?;
    let flag = sim::StopFlag::default();
    let opts = study::StudyOptions {
        jobs,
        stop: Some(Arc::clone(&flag)),
        ..Default::default()
    };
    // a signal stops the study (runs done are kept, the run under way is discarded)
    let r = watching(py, &flag, "study", || study::run_study(&s, &out, &opts))?.map_err(refused)?;
    Ok((r.runs, r.ran, r.failed, r.files))
}

/// Compares `scenario` on `plants` (the reference first) as `flotilla compare --plants` does,
/// and writes `comparison.json`, `comparison.csv` and `comparison_<plant>.csv` (a third plant)
/// into `out`, as the CLI writes them; returns the files.
#[pyfunction]
fn compare(
    py: Python<'_>,
    scenario: &Scenario,
    plants: Vec<String>,
    out: PathBuf,
) -> PyResult<Vec<PathBuf>> {
    use flotilla::app::{self, CompareOptions};
    let plants = plants
        .iter()
        .map(|p| p.parse::<PlantKind>())
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    let model = Arc::clone(&scenario.model);
    // a signal stops the run under way after its step
    let flag = sim::StopFlag::default();
    let c = watching(py, &flag, "compare", || {
        let opts = CompareOptions {
            plants,
            stop: Some(Arc::clone(&flag)),
            ..Default::default()
        };
        app::compare(&model, opts)
    })?;
    // a refusal of the plants is the caller's (ValueError), a failed write the system's
    let c = c.map_err(|e| match e {
        app::CompareError::Refused(e) => scenario_error(py, &e),
        e => PyValueError::new_err(e.to_string()),
    })?;
    let (json, csv) = app::write_comparison(&out, &c)
        .map_err(|e| PyOSError::new_err(format!("writing to {}: {e}", out.display())))?;
    let mut files = vec![json, csv];
    files.extend(
        c.other_rows
            .iter()
            .map(|(p, _)| out.join(format!("comparison_{}.csv", p.name()))),
    );
    Ok(files)
}

/// Whether this build records to Rerun (`rerun=` of `flotilla.run`).
#[pyfunction]
fn has_rerun() -> bool {
    cfg!(feature = "rerun")
}

/// What a Rerun recording holds, per entity path: `(rows on a timeline, static rows)`, summed
/// over its chunks (the recording's own store only, not the blueprint). For the tests, which
/// compare a recording made here with the CLI's of the same run, and for a quick look at a file
/// without a viewer.
#[cfg(feature = "rerun")]
#[pyfunction]
fn recording_contents(
    py: Python<'_>,
    path: PathBuf,
) -> PyResult<std::collections::BTreeMap<String, (usize, usize)>> {
    use rerun::external::re_log_encoding::DecoderApp;
    use rerun::log::{Chunk, LogMsg};
    let fail = |e: &dyn std::fmt::Display| PyOSError::new_err(format!("{}: {e}", path.display()));
    py.detach(|| {
        let file = std::fs::File::open(&path).map_err(|e| fail(&e))?;
        let mut out = std::collections::BTreeMap::new();
        for msg in DecoderApp::decode_eager(std::io::BufReader::new(file)).map_err(|e| fail(&e))? {
            let LogMsg::ArrowMsg(store, arrow) = msg.map_err(|e| fail(&e))? else {
                continue;
            };
            if !store.is_recording() {
                continue;
            }
            let chunk = Chunk::from_arrow_msg(&arrow).map_err(|e| fail(&e))?;
            let entity = chunk.entity_path().to_string();
            let e: &mut (usize, usize) = out.entry(entity).or_default();
            if chunk.is_static() {
                e.1 += chunk.num_rows();
            } else {
                e.0 += chunk.num_rows();
            }
        }
        if out.is_empty() {
            return Err(fail(&"holds no recording (not a Rerun .rrd file?)"));
        }
        Ok(out)
    })
}

#[pymodule]
fn _flotilla(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Scenario>()?;
    m.add_class::<Simulation>()?;
    m.add_function(wrap_pyfunction!(load_file, m)?)?;
    m.add_function(wrap_pyfunction!(load_text, m)?)?;
    m.add_function(wrap_pyfunction!(run, m)?)?;
    m.add_function(wrap_pyfunction!(has_rerun, m)?)?;
    #[cfg(feature = "rerun")]
    m.add_function(wrap_pyfunction!(recording_contents, m)?)?;
    m.add_function(wrap_pyfunction!(study, m)?)?;
    m.add_function(wrap_pyfunction!(compare, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
