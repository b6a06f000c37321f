//! The run plan of a study: field paths in a scenario's TOML document, axis values and ranges,
//! random draws, and the scenario text of run `k`.
//!
//! Run `k` is grid point `g = k div S` and sample `s = k mod S` (`S` samples per point, 1
//! without `[samples]`); the grid's first axis varies slowest. The run's seed is
//! `splitmix64(splitmix64(study seed) xor j) mod 2^63` with `j = s` for paired samples (the
//! default: sample `s` draws the same numbers at every grid point) and `j = k` otherwise: a
//! function of the study seed and `k` only. The draws of a run come from a ChaCha8 stream
//! seeded with it, in the order of `[[samples.draws]]`, then array entry, then element.

use std::ops::Range;
use std::path::Path;

use rand::{Rng as _, SeedableRng as _};
use toml::Value;

use super::{Apply, Distribution, Scale, StudyError, StudyFile, line_col};
use crate::scenario::file::{ScalarOrVec, ScenarioFile};
pub use crate::scenario::paths::{FieldPath, apply_path, exists};

fn as_f64(v: &Value) -> Option<f64> {
    match v {
        Value::Float(x) => Some(*x),
        Value::Integer(i) => Some(*i as f64),
        _ => None,
    }
}

/// `base ∘ x` for a number or an array of numbers; `x(i)` gives the operand of element `i`
/// (`None` for a plain number).
fn combine(
    base: Option<&Value>,
    what: &str,
    mut x: impl FnMut(Option<usize>) -> Result<f64, String>,
    f: impl Fn(f64, f64) -> f64,
) -> Result<Value, String> {
    match base {
        Some(Value::Array(a)) => {
            let mut out = Vec::with_capacity(a.len());
            for (i, e) in a.iter().enumerate() {
                let b = as_f64(e).ok_or_else(|| {
                    format!("{what} needs numbers, but element {i} of the base value is {e}")
                })?;
                out.push(Value::Float(f(b, x(Some(i))?)));
            }
            Ok(Value::Array(out))
        }
        Some(v) => {
            let b = as_f64(v)
                .ok_or_else(|| format!("{what} needs a number, but the base value is {v}"))?;
            Ok(Value::Float(f(b, x(None)?)))
        }
        None => Err(format!(
            "{what} needs a value in the base scenario to act on, and the field is absent there"
        )),
    }
}

/// One grid dimension.
#[derive(Debug, Clone)]
pub struct Axis {
    /// Column name.
    pub name: String,
    /// Field path.
    pub path: FieldPath,
    /// Values.
    pub values: Vec<Value>,
    /// Text of each value.
    pub labels: Vec<String>,
    /// How a value acts on the field.
    pub apply: Apply,
    /// Every value is a number and no labels were given.
    pub numeric: bool,
    /// A log range.
    pub log: bool,
}

impl Axis {
    /// Applies value `i` to `doc`.
    pub fn apply_to(&self, doc: &mut toml::Table, i: usize) -> Result<(), String> {
        let v = &self.values[i];
        let apply = self.apply;
        apply_path(doc, &self.path, &mut |base| match apply {
            Apply::Set | Apply::Seed => Ok(match (base, v) {
                // a whole number for an integer field (e.g. a count from a range)
                (Some(Value::Integer(_)), Value::Float(x))
                    if x.fract() == 0.0 && x.abs() < 9.0e15 =>
                {
                    Value::Integer(*x as i64)
                }
                _ => v.clone(),
            }),
            Apply::Factor => {
                let f = as_f64(v).ok_or_else(|| format!("a factor must be a number, not {v}"))?;
                combine(base, "a factor", |_| Ok(f), |b, x| b * x)
            }
            Apply::Offset => combine(
                base,
                "an offset",
                |i| match (v, i) {
                    (Value::Array(a), Some(i)) => a
                        .get(i)
                        .and_then(as_f64)
                        .ok_or_else(|| format!("the offset {v} has no number for element {i}")),
                    (Value::Array(_), None) => Err(format!(
                        "the offset {v} is an array but the field is a number"
                    )),
                    _ => as_f64(v).ok_or_else(|| format!("an offset must be a number, not {v}")),
                },
                |b, x| b + x,
            ),
        })
    }
}

