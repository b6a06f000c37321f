//! A fuzzer on stable Rust for the three-ways rule: every scenario text ends in a refusal that
//! names the file and says where (line and column, or byte offset), a run that stops with the
//! robot, the time and the quantity, or a run that completes with finite results. Never a
//! panic, and (by the limits checked before allocating) never an abort or a hang.
//!
//! Inputs are mutations of the shipped scenarios (numbers at the edges of `f64` and of the
//! limits, wrong types, deleted, duplicated and swapped lines, duplicated sections, truncation,
//! invalid UTF-8, huge counts) and structured additions (`[formation]`, the non-neighbour
//! cutoff, the neighbour-velocity variant, `[safety]` sections with the CBF filter, Aicardi's
//! pose law in `[controller]` with its gains at the edges). Each base is shortened to a few seconds first, so
//! that accepted inputs are run on both plants. `FLOTILLA_FUZZ_CASES` sets the number of cases
//! (CI: [`CI_CASES`]; `FLOTILLA_FUZZ_CASES=1000000` is the long mode), `FLOTILLA_FUZZ_SEED`
//! the seed. Every input that ever broke the rule is kept under `tests/fuzz/regressions/` and
//! checked on every run.
//!
//! Studies and merges are held to the same rule: mutations of the shipped study files (each
//! shortened to a small grid of 2-s runs; accepted mutants of at most [`STUDY_RUN_BUDGET`] runs
//! are run in-process) and of the part folders of a sharded study (`study.json`, `rows.csv`,
//! `timing.csv`, run folders deleted or renamed) end in a refusal with nothing written, a
//! failure (exit 1), or complete tables. The study reproducers of issues 18 and 19 are kept in
//! `tests/fuzz/regressions/studies/`.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};

use flotilla::adaptation::{ParameterSet, Theta};
use flotilla::scenario::{self, Overrides, ScenarioError};
use flotilla::sim::{self, PlantKind, RunOptions};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Cases per CI run (a few minutes on two cores).
const CI_CASES: usize = 600;
/// Accepted inputs are run when robots × steps stay within this (bounded work per case).
const RUN_BUDGET: f64 = 2e5;
/// Keys of `metrics.json` that are `null` by design (absent quantities), not by a non-finite
/// number.
const OPTIONAL_METRICS: [&str; 7] = [
    "orientation_error_final",
    // `[safety]`: null while the goal is not held at the end (crate::safety::report)
    "goal_reached_secs",
    "time_to_goals_secs",
    "contact_count",
    "min_obstacle_clearance",
    "physics",
    "contacts",
];

/// How one input ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Ending {
    Refused,
    Stopped,
    Completed,
    /// Accepted, but more work than [`RUN_BUDGET`]: only validated.
    NotRun,
}

/// The number of cases (`var`, else `ci`) and the seed (`FLOTILLA_FUZZ_SEED`, else the
/// fixed one) of a fuzz test.
fn cases_and_seed(var: &str, ci: usize) -> (usize, u64) {
    let read = |name: &str| std::env::var(name).ok().and_then(|v| v.parse::<u64>().ok());
    let cases = read(var).map_or(ci, |c| c as usize);
    (cases, read("FLOTILLA_FUZZ_SEED").unwrap_or(20261215))
}

fn regressions_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fuzz/regressions")
}

/// The shipped scenarios, each shortened to 3 s of simulation with outputs every 1 s.
fn bases() -> Vec<(String, String)> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scenarios");
    let mut out = Vec::new();
    let mut names: Vec<_> = std::fs::read_dir(dir)
        .expect("assets")
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    names.sort();
    for p in names {
        let text = std::fs::read_to_string(&p).expect("asset text");
        let short: String = text
            .lines()
            .map(|l| {
                let t = l.trim_start();
                if t.starts_with("duration_secs") {
                    "duration_secs = 3.0".to_string()
                } else if t.starts_with("output_every_secs") {
                    "output_every_secs = 1.0".to_string()
                } else {
                    l.to_string()
                }
            })
            .collect::<Vec<_>>()
            .join("\n");
        let name = p
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        out.push((name, short));
    }
    out
}

/// Byte ranges of the numeric literals of `text`.
fn numbers(text: &str) -> Vec<(usize, usize)> {
    let b = text.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let starts =
            b[i].is_ascii_digit() || (b[i] == b'-' && i + 1 < b.len() && b[i + 1].is_ascii_digit());
        let after_word = i > 0 && (b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_');
        if starts && !after_word {
            let s = i;
            i += 1;
            while i < b.len() && (b[i].is_ascii_alphanumeric() || b"._+-".contains(&b[i])) {
                i += 1;
            }
            out.push((s, i));
        } else {
            i += 1;
        }
    }
    out
}

