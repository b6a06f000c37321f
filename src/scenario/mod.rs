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
pub mod limits;
mod validate;

use std::path::{Path, PathBuf};

use nalgebra::Vector2;

use crate::adaptation::{AdaptiveLaw, Theta};
use crate::control::RobotController;
use crate::graph::Graph;
use crate::plant::ode::{Pair, Tolerance};
use crate::plant::{RobotModel, RobotState};
use crate::potential::PairPotential;
use crate::reference::VirtualLeaders;
use crate::shape::{BodyShape, Obstacle};
use diagnostics::{Ctx, find_non_finite, line_col, serde_error};
pub use file::{IntegratorName, RobotKind, ScenarioFile};
pub use formation::{
    DEFAULT_NEIGHBOUR_RADIUS, DEFAULT_SQUARE_NEIGHBOUR_RADIUS, MAX_FORMATION_ROBOTS,
};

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
    /// An error-controlled embedded pair with dense output ([`crate::plant::ode`]).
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

/// Command-line overrides applied before validation.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Overrides {
    /// `--duration`.
    pub duration_secs: Option<f64>,
    /// `--dt` (the ideal plant's step, or the physics step when running the physics plant).
    pub dt_secs: Option<f64>,
    /// Apply `dt_secs` to the physics step instead of the ideal one.
    pub dt_is_physics: bool,
    /// `--integrator`.
    pub integrator: Option<IntegratorName>,
    /// `--rtol` (with neither `--integrator` nor an error-controlled integrator in the file,
    /// it selects `dopri5`).
    pub rtol: Option<f64>,
    /// `--atol` (selects `dopri5` as `--rtol` does).
    pub atol: Option<f64>,
}

/// Physics-plant settings after validation.
#[derive(Debug, Clone, PartialEq)]
pub struct PhysicsConfig {
    /// Rapier step, s.
    pub dt: f64,
    /// Physics steps per control update (≥ 1).
    pub steps_per_control: usize,
    /// Coulomb friction.
    pub friction: f64,
    /// Restitution.
    pub restitution: f64,
    /// Traction saturation, N.
    pub traction_limit: Option<f64>,
    /// `(μ, g)` of wheel slip.
    pub slip: Option<(f64, f64)>,
    /// Sensor noise: `(σ_position, σ_heading, σ_velocity, seed)`.
    pub noise: Option<(f64, f64, f64, u64)>,
    /// Commands computed during the previous control period, from its sample (one period of
    /// computation delay), while the engine steps.
    pub concurrent_control: bool,
}

/// Obstacle and non-neighbour avoidance after validation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Avoidance {
    /// `k_o`.
    pub obstacle_gain: f64,
    /// `δ_0`, m.
    pub obstacle_range: f64,
    /// Cutoff for non-neighbour repulsion, m (0: off).
    pub robot_cutoff: f64,
}

/// A validated scenario: immutable description of everything a run needs.
#[derive(Debug, Clone, PartialEq)]
pub struct Model {
    /// Scenario name.
    pub name: String,
    /// File it came from.
    pub source: PathBuf,
    /// Robot kind (one per scenario).
    pub kind: RobotKind,
    /// Physical model of each robot.
    pub robots: Vec<RobotModel>,
    /// Collision shape of each robot.
    pub shapes: Vec<BodyShape>,
    /// Initial state of each robot.
    pub initial: Vec<RobotState>,
    /// `θ̂(0)` of each robot.
    pub theta_hat0: Vec<Theta>,
    /// Communication graph.
    pub graph: Graph,
    /// `J_ij` of each edge, in the order of [`Graph::edges`].
    pub edge_potentials: Vec<PairPotential>,
    /// Each robot's law.
    pub controllers: Vec<RobotController>,
    /// Adaptive law (shared gains).
    pub adaptation: AdaptiveLaw,
    /// Virtual leaders.
    pub leaders: VirtualLeaders,
    /// Robot index of each virtual leader.
    pub leader_robots: Vec<usize>,
    /// Virtual-leader index of each robot (`None` for followers).
    pub leader_of: Vec<Option<usize>>,
    /// Run length, s.
    pub duration: f64,
    /// Ideal-plant step, s (RK4's step; for an error-controlled integrator the run may take at
    /// most `duration / dt` steps).
    pub dt: f64,
    /// How the ideal plant integrates (the physics plant ignores it).
    pub integrator: Integrator,
    /// Output interval, s.
    pub output_every: f64,
    /// Physics-plant settings.
    pub physics: PhysicsConfig,
    /// Obstacles.
    pub obstacles: Vec<Obstacle>,
    /// Avoidance settings.
    pub avoidance: Avoidance,
    /// The file as parsed (for provenance in outputs).
    pub file: ScenarioFile,
}

