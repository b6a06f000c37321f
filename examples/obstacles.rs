//! A square of point masses through a wall gap and around a post, on the physics plant: the
//! obstacle potential uses parry's closest points; contact and clearance come from real shapes.
//!
//! `cargo run --release --example obstacles` (FLOTILLA_EXAMPLE_SHORT=1 runs it whole: it is short).

use std::path::Path;

use flotilla::sim::{PlantKind, RunOptions};
use flotilla::{Overrides, scenario};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scenarios/obstacle_course.toml");
    let model = scenario::load(&path, Overrides::default())?;
    let mut mem = flotilla::recording::MemoryObserver::default();
    let r = flotilla::run(
        &model,
        PlantKind::Physics,
        &mut [&mut mem],
        RunOptions::default(),
    );
    let m = &r.metrics;
    println!(
        "{} obstacles; closest approach to an obstacle {:.3} m; between robots {:.3} m; contacts {}",
        model.obstacles().len(),
        m.min_obstacle_clearance.unwrap_or(f64::NAN),
        m.min_clearance,
        m.contact_count
            .map_or("not counted".to_string(), |c| c.to_string())
    );
    let out = Path::new("out/obstacles");
    let figs = flotilla::plots::write_run_plots(&model, &mem, out)?;
    println!("wrote {} figures into {}", figs.len(), out.display());
    // the formation gets past the walls and the post without touching anything, then re-forms
    assert!(r.error.is_none());
    assert_eq!(m.contact_count, Some(0), "{:?}", m.contacts);
    assert!(m.min_obstacle_clearance.is_some_and(|c| c > 0.0));
    let end = mem.robots.last().ok_or("no samples")?;
    assert!(
        end.iter().all(|s| s.position.x > 4.0),
        "the square should be past the post"
    );
    assert!(
        m.formation_error_final.iter().all(|&e| e < 0.05),
        "{:?}",
        m.formation_error_final
    );
    Ok(())
}