const EDGE_NUMBERS: [&str; 24] = [
    "0",
    "-0.0",
    "0.0",
    "-1",
    "1",
    "2",
    "3",
    "1e-300",
    "5e-324",
    "1e-12",
    "1e-9",
    "0.5",
    "1e6",
    "1e11",
    "1e12",
    "1e13",
    "1e300",
    "1.7976931348623157e308",
    "nan",
    "inf",
    "-inf",
    "1e999",
    "10000000",
    "100001",
];
const WRONG_TYPES: [&str; 6] = ["\"x\"", "true", "[1, 2]", "{ a = 1 }", "[]", "1979-05-27"];
const ADDITIONS: [&str; 12] = [
    "\n[avoidance]\nrobot_cutoff_m = 1.0\n",
    "\n[formation]\nshape = \"hexagonal\"\ncount = 19\nspacing_m = 0.5\n",
    "\n[formation]\nshape = \"square\"\ncount = 3000\nspacing_m = 0.5\n",
    "\n[graph]\nkind = \"complete\"\nspacing_m = 0.3\n",
    "\n[[obstacles]]\nposition_m = [1.0, 0.0]\nshape = { kind = \"disc\", radius_m = 0.2 }\n",
    "\n[[robots]]\npose = [0.0, 0.0, 0.0]\n[[robots]]\npose = [0.0, 0.0, 0.0]\n",
    "\nname = \"..\"\n",
    "\n[physics]\nconcurrent_control = true\n",
    // what is new since the fuzzer was written (issue 34, item 10): the safety filter, its
    // held solve, and a cutoff that holds every pair
    "\n[safety]\nfilter = \"cbf\"\nsafety_distance_m = 0.3\n",
    "\n[safety]\nfilter = \"cbf\"\ngamma = 100.0\nclass_k = \"cubic\"\nsafety_distance_m = 0.25\nmax_speed_mps = 0.5\nsolve_every = \"control_period\"\n",
    "\n[safety]\nfilter = \"none\"\ngoal_tolerance_m = 0.05\ndeadlock_secs = 1.0\n",
    "\n[avoidance]\nrobot_cutoff_m = 1e12\n",
];

/// Lines put into `[controller]`: Aicardi's pose regulation, its gains at the edges.
const CONTROLLER_LINES: [&str; 5] = [
    "unicycle_law = \"aicardi\"\naicardi_lateral_m = 1e-12\n",
    "unicycle_law = \"aicardi\"\n",
    "unicycle_law = \"aicardi\"\naicardi_gamma = 1e-12\naicardi_k = 1e12\naicardi_h = -3.0\n",
    "unicycle_law = \"aicardi\"\naicardi_k = 0.0\n",
    "unicycle_law = \"pose\"\n",
];

/// One random edit of `text`.
fn mutate(text: &str, rng: &mut ChaCha8Rng) -> Vec<u8> {
    let mut bytes = text.as_bytes().to_vec();
    let lines: Vec<&str> = text.lines().collect();
    match rng.random_range(0..12u32) {
        0..=2 => {
            let nums = numbers(text);
            if let Some(&(s, e)) = nums.get(rng.random_range(0..nums.len().max(1))) {
                let new = EDGE_NUMBERS[rng.random_range(0..EDGE_NUMBERS.len())];
                bytes.splice(s..e, new.bytes());
            }
        }
        3 => {
            let nums = numbers(text);
            if let Some(&(s, e)) = nums.get(rng.random_range(0..nums.len().max(1))) {
                let new = WRONG_TYPES[rng.random_range(0..WRONG_TYPES.len())];
                bytes.splice(s..e, new.bytes());
            }
        }
        4 => {
            // delete, duplicate or swap lines
            let k = rng.random_range(0..lines.len().max(1));
            let mut ls: Vec<&str> = lines.clone();
            match rng.random_range(0..3u32) {
                0 if !ls.is_empty() => {
                    ls.remove(k);
                }
                1 if !ls.is_empty() => ls.insert(k, lines[k]),
                _ if ls.len() > 1 => {
                    let j = rng.random_range(0..ls.len());
                    ls.swap(k, j);
                }
                _ => {}
            }
            bytes = ls.join("\n").into_bytes();
        }
        5 => {
            // duplicate a whole section
            let heads: Vec<usize> = lines
                .iter()
                .enumerate()
                .filter(|(_, l)| l.starts_with('['))
                .map(|(i, _)| i)
                .collect();
            if let Some(&h) = heads.get(rng.random_range(0..heads.len().max(1))) {
                let end = heads
                    .iter()
                    .copied()
                    .find(|&x| x > h)
                    .unwrap_or(lines.len());
                let mut ls = lines.clone();
                ls.extend_from_slice(&lines[h..end]);
                bytes = ls.join("\n").into_bytes();
            }
        }
        6 => bytes.truncate(rng.random_range(0..bytes.len().max(1))),
        7 => {
            let at = rng.random_range(0..bytes.len().max(1));
            let bad: &[u8] =
                [&b"\xff"[..], b"\xc3\x28", b"\xe2\x82", b"\x00"][rng.random_range(0..4)];
            bytes.splice(at..at, bad.iter().copied());
        }
        8 => {
            // an error-controlled integrator, at an edge tolerance now and then
            if let Some(at) = text.find("[simulation]\n") {
                let pair = ["dopri5", "dop853", "rk4", "euler"][rng.random_range(0..4)];
                let tol =
                    ["1e-3", "1e-6", "1e-10", "1e-13", "0.1", "1e-14", "2"][rng.random_range(0..7)];
                let key = ["rtol", "atol"][rng.random_range(0..2)];
                let line = format!("integrator = \"{pair}\"\n{key} = {tol}\n");
                let at = at + "[simulation]\n".len();
                bytes.splice(at..at, line.bytes());
            }
        }
        11 => {
            if let Some(at) = text.find("[controller]\n") {
                let line = CONTROLLER_LINES[rng.random_range(0..CONTROLLER_LINES.len())];
                let at = at + "[controller]\n".len();
                bytes.splice(at..at, line.bytes());
            }
        }
        _ => bytes.extend_from_slice(ADDITIONS[rng.random_range(0..ADDITIONS.len())].as_bytes()),
    }
    bytes
}

