//! Benchmarks: the paper scenario on the ideal plant, one physics-plant step (controller,
//! constraint and contacts included) for 3, 100, 1000 and 10,000 robots, and a bare Rapier world
//! with the same bodies and no controller, so the overhead is a ratio measured in one run; 1
//! against 2 threads; one evaluation of all the laws on one thread (`laws`).
//!
//! `cargo bench --bench plants`; quick look: `cargo bench --bench plants -- --quick`.
//!
//! Criterion reports each case with its throughput in robot-steps per second (constant across
//! `N` when the cost is linear). After each `N` the bench also prints one line with the ratio
//! flotilla / bare measured with the two interleaved (so machine noise hits both alike):
//!
//! ```text
//! physics_step/1000: flotilla 437 ns, bare 270 ns per robot-step: 1.62× (median of 9 interleaved runs)
//! ```

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use flotilla::Overrides;
use flotilla::internals::BareWorld;
use flotilla::plant::Plant;

use flotilla::plant::PhysicsPlant;
use flotilla::scenario;
use flotilla::sim::{self, Controllers, PlantKind, RunOptions};

fn bench_ideal_paper(c: &mut Criterion) {
    let m = scenario::load(
        std::path::Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/assets/scenarios/paper_circle.toml"
        )),
        Overrides::default(),
    )
    .expect("asset");
    let mut g = c.benchmark_group("ideal_plant");
    g.sample_size(10);
    g.bench_function("paper_circle_600s_dt1ms", |b| {
        b.iter(|| black_box(sim::run(&m, PlantKind::Ideal, &mut [], RunOptions::default()).robots))
    });
    g.finish();
}

/// Mean time of one call of `f` over `reps` calls, s.
fn mean_secs(reps: usize, mut f: impl FnMut()) -> f64 {
    let t0 = std::time::Instant::now();
    for _ in 0..reps {
        f();
    }
    t0.elapsed().as_secs_f64() / reps as f64
}

/// Median over `rounds` interleaved rounds of (time of `a`, time of `b`, ratio a / b), each
/// round about `round_secs` per side.
/// Whether the benchmarks' name filter (the arguments after `--` that are not options)
/// selects `group`: the interleaved measurements below run only for a selected group.
fn selected(group: &str) -> bool {
    let filters: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with('-'))
        .collect();
    filters.is_empty()
        || filters
            .iter()
            .any(|f| group.contains(f.as_str()) || f.contains(group))
}

fn interleaved(
    rounds: usize,
    round_secs: f64,
    mut a: impl FnMut(),
    mut b: impl FnMut(),
) -> (f64, f64, f64) {
    let size = |t: f64| ((round_secs / t.max(1e-9)).ceil() as usize).max(1);
    let (na, nb) = (size(mean_secs(3, &mut a)), size(mean_secs(3, &mut b)));
    let (mut ta, mut tb, mut r) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..rounds {
        let x = mean_secs(na, &mut a);
        let y = mean_secs(nb, &mut b);
        ta.push(x);
        tb.push(y);
        r.push(x / y);
    }
    let med = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    (med(&mut ta), med(&mut tb), med(&mut r))
}

fn bench_physics_step(c: &mut Criterion) {
    // as the CLI does: this thread is one of the pool's workers, so a parallel evaluation of
    // the laws (10,000 robots) does not have to wake it up when the work is done
    let _ = rayon::ThreadPoolBuilder::new()
        .use_current_thread()
        .build_global();
    let mut g = c.benchmark_group("physics_step");
    for n in [3usize, 100, 1000, 10_000] {
        g.throughput(Throughput::Elements(n as u64));
        if n >= 10_000 {
            // a few ms per step: keep the full (non --quick) run short
            g.sample_size(10);
        }
        let m = if n == 3 {
            scenario::load(
                std::path::Path::new(concat!(
                    env!("CARGO_MANIFEST_DIR"),
                    "/assets/scenarios/paper_circle.toml"
                )),
                Overrides::default(),
            )
            .expect("asset")
        } else {
            flotilla::scenario::lattice(n).expect("lattice scenario")
        };
        // flotilla: sense → control → actuate → step → constraint → contacts → adapt
        let mut plant = sim::physics_plant(&m);
        let mut ctrl = Controllers::new(&m);
        let mut step = |plant: &mut PhysicsPlant| plant.step(&mut ctrl).expect("physics step");
        for _ in 0..100 {
            step(&mut plant);
        }
        g.bench_function(BenchmarkId::new("flotilla", n), |b| {
            b.iter(|| step(&mut plant))
        });

        // bare Rapier: the same bodies and colliders, one force and one velocity projection each
        let mut bare = BareWorld::new(sim::robots_of(&m), m.physics().dt);
        for _ in 0..100 {
            bare.step();
        }
        g.bench_function(BenchmarkId::new("bare_rapier", n), |b| {
            b.iter(|| bare.step())
        });

        // the ratio, with the two interleaved
        if !selected("physics_step") {
            continue;
        }
        let rounds = 9;
        let (tf, tb, ratio) = interleaved(rounds, 0.05, || step(&mut plant), || bare.step());
        let ns = |t: f64| t * 1e9 / n as f64;
        println!(
            "physics_step/{n}: flotilla {:.0} ns, bare {:.0} ns per robot-step: {ratio:.2}× (median of {rounds} interleaved runs)",
            ns(tf),
            ns(tb)
        );
    }
    g.finish();
}

