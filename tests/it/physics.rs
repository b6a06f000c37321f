//! The physics plant on its own: the constraint, the free rigid body, contact.
//!
//! Tolerances, and why:
//! * lateral velocity after the constraint: 1e-9 m/s (issue 3); the impulse is exact, so only
//!   rounding (~1e-16) remains.
//! * free body vs spec §2: Rapier's integrator is first order; at dt = 1e-4 s over 2 s the
//!   drift of `u` and `ω` is O(dt·|ω̇|·T) ≈ 1e-4 of their change — 1e-3 relative is ample and
//!   still fails if the centre-of-mass coupling (`d_c`) were missing (a 30 % effect here).
//! * penetration: Rapier lets shapes overlap by its allowed linear error (0.005 m by default)
//!   while it pushes them apart; 2× that is the most a correct contact may show.

use flotilla::Overrides;
use flotilla::adaptation::Theta;
use flotilla::internals::Rk4;
use flotilla::plant::{Figure, LoopState, Part};
use flotilla::plant::{PhysicsConfig, PhysicsPlant};
use flotilla::plant::{Plant, RobotModel, RobotState, Robots, state_rate};
use flotilla::scenario::{self, Model};
use flotilla::sim::{self, PlantKind, RunOptions};
use nalgebra::Vector2;

/// Rapier's default allowed linear error (penetration it tolerates while resolving), m.
const ALLOWED_PENETRATION: f64 = 0.005;

/// Two unicycles of the paper's model facing each other on the x axis.
fn head_on(gap_m: f64, dt: f64) -> Model {
    let text = std::fs::read_to_string(crate::scenario("paper_circle.toml")).expect("asset");
    let text = text
        .replace(
            "[[robots]]\npose = [0.8, -0.2, 1.27]\n[[robots]]\npose = [1.45, -0.15, 1.77]\n[[robots]]\npose = [1.1, -0.6, 1.5707963267948966]\n",
            &format!("[[robots]]\npose = [0.0, 0.0, 0.0]\n[[robots]]\npose = [{gap_m}, 0.0, 3.141592653589793]\n"),
        )
        .replace("[[leaders]]\nrobot = 1\noffset_m = [0.0, -0.3]    # 0.3 m to leader 1's right\n", "")
        .replace("dt_secs = 0.001           # RK4", &format!("dt_secs = {dt}  # RK4"));
    let text = format!("{text}\n[physics]\ndt_secs = {dt}\n");
    scenario::parse(
        &text,
        std::path::Path::new("head_on.toml"),
        Overrides::default(),
    )
    .expect("head-on scenario")
}

/// The physics plant of `model` with its robots starting from `initial` and its `[physics]`
/// edited by `configure` (a plant of its own, the scenario untouched).
fn plant_from(
    model: &Model,
    initial: &[RobotState],
    configure: impl FnOnce(&mut PhysicsConfig),
) -> PhysicsPlant {
    let mut cfg = model.physics().clone();
    configure(&mut cfg);
    let robots = Robots {
        initial,
        ..sim::robots_of(model)
    };
    PhysicsPlant::new(&cfg, robots, model.obstacles())
}

#[test]
fn constraint_leaves_no_lateral_velocity_on_the_paper_scenario() {
    let m = scenario::load(
        &crate::scenario("paper_circle.toml"),
        Overrides {
            duration_secs: Some(60.0),
            ..Default::default()
        },
    )
    .expect("loads");
    let r = sim::run(&m, PlantKind::Physics, &mut [], RunOptions::default());
    let phys = r.metrics.plant_figures.as_ref().expect("physics figures");
    assert_eq!(phys.name, "physics");
    let Some(Figure::Value(lat)) = phys.get("max_lateral_velocity_after_constraint_mps") else {
        panic!("no lateral velocity figure: {phys:?}");
    };
    assert!(
        lat < 1e-9,
        "lateral velocity {lat} m/s after the constraint"
    );
    assert_eq!(phys.get("physics_steps"), Some(Figure::Count(60_000)));
}

