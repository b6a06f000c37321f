//! A run you step yourself (`sim::Simulation`): the paper's scenario on Rapier, advanced a
//! second at a time, with every robot's view read between the steps (what its law sees: the
//! distances to its neighbours, the pull of its virtual leader), and its state (`θ̂`, the
//! estimate of the unknown mass matrix). At the end the stepped run is the one `sim::run`
//! gives, to the bit.
//!
//! `cargo run --release --example stepped` (FLOTILLA_EXAMPLE_SHORT=1: 20 s instead of 120 s).

use std::path::Path;

use flotilla::sim::{self, PlantKind, RunOptions, Simulation};
use flotilla::{Overrides, scenario};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let short = std::env::var_os("FLOTILLA_EXAMPLE_SHORT").is_some();
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scenarios/paper_circle.toml");
    let model = scenario::load(
        &path,
        Overrides {
            duration_secs: Some(if short { 20.0 } else { 120.0 }),
            ..Default::default()
        },
    )?;
    let spacing = 0.3; // the scenario's graph.spacing_m
    let mut sim = Simulation::new(&model, PlantKind::Physics);
    println!("   t     worst |d_ij - d|   worst leader offset   robot 0's m̂11 (true 22.02 kg)");
    while !sim.is_done() {
        sim.advance_to(sim.time() + 10.0)?;
        // what the laws see now: each robot's neighbours and its leader, if it has one
        let (mut spacing_error, mut leader_offset) = (0.0f64, 0.0f64);
        sim.views(|_, view| {
            for nb in view.neighbours() {
                spacing_error = spacing_error.max((nb.relative_position.norm() - spacing).abs());
            }
            if let Some(r) = view.leader {
                leader_offset = leader_offset.max((view.own.position - r.position).norm());
            }
        });
        let theta = sim.state().theta_hat[0];
        println!(
            "{:5.0} s   {spacing_error:10.4} m   {leader_offset:15.4} m   {:14.6} kg",
            sim.time(),
            theta.x
        );
    }
    let stepped = sim.finish();
    let whole = sim::run(&model, PlantKind::Physics, &mut [], RunOptions::default());
    assert!(stepped.error.is_none(), "{:?}", stepped.error);
    assert_eq!(stepped.robots, whole.robots, "the same run, to the bit");
    assert_eq!(stepped.theta_hat, whole.theta_hat);
    // the paper's claims on the way: the formation keeps its spacing and the leaders track
    let m = &stepped.metrics;
    println!(
        "tracking error at the end {:.2e} / {:.2e} m, formation error (last quarter) {:.3} m",
        m.tracking_error_final[0],
        m.tracking_error_final[1],
        m.formation_error_max_abs_last_quarter
    );
    assert!(m.theta_norm_max <= model.adaptation().bound * (1.0 + 1e-12));
    assert!(m.min_center_distance > 0.2);
    Ok(())
}
