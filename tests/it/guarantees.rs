//! The reproducers of the reliability issue, kept as tests: both plants end alike on inputs
//! that diverge, resources are refused before they are allocated, the estimate bound holds in
//! discrete time, and an output folder never mixes two runs.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

use flotilla::scenario::{self, Overrides};
use flotilla::sim::{self, PlantKind, RunError, RunOptions};

fn regression(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fuzz/regressions")
        .join(name)
}

fn flotilla(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_flotilla"))
        .args(args)
        .output()
        .expect("flotilla runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// How a valid scenario's run ends on `plant`: `None` when it completes.
fn ending(path: &Path, plant: PlantKind) -> Option<RunError> {
    let m = scenario::load(path, Overrides::default()).expect("valid");
    sim::run(&m, plant, &mut [], RunOptions::default()).error
}

#[test]
fn both_plants_stop_alike_where_a_run_diverges() {
    // k_d = 1e6: the ideal plant's RK4 blows up, the physics bodies hit Rapier's 400 m/s cap
    // (they used to oscillate there and "complete"); both now stop as diverged, or the physics
    // plant first finds its bodies sunk into each other beyond what a step resolves
    for case in [
        "issue13_kd_1e6.toml",
        "issue13_kf_1e11_cutoff_nv.toml",
        "issue13_swarm_hex_nv.toml",
    ] {
        let path = regression(case);
        for plant in [PlantKind::Ideal, PlantKind::Physics] {
            match ending(&path, plant) {
                Some(RunError::Diverged { time, .. } | RunError::NonFinite { time, .. }) => {
                    assert!(time > 0.0 && time < 1.0, "{case} on {plant:?}: t = {time}");
                }
                Some(RunError::Unresolved { time, .. }) if plant == PlantKind::Physics => {
                    assert!(time > 0.0 && time < 1.0, "{case} on {plant:?}: t = {time}");
                }
                other => panic!("{case} on {plant:?}: {other:?}"),
            }
        }
    }
    // what no step could integrate is refused before either plant runs
    for (case, field) in [
        ("issue13_kd_1e200.toml", "controller.k_d"),
        ("issue13_mass_1e-300.toml", "robot.mass_kg"),
        ("issue13_kf_1e300_cutoff_nv.toml", "controller.k_f"),
        ("issue13_lemniscate_period_5e-324.toml", "reference"),
    ] {
        let e = scenario::load(&regression(case), Overrides::default()).expect_err(case);
        let msg = e.to_string();
        assert!(msg.contains(field) && msg.contains("line"), "{case}: {msg}");
    }
}

#[test]
fn the_estimate_bound_holds_on_the_physics_plant() {
    // swarm_hex with neighbour velocities: |θ̂| reached 8.1e7 against M_θ = 50 before the
    // update ended on the ball; however the run ends now, the bound holds at every sample
    let m = scenario::load(
        &regression("issue13_swarm_hex_nv.toml"),
        Overrides::default(),
    )
    .expect("valid");
    let r = sim::run(&m, PlantKind::Physics, &mut [], RunOptions::default());
    assert!(
        r.metrics.theta_norm_max <= m.adaptation().bound * (1.0 + 1e-12),
        "{} > {}",
        r.metrics.theta_norm_max,
        m.adaptation().bound
    );
    for th in &r.theta_hat {
        assert!(th.norm() <= m.adaptation().bound * (1.0 + 1e-12), "{th}");
    }
}

#[test]
fn a_complete_graph_too_large_is_refused_before_it_is_built() {
    // the square scenario with a complete graph over 10,000 robots
    let asset = std::fs::read_to_string(crate::scenario("holonomic_square.toml")).expect("asset");
    let graph_at = asset.find("# complete graph").expect("graph section");
    let potential_at = asset.find("[potential]").expect("potential section");
    let robots_at = asset.find("[[robots]]").expect("robots");
    let mut text = String::new();
    text.push_str(&asset[..robots_at]);
    for i in 0..10_000 {
        text.push_str(&format!("[[robots]]\npose = [{}, {}]\n", i % 100, i / 100));
    }
    text.push_str("\n[graph]\nkind = \"complete\"\nspacing_m = 0.5\n\n");
    text.push_str(&asset[potential_at..]);
    assert!(graph_at < potential_at);
    let t0 = Instant::now();
    let e = scenario::parse(&text, Path::new("big.toml"), Overrides::default())
        .expect_err("50 M edges");
    assert!(t0.elapsed() < Duration::from_secs(20), "{:?}", t0.elapsed());
    let msg = e.to_string();
    assert!(
        msg.contains("graph") && msg.contains("49995000 edges"),
        "{msg}"
    );
}

#[test]
fn thread_counts_beyond_a_few_per_core_are_refused_at_once() {
    let t0 = Instant::now();
    let o = flotilla(&[
        "--threads",
        "65535",
        "check",
        crate::scenario("paper_circle.toml")
            .to_str()
            .expect("utf-8"),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("per core"), "{}", stderr(&o));
    assert!(t0.elapsed() < Duration::from_secs(10), "{:?}", t0.elapsed());
}

#[test]
fn a_run_replaces_an_earlier_runs_files_and_its_leftovers() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("out");
    std::fs::create_dir_all(&out).expect("out");
    // an earlier comparison, a killed run's partial file, and a file of the user's
    for (name, body) in [
        ("comparison.json", "{}"),
        ("trajectory.csv.partial", "t,robot\n0,0\n"),
        ("notes.txt", "mine"),
    ] {
        std::fs::write(out.join(name), body).expect("write");
    }
    let o = flotilla(&[
        "run",
        crate::scenario("paper_circle.toml")
            .to_str()
            .expect("utf-8"),
        "--duration",
        "2",
        "--quiet",
        "--out",
        out.to_str().expect("utf-8"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        !out.join("comparison.json").exists(),
        "the earlier run's file is gone"
    );
    assert!(
        !out.join("trajectory.csv.partial").exists(),
        "the stale partial is gone"
    );
    assert!(
        out.join("notes.txt").exists(),
        "a file that is not a run's stays"
    );
    assert!(out.join("trajectory.csv").exists() && out.join("metrics.json").exists());
}

#[test]
fn small_refusals_of_the_command_line() {
    let scen = crate::scenario("paper_circle.toml");
    let scen = scen.to_str().expect("utf-8");
    let o = flotilla(&[
        "run",
        scen,
        "--duration",
        "1",
        "--quiet",
        "--record-robots",
        "0,0,1",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("robot 0 is listed twice"),
        "{}",
        stderr(&o)
    );
    if !cfg!(feature = "rerun") {
        return;
    }
    let dir = tempfile::tempdir().expect("tempdir");
    let file = dir.path().join("a-file");
    std::fs::write(&file, "x").expect("file");
    let rrd = file.join("run.rrd");
    let o = flotilla(&[
        "run",
        scen,
        "--duration",
        "1",
        "--quiet",
        "--out",
        dir.path().join("out").to_str().expect("utf-8"),
        "--rerun-save",
        rrd.to_str().expect("utf-8"),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("is a file, not a folder"),
        "{}",
        stderr(&o)
    );
}

// --- issue 19: inputs that passed and should not have, and results that were not finite

/// `flotilla` under a 1-GB address-space limit: a read that does not stop fails instead of
/// taking the machine's memory.
fn flotilla_bounded(args: &[&str]) -> Output {
    Command::new("sh")
        .arg("-c")
        .arg("ulimit -v 1000000 && exec \"$0\" \"$@\"")
        .arg(env!("CARGO_BIN_EXE_flotilla"))
        .args(args)
        .output()
        .expect("sh runs")
}

#[test]
fn a_file_without_a_length_is_read_only_to_the_limit() {
    // /dev/zero reports a length of 0 and never ends: `check` read it until memory ran out
    let t0 = Instant::now();
    let o = flotilla_bounded(&["check", "/dev/zero"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("/dev/zero")
            && stderr(&o).contains("more than 8388608 bytes")
            && stderr(&o).contains("MAX_FILE_BYTES"),
        "{}",
        stderr(&o)
    );
    assert!(t0.elapsed() < Duration::from_secs(20), "{:?}", t0.elapsed());
    // the library's reader, the one every scenario path goes through
    let e = scenario::read_limited(Path::new("/dev/zero")).expect_err("endless");
    assert!(matches!(e, scenario::ReadError::TooLarge { limit, .. } if limit == 8 << 20));
    // a file of exactly the limit is read (and then refused as TOML, not for its size)
    let dir = tempfile::tempdir().expect("tempdir");
    let at_limit = dir.path().join("at_limit.toml");
    std::fs::write(&at_limit, vec![b'#'; 8 << 20]).expect("write");
    assert_eq!(
        scenario::read_limited(&at_limit).map(|t| t.len()),
        Ok(8 << 20)
    );
    let over = dir.path().join("over.toml");
    std::fs::write(&over, vec![b'#'; (8 << 20) + 1]).expect("write");
    assert!(scenario::read_limited(&over).is_err());
}

#[test]
fn integers_beyond_the_magnitude_limit_are_refused_as_floats_are() {
    let path = regression("issue19_kf_integer.toml");
    let text = std::fs::read_to_string(&path).expect("case");
    let line = text[..text.find("\nk_f = 1000000000001").expect("k_f") + 1]
        .matches('\n')
        .count()
        + 1;
    // as written in the file, and as the message shows it
    for written in [
        "1000000000001",
        "-1_000_000_000_001",
        "0xE8D4A51001",
        "9223372036854775807",
    ] {
        let t = text.replacen("\nk_f = 1000000000001", &format!("\nk_f = {written}"), 1);
        let msg = scenario::parse(&t, Path::new("bad.toml"), Overrides::default())
            .expect_err(written)
            .to_string();
        assert!(
            msg.contains(&format!("controller.k_f (line {line}, column 7)"))
                && msg.contains(&format!("is {written};"))
                && msg.contains("MAX_MAGNITUDE"),
            "{written}: {msg}"
        );
    }
    // at the limit, an integer is accepted, as 1e12 written as a float is
    for v in ["1000000000000", "1e12"] {
        let t = text.replacen("\nk_f = 1000000000001", &format!("\nk_f = {v}"), 1);
        let m = scenario::parse(&t, Path::new("ok.toml"), Overrides::default()).expect(v);
        assert_eq!(m.controllers()[0].gains.k_f, 1e12);
    }
    // a seed is an identifier, not a quantity: any integer TOML can hold
    let seeded = std::fs::read_to_string(crate::scenario("swarm_hex.toml"))
        .expect("asset")
        .replacen("seed = 7", "seed = 9223372036854775807", 1);
    scenario::parse(&seeded, Path::new("seeded.toml"), Overrides::default()).expect("any seed");
}

#[test]
fn starts_whose_shapes_overlap_deeply_are_refused_at_once() {
    // 250 discs of radius 0.125 m on a 1-cm lattice: one physics step took 4 s
    let t0 = Instant::now();
    let e = scenario::load(
        &regression("issue19_overlapping_lattice.toml"),
        Overrides::default(),
    )
    .expect_err("overlapping discs");
    let msg = e.to_string();
    assert!(t0.elapsed() < Duration::from_secs(5), "{:?}", t0.elapsed());
    // the square lattice fills rows of 16: robots 0 and 1 are 1 cm apart, 0.24 m deep
    assert!(
        msg.contains("robots[1].pose")
            && msg.contains("robot 1's collision shape 0.240000 m deep into robot 0's")
            && msg.contains("at most 0.012500 m")
            && msg.contains("(line 16, column 1)"),
        "{msg}"
    );
    let o = flotilla(&[
        "check",
        regression("issue19_overlapping_lattice.toml")
            .to_str()
            .expect("utf-8"),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));

    // two discs of 0.125 m: 0.238 m apart overlap by 0.012 m (accepted), 0.236 m by 0.014 m
    let square = std::fs::read_to_string(crate::scenario("holonomic_square.toml")).expect("asset");
    let first = "pose = [0.9, -0.1]";
    assert!(square.contains(first));
    let second = square[square.find(first).expect("robot 0") + first.len()..]
        .lines()
        .find(|l| l.starts_with("pose"))
        .expect("robot 1")
        .to_string();
    for (x, refused) in [(1.138, false), (1.136, true)] {
        let t = square.replacen(&second, &format!("pose = [{x}, -0.1]"), 1);
        match scenario::parse(&t, Path::new("pair.toml"), Overrides::default()) {
            Ok(_) => assert!(!refused, "x = {x} accepted"),
            Err(e) => {
                let msg = e.to_string();
                assert!(
                    refused
                        && msg.contains("robots[1].pose")
                        && msg.contains("0.014000 m deep into robot 0's"),
                    "x = {x}: {msg}"
                );
            }
        }
    }

    // a robot started inside an obstacle: obstacle_course's robot 0 moved onto the first box
    let course = std::fs::read_to_string(crate::scenario("obstacle_course.toml")).expect("asset");
    let obstacle_at = course.find("[[obstacles]]").expect("obstacles");
    let position = course[obstacle_at..]
        .lines()
        .find(|l| l.starts_with("position_m"))
        .expect("position");
    let xy: Vec<f64> = position
        .split(['[', ']', ','])
        .filter_map(|s| s.trim().parse().ok())
        .collect();
    let t = course.replacen(
        "pose = [-2.0, 0.05]",
        &format!("pose = [{}, {}]", xy[0], xy[1]),
        1,
    );
    let msg = scenario::parse(&t, Path::new("course.toml"), Overrides::default())
        .expect_err("a robot in an obstacle")
        .to_string();
    assert!(
        msg.contains("robots[0].pose") && msg.contains("deep into obstacles[0]"),
        "{msg}"
    );
}

#[test]
fn the_overlap_check_is_linear_in_the_robots() {
    // 100,000 robots (the limit) on a hexagonal lattice 0.3 m apart, discs of 0.125 m: no
    // overlap, every neighbour pair looked at
    let text = std::fs::read_to_string(regression("issue19_overlapping_lattice.toml"))
        .expect("case")
        .replace("shape = \"square\"", "shape = \"hexagonal\"")
        .replace("count = 250", "count = 100000")
        .replace("spacing_m = 0.01", "spacing_m = 0.3");
    let t0 = Instant::now();
    let m = scenario::parse(&text, Path::new("big.toml"), Overrides::default()).expect("apart");
    let secs = t0.elapsed().as_secs_f64();
    assert_eq!(m.len(), 100_000);
    eprintln!("validating 100,000 robots: {secs:.2} s");
    assert!(secs < 30.0, "{secs} s");
}

#[test]
fn a_one_robot_run_leaves_out_the_distances_between_robots() {
    let path = regression("issue19_one_robot.toml");
    let dir = tempfile::tempdir().expect("tempdir");
    for plant in ["ideal", "physics"] {
        let out = dir.path().join(plant);
        let o = flotilla(&[
            "run",
            path.to_str().expect("utf-8"),
            "--plant",
            plant,
            "--out",
            out.to_str().expect("utf-8"),
        ]);
        assert!(o.status.success(), "{plant}: {}", stderr(&o));
        assert!(
            String::from_utf8_lossy(&o.stdout).contains("one robot: no distance between robots"),
            "{}",
            String::from_utf8_lossy(&o.stdout)
        );
        let text = std::fs::read_to_string(out.join("metrics.json")).expect("metrics");
        let v: serde_json::Value = serde_json::from_str(&text).expect("json");
        // the only nulls are the quantities absent by design: no second leader, no obstacle
        for (key, value) in v.as_object().expect("object") {
            assert!(
                !value.is_null()
                    || ["orientation_error_final", "min_obstacle_clearance"]
                        .contains(&key.as_str()),
                "{plant}: {key} is null in {text}"
            );
        }
        for key in ["min_center_distance", "min_clearance"] {
            assert!(v.get(key).is_none(), "{plant}: {key} in {text}");
            assert!(
                v["every_step"].get(key).is_none(),
                "{plant}: {key} in {text}"
            );
        }
        assert_eq!(v["status"], "completed");
        assert_eq!(v["t_end_secs"].as_f64(), Some(3.0));
    }
}

#[test]
fn loose_rtol_against_a_tight_atol_integrates_every_scenario() {
    // rtol / atol = 1e15: the first step guessed fell below the step floor and every scenario
    // stopped at t = 0 with `min_step_secs: null`
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scenarios");
    let mut names: Vec<_> = std::fs::read_dir(dir)
        .expect("assets")
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    names.sort();
    assert_eq!(names.len(), 14); // with issue 24's unicycle_pose_aicardi and unicycle_park
    for path in names {
        let m = scenario::load(
            &path,
            Overrides {
                duration_secs: Some(2.0),
                output_every_secs: Some(1.0),
                rtol: Some(0.1),
                atol: Some(1e-16),
                ..Default::default()
            },
        )
        .expect("valid");
        let r = sim::run(&m, PlantKind::Ideal, &mut [], RunOptions::default());
        assert!(r.error.is_none(), "{}: {:?}", path.display(), r.error);
        let i = r.metrics.integrator.expect("dopri5");
        assert!(i.accepted_steps > 0, "{}", path.display());
        // the first step starts at the floor 64 ε (1.42e-14 s) and grows
        assert!(
            i.min_step_secs >= 64.0 * f64::EPSILON && i.min_step_secs.is_finite(),
            "{}: {}",
            path.display(),
            i.min_step_secs
        );
    }
}