/// With zero wheel forces, the body obeys spec §2: `m(u̇ − d_c ω²) = 0`,
/// `J ω̇ + m d_c u ω = 0` (the ideal model's right-hand side, integrated finely with RK4).
#[test]
fn unforced_robot_moves_as_spec_section_2_predicts() {
    let dt = 1e-4;
    let model = head_on(10.0, dt);
    // one robot moving and turning: u = 0.5 m/s, ω = 1 rad/s
    let mut initial = model.initial().to_vec();
    initial[0].nu = Vector2::new(0.5 + 0.1 * 1.0, 0.5 - 0.1 * 1.0);
    let mut plant = plant_from(&model, &initial, |_| {});
    let steps = (2.0 / dt) as usize;
    let mut unforced = |_: f64,
                        _: &[RobotState],
                        _: &[Vector2<f64>],
                        _: &[Theta],
                        f: &mut [Vector2<f64>],
                        r: &mut [Theta]| {
        f.iter_mut().for_each(|x| *x = Vector2::zeros());
        r.iter_mut().for_each(|x| *x = Theta::zeros());
    };
    for _ in 0..steps {
        plant.step(&mut unforced).expect("a physics step");
    }
    let state = plant.state();
    // the ideal model, same start, zero force
    let mut ideal = LoopState {
        robots: initial.clone(),
        theta_hat: model.theta_hat0().to_vec(),
        law_state: Vec::new(),
    };
    let mut rk = Rk4::new(&ideal);
    let robots = model.robots().to_vec();
    let fine = dt / 10.0;
    for k in 0..steps * 10 {
        rk.step(k as f64 * fine, fine, &mut ideal, |_, x, d| {
            for (i, m) in robots.iter().enumerate() {
                d.robots[i] = state_rate(m, &x.robots[i], Vector2::zeros());
                d.theta_hat[i] = Theta::zeros();
            }
        });
    }
    let RobotModel::Unicycle(p) = model.robots()[0] else {
        unreachable!()
    };
    let (u_p, w_p) = state.robots[0].speed_turn(p.half_track);
    let (u_i, w_i) = ideal.robots[0].speed_turn(p.half_track);
    // the coupling changes ω noticeably over 2 s: make sure the test can see it
    assert!(
        (w_i - 1.0).abs() > 0.1,
        "ω barely changed ({w_i}); the test would not see the coupling"
    );
    assert!(
        (u_p - u_i).abs() < 1e-3 * u_i.abs().max(1e-3),
        "u: physics {u_p} vs model {u_i}"
    );
    assert!(
        (w_p - w_i).abs() < 1e-3 * w_i.abs(),
        "ω: physics {w_p} vs model {w_i}"
    );
    assert!((state.robots[0].position - ideal.robots[0].position).norm() < 1e-3);
}

/// Two robots pushed into each other with 5 N per wheel are stopped by contact; the contact is
/// reported for the right pair at the time kinematics predicts, and the discs never overlap by
/// more than Rapier's allowed penetration (×2).
#[test]
fn head_on_robots_are_stopped_by_contact() {
    let dt = 1e-3;
    let gap = 1.0;
    let model = head_on(gap, dt);
    let RobotModel::Unicycle(p) = model.robots()[0] else {
        unreachable!()
    };
    let mut plant = plant_from(&model, model.initial(), |_| {});
    let force = 5.0;
    let mut max_overlap: f64 = 0.0;
    let steps = (4.0 / dt) as usize;
    let mut push = |_: f64,
                    _: &[RobotState],
                    _: &[Vector2<f64>],
                    _: &[Theta],
                    f: &mut [Vector2<f64>],
                    r: &mut [Theta]| {
        f.iter_mut().for_each(|x| *x = Vector2::new(force, force));
        r.iter_mut().for_each(|x| *x = Theta::zeros());
    };
    for _ in 0..steps {
        plant.step(&mut push).expect("a physics step");
        let state = plant.state();
        // disc centres are d_c ahead of P
        let c: Vec<Vector2<f64>> = state
            .robots
            .iter()
            .map(|s| s.position + p.com_offset * Vector2::new(s.heading.cos(), s.heading.sin()))
            .collect();
        max_overlap = max_overlap.max(2.0 * 0.125 - (c[0] - c[1]).norm());
    }
    // predicted touch: each accelerates at 2F/m; the disc centres start gap − 2 d_c apart
    let a = 2.0 * force / p.mass;
    let closing = gap - 2.0 * p.com_offset - 2.0 * 0.125;
    let t_touch = (closing / a).sqrt(); // 2 · ½ a t² = closing
    let report = plant.report();
    assert!(!report.contacts.is_empty(), "no contact reported");
    let c = &report.contacts[0];
    assert_eq!((c.a, c.b), (Part::Robot(0), Part::Robot(1)));
    assert!(
        (c.start_secs - t_touch).abs() < 5.0 * dt,
        "contact at {} s, predicted {t_touch} s",
        c.start_secs
    );
    assert!(
        max_overlap < 2.0 * ALLOWED_PENETRATION,
        "discs overlapped by {max_overlap} m"
    );
    assert!(c.max_penetration_m < 2.0 * ALLOWED_PENETRATION, "{c:?}");
    // stopped: pushing against each other, neither moves any more
    for s in &plant.state().robots {
        let (u, _) = s.speed_turn(p.half_track);
        assert!(u.abs() < 1e-2, "still moving at {u} m/s");
    }
}

