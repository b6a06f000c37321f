//! Laws written in Python: one call of the user's callable per evaluation of the laws, for the
//! whole formation at once (vectorised), wherever the plant evaluates them (the integrator's
//! stages on the ideal plant, each control period on physics, each output sample).
//!
//! The crate's laws are per robot ([`FormationLaw`], evaluated by `sim::Controllers` on each
//! robot's [`LawView`]). A Python law is a [`FormationLaw`] per robot too, sharing one
//! [`Batch`], and every evaluation of the laws is made twice ([`TwoPass`]): the first pass
//! only gathers every robot's view into the batch, the batch calls the callable once with
//! the views as numpy arrays, and the second pass hands each robot its row of the answer. The
//! plant is wrapped in [`Batched`], which gives its plant the two-pass control and prepares
//! the answer for the run loop's own evaluation at each output sample (the commands it
//! records). Everything around the law (the kinematic adapter (42)-(45) with (15)-(16), the
//! scenario's safety filter, the projection (16)) is the crate's, as for a Rust law.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError, RwLock};

use flotilla::adaptation::{AdaptiveLaw, Regressor, Theta};
use flotilla::control::{
    Command, FormationLaw, KinematicLaw, LawView, SensedEntry, SensedId, Velocity,
};
use flotilla::plant::{
    Control, Execution, LoopState, Plant, PlantReport, RobotState, Sample, StepFailure,
};
use flotilla::reference::LeaderState;
use flotilla::scenario::Model;
use flotilla::scenario::file::RobotKind;
use flotilla::sim::PlantKind;
use nalgebra::Vector2;
use numpy::ndarray::{ArrayD, IxDyn};
use numpy::{
    PyArray, PyArray1, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// What the callable returns: forces (with what the adaptive law needs), or velocities that the
/// crate's kinematic adapter closes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Kind {
    /// `{"force": (N, 2), "regressor": (N, 2, P), "s": (N, 2), "nu_d": (N, 2), "grad": (N, 2)}`,
    /// all but `force` optional (or the `(N, 2)` forces alone).
    Force,
    /// `(N, 2)` desired velocities `ṗ_d`, or `{"speed": (N,), "turn_rate": (N,)}` (`u_d`, `ω_d`);
    /// `"grad"` optional.
    Velocity,
}

impl Kind {
    pub(crate) fn parse(s: &str) -> PyResult<Self> {
        match s {
            "force" => Ok(Self::Force),
            "velocity" => Ok(Self::Velocity),
            other => Err(PyValueError::new_err(format!(
                "law_kind: {other:?}; it must be \"force\" (the callable returns forces) or \"velocity\" (desired velocities, closed by the adaptive layer (42)-(45))"
            ))),
        }
    }

    /// Whether `plant` can take a law of this kind: the kinematic plant moves the robots with
    /// velocities, so a force law would be called and its forces ignored.
    pub(crate) fn check_plant(self, plant: PlantKind) -> PyResult<()> {
        if self == Self::Force && plant == PlantKind::Kinematic {
            return Err(PyValueError::new_err(
                "law_kind=\"force\" on plant=\"kinematic\": the kinematic plant moves every robot with the velocity its law asks for and applies no force; give a velocity law (law_kind=\"velocity\") or run the forces on the \"ideal\" or \"physics\" plant",
            ));
        }
        Ok(())
    }
}

/// What a Python law reads beyond the views every law gets.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Reads {
    /// The neighbours' velocities (`neighbour_velocity`).
    pub(crate) velocities: bool,
    /// The radius within which other robots and obstacles are sensed (`sensed_*`), m; 0: none.
    pub(crate) sensing_radius: f64,
}

/// What a law reads, checked: `sensing_radius` must be finite and not negative.
pub(crate) fn reads(velocities: bool, sensing_radius: f64) -> PyResult<Reads> {
    if !(sensing_radius.is_finite() && sensing_radius >= 0.0) {
        return Err(PyValueError::new_err(format!(
            "sensing_radius: is {sensing_radius}; it must be a finite distance ≥ 0 m (0: nothing sensed)"
        )));
    }
    Ok(Reads {
        velocities,
        sensing_radius,
    })
}

/// One robot's view, as gathered by the first pass.
#[derive(Debug, Clone, Default)]
struct Row {
    own: [f64; 10],
    theta: Theta,
    field: [f64; 8],
    /// `(j, p_i − p_j, ṗ_j)` of each graph neighbour.
    neighbours: Vec<(usize, Vector2<f64>, Vector2<f64>)>,
    /// The robots and obstacles within the sensing radius.
    sensed: Vec<SensedEntry>,
    leader: Option<LeaderState>,
}

