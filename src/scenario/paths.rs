//! Overrides by field path ([`FieldOverrides`]): `controller.k_f = 2.0`,
//! `robots[2].pose = [1.0, 0.0, 0.5]`, written into the scenario's TOML document before it is
//! read, so that the value goes through every check a value written in the file goes through.
//!
//! The paths ([`FieldPath`], the studies' too): keys joined by `.`, an
//! array entry as `[i]`, every entry as `[*]`. A missing table on the way is created (as a
//! study's axis creates it); a missing array entry is refused.
//!
//! A refusal of an overridden field (or of anything inside it) names the path and has no line
//! and column: the value is not in the file. Every other refusal is placed in the file as
//! written.

use toml::Value;

use super::ScenarioError;

/// One index in a path: `[3]` or `[*]` (every entry).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Index {
    /// One entry.
    At(usize),
    /// Every entry.
    All,
}

/// One segment of a path: `key` or `key[i]`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Segment {
    /// Table key.
    pub key: String,
    /// Array index after the key.
    pub index: Option<Index>,
}

/// A field path such as `robots[2].pose` or `physics.sensor_noise.position_m`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FieldPath {
    /// As written.
    pub text: String,
    /// Parsed.
    pub segments: Vec<Segment>,
}

impl FieldPath {
    /// Parses `a.b[2].c` / `a[*].b`.
    pub fn parse(text: &str) -> Result<Self, String> {
        let bad = |why: &str| {
            format!(
                "`{text}` is not a field path ({why}); write e.g. `potential.repulsion` or `robots[2].pose`"
            )
        };
        if text.is_empty() {
            return Err(bad("empty"));
        }
        let mut segments = Vec::new();
        for part in text.split('.') {
            let (key, index) = match part.find('[') {
                Some(at) => {
                    let inner = part[at + 1..]
                        .strip_suffix(']')
                        .ok_or_else(|| bad("an index must end with `]`"))?;
                    let idx = if inner == "*" {
                        Index::All
                    } else {
                        Index::At(
                            inner
                                .parse()
                                .map_err(|_| bad("an index is a whole number or `*`"))?,
                        )
                    };
                    (&part[..at], Some(idx))
                }
                None => (part, None),
            };
            if key.is_empty()
                || !key
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
            {
                return Err(bad("each part is a key of letters, digits, `_` or `-`"));
            }
            segments.push(Segment {
                key: key.to_string(),
                index,
            });
        }
        Ok(Self {
            text: text.to_string(),
            segments,
        })
    }
}

/// What happens to each field a path reaches.
pub type Op<'a> = dyn FnMut(Option<&Value>) -> Result<Value, String> + 'a;

/// Applies `op` to every field `path` reaches in `doc`, creating missing tables on the way.
pub fn apply_path(doc: &mut toml::Table, path: &FieldPath, op: &mut Op<'_>) -> Result<(), String> {
    apply_segments(doc, &path.segments, "", op)
}

fn apply_segments(
    table: &mut toml::Table,
    segs: &[Segment],
    prefix: &str,
    op: &mut Op<'_>,
) -> Result<(), String> {
    let Some((seg, rest)) = segs.split_first() else {
        return Ok(());
    };
    let here = if prefix.is_empty() {
        seg.key.clone()
    } else {
        format!("{prefix}.{}", seg.key)
    };
    let Some(index) = seg.index else {
        if rest.is_empty() {
            let new = op(table.get(&seg.key))?;
            table.insert(seg.key.clone(), new);
            return Ok(());
        }
        // a section the file leaves out is created, as writing `[section]` would
        return match table
            .entry(seg.key.clone())
            .or_insert_with(|| Value::Table(toml::Table::new()))
        {
            Value::Table(t) => apply_segments(t, rest, &here, op),
            other => Err(format!(
                "`{here}` is {} in the scenario, not a table, so it has no `{}`",
                kind(other),
                rest[0].key
            )),
        };
    };
    let items = match table.get_mut(&seg.key) {
        Some(Value::Array(items)) => items,
        Some(other) => {
            return Err(format!(
                "`{here}` is {} in the scenario, not an array, so `[..]` cannot index it",
                kind(other)
            ));
        }
        None => {
            return Err(format!(
                "the scenario has no `{here}` (a `[formation]` writes none), so `[..]` cannot index it; set the whole array instead"
            ));
        }
    };
    let n = items.len();
    let range = match index {
        Index::At(i) if i < n => i..i + 1,
        Index::At(i) => {
            return Err(format!(
                "`{here}[{i}]` does not exist: the scenario has {n} entries ({here}[0] to {here}[{}])",
                n.saturating_sub(1)
            ));
        }
        Index::All => 0..n,
    };
    for i in range {
        if rest.is_empty() {
            items[i] = op(Some(&items[i]))?;
            continue;
        }
        match &mut items[i] {
            Value::Table(t) => apply_segments(t, rest, &format!("{here}[{i}]"), op)?,
            other => {
                return Err(format!(
                    "`{here}[{i}]` is {} in the scenario, not a table",
                    kind(other)
                ));
            }
        }
    }
    Ok(())
}