/// On the paper scenario the discs come close but never touch; the reported clearance agrees
/// with an independent computation from the trajectory (disc centres at P + d_c h).
#[test]
fn paper_scenario_clearance_and_contacts() {
    let m =
        scenario::load(&crate::scenario("paper_circle.toml"), Overrides::default()).expect("loads");
    let mut mem = flotilla::recording::MemoryObserver::default();
    let r = sim::run(
        &m,
        PlantKind::Physics,
        &mut [&mut mem],
        RunOptions::default(),
    );
    let RobotModel::Unicycle(p) = m.robots()[0] else {
        unreachable!()
    };
    let mut clearance = f64::INFINITY;
    let mut centre = f64::INFINITY;
    for rs in &mem.robots {
        for i in 0..rs.len() {
            for j in i + 1..rs.len() {
                let ci = rs[i].position
                    + p.com_offset * Vector2::new(rs[i].heading.cos(), rs[i].heading.sin());
                let cj = rs[j].position
                    + p.com_offset * Vector2::new(rs[j].heading.cos(), rs[j].heading.sin());
                clearance = clearance.min((ci - cj).norm() - 0.25);
                centre = centre.min((rs[i].position - rs[j].position).norm());
            }
        }
    }
    assert!(
        (r.metrics.min_clearance - clearance).abs() < 1e-12,
        "{} vs {clearance}",
        r.metrics.min_clearance
    );
    assert!((r.metrics.min_center_distance - centre).abs() < 1e-12);
    assert!(r.metrics.every_step.min_clearance <= r.metrics.min_clearance);
    assert_eq!(r.metrics.contact_count, Some(0), "{:?}", r.metrics.contacts);
    assert!(
        clearance > 0.0 && clearance < 0.01,
        "clearance {clearance} m: the paper's discs pass within a centimetre"
    );
}

/// Two formations cross head-on on the physics plant. With the paper's soft potential, whose
/// repulsion is bounded, the discs touch; with the Definition-1 barrier they stay apart. Both
/// outcomes are measured from the contacts Rapier reports, not assumed.
#[test]
fn crossing_formations_soft_potential_touches_barrier_does_not() {
    let run = |name: &str| {
        let m = scenario::load(&crate::scenario(name), Overrides::default()).expect("loads");
        sim::run(&m, PlantKind::Physics, &mut [], RunOptions::default()).metrics
    };
    let soft = run("crossing_soft.toml");
    let contacts = soft.contacts.as_ref().expect("contact list");
    assert!(
        soft.contact_count.unwrap_or(0) >= 1,
        "the soft potential should let discs touch"
    );
    // the touching pair is one robot of each formation (0–2 and 3–5), near the crossing time
    let first = &contacts[0];
    let (Part::Robot(a), Part::Robot(b)) = (first.a, first.b) else {
        panic!("a contact between robots, not {first:?}");
    };
    assert!(a < 3 && b >= 3, "{first:?}");
    let t = first.start_secs;
    assert!(
        (60.0..100.0).contains(&t),
        "contact at {t} s; the virtual leaders meet at 75 s"
    );
    assert!(
        soft.every_step.min_clearance <= 0.0,
        "{}",
        soft.every_step.min_clearance
    );

    let barrier = run("crossing_barrier.toml");
    assert_eq!(barrier.contact_count, Some(0), "{:?}", barrier.contacts);
    assert!(
        barrier.every_step.min_clearance > 0.05,
        "clearance {}",
        barrier.every_step.min_clearance
    );
}

