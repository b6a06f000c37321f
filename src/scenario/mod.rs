//! Scenarios: the TOML file ([`file`](mod@file)) and the validated, immutable [`Model`] built from it.
//!
//! Validation happens once, here. Every refusal names the file, the field path
//! (`robots[2].pose`), the TOML line and column where the field is, and the reason. After
//! validation the math is infallible except for non-finite checks during a run.
//!
//! A `[formation]` ([`file::FormationSection`]) stands for the `[[robots]]`, `[graph]` and
//! `[[leaders]]` it generates: they are built first and then go through the same checks as if
//! they had been written out; the model keeps the file as written.

mod diagnostics;
pub mod file;
mod formation;
mod lattice;
pub mod limits;
pub(crate) mod paths;
mod read;
mod references;
#[cfg(test)]
mod tests;
mod validate;

use std::path::{Path, PathBuf};

use nalgebra::Vector2;

use crate::adaptation::{AdaptiveLaw, Theta};
use crate::control::RobotController;
use crate::graph::Graph;
pub(crate) use crate::plant::PhysicsConfig;
use crate::plant::ode::{Pair, Tolerance};
use crate::plant::{RobotModel, RobotState};
use crate::potential::PairPotential;
use crate::reference::VirtualLeaders;
use crate::shape::{BodyShape, Obstacle};
pub(crate) use crate::world::Avoidance;
use diagnostics::{BadNumber, Ctx, find_non_finite, line_col, serde_error, syntax_message};
pub(crate) use file::{IntegratorName, RobotKind, ScenarioFile};
pub use formation::{
    DEFAULT_NEIGHBOUR_RADIUS, DEFAULT_SQUARE_NEIGHBOUR_RADIUS, MAX_FORMATION_ROBOTS,
};
pub use lattice::lattice;
pub use paths::{FieldOverrides, FieldValue};
pub use read::{ReadError, decode_utf8, read_limited, read_limited_to};

/// Which of a scenario's steps a plant takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Step {
    /// `simulation.dt_secs`: the ideal plant's (RK4's, or the bound on an error-controlled
    /// pair's step count) and the kinematic plant's.
    Simulation,
    /// `physics.dt_secs`: Rapier's.
    Physics,
}

/// The refusal of each step's count ([`Model::check_step`]).
#[derive(Debug, Clone, Default, PartialEq)]
struct StepBudgets {
    simulation: Option<ScenarioError>,
    physics: Option<ScenarioError>,
}

/// Default robot collision disc radius, m (spec §2).
pub const DEFAULT_RADIUS: f64 = 0.125;
/// Largest accepted step, s: beyond this RK4 on these dynamics is meaningless.
pub const MAX_DT: f64 = 0.1;
/// Largest accepted number of steps in one run.
pub const MAX_STEPS: f64 = 2e9;
/// Largest accepted duration, s (about 116 days).
pub const MAX_DURATION: f64 = 1e7;
/// Relative tolerance for "a whole multiple of" between time settings.
const MULTIPLE_TOL: f64 = 1e-9;
/// Default `rtol` of the error-controlled integrators.
pub const DEFAULT_RTOL: f64 = 1e-6;
/// Accepted `rtol`: below 1e-13 the rounding of the steps themselves (about 1e-16 relative,
/// times the steps taken) is what is left; above 0.1 the "solution" has no correct digit.
pub const RTOL_RANGE: (f64, f64) = (1e-13, 0.1);
/// Accepted `atol`: from 1e-16 (below that only `rtol` acts) to 1 (an absolute error of a
/// metre, a radian or a kilogram says nothing about these robots).
pub const ATOL_RANGE: (f64, f64) = (1e-16, 1.0);

/// How the ideal plant integrates the closed loop, after validation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Integrator {
    /// Fixed-step classical Runge–Kutta at [`Model::dt`].
    Rk4,
    /// An error-controlled embedded pair with dense output (`crate::plant::ode`).
    Embedded {
        /// Which pair.
        pair: Pair,
        /// Tolerances of the local error.
        tol: Tolerance,
    },
}

impl Integrator {
    /// `rk4`, `dopri5` or `dop853`.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Rk4 => "rk4",
            Self::Embedded { pair, .. } => pair.name(),
        }
    }
}

