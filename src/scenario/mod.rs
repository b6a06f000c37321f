//! Scenarios: the TOML file ([`file`](mod@file)) and the validated, immutable [`Model`] built from it.
//!
//! Validation happens once, here. Every refusal names the file, the field path
//! (`robots[2].pose`), the TOML line and column where the field is, and the reason. After
//! validation the math is infallible except for non-finite checks during a run.
//!
//! A `[formation]` ([`file::FormationSection`]) stands for the `[[robots]]`, `[graph]` and
//! `[[leaders]]` it generates: they are built first and then go through the same checks as if
//! they had been written out; the model keeps the file as written.

pub mod file;
pub mod limits;

use std::ops::Range;
use std::path::{Path, PathBuf};

use nalgebra::Vector2;

use crate::adaptation::{AdaptiveLaw, Theta};
use crate::control::{Body, Gains, RobotController, Variant};
use crate::graph::{Graph, GraphError};
use crate::plant::ode::{Pair, Tolerance};
pub use crate::plant::physics::PhysicsConfig;
use crate::plant::{RobotModel, RobotState, UnicycleParams};
use crate::potential::PairPotential;
use crate::reference::{Spline, Trajectory, UnicycleSegment, VirtualLeaders};
use crate::shape::{BodyShape, Obstacle, ShapeKind};
pub use crate::world::Avoidance;
pub use file::{IntegratorName, RobotKind, ScenarioFile};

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
/// Tolerance on (8) for leader pairs, m.
const COMPAT_TOL: f64 = 1e-9;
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
    validate(file, &ctx, ov)
}

struct Ctx<'a> {
    file: &'a Path,
    text: &'a str,
    doc: &'a toml::de::DeTable<'a>,
}

impl Ctx<'_> {
    fn err(&self, field: &str, reason: impl Into<String>) -> ScenarioError {
        ScenarioError::Invalid {
            file: self.file.to_path_buf(),
            field: field.to_string(),
            line_col: self
                .nearest_span(field)
                .map(|s| line_col(self.text, s.start)),
            reason: reason.into(),
        }
    }

    /// Span of `field`, else of its nearest written ancestor (`robots[3].pose` → `robots[3]`
    /// → `robots`), else of `[formation]` for what a formation generated.
    fn nearest_span(&self, field: &str) -> Option<Range<usize>> {
        let mut f = field;
        loop {
            if let Some(s) = find_span(self.doc, f) {
                return Some(s);
            }
            match f.rfind(['.', '[']) {
                Some(k) if k > 0 => f = &f[..k],
                _ => break,
            }
        }
        find_span(self.doc, "formation")
    }

    /// Field overridden on the command line: name the flag.
    fn err_flag(
        &self,
        field: &str,
        flag: Option<&str>,
        reason: impl Into<String>,
    ) -> ScenarioError {
        match flag {
            Some(f) => ScenarioError::Invalid {
                file: self.file.to_path_buf(),
                field: format!("{f} (overrides {field})"),
                line_col: None,
                reason: reason.into(),
            },
            None => self.err(field, reason),
        }
    }

    fn positive(&self, field: &str, v: f64) -> Result<f64, ScenarioError> {
        if v > 0.0 {
            Ok(v)
        } else {
            Err(self.err(field, format!("is {v}; it must be > 0")))
        }
    }

    /// A mass, kg: positive and at least [`limits::MIN_MASS_KG`].
    fn mass(&self, field: &str, v: f64) -> Result<f64, ScenarioError> {
        let v = self.positive(field, v)?;
        if v < limits::MIN_MASS_KG {
            return Err(self.err(
                field,
                format!(
                    "is {v:e} kg; a robot lighter than {:e} kg cannot be moved sensibly by any force in range (limits::MIN_MASS_KG)",
                    limits::MIN_MASS_KG
                ),
            ));
        }
        Ok(v)
    }

    fn non_negative(&self, field: &str, v: f64) -> Result<f64, ScenarioError> {
        if v >= 0.0 {
            Ok(v)
        } else {
            Err(self.err(field, format!("is {v}; it must be ≥ 0")))
        }
    }
}

fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, col)
}

/// Span of a field path like `robots[2].pose` in the parsed document.
fn find_span(doc: &toml::de::DeTable<'_>, path: &str) -> Option<Range<usize>> {
    use toml::de::DeValue;
    let mut table = doc;
    let mut span = None;
    let mut value: Option<&DeValue<'_>> = None;
    for part in path.split('.') {
        let (key, indices) = match part.find('[') {
            Some(p) => (&part[..p], &part[p..]),
            None => (part, ""),
        };
        if let Some(v) = value {
            match v {
                DeValue::Table(t) => table = t,
                _ => return span,
            }
        }
        // an absent key points at the table that should hold it
        let Some((_, v)) = table.iter().find(|(k, _)| k.get_ref().as_ref() == key) else {
            return span;
        };
        span = Some(v.span());
        value = Some(v.get_ref());
        for idx in indices.split(['[', ']']).filter(|s| !s.is_empty()) {
            let i: usize = idx.parse().ok()?;
            match value {
                Some(DeValue::Array(a)) => {
                    let Some(item) = a.get(i) else { return span };
                    span = Some(item.span());
                    value = Some(item.get_ref());
                }
                _ => return span,
            }
        }
    }
    span
}

/// The first float of the document that is not finite (`nan`, `inf`, `1e999`: value `None`)
/// or beyond [`limits::MAX_MAGNITUDE`] (value `Some`): its field path and span.
fn find_non_finite(
    table: &toml::de::DeTable<'_>,
    prefix: String,
) -> Option<(String, Range<usize>, Option<f64>)> {
    fn walk(
        v: &toml::Spanned<toml::de::DeValue<'_>>,
        path: String,
    ) -> Option<(String, Range<usize>, Option<f64>)> {
        use toml::de::DeValue;
        match v.get_ref() {
            // `nan`, `inf`, `-inf`, and literals too large for an f64 (`1e999`)
            DeValue::Float(f) => match f.as_str().parse::<f64>() {
                Ok(x) if x.is_finite() && x.abs() <= limits::MAX_MAGNITUDE => None,
                Ok(x) if x.is_finite() => Some((path, v.span(), Some(x))),
                _ => Some((path, v.span(), None)),
            },
            DeValue::Table(t) => find_non_finite(t, path),
            DeValue::Array(a) => a
                .iter()
                .enumerate()
                .find_map(|(i, item)| walk(item, format!("{path}[{i}]"))),
            _ => None,
        }
    }
    table.iter().find_map(|(k, v)| {
        let key = k.get_ref().as_ref();
        let path = if prefix.is_empty() {
            key.to_string()
        } else {
            format!("{prefix}.{key}")
        };
        walk(v, path)
    })
}

/// A serde error (unknown key, missing field, wrong type) as a refusal naming the field.
///
/// The parser gives the span of the offending key or value; the field path is the innermost
/// key or array item of the document that holds that span. Inside the sections whose `kind`
/// picks the layout (`graph`, `potential`, `reference`, shapes) serde only reports the whole
/// table, so the culprit is looked up inside it by what the message names.
fn serde_error(ctx: &Ctx, e: &toml::de::Error) -> ScenarioError {
    let message = e.message().trim_end();
    let mut field = String::new();
    let mut at = None;
    if let Some(span) = e.span() {
        let mut best = None;
        locate_table(ctx.doc, "", &span, &mut best);
        if let Some(found) = best {
            field = found.path;
            at = Some(found.span);
            if let Some((p, s)) = found.value.and_then(|v| refine(v, &field, message)) {
                field = p;
                at = Some(s);
            }
        }
    }
    if let Some(name) = backticked(message, "missing field `") {
        field = join(&field, name);
    }
    let reason = message
        .replace("expected f64", "expected a number")
        .replace("expected usize", "expected a non-negative integer")
        .replace("expected u64", "expected a non-negative integer");
    ScenarioError::Invalid {
        file: ctx.file.to_path_buf(),
        field: if field.is_empty() {
            "(top level)".into()
        } else {
            field
        },
        line_col: at.map(|s| line_col(ctx.text, s.start)),
        reason,
    }
}