/// The answer for one robot.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Answer {
    command: Command,
    velocity: Velocity,
}

impl Default for Answer {
    fn default() -> Self {
        Self {
            command: Command::default(),
            velocity: Velocity::Point(Vector2::zeros()),
        }
    }
}

/// Where the answer comes from.
enum Source {
    /// A Python callable, called at every evaluation.
    Callable(Py<PyAny>),
    /// `flotilla.Simulation`: the commands the Python side handed over for the step, held over
    /// it ([`Batch::hold`]); no evaluation calls Python.
    Held,
}

/// The state shared by every robot's Python law: the gathered views, the callable and its
/// answer.
pub(crate) struct Batch {
    source: Source,
    kind: Kind,
    n: usize,
    /// Estimated parameters per robot (3 for unicycles, 1 for point masses).
    p: usize,
    reads: Reads,
    /// The scenario's adaptive law (15)-(16): a force law's `θ̂̇` from its answer.
    adaptation: AdaptiveLaw,
    /// `true` during the first pass (gathering), `false` during the second (answering).
    gathering: AtomicBool,
    t: Mutex<f64>,
    rows: Vec<Mutex<Row>>,
    answers: RwLock<Vec<Answer>>,
    /// The first error of the callable (or of its answer's shape); the run stops on it.
    error: Mutex<Option<PyErr>>,
    /// Calls made.
    calls: AtomicU64,
}

impl Batch {
    pub(crate) fn new(model: &Model, callable: Py<PyAny>, kind: Kind, reads: Reads) -> Arc<Self> {
        Self::with_source(model, Source::Callable(callable), kind, reads)
    }

    /// A batch answered through `flotilla.Simulation`: each step's commands are handed over
    /// before the step ([`Self::hold`]).
    pub(crate) fn held(model: &Model, kind: Kind, reads: Reads) -> Arc<Self> {
        Self::with_source(model, Source::Held, kind, reads)
    }

    fn with_source(model: &Model, source: Source, kind: Kind, reads: Reads) -> Arc<Self> {
        let n = model.len();
        Arc::new(Self {
            source,
            kind,
            n,
            p: match model.kind() {
                RobotKind::Unicycle => 3,
                RobotKind::PointMass => 1,
            },
            reads,
            adaptation: *model.adaptation(),
            gathering: AtomicBool::new(false),
            t: Mutex::new(0.0),
            rows: (0..n).map(|_| Mutex::new(Row::default())).collect(),
            answers: RwLock::new(vec![Answer::default(); n]),
            error: Mutex::new(None),
            calls: AtomicU64::new(0),
        })
    }

    pub(crate) fn kind(&self) -> Kind {
        self.kind
    }

    pub(crate) fn take_error(&self) -> Option<PyErr> {
        self.error.lock().ok().and_then(|mut e| e.take())
    }

    pub(crate) fn calls(&self) -> u64 {
        self.calls.load(Ordering::Relaxed)
    }

    fn failed(&self) -> bool {
        self.error.lock().map_or(true, |e| e.is_some())
    }

    /// Whether the batch is answered through `flotilla.Simulation`.
    pub(crate) fn stepped(&self) -> bool {
        matches!(self.source, Source::Held)
    }

    /// Stepped: `answers` are the commands of the next step, held over it.
    pub(crate) fn hold(&self, answers: Vec<Answer>) {
        if let Ok(mut w) = self.answers.write() {
            *w = answers;
        }
        self.calls.fetch_add(1, Ordering::Relaxed);
    }

