//! `compare --dt-sweep` on the command line: a sweep step that `run` refuses refuses the sweep
//! before anything runs (exit 2, naming the step), and a valid sweep runs exactly the steps it
//! prints and writes.

use std::process::{Command, Output};

fn flotilla(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_flotilla"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("flotilla runs")
}

/// 4 × 0.004 s = 0.016 s does not divide the 1 s output interval (62.5 steps), which `run`
/// refuses: the sweep used to run it anyway and label samples taken at 1.008 s as 1 s.
#[test]
fn a_sweep_step_that_run_refuses_refuses_the_sweep() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("cmp");
    let o = flotilla(&[
        "compare",
        "assets/scenarios/holonomic_square.toml",
        "--dt",
        "0.004",
        "--dt-sweep",
        "--duration",
        "2",
        "--out",
        out.to_str().expect("utf-8"),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("--dt-sweep: the physics step 0.016 s (4 × 0.004 s) is refused"),
        "{err}"
    );
    assert!(
        err.contains("--dt-sweep (overrides physics.dt_secs): is 0.016 s, but the output interval simulation.output_every_secs = 1 s is not a whole multiple of it"),
        "{err}"
    );
    assert!(!out.exists(), "refused before anything ran or was written");
    // the same step is what `run` refuses
    let o = flotilla(&[
        "run",
        "assets/scenarios/holonomic_square.toml",
        "--plant",
        "physics",
        "--dt",
        "0.016",
        "--duration",
        "2",
        "--quiet",
        "--out",
        out.to_str().expect("utf-8"),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("--dt (overrides physics.dt_secs): is 0.016 s, but the output interval simulation.output_every_secs = 1 s is not a whole multiple of it"),
        "{err}"
    );
}

#[test]
fn a_valid_sweep_runs_the_steps_it_reports() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("cmp");
    let o = flotilla(&[
        "compare",
        "assets/scenarios/holonomic_square.toml",
        "--dt",
        "0.001",
        "--dt-sweep",
        "--duration",
        "2",
        "--out",
        out.to_str().expect("utf-8"),
    ]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{stdout}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let printed: Vec<f64> = stdout
        .lines()
        .filter_map(|l| l.trim().strip_prefix("dt = "))
        .map(|l| {
            l.split_whitespace()
                .next()
                .expect("a step")
                .parse()
                .expect("a number")
        })
        .collect();
    assert_eq!(printed, [0.004, 0.002, 0.001, 0.0005], "{stdout}");
    let json: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("comparison.json")).expect("written"),
    )
    .expect("json");
    let sweep = json["dt_sweep"].as_array().expect("a sweep");
    let written: Vec<f64> = sweep
        .iter()
        .map(|p| p["dt_secs"].as_f64().expect("a step"))
        .collect();
    assert_eq!(written, [0.004, 0.002, 0.001, 0.0005]);
    assert_eq!(json["physics_dt_secs"].as_f64(), Some(0.001));
    for p in &sweep[1..] {
        assert!(
            p["observed_order"].as_f64().is_some_and(f64::is_finite),
            "{p}"
        );
    }
}

/// A changed setting reaches every model of the sweep: the sweep validates its models again
/// from the file with the overrides the model was built with (a model cannot be changed after
/// validation at all: its fields are private, see the compile-fail example on `Model`).
#[test]
fn a_setting_changed_through_the_overrides_reaches_every_sweep_step() {
    use flotilla::app::{CompareOptions, compare};
    let ov = flotilla::Overrides {
        duration_secs: Some(2.0),
        ..Default::default()
    };
    let m = flotilla::load(&crate::scenario("holonomic_square.toml"), ov).expect("loads");
    let sweep = || CompareOptions {
        dt_sweep: true,
        ..Default::default()
    };
    // the same change through the overrides is compared, with every sweep step keeping it
    let through = m
        .with_overrides(&flotilla::Overrides {
            concurrent_control: Some(true),
            ..Default::default()
        })
        .expect("valid");
    let models = flotilla::app::sweep_models(&through).expect("valid steps");
    assert!(models.iter().all(|s| s.physics().concurrent_control));
    let c = compare(&through, sweep()).expect("runs");
    assert_eq!(c.comparison.dt_sweep.len(), 4);
}
