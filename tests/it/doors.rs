//! Promises on the doors a law enters by (issue 34): whatever a law answers, a run ends as the
//! README's *Guarantees* say, on every plant: a non-finite command stops the run naming the
//! robot, the time and the value, and the estimate's bound holds at every update however large
//! the law's regressor and error.

use flotilla::adaptation::{Regressor, Theta};
use flotilla::control::{Command, FormationLaw, LawView};
use flotilla::recording::MemoryObserver;
use flotilla::sim::{self, PlantKind, RunError, RunOptions};
use flotilla::{Model, Overrides};
use nalgebra::Vector2;

fn paper(secs: f64) -> Model {
    flotilla::load(
        &crate::scenario("paper_circle.toml"),
        Overrides {
            duration_secs: Some(secs),
            ..Default::default()
        },
    )
    .expect("the paper scenario")
}

/// Holds still until `from` s, then robot 1 asks for a NaN force (and a NaN velocity).
struct GoesNan {
    from: f64,
}

impl FormationLaw for GoesNan {
    fn command(&self, view: &LawView<'_>, _rate: &mut [f64]) -> Command {
        let bad = view.index == 1 && view.time >= self.from;
        let x = if bad { f64::NAN } else { 0.0 };
        Command {
            force: Vector2::new(x, 0.0) - 50.0 * view.own.nu,
            nu_d: Vector2::new(x, 0.0),
            ..Command::default()
        }
    }
}

/// Item 3: a NaN command stops the run on every plant, at its time, naming the robot. The
/// physics plant reported `completed` with the robots at rest (the engine drops a NaN force)
/// and NaN in the recorded forces.
#[test]
fn a_non_finite_command_stops_the_run_on_every_plant() {
    let m = paper(2.0);
    let laws: Vec<GoesNan> = (0..m.len()).map(|_| GoesNan { from: 0.5 }).collect();
    for plant in PlantKind::ALL {
        let mut mem = MemoryObserver::default();
        let r = sim::run_with_laws(&m, &laws, plant, &mut [&mut mem], RunOptions::default());
        let Some(RunError::NonFinite {
            robot,
            time,
            quantity,
        }) = &r.error
        else {
            panic!("{plant}: {:?}", r.error);
        };
        assert_eq!(*robot, 1, "{plant}");
        // at the first step that used the command: within one control period of 0.5 s
        assert!((0.5..=0.5 + 0.011).contains(time), "{plant}: t = {time}");
        if plant == PlantKind::Physics {
            assert_eq!(quantity, "commanded force (NaN, 0) N");
        }
        assert!(!r.metrics.status.is_completed(), "{plant}");
        // every sample before the stop is kept, and finite
        assert_eq!(mem.t, [0.0], "{plant}");
        let finite = |v: &Vector2<f64>| v.iter().all(|x| x.is_finite());
        assert!(mem.commands.iter().flatten().all(|c| finite(&c.force)));
    }
}

/// `θ̂̇` of (15) from a regressor and an error of 1e100 each: about 1e200 per second.
struct Huge;

impl FormationLaw for Huge {
    fn command(&self, view: &LawView<'_>, _rate: &mut [f64]) -> Command {
        Command {
            force: -50.0 * view.own.nu,
            regressor: Regressor::repeat(1e100),
            s: Vector2::repeat(1e100),
            ..Command::default()
        }
    }
}

/// Item 4: however large the law's `Y` and `s`, `|θ̂| ≤ M_θ` at every update on the ideal and
/// physics plants; the projection was skipped where the norm overflowed, and the run completed
/// with |θ̂| = 1.4e202 and `theta_norm_max` null.
#[test]
fn the_estimates_bound_holds_however_large_the_laws_regressor() {
    let m = paper(2.0);
    let bound = m.adaptation().bound;
    let laws: Vec<Huge> = (0..m.len()).map(|_| Huge).collect();
    for plant in [PlantKind::Ideal, PlantKind::Physics] {
        let mut mem = MemoryObserver::default();
        let r = sim::run_with_laws(&m, &laws, plant, &mut [&mut mem], RunOptions::default());
        assert!(r.error.is_none(), "{plant}: {:?}", r.error);
        let along = (mem.theta_hat.iter().flatten().chain(&r.theta_hat))
            .map(Theta::norm)
            .fold(0.0, f64::max);
        // on the bound (the estimate was driven out of it at every step), never beyond
        assert!(
            (along - bound).abs() <= bound * 1e-12,
            "{plant}: max |θ̂| = {along}"
        );
        assert!(
            r.metrics.theta_norm_max <= bound * (1.0 + 1e-12),
            "{plant}: {}",
            r.metrics.theta_norm_max
        );
    }
}

/// Issue 34, item 2: a plant whose step the budget does not allow runs no step, from the
/// library too (a door refuses it before anything is written: `PlantKind::check`): the run
/// stops at t = 0 naming the step, instead of running for days.
#[test]
fn a_plant_over_the_step_budget_takes_no_step() {
    let mut tiny = flotilla::scenario::FieldOverrides::default();
    tiny.set("physics.dt_secs", 1e-12);
    let m = paper(1.0).with_fields(&tiny).expect("loads");
    let started = std::time::Instant::now();
    let mut mem = MemoryObserver::default();
    let r = sim::run(
        &m,
        PlantKind::Physics,
        &mut [&mut mem],
        RunOptions::default(),
    );
    assert!(started.elapsed().as_secs() < 10, "{:?}", started.elapsed());
    match &r.error {
        Some(RunError::Plant {
            plant,
            time,
            reason,
        }) => {
            assert_eq!((plant.as_str(), *time), ("physics", 0.0));
            assert!(
                reason.contains("refused before its first step: its step of 0.000000000001 s gives 1.000e12 steps for 1 s"),
                "{reason}"
            );
        }
        other => panic!("{other:?}"),
    }
    // nothing moved, nothing observed
    assert_eq!(r.robots, m.initial());
    assert!(mem.t.is_empty(), "{:?}", mem.t);
    // the other plants do not take that step
    let k = sim::run(&m, PlantKind::Kinematic, &mut [], RunOptions::default());
    assert_eq!(k.error, None);
}