/// Keys under which `v` holds a `null`.
fn nulls(v: &serde_json::Value, path: &str, out: &mut Vec<String>) {
    match v {
        serde_json::Value::Null => out.push(path.to_string()),
        serde_json::Value::Array(a) => {
            for x in a {
                nulls(x, path, out);
            }
        }
        serde_json::Value::Object(o) => {
            for (k, x) in o {
                nulls(x, k, out);
            }
        }
        _ => {}
    }
}

/// Checks the three-ways rule on one input; `Err` says how it was broken.
fn check_input(bytes: &[u8], dir: &Path) -> Result<Ending, String> {
    check_with_fields(bytes, dir, &scenario::FieldOverrides::default())
}

/// [`check_input`] with fields set by path (`--set`): a refusal of a field set by path (or
/// inside one) names the path and has no place in the file; any other is placed as without.
fn check_with_fields(
    bytes: &[u8],
    dir: &Path,
    fields: &scenario::FieldOverrides,
) -> Result<Ending, String> {
    let path = dir.join("case.toml");
    std::fs::write(&path, bytes).map_err(|e| e.to_string())?;
    let loaded = catch_unwind(AssertUnwindSafe(|| {
        scenario::load_with(&path, Overrides::default(), fields)
    }))
    .map_err(|_| "validation panicked".to_string())?;
    let text = String::from_utf8_lossy(bytes);
    // a field set by path, or inside one: no place in the file
    let inside = |field: &str| {
        fields.as_slice().iter().any(|(p, _)| {
            field == p || field.starts_with(&format!("{p}.")) || field.starts_with(&format!("{p}["))
        })
    };
    // a table that only a path wrote (the file has no line naming its last key)
    let created = |field: &str| {
        let key = field.rsplit('.').next().unwrap_or(field);
        let key = key.split('[').next().unwrap_or(key);
        let written = text.lines().any(|l| {
            let l = l.trim_start();
            l.starts_with(&format!("{key} "))
                || l.starts_with(&format!("{key}="))
                || l.contains(&format!("[{key}]"))
                || l.contains(&format!(".{key}]"))
        });
        !written && fields.as_slice().iter().any(|(p, _)| p.starts_with(field))
    };
    let set_by_path = |field: &str| inside(field) || created(field);
    let model = match loaded {
        Err(e) => {
            let msg = e.to_string();
            if !msg.contains("case.toml") {
                return Err(format!("a refusal that does not name the file: {msg}"));
            }
            let located = match &e {
                // a missing section too (it is placed at line 1); a field set by path is
                // named by its path instead
                ScenarioError::Invalid {
                    line_col: None,
                    field,
                    ..
                } => set_by_path(field),
                ScenarioError::Invalid {
                    line_col: Some(_),
                    field,
                    ..
                } if set_by_path(field) => {
                    return Err(format!(
                        "a refusal of a field only a path wrote, placed in the file: {msg}"
                    ));
                }
                ScenarioError::Invalid { line_col, .. } => line_col.is_some(),
                ScenarioError::Parse { .. } => msg.contains("line"),
                ScenarioError::Io { .. } => msg.contains("byte") || msg.contains("bytes"),
                _ => true,
            };
            if !located {
                return Err(format!("a refusal that does not say where: {msg}"));
            }
            return Ok(Ending::Refused);
        }
        Ok(m) => m,
    };
    let work = model.len() as f64 * model.duration() / model.dt().min(model.physics().dt);
    if work > RUN_BUDGET {
        return Ok(Ending::NotRun);
    }
    let mut ending = Ending::Completed;
    for plant in PlantKind::ALL {
        if plant.check(&model).is_err() {
            // refused when the plant is chosen, as every door refuses it
            continue;
        }
        let r = catch_unwind(AssertUnwindSafe(|| {
            sim::run(&model, plant, &mut [], RunOptions::default())
        }))
        .map_err(|_| format!("the {plant:?} run panicked"))?;
        match &r.error {
            Some(e) => {
                let msg = e.to_string();
                // a stop names the robot (or the integrator) and the time
                if !((msg.contains("robot") || msg.contains("integrator")) && msg.contains("t = "))
                {
                    return Err(format!("a stop that names no robot or time: {msg}"));
                }
                ending = Ending::Stopped;
            }
            None => {
                let v = serde_json::to_value(&r.metrics).map_err(|e| e.to_string())?;
                let mut found = Vec::new();
                nulls(&v, "", &mut found);
                found.retain(|k| !OPTIONAL_METRICS.contains(&k.as_str()));
                if !found.is_empty() {
                    return Err(format!(
                        "a completed {plant:?} run with non-finite metrics {found:?}"
                    ));
                }
                // the estimate's set: the ball |θ̂| ≤ M_θ, or the box that replaces it
                let (bound, what) = match model.adaptation().set {
                    ParameterSet::Ball => (model.adaptation().bound, "M_θ".to_string()),
                    ParameterSet::Box { min, max } => {
                        if let Some(t) = (r.theta_hat.iter())
                            .find(|t| (0..3).any(|k| t[k] < min[k] || t[k] > max[k]))
                        {
                            return Err(format!(
                                "θ̂ = {t} left the box [{min}, {max}] on the {plant:?} plant"
                            ));
                        }
                        let corner = Theta::from_fn(|k, _| min[k].abs().max(max[k].abs()));
                        (corner.norm(), "the box's farthest corner".to_string())
                    }
                };
                if r.metrics.theta_norm_max > bound * (1.0 + 1e-9) {
                    return Err(format!(
                        "|θ̂| reached {} on the {plant:?} plant, beyond {what} = {bound}",
                        r.metrics.theta_norm_max
                    ));
                }
            }
        }
    }
    Ok(ending)
}