/// The name in `` prefix`name` `` at the start of a message.
fn backticked<'m>(message: &'m str, prefix: &str) -> Option<&'m str> {
    let rest = message.strip_prefix(prefix)?;
    rest.split('`').next()
}

fn join(prefix: &str, key: &str) -> String {
    if prefix.is_empty() {
        key.to_string()
    } else {
        format!("{prefix}.{key}")
    }
}

struct Found<'d, 'a> {
    path: String,
    span: Range<usize>,
    value: Option<&'d toml::de::DeValue<'a>>,
}

fn contains(outer: &Range<usize>, inner: &Range<usize>) -> bool {
    outer.start <= inner.start && inner.end <= outer.end
}

/// Keeps the smallest key or value containing `span` (ties go to the deeper one).
fn consider<'d, 'a>(best: &mut Option<Found<'d, 'a>>, candidate: Found<'d, 'a>) {
    let len = |r: &Range<usize>| r.end - r.start;
    if best
        .as_ref()
        .is_none_or(|b| len(&candidate.span) <= len(&b.span))
    {
        *best = Some(candidate);
    }
}

fn locate_table<'d, 'a>(
    t: &'d toml::de::DeTable<'a>,
    prefix: &str,
    span: &Range<usize>,
    best: &mut Option<Found<'d, 'a>>,
) {
    for (k, v) in t.iter() {
        let path = join(prefix, k.get_ref().as_ref());
        if contains(&k.span(), span) {
            consider(
                best,
                Found {
                    path: path.clone(),
                    span: k.span(),
                    value: None,
                },
            );
        }
        locate_value(v, path, span, best);
    }
}

fn locate_value<'d, 'a>(
    v: &'d toml::Spanned<toml::de::DeValue<'a>>,
    path: String,
    span: &Range<usize>,
    best: &mut Option<Found<'d, 'a>>,
) {
    use toml::de::DeValue;
    if contains(&v.span(), span) {
        consider(
            best,
            Found {
                path: path.clone(),
                span: v.span(),
                value: Some(v.get_ref()),
            },
        );
    }
    match v.get_ref() {
        DeValue::Table(t) => locate_table(t, &path, span, best),
        DeValue::Array(a) => {
            for (i, item) in a.iter().enumerate() {
                locate_value(item, format!("{path}[{i}]"), span, best);
            }
        }
        _ => {}
    }
}

/// A key or a value of the document, with its field path.
struct Node<'d, 'a> {
    path: String,
    span: Range<usize>,
    /// Set for a key.
    key: Option<&'d str>,
    /// Set for a value.
    value: Option<&'d toml::de::DeValue<'a>>,
}

/// Every key and value under `v`, in document order.
fn descendants<'d, 'a>(v: &'d toml::de::DeValue<'a>, path: &str, out: &mut Vec<Node<'d, 'a>>) {
    use toml::de::DeValue;
    let value = |out: &mut Vec<Node<'d, 'a>>, p: String, item: &'d toml::Spanned<DeValue<'a>>| {
        out.push(Node {
            path: p.clone(),
            span: item.span(),
            key: None,
            value: Some(item.get_ref()),
        });
        descendants(item.get_ref(), &p, out);
    };
    match v {
        DeValue::Table(t) => {
            for (k, item) in t.iter() {
                let p = join(path, k.get_ref().as_ref());
                out.push(Node {
                    path: p.clone(),
                    span: k.span(),
                    key: Some(k.get_ref().as_ref()),
                    value: None,
                });
                value(out, p, item);
            }
        }
        DeValue::Array(a) => {
            for (i, item) in a.iter().enumerate() {
                value(out, format!("{path}[{i}]"), item);
            }
        }
        _ => {}
    }
}

/// How serde's messages show an unexpected scalar (`serde::de::Unexpected`).
fn shown_as(v: &toml::de::DeValue<'_>) -> Option<String> {
    use toml::de::DeValue;
    Some(match v {
        DeValue::String(s) => format!("string {s:?}"),
        DeValue::Integer(i) => format!("integer `{}`", i.as_str().parse::<i128>().ok()?),
        DeValue::Float(f) => {
            let x = f.as_str().parse::<f64>().ok()?;
            let mut t = x.to_string();
            if !t.contains(['.', 'e', 'E']) {
                t.push_str(".0");
            }
            format!("floating point `{t}`")
        }
        DeValue::Boolean(b) => format!("boolean `{b}`"),
        _ => return None,
    })
}

/// Finds, inside a table that serde reported as a whole, the key or value its message names.
fn refine(v: &toml::de::DeValue<'_>, path: &str, message: &str) -> Option<(String, Range<usize>)> {
    use toml::de::DeValue;
    if !matches!(v, DeValue::Table(_)) {
        return None;
    }
    let mut all = Vec::new();
    descendants(v, path, &mut all);
    if let Some(name) = backticked(message, "unknown field `") {
        return all
            .into_iter()
            .find(|n| n.key == Some(name))
            .map(|n| (n.path, n.span));
    }
    if let Some(name) = backticked(message, "missing field `") {
        // an array item lacking a key its siblings have
        return all.into_iter().find_map(|n| match n.value {
            Some(DeValue::Array(a)) => {
                let has = |t: &toml::Spanned<DeValue<'_>>| {
                    t.get_ref()
                        .as_table()
                        .map(|t| t.iter().any(|(k, _)| k.get_ref().as_ref() == name))
                };
                let lacking = a.iter().position(|t| has(t) == Some(false))?;
                a.iter()
                    .any(|t| has(t) == Some(true))
                    .then(|| (format!("{}[{lacking}]", n.path), a[lacking].span()))
            }
            _ => None,
        });
    }
    if let Some(rest) = message
        .strip_prefix("invalid type: ")
        .or_else(|| message.strip_prefix("invalid value: "))
        .or_else(|| message.strip_prefix("unknown variant "))
    {
        if let Some(name) = backticked(message, "unknown variant `") {
            return all
                .into_iter()
                .find(|n| matches!(n.value, Some(DeValue::String(s)) if s == name))
                .map(|n| (n.path, n.span));
        }
        return all
            .into_iter()
            .find(|n| {
                n.value
                    .and_then(shown_as)
                    .is_some_and(|t| rest.starts_with(&t))
            })
            .map(|n| (n.path, n.span));
    }
    if let Some(rest) = message.strip_prefix("invalid length ") {
        let len: usize = rest.split(',').next()?.parse().ok()?;
        return all
            .into_iter()
            .find(|n| matches!(n.value, Some(DeValue::Array(a)) if a.len() == len))
            .map(|n| (n.path, n.span));
    }
    None
}

fn vec2(a: [f64; 2]) -> Vector2<f64> {
    Vector2::new(a[0], a[1])
}

fn whole_multiple(big: f64, small: f64) -> bool {
    let k = (big / small).round();
    k >= 1.0 && (big - k * small).abs() <= MULTIPLE_TOL * big.abs().max(small)
}

fn shape_kind(
    ctx: &Ctx,
    field: &str,
    s: &file::ShapeEntry,
) -> Result<(ShapeKind, Option<Vector2<f64>>), ScenarioError> {
    use file::ShapeEntry as S;
    Ok(match s {
        S::Disc { radius_m, offset_m } => (
            ShapeKind::Disc {
                radius: ctx.positive(&format!("{field}.radius_m"), *radius_m)?,
            },
            offset_m.map(vec2),
        ),
        S::Box {
            half_extents_m,
            offset_m,
        } => {
            ctx.positive(&format!("{field}.half_extents_m"), half_extents_m[0])?;
            ctx.positive(&format!("{field}.half_extents_m"), half_extents_m[1])?;
            (
                ShapeKind::Box {
                    half_extents: vec2(*half_extents_m),
                },
                offset_m.map(vec2),
            )
        }
        S::Capsule {
            half_length_m,
            radius_m,
            offset_m,
        } => (
            ShapeKind::Capsule {
                half_length: ctx.non_negative(&format!("{field}.half_length_m"), *half_length_m)?,
                radius: ctx.positive(&format!("{field}.radius_m"), *radius_m)?,
            },
            offset_m.map(vec2),
        ),
        S::Polygon { vertices_m } => {
            let v: Vec<_> = vertices_m.iter().map(|&p| vec2(p)).collect();
            if v.len() < 3 {
                return Err(ctx.err(
                    &format!("{field}.vertices_m"),
                    "a polygon needs at least 3 vertices",
                ));
            }
            // convex and counter-clockwise: every turn is a left turn
            for k in 0..v.len() {
                let (a, b, c) = (v[k], v[(k + 1) % v.len()], v[(k + 2) % v.len()]);
                let cross = (b - a).perp(&(c - b));
                if cross <= 0.0 {
                    return Err(ctx.err(
                        &format!("{field}.vertices_m"),
                        format!("vertices must form a convex polygon listed counter-clockwise; the turn at vertex {} is not a left turn", (k + 1) % v.len()),
                    ));
                }
            }
            (ShapeKind::Polygon { vertices: v }, None)
        }
    })
}