    /// The views gathered by the last gathering pass ([`Self::gather`]), as the dict a law
    /// gets.
    pub(crate) fn gathered_views<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let rows: Vec<MutexGuard<'_, Row>> = (self.rows.iter())
            .map(|r| r.lock().unwrap_or_else(PoisonError::into_inner))
            .collect();
        let t = self.t.lock().map_or(f64::NAN, |t| *t);
        self.views(py, t, &rows)
    }

    fn gathering(&self) -> bool {
        self.gathering.load(Ordering::Acquire)
    }

    /// The passes of an evaluation: gather then answer; stepped, only the first evaluation of a
    /// step gathers (and asks), the others answer with the commands held.
    fn passes(&self) -> &'static [bool] {
        if self.stepped() {
            &[false]
        } else {
            &[true, false]
        }
    }

    /// The first pass: keeps robot `view.index`'s view.
    pub(crate) fn gather(&self, view: &LawView<'_>) {
        if view.index == 0
            && let Ok(mut t) = self.t.lock()
        {
            *t = view.time;
        }
        let Ok(mut row) = self.rows[view.index].lock() else {
            return;
        };
        let o = view.own;
        row.own = [
            o.position.x,
            o.position.y,
            o.heading,
            o.facing.x,
            o.facing.y,
            o.velocity.x,
            o.velocity.y,
            o.nu.x,
            o.nu.y,
            o.turn_rate,
        ];
        row.theta = *view.theta_hat;
        let f = view.field;
        row.field = [
            f.gradient.x,
            f.gradient.y,
            f.hessian[(0, 0)],
            f.hessian[(0, 1)],
            f.hessian[(1, 0)],
            f.hessian[(1, 1)],
            f.rate_from_others.x,
            f.rate_from_others.y,
        ];
        row.neighbours.clear();
        row.neighbours.extend(
            view.neighbours()
                .map(|nb| (nb.index, nb.relative_position, nb.velocity)),
        );
        row.leader = view.leader.copied();
        row.sensed.clear();
        let radius = self.reads.sensing_radius;
        if radius > 0.0 {
            // the view senses as far as the farthest reader of this robot (the scenario's
            // CBF filter may read farther): the law gets what lies within its own radius
            view.for_each_sensed(|e| {
                if e.distance <= radius {
                    row.sensed.push(*e);
                }
            });
        }
    }

    /// The answer pass of a force law, without the crate's pass: each robot's output
    /// (`pick` of its command) and `θ̂̇`, which are what [`ForceLaw`] in that pass would give
    /// through the crate's control, to the bit ([`FormationLaw::command`] hands out the
    /// answer, the default [`FormationLaw::estimate_rate`] is (15)-(16) on it), without
    /// building every robot's view a second time. `None` for a velocity law, whose answer is
    /// closed by the crate's adapter and filter, which read the view.
    fn answer_directly(
        &self,
        theta_hat: &[Theta],
        outs: &mut [Vector2<f64>],
        rates: &mut [Theta],
        pick: fn(&Command) -> Vector2<f64>,
    ) -> Option<()> {
        if self.kind != Kind::Force || self.failed() {
            return None;
        }
        let answers = self.answers.read().ok()?;
        for (((a, th), out), rate) in answers.iter().zip(theta_hat).zip(outs).zip(rates) {
            *out = pick(&a.command);
            *rate = self.adaptation.rate(th, &a.command.regressor, &a.command.s);
        }
        Some(())
    }

    /// One evaluation of the laws, in its passes ([`Self::passes`]): `pass` is the crate's
    /// pass over the views into `outs`, `rates` and `law_rates` (the first pass writes into
    /// them too; the second overwrites all of them), the callable called between the two. A
    /// force law's answer pass is [`Self::answer_directly`]. Returns what the last pass
    /// returned (whether it gave the outputs).
    fn evaluate(
        &self,
        theta_hat: &[Theta],
        outs: &mut [Vector2<f64>],
        rates: &mut [Theta],
        law_rates: &mut [f64],
        pick: fn(&Command) -> Vector2<f64>,
        mut pass: impl FnMut(&mut [Vector2<f64>], &mut [Theta], &mut [f64]) -> bool,
    ) -> bool {
        let mut given = false;
        for &gathering in self.passes() {
            if !gathering
                && law_rates.is_empty()
                && self.answer_directly(theta_hat, outs, rates, pick).is_some()
            {
                return true;
            }
            self.gathering.store(gathering, Ordering::Release);
            given = pass(outs, rates, law_rates);
            if gathering {
                self.call();
            }
        }
        given
    }

    /// Before a run: the callable's answer at the robots' first views (`views` hands each one
    /// to the gathering pass), so that a law state set from the first view (the velocity
    /// adapter's filter, `ξ(0) = ν_d(0)`) gets the law's first velocity, as the same law in
    /// Rust does, and not the zero of an answer not yet given.
    pub(crate) fn prime(&self, views: impl FnOnce(&mut dyn FnMut(usize, &LawView<'_>))) {
        self.gathering.store(true, Ordering::Release);
        views(&mut |_, view| self.gather(view));
        self.call();
        self.gathering.store(false, Ordering::Release);
    }

    fn answer(&self, i: usize) -> Answer {
        self.answers
            .read()
            .map_or_else(|_| Answer::default(), |a| a[i])
    }

    /// Between the passes: the callable on the gathered views, its answer kept.
    fn call(&self) {
        if self.failed() {
            return;
        }
        let Source::Callable(callable) = &self.source else {
            return;
        };
        let outcome = Python::attach(|py| -> PyResult<Vec<Answer>> {
            let rows: Vec<MutexGuard<'_, Row>> = (self.rows.iter())
                .map(|r| r.lock().unwrap_or_else(PoisonError::into_inner))
                .collect();
            let t = self.t.lock().map_or(f64::NAN, |t| *t);
            let views = self.views(py, t, &rows)?;
            drop(rows);
            let out = callable.bind(py).call1((views,))?;
            self.read_answer(py, &out)
        });
        self.calls.fetch_add(1, Ordering::Relaxed);
        match outcome {
            Ok(a) => {
                if let Ok(mut w) = self.answers.write() {
                    *w = a;
                }
            }
            Err(e) => {
                if let Ok(mut slot) = self.error.lock() {
                    slot.get_or_insert(e);
                }
            }
        }
    }

    /// The gathered views as a dict of numpy arrays (see `flotilla.run`'s `law`).
    fn views<'py, R: std::ops::Deref<Target = Row>>(
        &self,
        py: Python<'py>,
        t: f64,
        rows: &[R],
    ) -> PyResult<Bound<'py, PyDict>> {
        let (n, p) = (self.n, self.p);
        let e: usize = rows.iter().map(|r| r.neighbours.len()).sum();
        // every column filled in one pass over the rows
        let sensed: usize = rows.iter().map(|r| r.sensed.len()).sum();
        let mut c = Columns::new(n, p, e, self.reads.velocities);
        let mut s = SensedColumns::new(if self.reads.sensing_radius > 0.0 {
            sensed
        } else {
            0
        });
        for (i, r) in rows.iter().enumerate() {
            c.put(i, r, p);
            s.put(i, &r.sensed);
        }
        let d = PyDict::new(py);
        d.set_item("t", t)?;
        let put = |name: &str, shape: &[usize], v: Vec<f64>| -> PyResult<()> {
            d.set_item(name, array(py, shape, v)?)
        };
        put("position", &[n, 2], c.position)?;
        put("heading", &[n], c.heading)?;
        put("facing", &[n, 2], c.facing)?;
        put("velocity", &[n, 2], c.velocity)?;
        put("nu", &[n, 2], c.nu)?;
        put("turn_rate", &[n], c.turn_rate)?;
        put("theta_hat", &[n, p], c.theta_hat)?;
        put("field_gradient", &[n, 2], c.field_gradient)?;
        put("field_hessian", &[n, 2, 2], c.field_hessian)?;
        put("field_rate", &[n, 2], c.field_rate)?;
        // neighbours, flat: one entry per (robot, neighbour), robot by robot
        d.set_item("neighbour_robot", PyArray1::from_vec(py, c.neighbour_robot))?;
        d.set_item("neighbour_index", PyArray1::from_vec(py, c.neighbour_index))?;
        put("relative_position", &[e, 2], c.relative_position)?;
        if self.reads.velocities {
            put("neighbour_velocity", &[e, 2], c.neighbour_velocity)?;
        }
        if self.reads.sensing_radius > 0.0 {
            // sensed robots and obstacles, flat: one entry per (robot, thing sensed)
            d.set_item("sensed_robot", PyArray1::from_vec(py, s.robot))?;
            d.set_item("sensed_index", PyArray1::from_vec(py, s.index))?;
            d.set_item("sensed_is_obstacle", PyArray1::from_vec(py, s.is_obstacle))?;
            d.set_item(
                "sensed_is_neighbour",
                PyArray1::from_vec(py, s.is_neighbour),
            )?;
            put(
                "sensed_relative_position",
                &[sensed, 2],
                s.relative_position,
            )?;
            put("sensed_distance", &[sensed], s.distance)?;
            put("sensed_normal", &[sensed, 2], s.normal)?;
            put("sensed_velocity", &[sensed, 2], s.velocity)?;
        }
        // virtual leaders: zeros where `has_leader` is false
        d.set_item("has_leader", PyArray1::from_vec(py, c.has_leader))?;
        put("leader_position", &[n, 2], c.leader_position)?;
        put("leader_velocity", &[n, 2], c.leader_velocity)?;
        put("leader_accel", &[n, 2], c.leader_accel)?;
        put("leader_jerk", &[n, 2], c.leader_jerk)?;
        put("leader_heading", &[n], c.leader_heading)?;
        put("leader_speed", &[n], c.leader_speed)?;
        put("leader_speed_rate", &[n], c.leader_speed_rate)?;
        put("leader_turn_rate", &[n], c.leader_turn_rate)?;
        put("leader_turn_accel", &[n], c.leader_turn_accel)?;
        Ok(d)
    }

    /// The callable's answer, checked against the shapes it must have.
    pub(crate) fn read_answer(
        &self,
        py: Python<'_>,
        out: &Bound<'_, PyAny>,
    ) -> PyResult<Vec<Answer>> {
        let n = self.n;
        let mut answers = vec![Answer::default(); n];
        let dict = out.cast::<PyDict>().ok();
        let get = |key: &str| -> PyResult<Option<Bound<'_, PyAny>>> {
            match &dict {
                Some(d) => d.get_item(key),
                None => Ok(None),
            }
        };
        if let Some(g) = get("grad")? {
            let g = floats(py, &g, "grad", &[n, 2])?;
            for (a, v) in answers.iter_mut().zip(g.chunks_exact(2)) {
                a.command.grad = Vector2::new(v[0], v[1]);
            }
        }
        match self.kind {
            Kind::Force => {
                let force = match &dict {
                    Some(_) => get("force")?.ok_or_else(|| {
                        PyValueError::new_err(
                            "law: the answer has no \"force\"; a force law returns {\"force\": (N, 2), and optionally \"regressor\": (N, 2, P), \"s\": (N, 2), \"nu_d\": (N, 2), \"grad\": (N, 2)} or the (N, 2) forces alone",
                        )
                    })?,
                    None => out.clone(),
                };
                let f = floats(py, &force, "force", &[n, 2])?;
                for (a, v) in answers.iter_mut().zip(f.chunks_exact(2)) {
                    a.command.force = Vector2::new(v[0], v[1]);
                }
                if let Some(y) = get("regressor")? {
                    let y = floats(py, &y, "regressor", &[n, 2, self.p])?;
                    for (a, v) in answers.iter_mut().zip(y.chunks_exact(2 * self.p)) {
                        let mut r = Regressor::zeros();
                        for k in 0..self.p {
                            r[(0, k)] = v[k];
                            r[(1, k)] = v[self.p + k];
                        }
                        a.command.regressor = r;
                    }
                }
                for (key, put) in [
                    (
                        "s",
                        (|c: &mut Command, v| c.s = v) as fn(&mut Command, Vector2<f64>),
                    ),
                    ("nu_d", |c: &mut Command, v| c.nu_d = v),
                ] {
                    if let Some(x) = get(key)? {
                        let x = floats(py, &x, key, &[n, 2])?;
                        for (a, v) in answers.iter_mut().zip(x.chunks_exact(2)) {
                            put(&mut a.command, Vector2::new(v[0], v[1]));
                        }
                    }
                }
            }
            Kind::Velocity => match (&dict, get("speed")?, get("turn_rate")?) {
                (Some(_), Some(u), Some(w)) => {
                    let u = floats(py, &u, "speed", &[n])?;
                    let w = floats(py, &w, "turn_rate", &[n])?;
                    for (i, a) in answers.iter_mut().enumerate() {
                        a.velocity = Velocity::Unicycle {
                            speed: u[i],
                            turn_rate: w[i],
                        };
                    }
                }
                (Some(_), None, None) => {
                    let v = get("velocity")?.ok_or_else(|| {
                        PyValueError::new_err(
                            "law: the answer has neither \"velocity\" nor \"speed\" and \"turn_rate\"; a velocity law returns the (N, 2) desired velocities, {\"velocity\": (N, 2)} or {\"speed\": (N,), \"turn_rate\": (N,)}",
                        )
                    })?;
                    self.point_velocities(py, &v, &mut answers)?;
                }
                (Some(_), _, _) => {
                    return Err(PyValueError::new_err(
                        "law: the answer has one of \"speed\" and \"turn_rate\"; a unicycle velocity is both",
                    ));
                }
                (None, _, _) => self.point_velocities(py, out, &mut answers)?,
            },
        }
        Ok(answers)
    }

    fn point_velocities(
        &self,
        py: Python<'_>,
        v: &Bound<'_, PyAny>,
        answers: &mut [Answer],
    ) -> PyResult<()> {
        let v = floats(py, v, "velocity", &[self.n, 2])?;
        for (a, v) in answers.iter_mut().zip(v.chunks_exact(2)) {
            a.velocity = Velocity::Point(Vector2::new(v[0], v[1]));
        }
        Ok(())
    }
}

