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
    // (they used to oscillate there and "complete"); both now stop as diverged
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
        r.metrics.theta_norm_max <= m.adaptation.bound * (1.0 + 1e-12),
        "{} > {}",
        r.metrics.theta_norm_max,
        m.adaptation.bound
    );
    for th in &r.theta_hat {
        assert!(th.norm() <= m.adaptation.bound * (1.0 + 1e-12), "{th}");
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