/// `physics.concurrent_control` delays every command by exactly one control period: a robot
/// braked by `F_R = F_L = −c u` (sensed `u`) follows `u_{k+1} = u_k − a u_{k−1}` instead of the
/// sequential `u_{k+1} = u_k − a u_k`, `a = 2 c dt / m` (Rapier's velocity update is
/// `v += dt F / m`, and straight motion with equal wheel forces has no torque). Both to
/// rounding. The two recurrences part by 1.25e-3 m/s at the second period already, so a
/// command applied a period early or late fails the check.
#[test]
fn concurrent_control_applies_each_command_one_period_later() {
    let dt = 1e-3;
    for concurrent in [false, true] {
        let model = head_on(10.0, dt);
        let mut initial = model.initial().to_vec();
        initial[0].nu = Vector2::new(0.5, 0.5);
        initial[1].nu = Vector2::zeros();
        let RobotModel::Unicycle(p) = model.robots()[0] else {
            panic!("unicycles")
        };
        let c = 25.0 * p.mass; // a = 2 c dt / m = 0.05
        let a = 2.0 * c * dt / p.mass;
        let mut plant = plant_from(&model, &initial, |cfg| cfg.concurrent_control = concurrent);
        let (mut u_prev, mut u) = (0.5, 0.5);
        let mut brake = |_: f64,
                         sensed: &[RobotState],
                         _: &[Vector2<f64>],
                         _: &[Theta],
                         f: &mut [Vector2<f64>],
                         r: &mut [Theta]| {
            for (fi, s) in f.iter_mut().zip(sensed) {
                let brake = -c * 0.5 * (s.nu.x + s.nu.y);
                *fi = Vector2::new(brake, brake);
            }
            r.iter_mut().for_each(|x| *x = Theta::zeros());
        };
        for k in 0..200 {
            plant.step(&mut brake).expect("a physics step");
            let state = plant.state();
            // the command applied in period k was computed from the sample of period k − 1
            // (concurrent; the first period uses its own), or of period k (sequential)
            let used = if concurrent && k > 0 { u_prev } else { u };
            let next = u - a * used;
            (u_prev, u) = (u, next);
            let got = 0.5 * (state.robots[0].nu.x + state.robots[0].nu.y);
            assert!(
                (got - u).abs() <= 1e-12,
                "concurrent = {concurrent}, period {k}: u = {got}, recurrence {u}"
            );
        }
    }
}

/// Observers see the force that acted on the physics plant, not the law's unsaturated command:
/// with `traction_limit_n = 1` the paper scenario's laws ask for more than 1 N at the start,
/// while every applied wheel force stays within ±1 N.
#[test]
fn observers_see_the_saturated_force_that_acted() {
    struct Forces {
        commanded: f64,
        applied: f64,
        samples: usize,
    }
    impl flotilla::sim::Observer for Forces {
        fn observe(
            &mut self,
            s: &flotilla::sim::Snapshot<'_>,
        ) -> Result<(), flotilla::sim::ObserverError> {
            if s.plant.applied_forces.is_some() {
                for i in 0..s.robots.len() {
                    self.commanded = self.commanded.max(s.commands[i].force.amax());
                    self.applied = self.applied.max(s.applied_force(i).amax());
                }
                self.samples += 1;
            }
            Ok(())
        }
    }
    let text = std::fs::read_to_string(crate::scenario("paper_circle.toml")).expect("asset");
    let text = format!("{text}\n[physics]\ntraction_limit_n = 1.0\n");
    let m = scenario::parse(
        &text,
        std::path::Path::new("limited.toml"),
        Overrides {
            duration_secs: Some(5.0),
            ..Default::default()
        },
    )
    .expect("scenario");
    let mut obs = Forces {
        commanded: 0.0,
        applied: 0.0,
        samples: 0,
    };
    let r = sim::run(
        &m,
        PlantKind::Physics,
        &mut [&mut obs],
        RunOptions::default(),
    );
    assert!(r.error.is_none(), "{:?}", r.error);
    assert!(obs.samples > 0);
    assert!(
        obs.commanded > 1.0,
        "the laws ask for {} N at most",
        obs.commanded
    );
    assert!(obs.applied <= 1.0, "an applied force of {} N", obs.applied);
}
