//! The paper's simulation (Section 5): three unicycles, two virtual leaders on a circle.
//! Runs it on the physics plant, logs it to `out/paper_figures/paper_circle.rrd` (open with
//! `rerun out/paper_figures/paper_circle.rrd`), writes Figures 1–3 and the parameter estimates
//! as PNG, and checks the paper's claims on the result.
//!
//! `cargo run --release --example paper_figures` (set FLOTILLA_EXAMPLE_SHORT=1 for a 60 s run).

use std::path::Path;

use flotilla::recording::MemoryObserver;
use flotilla::sim::{Observer, PlantKind, RunOptions};
use flotilla::{Overrides, scenario};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let short = std::env::var_os("FLOTILLA_EXAMPLE_SHORT").is_some();
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scenarios/paper_circle.toml");
    let model = scenario::load(
        &path,
        Overrides {
            duration_secs: short.then_some(60.0),
            ..Default::default()
        },
    )?;
    let out = Path::new("out/paper_figures");
    std::fs::create_dir_all(out)?;

    // Observers watch the run; they never change it.
    let mut memory = MemoryObserver::default();
    #[cfg(feature = "rerun")]
    let viewer = flotilla::viewer::Viewer::new(
        flotilla::viewer::Sink::Save(out.join("paper_circle.rrd")),
        &flotilla::viewer::Layout::run(&model),
    )?;
    #[cfg(feature = "rerun")]
    let mut rerun_obs = viewer.observer(&model, "", false);
    let mut observers: Vec<&mut dyn Observer> = vec![&mut memory];
    #[cfg(feature = "rerun")]
    observers.push(&mut rerun_obs);

    let result = flotilla::run(
        &model,
        PlantKind::Physics,
        &mut observers,
        RunOptions::default(),
    );
    drop(observers);
    #[cfg(feature = "rerun")]
    viewer.finish()?;
    let figures = flotilla::plots::write_run_plots(&model, &memory, out)?;
    println!("wrote {} figures into {}", figures.len(), out.display());

    // The paper's claims: leaders track, the two leaders' edge (fixed by (8)) holds, estimates
    // stay bounded, and the real discs never touch.
    let m = &result.metrics;
    println!("tracking error at the end: {:?} m", m.tracking_error_final);
    println!(
        "min clearance between the discs: {:.4} m, contacts: {}",
        m.min_clearance,
        m.contact_count
            .map_or("not counted".to_string(), |c| c.to_string())
    );
    assert!(result.error.is_none(), "{:?}", result.error);
    let tol = if short { 0.05 } else { 0.01 }; // 60 s is still inside the transient
    assert!(
        m.tracking_error_final.iter().all(|&e| e < tol),
        "leaders do not track"
    );
    assert!(m.every_step.theta_norm_max <= model.adaptation().bound);
    assert_eq!(m.contact_count, Some(0));
    Ok(())
}