/// `v` (row-major) as a numpy array of shape `shape`, without a copy.
/// The views' arrays, row-major, before they become numpy arrays: sized once, then filled
/// robot by robot (indexed writes: no capacity check per value).
struct Columns {
    position: Vec<f64>,
    heading: Vec<f64>,
    facing: Vec<f64>,
    velocity: Vec<f64>,
    nu: Vec<f64>,
    turn_rate: Vec<f64>,
    theta_hat: Vec<f64>,
    field_gradient: Vec<f64>,
    field_hessian: Vec<f64>,
    field_rate: Vec<f64>,
    neighbour_robot: Vec<i64>,
    neighbour_index: Vec<i64>,
    relative_position: Vec<f64>,
    neighbour_velocity: Vec<f64>,
    has_leader: Vec<bool>,
    leader_position: Vec<f64>,
    leader_velocity: Vec<f64>,
    leader_accel: Vec<f64>,
    leader_jerk: Vec<f64>,
    leader_heading: Vec<f64>,
    leader_speed: Vec<f64>,
    leader_speed_rate: Vec<f64>,
    leader_turn_rate: Vec<f64>,
    leader_turn_accel: Vec<f64>,
    /// The next (robot, neighbour) pair's index.
    pair: usize,
}

impl Columns {
    /// For `n` robots, `p` parameters and `e` (robot, neighbour) pairs (`velocities`: their
    /// velocities too).
    fn new(n: usize, p: usize, e: usize, velocities: bool) -> Self {
        let z = |k: usize| vec![0.0; k];
        Self {
            position: z(2 * n),
            heading: z(n),
            facing: z(2 * n),
            velocity: z(2 * n),
            nu: z(2 * n),
            turn_rate: z(n),
            theta_hat: z(p * n),
            field_gradient: z(2 * n),
            field_hessian: z(4 * n),
            field_rate: z(2 * n),
            neighbour_robot: vec![0; e],
            neighbour_index: vec![0; e],
            relative_position: z(2 * e),
            neighbour_velocity: z(if velocities { 2 * e } else { 0 }),
            has_leader: vec![false; n],
            leader_position: z(2 * n),
            leader_velocity: z(2 * n),
            leader_accel: z(2 * n),
            leader_jerk: z(2 * n),
            leader_heading: z(n),
            leader_speed: z(n),
            leader_speed_rate: z(n),
            leader_turn_rate: z(n),
            leader_turn_accel: z(n),
            pair: 0,
        }
    }

