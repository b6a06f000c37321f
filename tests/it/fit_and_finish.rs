//! What a new user meets first (issue 18): a physics step too large to resolve contact stops
//! with its reason instead of "completing", each plant keeps its own folder, overlaps are
//! reported as negative clearance, and the terminal numbers leaders as everything else does.

use std::path::Path;
use std::process::{Command, Output};

use flotilla::scenario::{self, Overrides};
use flotilla::sim::{self, PlantKind, RunError, RunOptions};

fn flotilla_in(dir: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_flotilla"))
        .current_dir(dir)
        .args(args)
        .output()
        .expect("flotilla runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn with_dt(name: &str, duration: f64, dt: f64) -> scenario::Model {
    let m = scenario::load(&crate::scenario(name), Overrides::default()).expect("valid");
    m.with_overrides(&Overrides {
        duration_secs: Some(duration),
        dt_secs: Some(dt),
        dt_is_physics: true,
        ..Default::default()
    })
    .expect("valid step")
}

#[test]
fn a_physics_step_too_large_for_contact_is_a_stated_stop() {
    // at 0.01 s the hexagonal swarm's discs (0.125 m radius) sink into each other, centres
    // 0.016 m apart, and the run used to exit 0 "completed" with a 10.6 m formation error
    let m = with_dt("swarm_hex.toml", 30.0, 0.01);
    let r = sim::run(&m, PlantKind::Physics, &mut [], RunOptions::default());
    let Some(RunError::Unresolved { time, reason }) = &r.error else {
        panic!("expected an unresolved step, got {:?}", r.error);
    };
    assert!(*time < 30.0, "{time}");
    assert!(reason.contains("--dt 0.005"), "{reason}");
    assert!(!r.metrics.status.is_completed());
    // the same scenario at the step that resolves it (0.005 s, and its own 0.002 s) completes
    // without a contact
    let m = with_dt("swarm_hex.toml", 30.0, 0.005);
    let r = sim::run(&m, PlantKind::Physics, &mut [], RunOptions::default());
    assert!(r.error.is_none(), "{:?}", r.error);
    assert_eq!(r.metrics.contact_count, Some(0));
}

#[test]
fn the_stop_reaches_the_command_line_as_exit_1_with_its_reason() {
    let dir = tempfile::tempdir().expect("tempdir");
    let s = crate::scenario("swarm_hex.toml");
    let o = flotilla_in(
        dir.path(),
        &[
            "run",
            s.to_str().expect("utf-8 path"),
            "--plant",
            "physics",
            "--dt",
            "0.01",
            "--duration",
            "30",
            "--quiet",
        ],
    );
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(
        e.contains("the physics plant could not resolve its step"),
        "{e}"
    );
    assert!(e.contains("smaller step"), "{e}");
    // and the files hold everything up to it
    let out = dir.path().join("out/swarm_hex/physics");
    assert!(out.join("trajectory.csv").is_file());
    assert!(out.join("metrics.json").is_file());
}

#[test]
fn each_plant_gets_its_own_folder_and_a_bare_plots_flag_draws_into_it() {
    let dir = tempfile::tempdir().expect("tempdir");
    let s = crate::scenario("paper_circle.toml");
    let s = s.to_str().expect("utf-8 path");
    let physics = flotilla_in(
        dir.path(),
        &[
            "run",
            s,
            "--plant",
            "physics",
            "--duration",
            "4",
            "--quiet",
            "--plots",
        ],
    );
    assert_eq!(physics.status.code(), Some(0), "{}", stderr(&physics));
    let p = dir.path().join("out/paper_circle/physics");
    let fig = p.join("plots").join(flotilla::plots::FIGURE1_FILE);
    assert!(fig.is_file(), "{}", stdout(&physics));
    let metrics = std::fs::read(p.join("metrics.json")).expect("physics metrics");
    // the README's next command: the ideal plant, same scenario, default folder
    let ideal = flotilla_in(dir.path(), &["run", s, "--duration", "4", "--quiet"]);
    assert_eq!(ideal.status.code(), Some(0), "{}", stderr(&ideal));
    let i = dir.path().join("out/paper_circle/ideal");
    assert!(i.join("trajectory.csv").is_file());
    assert_eq!(
        std::fs::read(p.join("metrics.json")).expect("physics metrics"),
        metrics,
        "the ideal run touched the physics run's files"
    );
    assert!(fig.is_file());
    // a new physics run into the folder without --plots removes the figures of the old one
    let again = flotilla_in(
        dir.path(),
        &["run", s, "--plant", "physics", "--duration", "2", "--quiet"],
    );
    assert_eq!(again.status.code(), Some(0), "{}", stderr(&again));
    assert!(
        !fig.exists(),
        "a figure of the earlier run was left beside the new files"
    );
}

#[test]
fn overlapping_shapes_report_a_negative_clearance_on_both_plants() {
    // crossing_soft: the soft potential lets the discs touch; an overlap is now its depth
    let m = scenario::load(&crate::scenario("crossing_soft.toml"), Overrides::default())
        .expect("valid");
    let radius = m.shapes()[0].kind.bounding_radius();
    // the ideal plant's point robots pass into each other's discs: at the output times the
    // signed distance of two discs is exactly their centre distance − 2r
    let r = sim::run(&m, PlantKind::Ideal, &mut [], RunOptions::default());
    let (c, d) = (r.metrics.min_clearance, r.metrics.min_center_distance);
    assert!(c < 0.0, "ideal: {c}");
    assert!(
        (c - (d - 2.0 * radius)).abs() < 1e-9,
        "ideal: clearance {c}, centres {d}"
    );
    // Rapier pushes the bodies apart: they touch between output times, and the every-step
    // clearance is minus a depth of the order of the contacts' own
    let r = sim::run(&m, PlantKind::Physics, &mut [], RunOptions::default());
    let c = r.metrics.every_step.min_clearance;
    let deepest = r.metrics.contacts.as_ref().map_or(0.0, |c| {
        c.iter().map(|k| k.max_penetration_m).fold(0.0, f64::max)
    });
    assert!(c < 0.0, "physics: {c}");
    assert!(
        deepest > 0.0 && -c <= 2.0 * deepest + 1e-9,
        "physics: {c} vs {deepest}"
    );
}

#[test]
fn the_terminal_numbers_leaders_from_zero_as_the_viewer_does() {
    let dir = tempfile::tempdir().expect("tempdir");
    let s = crate::scenario("paper_circle.toml");
    let o = flotilla_in(
        dir.path(),
        &["run", s.to_str().expect("utf-8 path"), "--duration", "2"],
    );
    let out = stdout(&o);
    // the leader table: leader 0 is robot 0 (paper_circle: robot 0 tracks virtual leader 0)
    let row = out
        .lines()
        .find(|l| l.trim_start().starts_with("0 "))
        .unwrap_or_else(|| panic!("no leader 0 row in\n{out}"));
    assert!(row.split_whitespace().nth(1) == Some("0"), "{row}");
    assert!(
        !out.lines().any(|l| l.trim_start().starts_with("2 ")),
        "paper_circle has leaders 0 and 1 only:\n{out}"
    );
}

#[test]
fn help_shows_no_rustdoc_markup() {
    for cmd in ["run", "compare", "study", "check"] {
        let o = Command::new(env!("CARGO_BIN_EXE_flotilla"))
            .args([cmd, "--help"])
            .output()
            .expect("flotilla runs");
        let h = stdout(&o);
        assert!(!h.contains("[`"), "{cmd} --help:\n{h}");
        assert!(!h.contains("`]"), "{cmd} --help:\n{h}");
    }
}
