//! Diagnostics: where a field is in the text (spans, line and column) and how a refusal names
//! it, for every error of parsing and validation.

use std::ops::Range;
use std::path::Path;

use super::{ScenarioError, limits};

/// What a refusal needs to name a field: the file, its text and the parsed document.
pub(super) struct Ctx<'a> {
    pub(super) file: &'a Path,
    pub(super) text: &'a str,
    pub(super) doc: &'a toml::de::DeTable<'a>,
}

impl Ctx<'_> {
    /// A refusal of `field`, placed at the field, else at its nearest written ancestor, else
    /// at line 1, column 1, where the top-level table that lacks it begins (a missing section).
    pub(super) fn err(&self, field: &str, reason: impl Into<String>) -> ScenarioError {
        ScenarioError::Invalid {
            file: self.file.to_path_buf(),
            field: field.to_string(),
            line_col: Some(self.place(field)),
            reason: reason.into(),
        }
    }

    /// Where a refusal of `field` is placed: line and column of the field, else of its nearest
    /// written ancestor, else line 1, column 1.
    pub(super) fn place(&self, field: &str) -> (usize, usize) {
        self.nearest_span(field)
            .map_or(TOP_LEVEL, |s| line_col(self.text, s.start))
    }

    /// Span of `field`, else of its nearest written ancestor (`robots[3].pose` → `robots[3]`
    /// → `robots`), else of `[formation]` for what a formation generated.
    pub(super) fn nearest_span(&self, field: &str) -> Option<Range<usize>> {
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
    pub(super) fn err_flag(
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

    pub(super) fn positive(&self, field: &str, v: f64) -> Result<f64, ScenarioError> {
        if v > 0.0 {
            Ok(v)
        } else {
            Err(self.err(field, format!("is {v}; it must be > 0")))
        }
    }

    /// A mass, kg: positive and at least [`limits::MIN_MASS_KG`].
    pub(super) fn mass(&self, field: &str, v: f64) -> Result<f64, ScenarioError> {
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

    pub(super) fn non_negative(&self, field: &str, v: f64) -> Result<f64, ScenarioError> {
        if v >= 0.0 {
            Ok(v)
        } else {
            Err(self.err(field, format!("is {v}; it must be ≥ 0")))
        }
    }
}

/// Where a refusal of something absent from the top level is placed: line 1, column 1, the
/// start of the top-level table that should hold it.
const TOP_LEVEL: (usize, usize) = (1, 1);

pub(super) fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, col)
}

/// Characters of the offending line quoted on each side of a syntax error's column.
const QUOTE_WINDOW: usize = 60;

/// The parser's message for a syntax error in `text`: as the parser writes it (the line, a
/// caret under the column, the reason), with the line cut to [`QUOTE_WINDOW`] characters on
/// each side of the column when it is longer (an 8 MB line is not quoted whole).
pub(super) fn syntax_message(text: &str, e: &toml::de::Error) -> String {
    let full = || e.to_string().trim_end().to_string();
    let Some(at) = e
        .span()
        .map(|s| s.start)
        .filter(|&a| text.is_char_boundary(a))
    else {
        return full();
    };
    let start = text[..at].rfind('\n').map_or(0, |p| p + 1);
    let end = text[at..].find('\n').map_or(text.len(), |p| at + p);
    let line_text = &text[start..end];
    if line_text.chars().nth(2 * QUOTE_WINDOW).is_none() {
        return full();
    }
    let (line, column) = line_col(text, at);
    let from = (column - 1).saturating_sub(QUOTE_WINDOW);
    let shown: String = line_text
        .chars()
        .skip(from)
        .take(2 * QUOTE_WINDOW)
        .collect();
    let cut_before = if from > 0 { "…" } else { "" };
    let cut_after = if line_text.chars().nth(from + 2 * QUOTE_WINDOW).is_some() {
        "…"
    } else {
        ""
    };
    let pad = " ".repeat(line.to_string().len());
    let caret = " ".repeat(column - 1 - from + cut_before.chars().count());
    format!(
        "TOML parse error at line {line}, column {column}\n{pad} |\n{line} | {cut_before}{shown}{cut_after}\n{pad} | {caret}^\n{}",
        e.message().trim_end()
    )
}