    /// Robot `i`'s row (`p` parameters); the leader's columns stay zero without a leader.
    fn put(&mut self, i: usize, r: &Row, p: usize) {
        let o = &r.own;
        let two = |v: &mut [f64], x: f64, y: f64| {
            v[2 * i] = x;
            v[2 * i + 1] = y;
        };
        two(&mut self.position, o[0], o[1]);
        self.heading[i] = o[2];
        two(&mut self.facing, o[3], o[4]);
        two(&mut self.velocity, o[5], o[6]);
        two(&mut self.nu, o[7], o[8]);
        self.turn_rate[i] = o[9];
        self.theta_hat[p * i..p * (i + 1)].copy_from_slice(&r.theta.as_slice()[..p]);
        two(&mut self.field_gradient, r.field[0], r.field[1]);
        self.field_hessian[4 * i..4 * (i + 1)].copy_from_slice(&r.field[2..6]);
        two(&mut self.field_rate, r.field[6], r.field[7]);
        let velocities = !self.neighbour_velocity.is_empty();
        for (j, z, v) in &r.neighbours {
            let k = self.pair;
            self.neighbour_robot[k] = i as i64;
            self.neighbour_index[k] = *j as i64;
            self.relative_position[2 * k] = z.x;
            self.relative_position[2 * k + 1] = z.y;
            if velocities {
                self.neighbour_velocity[2 * k] = v.x;
                self.neighbour_velocity[2 * k + 1] = v.y;
            }
            self.pair += 1;
        }
        if let Some(l) = &r.leader {
            self.has_leader[i] = true;
            two(&mut self.leader_position, l.position.x, l.position.y);
            two(&mut self.leader_velocity, l.velocity.x, l.velocity.y);
            two(&mut self.leader_accel, l.accel.x, l.accel.y);
            two(&mut self.leader_jerk, l.jerk.x, l.jerk.y);
            self.leader_heading[i] = l.heading;
            self.leader_speed[i] = l.speed;
            self.leader_speed_rate[i] = l.speed_rate;
            self.leader_turn_rate[i] = l.turn_rate;
            self.leader_turn_accel[i] = l.turn_accel;
        }
    }
}

