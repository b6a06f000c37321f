//! flotilla's integration tests, in one binary (one link on two cores), one module per concern.

mod bytes;
mod claims;
mod concurrency;
mod cross_plant;
mod determinism;
mod doors;
mod dt_sweep;
mod errors;
mod fit_and_finish;
mod fuzz;
mod guarantees;
mod laws;
mod liveness;
mod ode;
mod physics;
mod plants;
mod plots;
mod pose_regulation;
mod safety;
mod scale;
mod scenarios;
mod simulation;
mod study;
mod study_guarantees;
#[cfg(feature = "rerun")]
mod viewer;
#[cfg(feature = "rerun")]
mod viewer_layout;

/// Path of a file under `assets/scenarios/`.
pub fn scenario(name: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("assets/scenarios")
        .join(name)
}
