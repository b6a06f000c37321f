//! The steppable [`Simulation`] (issue 33): one loop that every door goes through. Stepping by
//! hand, in any grouping, gives [`sim::run`]'s numbers to the bit on every plant and
//! integrator, for the paper's laws, the scenario's filtered laws and a law of one's own with
//! state; the views it hands out are the laws'; and every plant keeps a law's own projection
//! of its state (the kinematic plant skipped it).

use flotilla::control::{Command, FormationLaw};
use flotilla::control::{Kinematic, KinematicLaw, LawState, LawView, StateVar, Velocity};
use flotilla::recording::MemoryObserver;
use flotilla::scenario::file::IntegratorName;
use flotilla::sim::{self, Observer, ObserverError, PlantKind, RunError, RunOptions, RunResult};
use flotilla::sim::{Simulation, Snapshot};
use flotilla::{Model, Overrides};
use nalgebra::Vector2;

fn load(name: &str, over: Overrides) -> Model {
    flotilla::load(&crate::scenario(name), over).expect("scenario")
}

fn short(name: &str, secs: f64, integrator: Option<IntegratorName>) -> Model {
    load(
        name,
        Overrides {
            duration_secs: Some(secs),
            integrator,
            ..Default::default()
        },
    )
}

/// Every number of the two results' state and metrics, to the bit (the wall time aside).
fn assert_same(a: &RunResult, b: &RunResult, what: &str) {
    let bits = |r: &RunResult| {
        let mut v: Vec<u64> = Vec::new();
        for s in &r.robots {
            v.extend([s.position.x, s.position.y, s.heading, s.nu.x, s.nu.y].map(f64::to_bits));
        }
        v.extend(r.theta_hat.iter().flatten().map(|x| x.to_bits()));
        v.extend(r.law_state.iter().map(|x| x.to_bits()));
        v.extend(r.law_sampled.iter().map(|x| x.to_bits()));
        v
    };
    assert_eq!(bits(a), bits(b), "{what}: final state");
    let metrics = |r: &RunResult| {
        let mut m = serde_json::to_value(&r.metrics).expect("metrics as json");
        m.as_object_mut()
            .expect("an object")
            .remove("wall_time_secs");
        m
    };
    assert_eq!(metrics(a), metrics(b), "{what}: metrics");
    assert_eq!(a.error, b.error, "{what}: error");
}

/// A velocity law with state through the crate's adapter: consensus on the relative
/// positions, leaders on their reference (its filter `ξ` is the law's continuous state).
struct Consensus;

impl KinematicLaw for Consensus {
    fn velocity(&self, view: &LawView<'_>) -> Velocity {
        let mut v = -view
            .neighbours()
            .map(|n| n.relative_position)
            .sum::<Vector2<f64>>();
        if let Some(r) = view.leader {
            v += r.velocity - (view.own.position - r.position);
        }
        Velocity::Point(0.5 * v)
    }
}