/// A refused scenario or command-line value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("{file}: cannot read the scenario: {reason}")]
    Io {
        /// Path of the file.
        file: PathBuf,
        /// OS message.
        reason: String,
    },
    /// TOML syntax (the parser's message carries line and column). Unknown keys, missing
    /// fields and wrong types are [`ScenarioError::Invalid`], with their field path.
    #[error("{file}: {message}")]
    Parse {
        /// Path of the file.
        file: PathBuf,
        /// The parser's message.
        message: String,
    },
    /// A value of the right type that makes no sense.
    #[error("{}: {field}{}: {reason}", file.display(), location(*line_col))]
    Invalid {
        /// Path of the file.
        file: PathBuf,
        /// Field path, e.g. `robots[2].pose`, or a command-line flag.
        field: String,
        /// 1-based line and column of the field in the file, where known.
        line_col: Option<(usize, usize)>,
        /// Why.
        reason: String,
    },
}

fn location(lc: Option<(usize, usize)>) -> String {
    match lc {
        Some((l, c)) => format!(" (line {l}, column {c})"),
        None => String::new(),
    }
}

/// Changes to a scenario as written, applied before validation: the command-line flags, the
/// steps of `compare --dt-sweep`, the reference run of `compare`.
///
/// [`load`] and [`parse`] take them, and [`Model::with_overrides`] adds more to a validated
/// model: either way the result is validated as if the file had said so, and a refusal names
/// the flag. Each field left `None` keeps what the file (or an earlier override) says. Any
/// other field is set by its path with [`FieldOverrides`] ([`load_with`], [`parse_with`]).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Overrides {
    /// `--duration`.
    pub duration_secs: Option<f64>,
    /// `--dt` (the ideal plant's step, or the physics step when `dt_is_physics`).
    pub dt_secs: Option<f64>,
    /// Apply `dt_secs` to the physics step instead of the ideal one (as `physics_dt_secs`).
    pub dt_is_physics: bool,
    /// The physics step (`--dt` with the physics plant); a written control period shorter than
    /// it becomes the step. Takes precedence over `dt_secs` with `dt_is_physics`.
    pub physics_dt_secs: Option<f64>,
    /// Scales the physics step and a written control period together, so the number of steps
    /// per control period stays (a step of `compare --dt-sweep`); applied after the step
    /// overrides.
    pub physics_step_factor: Option<f64>,
    /// `--integrator`.
    pub integrator: Option<IntegratorName>,
    /// `--rtol` (with neither `--integrator` nor an error-controlled integrator in the file,
    /// it selects `dopri5`).
    pub rtol: Option<f64>,
    /// `--atol` (selects `dopri5` as `--rtol` does).
    pub atol: Option<f64>,
    /// Caps both tolerances of an error-controlled integrator after validation (`compare`'s
    /// reference run); no effect on RK4. From [`MAX_TOLERANCE_RANGE`].
    pub max_tolerance: Option<f64>,
    /// Runs the physics plant's control concurrently with its steps, or not.
    pub concurrent_control: Option<bool>,
    /// The output interval `simulation.output_every_secs` (library use: shorter benchmark and
    /// test runs).
    pub output_every_secs: Option<f64>,
    /// The estimate bound `M_θ`, `adaptation.bound` (library use: a bound the run reaches).
    pub theta_bound: Option<f64>,
}

/// Accepted [`Overrides::max_tolerance`]: where both `rtol` and `atol` may lie.
pub const MAX_TOLERANCE_RANGE: (f64, f64) = (
    RTOL_RANGE.0.max(ATOL_RANGE.0),
    RTOL_RANGE.1.min(ATOL_RANGE.1),
);

impl Overrides {
    /// The ideal plant's step override.
    fn ideal_dt(&self) -> Option<f64> {
        self.dt_secs.filter(|_| !self.dt_is_physics)
    }

    /// The physics step override.
    fn physics_dt(&self) -> Option<f64> {
        self.physics_dt_secs
            .or(self.dt_secs.filter(|_| self.dt_is_physics))
    }