/// Issue 5: the laws evaluated on 1 and on 2 threads, for a 10,000-robot lattice on both plants
/// (0.1-s runs, 100 steps, the whole loop). Prints the ratio 1 thread / 2 threads, interleaved.
fn bench_threads(c: &mut Criterion) {
    let n = 10_000;
    let m = flotilla::scenario::lattice(n)
        .expect("lattice scenario")
        .with_overrides(&Overrides {
            duration_secs: Some(0.1),
            output_every_secs: Some(0.1),
            ..Default::default()
        })
        .expect("a 0.1-s run");
    let mut g = c.benchmark_group("threads");
    g.sample_size(10);
    g.throughput(Throughput::Elements(n as u64));
    let pools: Vec<rayon::ThreadPool> = [1, 2]
        .iter()
        .map(|&t| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(t)
                .build()
                .expect("thread pool")
        })
        .collect();
    for plant in [PlantKind::Ideal, PlantKind::Physics] {
        let run = |pool: &rayon::ThreadPool| {
            pool.install(|| black_box(sim::run(&m, plant, &mut [], RunOptions::default()).robots))
        };
        for (pool, t) in pools.iter().zip([1, 2]) {
            g.bench_function(
                BenchmarkId::new(format!("{}_{t}_threads", plant.name()), n),
                |b| b.iter(|| run(pool)),
            );
        }
        let rounds = 5;
        let (t1, t2, ratio) = interleaved(
            rounds,
            0.2,
            || {
                run(&pools[0]);
            },
            || {
                run(&pools[1]);
            },
        );
        println!(
            "threads/{}/{n}: 1 thread {:.2} ms, 2 threads {:.2} ms per run: {ratio:.2}× (median of {rounds} interleaved runs)",
            plant.name(),
            t1 * 1e3,
            t2 * 1e3
        );
    }
    g.finish();
}

/// One evaluation of every robot's law (`Controllers::forces`: edge terms, laws, adaptive law)
/// on one thread, for 1,000 and 10,000 robots of the lattice, slightly off their places and
/// moving; throughput in robot-evaluations per second. The data stay in the caches between
/// calls here, unlike inside a physics run.
fn bench_laws(c: &mut Criterion) {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("thread pool");
    let mut g = c.benchmark_group("laws");
    for n in [1000usize, 10_000] {
        let m = flotilla::scenario::lattice(n).expect("lattice scenario");
        let mut robots = m.initial().to_vec();
        for (k, r) in robots.iter_mut().enumerate() {
            r.nu = nalgebra::Vector2::new(0.01 * (k % 5) as f64, 0.012);
        }
        let facing: Vec<_> = robots
            .iter()
            .map(|r| nalgebra::Vector2::new(r.heading.cos(), r.heading.sin()))
            .collect();
        let mut ctrl = Controllers::new(&m);
        let mut forces = vec![nalgebra::Vector2::zeros(); n];
        let mut rates = vec![flotilla::adaptation::Theta::zeros(); n];
        g.throughput(Throughput::Elements(n as u64));
        g.bench_function(BenchmarkId::new("one_thread", n), |b| {
            pool.install(|| {
                b.iter(|| {
                    ctrl.forces(
                        0.5,
                        &robots,
                        Some(&facing),
                        m.theta_hat0(),
                        &mut forces,
                        &mut rates,
                    );
                    black_box(&forces);
                })
            })
        });
    }
    g.finish();
}

/// The paper scenario loaded from the assets.
fn paper() -> scenario::Model {
    scenario::load(
        std::path::Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/assets/scenarios/paper_circle.toml"
        )),
        Overrides::default(),
    )
    .expect("asset")
}

