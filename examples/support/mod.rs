//! What the `law_*` examples share: run a law on both plants of a scenario, writing
//! `out/<example>/<plant>/trajectory.csv` (with the law's own state under its names) and
//! `metrics.json`, and, with the `rerun` feature, `out/<example>.rrd` (the physics run in
//! colour, the ideal run as grey ghosts).

use std::path::Path;

use flotilla::control::FormationLaw;
use flotilla::scenario::{self, Model, Overrides};
use flotilla::sim::{PlantKind, RunOptions, RunResult};

/// `assets/scenarios/<name>`, `duration_secs` shortened to `short` with
/// `FLOTILLA_EXAMPLE_SHORT=1`.
pub fn scenario(name: &str, short: f64) -> Result<Model, Box<dyn std::error::Error>> {
    let is_short = std::env::var_os("FLOTILLA_EXAMPLE_SHORT").is_some();
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("assets/scenarios")
        .join(name);
    Ok(scenario::load(
        &path,
        Overrides {
            duration_secs: is_short.then_some(short),
            ..Default::default()
        },
    )?)
}

/// Runs `laws` on both plants of `model` (see the module doc) and prints a line per plant.
pub fn run_both<L: FormationLaw>(
    example: &str,
    model: &Model,
    laws: &[L],
) -> Result<Vec<(PlantKind, RunResult)>, Box<dyn std::error::Error>> {
    #[cfg(feature = "rerun")]
    let viewer = {
        std::fs::create_dir_all("out")?;
        flotilla::viewer::Viewer::new(
            flotilla::viewer::Sink::Save(format!("out/{example}.rrd").into()),
            &flotilla::viewer::Layout::run(model)
                .with_law_state(flotilla::sim::Controllers::with_laws(model, laws).layout()),
        )?
    };
    let mut runs = Vec::new();
    for plant in [PlantKind::Ideal, PlantKind::Physics] {
        let dir = Path::new("out").join(example).join(plant.name());
        #[cfg(feature = "rerun")]
        let mut extra: Vec<Box<dyn flotilla::sim::Observer>> = vec![Box::new(viewer.observer(
            model,
            plant.name(),
            plant == PlantKind::Ideal,
        ))];
        #[cfg(not(feature = "rerun"))]
        let mut extra: Vec<Box<dyn flotilla::sim::Observer>> = Vec::new();
        let mut refs: Vec<&mut dyn flotilla::sim::Observer> =
            extra.iter_mut().map(|o| &mut **o as _).collect();
        let files = flotilla::app::run_laws_to_dir(
            model,
            laws,
            plant,
            &dir,
            &mut refs,
            RunOptions::default(),
        )?;
        let r = files.result;
        if let Some(e) = &r.error {
            return Err(format!("{example} on {}: {e}", plant.name()).into());
        }
        let m = &r.metrics;
        println!(
            "{example:<22} {:<8} tracking err {:>9.2e} m   formation err (last quarter) {:>9.2e} m   max |θ̂| {:>7.3}   wrote {}",
            plant.name(),
            m.tracking_error_final.iter().copied().fold(0.0, f64::max),
            m.formation_error_max_abs_last_quarter,
            m.theta_norm_max,
            files.trajectory.display()
        );
        runs.push((plant, r));
    }
    #[cfg(feature = "rerun")]
    {
        viewer.finish()?;
        println!("wrote out/{example}.rrd (open it with `rerun out/{example}.rrd`)");
    }
    Ok(runs)
}
