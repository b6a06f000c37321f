//! Studies: many runs of one base scenario, swept over a grid of axes and random samples, on
//! one or both plants, with the answer as `runs.csv`, `summary.csv` and plots.
//!
//! A study file (TOML, strict like a scenario file) names a base scenario, the plants, the
//! axes (any scenario field by its path, `potential.repulsion`, `robots[2].pose`,
//! `robots[*].pose`), optional random samples per grid point and a study seed. Each run's
//! scenario is the base scenario's TOML document with the axis values and draws written into
//! it; that document is written out as the run's `scenario.toml` and loaded through the normal
//! scenario parser and validator ([`crate::scenario::parse`]), so a run is exactly what
//! `flotilla run` makes on that file.
//!
//! | piece | what it does |
//! |-------|--------------|
//! | `axes` | field paths in a TOML document, ranges, draws, the run plan |
//! | `runner` | local parallel runs, resume, shards, `runs.csv` |
//! | `summary` | quantiles (type 7), Wilson interval, `summary.csv` |
//! | [`merge`] | `flotilla study merge`: parts of a sharded study into one |
//! | `plots` | PNG figures of a summary |

pub(crate) mod axes;
pub(crate) mod lock;
pub(crate) mod manifest;
pub(crate) mod merge;
pub(crate) mod plots;
pub(crate) mod runner;
pub(crate) mod summary;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Deserialize;
use toml::Spanned;

use crate::scenario::file::ScalarOrVec;

pub use axes::{Plan, RunSpec};
pub use manifest::Shard;
pub use merge::merge;
pub use runner::{ProgressMode, StudyOptions, StudyReport, check_jobs, run_study};

/// Largest study accepted without `allow_more_than_a_million_runs = true` (or
/// `--allow-large`).
pub const MAX_RUNS: u64 = 1_000_000;
/// Largest study accepted at all, even with `--allow-large`: the bookkeeping of a run (its
/// index, its rows of `runs.csv` in memory when the tables are written) costs a few hundred
/// bytes, so 10⁷ runs stay within a few GB.
pub const MAX_RUNS_ALLOWED: u64 = 10_000_000;
/// Most values of one axis (a range's `count` or a `values` list).
pub const MAX_AXIS_VALUES: u64 = 1_000_000;
/// Largest study file read, bytes (the scenario file limit: a study file is parsed the same way).
pub const MAX_STUDY_FILE_BYTES: u64 = crate::scenario::limits::MAX_FILE_BYTES;
/// Largest `study.json`, `rows.csv` or `timing.csv` of a run read back by a resume or a merge,
/// bytes (what a study writes is a few kB).
pub const MAX_PART_FILE_BYTES: u64 = 1024 * 1024;
/// `--jobs` may ask for at most this many threads per core (as `--threads`).
pub const MAX_JOBS_PER_CORE: usize = crate::scenario::limits::MAX_THREADS_PER_CORE;
/// The flotilla that writes a study folder, recorded in `study.json`: a resume or a merge by
/// another version is refused.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");

/// A refused study, command-line value or part folder, or an output that failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum StudyError {
    /// A file could not be read.
    #[error("{file}: cannot read: {reason}")]
    Read {
        /// Path of the file.
        file: PathBuf,
        /// OS message.
        reason: String,
    },
    /// A value in the study file (or on the command line) that cannot be used.
    #[error("{}: {field}{}: {reason}", file.display(), location(*line_col))]
    Invalid {
        /// Path of the study file (or the flag, the folder).
        file: PathBuf,
        /// Field path in the study file, e.g. `axes[0].values[2]`.
        field: String,
        /// 1-based line and column in the study file, where known.
        line_col: Option<(usize, usize)>,
        /// Why.
        reason: String,
    },
    /// The base scenario is refused by the scenario loader.
    #[error("base scenario: {0}")]
    Scenario(#[from] crate::scenario::ScenarioError),
    /// Bad input that is not in a file (shard, folders, parts to merge).
    #[error("{0}")]
    Refused(String),
    /// The study ran, but every run's scenario was invalid (for reasons that depend on the
    /// values): the tables are written, the study is a failure (exit code 1).
    #[error("{0}")]
    AllInvalid(String),
    /// Writing the results failed.
    #[error("writing {path}: {reason}")]
    Output {
        /// File or folder.
        path: PathBuf,
        /// OS message.
        reason: String,
    },
    /// [`StudyOptions::stop`] was raised: the runs finished before it are in the folder (a
    /// `resume` finishes the study), the tables are not written.
    #[error("stopped on request; the runs done are kept (resume to finish the study)")]
    Interrupted,
}

impl StudyError {
    /// Bad input (exit code 2), as opposed to a failed output (exit code 1).
    pub fn is_bad_input(&self) -> bool {
        !matches!(self, Self::Output { .. } | Self::AllInvalid(_))
    }