/// Issue 14, in one group so that the ratios are measured side by side: the 600-s paper
/// scenario with fixed-step RK4 at 1 ms (today's run) against DOP853 at the tolerances that
/// reach 1e-8 m and 1e-6 m from the rtol-1e-12 reference, and RK4 at the largest steps that
/// reach the same (README, "Error-controlled integration"; `cargo run --release --example
/// accuracy` measures the deviations).
fn bench_ode_paper(c: &mut Criterion) {
    use flotilla::scenario::file::IntegratorName;
    let m = paper();
    let with = |integrator: IntegratorName, rtol: Option<f64>, dt: f64| {
        m.with_overrides(&Overrides {
            integrator: Some(integrator),
            rtol,
            atol: rtol,
            dt_secs: Some(dt),
            ..Default::default()
        })
        .expect("a valid integrator")
    };
    // deviations from the rtol-1e-12 reference (README): dopri5 1e-8 → 5.4e-9 m, dop853 1e-9
    // → 1.3e-10 m, RK4 1/48 s → 7.5e-9 m (1/44 s gives 1.06e-8 m); dopri5 1e-6 → 4.3e-7 m,
    // dop853 1e-7 → 1.2e-7 m, RK4 1/16 s → 6.3e-7 m (1/14 s gives 1.09e-6 m)
    let cases = [
        ("rk4_dt_1ms", with(IntegratorName::Rk4, None, 0.001)),
        (
            "1e-8m/dopri5_rtol_1e-8",
            with(IntegratorName::Dopri5, Some(1e-8), 0.001),
        ),
        (
            "1e-8m/dop853_rtol_1e-9",
            with(IntegratorName::Dop853, Some(1e-9), 0.001),
        ),
        (
            "1e-8m/rk4_dt_1_48s",
            with(IntegratorName::Rk4, None, 1.0 / 48.0),
        ),
        (
            "1e-6m/dopri5_rtol_1e-6",
            with(IntegratorName::Dopri5, Some(1e-6), 0.001),
        ),
        (
            "1e-6m/dop853_rtol_1e-7",
            with(IntegratorName::Dop853, Some(1e-7), 0.001),
        ),
        (
            "1e-6m/rk4_dt_1_16s",
            with(IntegratorName::Rk4, None, 1.0 / 16.0),
        ),
    ];
    let mut g = c.benchmark_group("ode_paper");
    g.sample_size(10);
    for (name, m) in &cases {
        g.bench_function(*name, |b| {
            b.iter(|| {
                black_box(sim::run(m, PlantKind::Ideal, &mut [], RunOptions::default()).robots)
            })
        });
    }
    g.finish();
}