#[test]
fn every_kept_failure_now_keeps_the_rule() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut cases: Vec<PathBuf> = std::fs::read_dir(regressions_dir())
        .expect("tests/fuzz/regressions")
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.is_file())
        .collect();
    cases.sort();
    assert!(
        cases.len() >= 5,
        "the issue's reproducers are kept: {cases:?}"
    );
    for case in cases {
        let bytes = std::fs::read(&case).expect("case");
        if let Err(e) = check_input(&bytes, dir.path()) {
            panic!("{}: {e}", case.display());
        }
    }
}

#[test]
fn mutated_scenarios_end_in_one_of_three_ways() {
    let (cases, seed) = cases_and_seed("FLOTILLA_FUZZ_CASES", CI_CASES);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let bases = bases();
    let dir = tempfile::tempdir().expect("tempdir");
    let mut tally = std::collections::BTreeMap::<String, usize>::new();
    let mut failures = Vec::new();
    for case in 0..cases {
        let (name, base) = &bases[rng.random_range(0..bases.len())];
        let mut bytes = base.clone().into_bytes();
        for _ in 0..rng.random_range(1..=3) {
            let text = String::from_utf8_lossy(&bytes).into_owned();
            bytes = mutate(&text, &mut rng);
        }
        match check_input(&bytes, dir.path()) {
            Ok(e) => *tally.entry(format!("{e:?}")).or_default() += 1,
            Err(why) => {
                // keep the input: it becomes a regression case once fixed
                let kept = std::env::temp_dir().join(format!("flotilla-fuzz-{seed}-{case}.toml"));
                let _ = std::fs::write(&kept, &bytes);
                failures.push(format!(
                    "case {case} (from {name}, kept as {}): {why}",
                    kept.display()
                ));
            }
        }
    }
    eprintln!(
        "fuzz: {cases} inputs (seed {seed}): {tally:?}, {} broke the rule",
        failures.len()
    );
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    // the mutations reach every ending, so the rule is tested on each
    for e in ["Refused", "Stopped", "Completed"] {
        assert!(
            tally.get(e).copied().unwrap_or(0) > 0 || cases < 200,
            "no input ended {e}: {tally:?}"
        );
    }
}

// ---- fields set by path (`--set`, a study's `[set]`, Python's `overrides=`) ----

/// Cases of [`mutated_field_overrides_end_in_one_of_three_ways`] per CI run.
const CI_SET_CASES: usize = 300;

/// Paths that a file need not hold: sections and fields that are new, or that no base writes,
/// and paths that reach nothing.
const EXTRA_PATHS: [&str; 14] = [
    "safety.filter",
    "safety.gamma",
    "safety.look_ahead_m",
    "safety.cbf.gamma",
    "controller.unicycle_law",
    "controller.aicardi_k",
    "physics.dt_secs",
    "physics.control_period_secs",
    "simulation.dt_secs",
    "avoidance.robot_cutoff_m",
    "robots[99].pose",
    "robots[0].pose[1]",
    "nonsense.key",
    "controller.k_f.x",
];

/// Values as a user types them after `PATH=`.
const SET_VALUES: [&str; 7] = [
    "cbf",
    "aicardi",
    "[1.0, 0.0, 0.5]",
    "{ kind = \"disc\", radius_m = 0.2 }",
    "2.0\n[controller]\nk_w = -5",
    "[1, 2",
    "",
];

/// The path of every `key = value` line of `text` (`section.key`, `robots[i].key`).
fn field_paths(text: &str) -> Vec<String> {
    let mut section = String::new();
    let mut arrays = std::collections::BTreeMap::<String, usize>::new();
    let mut out = Vec::new();
    for line in text.lines().map(str::trim) {
        if let Some(name) = line.strip_prefix("[[").and_then(|l| l.split("]]").next()) {
            let i = arrays.entry(name.to_string()).or_insert(0);
            section = format!("{name}[{i}]");
            *i += 1;
        } else if let Some(name) = line.strip_prefix('[').and_then(|l| l.split(']').next()) {
            section = name.to_string();
        } else if let Some((key, _)) = line.split_once(" = ")
            && !key.starts_with('#')
        {
            out.push(if section.is_empty() {
                key.trim().to_string()
            } else {
                format!("{section}.{}", key.trim())
            });
        }
    }
    out
}