/// What a value is, for messages.
fn kind(v: &Value) -> &'static str {
    match v {
        Value::String(_) => "a string",
        Value::Integer(_) => "an integer",
        Value::Float(_) => "a number",
        Value::Boolean(_) => "a boolean",
        Value::Datetime(_) => "a date",
        Value::Array(_) => "an array",
        Value::Table(_) => "a table",
    }
}

/// Does every field `path` reaches exist in `doc`?
pub fn exists(doc: &toml::Table, path: &FieldPath) -> bool {
    fn walk(v: &Value, segs: &[Segment]) -> bool {
        let Some((seg, rest)) = segs.split_first() else {
            return true;
        };
        let Value::Table(t) = v else { return false };
        let Some(x) = t.get(&seg.key) else {
            return false;
        };
        match seg.index {
            None => walk(x, rest),
            Some(idx) => {
                let Value::Array(a) = x else { return false };
                match idx {
                    Index::At(i) => a.get(i).is_some_and(|e| walk(e, rest)),
                    Index::All => !a.is_empty() && a.iter().all(|e| walk(e, rest)),
                }
            }
        }
    }
    walk(&Value::Table(doc.clone()), &path.segments)
}

/// A value set by path ([`FieldOverrides::set`]): what a TOML value can be, without the
/// parser's types in the crate's API.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum FieldValue {
    /// `true` / `false`.
    Bool(bool),
    /// An integer (read into a number field as the same number).
    Integer(i64),
    /// A number.
    Float(f64),
    /// Text (a `kind`, a name, a law).
    String(String),
    /// An array (`pose = [x, y, ψ]`, a list of tables).
    Array(Vec<FieldValue>),
    /// A table (`shape = { kind = "disc", radius_m = 0.2 }`), keys in order.
    Table(Vec<(String, FieldValue)>),
}

impl std::str::FromStr for FieldValue {
    type Err = String;

    /// A value as a TOML file writes it (`2.0`, `[1.1, -0.6, 1.5]`, `"aicardi"`, `true`,
    /// `{ kind = "disc", radius_m = 0.2 }`); a bare word (`aicardi`) is text, as a shell user
    /// writes it.
    ///
    /// ```
    /// use flotilla::scenario::FieldValue;
    /// assert_eq!("2".parse(), Ok(FieldValue::Integer(2)));
    /// assert_eq!("[1.5, 0]".parse(), Ok(FieldValue::Array(vec![FieldValue::Float(1.5), FieldValue::Integer(0)])));
    /// assert_eq!("aicardi".parse(), Ok(FieldValue::String("aicardi".into())));
    /// assert!("[1, 2".parse::<FieldValue>().unwrap_err().contains("[1, 2"));
    /// // one value, not a value and more TOML after it
    /// assert!("2.0\n[controller]\nk_w = -5".parse::<FieldValue>().unwrap_err().contains("not one TOML value"));
    /// ```
    fn from_str(text: &str) -> Result<Self, String> {
        let bare = !text.is_empty()
            && text
                .chars()
                .all(|c| c.is_alphanumeric() || c == '_' || c == '-')
            && text.parse::<f64>().is_err()
            && !matches!(text, "true" | "false" | "inf" | "nan");
        if bare {
            return Ok(Self::String(text.to_string()));
        }
        let doc: toml::Table = toml::from_str(&format!("v = {text}"))
            .map_err(|e| format!("`{text}` is not a TOML value: {}", e.message()))?;
        // exactly one value: what follows it (`2.0\n[controller]\nk_w = -5`) would be dropped
        if let Some(extra) = doc.keys().find(|k| *k != "v") {
            return Err(format!(
                "`{text}` is not one TOML value: it goes on after the value with `{extra}` (set each field with its own override)"
            ));
        }
        Ok(Self::from_toml(&doc["v"]))
    }
}