/// Builds a reference trajectory from its section (`prefix` names it in messages).
fn reference_trajectory(
    ctx: &Ctx,
    prefix: &str,
    r: &file::ReferenceSection,
) -> Result<Trajectory, ScenarioError> {
    Ok(match r {
        file::ReferenceSection::Unicycle { start, segments } => {
            if segments.is_empty() {
                return Err(ctx.err(&format!("{prefix}.segments"), "needs at least one segment"));
            }
            let mut segs = Vec::with_capacity(segments.len());
            for (k, s) in segments.iter().enumerate() {
                let d = match s.duration_secs {
                    Some(d) => ctx.positive(&format!("{prefix}.segments[{k}].duration_secs"), d)?,
                    None if k + 1 == segments.len() => f64::INFINITY,
                    None => {
                        return Err(ctx.err(
                            &format!("{prefix}.segments[{k}]"),
                            "only the last segment may omit duration_secs",
                        ));
                    }
                };
                segs.push(UnicycleSegment {
                    duration_secs: d,
                    speed: s.speed_mps,
                    turn_rate: s.turn_rate_radps,
                });
            }
            Trajectory::unicycle(*start, &segs)
        }
        file::ReferenceSection::Lemniscate {
            centre_m,
            half_width_m,
            height_m,
            period_secs,
            rotation_rad,
        } => Trajectory::Lemniscate {
            centre: vec2(*centre_m),
            half_width: ctx.positive(&format!("{prefix}.half_width_m"), *half_width_m)?,
            half_height: ctx.positive(&format!("{prefix}.height_m"), *height_m)?,
            angular_freq: 2.0 * std::f64::consts::PI
                / ctx.positive(&format!("{prefix}.period_secs"), *period_secs)?,
            rotation: *rotation_rad,
        },
        file::ReferenceSection::Waypoints { points } => {
            if points.len() < 2 {
                return Err(ctx.err(&format!("{prefix}.points"), "needs at least two waypoints"));
            }
            for k in 1..points.len() {
                if points[k][0] <= points[k - 1][0] {
                    return Err(ctx.err(
                        &format!("{prefix}.points[{k}]"),
                        format!(
                            "time {} s does not follow {} s; waypoint times must increase strictly",
                            points[k][0],
                            points[k - 1][0]
                        ),
                    ));
                }
            }
            Trajectory::Spline(Spline::new(
                points.iter().map(|p| p[0]).collect(),
                points.iter().map(|p| Vector2::new(p[1], p[2])).collect(),
            ))
        }
    })
}

// --- [formation]: robots, graph and leaders generated from a shape

/// Largest number of robots a `[formation]` may generate (the same as for `[[robots]]`).
pub const MAX_FORMATION_ROBOTS: usize = limits::MAX_ROBOTS;
/// Largest number of edges a `[formation]` may generate (the same as for `[graph]`).
const MAX_FORMATION_EDGES: usize = limits::MAX_EDGES;
/// Default `formation.neighbour_radius`: nearest neighbours only.
pub const DEFAULT_NEIGHBOUR_RADIUS: f64 = 1.01;
/// Default `formation.neighbour_radius` of a square lattice: sides and diagonals, the smallest
/// rigid neighbourhood (a square grid of sides only can shear).
pub const DEFAULT_SQUARE_NEIGHBOUR_RADIUS: f64 = 1.5;

/// A formation's points in its frame and its edges `(i, j, d_ij)`, `i < j`, sorted.
struct Layout {
    points: Vec<Vector2<f64>>,
    edges: Vec<(usize, usize, f64)>,
}

fn shape_name(s: file::FormationShape) -> &'static str {
    use file::FormationShape as S;
    match s {
        S::Hexagonal => "hexagonal",
        S::Square => "square",
        S::Ring => "ring",
        S::Line => "line",
        S::Points => "points",
    }
}

/// The first entries of a list of robots, for messages about large formations.
fn some_of(v: &[usize]) -> String {
    const SHOWN: usize = 10;
    let head: Vec<String> = v.iter().take(SHOWN).map(|i| i.to_string()).collect();
    if v.len() > SHOWN {
        format!("[{}, …] ({} in all)", head.join(", "), v.len())
    } else {
        format!("[{}]", head.join(", "))
    }
}

/// Pairs of `points` at most `reach` apart in x (a superset of the pairs at most `reach` apart),
/// found with a sweep along x: `f(i, j)` is called once per candidate pair, `i < j`. The sweep
/// stops once more than [`MAX_FORMATION_EDGES`] pairs were kept (`f` returns whether it kept one).
fn sweep_pairs(points: &[Vector2<f64>], reach: f64, mut f: impl FnMut(usize, usize) -> bool) {
    let mut kept = 0usize;
    let mut order: Vec<usize> = (0..points.len()).collect();
    order.sort_by(|&a, &b| points[a].x.total_cmp(&points[b].x).then(a.cmp(&b)));
    for (k, &a) in order.iter().enumerate() {
        for &b in &order[k + 1..] {
            if points[b].x - points[a].x > reach {
                break;
            }
            if f(a.min(b), a.max(b)) {
                kept += 1;
                if kept > MAX_FORMATION_EDGES {
                    return;
                }
            }
        }
    }
}

/// The points of a triangular lattice nearest to its centre point, as integer coordinates
/// `(a, b)` on the basis `(1, 0)`, `(1/2, √3/2)`: ordered by distance from the centre (exact,
/// `a² + ab + b²`), then by angle in `[0, 2π)`, so index 0 is the centre and the patch grows
/// shell by shell.
fn hexagonal_cells(count: usize) -> Vec<(i64, i64)> {
    let angle = |a: i64, b: i64| {
        let (x, y) = (a as f64 + 0.5 * b as f64, b as f64 * 0.75f64.sqrt());
        let t = y.atan2(x);
        if t < 0.0 {
            t + std::f64::consts::TAU
        } else {
            t
        }
    };
    // a disc of radius r holds about 3.6 r² lattice points
    let mut r = (count as f64 / 3.0).sqrt().ceil() as i64 + 1;
    loop {
        // a² + ab + b² ≥ 3b²/4 (and 3a²/4), so |a|, |b| ≤ 2r/√3 < 2r on the disc
        let mut cells = Vec::new();
        for a in -2 * r..=2 * r {
            for b in -2 * r..=2 * r {
                let norm = a * a + a * b + b * b;
                if norm <= r * r {
                    cells.push((norm, angle(a, b), a, b));
                }
            }
        }
        if cells.len() >= count {
            cells.sort_by(|x, y| x.0.cmp(&y.0).then(x.1.total_cmp(&y.1)));
            return cells
                .into_iter()
                .take(count)
                .map(|(_, _, a, b)| (a, b))
                .collect();
        }
        r *= 2;
    }
}