impl Model {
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
}

/// Reads, parses and validates a scenario file.
pub fn load(path: &Path, ov: Overrides) -> Result<Model, ScenarioError> {
    let io = |reason: String| ScenarioError::Io {
        file: path.to_path_buf(),
        reason,
    };
    let len = std::fs::metadata(path)
        .map_err(|e| io(e.to_string()))?
        .len();
    if len > limits::MAX_FILE_BYTES {
        return Err(io(format!(
            "is {len} bytes; scenario files of more than {} bytes are refused before reading (limits::MAX_FILE_BYTES)",
            limits::MAX_FILE_BYTES
        )));
    }
    let bytes = std::fs::read(path).map_err(|e| io(e.to_string()))?;
    let text = String::from_utf8(bytes).map_err(|e| {
        let at = e.utf8_error().valid_up_to();
        let valid = std::str::from_utf8(&e.as_bytes()[..at]).unwrap_or_default();
        let (line, col) = line_col(valid, valid.len());
        io(format!(
            "is not UTF-8 text: invalid byte 0x{:02x} at byte offset {at} (line {line}, column {col})",
            e.as_bytes()[at]
        ))
    })?;
    parse(&text, path, ov)
}

/// Parses and validates scenario text; `path` is used for messages and the default name.
pub fn parse(text: &str, path: &Path, ov: Overrides) -> Result<Model, ScenarioError> {
    let doc = toml::de::DeTable::parse(text).map_err(|e| ScenarioError::Parse {
        file: path.to_path_buf(),
        message: e.to_string().trim_end().to_string(),
    })?;
    let ctx = Ctx {
        file: path,
        text,
        doc: doc.get_ref(),
    };
    // A non-finite or absurdly large number anywhere is refused before anything reads it.
    if let Some((field, span, value)) = find_non_finite(doc.get_ref(), String::new()) {
        let reason = match value {
            Some(v) => format!(
                "is {v:e}; no quantity of a scenario is sensible beyond ±{:e} (limits::MAX_MAGNITUDE)",
                limits::MAX_MAGNITUDE
            ),
            None => "is not a finite number (nan, inf, or too large); every number must be finite"
                .into(),
        };
        return Err(ScenarioError::Invalid {
            file: path.to_path_buf(),
            field,
            line_col: Some(line_col(text, span.start)),
            reason,
        });
    }
    let mut file: ScenarioFile = toml::from_str(text).map_err(|e| serde_error(&ctx, &e))?;
    if let Some(d) = ov.duration_secs {
        file.simulation.duration_secs = d;
    }
    if let Some(dt) = ov.dt_secs {
        if ov.dt_is_physics {
            file.physics.dt_secs = dt;
            file.physics.control_period_secs = file.physics.control_period_secs.map(|c| c.max(dt));
        } else {
            file.simulation.dt_secs = dt;
        }
    }
    let sim = &mut file.simulation;
    if let Some(i) = ov.integrator {
        sim.integrator = Some(i);
    }
    sim.rtol = ov.rtol.or(sim.rtol);
    sim.atol = ov.atol.or(sim.atol);
    // a tolerance on the command line asks for error control: Dormand–Prince, which on the
    // shipped scenarios is the cheaper pair from rtol 1e-4 to 1e-8 and keeps its deviation
    // nearer the tolerance (README, "Error-controlled integration")
    if (ov.rtol.is_some() || ov.atol.is_some())
        && ov.integrator.is_none()
        && matches!(sim.integrator, None | Some(IntegratorName::Rk4))
    {
        sim.integrator = Some(IntegratorName::Dopri5);
    }
    validate::validate(file, &ctx, ov)
}

fn vec2(a: [f64; 2]) -> Vector2<f64> {
    Vector2::new(a[0], a[1])
}