    /// The flag that set the physics step, for messages.
    fn physics_flag(&self) -> Option<&'static str> {
        if self.physics_step_factor.is_some() {
            Some("--dt-sweep")
        } else {
            self.physics_dt().map(|_| "--dt")
        }
    }

    /// `self`, then `later` on top: each field `later` sets replaces `self`'s.
    pub fn then(&self, later: &Overrides) -> Overrides {
        Overrides {
            duration_secs: later.duration_secs.or(self.duration_secs),
            dt_secs: later.ideal_dt().or(self.ideal_dt()),
            dt_is_physics: false,
            physics_dt_secs: later.physics_dt().or(self.physics_dt()),
            physics_step_factor: later.physics_step_factor.or(self.physics_step_factor),
            integrator: later.integrator.or(self.integrator),
            rtol: later.rtol.or(self.rtol),
            atol: later.atol.or(self.atol),
            max_tolerance: later.max_tolerance.or(self.max_tolerance),
            concurrent_control: later.concurrent_control.or(self.concurrent_control),
            output_every_secs: later.output_every_secs.or(self.output_every_secs),
            theta_bound: later.theta_bound.or(self.theta_bound),
        }
    }

    /// Writes the overrides into the file as parsed.
    fn apply(&self, file: &mut ScenarioFile) {
        if let Some(d) = self.duration_secs {
            file.simulation.duration_secs = d;
        }
        if let Some(dt) = self.ideal_dt() {
            file.simulation.dt_secs = dt;
        }
        if let Some(o) = self.output_every_secs {
            file.simulation.output_every_secs = o;
        }
        if let Some(b) = self.theta_bound {
            file.adaptation.bound = b;
        }
        let phys = &mut file.physics;
        if let Some(dt) = self.physics_dt() {
            phys.dt_secs = dt;
            phys.control_period_secs = phys.control_period_secs.map(|c| c.max(dt));
        }
        if let Some(k) = self.physics_step_factor {
            phys.dt_secs *= k;
            phys.control_period_secs = phys.control_period_secs.map(|c| c * k);
        }
        if let Some(c) = self.concurrent_control {
            phys.concurrent_control = c;
        }
        let sim = &mut file.simulation;
        if let Some(i) = self.integrator {
            sim.integrator = Some(i);
        }
        sim.rtol = self.rtol.or(sim.rtol);
        sim.atol = self.atol.or(sim.atol);
        // a tolerance on the command line asks for error control: Dormand–Prince, which on the
        // shipped scenarios is the cheaper pair from rtol 1e-4 to 1e-8 and keeps its deviation
        // nearer the tolerance (README, "Error-controlled integration")
        if (self.rtol.is_some() || self.atol.is_some())
            && self.integrator.is_none()
            && matches!(sim.integrator, None | Some(IntegratorName::Rk4))
        {
            sim.integrator = Some(IntegratorName::Dopri5);
        }
    }
}

