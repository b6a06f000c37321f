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
//! | [`axes`] | field paths in a TOML document, ranges, draws, the run plan |
//! | [`runner`] | local parallel runs, resume, shards, `runs.csv` |
//! | [`summary`] | quantiles (type 7), Wilson interval, `summary.csv` |
//! | [`merge`] | `flotilla study merge`: parts of a sharded study into one |
//! | [`plots`] | PNG figures of a summary |

pub mod axes;
pub mod manifest;
pub mod merge;
pub mod plots;
pub mod runner;
pub mod summary;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Deserialize;
use toml::Spanned;

use crate::scenario::file::ScalarOrVec;

pub use axes::{Plan, RunSpec};
pub use manifest::Shard;
pub use runner::{StudyOptions, StudyReport, run_study};

/// Largest study accepted without `allow_more_than_a_million_runs = true` (or
/// `--allow-large`).
pub const MAX_RUNS: u64 = 1_000_000;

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
    /// Writing the results failed.
    #[error("writing {path}: {reason}")]
    Output {
        /// File or folder.
        path: PathBuf,
        /// OS message.
        reason: String,
    },
}

impl StudyError {
    /// Bad input (exit code 2), as opposed to a failed output (exit code 1).
    pub fn is_bad_input(&self) -> bool {
        !matches!(self, Self::Output { .. })
    }

    pub(crate) fn output(path: &Path, e: impl std::fmt::Display) -> Self {
        Self::Output {
            path: path.to_path_buf(),
            reason: e.to_string(),
        }
    }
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
}

impl From<PlantName> for crate::sim::PlantKind {
    fn from(p: PlantName) -> Self {
        match p {
            PlantName::Ideal => Self::Ideal,
            PlantName::Physics => Self::Physics,
        }
    }
}

/// How an axis value or a draw acts on the field at its path.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Apply {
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
pub enum Scale {
    /// Evenly spaced.
    #[default]
    Linear,
    /// Evenly spaced logarithms (`from`, `to` > 0).
    Log,
}

/// `range = { from, to, count, scale }`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RangeEntry {
    /// First value.
    pub from: f64,
    /// Last value (included).
    pub to: f64,
    /// Number of values (≥ 1; 1 gives `from`).
    pub count: usize,
    /// `linear` (default) or `log`.
    #[serde(default)]
    pub scale: Scale,
}

/// `[[axes]]`: one dimension of the grid.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AxisEntry {
    /// Scenario field path, e.g. `potential.repulsion`, `robots[2].pose`, `robots[*].pose`.
    pub path: Spanned<String>,
    /// Column name in `runs.csv` and `summary.csv` (default: the path).
    pub name: Option<String>,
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
pub enum Distribution {
    /// Uniform on `[low, high)`.
    Uniform,
    /// Normal with `mean` and `std_dev`.
    Normal,
}

/// `[[samples.draws]]`: one random quantity per sample.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DrawEntry {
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
pub struct SamplesSection {
    /// Draws per grid point (≥ 1).
    pub count: usize,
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
pub struct StudyFile {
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
    let text = std::fs::read_to_string(path).map_err(|e| StudyError::Read {
        file: path.to_path_buf(),
        reason: e.to_string(),
    })?;
    parse(&text, path, allow_large)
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
    if plan.total() > MAX_RUNS && !(allow_large || file.allow_more_than_a_million_runs) {
        return Err(err(
            "axes",
            None,
            format!(
                "the study has {} runs, more than {MAX_RUNS}; set `allow_more_than_a_million_runs = true` or pass --allow-large if that is meant",
                plan.total()
            ),
        ));
    }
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