/// Edges of a lattice given as integer cells: every pair whose squared lattice distance
/// `norm(Δa, Δb)` (in units of `d²`) is at most `radius²`; `d_ij = d √norm`.
fn lattice_edges(
    cells: &[(i64, i64)],
    points: &[Vector2<f64>],
    d: f64,
    radius: f64,
    norm: impl Fn(i64, i64) -> i64,
) -> Vec<(usize, usize, f64)> {
    let mut edges = Vec::new();
    sweep_pairs(points, radius * d * (1.0 + 1e-9), |i, j| {
        let n = norm(cells[j].0 - cells[i].0, cells[j].1 - cells[i].1);
        let keep = n as f64 <= radius * radius;
        if keep {
            edges.push((i, j, d * (n as f64).sqrt()));
        }
        keep
    });
    edges
}

fn formation_layout(ctx: &Ctx, fo: &file::FormationSection) -> Result<Layout, ScenarioError> {
    use file::FormationShape as S;
    let name = shape_name(fo.shape);
    if fo.count == Some(0) {
        return Err(ctx.err(
            "formation.count",
            "is 0; a formation needs at least one robot",
        ));
    }
    if let Some(c) = fo.count.filter(|&c| c > MAX_FORMATION_ROBOTS) {
        return Err(ctx.err(
            "formation.count",
            format!("is {c}; at most {MAX_FORMATION_ROBOTS} robots are accepted"),
        ));
    }
    let radius = match (fo.shape, fo.neighbour_radius) {
        (S::Ring | S::Line, Some(_)) => {
            return Err(ctx.err(
                "formation.neighbour_radius",
                format!(
                    "is not used with shape = \"{name}\": a {} links each robot to the next; remove it",
                    if fo.shape == S::Ring { "ring" } else { "line" }
                ),
            ));
        }
        (_, Some(r)) => ctx.positive("formation.neighbour_radius", r)?,
        (S::Square, None) => DEFAULT_SQUARE_NEIGHBOUR_RADIUS,
        (_, None) => DEFAULT_NEIGHBOUR_RADIUS,
    };
    let (points, edges, unit) = if fo.shape == S::Points {
        if fo.spacing_m.is_some() {
            return Err(ctx.err(
                "formation.spacing_m",
                "is not used with shape = \"points\": points_m are in metres and each edge's d_ij is its points' distance; remove it",
            ));
        }
        let n = fo.points_m.len();
        if n == 0 {
            return Err(ctx.err(
                "formation.points_m",
                "is missing or empty; shape = \"points\" needs at least one point [x, y] (m)",
            ));
        }
        if n > MAX_FORMATION_ROBOTS {
            return Err(ctx.err(
                "formation.points_m",
                format!("has {n} points; at most {MAX_FORMATION_ROBOTS} robots are accepted"),
            ));
        }
        if let Some(c) = fo.count.filter(|&c| c != n) {
            return Err(ctx.err(
                "formation.count",
                format!(
                    "is {c}, but points_m has {n} points; give the same number or leave count out"
                ),
            ));
        }
        let points: Vec<Vector2<f64>> = fo.points_m.iter().map(|&p| vec2(p)).collect();
        // the smallest point distance, with a sweep that narrows as it finds closer pairs
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&a, &b| points[a].x.total_cmp(&points[b].x).then(a.cmp(&b)));
        let mut closest = (f64::INFINITY, 0, 0);
        for (k, &a) in order.iter().enumerate() {
            for &b in &order[k + 1..] {
                if points[b].x - points[a].x > closest.0 {
                    break;
                }
                let dist = (points[b] - points[a]).norm();
                if dist < closest.0 {
                    closest = (dist, a.min(b), a.max(b));
                }
            }
        }
        let (dmin, a, b) = closest;
        if dmin == 0.0 {
            return Err(ctx.err(
                &format!("formation.points_m[{b}]"),
                format!("is the same point as points_m[{a}]; two robots cannot start in one place"),
            ));
        }
        let mut edges = Vec::new();
        if n > 1 {
            let reach = radius * dmin;
            sweep_pairs(&points, reach, |i, j| {
                let dist = (points[j] - points[i]).norm();
                let keep = dist <= reach;
                if keep {
                    edges.push((i, j, dist));
                }
                keep
            });
        }
        (
            points,
            edges,
            format!("the smallest point distance {dmin} m"),
        )
    } else {
        if !fo.points_m.is_empty() {
            return Err(ctx.err(
                "formation.points_m",
                format!("is only for shape = \"points\"; a {name} formation places its robots from count and spacing_m"),
            ));
        }
        let count = fo.count.ok_or_else(|| {
            ctx.err(
                "formation.count",
                format!("is missing; a {name} formation needs the number of robots"),
            )
        })?;
        let d = ctx.positive(
            "formation.spacing_m",
            fo.spacing_m.ok_or_else(|| {
                ctx.err(
                    "formation.spacing_m",
                    format!("is missing; a {name} formation needs its lattice constant (m)"),
                )
            })?,
        )?;
        let (points, edges) = match fo.shape {
            S::Hexagonal => {
                let cells = hexagonal_cells(count);
                let h = 0.75f64.sqrt();
                let points: Vec<_> = cells
                    .iter()
                    .map(|&(a, b)| d * Vector2::new(a as f64 + 0.5 * b as f64, h * b as f64))
                    .collect();
                let edges = lattice_edges(&cells, &points, d, radius, |a, b| a * a + a * b + b * b);
                (points, edges)
            }
            S::Square => {
                // count ≤ MAX_FORMATION_ROBOTS, so the casts are exact
                let cols = (count as f64).sqrt().ceil() as usize;
                let cells: Vec<(i64, i64)> = (0..count)
                    .map(|k| ((k % cols) as i64, (k / cols) as i64))
                    .collect();
                let points: Vec<_> = cells
                    .iter()
                    .map(|&(a, b)| d * Vector2::new(a as f64, b as f64))
                    .collect();
                let edges = lattice_edges(&cells, &points, d, radius, |a, b| a * a + b * b);
                (points, edges)
            }
            S::Ring => {
                let points: Vec<_> = if count == 1 {
                    vec![Vector2::zeros()]
                } else {
                    // the chord 2R sin(π/N) between consecutive points is d
                    let r = d / (2.0 * (std::f64::consts::PI / count as f64).sin());
                    (0..count)
                        .map(|k| {
                            let a = std::f64::consts::TAU * k as f64 / count as f64;
                            r * Vector2::new(a.cos(), a.sin())
                        })
                        .collect()
                };
                let mut edges: Vec<_> = (0..count.saturating_sub(1))
                    .map(|i| (i, i + 1, d))
                    .collect();
                if count > 2 {
                    edges.push((0, count - 1, d));
                }
                (points, edges)
            }
            S::Line | S::Points => {
                let points = (0..count)
                    .map(|k| Vector2::new(d * k as f64, 0.0))
                    .collect();
                let edges = (0..count.saturating_sub(1))
                    .map(|i| (i, i + 1, d))
                    .collect();
                (points, edges)
            }
        };
        (points, edges, format!("spacing_m = {d} m"))
    };
    if edges.len() > MAX_FORMATION_EDGES {
        return Err(ctx.err(
            "formation.neighbour_radius",
            format!("is {radius}; it links more than the {MAX_FORMATION_EDGES} pairs accepted"),
        ));
    }
    let mut edges = edges;
    edges.sort_by_key(|&(i, j, _)| (i, j));
    // connected, as the paper assumes (only a small neighbour_radius can break it)
    let n = points.len();
    if let Err(e) = Graph::new(n, &edges) {
        let reason = match &e {
            GraphError::Disconnected { unreached } => format!(
                "is {radius}; edges link points at most {radius} × {unit} apart, which leaves robots {} unreachable from robot 0: the graph must be connected",
                some_of(unreached)
            ),
            _ => e.to_string(),
        };
        return Err(ctx.err("formation.neighbour_radius", reason));
    }
    Ok(Layout { points, edges })
}

