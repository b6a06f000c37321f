//! Every shipped scenario's outputs, full length, on both plants, are the bytes they were before
//! the refactor of issue 11 (`tests/fixtures/outputs-before-refactor.txt`, written by the binary
//! of main at 96a4616): a change of structure must not move a single bit of any result. The one
//! deliberate change since, signed clearances (issue 18), is undone line by line before the
//! comparison (see [`clamped_clearance`]).

use std::path::Path;
use std::process::Command;

use sha2::{Digest, Sha256};

fn hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// `(scenario-plant, trajectory hash, metrics hash)` of the fixture file.
fn expected() -> Vec<(String, String, String)> {
    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/outputs-before-refactor.txt");
    let text = std::fs::read_to_string(&path).expect("fixture file");
    text.lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .map(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            assert_eq!(f.len(), 3, "fixture line {l:?}");
            (f[0].to_string(), f[1].to_string(), f[2].to_string())
        })
        .collect()
}

/// A `metrics.json` line as the binary of the fixtures wrote it: clearances were clamped at 0
/// then (issue 18 made them signed, so an overlap is its negative depth). Clamping the new
/// negative values back to `0.0` must give the old bytes exactly: the overlap's sign is the only
/// change, every other number of every run is untouched. The moved values are checked on their
/// own in `fit_and_finish::overlapping_shapes_report_a_negative_clearance_on_both_plants`.
fn clamped_clearance(line: &str) -> std::borrow::Cow<'_, str> {
    for key in ["\"min_clearance\": -", "\"min_obstacle_clearance\": -"] {
        if let Some(at) = line.find(key) {
            let end = line[at..].find(['\n', ',']).map_or(line.len(), |e| at + e);
            let name = &key[..key.len() - 1];
            return format!("{}{}0.0{}", &line[..at], name, &line[end..]).into();
        }
    }
    line.into()
}

/// Scenarios added after the fixtures were written, with the pose-regulating law of issue 24
/// (`tests/it/pose_regulation.rs` checks them).
const NEWER_THAN_THE_FIXTURES: &[&str] = &["unicycle_pose_aicardi", "unicycle_park"];

/// Runs every fixture of `plant` and returns the ones whose bytes moved.
fn check_plant(plant: &str) {
    let fixtures: Vec<_> = expected()
        .into_iter()
        .filter(|(name, ..)| name.ends_with(&format!("-{plant}")))
        .collect();
    // every shipped scenario is covered, but those that came after the fixtures (they have no
    // "before"; their own tests pin their claims)
    let shipped = std::fs::read_dir(Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scenarios"))
        .expect("scenarios")
        .filter(|e| {
            e.as_ref().is_ok_and(|e| {
                let p = e.path();
                p.extension().is_some_and(|x| x == "toml")
                    && !p
                        .file_stem()
                        .is_some_and(|s| NEWER_THAN_THE_FIXTURES.iter().any(|n| s == *n))
            })
        })
        .count();
    assert_eq!(
        fixtures.len(),
        shipped,
        "one fixture per shipped scenario on {plant}"
    );
    let dir = tempfile::tempdir().expect("tempdir");
    let mut moved = Vec::new();
    for (name, traj, metrics) in &fixtures {
        let scenario = name.strip_suffix(&format!("-{plant}")).expect("suffix");
        let out = dir.path().join(name);
        let o = Command::new(env!("CARGO_BIN_EXE_flotilla"))
            .args(["run", "--plant", plant, "--quiet", "--out"])
            .arg(&out)
            .arg(crate::scenario(&format!("{scenario}.toml")))
            .output()
            .expect("run flotilla");
        assert!(
            o.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let t = hex(&std::fs::read(out.join("trajectory.csv")).expect("trajectory.csv"));
        let m_text = std::fs::read_to_string(out.join("metrics.json")).expect("metrics.json");
        let m: String = m_text
            .split_inclusive('\n')
            .filter(|l| !l.contains("\"wall_time_secs\""))
            .map(clamped_clearance)
            .collect();
        let m = hex(m.as_bytes());
        if &t != traj {
            moved.push(format!("{name}/trajectory.csv: {t} (was {traj})"));
        }
        if &m != metrics {
            moved.push(format!("{name}/metrics.json: {m} (was {metrics})"));
        }
    }
    assert!(moved.is_empty(), "outputs moved:\n{}", moved.join("\n"));
}

#[test]
fn ideal_outputs_are_the_bytes_of_before_the_refactor() {
    check_plant("ideal");
}

#[test]
fn physics_outputs_are_the_bytes_of_before_the_refactor() {
    check_plant("physics");
}