    pub(crate) fn output(path: &Path, e: impl std::fmt::Display) -> Self {
        Self::Output {
            path: path.to_path_buf(),
            reason: e.to_string(),
        }
    }
}

/// Reads at most `limit` bytes of `path` as UTF-8 text: a larger file (or one without an end,
/// such as `/dev/zero`) is refused after `limit + 1` bytes, whatever its metadata says.
pub(crate) fn read_limited(path: &Path, limit: u64) -> Result<String, StudyError> {
    use std::io::Read as _;
    let fail = |reason: String| StudyError::Read {
        file: path.to_path_buf(),
        reason,
    };
    let f = std::fs::File::open(path).map_err(|e| fail(e.to_string()))?;
    let mut bytes = Vec::new();
    f.take(limit.saturating_add(1))
        .read_to_end(&mut bytes)
        .map_err(|e| fail(e.to_string()))?;
    if bytes.len() as u64 > limit {
        return Err(fail(format!(
            "larger than the limit of {limit} bytes ({} MiB)",
            limit / (1024 * 1024)
        )));
    }
    String::from_utf8(bytes).map_err(|e| {
        fail(format!(
            "not UTF-8 text (byte offset {})",
            e.utf8_error().valid_up_to()
        ))
    })
}

fn location(lc: Option<(usize, usize)>) -> String {
    match lc {
        Some((l, c)) => format!(" (line {l}, column {c})"),
        None => String::new(),
    }
}

/// A plant named in a study file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlantName {
    /// RK4 on the paper's model.
    Ideal,
    /// Rapier.
    Physics,
    /// Velocities as asked, no dynamics.
    Kinematic,
}

impl From<PlantName> for crate::sim::PlantKind {
    fn from(p: PlantName) -> Self {
        match p {
            PlantName::Ideal => Self::Ideal,
            PlantName::Physics => Self::Physics,
            PlantName::Kinematic => Self::Kinematic,
        }
    }
}

/// How an axis value or a draw acts on the field at its path.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub(crate) enum Apply {
    /// The value replaces the field (default).
    #[default]
    Set,
    /// The field (a number or an array of numbers) is multiplied by the value.
    Factor,
    /// The value is added to the field (element by element for arrays such as poses).
    Offset,
    /// Draws only: the field is set to a seed drawn from the run's random stream (an integer
    /// in `0..2^63`), e.g. `physics.sensor_noise.seed`.
    Seed,
}

/// Spacing of a range.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub(crate) enum Scale {
    /// Evenly spaced.
    #[default]
    Linear,
    /// Evenly spaced logarithms (`from`, `to` > 0).
    Log,
}

/// `range = { from, to, count, scale }`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RangeEntry {
    /// First value.
    pub from: f64,
    /// Last value (included).
    pub to: f64,
    /// Number of values (1 ..= [`MAX_AXIS_VALUES`]; 1 gives `from`).
    pub count: u64,
    /// `linear` (default) or `log`.
    #[serde(default)]
    pub scale: Scale,
}

/// `[[axes]]`: one dimension of the grid.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct AxisEntry {
    /// Scenario field path, e.g. `potential.repulsion`, `robots[2].pose`, `robots[*].pose`.
    pub path: Spanned<String>,
    /// Column name in `runs.csv` and `summary.csv` (default: the path).
    pub name: Option<Spanned<String>>,
    /// The values (any TOML value: numbers, arrays, whole tables such as a `[potential]`).
    pub values: Option<Vec<Spanned<toml::Value>>>,
    /// Or a range of numbers.
    pub range: Option<RangeEntry>,
    /// Text of each value in the tables and plots (default: the value itself).
    pub labels: Option<Vec<String>>,
    /// `set` (default), `factor` or `offset`.
    #[serde(default)]
    pub apply: Apply,
}

/// Distribution of a draw.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub(crate) enum Distribution {
    /// Uniform on `[low, high)`.
    Uniform,
    /// Normal with `mean` and `std_dev`.
    Normal,
}

/// `[[samples.draws]]`: one random quantity per sample.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct DrawEntry {
    /// Scenario field path (may use `[*]`).
    pub path: Spanned<String>,
    /// `offset` (e.g. initial poses), `factor` (parameters), `set`, or `seed`.
    pub apply: Apply,
    /// `uniform` or `normal` (not for `seed`).
    pub distribution: Option<Distribution>,
    /// Uniform: lower end (a number, or one per array element).
    pub low: Option<ScalarOrVec>,
    /// Uniform: upper end.
    pub high: Option<ScalarOrVec>,
    /// Normal: mean (default 0 for `offset`, 1 for `factor`).
    pub mean: Option<ScalarOrVec>,
    /// Normal: standard deviation.
    pub std_dev: Option<ScalarOrVec>,
}

