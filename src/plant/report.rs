//! What a plant tells beyond the loop state: at output times, the extension data observers may
//! draw ([`PlantExtras`]); at the end, the figures it adds to the metrics ([`PlantReport`]).
//! Any plant fills what applies to it and leaves the rest empty, so the metrics, the files and
//! the viewer treat the crate's plants and a user's alike.

use std::collections::BTreeMap;

use nalgebra::Vector2;
use serde::Serialize;

/// What a collider belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Part {
    /// Robot index.
    Robot(usize),
    /// Obstacle index.
    Obstacle(usize),
}

/// One contact episode: two shapes that touch (penetration ≥ 0) from `start` on.
///
/// The fields are in alphabetical order, the order `metrics.json` has always listed them in.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ContactRecord {
    /// First part.
    pub a: Part,
    /// Second part.
    pub b: Part,
    /// Deepest penetration during the episode, m.
    pub max_penetration_m: f64,
    /// Time the episode started, s.
    pub start_secs: f64,
}

/// A contact point, for the viewer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactPoint {
    /// World position, m.
    pub position: Vector2<f64>,
    /// Penetration depth (≥ 0), m.
    pub depth: f64,
}

/// What a plant shows observers beside the state at an output time. Everything is optional:
/// [`PlantExtras::default`] is a plant with nothing to add.
#[derive(Debug, Clone, Copy, Default)]
#[non_exhaustive]
pub struct PlantExtras<'a> {
    /// The force on each robot that moved it to this state, when it is not the law's command
    /// at the state (saturated, held over a control period, delayed, or none at all), N.
    pub applied_forces: Option<&'a [Vector2<f64>]>,
    /// Contact points touching now (`None`: a plant that does not resolve contact).
    pub contact_points: Option<&'a [ContactPoint]>,
}

impl<'a> PlantExtras<'a> {
    /// Extras with the forces that acted over the last step.
    pub fn with_applied_forces(mut self, forces: &'a [Vector2<f64>]) -> Self {
        self.applied_forces = Some(forces);
        self
    }

    /// Extras with the contact points touching now.
    pub fn with_contact_points(mut self, points: &'a [ContactPoint]) -> Self {
        self.contact_points = Some(points);
        self
    }
}

/// A number in a plant's own block of `metrics.json` ([`PlantFigures`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(untagged)]
pub enum Figure {
    /// A count (steps, events).
    Count(u64),
    /// A measured value, in the unit its key names.
    Value(f64),
    /// A setting that is on or off.
    Flag(bool),
}

/// A plant's own figures: `metrics.json` holds them as one block named after the plant
/// (`"physics": {...}`), keys in alphabetical order.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PlantFigures {
    /// The block's key in `metrics.json`.
    pub name: String,
    /// Its entries.
    pub figures: BTreeMap<String, Figure>,
}

impl PlantFigures {
    /// An empty block named `name`.
    pub fn new(name: impl Into<String>) -> Self {
        Self {
            name: name.into(),
            figures: BTreeMap::new(),
        }
    }

    /// The block with `key` set to `value`.
    pub fn with(mut self, key: &str, value: Figure) -> Self {
        self.figures.insert(key.to_string(), value);
        self
    }

    /// The entry `key`, if any.
    pub fn get(&self, key: &str) -> Option<Figure> {
        self.figures.get(key).copied()
    }
}

impl Serialize for PlantFigures {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let mut map = s.serialize_map(Some(1))?;
        map.serialize_entry(&self.name, &self.figures)?;
        map.end()
    }
}

/// What an error-controlled integration did (`metrics.json` → `integrator`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct IntegratorReport {
    /// `dopri5` or `dop853`.
    pub method: String,
    /// Relative tolerance.
    pub rtol: f64,
    /// Absolute tolerance.
    pub atol: f64,
    /// Accepted steps.
    pub accepted_steps: u64,
    /// Rejected steps.
    pub rejected_steps: u64,
    /// Evaluations of the closed loop's right-hand side by the integrator (the output samples'
    /// own evaluation of the laws, one per sample, not counted).
    pub evaluations: u64,
    /// Smallest accepted step, s (the last, cut to land on the end, not counted; `null` when
    /// no other step was taken).
    pub min_step_secs: f64,
    /// Largest accepted step, s.
    pub max_step_secs: f64,
}

/// What a plant reports at the end of a run, for the metrics. Everything is optional:
/// [`PlantReport::default`] is a plant with nothing to add (its nominal step is its step).
#[derive(Debug, Clone, PartialEq, Default)]
#[non_exhaustive]
pub struct PlantReport {
    /// The mean step actually taken, when it is not the nominal one (an error-controlled
    /// integration): `metrics.json`'s `dt_secs`, s.
    pub mean_step: Option<f64>,
    /// An error-controlled integration's counters.
    pub integrator: Option<IntegratorReport>,
    /// Contact episodes (a plant that resolves contact; `None`: one that does not).
    pub contacts: Option<Vec<ContactRecord>>,
    /// The smallest signed clearance of any pair it saw between output times, m (folded into
    /// `every_step.min_clearance`).
    pub min_clearance: Option<f64>,
    /// The plant's own block of figures.
    pub figures: Option<PlantFigures>,
}