/// With a `[formation]`, the file with the robots, graph and leaders it generates, as if they
/// had been written out (the same checks then apply); `None` without one.
fn expand_formation(ctx: &Ctx, f: &ScenarioFile) -> Result<Option<ScenarioFile>, ScenarioError> {
    let Some(fo) = &f.formation else {
        return Ok(None);
    };
    if !f.robots.is_empty() {
        return Err(ctx.err(
            "robots",
            "cannot be given together with [formation], which generates the robots; remove the [[robots]] entries or the [formation] section",
        ));
    }
    if f.graph.is_some() {
        return Err(ctx.err(
            "graph",
            "cannot be given together with [formation], which generates the graph (formation.neighbour_radius); remove [graph] or the [formation] section",
        ));
    }
    if !f.leaders.is_empty() {
        return Err(ctx.err(
            "leaders",
            "cannot be given together with [formation], which places the leaders (formation.leaders) and their offsets; remove the [[leaders]] entries",
        ));
    }
    let layout = formation_layout(ctx, fo)?;
    let n = layout.points.len();

    // leaders: indices of points; offsets δ_k = q_lk − q_l1, so (8) holds
    let leaders = match &fo.leaders {
        Some(l) => l.clone(),
        None if n >= 2 => vec![0, 1],
        None => vec![0],
    };
    if leaders.is_empty() {
        return Err(ctx.err(
            "formation.leaders",
            "is empty; at least one leader is needed (an index of the formation's points)",
        ));
    }
    for (k, &l) in leaders.iter().enumerate() {
        if l >= n {
            return Err(ctx.err(
                &format!("formation.leaders[{k}]"),
                format!(
                    "is {l}, which does not exist: the formation has {n} robots (indices 0 to {})",
                    n - 1
                ),
            ));
        }
        if let Some(prev) = leaders[..k].iter().position(|&p| p == l) {
            return Err(ctx.err(
                &format!("formation.leaders[{k}]"),
                format!("repeats formation.leaders[{prev}] = {l}; each robot tracks at most one virtual leader"),
            ));
        }
    }
    let q1 = layout.points[leaders[0]];

    // initial poses: leader 1's point on virtual leader 1 at t = 0, the formation frame turned
    // to its heading, plus the seeded perturbation
    let unicycle = f.robot.kind == RobotKind::Unicycle;
    let heading = match fo.heading_rad {
        Some(_) if !unicycle => {
            return Err(ctx.err(
                "formation.heading_rad",
                "only unicycles have a heading; remove it for point masses",
            ));
        }
        h => h.unwrap_or(0.0),
    };
    let amp = ctx.non_negative("formation.perturbation_m", fo.perturbation_m)?;
    let r1 = reference_trajectory(ctx, "reference", &f.reference)?.sample(0.0);
    let (s, c) = r1.heading.sin_cos();
    let rot = |v: Vector2<f64>| Vector2::new(c * v.x - s * v.y, s * v.x + c * v.y);
    let mut rng = {
        use rand::SeedableRng;
        rand_chacha::ChaCha8Rng::seed_from_u64(fo.seed)
    };
    let mut draw = || -> f64 {
        use rand::Rng;
        match fo.perturbation {
            file::PerturbationKind::Uniform => amp * (2.0 * rng.random::<f64>() - 1.0),
            file::PerturbationKind::Gaussian => {
                amp * rng.sample::<f64, _>(rand_distr::StandardNormal)
            }
        }
    };
    let robots = layout
        .points
        .iter()
        .map(|&q| {
            let mut p = r1.position + rot(q - q1);
            if amp > 0.0 {
                p.x += draw();
                p.y += draw();
            }
            file::RobotEntry {
                pose: if unicycle {
                    vec![p.x, p.y, r1.heading + heading]
                } else {
                    vec![p.x, p.y]
                },
                velocity: None,
                theta_hat0: None,
                mass_kg: None,
            }
        })
        .collect();
    let edges = layout
        .edges
        .iter()
        .map(|&(i, j, d)| file::EdgeEntry { i, j, spacing_m: d })
        .collect();
    let leaders = leaders
        .iter()
        .map(|&l| {
            let delta = layout.points[l] - q1;
            file::LeaderEntry {
                robot: l,
                offset_m: [delta.x, delta.y],
                reference: None,
            }
        })
        .collect();
    let mut out = f.clone();
    out.robots = robots;
    out.graph = Some(file::GraphSection::Edges { edges });
    out.leaders = leaders;
    Ok(Some(out))
}