#[test]
fn mutated_field_overrides_end_in_one_of_three_ways() {
    let (cases, seed) = cases_and_seed("FLOTILLA_FUZZ_SET_CASES", CI_SET_CASES);
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5e7);
    let bases = bases();
    let dir = tempfile::tempdir().expect("tempdir");
    let mut tally = std::collections::BTreeMap::<String, usize>::new();
    let mut failures = Vec::new();
    for case in 0..cases {
        let (name, base) = &bases[rng.random_range(0..bases.len())];
        let mut paths = field_paths(base);
        paths.extend(EXTRA_PATHS.iter().map(|p| p.to_string()));
        let mut fields = scenario::FieldOverrides::default();
        let mut said = Vec::new();
        let mut bad_value = None;
        for _ in 0..rng.random_range(1..=3) {
            let path = paths[rng.random_range(0..paths.len())].clone();
            let value = match rng.random_range(0..3u32) {
                0 => EDGE_NUMBERS[rng.random_range(0..EDGE_NUMBERS.len())],
                1 => WRONG_TYPES[rng.random_range(0..WRONG_TYPES.len())],
                _ => SET_VALUES[rng.random_range(0..SET_VALUES.len())],
            };
            said.push(format!("{path}={value:?}"));
            // the command line's own parse of the value: a refusal that quotes it
            match value.parse::<scenario::FieldValue>() {
                Ok(v) => {
                    fields.set(path, v);
                }
                Err(e) if !value.is_empty() && !e.contains(value.lines().next().unwrap_or("")) => {
                    bad_value = Some(format!(
                        "a refusal of `{value}` that does not quote it: {e}"
                    ));
                }
                Err(_) => {}
            }
        }
        let r = match bad_value {
            Some(why) => Err(why),
            None => check_with_fields(base.as_bytes(), dir.path(), &fields),
        };
        match r {
            Ok(e) => *tally.entry(format!("{e:?}")).or_default() += 1,
            Err(why) => failures.push(format!(
                "case {case} ({name} with {}): {why}",
                said.join(" ")
            )),
        }
    }
    eprintln!(
        "fuzz --set: {cases} inputs (seed {seed}): {tally:?}, {} broke the rule",
        failures.len()
    );
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    for e in ["Refused", "Completed"] {
        assert!(
            tally.get(e).copied().unwrap_or(0) > 0 || cases < 100,
            "no input ended {e}: {tally:?}"
        );
    }
}

// ---- studies and merges ----

/// Study mutants per CI run (each accepted one runs a few 2-s runs on both plants).
const CI_STUDY_CASES: usize = 60;
/// Merge mutants per CI run.
const CI_MERGE_CASES: usize = 300;
/// Accepted study mutants are run when they have at most this many runs, each within
/// [`RUN_BUDGET`].
const STUDY_RUN_BUDGET: u64 = 6;

fn assets() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("assets")
}

/// The shipped studies, each made small: base scenario by absolute path, 2-s runs, ranges of
/// 2 values, 2 samples.
fn study_bases() -> Vec<(String, String)> {
    let dir = assets().join("studies");
    let mut names: Vec<PathBuf> = std::fs::read_dir(&dir)
        .expect("assets/studies")
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    names.sort();
    let scenarios = assets().join("scenarios");
    names
        .into_iter()
        .map(|p| {
            let text = std::fs::read_to_string(&p).expect("study text");
            let mut t = text
                .replace(
                    "scenario = \"../scenarios/",
                    &format!("scenario = \"{}/", scenarios.display()),
                )
                .lines()
                .map(|l| {
                    let l = if l.trim_start().starts_with("count = ") {
                        "count = 2".to_string()
                    } else {
                        l.to_string()
                    };
                    match l.find("count = ") {
                        Some(at) if l.contains("range") => {
                            let rest = &l[at + 8..];
                            let end = rest.find([',', ' ', '}']).unwrap_or(rest.len());
                            format!("{}count = 2{}", &l[..at], &rest[end..])
                        }
                        _ => l,
                    }
                })
                .collect::<Vec<_>>()
                .join("\n");
            let short =
                "\"simulation.duration_secs\" = 2.0\n\"simulation.output_every_secs\" = 1.0\n";
            if let Some(at) = t.find("[set]\n") {
                t.insert_str(at + 6, short);
            } else if let Some(at) = t.find("[[axes]]") {
                t.insert_str(at, &format!("[set]\n{short}\n"));
            }
            let name = p
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
            (name, t)
        })
        .collect()
}

const STUDY_ADDITIONS: [&str; 10] = [
    "\n[[axes]]\npath = \"controller.k_d\"\nname = \"seed\"\nvalues = [1.0, 2.0]\n",
    "\n[[axes]]\npath = \"controller.k_d\"\nrange = { from = 1.0, to = 2.0, count = 18446744073709551615 }\n",
    "\n[[axes]]\npath = \"controller.k_d\"\nrange = { from = -1.0, to = 1.0, count = 2 }\n",
    "\n[[axes]]\npath = \"simulation.rtol\"\nrange = { from = 1e-10, to = 1e-6, count = 2, scale = \"log\" }\n",
    "\n[[axes]]\npath = \"status\"\nvalues = [1, 2]\n",
    "\n[plot]\nmetrics = [\"nope\"]\n",
    "\n[samples]\ncount = 2\n[[samples.draws]]\npath = \"robots[*].pose\"\napply = \"offset\"\ndistribution = \"uniform\"\nlow = 0.1\nhigh = -0.1\n",
    "\n[samples]\ncount = 2\n[[samples.draws]]\npath = \"robots[*].pose\"\napply = \"offset\"\ndistribution = \"normal\"\nstd_dev = -1.0\n",
    "\n[samples]\ncount = 1000000000000\n",
    "\nallow_more_than_a_million_runs = true\n",
];