impl FieldValue {
    fn from_toml(v: &Value) -> Self {
        match v {
            Value::Boolean(b) => Self::Bool(*b),
            Value::Integer(i) => Self::Integer(*i),
            Value::Float(x) => Self::Float(*x),
            Value::String(s) => Self::String(s.clone()),
            Value::Datetime(d) => Self::String(d.to_string()),
            Value::Array(a) => Self::Array(a.iter().map(Self::from_toml).collect()),
            Value::Table(t) => Self::Table(
                t.iter()
                    .map(|(k, v)| (k.clone(), Self::from_toml(v)))
                    .collect(),
            ),
        }
    }

    /// The TOML value it writes.
    fn to_toml(&self) -> Value {
        match self {
            Self::Bool(b) => Value::Boolean(*b),
            Self::Integer(i) => Value::Integer(*i),
            Self::Float(x) => Value::Float(*x),
            Self::String(s) => Value::String(s.clone()),
            Self::Array(a) => Value::Array(a.iter().map(Self::to_toml).collect()),
            Self::Table(t) => {
                Value::Table(t.iter().map(|(k, v)| (k.clone(), v.to_toml())).collect())
            }
        }
    }
}

impl From<bool> for FieldValue {
    fn from(b: bool) -> Self {
        Self::Bool(b)
    }
}

impl From<f64> for FieldValue {
    fn from(x: f64) -> Self {
        Self::Float(x)
    }
}

impl From<i64> for FieldValue {
    fn from(i: i64) -> Self {
        Self::Integer(i)
    }
}

impl From<i32> for FieldValue {
    fn from(i: i32) -> Self {
        Self::Integer(i.into())
    }
}

impl From<u32> for FieldValue {
    fn from(i: u32) -> Self {
        Self::Integer(i.into())
    }
}

impl From<&str> for FieldValue {
    fn from(s: &str) -> Self {
        Self::String(s.to_string())
    }
}

impl From<String> for FieldValue {
    fn from(s: String) -> Self {
        Self::String(s)
    }
}

impl<T: Into<FieldValue>> From<Vec<T>> for FieldValue {
    fn from(v: Vec<T>) -> Self {
        Self::Array(v.into_iter().map(Into::into).collect())
    }
}

impl<T: Into<FieldValue>, const N: usize> From<[T; N]> for FieldValue {
    fn from(v: [T; N]) -> Self {
        Self::Array(v.into_iter().map(Into::into).collect())
    }
}

/// Fields of a scenario set by path before it is read: `controller.k_f = 2.0`,
/// `robots[2].pose = [1.0, 0.0, 0.5]`, `robots[*].mass_kg = 2.0` ([`super::load_with`],
/// [`super::parse_with`], [`super::Model::with_fields`]).
///
/// Each value is written into the scenario's TOML document, in the order set (a later one of
/// the same field wins), before the document is read; the value then goes through every check
/// a value written in the file goes through, and a refusal of it names its path.
///
/// ```
/// # fn main() -> Result<(), Box<dyn std::error::Error>> {
/// use flotilla::scenario::{FieldOverrides, load_with};
/// let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scenarios/paper_circle.toml");
/// let mut fields = FieldOverrides::default();
/// fields.set("controller.k_f", 2.0).set("robots[2].pose", [1.1, -0.6, 1.5]);
/// let model = load_with(&path, flotilla::Overrides::default(), &fields)?;
/// assert_eq!(model.file().controller.k_f, 2.0);
/// # Ok(()) }
/// ```
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FieldOverrides(Vec<(String, FieldValue)>);