/// The four ways the ideal and other plants integrate.
fn setups() -> [(&'static str, Option<IntegratorName>, PlantKind); 4] {
    [
        ("ideal rk4", None, PlantKind::Ideal),
        (
            "ideal dopri5",
            Some(IntegratorName::Dopri5),
            PlantKind::Ideal,
        ),
        ("physics", None, PlantKind::Physics),
        ("kinematic", None, PlantKind::Kinematic),
    ]
}

/// Stepped one step at a time, in uneven chunks with `advance_to`, or run whole: the same
/// result to the bit, with the scenario's own laws, on every plant and integrator, and the
/// same samples shown to an observer.
#[test]
fn stepping_by_hand_gives_the_runs_numbers_to_the_bit() {
    for scenario in ["paper_circle.toml", "crossing_barrier.toml"] {
        for (name, integrator, plant) in setups() {
            let m = short(scenario, 3.0, integrator);
            let what = format!("{scenario} on {name}");
            let mut whole_mem = MemoryObserver::default();
            let whole = sim::run(&m, plant, &mut [&mut whole_mem], RunOptions::default());
            assert!(whole.error.is_none(), "{what}: {:?}", whole.error);

            let mut sim = Simulation::new(&m, plant);
            let mut steps = 0;
            while !sim.is_done() {
                sim.step().expect("a step");
                steps += 1;
            }
            assert!(steps > 3, "{what}: {steps} steps");
            assert_same(&sim.finish(), &whole, &format!("{what}, step by step"));

            let mut mem = MemoryObserver::default();
            let mut sim = Simulation::wrapped(
                &m,
                plant,
                Box::new(|p| p),
                vec![&mut mem],
                RunOptions::default(),
            );
            for t in [0.0, 0.0123, 0.7, 0.7, 1.0, 2.2] {
                sim.advance_to(t).expect("advance");
                assert!(sim.time() >= t, "{what}: at {} for {t}", sim.time());
            }
            let stepped = sim.run();
            assert_same(&stepped, &whole, &format!("{what}, in chunks"));
            assert_eq!(mem.t, whole_mem.t, "{what}: sample times");
            assert_eq!(mem.robots, whole_mem.robots, "{what}: samples");
        }
    }
}

/// A law of one's own with continuous state (the velocity adapter's filter) through
/// [`Simulation::with_laws`], stepped, equals [`sim::run_with_laws`].
#[test]
fn a_law_of_ones_own_with_state_steps_as_it_runs() {
    for (name, integrator, plant) in setups() {
        let m = short("paper_circle.toml", 2.0, integrator);
        let laws: Vec<_> = (m.controllers().iter())
            .map(|c| Kinematic::new(Consensus, c.body, c.gains.k_d))
            .collect();
        let whole = sim::run_with_laws(&m, &laws, plant, &mut [], RunOptions::default());
        assert!(whole.error.is_none(), "{name}: {:?}", whole.error);
        assert_eq!(whole.law_state.len(), 2 * m.len());
        let mut sim = Simulation::with_laws(&m, &laws, plant);
        while !sim.is_done() {
            sim.advance_to(sim.time() + 0.25).expect("advance");
        }
        assert_same(&sim.finish(), &whole, name);
    }
}

/// The views a simulation hands out are the laws' own: a law that records its view at `t = 0`
/// sees what [`Simulation::views`] shows before the first step.
#[test]
fn the_views_are_what_the_laws_see() {
    use std::sync::Mutex;

    /// What a robot sees: its index, position, neighbours' relative positions, a leader.
    type Row = (usize, Vector2<f64>, Vec<(usize, Vector2<f64>)>, bool);

    /// The paper's law, keeping what it saw at `t = 0`.
    struct Seen<'s> {
        law: &'s flotilla::control::RobotController,
        at0: &'s Mutex<Vec<Row>>,
    }
    impl FormationLaw for Seen<'_> {
        fn command(&self, view: &LawView<'_>, rate: &mut [f64]) -> Command {
            if view.time == 0.0 {
                let nbs = view
                    .neighbours()
                    .map(|n| (n.index, n.relative_position))
                    .collect();
                let row = (view.index, view.own.position, nbs, view.leader.is_some());
                self.at0.lock().expect("lock").push(row);
            }
            FormationLaw::command(self.law, view, rate)
        }
    }

    let m = short("paper_circle.toml", 1.0, None);
    let at0 = Mutex::new(Vec::new());
    let laws: Vec<_> = (m.controllers().iter())
        .map(|law| Seen { law, at0: &at0 })
        .collect();
    let mut sim = Simulation::with_laws(&m, &laws, PlantKind::Ideal);
    let mut shown = Vec::new();
    sim.views(|i, view| {
        let nbs = view
            .neighbours()
            .map(|n| (n.index, n.relative_position))
            .collect();
        shown.push((i, view.own.position, nbs, view.leader.is_some()));
    });
    assert_eq!(shown.len(), m.len());
    // showing the views changed nothing, and the first step's first evaluation saw them
    sim.step().expect("a step");
    let mut seen = at0.lock().expect("lock").clone();
    seen.sort_by_key(|r| r.0);
    seen.dedup_by_key(|r| r.0);
    assert_eq!(seen, shown);
    assert!(shown.iter().any(|r| r.3), "a leader robot");
    assert!(
        shown.iter().all(|r| !r.2.is_empty()),
        "every robot has neighbours"
    );
}