/// How a study or merge ended: exit 0 complete, 2 refused (nothing written), 1 failed.
fn study_ending(
    r: Result<(), flotilla::study::StudyError>,
    out: &Path,
    complete: &[&str],
) -> Result<Ending, String> {
    match r {
        Ok(()) => {
            for f in complete {
                if !out.join(f).is_file() {
                    return Err(format!("completed without {f}"));
                }
            }
            Ok(Ending::Completed)
        }
        Err(e) if e.is_bad_input() => {
            if out.exists() && out.join("study.json").exists() {
                return Err(format!("refused ({e}) but wrote {}", out.display()));
            }
            if e.to_string().is_empty() {
                return Err("a refusal without a message".into());
            }
            Ok(Ending::Refused)
        }
        Err(e) => {
            if e.to_string().is_empty() {
                return Err("a failure without a message".into());
            }
            Ok(Ending::Stopped)
        }
    }
}

/// The three-ways rule on the study file at `path`, run into `out` (which does not exist).
fn check_study(path: &Path, out: &Path) -> Result<Ending, String> {
    use flotilla::study::{self, StudyOptions};
    let loaded = catch_unwind(AssertUnwindSafe(|| study::load(path, false)))
        .map_err(|_| "loading the study panicked".to_string())?;
    let st = match loaded {
        Err(e) => {
            if !e.is_bad_input() {
                return Err(format!("a load failure that is not a refusal: {e}"));
            }
            if out.exists() {
                return Err("a refused load wrote the output folder".into());
            }
            return Ok(Ending::Refused);
        }
        Ok(s) => s,
    };
    if st.plan.total() > STUDY_RUN_BUDGET {
        return Ok(Ending::NotRun);
    }
    for k in 0..st.plan.total() {
        let spec = st.plan.spec(k);
        let Ok(text) = st.plan.scenario_text(&spec) else {
            continue;
        };
        if let Ok(m) = scenario::parse(&text, Path::new("run.toml"), Overrides::default()) {
            let work = m.len() as f64 * m.duration() / m.dt().min(m.physics().dt);
            if work > RUN_BUDGET {
                return Ok(Ending::NotRun);
            }
        }
    }
    let opts = StudyOptions {
        jobs: 1,
        ..StudyOptions::default()
    };
    let r = catch_unwind(AssertUnwindSafe(|| study::run_study(&st, out, &opts)))
        .map_err(|_| "the study panicked".to_string())?;
    study_ending(
        r.map(|_| ()),
        out,
        &["runs.csv", "summary.csv", "study.json"],
    )
}

#[test]
fn every_kept_study_reproducer_keeps_the_rule() {
    let dir = regressions_dir().join("studies");
    let mut cases: Vec<PathBuf> = std::fs::read_dir(&dir)
        .expect("tests/fuzz/regressions/studies")
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    cases.sort();
    assert!(
        cases.len() >= 8,
        "the issues' reproducers are kept: {cases:?}"
    );
    let tmp = tempfile::tempdir().expect("tempdir");
    for (i, case) in cases.iter().enumerate() {
        let out = tmp.path().join(format!("out{i}"));
        match check_study(case, &out) {
            Ok(e) => {
                // each of these was accepted, panicked or aborted before: now refused or a
                // failure, never a silent success
                assert_ne!(e, Ending::Completed, "{}", case.display());
            }
            Err(why) => panic!("{}: {why}", case.display()),
        }
    }
}

#[test]
fn mutated_studies_end_in_one_of_three_ways() {
    let (cases, seed) = cases_and_seed("FLOTILLA_FUZZ_STUDY_CASES", CI_STUDY_CASES);
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5757);
    let bases = study_bases();
    let dir = tempfile::tempdir().expect("tempdir");
    let mut tally = std::collections::BTreeMap::<String, usize>::new();
    let mut failures = Vec::new();
    for case in 0..cases {
        let (name, base) = &bases[rng.random_range(0..bases.len())];
        let mut bytes = base.clone().into_bytes();
        for _ in 0..rng.random_range(1..=2) {
            let text = String::from_utf8_lossy(&bytes).into_owned();
            bytes = if rng.random_range(0..3) == 0 {
                let mut b = text.into_bytes();
                b.extend_from_slice(
                    STUDY_ADDITIONS[rng.random_range(0..STUDY_ADDITIONS.len())].as_bytes(),
                );
                b
            } else {
                mutate(&text, &mut rng)
            };
        }
        let path = dir.path().join(format!("study{case}.toml"));
        let out = dir.path().join(format!("out{case}"));
        let _ = std::fs::write(&path, &bytes);
        match check_study(&path, &out) {
            Ok(e) => *tally.entry(format!("{e:?}")).or_default() += 1,
            Err(why) => {
                let kept =
                    std::env::temp_dir().join(format!("flotilla-fuzz-study-{seed}-{case}.toml"));
                let _ = std::fs::write(&kept, &bytes);
                failures.push(format!(
                    "case {case} (from {name}, kept as {}): {why}",
                    kept.display()
                ));
            }
        }
        let _ = std::fs::remove_dir_all(&out);
    }
    eprintln!(
        "fuzz studies: {cases} inputs (seed {seed}): {tally:?}, {} broke the rule",
        failures.len()
    );
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    assert!(
        tally.get("Refused").copied().unwrap_or(0) > 0
            && tally.get("Completed").copied().unwrap_or(0) > 0
            || cases < 30,
        "the mutants reach refusals and completed studies: {tally:?}"
    );
}

