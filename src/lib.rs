#![doc = include_str!("../README.md")]
#![warn(missing_docs)]
#![warn(unnameable_types)]

pub mod adaptation;
pub mod app;
mod bench;
pub mod control;
mod control_pass;
pub mod geometry;
pub mod graph;
pub mod lyapunov;
pub mod metrics;
mod palette;
mod parallel;
pub mod plant;
pub mod plots;
pub mod potential;
pub mod recording;
pub mod reference;
pub mod safety;
pub mod scenario;
pub mod shape;
pub mod sim;
pub mod study;
#[cfg(feature = "rerun")]
pub mod viewer;
pub mod world;

pub use scenario::{Model, Overrides, ScenarioError, load};
pub use sim::{PlantKind, RunResult, run};

/// Not part of the API: what the crate's own binary, benchmarks and tests reach below it
/// (`flotilla bench`, the bare Rapier world of the benchmarks, the uniform grid, RK4 alone, the
/// study's folder lock and manifests). Hidden from the docs, and free to change in any release.
#[doc(hidden)]
pub mod internals {
    pub use crate::bench::{BenchOptions, BenchRow, BenchTable, run_bench};
    pub use crate::geometry::grid::{CellGrid, for_each_close_pair};
    pub use crate::plant::ideal::Rk4;
    pub use crate::plant::physics::BareWorld;
    pub use crate::study::lock::FolderLock as StudyLock;
    pub use crate::study::manifest::{AxisMeta, Manifest};
    pub use crate::study::plots::axis_labels;
    pub use crate::study::summary::{Group, METRICS as STUDY_METRICS, RunRow, RunsTable};

    /// Where a file is written before it is renamed into place (`recording`'s convention).
    pub fn partial_path(path: &std::path::Path) -> std::path::PathBuf {
        crate::recording::partial_path(path)
    }

    /// The values of a study's axis `i`, as the study file wrote them.
    pub fn axis_values(plan: &crate::study::Plan, i: usize) -> &[toml::Value] {
        &plan.axes[i].values
    }
}