/// `[samples]`: random draws repeated at every grid point.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct SamplesSection {
    /// Draws per grid point (≥ 1).
    pub count: u64,
    /// `true` (default): sample `s` draws the same numbers at every grid point (common random
    /// numbers, so grid points are compared on the same starts); `false`: every run has its
    /// own stream.
    #[serde(default = "yes")]
    pub paired: bool,
    /// The random quantities.
    #[serde(default)]
    pub draws: Vec<DrawEntry>,
}

fn yes() -> bool {
    true
}

/// `[plot]`: which metrics the figures show.
#[derive(Debug, Clone, PartialEq, Deserialize, serde::Serialize, Default)]
#[serde(deny_unknown_fields)]
pub struct PlotSection {
    /// Metric columns of `runs.csv` to plot (default: a choice by plants and axes).
    #[serde(default)]
    pub metrics: Vec<String>,
    /// Title prefix (default: the study's name).
    pub title: Option<String>,
}

/// A study file as written.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct StudyFile {
    /// Name (default: the file's stem).
    pub name: Option<String>,
    /// Free text.
    #[serde(default)]
    pub description: String,
    /// Base scenario, relative to the study file.
    pub scenario: Spanned<String>,
    /// `ideal`, `physics` or both (both also give the ideal–physics deviation of each run).
    pub plants: Spanned<Vec<PlantName>>,
    /// Study seed: run `k`'s seed comes from it and `k` only.
    #[serde(default)]
    pub seed: u64,
    /// Fields set in every run before the axes: `{ "simulation.duration_secs" = 60.0 }`.
    #[serde(default)]
    pub set: BTreeMap<String, Spanned<toml::Value>>,
    /// The grid (every combination; the first axis varies slowest).
    #[serde(default)]
    pub axes: Vec<AxisEntry>,
    /// Random samples per grid point.
    pub samples: Option<SamplesSection>,
    /// Accept more than [`MAX_RUNS`] runs.
    #[serde(default)]
    pub allow_more_than_a_million_runs: bool,
    /// Figures.
    #[serde(default)]
    pub plot: PlotSection,
}

/// A loaded and checked study: the file, its base scenario and the run plan.
#[derive(Debug, Clone)]
pub struct Study {
    /// Study name.
    pub name: String,
    /// Path of the study file.
    pub path: PathBuf,
    /// The study file's text.
    pub text: String,
    /// Path of the base scenario.
    pub scenario_path: PathBuf,
    /// The base scenario's text.
    pub scenario_text: String,
    /// SHA-256 of the study file, hex.
    pub study_hash: String,
    /// SHA-256 of the base scenario, hex.
    pub scenario_hash: String,
    /// The plants, in file order.
    pub plants: Vec<PlantName>,
    /// The runs.
    pub plan: Plan,
    /// Figures.
    pub plot: PlotSection,
}

/// SHA-256 of `bytes` as lowercase hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::Digest as _;
    use std::fmt::Write as _;
    let d = sha2::Sha256::digest(bytes);
    let mut s = String::with_capacity(64);
    for b in d {
        let _ = write!(s, "{b:02x}");
    }
    s
}

/// 1-based line and column of byte `offset` in `text`.
pub(crate) fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, col)
}

/// Reads and checks a study file: syntax and types (with line and column), the base
/// scenario (through the scenario loader), every axis path and value type, and the number of
/// runs (`allow_large` lifts the limit of [`MAX_RUNS`]). Runs nothing and writes nothing.
pub fn load(path: &Path, allow_large: bool) -> Result<Study, StudyError> {
    let text = read_limited(path, MAX_STUDY_FILE_BYTES)?;
    parse(&text, path, allow_large)
}

