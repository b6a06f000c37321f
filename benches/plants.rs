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
use flotilla::bench::{BareWorld, lattice_scenario};
use flotilla::plant::ideal::LoopState;
use flotilla::plant::physics::{PhysicsPlant, PhysicsReport};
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
            lattice_scenario(n).expect("lattice scenario")
        };
        // flotilla: sense → control → actuate → step → constraint → contacts → adapt
        let mut plant = PhysicsPlant::new(&m);
        let mut ctrl = Controllers::new(&m);
        let mut state = LoopState {
            robots: m.initial.clone(),
            theta_hat: m.theta_hat0.clone(),
        };
        let mut report = PhysicsReport::new();
        let dt = m.physics.dt;
        let mut k = 0usize;
        let mut step = |plant: &mut PhysicsPlant,
                        state: &mut LoopState,
                        report: &mut PhysicsReport,
                        k: &mut usize| {
            plant.advance(
                *k as f64 * dt,
                state,
                report,
                |t, sensed, facing, th, forces, th_rates| {
                    ctrl.forces(t, sensed, Some(facing), th, forces, th_rates);
                },
            );
            *k += 1;
        };
        for _ in 0..100 {
            step(&mut plant, &mut state, &mut report, &mut k);
        }
        g.bench_function(BenchmarkId::new("flotilla", n), |b| {
            b.iter(|| step(&mut plant, &mut state, &mut report, &mut k))
        });

        // bare Rapier: the same bodies and colliders, one force and one velocity projection each
        let mut bare = BareWorld::new(&m);
        for _ in 0..100 {
            bare.step();
        }
        g.bench_function(BenchmarkId::new("bare_rapier", n), |b| {
            b.iter(|| bare.step())
        });

        // the ratio, with the two interleaved
        let rounds = 9;
        let (tf, tb, ratio) = interleaved(
            rounds,
            0.05,
            || step(&mut plant, &mut state, &mut report, &mut k),
            || bare.step(),
        );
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
    let mut m = lattice_scenario(n).expect("lattice scenario");
    m.duration = 0.1;
    m.output_every = 0.1;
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
        let m = lattice_scenario(n).expect("lattice scenario");
        let mut robots = m.initial.clone();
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
                        &m.theta_hat0,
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

criterion_group!(
    benches,
    bench_ideal_paper,
    bench_physics_step,
    bench_threads,
    bench_laws
);
criterion_main!(benches);
