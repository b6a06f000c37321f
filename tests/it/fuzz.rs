//! A fuzzer on stable Rust for the three-ways rule: every scenario text ends in a refusal that
//! names the file and says where (line and column, or byte offset), a run that stops with the
//! robot, the time and the quantity, or a run that completes with finite results. Never a
//! panic, and (by the limits checked before allocating) never an abort or a hang.
//!
//! Inputs are mutations of the shipped scenarios (numbers at the edges of `f64` and of the
//! limits, wrong types, deleted, duplicated and swapped lines, duplicated sections, truncation,
//! invalid UTF-8, huge counts) and structured additions (`[formation]`, the non-neighbour
//! cutoff, the neighbour-velocity variant). Each base is shortened to a few seconds first, so
//! that accepted inputs are run on both plants. `FLOTILLA_FUZZ_CASES` sets the number of cases
//! (CI: [`CI_CASES`]; `FLOTILLA_FUZZ_CASES=1000000` is the long mode), `FLOTILLA_FUZZ_SEED`
//! the seed. Every input that ever broke the rule is kept under `tests/fuzz/regressions/` and
//! checked on every run.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};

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
const OPTIONAL_METRICS: [&str; 5] = [
    "orientation_error_final",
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
const ADDITIONS: [&str; 8] = [
    "\n[avoidance]\nrobot_cutoff_m = 1.0\n",
    "\n[formation]\nshape = \"hexagonal\"\ncount = 19\nspacing_m = 0.5\n",
    "\n[formation]\nshape = \"square\"\ncount = 3000\nspacing_m = 0.5\n",
    "\n[graph]\nkind = \"complete\"\nspacing_m = 0.3\n",
    "\n[[obstacles]]\nposition_m = [1.0, 0.0]\nshape = { kind = \"disc\", radius_m = 0.2 }\n",
    "\n[[robots]]\npose = [0.0, 0.0, 0.0]\n[[robots]]\npose = [0.0, 0.0, 0.0]\n",
    "\nname = \"..\"\n",
    "\n[physics]\nconcurrent_control = true\n",
];

/// One random edit of `text`.
fn mutate(text: &str, rng: &mut ChaCha8Rng) -> Vec<u8> {
    let mut bytes = text.as_bytes().to_vec();
    let lines: Vec<&str> = text.lines().collect();
    match rng.random_range(0..11u32) {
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
    let path = dir.join("case.toml");
    std::fs::write(&path, bytes).map_err(|e| e.to_string())?;
    let loaded = catch_unwind(AssertUnwindSafe(|| {
        scenario::load(&path, Overrides::default())
    }))
    .map_err(|_| "validation panicked".to_string())?;
    let model = match loaded {
        Err(e) => {
            let msg = e.to_string();
            if !msg.contains("case.toml") {
                return Err(format!("a refusal that does not name the file: {msg}"));
            }
            let located = match &e {
                // a missing section too (it is placed at line 1)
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
    let work = model.len() as f64 * model.duration / model.dt.min(model.physics.dt);
    if work > RUN_BUDGET {
        return Ok(Ending::NotRun);
    }
    let mut ending = Ending::Completed;
    for plant in [PlantKind::Ideal, PlantKind::Physics] {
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
                let bound = model.adaptation.bound * (1.0 + 1e-9);
                if r.metrics.theta_norm_max > bound {
                    return Err(format!(
                        "|θ̂| reached {} on the {plant:?} plant, beyond M_θ = {}",
                        r.metrics.theta_norm_max, model.adaptation.bound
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
    let cases: usize = std::env::var("FLOTILLA_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(CI_CASES);
    let seed: u64 = std::env::var("FLOTILLA_FUZZ_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20261215);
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