/// A validated scenario: immutable description of everything a run needs.
///
/// Only validation builds one ([`load`], [`parse`], [`Model::with_overrides`]); a changed
/// setting is a new model from [`Model::with_overrides`], validated as the file would be, never
/// an assignment to a field of this one. Everything is read through accessors:
///
/// ```
/// let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scenarios/paper_circle.toml");
/// let model = flotilla::load(&path, flotilla::Overrides::default())?;
/// assert_eq!((model.len(), model.dt(), model.duration()), (3, 0.001, 600.0));
/// // a change is a new model, validated again (here refused: 0.7 s exceeds scenario::MAX_DT)
/// let short = model.with_overrides(&flotilla::Overrides { dt_secs: Some(0.7), ..Default::default() });
/// assert!(short.unwrap_err().to_string().contains("dt"));
/// # Ok::<(), flotilla::ScenarioError>(())
/// ```
///
/// and no field can be assigned, so a model that validation did not build cannot exist:
///
/// ```compile_fail,E0616
/// let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scenarios/paper_circle.toml");
/// let mut model = flotilla::load(&path, flotilla::Overrides::default()).unwrap();
/// model.dt = 0.7; // error[E0616]: field `dt` of struct `Model` is private
/// ```
///
/// ```compile_fail,E0616
/// # let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scenarios/paper_circle.toml");
/// let mut model = flotilla::load(&path, flotilla::Overrides::default()).unwrap();
/// model.initial.pop(); // the run would index robots that are not there
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct Model {
    /// Scenario name.
    name: String,
    /// File it came from.
    source: PathBuf,
    /// Robot kind (one per scenario).
    kind: RobotKind,
    /// Physical model of each robot.
    robots: Vec<RobotModel>,
    /// Collision shape of each robot.
    shapes: Vec<BodyShape>,
    /// Initial state of each robot.
    initial: Vec<RobotState>,
    /// `θ̂(0)` of each robot.
    theta_hat0: Vec<Theta>,
    /// Communication graph.
    graph: Graph,
    /// `J_ij` of each edge, in the order of [`Graph::edges`].
    edge_potentials: Vec<PairPotential>,
    /// Each robot's law.
    controllers: Vec<RobotController>,
    /// Adaptive law (shared gains).
    adaptation: AdaptiveLaw,
    /// Virtual leaders.
    leaders: VirtualLeaders,
    /// Robot index of each virtual leader.
    leader_robots: Vec<usize>,
    /// Virtual-leader index of each robot (`None` for followers).
    leader_of: Vec<Option<usize>>,
    /// Run length, s.
    duration: f64,
    /// Ideal-plant step, s (RK4's step; for an error-controlled integrator the run may take at
    /// most `duration / dt` steps).
    dt: f64,
    /// The refusal of each step's count, if it is too many to run.
    budgets: StepBudgets,
    /// How the ideal plant integrates (the physics plant ignores it).
    integrator: Integrator,
    /// Output interval, s.
    output_every: f64,
    /// Physics-plant settings.
    physics: PhysicsConfig,
    /// Obstacles.
    obstacles: Vec<Obstacle>,
    /// Avoidance settings.
    avoidance: Avoidance,
    /// `[safety]` (`None` without the section: no filter, no safety figures).
    safety: Option<crate::safety::Safety>,
    /// The scenario's laws behind its `[safety]` filter (the paper's kinematic part through
    /// the CBF), built once with the model; empty without a filter.
    filtered: Vec<crate::safety::Guarded<crate::safety::PaperKinematic>>,
    /// The file as parsed, with the overrides written in (for provenance in outputs).
    file: ScenarioFile,
    /// The text and the overrides it was validated from, for [`Model::with_overrides`].
    origin: Origin,
}

/// Where a [`Model`] came from: the scenario text as written (which diagnostics point into)
/// and the overrides applied to it.
///
/// Not part of what a model *is*: two models that describe the same run are equal whatever
/// text they were written in (an override and the same value written in the file give equal
/// models).
#[derive(Clone, Default)]
struct Origin {
    text: std::sync::Arc<str>,
    overrides: Overrides,
    fields: FieldOverrides,
}

impl PartialEq for Origin {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

impl std::fmt::Debug for Origin {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Origin")
            .field("text_bytes", &self.text.len())
            .field("overrides", &self.overrides)
            .field("fields", &self.fields)
            .finish()
    }
}

impl Model {
    /// Scenario name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// File it came from.
    pub fn source(&self) -> &Path {
        &self.source
    }

    /// Robot kind (one per scenario).
    pub fn kind(&self) -> RobotKind {
        self.kind
    }

    /// Physical model of each robot.
    pub fn robots(&self) -> &[RobotModel] {
        &self.robots
    }

    /// Collision shape of each robot.
    pub fn shapes(&self) -> &[BodyShape] {
        &self.shapes
    }

    /// Initial state of each robot.
    pub fn initial(&self) -> &[RobotState] {
        &self.initial
    }

    /// `θ̂(0)` of each robot.
    pub fn theta_hat0(&self) -> &[Theta] {
        &self.theta_hat0
    }

    /// Communication graph.
    pub fn graph(&self) -> &Graph {
        &self.graph
    }

    /// `J_ij` of each edge, in the order of [`Graph::edges`].
    pub fn edge_potentials(&self) -> &[PairPotential] {
        &self.edge_potentials
    }

    /// Each robot's law.
    pub fn controllers(&self) -> &[RobotController] {
        &self.controllers
    }

