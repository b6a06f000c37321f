//! The same controller on two plants: the paper's ODE (RK4) and Rapier rigid bodies. Prints the
//! deviation per robot and checks it is far below the robots' size.
//!
//! `cargo run --release --example compare_plants` (FLOTILLA_EXAMPLE_SHORT=1: 60 s).

use std::path::Path;

use flotilla::app::{CompareOptions, compare, write_comparison};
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
    let c = compare(&model, CompareOptions::default())?;
    for r in &c.comparison.robots {
        println!(
            "robot {}: max |Δp| = {:.2e} m, RMS = {:.2e} m, max |Δψ| = {:.2e} rad",
            r.robot,
            r.max_position_deviation_m,
            r.rms_position_deviation_m,
            r.max_heading_deviation_rad
        );
    }
    let (json, csv) = write_comparison(Path::new("out/compare_plants"), &c)?;
    println!("wrote {} and {}", json.display(), csv.display());
    // with nothing touching, the plants agree to well under a millimetre at a 1 ms step
    assert!(c.comparison.max_position_deviation_m < 1e-3);
    Ok(())
}