/// The sensed entries of every robot, flat, robot by robot (see `flotilla.run`'s `law`).
struct SensedColumns {
    robot: Vec<i64>,
    index: Vec<i64>,
    is_obstacle: Vec<bool>,
    is_neighbour: Vec<bool>,
    relative_position: Vec<f64>,
    distance: Vec<f64>,
    normal: Vec<f64>,
    velocity: Vec<f64>,
}

impl SensedColumns {
    fn new(entries: usize) -> Self {
        Self {
            robot: Vec::with_capacity(entries),
            index: Vec::with_capacity(entries),
            is_obstacle: Vec::with_capacity(entries),
            is_neighbour: Vec::with_capacity(entries),
            relative_position: Vec::with_capacity(2 * entries),
            distance: Vec::with_capacity(entries),
            normal: Vec::with_capacity(2 * entries),
            velocity: Vec::with_capacity(2 * entries),
        }
    }

    /// Robot `i`'s entries.
    fn put(&mut self, i: usize, sensed: &[SensedEntry]) {
        for e in sensed {
            let (index, obstacle) = match e.id {
                SensedId::Robot(j) => (j, false),
                SensedId::Obstacle(k) => (k, true),
            };
            self.robot.push(i as i64);
            self.index.push(index as i64);
            self.is_obstacle.push(obstacle);
            self.is_neighbour.push(e.neighbour);
            let z = e.relative_position;
            self.relative_position.extend_from_slice(&[z.x, z.y]);
            self.distance.push(e.distance);
            self.normal.extend_from_slice(&[e.normal.x, e.normal.y]);
            self.velocity
                .extend_from_slice(&[e.velocity.x, e.velocity.y]);
        }
    }
}