fn copy_tree(from: &Path, to: &Path) {
    let _ = std::fs::create_dir_all(to);
    for e in std::fs::read_dir(from).into_iter().flatten().flatten() {
        let p = e.path();
        if p.is_dir() {
            copy_tree(&p, &to.join(e.file_name()));
        } else {
            let _ = std::fs::copy(&p, to.join(e.file_name()));
        }
    }
}

/// Every file under `dir`.
fn files_under(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        let p = e.path();
        if p.is_dir() {
            files_under(&p, out);
        } else {
            out.push(p);
        }
    }
}

/// One random damage to the parts under `root` (`p0`, `p1`).
fn mutate_parts(root: &Path, rng: &mut ChaCha8Rng) {
    let mut files = Vec::new();
    files_under(root, &mut files);
    files.sort();
    files.retain(|p| !p.ends_with("study.lock"));
    let pick = |rng: &mut ChaCha8Rng, want: &str| -> Option<PathBuf> {
        let c: Vec<&PathBuf> = files
            .iter()
            .filter(|p| p.to_string_lossy().ends_with(want))
            .collect();
        (!c.is_empty()).then(|| c[rng.random_range(0..c.len())].clone())
    };
    let want = ["study.json", "rows.csv", "rows.csv", "timing.csv"][rng.random_range(0..4)];
    match rng.random_range(0..11u32) {
        8 | 9 => {
            // one cell of a row edited: a column of the run's place, its seed, or a figure,
            // to another run's value, a non-finite number, a word or nothing
            if let Some(p) = pick(rng, "rows.csv") {
                let text = std::fs::read_to_string(&p).unwrap_or_default();
                let mut lines: Vec<Vec<String>> = text
                    .lines()
                    .map(|l| l.split(',').map(str::to_string).collect())
                    .collect();
                if let Some(row) = lines.get_mut(rng.random_range(0..text.lines().count().max(1))) {
                    let at = rng.random_range(0..row.len());
                    row[at] = ["NaN", "inf", "-inf", "0", "1", "3", "1.5", "12", "soft", ""]
                        [rng.random_range(0..10)]
                    .to_string();
                }
                let edited: String = lines.iter().map(|r| r.join(",") + "\n").collect();
                let _ = std::fs::write(&p, edited);
            }
        }
        10 => {
            // line endings changed by a copying tool
            if let Some(p) = pick(rng, want) {
                let text = std::fs::read_to_string(&p).unwrap_or_default();
                let _ = std::fs::write(&p, text.replace('\n', "\r\n"));
            }
        }
        0..=3 => {
            if let Some(p) = pick(rng, want) {
                let text = std::fs::read_to_string(&p).unwrap_or_default();
                let bytes = mutate(&text, rng);
                let _ = std::fs::write(&p, bytes);
            }
        }
        4 => {
            if let Some(p) = pick(rng, want) {
                let _ = std::fs::write(&p, b"");
            }
        }
        5 => {
            if let Some(p) = pick(rng, "study.json") {
                let text = std::fs::read_to_string(&p).unwrap_or_default();
                let key = [
                    "total_runs",
                    "samples",
                    "flotilla_version",
                    "paired",
                    "plants",
                ][rng.random_range(0..5)];
                let value = ["1000000000000000", "0", "\"9.9.9\"", "null", "[]", "3"]
                    [rng.random_range(0..6)];
                let edited: Vec<String> = text
                    .lines()
                    .map(|l| {
                        if l.trim_start().starts_with(&format!("\"{key}\"")) {
                            let comma = if l.trim_end().ends_with(',') { "," } else { "" };
                            format!("  \"{key}\": {value}{comma}")
                        } else {
                            l.to_string()
                        }
                    })
                    .collect();
                let _ = std::fs::write(&p, edited.join("\n"));
            }
        }
        6 => {
            // a run folder deleted or renamed
            if let Some(p) = pick(rng, "rows.csv").and_then(|p| p.parent().map(Path::to_path_buf)) {
                if rng.random_range(0..2) == 0 {
                    let _ = std::fs::remove_dir_all(&p);
                } else if let Some(parent) = p.parent() {
                    let _ =
                        std::fs::rename(&p, parent.join(format!("{:07}", rng.random_range(0..12))));
                }
            }
        }
        _ => {
            if let Some(p) = pick(rng, "rows.csv") {
                let text = std::fs::read_to_string(&p).unwrap_or_default();
                let _ = std::fs::write(&p, format!("{text}{text}"));
            }
        }
    }
}