/// One random quantity per sample.
#[derive(Debug, Clone)]
pub struct Draw {
    /// Field path.
    pub path: FieldPath,
    /// How the draw acts on the field.
    pub apply: Apply,
    /// Distribution (`None` for seeds).
    pub distribution: Option<Distribution>,
    /// `(low, high)` or `(mean, std_dev)`.
    pub params: (ScalarOrVec, ScalarOrVec),
}

fn param(p: &ScalarOrVec, i: Option<usize>, name: &str) -> Result<f64, String> {
    match (p, i) {
        (ScalarOrVec::Scalar(x), _) => Ok(*x),
        (ScalarOrVec::Vec(v), Some(i)) => v
            .get(i)
            .copied()
            .ok_or_else(|| format!("`{name}` has {} values, none for element {i}", v.len())),
        (ScalarOrVec::Vec(v), None) if v.len() == 1 => Ok(v[0]),
        (ScalarOrVec::Vec(_), None) => {
            Err(format!("`{name}` is an array but the field is a number"))
        }
    }
}

impl Draw {
    /// Applies one draw from `rng` to `doc`.
    pub fn apply_to(
        &self,
        doc: &mut toml::Table,
        rng: &mut rand_chacha::ChaCha8Rng,
    ) -> Result<(), String> {
        if self.apply == Apply::Seed {
            return apply_path(doc, &self.path, &mut |_| {
                Ok(Value::Integer((rng.random::<u64>() >> 1) as i64))
            });
        }
        let (p0, p1) = (&self.params.0, &self.params.1);
        let dist = self.distribution;
        let mut sample = |i: Option<usize>| -> Result<f64, String> {
            match dist {
                Some(Distribution::Uniform) => {
                    let (lo, hi) = (param(p0, i, "low")?, param(p1, i, "high")?);
                    Ok(lo + (hi - lo) * rng.random::<f64>())
                }
                Some(Distribution::Normal) => {
                    let (mu, sd) = (param(p0, i, "mean")?, param(p1, i, "std_dev")?);
                    let z: f64 = rng.sample(rand_distr::StandardNormal);
                    Ok(mu + sd * z)
                }
                None => Ok(0.0),
            }
        };
        match self.apply {
            Apply::Set | Apply::Seed => apply_path(doc, &self.path, &mut |base| match base {
                Some(Value::Array(a)) => (0..a.len())
                    .map(|i| sample(Some(i)).map(Value::Float))
                    .collect::<Result<Vec<_>, _>>()
                    .map(Value::Array),
                _ => sample(None).map(Value::Float),
            }),
            Apply::Factor => apply_path(doc, &self.path, &mut |base| {
                combine(base, "a factor", &mut sample, |b, x| b * x)
            }),
            Apply::Offset => apply_path(doc, &self.path, &mut |base| {
                combine(base, "an offset", &mut sample, |b, x| b + x)
            }),
        }
    }
}

/// splitmix64's finaliser.
pub fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The seed of stream `j` of a study with seed `study_seed` (`< 2^63`, so it fits a TOML
/// integer).
pub fn run_seed(study_seed: u64, j: u64) -> u64 {
    splitmix64(splitmix64(study_seed) ^ j) >> 1
}

/// Where run `k` sits in the study.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunSpec {
    /// Run index `k`.
    pub index: u64,
    /// Grid point.
    pub point: u64,
    /// Sample at that point.
    pub sample: u64,
    /// Index into each axis's values.
    pub axis_values: Vec<usize>,
    /// Seed of the run's draws.
    pub seed: u64,
}

/// Every run of a study.
#[derive(Debug, Clone)]
pub struct Plan {
    /// The base scenario's document with `set` applied (and `name` filled in).
    pub(crate) base: toml::Table,
    /// The grid.
    pub(crate) axes: Vec<Axis>,
    /// Samples per grid point.
    pub(crate) samples: u64,
    /// Paired samples (see the module doc).
    pub(crate) paired: bool,
    /// The draws.
    pub(crate) draws: Vec<Draw>,
    /// Study seed.
    pub(crate) seed: u64,
}

impl Plan {
    /// Grid points.
    pub fn points(&self) -> u64 {
        self.axes
            .iter()
            .fold(1u64, |n, a| n.saturating_mul(a.values.len() as u64))
    }

