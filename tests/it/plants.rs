//! Any plant through the one run loop: the kinematic plant meets the paper's claims, `compare`
//! puts three plants side by side, and a plant built as a trait object or outside the crate
//! gets the loop's checks and outputs.
//!
//! Why the kinematic plant must meet Theorems 1–3: with `ν = ν_d` exactly the dynamic layer's
//! error `s` is zero, and what remains is the kinematic part of the same laws, whose Lyapunov
//! argument ((17), (46) without the `sᵀ M s` term) is the theorems' own. The claims and their
//! tolerances are those of `claims.rs`.

use std::process::Command;

use flotilla::Overrides;
use flotilla::plant::{Plant, StepFailure};
use flotilla::scenario;
use flotilla::sim::{self, PlantKind, RunError, RunOptions};

use crate::claims::{check_claims, load, run_on};

#[test]
fn paper_circle_meets_theorem_3_on_the_kinematic_plant() {
    let model = load("paper_circle.toml");
    let (r, mem) = run_on(&model, PlantKind::Kinematic);
    check_claims(&model, &r, &mem);
    assert_eq!(r.metrics.plant, "kinematic");
    // no dynamics to adapt: the estimates stay where they started
    assert_eq!(r.theta_hat, model.theta_hat0());
}

#[test]
fn holonomic_squares_meet_theorems_1_and_2_on_the_kinematic_plant() {
    for name in ["holonomic_square.toml", "holonomic_square_nv.toml"] {
        let model = load(name);
        let (r, mem) = run_on(&model, PlantKind::Kinematic);
        check_claims(&model, &r, &mem);
        assert_eq!(r.theta_hat, model.theta_hat0(), "{name}: nothing to adapt");
    }
}

/// A plant boxed as a trait object runs the loop to the same bits as the crate's own entry.
#[test]
fn a_boxed_plant_gives_the_bits_of_the_plant_kind() {
    let model = scenario::load(
        &crate::scenario("paper_circle.toml"),
        Overrides {
            duration_secs: Some(5.0),
            ..Default::default()
        },
    )
    .expect("loads");
    for kind in PlantKind::ALL {
        let direct = sim::run(&model, kind, &mut [], RunOptions::default());
        let boxed = sim::run_plant(
            &model,
            model.controllers(),
            |robots| -> Box<dyn Plant> { kind.build(&model, robots) },
            &mut [],
            RunOptions::default(),
        );
        assert_eq!(direct.robots, boxed.robots, "{kind}");
        assert_eq!(direct.theta_hat, boxed.theta_hat, "{kind}");
        assert_eq!(direct.metrics.plant, kind.name());
    }
}

/// A plant outside the crate whose state goes bad is stopped by the loop, with the robot, the
/// quantity and the time, as the crate's plants are; a plant's own refusal is a run error
/// naming the plant.
#[test]
fn a_plant_of_ones_own_gets_the_loops_checks() {
    use flotilla::plant::{Control, LoopState, PlantExtras, PlantReport, Sample};
    struct Runaway {
        state: LoopState,
        steps: usize,
        refuse_at: Option<usize>,
    }
    impl Plant for Runaway {
        fn name(&self) -> &str {
            "runaway"
        }
        fn time(&self) -> f64 {
            self.steps as f64 * 0.1
        }
        fn state(&self) -> &LoopState {
            &self.state
        }
        fn nominal_step(&self) -> f64 {
            0.1
        }
        fn before_output(&self, k: usize) -> bool {
            self.steps < 10 * k
        }
        fn step(&mut self, _c: &mut dyn Control) -> Result<(), StepFailure> {
            if self.refuse_at == Some(self.steps) {
                return Err(StepFailure::Other {
                    time: self.time(),
                    reason: "out of fuel".into(),
                });
            }
            self.steps += 1;
            // robot 1 speeds up tenfold every step
            let r = &mut self.state.robots[1];
            r.nu = Vector2::new(r.nu.x.abs().max(1.0) * 10.0, 0.0);
            Ok(())
        }
        fn sample(&mut self, _k: usize, _c: &mut dyn Control) -> Sample<'_> {
            Sample {
                state: &self.state,
                extras: PlantExtras::default(),
            }
        }
        fn finish(&mut self) -> PlantReport {
            PlantReport::default()
        }
    }
    use nalgebra::Vector2;
    let model = load("paper_circle.toml");
    let run = |refuse_at| {
        sim::run_plant(
            &model,
            model.controllers(),
            |robots| Runaway {
                state: robots.initial_state(),
                steps: 0,
                refuse_at,
            },
            &mut [],
            RunOptions::default(),
        )
    };
    let r = run(None);
    match &r.error {
        Some(RunError::Diverged {
            robot: 1,
            quantity,
            time,
            ..
        }) => {
            assert_eq!(quantity, "speed");
            // 10^k m/s passes the 10^4 m/s limit at the fourth step... whatever the limit,
            // it is the step at which 10^k first exceeds it
            let k = (flotilla::scenario::limits::MAX_SPEED_MPS.log10().floor() + 1.0) as usize;
            assert!((time - k as f64 * 0.1).abs() < 1e-12, "stopped at {time} s");
        }
        other => panic!("expected a divergence stop, got {other:?}"),
    }
    assert!(!r.metrics.status.is_completed());
    assert_eq!(r.metrics.plant, "runaway");
    let r = run(Some(2));
    assert_eq!(
        r.error,
        Some(RunError::Plant {
            plant: "runaway".into(),
            time: 0.2,
            reason: "out of fuel".into()
        })
    );
}