    /// Adaptive law (shared gains).
    pub fn adaptation(&self) -> &AdaptiveLaw {
        &self.adaptation
    }

    /// Virtual leaders.
    pub fn leaders(&self) -> &VirtualLeaders {
        &self.leaders
    }

    /// Robot index of each virtual leader.
    pub fn leader_robots(&self) -> &[usize] {
        &self.leader_robots
    }

    /// Virtual-leader index of each robot (`None` for followers).
    pub fn leader_of(&self) -> &[Option<usize>] {
        &self.leader_of
    }

    /// Run length, s.
    pub fn duration(&self) -> f64 {
        self.duration
    }

    /// Ideal-plant step, s (RK4's step; for an error-controlled integrator the run may take at
    /// most `duration / dt` steps).
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// How the ideal plant integrates (the physics plant ignores it).
    pub fn integrator(&self) -> Integrator {
        self.integrator
    }

    /// Output interval, s.
    pub fn output_every(&self) -> f64 {
        self.output_every
    }

    /// Whether a plant that takes `step` can run this scenario: the run's steps of it
    /// (duration / step) at most [`MAX_STEPS`], and robots × steps at most
    /// [`limits::MAX_ROBOT_STEPS`]. Checked at load for both steps, and refused only when a
    /// plant that takes the step is chosen ([`crate::sim::PlantKind::check`]): a kinematic run
    /// does not answer for `physics.dt_secs`, which it does not use.
    ///
    /// # Errors
    /// The refusal, naming the step's field (or the flag that set it) and where it is written.
    pub fn check_step(&self, step: Step) -> Result<(), ScenarioError> {
        match step {
            Step::Simulation => self.budgets.simulation.clone(),
            Step::Physics => self.budgets.physics.clone(),
        }
        .map_or(Ok(()), Err)
    }

    /// Physics-plant settings.
    pub fn physics(&self) -> &PhysicsConfig {
        &self.physics
    }

    /// Obstacles.
    pub fn obstacles(&self) -> &[Obstacle] {
        &self.obstacles
    }

    /// Avoidance settings.
    pub fn avoidance(&self) -> &Avoidance {
        &self.avoidance
    }

    /// `[safety]` (`None` without the section: no filter, no safety figures).
    pub fn safety(&self) -> Option<&crate::safety::Safety> {
        self.safety.as_ref()
    }

    /// `law` for robot `i`: closed by the paper's dynamic adaptive layer with the robot's body
    /// and `K_D`, behind the filter of the scenario's `[safety]` (none without one), as the
    /// scenario's own laws are ([`Self::filtered_laws`]).
    pub fn guarded<K: crate::control::KinematicLaw>(
        &self,
        law: K,
        i: usize,
    ) -> crate::safety::Guarded<K> {
        let c = &self.controllers[i];
        let filter = self
            .safety
            .map_or(crate::safety::Filter::None, |s| s.filter);
        crate::safety::Guarded::new(law, c.body, c.gains.k_d, filter)
    }

    /// The scenario's laws through its `[safety]` filter (see [`crate::safety`]), one per
    /// robot: what a run of the scenario runs when it has a CBF filter; `None` without one
    /// (the paper's laws, [`Self::controllers`], run as they are).
    pub fn filtered_laws(
        &self,
    ) -> Option<&[crate::safety::Guarded<crate::safety::PaperKinematic>]> {
        (!self.filtered.is_empty()).then_some(self.filtered.as_slice())
    }

    /// The file as parsed, with the overrides written in (for provenance in outputs).
    pub fn file(&self) -> &ScenarioFile {
        &self.file
    }

    /// Number of robots.
    pub fn len(&self) -> usize {
        self.robots.len()
    }

    /// True when there are no robots (never, after validation).
    pub fn is_empty(&self) -> bool {
        self.robots.is_empty()
    }

    /// Number of output samples after `t = 0`.
    pub fn output_count(&self) -> usize {
        (self.duration / self.output_every + MULTIPLE_TOL).floor() as usize
    }