    /// Runs.
    pub fn total(&self) -> u64 {
        self.points().saturating_mul(self.samples)
    }

    /// Run `k`'s place and seed.
    pub fn spec(&self, k: u64) -> RunSpec {
        let point = k / self.samples;
        let sample = k % self.samples;
        let mut rest = point;
        let mut axis_values = vec![0; self.axes.len()];
        for (slot, a) in axis_values.iter_mut().zip(&self.axes).rev() {
            let n = a.values.len() as u64;
            *slot = (rest % n) as usize;
            rest /= n;
        }
        let seed = run_seed(self.seed, if self.paired { sample } else { k });
        RunSpec {
            index: k,
            point,
            sample,
            axis_values,
            seed,
        }
    }

    /// Run `k`'s scenario document.
    pub(crate) fn document(&self, spec: &RunSpec) -> Result<toml::Table, String> {
        let mut doc = self.base.clone();
        for (a, &i) in self.axes.iter().zip(&spec.axis_values) {
            a.apply_to(&mut doc, i)
                .map_err(|e| format!("axis `{}`: {e}", a.path.text))?;
        }
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(spec.seed);
        for d in &self.draws {
            d.apply_to(&mut doc, &mut rng)
                .map_err(|e| format!("draw `{}`: {e}", d.path.text))?;
        }
        Ok(doc)
    }

    /// Run `k`'s scenario as TOML text.
    pub fn scenario_text(&self, spec: &RunSpec) -> Result<String, String> {
        let doc = self.document(spec)?;
        toml::to_string(&doc).map_err(|e| format!("cannot write the scenario as TOML: {e}"))
    }
}

/// Levenshtein distance in characters.
pub fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    let mut cur = vec![0; b.len() + 1];
    for (i, ca) in a.chars().enumerate() {
        cur[0] = i + 1;
        for (j, &cb) in b.iter().enumerate() {
            let sub = prev[j] + usize::from(ca != cb);
            cur[j + 1] = sub.min(prev[j + 1] + 1).min(cur[j] + 1);
        }
        std::mem::swap(&mut prev, &mut cur);
    }
    prev[b.len()]
}

/// Every field path of `doc` (leaves; arrays of tables also as `[*]`).
pub fn field_paths(doc: &toml::Table) -> Vec<String> {
    fn walk(t: &toml::Table, prefix: &str, out: &mut Vec<String>) {
        for (k, v) in t {
            let here = if prefix.is_empty() {
                k.clone()
            } else {
                format!("{prefix}.{k}")
            };
            match v {
                Value::Table(inner) => walk(inner, &here, out),
                Value::Array(a) if a.iter().any(|e| matches!(e, Value::Table(_))) => {
                    for (i, e) in a.iter().enumerate() {
                        if let Value::Table(inner) = e {
                            walk(inner, &format!("{here}[{i}]"), out);
                            if i == 0 {
                                walk(inner, &format!("{here}[*]"), out);
                            }
                        }
                    }
                }
                _ => out.push(here),
            }
        }
    }
    let mut out = Vec::new();
    walk(doc, "", &mut out);
    out
}

/// The nearest of `candidates` to `path` (at most three, nearest first).
pub fn nearest(path: &str, candidates: &[String]) -> Vec<String> {
    let mut c: Vec<(usize, &String)> = candidates
        .iter()
        .map(|c| (edit_distance(path, c), c))
        .collect();
    c.sort();
    c.dedup_by(|a, b| a.1 == b.1);
    c.into_iter().take(3).map(|(_, s)| s.clone()).collect()
}

/// Names in backticks after "expected" in a serde message (`unknown field `x`, expected one of
/// `a`, `b``).
fn expected_names(message: &str) -> Vec<String> {
    let Some(at) = message.find("expected") else {
        return Vec::new();
    };
    message[at..]
        .split('`')
        .skip(1)
        .step_by(2)
        .map(str::to_string)
        .collect()
}

/// Checks that `doc` still has the scenario file's structure and types (nothing is validated
/// beyond types: that happens per run).
fn check_types(doc: &toml::Table) -> Result<(), String> {
    let text = toml::to_string(doc).map_err(|e| e.to_string())?;
    toml::from_str::<ScenarioFile>(&text)
        .map(|_| ())
        .map_err(|e| e.message().trim_end().to_string())
}