fn validate(file: ScenarioFile, ctx: &Ctx, ov: Overrides) -> Result<Model, ScenarioError> {
    // a [formation] becomes the robots, graph and leaders it stands for; the model keeps the
    // file as written
    let expanded = expand_formation(ctx, &file)?;
    let f = expanded.as_ref().unwrap_or(&file);
    let name = match &f.name {
        Some(n) if n.trim().is_empty() => return Err(ctx.err("name", "must not be empty")),
        Some(n) if matches!(n.trim(), "." | "..") || n.contains('\0') => {
            return Err(ctx.err(
                "name",
                format!("is `{n}`; it names the output folder out/<name>, so it must be a plain folder name"),
            ));
        }
        Some(n) if n.contains(['/', '\\']) => {
            return Err(ctx.err(
                "name",
                "must not contain path separators (it names the output folder)",
            ));
        }
        Some(n) => n.clone(),
        None => ctx.file.file_stem().map_or_else(
            || "scenario".to_string(),
            |s| s.to_string_lossy().into_owned(),
        ),
    };

    // --- time
    let sim = &f.simulation;
    let dur_flag = ov.duration_secs.map(|_| "--duration");
    let dt_flag = if ov.dt_is_physics {
        None
    } else {
        ov.dt_secs.map(|_| "--dt")
    };
    let pdt_flag = if ov.dt_is_physics {
        ov.dt_secs.map(|_| "--dt")
    } else {
        None
    };
    // NaN can come from the command line
    if sim.duration_secs.is_nan() || sim.duration_secs <= 0.0 {
        return Err(ctx.err_flag(
            "simulation.duration_secs",
            dur_flag,
            format!("is {} s; it must be > 0", sim.duration_secs),
        ));
    }
    if sim.duration_secs > MAX_DURATION {
        return Err(ctx.err_flag(
            "simulation.duration_secs",
            dur_flag,
            format!(
                "is {} s; more than {MAX_DURATION:e} s is not a sensible run",
                sim.duration_secs
            ),
        ));
    }
    if sim.output_every_secs <= 0.0 || sim.output_every_secs > sim.duration_secs {
        return Err(ctx.err(
            "simulation.output_every_secs",
            format!(
                "is {} s; it must be > 0 and at most the duration ({} s)",
                sim.output_every_secs, sim.duration_secs
            ),
        ));
    }
    for (field, flag, dt) in [
        ("simulation.dt_secs", dt_flag, sim.dt_secs),
        ("physics.dt_secs", pdt_flag, f.physics.dt_secs),
    ] {
        if dt.is_nan() || dt <= 0.0 {
            return Err(ctx.err_flag(field, flag, format!("is {dt} s; a step must be > 0")));
        }
        if dt > MAX_DT {
            return Err(ctx.err_flag(
                field,
                flag,
                format!("is {dt} s; steps above {MAX_DT} s are absurd for these dynamics"),
            ));
        }
        if sim.duration_secs / dt > MAX_STEPS {
            return Err(ctx.err_flag(
                field,
                flag,
                format!(
                    "gives {:.3e} steps for {} s; at most {MAX_STEPS:e} steps are accepted",
                    sim.duration_secs / dt,
                    sim.duration_secs
                ),
            ));
        }
        if !whole_multiple(sim.output_every_secs, dt) {
            return Err(match flag {
                Some(_) => ctx.err_flag(field, flag, format!("is {dt} s, but the output interval simulation.output_every_secs = {} s is not a whole multiple of it", sim.output_every_secs)),
                None => ctx.err("simulation.output_every_secs", format!("is {} s, not a whole multiple of the step {field} = {dt} s", sim.output_every_secs)),
            });
        }
    }
    if !whole_multiple(sim.duration_secs, sim.dt_secs) {
        return Err(ctx.err_flag(
            "simulation.duration_secs",
            dur_flag.or(dt_flag),
            format!(
                "is {} s, not a whole multiple of the step {} s",
                sim.duration_secs, sim.dt_secs
            ),
        ));
    }
    let integrator = integrator(ctx, sim, ov)?;
    let control_period = f.physics.control_period_secs.unwrap_or(f.physics.dt_secs);
    if !whole_multiple(control_period, f.physics.dt_secs) {
        return Err(ctx.err("physics.control_period_secs", format!("is {control_period} s; it must be a whole multiple (≥ 1) of physics.dt_secs = {} s", f.physics.dt_secs)));
    }
    if !whole_multiple(sim.output_every_secs, control_period) {
        return Err(ctx.err(
            "physics.control_period_secs",
            format!(
                "is {control_period} s, but the output interval {} s is not a whole multiple of it",
                sim.output_every_secs
            ),
        ));
    }

    // --- robots
    let n = f.robots.len();
    if n == 0 {
        return Err(ctx.err(
            "robots",
            "there must be at least one robot ([[robots]] entries, or a [formation])",
        ));
    }
    if n > limits::MAX_ROBOTS {
        return Err(ctx.err(
            "robots",
            format!(
                "has {n} robots; at most {} are accepted (limits::MAX_ROBOTS)",
                limits::MAX_ROBOTS
            ),
        ));
    }
    let r = &f.robot;
    ctx.mass("robot.mass_kg", r.mass_kg)?;
    let default_shape_offset;
    let unicycle = match r.kind {
        RobotKind::Unicycle => {
            let need = |v: Option<f64>, key: &str| {
                v.ok_or_else(|| ctx.err(&format!("robot.{key}"), "is missing; a unicycle needs it"))
            };
            let p = UnicycleParams {
                mass: r.mass_kg,
                yaw_inertia_com: ctx.positive(
                    "robot.yaw_inertia_com_kgm2",
                    need(r.yaw_inertia_com_kgm2, "yaw_inertia_com_kgm2")?,
                )?,
                com_offset: need(r.com_offset_m, "com_offset_m")?,
                half_track: ctx
                    .positive("robot.half_track_m", need(r.half_track_m, "half_track_m")?)?,
            };
            default_shape_offset = Vector2::new(p.com_offset, 0.0);
            Some(p)
        }
        RobotKind::PointMass => {
            for (v, key) in [
                (r.yaw_inertia_com_kgm2, "yaw_inertia_com_kgm2"),
                (r.com_offset_m, "com_offset_m"),
                (r.half_track_m, "half_track_m"),
            ] {
                if v.is_some() {
                    return Err(ctx.err(
                        &format!("robot.{key}"),
                        "only unicycles have this; remove it for point masses",
                    ));
                }
            }
            default_shape_offset = Vector2::zeros();
            None
        }
    };
    let (shape_kind_, shape_offset) = match &r.shape {
        Some(s) => shape_kind(ctx, "robot.shape", s)?,
        None => (
            ShapeKind::Disc {
                radius: DEFAULT_RADIUS,
            },
            None,
        ),
    };
    let body_shape = BodyShape {
        kind: shape_kind_,
        offset: shape_offset.unwrap_or(default_shape_offset),
        angle: 0.0,
    };
    let n_params = if unicycle.is_some() { 3 } else { 1 };
    let theta_from = |field: &str, v: &[f64]| -> Result<Theta, ScenarioError> {
        if v.len() != n_params {
            return Err(ctx.err(
                field,
                format!(
                    "has {} values; a {} has {n_params} parameter(s) ({})",
                    v.len(),
                    if n_params == 3 {
                        "unicycle"
                    } else {
                        "point mass"
                    },
                    if n_params == 3 { "m11, m12, c" } else { "m" }
                ),
            ));
        }
        let mut t = Theta::zeros();
        t.as_mut_slice()[..n_params].copy_from_slice(v);
        Ok(t)
    };
    let theta_default = theta_from("adaptation.theta_hat0", &f.adaptation.theta_hat0)?;
    let mut robots = Vec::with_capacity(n);
    let mut initial = Vec::with_capacity(n);
    let mut theta_hat0 = Vec::with_capacity(n);
    for (i, e) in f.robots.iter().enumerate() {
        let base = format!("robots[{i}]");
        let model = match (unicycle, e.mass_kg) {
            (Some(_), Some(_)) => return Err(ctx.err(&format!("{base}.mass_kg"), "per-robot mass is for point masses; a unicycle's mass properties come from [robot]")),
            (Some(p), None) => RobotModel::Unicycle(p),
            (None, m) => RobotModel::PointMass { mass: ctx.mass(&format!("{base}.mass_kg"), m.unwrap_or(r.mass_kg))? },
        };
        let want = if unicycle.is_some() { 3 } else { 2 };
        if e.pose.len() != want {
            return Err(ctx.err(
                &format!("{base}.pose"),
                format!(
                    "has {} values; expected {want} ({})",
                    e.pose.len(),
                    if want == 3 {
                        "x m, y m, psi rad"
                    } else {
                        "x m, y m"
                    }
                ),
            ));
        }
        let v = e.velocity.map(vec2).unwrap_or_default();
        let state = match model {
            RobotModel::Unicycle(p) => RobotState {
                position: Vector2::new(e.pose[0], e.pose[1]),
                heading: e.pose[2],
                // velocity = (u, ω) → ν = (u + bω, u − bω)
                nu: Vector2::new(v.x + p.half_track * v.y, v.x - p.half_track * v.y),
            },
            RobotModel::PointMass { .. } => RobotState {
                position: Vector2::new(e.pose[0], e.pose[1]),
                heading: 0.0,
                nu: v,
            },
        };
        let th = match &e.theta_hat0 {
            Some(t) => theta_from(&format!("{base}.theta_hat0"), t)?,
            None => theta_default,
        };
        robots.push(model);
        initial.push(state);
        theta_hat0.push(th);
    }
    // coincident robots have no direction between them (the potentials' gradients and the
    // formation generator refuse them too)
    {
        let key = |i: usize| (initial[i].position.x, initial[i].position.y);
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&a, &b| {
            key(a)
                .partial_cmp(&key(b))
                .unwrap_or(std::cmp::Ordering::Equal)
        });
        if let Some(w) = order.windows(2).find(|w| key(w[0]) == key(w[1])) {
            let (a, b) = (w[0].min(w[1]), w[0].max(w[1]));
            return Err(ctx.err(
                &format!("robots[{b}].pose"),
                format!(
                    "puts robot {b} on robot {a} (both at ({}, {})); robots must start apart",
                    key(a).0,
                    key(a).1
                ),
            ));
        }
    }

    // --- graph
    let Some(graph_section) = &f.graph else {
        return Err(ctx.err(
            "graph",
            "missing field `graph`: give a [graph] section (or a [formation] instead of [[robots]] and [graph])",
        ));
    };
    let edge_count = match graph_section {
        file::GraphSection::Complete { .. } => n * (n - 1) / 2,
        file::GraphSection::Ring { .. } | file::GraphSection::Path { .. } => n,
        file::GraphSection::Edges { edges } => edges.len(),
    };
    if edge_count > limits::MAX_EDGES {
        return Err(ctx.err(
            "graph",
            format!(
                "has {edge_count} edges; at most {} are accepted (limits::MAX_EDGES), so a complete graph can join at most 2,000 robots",
                limits::MAX_EDGES
            ),
        ));
    }
    let edges: Vec<(usize, usize, f64)> = match graph_section {
        file::GraphSection::Complete { spacing_m } => (0..n)
            .flat_map(|i| (i + 1..n).map(move |j| (i, j, *spacing_m)))
            .collect(),
        file::GraphSection::Ring { spacing_m } => {
            let mut e: Vec<_> = (0..n.saturating_sub(1))
                .map(|i| (i, i + 1, *spacing_m))
                .collect();
            if n > 2 {
                e.push((n - 1, 0, *spacing_m));
            }
            e
        }
        file::GraphSection::Path { spacing_m } => (0..n.saturating_sub(1))
            .map(|i| (i, i + 1, *spacing_m))
            .collect(),
        file::GraphSection::Edges { edges } => {
            edges.iter().map(|e| (e.i, e.j, e.spacing_m)).collect()
        }
    };
    let explicit = matches!(graph_section, file::GraphSection::Edges { .. });
    let graph = if f.references.is_empty() {
        Graph::new(n, &edges)
    } else {
        Graph::with_components(n, &edges)
    };
    let graph = graph.map_err(|e| {
        let field = match &e {
            GraphError::NoSuchRobot { edge, .. }
            | GraphError::SelfLoop { edge, .. }
            | GraphError::Duplicate { edge, .. }
            | GraphError::BadSpacing { edge, .. } => {
                if explicit {
                    format!("graph.edges[{edge}]")
                } else {
                    "graph.spacing_m".to_string()
                }
            }
            GraphError::Disconnected { .. } if explicit => "graph.edges".to_string(),
            GraphError::Disconnected { .. } => "graph".to_string(),
        };
        let reason = match &e {
            GraphError::NoSuchRobot {
                edge, i, j, missing, ..
            } => format!(
                "edge {edge} ({i}–{j}) names robot {missing}, which does not exist: there are {n} robots (indices 0 to {})",
                n - 1
            ),
            GraphError::Duplicate { .. } => format!(
                "{e}; edges are undirected, so each pair of robots may appear only once"
            ),
            _ => e.to_string(),
        };
        ctx.err(&field, reason)
    })?;
    if n > 1 && graph.edges().is_empty() {
        return Err(ctx.err("graph", "has no edges"));
    }

    // --- potential
    let edge_potentials: Vec<PairPotential> = match &f.potential {
        file::PotentialSection::Paper {
            attraction,
            repulsion,
        } => {
            ctx.positive("potential.attraction", *attraction)?;
            if *repulsion <= *attraction {
                return Err(ctx.err("potential.repulsion", format!("is {repulsion}; it must exceed potential.attraction = {attraction} so that c = d²/ln(b/a) is positive")));
            }
            graph
                .edges()
                .iter()
                .map(|e| PairPotential::paper(*attraction, *repulsion, e.spacing))
                .collect()
        }
        file::PotentialSection::Barrier { gain } => {
            ctx.positive("potential.gain", *gain)?;
            graph
                .edges()
                .iter()
                .map(|e| PairPotential::Barrier {
                    gain: *gain,
                    spacing: e.spacing,
                })
                .collect()
        }
    };

    // --- controller
    let c = &f.controller;
    let (k_w, k_r) = match unicycle {
        Some(_) => (
            ctx.positive(
                "controller.k_w",
                c.k_w.ok_or_else(|| {
                    ctx.err("controller.k_w", "is missing; the unicycle law needs it")
                })?,
            )?,
            ctx.positive(
                "controller.k_r",
                c.k_r.ok_or_else(|| {
                    ctx.err("controller.k_r", "is missing; the unicycle law needs it")
                })?,
            )?,
        ),
        None => {
            for (v, key) in [(c.k_w, "k_w"), (c.k_r, "k_r")] {
                if v.is_some() {
                    return Err(ctx.err(
                        &format!("controller.{key}"),
                        "only the unicycle law has this gain; remove it for point masses",
                    ));
                }
            }
            (0.0, 0.0)
        }
    };
    let gains = Gains {
        k_d: ctx.positive("controller.k_d", c.k_d)?,
        k_f: ctx.positive("controller.k_f", c.k_f)?,
        k_w,
        k_r,
    };

    // --- adaptation
    let a = &f.adaptation;
    let gamma = match &a.gamma {
        file::ScalarOrVec::Scalar(g) => {
            ctx.positive("adaptation.gamma", *g)?;
            let mut v = Theta::zeros();
            v.as_mut_slice()[..n_params].fill(*g);
            v
        }
        file::ScalarOrVec::Vec(g) => {
            let mut v = theta_from("adaptation.gamma", g)?;
            for k in 0..n_params {
                v[k] = ctx.positive(&format!("adaptation.gamma[{k}]"), v[k])?;
            }
            v
        }
    };
    ctx.positive("adaptation.bound", a.bound)?;
    for (i, m) in robots.iter().enumerate() {
        let ts = m.theta_star().norm();
        if a.bound <= ts {
            return Err(ctx.err(
                "adaptation.bound",
                format!(
                    "is {}; (16) needs M_θ > |θ*|, and robot {i} has |θ*| = {ts:.6}",
                    a.bound
                ),
            ));
        }
        if theta_hat0[i].norm() > a.bound {
            let field = if f.robots[i].theta_hat0.is_some() {
                format!("robots[{i}].theta_hat0")
            } else {
                "adaptation.theta_hat0".into()
            };
            return Err(ctx.err(
                &field,
                format!(
                    "|θ̂(0)| = {:.6} lies outside the projection ball |θ̂| ≤ M_θ = {}",
                    theta_hat0[i].norm(),
                    a.bound
                ),
            ));
        }
    }
    let adaptation = AdaptiveLaw {
        gamma,
        bound: a.bound,
        enabled: a.enabled,
    };

    // --- references
    let mut trajectories = vec![reference_trajectory(ctx, "reference", &f.reference)?];
    let mut reference_names: Vec<&str> = vec!["reference"];
    for (name, r) in &f.references {
        trajectories.push(reference_trajectory(ctx, &format!("references.{name}"), r)?);
        reference_names.push(name);
    }

    // --- leaders
    if f.leaders.is_empty() {
        // absent (now that it has a default) or `leaders = []`
        let absent = find_span(ctx.doc, "leaders").is_none();
        return Err(ctx.err(
            "leaders",
            if absent {
                "missing field `leaders`: at least one leader is needed ([[leaders]] with robot = index)"
            } else {
                "at least one leader is needed ([[leaders]] with robot = index)"
            },
        ));
    }
    if f.leaders.len() > n {
        return Err(ctx.err(
            "leaders",
            format!(
                "{} leaders for {n} robots; there can be at most one per robot (m ≤ N)",
                f.leaders.len()
            ),
        ));
    }
    let mut leader_of = vec![None; n];
    let mut leader_robots = Vec::new();
    let mut offsets = Vec::new();
    let mut family = Vec::new();
    for (k, l) in f.leaders.iter().enumerate() {
        if l.robot >= n {
            return Err(ctx.err(
                &format!("leaders[{k}].robot"),
                format!(
                    "is {}, which does not exist: there are {n} robots (indices 0 to {})",
                    l.robot,
                    n - 1
                ),
            ));
        }
        if let Some(prev) = leader_of[l.robot] {
            return Err(ctx.err(
                &format!("leaders[{k}].robot"),
                format!(
                    "robot {} already tracks virtual leader {}",
                    l.robot,
                    prev + 1
                ),
            ));
        }
        leader_of[l.robot] = Some(k);
        leader_robots.push(l.robot);
        offsets.push(vec2(l.offset_m));
        family.push(match &l.reference {
            None => 0,
            Some(name) => reference_names
                .iter()
                .position(|n| n == name)
                .filter(|&p| p > 0)
                .ok_or_else(|| {
                    ctx.err(
                        &format!("leaders[{k}].reference"),
                        format!(
                            "names `{name}`, but [references] has {}",
                            if f.references.is_empty() {
                                "no entries".to_string()
                            } else {
                                f.references
                                    .keys()
                                    .map(|k| format!("`{k}`"))
                                    .collect::<Vec<_>>()
                                    .join(", ")
                            }
                        ),
                    )
                })?,
        });
    }
    // several references make several formations: each connected part of the graph needs a leader
    if trajectories.len() > 1 {
        let comp = graph.components();
        let n_comp = comp.iter().copied().max().map_or(0, |c| c + 1);
        for c in 0..n_comp {
            if !leader_robots.iter().any(|&r| comp[r] == c) {
                let members: Vec<usize> = (0..n).filter(|&i| comp[i] == c).collect();
                return Err(ctx.err("graph", format!("robots {members:?} are connected to no leader: with several references, every part of the graph needs a leader")));
            }
        }
    }
    // (8): an edge between two leaders must match their virtual leaders' distance
    for (ei, e) in graph.edges().iter().enumerate() {
        if let (Some(a), Some(b)) = (leader_of[e.i], leader_of[e.j])
            && family[a] == family[b]
        {
            let dist = (offsets[a] - offsets[b]).norm();
            if (dist - e.spacing).abs() > COMPAT_TOL * (1.0 + e.spacing) {
                let (a, b) = (a.min(b), a.max(b));
                let edge = if explicit {
                    format!("graph.edges[{ei}]")
                } else {
                    "graph.spacing_m".to_string()
                };
                let round = |x: f64| (x * 1e9).round() / 1e9;
                return Err(ctx.err(&format!("leaders[{b}].offset_m"), format!(
                    "incompatible with the graph: robots {} and {} both lead and are neighbours, so (8) needs their virtual leaders d_ij = {} m apart ({edge}), but leaders[{a}].offset_m and leaders[{b}].offset_m put them {} m apart",
                    e.i, e.j, e.spacing, round(dist))));
            }
        }
    }

    let body = match unicycle {
        Some(p) => Body::Unicycle {
            half_track: p.half_track,
        },
        None => Body::PointMass,
    };
    let controllers = (0..n)
        .map(|i| RobotController {
            body,
            gains,
            variant: c.variant,
            is_leader: leader_of[i].is_some(),
        })
        .collect();

    // --- physics
    let p = &f.physics;
    ctx.non_negative("physics.friction", p.friction)?;
    if !(0.0..=1.0).contains(&p.restitution) {
        return Err(ctx.err(
            "physics.restitution",
            format!("is {}; it must lie in [0, 1]", p.restitution),
        ));
    }
    if let Some(l) = p.traction_limit_n {
        ctx.positive("physics.traction_limit_n", l)?;
    }
    let slip = match &p.slip {
        Some(s) => Some((
            ctx.positive("physics.slip.mu", s.mu)?,
            ctx.positive("physics.slip.gravity_mps2", s.gravity_mps2)?,
        )),
        None => None,
    };
    let noise = match &p.sensor_noise {
        Some(s) => Some((
            ctx.non_negative("physics.sensor_noise.position_m", s.position_m)?,
            ctx.non_negative("physics.sensor_noise.heading_rad", s.heading_rad)?,
            ctx.non_negative("physics.sensor_noise.velocity_mps", s.velocity_mps)?,
            s.seed,
        )),
        None => None,
    };
    let physics = PhysicsConfig {
        dt: p.dt_secs,
        steps_per_control: (control_period / p.dt_secs).round() as usize,
        friction: p.friction,
        restitution: p.restitution,
        traction_limit: p.traction_limit_n,
        slip,
        noise,
        concurrent_control: p.concurrent_control,
    };

    // --- obstacles
    if f.obstacles.len().saturating_mul(n) > limits::MAX_OBSTACLE_PAIRS {
        return Err(ctx.err(
            "obstacles",
            format!(
                "has {} obstacles for {n} robots; at most {} obstacle-robot pairs are accepted (limits::MAX_OBSTACLE_PAIRS)",
                f.obstacles.len(),
                limits::MAX_OBSTACLE_PAIRS
            ),
        ));
    }
    let mut obstacles = Vec::with_capacity(f.obstacles.len());
    for (k, o) in f.obstacles.iter().enumerate() {
        let (kind, off) = shape_kind(ctx, &format!("obstacles[{k}].shape"), &o.shape)?;
        if off.is_some() {
            return Err(ctx.err(
                &format!("obstacles[{k}].shape.offset_m"),
                "obstacles are placed with position_m; offset_m is for robot shapes",
            ));
        }
        obstacles.push(Obstacle {
            name: o.name.clone().unwrap_or_else(|| format!("obstacle{k}")),
            kind,
            position: vec2(o.position_m),
            angle: o.angle_rad,
        });
    }
    let av = &f.avoidance;
    let avoidance = Avoidance {
        obstacle_gain: ctx.non_negative("avoidance.obstacle_gain", av.obstacle_gain)?,
        obstacle_range: ctx.positive("avoidance.obstacle_range_m", av.obstacle_range_m)?,
        robot_cutoff: ctx.non_negative("avoidance.robot_cutoff_m", av.robot_cutoff_m)?,
    };

    let model = Model {
        name,
        source: ctx.file.to_path_buf(),
        kind: r.kind,
        shapes: vec![body_shape; n],
        robots,
        initial,
        theta_hat0,
        graph,
        edge_potentials,
        controllers,
        adaptation,
        leaders: VirtualLeaders {
            trajectories,
            family,
            offsets,
        },
        leader_robots,
        leader_of,
        duration: sim.duration_secs,
        dt: sim.dt_secs,
        integrator,
        output_every: sim.output_every_secs,
        physics,
        obstacles,
        avoidance,
        file,
    };
    check_initial_state(ctx, &model)?;
    Ok(model)
}