#[test]
fn mutated_merge_inputs_end_in_one_of_three_ways() {
    use flotilla::study::{self, StudyOptions};
    let (cases, seed) = cases_and_seed("FLOTILLA_FUZZ_MERGE_CASES", CI_MERGE_CASES);
    let dir = tempfile::tempdir().expect("tempdir");
    // the parts of a small sharded study: 2 gains × 2 samples, 1-s runs, both plants
    let text = format!(
        "scenario = \"{}\"\nplants = [\"ideal\", \"physics\"]\n[set]\n\"simulation.duration_secs\" = 1.0\n[[axes]]\npath = \"controller.k_d\"\napply = \"factor\"\nvalues = [1.0, 1.5]\n[samples]\ncount = 2\n[[samples.draws]]\npath = \"robots[*].pose\"\napply = \"offset\"\ndistribution = \"uniform\"\nlow = -0.01\nhigh = 0.01\n",
        assets().join("scenarios/crossing_soft.toml").display()
    );
    let file = dir.path().join("m.toml");
    std::fs::write(&file, text).expect("write");
    let st = study::load(&file, false).expect("the merge base loads");
    let clean = dir.path().join("clean");
    for k in 0..2 {
        let opts = StudyOptions {
            jobs: 1,
            shard: study::Shard { index: k, count: 2 },
            ..StudyOptions::default()
        };
        study::run_study(&st, &clean.join(format!("p{k}")), &opts).expect("part runs");
    }
    // what no edit may change in a merge that completes: every row's run, place, seed and
    // plant, as the clean parts give them; and LF rows, finite figures in ok rows
    let clean_out = dir.path().join("clean-out");
    study::merge(&clean_out, &[clean.join("p0"), clean.join("p1")], false).expect("clean merge");
    let keys = |runs: &[u8]| -> Result<Vec<Vec<String>>, String> {
        if runs.contains(&b'\r') {
            return Err("runs.csv has CR LF rows".into());
        }
        let mut r = csv::Reader::from_reader(runs);
        let header: Vec<String> = r
            .headers()
            .map_err(|e| e.to_string())?
            .iter()
            .map(str::to_string)
            .collect();
        let seed = header
            .iter()
            .position(|h| h == "seed")
            .ok_or("no seed column")?;
        let mut out = Vec::new();
        for rec in r.records() {
            let rec = rec.map_err(|e| e.to_string())?;
            if rec.get(seed + 2) == Some("ok")
                && let Some(x) = rec
                    .iter()
                    .skip(seed + 4)
                    .find(|x| x.parse::<f64>().is_ok_and(|v| !v.is_finite()))
            {
                return Err(format!("an ok row with the figure {x}"));
            }
            out.push(rec.iter().take(seed + 2).map(str::to_string).collect());
        }
        Ok(out)
    };
    let clean_keys =
        keys(&std::fs::read(clean_out.join("runs.csv")).expect("runs.csv")).expect("clean rows");
    let check = |root: &Path| -> Result<Ending, String> {
        let out = root.join("out");
        let parts = [root.join("p0"), root.join("p1")];
        let r = catch_unwind(AssertUnwindSafe(|| study::merge(&out, &parts, false)))
            .map_err(|_| "the merge panicked".to_string())?;
        let refused = matches!(&r, Err(e) if e.is_bad_input());
        let ending = study_ending(
            r.map(|_| ()),
            &out,
            &["runs.csv", "summary.csv", "study.json"],
        )?;
        if refused && out.exists() {
            return Err("a refused merge left its output folder".into());
        }
        if ending == Ending::Completed {
            let merged = std::fs::read(out.join("runs.csv")).map_err(|e| e.to_string())?;
            let got = keys(&merged).map_err(|e| format!("a merge completed with {e}"))?;
            if got != clean_keys {
                return Err(format!("a merge completed with edited rows: {got:?}"));
            }
        }
        Ok(ending)
    };
    // the reproducers first: a huge total_runs, an empty and a corrupt rows.csv
    let kept: [(&str, &str, &str); 3] = [
        (
            "p1/study.json",
            "\"total_runs\": 4",
            "\"total_runs\": 1000000000000000",
        ),
        ("p1/runs/0000001/rows.csv", "", ""),
        ("p0/runs/0000002/rows.csv", ",ok,", ",ok,x,y,"),
    ];
    for (i, (file, from, to)) in kept.iter().enumerate() {
        let root = dir.path().join(format!("kept{i}"));
        copy_tree(&clean, &root);
        let p = root.join(file);
        let t = std::fs::read_to_string(&p).expect("part file");
        let t = if from.is_empty() {
            String::new()
        } else {
            t.replace(from, to)
        };
        std::fs::write(&p, t).expect("write");
        assert_eq!(check(&root), Ok(Ending::Refused), "kept case {file}");
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x3e73);
    let mut tally = std::collections::BTreeMap::<String, usize>::new();
    let mut failures = Vec::new();
    for case in 0..cases {
        let root = dir.path().join(format!("case{case}"));
        copy_tree(&clean, &root);
        for _ in 0..rng.random_range(1..=2) {
            mutate_parts(&root, &mut rng);
        }
        match check(&root) {
            Ok(e) => *tally.entry(format!("{e:?}")).or_default() += 1,
            Err(why) => failures.push(format!("merge case {case} (seed {seed}): {why}")),
        }
        let _ = std::fs::remove_dir_all(&root);
    }
    eprintln!(
        "fuzz merges: {cases} inputs (seed {seed}): {tally:?}, {} broke the rule",
        failures.len()
    );
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