struct Checker<'a> {
    file: &'a Path,
    text: &'a str,
}

impl Checker<'_> {
    fn err(&self, field: String, span: Option<Range<usize>>, reason: String) -> StudyError {
        StudyError::Invalid {
            file: self.file.to_path_buf(),
            field,
            line_col: span.map(|s| line_col(self.text, s.start)),
            reason,
        }
    }

    /// Applies `f` to a copy of `base` and checks the path and the types; `what` names the
    /// entry, `path_span`/`value_span` place it in the study file.
    #[allow(clippy::too_many_arguments)]
    fn try_apply(
        &self,
        base: &toml::Table,
        path: &FieldPath,
        what: &str,
        path_span: Range<usize>,
        value_span: Range<usize>,
        f: &mut dyn FnMut(&mut toml::Table) -> Result<(), String>,
    ) -> Result<toml::Table, StudyError> {
        let existed = exists(base, path);
        let mut doc = base.clone();
        let suggest = |msg: &str| {
            let parent = path
                .text
                .rsplit_once('.')
                .map(|(p, _)| format!("{p}."))
                .unwrap_or_default();
            let mut cands = field_paths(base);
            cands.extend(
                expected_names(msg)
                    .into_iter()
                    .map(|n| format!("{parent}{n}")),
            );
            nearest(&path.text, &cands)
                .iter()
                .map(|s| format!("`{s}`"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        if let Err(e) = f(&mut doc) {
            let reason = if existed {
                e
            } else {
                format!("{e}; the nearest valid paths: {}", suggest(""))
            };
            return Err(self.err(format!("{what} `{}`", path.text), Some(path_span), reason));
        }
        if let Err(msg) = check_types(&doc) {
            if !existed && (msg.contains("unknown field") || msg.contains("unknown variant")) {
                return Err(self.err(
                    format!("{what} `{}`", path.text),
                    Some(path_span),
                    format!(
                        "no such field in a scenario ({msg}); the nearest valid paths: {}",
                        suggest(&msg)
                    ),
                ));
            }
            return Err(self.err(
                format!("{what} `{}`", path.text),
                Some(value_span),
                format!("this value does not fit the scenario field: {msg}"),
            ));
        }
        Ok(doc)
    }
}

/// The run plan of `file` (its text `text` at `path`) on the base scenario `scenario_text`.
pub fn plan(
    file: &StudyFile,
    text: &str,
    path: &Path,
    scenario_text: &str,
    scenario_path: &Path,
) -> Result<Plan, StudyError> {
    let ck = Checker { file: path, text };
    let mut base: toml::Table = toml::from_str(scenario_text).map_err(|e| {
        StudyError::Refused(format!("{}: {}", scenario_path.display(), e.message()))
    })?;
    if !base.contains_key("name") {
        let stem = scenario_path
            .file_stem()
            .map_or("scenario".into(), |s| s.to_string_lossy().into_owned());
        base.insert("name".into(), Value::String(stem));
    }
    let parse_path = |p: &toml::Spanned<String>, what: &str| {
        FieldPath::parse(p.get_ref()).map_err(|e| ck.err(what.to_string(), Some(p.span()), e))
    };
    for (key, v) in &file.set {
        let fp = FieldPath::parse(key)
            .map_err(|e| ck.err(format!("set.\"{key}\""), Some(v.span()), e))?;
        let value = v.get_ref().clone();
        base = ck.try_apply(&base, &fp, "set", v.span(), v.span(), &mut |d| {
            apply_path(d, &fp, &mut |_| Ok(value.clone()))
        })?;
    }
    let mut axes = Vec::new();
    for (ai, a) in file.axes.iter().enumerate() {
        let what = format!("axes[{ai}]");
        let fp = parse_path(&a.path, &format!("{what}.path"))?;
        let (values, spans, log): (Vec<Value>, Vec<Range<usize>>, bool) = match (
            &a.values, &a.range,
        ) {
            (Some(v), None) => (
                v.iter().map(|s| s.get_ref().clone()).collect(),
                v.iter().map(|s| s.span()).collect(),
                false,
            ),
            (None, Some(r)) => {
                if r.count == 0 {
                    return Err(ck.err(
                        format!("{what}.range.count"),
                        Some(a.path.span()),
                        "is 0; a range needs at least one value".into(),
                    ));
                }
                let ok = r.from.is_finite()
                    && r.to.is_finite()
                    && (r.scale == Scale::Linear || (r.from > 0.0 && r.to > 0.0));
                if !ok {
                    return Err(ck.err(format!("{what}.range"), Some(a.path.span()), format!("from = {}, to = {}: a range needs finite ends, and > 0 for `scale = \"log\"`", r.from, r.to)));
                }
                let vals: Vec<Value> = range_values(r.from, r.to, r.count, r.scale)
                    .into_iter()
                    .map(Value::Float)
                    .collect();
                let n = vals.len();
                (vals, vec![a.path.span(); n], r.scale == Scale::Log)
            }
            _ => {
                return Err(ck.err(
                    what,
                    Some(a.path.span()),
                    "give either `values = [..]` or `range = { from, to, count }`".into(),
                ));
            }
        };
        if values.is_empty() {
            return Err(ck.err(
                format!("{what}.values"),
                Some(a.path.span()),
                "is empty".into(),
            ));
        }
        if a.apply == Apply::Seed {
            return Err(ck.err(
                format!("{what}.apply"),
                Some(a.path.span()),
                "`seed` is for draws; an axis sets seeds with `values = [1, 2, 3]`".into(),
            ));
        }
        if let Some(l) = &a.labels
            && l.len() != values.len()
        {
            return Err(ck.err(
                format!("{what}.labels"),
                Some(a.path.span()),
                format!("has {} labels for {} values", l.len(), values.len()),
            ));
        }
        let numeric = a.labels.is_none() && values.iter().all(|v| as_f64(v).is_some());
        let labels = match &a.labels {
            Some(l) => l.clone(),
            None => values.iter().map(label_of).collect(),
        };
        let axis = Axis {
            name: a
                .name
                .as_ref()
                .map_or_else(|| fp.text.clone(), |n| n.get_ref().clone()),
            path: fp,
            values,
            labels,
            apply: a.apply,
            numeric,
            log,
        };
        for (i, span) in spans.iter().enumerate() {
            ck.try_apply(
                &base,
                &axis.path,
                &what,
                a.path.span(),
                span.clone(),
                &mut |d| axis.apply_to(d, i),
            )?;
        }
        axes.push(axis);
    }
    let mut names: Vec<&str> = axes.iter().map(|a| a.name.as_str()).collect();
    names.sort_unstable();
    if let Some(w) = names.windows(2).find(|w| w[0] == w[1]) {
        return Err(ck.err(
            "axes".into(),
            None,
            format!(
                "two axes have the column name `{}`; give one a `name`",
                w[0]
            ),
        ));
    }
    let (samples, paired, mut draws) = match &file.samples {
        None => (1, true, Vec::new()),
        Some(s) => {
            if s.count == 0 {
                return Err(ck.err("samples.count".into(), None, "is 0; it must be ≥ 1".into()));
            }
            (s.count, s.paired, Vec::new())
        }
    };
    if let Some(s) = &file.samples {
        for (di, d) in s.draws.iter().enumerate() {
            let what = format!("samples.draws[{di}]");
            let fp = parse_path(&d.path, &format!("{what}.path"))?;
            let need = |x: &Option<ScalarOrVec>, name: &str| {
                x.clone().ok_or_else(|| {
                    ck.err(
                        format!("{what}.{name}"),
                        Some(d.path.span()),
                        format!(
                            "is missing; a {} draw needs it",
                            match d.distribution {
                                Some(Distribution::Uniform) => "uniform",
                                _ => "normal",
                            }
                        ),
                    )
                })
            };
            let params = match (d.apply, d.distribution) {
                (Apply::Seed, None) => (ScalarOrVec::Scalar(0.0), ScalarOrVec::Scalar(0.0)),
                (Apply::Seed, Some(_)) => {
                    return Err(ck.err(
                        format!("{what}.distribution"),
                        Some(d.path.span()),
                        "a seed draw has no distribution".into(),
                    ));
                }
                (_, None) => {
                    return Err(ck.err(
                        format!("{what}.distribution"),
                        Some(d.path.span()),
                        "is missing: `uniform` or `normal`".into(),
                    ));
                }
                (_, Some(Distribution::Uniform)) => (need(&d.low, "low")?, need(&d.high, "high")?),
                (apply, Some(Distribution::Normal)) => (
                    d.mean
                        .clone()
                        .unwrap_or(ScalarOrVec::Scalar(if apply == Apply::Factor {
                            1.0
                        } else {
                            0.0
                        })),
                    need(&d.std_dev, "std_dev")?,
                ),
            };
            check_draw_params(d.distribution, &params).map_err(|(name, reason)| {
                ck.err(format!("{what}.{name}"), Some(d.path.span()), reason)
            })?;
            let draw = Draw {
                path: fp,
                apply: d.apply,
                distribution: d.distribution,
                params,
            };
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
            ck.try_apply(
                &base,
                &draw.path,
                &what,
                d.path.span(),
                d.path.span(),
                &mut |doc| draw.apply_to(doc, &mut rng),
            )?;
            draws.push(draw);
        }
    }
    Ok(Plan {
        base,
        axes,
        samples,
        paired,
        draws,
        seed: file.seed,
    })
}

/// The parameters of a draw are usable: finite, `low ≤ high` element by element (equal ends
/// draw a constant), `std_dev ≥ 0`, arrays of one length. `Err((field, reason))`.
fn check_draw_params(
    dist: Option<Distribution>,
    params: &(ScalarOrVec, ScalarOrVec),
) -> Result<(), (&'static str, String)> {
    let (n0, n1) = match dist {
        None => return Ok(()),
        Some(Distribution::Uniform) => ("low", "high"),
        Some(Distribution::Normal) => ("mean", "std_dev"),
    };
    let items = |p: &ScalarOrVec| match p {
        ScalarOrVec::Scalar(x) => vec![*x],
        ScalarOrVec::Vec(v) => v.clone(),
    };
    let (a, b) = (items(&params.0), items(&params.1));
    for (name, v) in [(n0, &a), (n1, &b)] {
        if v.is_empty() {
            return Err((name, "is an empty array".into()));
        }
        if let Some(x) = v.iter().find(|x| !x.is_finite()) {
            return Err((name, format!("{x} is not a finite number")));
        }
    }
    if a.len() > 1 && b.len() > 1 && a.len() != b.len() {
        return Err((
            n1,
            format!(
                "has {} values and `{n0}` has {}; give one per element, or one number",
                b.len(),
                a.len()
            ),
        ));
    }
    let n = a.len().max(b.len());
    let at = |v: &[f64], i: usize| if v.len() == 1 { v[0] } else { v[i] };
    for i in 0..n {
        let (x, y) = (at(&a, i), at(&b, i));
        let elem = if n > 1 {
            format!(" (element {i})")
        } else {
            String::new()
        };
        match dist {
            Some(Distribution::Uniform) if x > y => {
                return Err((
                    "low",
                    format!("low = {x} is above high = {y}{elem}; a uniform draw needs low ≤ high"),
                ));
            }
            Some(Distribution::Normal) if y < 0.0 => {
                return Err((
                    "std_dev",
                    format!("std_dev = {y}{elem} is negative; a standard deviation is ≥ 0"),
                ));
            }
            _ => {}
        }
    }
    Ok(())
}

/// `x` as `m·10^e` with the shortest decimal mantissa that reads back as `x`.
fn decimal(x: f64) -> Option<(i128, i32)> {
    let s = format!("{x:e}");
    let (mant, exp) = s.split_once('e')?;
    let exp: i32 = exp.parse().ok()?;
    let (neg, mant) = match mant.strip_prefix('-') {
        Some(m) => (true, m),
        None => (false, mant),
    };
    let (int, frac) = mant.split_once('.').unwrap_or((mant, ""));
    let m: i128 = format!("{int}{frac}").parse().ok()?;
    Some((if neg { -m } else { m }, exp - frac.len() as i32))
}

/// `n / d · 10^e` (`d > 0`) rounded to the nearest `f64`: the quotient's decimal digits by long
/// division (40 of them, then a sticky digit when it does not end), read by Rust's correctly
/// rounding parser. Exact whenever the quotient is a decimal of at most 40 digits.
fn ratio_decimal(n: i128, d: u128, e: i32) -> Option<f64> {
    let mut r = n.unsigned_abs();
    let q = r / d;
    r %= d;
    let mut digits = q.to_string();
    let mut frac = String::new();
    while r != 0 && digits.len() + frac.len() < 40 {
        r = r.checked_mul(10)?;
        frac.push(char::from(b'0' + (r / d) as u8));
        r %= d;
    }
    if r != 0 {
        frac.push('1');
    }
    digits.push('.');
    digits.push_str(&frac);
    let sign = if n < 0 { "-" } else { "" };
    format!("{sign}{digits}0e{e}").parse().ok()
}

/// `x` rounded to 15 significant digits: a value computed in floating point is a few ulps
/// off the one meant (`0.5000000000000001`), and this snaps it back (`0.5`).
fn snap15(x: f64) -> f64 {
    format!("{x:.14e}").parse::<f64>().unwrap_or(x)
}

/// Is `x` exactly a power of ten (as the parser reads `1e{k}`)? Its `k`.
fn decade(x: f64) -> Option<i64> {
    if !(x > 0.0 && x.is_finite()) {
        return None;
    }
    let k = x.log10().round() as i64;
    (format!("1e{k}").parse::<f64>().ok() == Some(x)).then_some(k)
}

/// The `count` values of a range from `from` to `to` (both included, `count ≥ 1`).
///
/// * linear: value `i` is `(from·(n−1−i) + to·i) / (n−1)` computed **exactly** on the ends as
///   written (their shortest decimals, as integers on a common exponent) and rounded once to
///   the nearest `f64`, so `−0.3 … 0.1` in 5 gives `−0.3, −0.2, −0.1, 0, 0.1`, zero exactly
///   (floating point gives `5.6·10⁻¹⁷`); ends too far apart in magnitude for 128-bit integers
///   fall back to floating point rounded to 15 digits;
/// * log with both ends powers of ten: the exponents are integers, and an exponent
///   `(a·(n−1−i) + b·i)/(n−1)` that is a whole number gives that power of ten exactly
///   (`1e-10 … 1e-6` in 3: `1e-10, 1e-8, 1e-6`); the others `10^(exponent)` rounded to 15
///   significant digits;
/// * log otherwise: `from·(to/from)^(i/(n−1))` (a few ulps from the exact value whatever the
///   magnitudes, unlike `exp` of a sum of logarithms) rounded to 15 significant digits, so
///   `0.25 … 8` in 6 gives `0.5, 1, 2, 4`.
///
/// The ends are always exactly `from` and `to`.
pub fn range_values(from: f64, to: f64, count: u64, scale: Scale) -> Vec<f64> {
    let n = count.max(1);
    if n == 1 {
        return vec![from];
    }
    let d = n - 1;
    let inner = |i: u64| -> f64 {
        let f = i as f64 / d as f64;
        match scale {
            Scale::Linear => {
                let exact = (|| {
                    let (ma, ea) = decimal(from)?;
                    let (mb, eb) = decimal(to)?;
                    let e0 = ea.min(eb);
                    let scale_up = |m: i128, e: i32| {
                        10i128
                            .checked_pow(u32::try_from(e - e0).ok()?)
                            .and_then(|p| m.checked_mul(p))
                    };
                    let (a, b) = (scale_up(ma, ea)?, scale_up(mb, eb)?);
                    let num = a
                        .checked_mul(i128::from(d - i))?
                        .checked_add(b.checked_mul(i128::from(i))?)?;
                    ratio_decimal(num, u128::from(d), e0)
                })();
                exact.unwrap_or_else(|| snap15(from + (to - from) * f))
            }
            Scale::Log => match (decade(from), decade(to)) {
                (Some(ka), Some(kb)) => {
                    let (di, ii) = (i128::from(d), i128::from(i));
                    let num = i128::from(ka) * (di - ii) + i128::from(kb) * ii;
                    if num % di == 0 {
                        format!("1e{}", num / di)
                            .parse()
                            .unwrap_or_else(|_| snap15(10f64.powf(num as f64 / di as f64)))
                    } else {
                        snap15(10f64.powf(num as f64 / di as f64))
                    }
                }
                _ => snap15(from * (to / from).powf(f)),
            },
        }
    };
    (0..n)
        .map(|i| {
            if i == 0 {
                from
            } else if i == d {
                to
            } else {
                inner(i)
            }
        })
        .collect()
}

/// A number as text in the tables: the shortest text that reads back as the same `f64`, in
/// exponent notation below 10⁻⁴ and from 10¹⁵ in magnitude (`1e-8`, not `0.00000001`).
pub fn fmt_number(x: f64) -> String {
    let a = x.abs();
    if a != 0.0 && a.is_finite() && !(1e-4..1e15).contains(&a) {
        format!("{x:e}")
    } else {
        format!("{x}")
    }
}

/// Text of an axis value in tables: numbers by [`fmt_number`] (shortest exact), strings
/// bare, anything else as inline TOML.
pub fn label_of(v: &Value) -> String {
    match v {
        Value::Float(x) => fmt_number(*x),
        Value::Integer(i) => i.to_string(),
        Value::String(s) => s.clone(),
        Value::Boolean(b) => b.to_string(),
        other => other.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn edit_distance_by_hand() {
        assert_eq!(edit_distance("kitten", "sitting"), 3);
        assert_eq!(
            edit_distance("potential.repulsoin", "potential.repulsion"),
            2
        );
        assert_eq!(edit_distance("", "abc"), 3);
    }

    #[test]
    fn factor_and_offset_act_on_numbers_and_arrays() {
        let mut doc: toml::Table = toml::from_str(
            "a = 2.0\nb = [1.0, 2.0]\n[[r]]\np = [0.0, 1.0]\n[[r]]\np = [5.0, 5.0]\n",
        )
        .expect("toml");
        let ax = |path: &str, apply, v: Value| Axis {
            name: path.into(),
            path: FieldPath::parse(path).expect("path"),
            values: vec![v],
            labels: vec![String::new()],
            apply,
            numeric: true,
            log: false,
        };
        ax("a", Apply::Factor, Value::Float(1.5))
            .apply_to(&mut doc, 0)
            .expect("factor");
        ax("b", Apply::Offset, Value::Float(0.5))
            .apply_to(&mut doc, 0)
            .expect("offset");
        ax(
            "r[*].p",
            Apply::Offset,
            Value::Array(vec![Value::Float(1.0), Value::Float(-1.0)]),
        )
        .apply_to(&mut doc, 0)
        .expect("offset");
        assert_eq!(doc["a"].as_float(), Some(3.0));
        assert_eq!(doc["b"].to_string(), "[1.5, 2.5]");
        assert_eq!(doc["r"][0]["p"].to_string(), "[1.0, 0.0]");
        assert_eq!(doc["r"][1]["p"].to_string(), "[6.0, 4.0]");
        let e = ax("r[2].p", Apply::Set, Value::Float(0.0))
            .apply_to(&mut doc, 0)
            .expect_err("out of range");
        assert!(e.contains("2 entries"), "{e}");
    }

    #[test]
    fn ranges_are_round() {
        let v = range_values(1e-10, 1e-6, 3, Scale::Log);
        assert_eq!(v, [1e-10, 1e-8, 1e-6]);
        let v = range_values(-0.3, 0.1, 5, Scale::Linear);
        assert_eq!(v, [-0.3, -0.2, -0.1, 0.0, 0.1]);
        assert_eq!(
            range_values(0.25, 8.0, 6, Scale::Log),
            [0.25, 0.5, 1.0, 2.0, 4.0, 8.0]
        );
        assert_eq!(range_values(0.0, 1.0, 4, Scale::Linear)[1], 1.0 / 3.0);
        assert_eq!(range_values(1.0, 1e3, 7, Scale::Log)[2], 10.0);
        assert_eq!(range_values(5.0, 9.0, 1, Scale::Log), [5.0]);
        assert_eq!(fmt_number(1e-8), "1e-8");
        assert_eq!(fmt_number(2.5e-4), "0.00025");
        assert_eq!(fmt_number(0.0), "0");
        assert_eq!(fmt_number(1e20), "1e20");
    }

    #[test]
    fn run_seeds_depend_on_study_seed_and_index_only() {
        assert_ne!(run_seed(1, 0), run_seed(1, 1));
        assert_ne!(run_seed(1, 0), run_seed(2, 0));
        assert_eq!(run_seed(7, 3), run_seed(7, 3));
        assert!(run_seed(u64::MAX, u64::MAX) < 1 << 63);
    }
}
