//! Accuracy against cost of the ideal plant's integrators: the README's table.
//!
//! For `paper_circle` and `holonomic_square`, DOP853 and Dormand–Prince 5(4) at rtol = atol
//! from 1e-4 to 1e-10, and fixed-step RK4 from 0.1 s down to 1 ms (steps that divide the 1-s
//! output interval): the largest position
//! deviation over robots and output samples from a DOP853 run at rtol 1e-12, the evaluations
//! of the closed loop, accepted and rejected steps, and the wall time (best of 3 runs).
//!
//! `cargo run --release --example accuracy` (`FLOTILLA_EXAMPLE_SHORT=1`: 60-s runs, one
//! tolerance per pair). Ends by checking that each pair's deviation falls as its tolerance does
//! and stays of its order.

use std::time::Instant;

use flotilla::plant::Pair;
use flotilla::recording::MemoryObserver;
use flotilla::scenario::file::IntegratorName;
use flotilla::scenario::{self, Model, Overrides};
use flotilla::sim::{self, PlantKind, RunOptions};

/// Largest `|p_a − p_b|` over robots and output samples.
fn deviation(a: &MemoryObserver, b: &MemoryObserver) -> f64 {
    let (per, _) = flotilla::app::deviation(a, b);
    per.iter()
        .map(|r| r.max_position_deviation_m)
        .fold(0.0, f64::max)
}

/// Runs `m` three times: the samples, the metrics and the best wall time, s.
fn run(m: &Model) -> (MemoryObserver, flotilla::metrics::Metrics, f64) {
    let mut best = f64::INFINITY;
    let mut last = None;
    for _ in 0..3 {
        let mut rec = MemoryObserver::default();
        let t0 = Instant::now();
        let r = sim::run(m, PlantKind::Ideal, &mut [&mut rec], RunOptions::default());
        best = best.min(t0.elapsed().as_secs_f64());
        assert!(r.error.is_none(), "{:?}", r.error);
        last = Some((rec, r.metrics));
    }
    let (rec, metrics) = last.expect("three runs");
    (rec, metrics, best)
}

/// `m` integrated by `integrator` at `rtol = atol` (error-controlled pairs) or with step `dt`
/// (RK4; for a pair, `duration / dt` is its step budget).
fn with(m: &Model, integrator: IntegratorName, rtol: Option<f64>, dt: f64) -> Model {
    m.with_overrides(&Overrides {
        integrator: Some(integrator),
        rtol,
        atol: rtol,
        dt_secs: Some(dt),
        ..Default::default()
    })
    .expect("a valid integrator")
}

fn name_of(pair: Pair) -> IntegratorName {
    match pair {
        Pair::Dopri5 => IntegratorName::Dopri5,
        Pair::Dop853 => IntegratorName::Dop853,
    }
}

fn main() {
    let short = std::env::var_os("FLOTILLA_EXAMPLE_SHORT").is_some();
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scenarios");
    let tols: &[f64] = if short {
        &[1e-6]
    } else {
        &[1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10]
    };
    let steps: &[f64] = if short {
        &[0.01]
    } else {
        // whole divisors of the 1-s output interval, finer around the 1e-6 m and 1e-8 m steps
        &[
            0.1,
            1.0 / 12.0,
            1.0 / 14.0,
            1.0 / 16.0,
            0.05,
            1.0 / 40.0,
            1.0 / 44.0,
            1.0 / 48.0,
            0.02,
            0.01,
            0.005,
            0.002,
            0.001,
        ]
    };
    for name in ["paper_circle", "holonomic_square"] {
        let ov = Overrides {
            duration_secs: short.then_some(60.0),
            ..Default::default()
        };
        let base = scenario::load(&root.join(format!("{name}.toml")), ov).expect("asset");
        let embedded = |pair, rtol: f64| with(&base, name_of(pair), Some(rtol), base.dt());
        let (reference, _, _) = run(&embedded(Pair::Dop853, 1e-12));
        println!(
            "\n{name} ({} s): deviation from DOP853 at rtol 1e-12",
            base.duration()
        );
        println!(
            "| integrator | rtol / step | max deviation [m] | evaluations | accepted | rejected | wall time [ms] |"
        );
        println!("|---|---|---|---|---|---|---|");
        for pair in [Pair::Dop853, Pair::Dopri5] {
            let mut prev = f64::INFINITY;
            for &rtol in tols {
                let (rec, met, wall) = run(&embedded(pair, rtol));
                let dev = deviation(&rec, &reference);
                let i = met
                    .integrator
                    .expect("an embedded run reports its counters");
                println!(
                    "| {pair} | {rtol:e} | {dev:.2e} | {} | {} | {} | {:.2} |",
                    i.evaluations,
                    i.accepted_steps,
                    i.rejected_steps,
                    wall * 1e3
                );
                assert!(
                    dev < prev,
                    "{pair} at rtol {rtol:e}: {dev:e} after {prev:e}"
                );
                // the deviation is of the tolerance's order (measured 0.03-11× rtol)
                assert!(dev < 100.0 * rtol, "{pair} at rtol {rtol:e}: {dev:e}");
                prev = dev;
            }
        }
        for &dt in steps {
            let (rec, _, wall) = run(&with(&base, IntegratorName::Rk4, None, dt));
            let dev = deviation(&rec, &reference);
            let n = (base.duration() / dt).round() as u64;
            println!(
                "| rk4 | {dt:.4} s | {dev:.2e} | {} | {n} | 0 | {:.2} |",
                4 * n,
                wall * 1e3
            );
        }
    }
}