/// Span of a field path like `robots[2].pose` in the parsed document.
pub(super) fn find_span(doc: &toml::de::DeTable<'_>, path: &str) -> Option<Range<usize>> {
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

/// A number of the document that no scenario may hold, found by [`find_non_finite`].
#[derive(Debug, Clone, PartialEq)]
pub(super) enum BadNumber {
    /// `nan`, `inf`, or a float literal too large for an `f64` (`1e999`).
    NonFinite,
    /// A finite float beyond [`limits::MAX_MAGNITUDE`], shown as `{:e}`.
    Float(f64),
    /// An integer literal beyond [`limits::MAX_MAGNITUDE`] (its span holds it as written).
    Integer,
}

/// Keys whose integers are identifiers, not quantities: any `u64` is a fine seed.
const UNBOUNDED_INTEGER_KEYS: [&str; 1] = ["seed"];

/// The first number of the document that is not finite or beyond [`limits::MAX_MAGNITUDE`]
/// (floats and integers alike, except the integers of [`UNBOUNDED_INTEGER_KEYS`]): its field
/// path, span and what is wrong with it.
pub(super) fn find_non_finite(
    table: &toml::de::DeTable<'_>,
    prefix: String,
) -> Option<(String, Range<usize>, BadNumber)> {
    fn walk(
        v: &toml::Spanned<toml::de::DeValue<'_>>,
        key: &str,
        path: String,
    ) -> Option<(String, Range<usize>, BadNumber)> {
        use toml::de::DeValue;
        match v.get_ref() {
            // `nan`, `inf`, `-inf`, and literals too large for an f64 (`1e999`)
            DeValue::Float(f) => match f.as_str().parse::<f64>() {
                Ok(x) if x.is_finite() && x.abs() <= limits::MAX_MAGNITUDE => None,
                Ok(x) if x.is_finite() => Some((path, v.span(), BadNumber::Float(x))),
                _ => Some((path, v.span(), BadNumber::NonFinite)),
            },
            // serde reads an integer into an f64 field as well, so the same bound applies
            DeValue::Integer(i) if !UNBOUNDED_INTEGER_KEYS.contains(&key) => {
                match i128::from_str_radix(i.as_str(), i.radix()) {
                    Ok(x) if x.unsigned_abs() <= limits::MAX_MAGNITUDE as u128 => None,
                    _ => Some((path, v.span(), BadNumber::Integer)),
                }
            }
            DeValue::Table(t) => find_non_finite(t, path),
            DeValue::Array(a) => a
                .iter()
                .enumerate()
                .find_map(|(i, item)| walk(item, key, format!("{path}[{i}]"))),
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
        walk(v, key, path)
    })
}

/// A serde error (unknown key, missing field, wrong type) as a refusal naming the field.
///
/// The parser gives the span of the offending key or value; the field path is the innermost
/// key or array item of the document that holds that span. Inside the sections whose `kind`
/// picks the layout (`graph`, `potential`, `reference`, shapes) serde only reports the whole
/// table, so the culprit is looked up inside it by what the message names.
pub(super) fn serde_error(ctx: &Ctx, e: &toml::de::Error) -> ScenarioError {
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
    let mut reason = message
        .replace("expected f64", "expected a number")
        .replace("expected usize", "expected a non-negative integer")
        .replace("expected u64", "expected a non-negative integer");
    if let Some(name) = backticked(message, "missing field `") {
        if at.is_none() {
            // nothing of the document holds the place: a top-level key (a whole section) is
            // missing, and the top-level table begins at line 1
            reason = format!(
                "{reason}: the file has no `{name}` at its top level (a [{name}] section), and it is required"
            );
        }
        field = join(&field, name);
    }
    ScenarioError::Invalid {
        file: ctx.file.to_path_buf(),
        field: if field.is_empty() {
            "(top level)".into()
        } else {
            field
        },
        line_col: Some(at.map_or(TOP_LEVEL, |s| line_col(ctx.text, s.start))),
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
