//! Section 3 on point masses: the same square with and without neighbour velocities (3.1 and
//! 3.2), side by side, and the adaptive law against a frozen estimate on a figure eight.
//!
//! `cargo run --release --example holonomic` (FLOTILLA_EXAMPLE_SHORT=1: shorter runs).

use std::path::Path;

use flotilla::sim::{PlantKind, RunOptions};
use flotilla::{Overrides, scenario};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let short = std::env::var_os("FLOTILLA_EXAMPLE_SHORT").is_some();
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scenarios");
    let ov = Overrides {
        duration_secs: short.then_some(120.0),
        ..Default::default()
    };
    for name in ["holonomic_square.toml", "holonomic_square_nv.toml"] {
        let model = scenario::load(&dir.join(name), ov)?;
        let r = flotilla::run(&model, PlantKind::Ideal, &mut [], RunOptions::default());
        let m = &r.metrics;
        println!(
            "{:<22} tracking {:.2e} / {:.2e} m, formation {:.3} m, orientation {:.2e} rad",
            model.name(),
            m.tracking_error_final[0],
            m.tracking_error_final[1],
            m.formation_error_max_abs_last_quarter,
            m.orientation_error_final.unwrap_or(f64::NAN)
        );
        assert!(r.error.is_none());
        assert!(m.tracking_error_final.iter().all(|&e| e < 0.02));
    }
    // adaptation on vs off, with the mass estimate starting at 1 kg for 10 kg robots
    let path = dir.join("adaptive_lemniscate.toml");
    let text = std::fs::read_to_string(&path)?;
    let ov = Overrides {
        duration_secs: short.then_some(90.0),
        ..Default::default()
    };
    let on = scenario::parse(&text, &path, ov)?;
    let off = scenario::parse(
        &text.replace("theta_hat0 = [1.0]", "theta_hat0 = [1.0]\nenabled = false"),
        &path,
        ov,
    )?;
    let mut worst = Vec::new();
    for model in [&on, &off] {
        let r = flotilla::run(model, PlantKind::Ideal, &mut [], RunOptions::default());
        let e = r
            .metrics
            .tracking_error_final
            .iter()
            .copied()
            .fold(0.0, f64::max);
        println!(
            "adaptation {:<5}: worst leader tracking error at the end {e:.3} m, θ̂ = {:?}",
            model.adaptation().enabled,
            r.metrics.theta_hat_final
        );
        worst.push(e);
    }
    assert!(
        worst[0] < worst[1],
        "adaptation should track better than a frozen wrong mass"
    );
    Ok(())
}