/// A simulation finished before its end says so, and keeps what it did.
#[test]
fn finishing_early_closes_the_run_at_the_time_reached() {
    let m = short("paper_circle.toml", 3.0, None);
    let mut sim = Simulation::new(&m, PlantKind::Kinematic);
    sim.advance_to(1.0).expect("advance");
    let r = sim.finish();
    assert_eq!(r.error, Some(RunError::Closed { time: 1.0 }));
    assert!(
        r.metrics.status.to_string().starts_with("stopped"),
        "{}",
        r.metrics.status
    );
    let whole_1s = sim::run(
        &short("paper_circle.toml", 1.0, None),
        PlantKind::Kinematic,
        &mut [],
        RunOptions::default(),
    );
    assert_eq!(r.robots, whole_1s.robots);
}

/// A velocity law with an integral whose anti-windup clamp is its projection
/// ([`FormationLaw::project_state`]): the clamp holds at every step on every plant. The
/// kinematic plant never called the projection, and the integral ran to 2.1 (issue 33).
#[test]
fn every_plant_keeps_a_laws_projection_of_its_state() {
    const CLAMP: f64 = 1.0;

    /// Goes to a point 2 m away at 0.5 m/s, integrating the distance still to go, clamped.
    struct Windup;
    impl FormationLaw for Windup {
        fn state(&self) -> LawState {
            LawState {
                continuous: vec![StateVar::new("integral", 0.0)],
                sampled: Vec::new(),
            }
        }
        fn command(&self, view: &LawView<'_>, rate: &mut [f64]) -> Command {
            let goal = Vector2::new(2.0, 0.0) + 0.3 * view.index as f64 * Vector2::y();
            let e = goal - view.own.position;
            rate[0] = e.norm();
            let v_d = 0.5 * e.normalize();
            Command {
                force: 50.0 * (v_d - view.own.velocity),
                nu_d: v_d,
                ..Command::default()
            }
        }
        fn project_state(
            &self,
            _adaptation: &flotilla::adaptation::AdaptiveLaw,
            _theta_hat: &mut flotilla::adaptation::Theta,
            state: &mut [f64],
        ) -> bool {
            let clamped = state[0].min(CLAMP);
            let moved = clamped != state[0];
            state[0] = clamped;
            moved
        }
    }

    /// The largest law state of any sample.
    #[derive(Default)]
    struct Peak(f64);
    impl Observer for Peak {
        fn observe(&mut self, s: &Snapshot<'_>) -> Result<(), ObserverError> {
            self.0 = s.law.continuous.iter().fold(self.0, |a, &b| a.max(b));
            Ok(())
        }
    }

    let m = short("holonomic_square.toml", 3.0, None);
    let laws: Vec<Windup> = (0..m.len()).map(|_| Windup).collect();
    for plant in PlantKind::ALL {
        let mut seen = Peak::default();
        let r = sim::run_with_laws(&m, &laws, plant, &mut [&mut seen], RunOptions::default());
        assert!(r.error.is_none(), "{plant}: {:?}", r.error);
        let peak = r.law_state.iter().fold(seen.0, |a, &b| a.max(b));
        // it reaches the clamp (unclamped it passes 2 in the first 2 s) and never passes it
        assert_eq!(peak, CLAMP, "{plant}: the integral's peak");
    }
}