/// The checks that need the study file only, before the base scenario is read and anything is
/// built: the number of runs (the product of the axis sizes and the samples, so a study too
/// large is refused at once, not after its values are made), axis names that are columns of
/// the tables already, and `[plot] metrics` that are no metric.
fn precheck(
    file: &StudyFile,
    text: &str,
    path: &Path,
    allow_large: bool,
) -> Result<(), StudyError> {
    let err =
        |field: String, span: Option<std::ops::Range<usize>>, reason: String| StudyError::Invalid {
            file: path.to_path_buf(),
            field,
            line_col: span.map(|s| line_col(text, s.start)),
            reason,
        };
    let mut total: u64 = 1;
    for (ai, a) in file.axes.iter().enumerate() {
        let (n, field) = match (&a.values, &a.range) {
            (Some(v), None) => (v.len() as u64, format!("axes[{ai}].values")),
            (None, Some(r)) => (r.count, format!("axes[{ai}].range.count")),
            _ => continue, // refused with its reason when the plan is made
        };
        if n > MAX_AXIS_VALUES {
            return Err(err(
                field,
                Some(a.path.span()),
                format!("{n} values; an axis has at most {MAX_AXIS_VALUES}"),
            ));
        }
        total = total.saturating_mul(n);
    }
    if let Some(s) = &file.samples {
        total = total.saturating_mul(s.count);
    }
    if total > MAX_RUNS_ALLOWED {
        return Err(err(
            "axes".into(),
            None,
            format!(
                "the study has {} runs, more than the {MAX_RUNS_ALLOWED} any study may have (even with --allow-large)",
                if total == u64::MAX {
                    "more than 2^64".to_string()
                } else {
                    total.to_string()
                }
            ),
        ));
    }
    if total > MAX_RUNS && !(allow_large || file.allow_more_than_a_million_runs) {
        return Err(err(
            "axes".into(),
            None,
            format!(
                "the study has {total} runs, more than {MAX_RUNS}; set `allow_more_than_a_million_runs = true` or pass --allow-large if that is meant"
            ),
        ));
    }
    let reserved = summary::reserved_columns();
    for (ai, a) in file.axes.iter().enumerate() {
        let (name, span) = match &a.name {
            Some(n) => (n.get_ref().clone(), n.span()),
            None => (a.path.get_ref().clone(), a.path.span()),
        };
        if name.trim().is_empty() {
            return Err(err(
                format!("axes[{ai}].name"),
                Some(span),
                "is empty".into(),
            ));
        }
        if reserved.contains(&name.as_str()) {
            return Err(err(
                format!("axes[{ai}].name"),
                Some(span),
                format!(
                    "`{name}` is a fixed column of runs.csv or summary.csv; give the axis another `name` (the fixed columns: {})",
                    reserved.join(", ")
                ),
            ));
        }
    }
    for (i, m) in file.plot.metrics.iter().enumerate() {
        if !summary::METRICS.contains(&m.as_str()) {
            let at = text.find(&format!("\"{m}\"")).map(|o| o..o);
            return Err(err(
                format!("plot.metrics[{i}]"),
                at,
                format!(
                    "`{m}` is not a metric; the metrics are {}",
                    summary::METRICS.join(", ")
                ),
            ));
        }
    }
    Ok(())
}

/// [`load`] on text; `path` places the base scenario and names the file in messages.
pub fn parse(text: &str, path: &Path, allow_large: bool) -> Result<Study, StudyError> {
    let file: StudyFile = toml::from_str(text).map_err(|e| StudyError::Invalid {
        file: path.to_path_buf(),
        field: "study file".into(),
        line_col: e.span().map(|s| line_col(text, s.start)),
        reason: e.message().trim_end().to_string(),
    })?;
    let err =
        |field: &str, span: Option<std::ops::Range<usize>>, reason: String| StudyError::Invalid {
            file: path.to_path_buf(),
            field: field.to_string(),
            line_col: span.map(|s| line_col(text, s.start)),
            reason,
        };
    if file.plants.get_ref().is_empty() {
        return Err(err(
            "plants",
            Some(file.plants.span()),
            "is empty; name `ideal`, `physics` or both".into(),
        ));
    }
    let mut plants = Vec::new();
    for p in file.plants.get_ref() {
        if plants.contains(p) {
            return Err(err(
                "plants",
                Some(file.plants.span()),
                format!("names {p:?} twice"),
            ));
        }
        plants.push(*p);
    }
    precheck(&file, text, path, allow_large)?;
    let dir = path.parent().unwrap_or(Path::new("."));
    let scenario_path = dir.join(file.scenario.get_ref());
    // bounded as `flotilla run` bounds it (a device or a pipe reports no length)
    let scenario_text = crate::scenario::read_limited(&scenario_path).map_err(|e| {
        err(
            "scenario",
            Some(file.scenario.span()),
            format!("cannot read {}: {e}", scenario_path.display()),
        )
    })?;
    // the base scenario must be valid as it stands
    crate::scenario::parse(
        &scenario_text,
        &scenario_path,
        crate::scenario::Overrides::default(),
    )?;
    let name = file.name.clone().unwrap_or_else(|| {
        path.file_stem()
            .map_or("study".into(), |s| s.to_string_lossy().into_owned())
    });
    let plan = axes::plan(&file, text, path, &scenario_text, &scenario_path)?;
    Ok(Study {
        name,
        path: path.to_path_buf(),
        text: text.to_string(),
        scenario_path,
        study_hash: sha256_hex(text.as_bytes()),
        scenario_hash: sha256_hex(scenario_text.as_bytes()),
        scenario_text,
        plants,
        plan,
        plot: file.plot,
    })
}