/// The state at t = 0 is finite: the virtual leaders (a reference can be finite in every
/// number and still give NaN, e.g. a lemniscate of period 5e-324 s) and the robots placed
/// from them.
fn check_initial_state(ctx: &Ctx, m: &Model) -> Result<(), ScenarioError> {
    for k in 0..m.leader_robots.len() {
        let l = m.leaders.sample(k, 0.0);
        let finite = [
            l.position.x,
            l.position.y,
            l.velocity.x,
            l.velocity.y,
            l.heading,
            l.speed,
        ]
        .iter()
        .all(|v| v.is_finite());
        if !finite {
            return Err(ctx.err(
                "reference",
                format!(
                    "gives virtual leader {k} a non-finite state at t = 0 (position ({}, {}), heading {}); check the reference's parameters",
                    l.position.x, l.position.y, l.heading
                ),
            ));
        }
    }
    for (i, r) in m.initial.iter().enumerate() {
        if let Some(q) = r.first_non_finite() {
            return Err(ctx.err(
                &format!("robots[{i}].pose"),
                format!("gives robot {i} a non-finite {q} at t = 0"),
            ));
        }
    }
    Ok(())
}

/// `[simulation] integrator`, `rtol` and `atol` (with their command-line overrides).
fn integrator(
    ctx: &Ctx,
    sim: &file::SimulationSection,
    ov: Overrides,
) -> Result<Integrator, ScenarioError> {
    let pair = match sim.integrator.unwrap_or(IntegratorName::Rk4) {
        IntegratorName::Rk4 => {
            for (field, given) in [("simulation.rtol", sim.rtol), ("simulation.atol", sim.atol)] {
                if given.is_some() {
                    let flag = if ov.integrator.is_some() {
                        Some("--integrator")
                    } else {
                        None
                    };
                    return Err(ctx.err_flag(
                        field,
                        flag,
                        "is set, but the integrator is rk4 (fixed step), which has no tolerance: set simulation.integrator = \"dop853\" or \"dopri5\", or remove it",
                    ));
                }
            }
            return Ok(Integrator::Rk4);
        }
        IntegratorName::Dopri5 => Pair::Dopri5,
        IntegratorName::Dop853 => Pair::Dop853,
    };
    let check = |field: &str, flag: Option<&str>, v: f64, (lo, hi): (f64, f64)| {
        if v.is_nan() || v <= 0.0 {
            Err(ctx.err_flag(field, flag, format!("is {v}; a tolerance must be > 0")))
        } else if !(lo..=hi).contains(&v) {
            Err(ctx.err_flag(
                field,
                flag,
                format!("is {v:e}; it must be from {lo:e} to {hi:e}"),
            ))
        } else {
            Ok(v)
        }
    };
    let rtol = check(
        "simulation.rtol",
        ov.rtol.map(|_| "--rtol"),
        sim.rtol.unwrap_or(DEFAULT_RTOL),
        RTOL_RANGE,
    )?;
    let atol = check(
        "simulation.atol",
        ov.atol.map(|_| "--atol"),
        sim.atol.unwrap_or(rtol),
        ATOL_RANGE,
    )?;
    Ok(Integrator::Embedded {
        pair,
        tol: Tolerance { rtol, atol },
    })
}

/// The variant of the law in a model.
pub fn variant(m: &Model) -> Variant {
    m.file.controller.variant
}
