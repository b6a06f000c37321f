//! A swarm from a `[formation]`: 91 point masses in a hexagonal lattice of 0.5 m, eight of them
//! leading, on a slow circle, on the physics plant (Rapier bodies, real contacts). The lattice,
//! its nearest-neighbour graph and the leaders' offsets are generated from the section; robots
//! that are close but not neighbours repel each other (`[avoidance] robot_cutoff_m`).
//!
//! `cargo run --release --example swarm` (FLOTILLA_EXAMPLE_SHORT=1: 30 s instead of 120 s).

use std::path::Path;
use std::time::Instant;

use flotilla::sim::{PlantKind, RunOptions};
use flotilla::{Overrides, scenario};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let short = std::env::var_os("FLOTILLA_EXAMPLE_SHORT").is_some();
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scenarios/swarm_hex.toml");
    let model = scenario::load(
        &path,
        Overrides {
            duration_secs: short.then_some(30.0),
            ..Default::default()
        },
    )?;
    println!(
        "{}: {} robots, {} edges, {} leaders, {} s",
        model.name(),
        model.len(),
        model.graph().edges().len(),
        model.leader_robots().len(),
        model.duration()
    );

    // run on the physics plant, keeping every output sample for the figures
    let mut mem = flotilla::recording::MemoryObserver::default();
    let started = Instant::now();
    let r = flotilla::run(
        &model,
        PlantKind::Physics,
        &mut [&mut mem],
        RunOptions::default(),
    );
    let wall = started.elapsed().as_secs_f64();
    let m = &r.metrics;
    println!(
        "formation error (max over edges, last quarter) {:.2} mm; orientation error {:.4} rad",
        1e3 * m.formation_error_max_abs_last_quarter,
        m.orientation_error_final.unwrap_or(f64::NAN)
    );
    println!(
        "min clearance {:.3} m (every step {:.3} m); contacts {}; wall time {wall:.2} s ({:.0}× real time)",
        m.min_clearance,
        m.every_step.min_clearance,
        m.contact_count
            .map_or("not counted".to_string(), |c| c.to_string()),
        model.duration() / wall
    );

    let out = Path::new("out/swarm");
    let figs = flotilla::plots::write_run_plots(&model, &mem, out)?;
    println!("wrote {} figures into {}", figs.len(), out.display());

    // the lattice holds its shape (the robots start up to 5 cm off it, and the drag of the
    // followers strains it by about 2 mm) and no two robots ever touch
    assert!(r.error.is_none(), "{:?}", r.error);
    assert_eq!(m.contact_count, Some(0), "{:?}", m.contacts);
    assert!(m.every_step.min_clearance > 0.0);
    assert!(
        m.formation_error_max_abs_last_quarter < 0.01,
        "formation error {} m",
        m.formation_error_max_abs_last_quarter
    );
    assert!(m.orientation_error_final.is_some_and(|e| e < 0.05));
    Ok(())
}