fn array<'py>(
    py: Python<'py>,
    shape: &[usize],
    v: Vec<f64>,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let a = ArrayD::from_shape_vec(IxDyn(shape), v)
        .map_err(|e| PyValueError::new_err(format!("law: views: {e}")))?;
    Ok(PyArray::from_owned_array(py, a))
}

/// `x` as float64 numbers of shape `shape`, row-major (any array-like numpy can read).
fn floats(py: Python<'_>, x: &Bound<'_, PyAny>, name: &str, shape: &[usize]) -> PyResult<Vec<f64>> {
    let arr: PyReadonlyArrayDyn<'_, f64> = match x.extract() {
        Ok(a) => a,
        Err(_) => {
            let np = py.import("numpy")?;
            let a = np.call_method1("asarray", (x, "float64")).map_err(|e| {
                PyTypeError::new_err(format!("law: \"{name}\" is not an array of numbers ({e})"))
            })?;
            a.cast_into::<PyArrayDyn<f64>>()?.readonly()
        }
    };
    if arr.shape() != shape {
        return Err(PyValueError::new_err(format!(
            "law: \"{name}\" has shape {}; it must be {}",
            tuple(arr.shape()),
            tuple(shape)
        )));
    }
    Ok(match arr.as_slice() {
        Ok(contiguous) => contiguous.to_vec(),
        Err(_) => arr.as_array().iter().copied().collect(),
    })
}