    /// This scenario with `ov` applied on top of the overrides it was built with, validated
    /// again from the file as written: the same model (or the same refusal, naming the flag)
    /// as [`load`] with all the overrides at once. `self` is unchanged.
    pub fn with_overrides(&self, ov: &Overrides) -> Result<Model, ScenarioError> {
        parse_with(
            &self.origin.text,
            &self.source,
            self.origin.overrides.then(ov),
            &self.origin.fields,
        )
    }

    /// This scenario with the fields of `more` set by path after those it was built with,
    /// validated again from the file as written (as [`Model::with_overrides`]).
    pub fn with_fields(&self, more: &FieldOverrides) -> Result<Model, ScenarioError> {
        parse_with(
            &self.origin.text,
            &self.source,
            self.origin.overrides,
            &self.origin.fields.then(more),
        )
    }

    /// The overrides this model was validated with.
    pub fn overrides(&self) -> &Overrides {
        &self.origin.overrides
    }

    /// The fields set by path this model was validated with.
    pub fn fields(&self) -> &FieldOverrides {
        &self.origin.fields
    }
}

/// Reads, parses and validates a scenario file (read through [`read_limited`]: at most
/// [`limits::MAX_FILE_BYTES`] bytes, whatever length the file reports).
///
/// ```
/// use flotilla::{Overrides, ScenarioError};
/// let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scenarios");
/// let model = flotilla::load(&dir.join("paper_circle.toml"), Overrides { duration_secs: Some(5.0), ..Default::default() })?;
/// assert_eq!((model.name(), model.len(), model.duration()), ("paper_circle", 3, 5.0));
///
/// // a refusal names the file, the field, where the field is and why
/// let text = std::fs::read_to_string(dir.join("paper_circle.toml")).expect("readable");
/// let bad = text.replace("mass_kg = 45.76", "mass_kg = -1.0");
/// let e = flotilla::scenario::parse(&bad, &dir.join("paper_circle.toml"), Overrides::default()).unwrap_err();
/// let ScenarioError::Invalid { file, field, line_col, reason } = &e else { panic!("{e}") };
/// assert!(file.ends_with("paper_circle.toml"));
/// assert_eq!((field.as_str(), *line_col), ("robot.mass_kg", Some((17, 11))));
/// assert_eq!(reason, "is -1; it must be > 0");
/// # Ok::<(), ScenarioError>(())
/// ```
pub fn load(path: &Path, ov: Overrides) -> Result<Model, ScenarioError> {
    load_with(path, ov, &FieldOverrides::default())
}

/// [`load`] with fields set by path, written into the file's TOML document before it is read
/// (see [`FieldOverrides`]); the flags of `ov` then apply on top.
pub fn load_with(
    path: &Path,
    ov: Overrides,
    fields: &FieldOverrides,
) -> Result<Model, ScenarioError> {
    let text = read_limited(path).map_err(|e| ScenarioError::Io {
        file: path.to_path_buf(),
        reason: e.to_string(),
    })?;
    parse_with(&text, path, ov, fields)
}

/// Parses and validates scenario text; `path` is used for messages and the default name.
pub fn parse(text: &str, path: &Path, ov: Overrides) -> Result<Model, ScenarioError> {
    check_size(text, path, "")?;
    parse_text(text, path, ov)
}

/// A scenario's text is at most [`limits::MAX_FILE_BYTES`], as a file is (text handed over from
/// code, or a file with its overrides written in, is held to what a file read is): parsing
/// costs about 95× the text in memory.
fn check_size(text: &str, path: &Path, with: &str) -> Result<(), ScenarioError> {
    if text.len() as u64 <= limits::MAX_FILE_BYTES {
        return Ok(());
    }
    Err(ScenarioError::Io {
        file: path.to_path_buf(),
        reason: format!(
            "{with}{}",
            ReadError::TooLarge {
                limit: limits::MAX_FILE_BYTES,
                what: "limits::MAX_FILE_BYTES",
            }
        ),
    })
}

