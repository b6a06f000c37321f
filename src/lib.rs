#![doc = include_str!("../README.md")]
#![warn(missing_docs)]

pub mod adaptation;
pub mod app;
pub mod bench;
pub mod control;
pub mod control_pass;
pub mod geometry;
pub mod graph;
pub mod lyapunov;
pub mod metrics;
pub mod palette;
pub mod parallel;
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