/// A shape as Python writes it: `(3, 2)`, `(3,)`.
fn tuple(shape: &[usize]) -> String {
    match shape {
        [one] => format!("({one},)"),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(usize::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

/// Robot `i`'s Python law returning forces.
pub(crate) struct ForceLaw(pub(crate) Arc<Batch>);

impl FormationLaw for ForceLaw {
    fn reads_neighbour_velocities(&self) -> bool {
        self.0.reads.velocities
    }

    fn sensing_radius(&self) -> f64 {
        self.0.reads.sensing_radius
    }

    /// Every evaluation gathers this robot's view for the batch, or hands out its answer: the
    /// control pass must call the law each time.
    fn is_function_of_view(&self) -> bool {
        false
    }

    fn command(&self, view: &LawView<'_>, _state_rate: &mut [f64]) -> Command {
        if self.0.gathering() {
            self.0.gather(view);
            return Command::default();
        }
        self.0.answer(view.index).command
    }
}

/// Robot `i`'s Python law returning velocities (closed by the crate's adapter).
pub(crate) struct VelocityLaw(pub(crate) Arc<Batch>);

impl KinematicLaw for VelocityLaw {
    fn reads_neighbour_velocities(&self) -> bool {
        self.0.reads.velocities
    }

    fn sensing_radius(&self) -> f64 {
        self.0.reads.sensing_radius
    }

    /// Every evaluation gathers this robot's view for the batch, or hands out its answer: the
    /// control pass must call the law each time.
    fn is_function_of_view(&self) -> bool {
        false
    }

    fn velocity(&self, view: &LawView<'_>) -> Velocity {
        self.velocity_and_gradient(view).0
    }

    fn velocity_and_gradient(&self, view: &LawView<'_>) -> (Velocity, Option<Vector2<f64>>) {
        if self.0.gathering() {
            self.0.gather(view);
            return (Velocity::Point(Vector2::zeros()), None);
        }
        let a = self.0.answer(view.index);
        let g = a.command.grad;
        (a.velocity, (!g.x.is_nan()).then_some(g))
    }
}

/// The control a [`Batched`] plant hands its plant: each evaluation twice around one call.
struct TwoPass<'c> {
    inner: &'c mut dyn Control,
    batch: &'c Batch,
}

impl Control for TwoPass<'_> {
    fn forces(
        &mut self,
        t: f64,
        robots: &[RobotState],
        facing: &[Vector2<f64>],
        theta_hat: &[Theta],
        law_state: &[f64],
        forces: &mut [Vector2<f64>],
        rates: &mut [Theta],
        law_rates: &mut [f64],
        exec: Execution,
    ) {
        let Self { inner, batch } = self;
        batch.evaluate(
            theta_hat,
            forces,
            rates,
            law_rates,
            |c| c.force,
            |f, r, lr| {
                inner.forces(t, robots, facing, theta_hat, law_state, f, r, lr, exec);
                true
            },
        );
    }

    fn desired_velocities(
        &mut self,
        t: f64,
        robots: &[RobotState],
        facing: &[Vector2<f64>],
        theta_hat: &[Theta],
        law_state: &[f64],
        nu_d: &mut [Vector2<f64>],
        rates: &mut [Theta],
        law_rates: &mut [f64],
        exec: Execution,
    ) -> bool {
        let Self { inner, batch } = self;
        batch.evaluate(
            theta_hat,
            nu_d,
            rates,
            law_rates,
            |c| c.nu_d,
            |v, r, lr| {
                inner.desired_velocities(t, robots, facing, theta_hat, law_state, v, r, lr, exec)
            },
        )
    }

    fn sample_period(&self) -> Option<f64> {
        self.inner.sample_period()
    }

    fn project_state(&self, theta_hat: &mut [Theta], law_state: &mut [f64]) -> bool {
        self.inner.project_state(theta_hat, law_state)
    }

    fn update_sampled(
        &mut self,
        t: f64,
        robots: &[RobotState],
        facing: &[Vector2<f64>],
        theta_hat: &[Theta],
        law_state: &[f64],
    ) {
        self.inner
            .update_sampled(t, robots, facing, theta_hat, law_state);
    }
}

/// A plant whose control is made [`TwoPass`]; a failed call of the law stops the run.
pub(crate) struct Batched {
    pub(crate) inner: Box<dyn Plant>,
    pub(crate) batch: Arc<Batch>,
    pub(crate) output_every: f64,
}

/// What [`StepFailure::Other`] says when the law raised.
pub(crate) const LAW_FAILED: &str = "the Python law raised an exception";

impl Plant for Batched {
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
        let out = self.inner.step(&mut TwoPass {
            inner: control,
            batch: &self.batch,
        });
        if self.batch.failed() {
            return Err(StepFailure::Other {
                time: self.inner.time(),
                reason: LAW_FAILED.into(),
            });
        }
        out
    }

    fn sample(&mut self, k: usize, control: &mut dyn Control) -> Sample<'_> {
        let Self {
            inner,
            batch,
            output_every,
        } = self;
        let s = inner.sample(
            k,
            &mut TwoPass {
                inner: &mut *control,
                batch,
            },
        );
        if batch.stepped() {
            // the commands held over the last step are what the run loop records here
            return s;
        }
        // the run loop evaluates the laws at this state next (the commands it records): the
        // answer for it, from a first pass at the same state and time
        let st = s.state;
        let facing: Vec<Vector2<f64>> = st
            .robots
            .iter()
            .map(|r| {
                let (sin, cos) = r.heading.sin_cos();
                Vector2::new(cos, sin)
            })
            .collect();
        let n = st.robots.len();
        let (mut f, mut r) = (vec![Vector2::zeros(); n], vec![Theta::zeros(); n]);
        let mut lr = vec![0.0; st.law_state.len()];
        batch.gathering.store(true, Ordering::Release);
        control.forces(
            k as f64 * *output_every,
            &st.robots,
            &facing,
            &st.theta_hat,
            &st.law_state,
            &mut f,
            &mut r,
            &mut lr,
            Execution::Pool,
        );
        batch.call();
        batch.gathering.store(false, Ordering::Release);
        s
    }

    fn finish(&mut self) -> PlantReport {
        self.inner.finish()
    }
}
