//! Scale: 10,000 dynamic unicycles of the paper's model on the physics plant at a 10 ms physics
//! step, controller every step, every-step metrics on, and the real-time factor it reaches;
//! then the same with `physics.concurrent_control` (the controllers compute the next period's
//! commands while Rapier steps).
//!
//! The formation is `flotilla bench`'s lattice (a 100 × 100 square lattice at 0.5 m,
//! 4-neighbour graph, two leaders on the paper's circle), run for 10 s of simulated time.
//!
//! `cargo run --release --example scale [N]` (FLOTILLA_EXAMPLE_SHORT=1: 1,000 robots, 2 s).

use std::time::Instant;

use flotilla::Overrides;
use flotilla::sim::{PlantKind, RunOptions};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // as the CLI does: this thread works in rayon's pool, which evaluates the laws in parallel
    // from 1,000 robots up
    rayon::ThreadPoolBuilder::new()
        .use_current_thread()
        .build_global()?;
    let short = std::env::var_os("FLOTILLA_EXAMPLE_SHORT").is_some();
    let n = match std::env::args().nth(1) {
        Some(a) => a.parse().map_err(|e| format!("robot count `{a}`: {e}"))?,
        None if short => 1_000,
        None => 10_000,
    };
    let model = flotilla::scenario::lattice(n)?.with_overrides(&Overrides {
        physics_dt_secs: Some(0.01),
        duration_secs: Some(if short { 2.0 } else { 10.0 }),
        output_every_secs: Some(1.0),
        ..Default::default()
    })?;
    println!(
        "{n} unicycles, {} edges, physics step {} ms, {} s simulated, laws on {} thread(s)",
        model.graph().edges().len(),
        model.physics().dt * 1e3,
        model.duration(),
        rayon::current_num_threads()
    );
    for concurrent in [false, true] {
        let model = model.with_overrides(&Overrides {
            concurrent_control: Some(concurrent),
            ..Default::default()
        })?;
        let started = Instant::now();
        let r = flotilla::run(&model, PlantKind::Physics, &mut [], RunOptions::default());
        let wall = started.elapsed().as_secs_f64();
        if let Some(e) = r.error {
            return Err(format!("the run stopped: {e}").into());
        }
        let steps = (model.duration() / model.physics().dt).round();
        println!(
            "{}: wall time {wall:.2} s, {:.2}× real time, {:.0} ns per robot-step (setup and metrics included)",
            if concurrent {
                "concurrent control (commands one period late)"
            } else {
                "sequential control"
            },
            model.duration() / wall,
            wall / (steps * n as f64) * 1e9
        );
        let clearance = r.metrics.min_clearance;
        println!(
            "  closest approach of two robots: {clearance:.3} m clearance; contacts: {}",
            r.metrics.contact_count.unwrap_or(0)
        );
        // the lattice starts 0.5 m apart, discs of 0.125 m: nobody may touch
        if clearance <= 0.0 {
            return Err(format!("robots touched (clearance {clearance} m)").into());
        }
    }
    Ok(())
}