fn flotilla() -> Command {
    Command::new(env!("CARGO_BIN_EXE_flotilla"))
}

/// `compare --plants` runs any three plants, the first as the reference, and says what it
/// refuses before anything runs.
#[test]
fn compare_puts_three_plants_side_by_side() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("cmp");
    let o = flotilla()
        .args([
            "compare",
            "--plants",
            "ideal,physics,kinematic",
            "--duration",
            "20",
        ])
        .arg(crate::scenario("paper_circle.toml"))
        .arg("--out")
        .arg(&out)
        .output()
        .expect("runs");
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(stdout.contains("kinematic plant − ideal plant"), "{stdout}");
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("comparison.json")).expect("json"))
            .expect("parses");
    assert_eq!(
        json["plants"],
        serde_json::json!(["ideal", "physics", "kinematic"])
    );
    for p in ["ideal", "physics", "kinematic"] {
        assert_eq!(json[p]["plant"], p, "metrics of {p}");
        assert_eq!(json[format!("{p}_dt_secs")], 0.001);
    }
    let others = json["others"].as_array().expect("others");
    assert_eq!(others.len(), 1);
    assert_eq!(others[0]["plant"], "kinematic");
    // the kinematic plant has no dynamic lag to follow: it leaves the ideal plant's path by
    // millimetres (the lag of ν behind ν_d), where Rapier stays within 1e-4 m of it
    let kin = others[0]["max_position_deviation_m"]
        .as_f64()
        .expect("number");
    let phys = json["max_position_deviation_m"].as_f64().expect("number");
    assert!(phys < 1e-4, "physics − ideal {phys} m");
    assert!(kin > 10.0 * phys && kin < 0.05, "kinematic − ideal {kin} m");
    let rows = std::fs::read_to_string(out.join("comparison_kinematic.csv")).expect("csv");
    assert_eq!(
        rows.lines().count(),
        1 + 21 * 3,
        "a row per robot and sample"
    );

    // the default comparison keeps its files as they were: no `plants`, no `others`
    let out2 = dir.path().join("cmp2");
    let o = flotilla()
        .args(["compare", "--duration", "2"])
        .arg(crate::scenario("paper_circle.toml"))
        .arg("--out")
        .arg(&out2)
        .output()
        .expect("runs");
    assert!(o.status.success());
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out2.join("comparison.json")).expect("json"))
            .expect("parses");
    assert!(json.get("plants").is_none() && json.get("others").is_none());
    assert!(!out2.join("comparison_kinematic.csv").exists());

    for (plants, says) in [
        ("ideal", "at least two plants"),
        ("ideal,ideal", "named twice"),
        ("ideal,rigid", "unknown plant `rigid`"),
    ] {
        let o = flotilla()
            .args(["compare", "--plants", plants])
            .arg(crate::scenario("paper_circle.toml"))
            .arg("--out")
            .arg(dir.path().join("refused"))
            .output()
            .expect("runs");
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{plants}: {err}");
        assert!(err.contains(says), "{plants}: {err}");
    }
    let o = flotilla()
        .args(["compare", "--plants", "ideal,kinematic", "--dt-sweep"])
        .arg(crate::scenario("paper_circle.toml"))
        .arg("--out")
        .arg(dir.path().join("refused"))
        .output()
        .expect("runs");
    assert_eq!(o.status.code(), Some(2));
    assert!(
        !dir.path().join("refused").exists(),
        "nothing written for a refusal"
    );
}

/// `run --plant kinematic` writes the same files as the other plants.
#[test]
fn run_on_the_kinematic_plant_writes_the_usual_files() {
    let dir = tempfile::tempdir().expect("tempdir");
    let o = flotilla()
        .args(["run", "--plant", "kinematic", "--duration", "3"])
        .arg(crate::scenario("obstacle_course.toml"))
        .arg("--out")
        .arg(dir.path())
        .output()
        .expect("runs");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let csv = std::fs::read_to_string(dir.path().join("trajectory.csv")).expect("csv");
    let ideal_header = {
        let d2 = tempfile::tempdir().expect("tempdir");
        let o = flotilla()
            .args(["run", "--duration", "3"])
            .arg(crate::scenario("obstacle_course.toml"))
            .arg("--out")
            .arg(d2.path())
            .output()
            .expect("runs");
        assert!(o.status.success());
        std::fs::read_to_string(d2.path().join("trajectory.csv"))
            .expect("csv")
            .lines()
            .next()
            .map(str::to_string)
    };
    assert_eq!(csv.lines().next().map(str::to_string), ideal_header);
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("metrics.json")).expect("metrics"))
            .expect("parses");
    assert_eq!(m["plant"], "kinematic");
    assert_eq!(m["status"], "completed");
    assert!(m["min_obstacle_clearance"].as_f64().expect("obstacles") > 0.0);
}