impl FieldOverrides {
    /// Sets the field at `path` (a study's field path) to `value`.
    pub fn set(&mut self, path: impl Into<String>, value: impl Into<FieldValue>) -> &mut Self {
        self.0.push((path.into(), value.into()));
        self
    }

    /// True when no field is set.
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// The `(path, value)` pairs, in the order set.
    pub fn as_slice(&self) -> &[(String, FieldValue)] {
        &self.0
    }

    /// `self`, then `later`'s fields after them (so that they win).
    pub fn then(&self, later: &FieldOverrides) -> FieldOverrides {
        FieldOverrides(self.0.iter().chain(&later.0).cloned().collect())
    }
}

/// `text` with every `(path, value)` of `fields` written in, in order (a later one replaces
/// an earlier one of the same field), as TOML text; or the refusal of the first path that
/// does not reach a field. `None` when `text` does not read as a TOML document of values (an
/// integer beyond 64 bits): the file's own checks then refuse it, as without overrides.
pub(super) fn write_fields(
    text: &str,
    fields: &[(String, FieldValue)],
    file: &std::path::Path,
) -> Option<Result<String, ScenarioError>> {
    let mut doc: toml::Table = toml::from_str(text).ok()?;
    let refuse = |field: &str, reason: String| ScenarioError::Invalid {
        file: file.to_path_buf(),
        field: field.to_string(),
        line_col: None,
        reason,
    };
    for (path, value) in fields {
        let parsed = match FieldPath::parse(path) {
            Ok(p) => p,
            Err(reason) => return Some(Err(refuse(path, reason))),
        };
        let value = value.to_toml();
        if let Err(reason) = apply_path(&mut doc, &parsed, &mut |_| Ok(value.clone())) {
            return Some(Err(refuse(path, reason)));
        }
    }
    Some(
        toml::to_string(&doc)
            .map_err(|e| refuse("(top level)", format!("cannot write the scenario: {e}"))),
    )
}

/// Is `field` (a path a refusal names, such as `robots[2].pose[1]`) the field `pattern` (an
/// override's path, `[*]` matching any index) or inside it?
pub(super) fn covers(pattern: &str, field: &str) -> bool {
    let mut p = pattern;
    let mut f = field;
    loop {
        match p.find("[*]") {
            None => {
                return f.strip_prefix(p).is_some_and(|tail| {
                    tail.is_empty() || tail.starts_with('.') || tail.starts_with('[')
                });
            }
            Some(at) => {
                let Some(tail) = f.strip_prefix(&p[..at]) else {
                    return false;
                };
                let Some(digits) = tail.strip_prefix('[') else {
                    return false;
                };
                let end = digits.find(']').unwrap_or(0);
                if end == 0 || !digits[..end].bytes().all(|b| b.is_ascii_digit()) {
                    return false;
                }
                f = &digits[end + 1..];
                p = &p[at + 3..];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::{FieldPath, Index, covers};

    #[test]
    fn paths_parse_and_refuse() {
        let p = FieldPath::parse("robots[2].pose").expect("valid");
        assert_eq!(p.segments.len(), 2);
        assert_eq!(p.segments[0].index, Some(Index::At(2)));
        assert_eq!(
            FieldPath::parse("robots[*].pose").expect("valid").segments[0].index,
            Some(Index::All)
        );
        for bad in ["", "a..b", "a[", "a[x]", "a b"] {
            assert!(FieldPath::parse(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn a_refusal_inside_an_overridden_field_is_the_override_s() {
        assert!(covers("controller.k_f", "controller.k_f"));
        assert!(covers("robots[2].pose", "robots[2].pose[1]"));
        assert!(covers("robots[*].pose", "robots[12].pose"));
        assert!(covers("robots", "robots[0].mass_kg"));
        assert!(!covers("controller.k_f", "controller.k_f2"));
        assert!(!covers("robots[2].pose", "robots[20].pose"));
        assert!(!covers("robots[*].pose", "robots.pose"));
        assert!(!covers("robots[*].pose", "robots[x].pose"));
        assert!(!covers("controller", "controllers"));
    }
}