/// Issue 14: one evaluation of the paper scenario's closed loop (sense, the three laws, the
/// adaptive law, the robots' model: what every integrator stage costs) against the three laws
/// alone (`RobotController::command` and `AdaptiveLaw::rate` on views prepared once), side by
/// side, at a state 5 s into the run. `whole_loop_state_rate` is the loop as it was before
/// issue 14, with the robots' model rebuilt at every call.
fn bench_evaluation_n3(c: &mut Criterion) {
    use flotilla::control::{LocalField, NeighbourView, OwnView, PairTerm};
    use flotilla::plant::RobotDynamics;
    let m = paper();
    let short = m
        .with_overrides(&Overrides {
            duration_secs: Some(5.0),
            ..Default::default()
        })
        .expect("a 5-s run");
    let r = sim::run(&short, PlantKind::Ideal, &mut [], RunOptions::default());
    let (robots, theta) = (r.robots, r.theta_hat);
    let t = 5.0;
    let n = m.len();
    let mut ctrl = Controllers::new(&m);
    let dynamics: Vec<RobotDynamics> = m.robots().iter().map(RobotDynamics::new).collect();
    let mut forces = vec![nalgebra::Vector2::zeros(); n];
    let mut rates = vec![flotilla::adaptation::Theta::zeros(); n];
    let mut drobots = robots.clone();
    let mut facing = vec![nalgebra::Vector2::x(); n];
    // the time moves at every evaluation, as it does between an integrator's stages (the
    // references are sampled anew each time)
    let mut k = 0u64;
    // as the ideal plant does: each heading's (cos, sin) once, for laws and model
    let mut whole_loop = || {
        k += 1;
        let t = t + 1e-6 * (k % 1000) as f64;
        for (f, r) in facing.iter_mut().zip(&robots) {
            let (s, c) = r.heading.sin_cos();
            *f = nalgebra::Vector2::new(c, s);
        }
        ctrl.forces(t, &robots, Some(&facing), &theta, &mut forces, &mut rates);
        for i in 0..n {
            drobots[i] = dynamics[i].rate_facing(&robots[i], facing[i], forces[i]);
        }
        black_box((&drobots, &rates));
    };
    // the laws' inputs, sensed once
    let mut leaders = Vec::new();
    m.leaders().sample_all(t, &mut leaders);
    let own: Vec<OwnView> = (0..n)
        .map(|i| {
            let r = &robots[i];
            let f = nalgebra::Vector2::new(r.heading.cos(), r.heading.sin());
            OwnView {
                position: r.position,
                heading: r.heading,
                facing: f,
                velocity: r.world_velocity(&m.robots()[i]),
                nu: r.nu,
                turn_rate: r.turn_rate(&m.robots()[i]),
            }
        })
        .collect();
    let nbrs: Vec<Vec<NeighbourView>> = (0..n)
        .map(|i| {
            m.graph()
                .neighbours(i)
                .iter()
                .map(|nb| NeighbourView {
                    term: PairTerm::at(
                        &m.edge_potentials()[nb.edge],
                        robots[i].position - robots[nb.robot].position,
                    ),
                    ..NeighbourView::default()
                })
                .collect()
        })
        .collect();
    let field = LocalField::default();
    let (mut law_forces, mut law_rates) = (
        vec![nalgebra::Vector2::zeros(); n],
        vec![flotilla::adaptation::Theta::zeros(); n],
    );
    let mut laws_alone = || {
        for i in 0..n {
            let leader = m.leader_of()[i].map(|k| &leaders[k]);
            let cmd = m.controllers()[i].command(
                &own[i],
                nbrs[i].iter().copied(),
                leader,
                &field,
                &theta[i],
            );
            law_forces[i] = cmd.force;
            law_rates[i] = m.adaptation().rate(&theta[i], &cmd.regressor, &cmd.s);
        }
        black_box((&law_forces, &law_rates));
    };
    let mut g = c.benchmark_group("evaluation_n3");
    g.bench_function("whole_loop", |b| b.iter(&mut whole_loop));
    // the same with the robots' model rebuilt at every call (`state_rate`, before issue 14)
    let mut ctrl2 = Controllers::new(&m);
    let (mut forces2, mut rates2, mut drobots2) = (
        vec![nalgebra::Vector2::zeros(); n],
        vec![flotilla::adaptation::Theta::zeros(); n],
        robots.clone(),
    );
    let mut k2 = 0u64;
    g.bench_function("whole_loop_state_rate", |b| {
        b.iter(|| {
            k2 += 1;
            let t = t + 1e-6 * (k2 % 1000) as f64;
            ctrl2.forces(t, &robots, None, &theta, &mut forces2, &mut rates2);
            for i in 0..n {
                drobots2[i] = flotilla::plant::state_rate(&m.robots()[i], &robots[i], forces2[i]);
            }
            black_box((&drobots2, &rates2));
        })
    });
    // where the rest goes: the virtual leaders at a new time, and the edges' pair terms
    let mut refs = Vec::new();
    let mut k3 = 0u64;
    g.bench_function("references_alone", |b| {
        b.iter(|| {
            k3 += 1;
            m.leaders()
                .sample_all(t + 1e-6 * (k3 % 1000) as f64, &mut refs);
            black_box(&refs);
        })
    });
    g.bench_function("pair_terms_alone", |b| {
        b.iter(|| {
            for (e, pot) in m.graph().edges().iter().zip(m.edge_potentials()) {
                black_box(PairTerm::at(
                    pot,
                    robots[e.i].position - robots[e.j].position,
                ));
            }
        })
    });
    g.bench_function("laws_alone", |b| b.iter(&mut laws_alone));
    // the target's ratio, the two interleaved round by round so that the machine's noise hits
    // both alike (criterion measures them minutes apart)
    if selected("evaluation_n3") {
        let (tw, tl, ratio) = interleaved(15, 0.02, &mut whole_loop, &mut laws_alone);
        println!(
            "evaluation_n3 interleaved: whole loop {:.1} ns, laws alone {:.1} ns, whole/laws {ratio:.2}x (median of 15 rounds)",
            tw * 1e9,
            tl * 1e9
        );
    }
    g.finish();
}

criterion_group!(
    benches,
    bench_ode_paper,
    bench_evaluation_n3,
    bench_ideal_paper,
    bench_physics_step,
    bench_threads,
    bench_laws
);
criterion_main!(benches);