/// The matrix of doors (issue 33, deliverable 5), for the scenario's own laws: the CLI's
/// `flotilla run` writes the bytes that a [`Simulation`] stepped by hand in uneven chunks
/// writes through the same observer, on every plant and integrator, for the paper's law and
/// for the paper's kinematic part behind the CBF filter (`--set safety.filter=cbf`). A study's
/// run is the CLI's to the byte (`tests/it/study.rs`), and [`sim::run`] is [`Simulation::run`]
/// (above); the Python doors are checked against the CLI's files by `python/tests`.
#[test]
fn the_cli_writes_what_a_simulation_stepped_by_hand_writes() {
    use flotilla::recording::{CsvObserver, RecordFilter, write_json};
    use flotilla::scenario::FieldOverrides;
    use std::process::Command;

    let dir = tempfile::tempdir().expect("tempdir");
    let cases: [(&str, &str, Option<&str>, f64); 3] = [
        (
            "paper_circle",
            "assets/scenarios/paper_circle.toml",
            None,
            4.0,
        ),
        (
            "holonomic_square_nv",
            "assets/scenarios/holonomic_square_nv.toml",
            None,
            4.0,
        ),
        (
            "swap_8_cbf",
            "assets/studies/safety/swap_8.toml",
            Some("safety.filter=cbf"),
            6.0,
        ),
    ];
    for (name, file, set, secs) in cases {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(file);
        for (plant_name, integrator, plant) in setups() {
            let what = format!("{name} on {plant_name}");
            let cli_dir = dir.path().join(format!("{name}-{plant_name}-cli"));
            let mut cmd = Command::new(env!("CARGO_BIN_EXE_flotilla"));
            cmd.arg("run").arg(&path).args(["--plant", plant.name()]);
            cmd.args(["--duration", &secs.to_string(), "--quiet", "--out"]);
            cmd.arg(&cli_dir);
            if integrator.is_some() {
                cmd.args(["--integrator", "dopri5"]);
            }
            if let Some(s) = set {
                cmd.args(["--set", s]);
            }
            let o = cmd.output().expect("the CLI runs");
            // a stop (exit 1: the CBF's kinks are too rough for dopri5's error control) is a
            // result too, and both doors must give it alike
            let stopped = o.status.code() == Some(1);
            assert!(
                o.status.success() || stopped,
                "{what}: {}",
                String::from_utf8_lossy(&o.stderr)
            );

            let mut fields = FieldOverrides::default();
            if set.is_some() {
                fields.set("safety.filter", "cbf");
            }
            let over = Overrides {
                duration_secs: Some(secs),
                integrator,
                ..Default::default()
            };
            let m = flotilla::scenario::load_with(&path, over, &fields).expect("scenario");
            let lib_dir = dir.path().join(format!("{name}-{plant_name}-stepped"));
            std::fs::create_dir_all(&lib_dir).expect("dir");
            let mut csv = CsvObserver::create(&lib_dir, &m, RecordFilter::default()).expect("csv");
            let mut sim = Simulation::wrapped(
                &m,
                plant,
                Box::new(|p| p),
                vec![&mut csv],
                RunOptions::default(),
            );
            let mut t = 0.0;
            while !sim.is_done() {
                t += 0.37;
                if sim.advance_to(t).is_err() {
                    break;
                }
            }
            let r = sim.finish();
            assert_eq!(r.error.is_some(), stopped, "{what}: {:?}", r.error);
            csv.finish().expect("trajectory.csv");
            write_json(&lib_dir.join("metrics.json"), &r.metrics).expect("metrics.json");

            let read = |d: &std::path::Path, f: &str| {
                std::fs::read_to_string(d.join(f)).unwrap_or_else(|e| panic!("{what}: {f}: {e}"))
            };
            let rows = read(&cli_dir, "trajectory.csv");
            assert!(rows.lines().count() > 4, "{what}: {rows}");
            assert!(
                rows == read(&lib_dir, "trajectory.csv"),
                "{what}: trajectory.csv"
            );
            let no_wall = |s: String| -> String {
                s.lines()
                    .filter(|l| !l.contains("wall_time"))
                    .collect::<Vec<_>>()
                    .join("\n")
            };
            assert_eq!(
                no_wall(read(&cli_dir, "metrics.json")),
                no_wall(read(&lib_dir, "metrics.json")),
                "{what}: metrics.json"
            );
        }
    }
}