/// [`parse`] with fields set by path (see [`load_with`]).
pub fn parse_with(
    text: &str,
    path: &Path,
    ov: Overrides,
    fields: &FieldOverrides,
) -> Result<Model, ScenarioError> {
    check_size(text, path, "")?;
    if fields.is_empty() {
        return parse_text(text, path, ov);
    }
    // the file's own syntax first, placed in the file as written
    let doc = toml::de::DeTable::parse(text).map_err(|e| ScenarioError::Parse {
        file: path.to_path_buf(),
        message: syntax_message(text, &e),
    })?;
    let Some(edited) = paths::write_fields(text, fields.as_slice(), path) else {
        // not a document of TOML values (an integer beyond 64 bits): refused as the file is
        return parse_text(text, path, ov).and_then(|_| {
            Err(ScenarioError::Invalid {
                file: path.to_path_buf(),
                field: "(top level)".into(),
                line_col: None,
                reason: "does not read as TOML values, so no field can be set by path".into(),
            })
        });
    };
    let edited = edited?;
    check_size(&edited, path, "with the fields set by path written in, it ")?;
    let written = Ctx {
        file: path,
        text,
        doc: doc.get_ref(),
    };
    let place = |e| place_in_file(e, &written, fields.as_slice());
    let mut model = parse_text(&edited, path, ov).map_err(place)?;
    // the refusals kept for the plant that takes the step are placed as the others are
    for b in [&mut model.budgets.simulation, &mut model.budgets.physics] {
        *b = b.take().map(place);
    }
    model.origin.text = text.into();
    model.origin.fields = fields.clone();
    Ok(model)
}

/// A refusal of the edited document placed in the file as written: a field set by path (or
/// anything inside it) has no place there; any other field is placed where the file has it.
fn place_in_file(
    e: ScenarioError,
    written: &Ctx<'_>,
    fields: &[(String, FieldValue)],
) -> ScenarioError {
    match e {
        ScenarioError::Invalid {
            file,
            field,
            line_col: Some(_),
            reason,
        } => {
            // set by path, inside a field set by path, or a table that only a path created
            let override_only = fields.iter().any(|(p, _)| {
                paths::covers(p, &field)
                    || (paths::covers(&field, p)
                        && diagnostics::find_span(written.doc, &field).is_none())
            });
            let line_col = if override_only {
                None
            } else if field == "(top level)" {
                Some((1, 1))
            } else {
                Some(written.place(&field))
            };
            ScenarioError::Invalid {
                file,
                field,
                line_col,
                reason,
            }
        }
        other => other,
    }
}

/// [`parse`] of text without fields set by path.
fn parse_text(text: &str, path: &Path, ov: Overrides) -> Result<Model, ScenarioError> {
    let doc = toml::de::DeTable::parse(text).map_err(|e| ScenarioError::Parse {
        file: path.to_path_buf(),
        message: syntax_message(text, &e),
    })?;
    let ctx = Ctx {
        file: path,
        text,
        doc: doc.get_ref(),
    };
    // A non-finite or absurdly large number anywhere (a float or an integer: serde reads both
    // into a float field) is refused before anything reads it.
    if let Some((field, span, value)) = find_non_finite(doc.get_ref(), String::new()) {
        let reason = match value {
            BadNumber::Float(v) => format!(
                "is {v:e}; no quantity of a scenario is sensible beyond ±{:e} (limits::MAX_MAGNITUDE)",
                limits::MAX_MAGNITUDE
            ),
            BadNumber::Integer => format!(
                "is {}; no quantity of a scenario is sensible beyond ±{:e} (limits::MAX_MAGNITUDE), written as an integer or not",
                text.get(span.clone()).unwrap_or("an integer"),
                limits::MAX_MAGNITUDE
            ),
            BadNumber::NonFinite => {
                "is not a finite number (nan, inf, or too large); every number must be finite"
                    .into()
            }
        };
        return Err(ScenarioError::Invalid {
            file: path.to_path_buf(),
            field,
            line_col: Some(line_col(text, span.start)),
            reason,
        });
    }
    let mut file: ScenarioFile = toml::from_str(text).map_err(|e| serde_error(&ctx, &e))?;
    ov.apply(&mut file);
    let mut model = validate::validate(file, &ctx, &ov)?;
    model.origin = Origin {
        text: text.into(),
        overrides: ov,
        fields: FieldOverrides::default(),
    };
    Ok(model)
}

fn vec2(a: [f64; 2]) -> Vector2<f64> {
    Vector2::new(a[0], a[1])
}
