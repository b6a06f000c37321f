//! What a run hands back: every output sample in flat arrays ([`Recorder`]), the metrics and
//! how it ended ([`Finished`]), and the dict `flotilla.Result` is made from ([`result_dict`]).

use flotilla::scenario::Model;
use flotilla::scenario::file::RobotKind;
use flotilla::sim::{self, Observer, ObserverError, PlantKind, Snapshot};
use numpy::{PyArray1, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

pub(crate) fn kind_name(k: RobotKind) -> &'static str {
    match k {
        RobotKind::Unicycle => "unicycle",
        RobotKind::PointMass => "point_mass",
    }
}

pub(crate) fn parameters(k: RobotKind) -> usize {
    match k {
        RobotKind::Unicycle => 3,
        RobotKind::PointMass => 1,
    }
}

/// Every output sample in flat, row-major arrays: `(T,)`, `(T, N, 3)`, `(T, N, 2)`,
/// `(T, N, P)`, `(T, N, 2)`.
#[derive(Default, Clone)]
pub(crate) struct Recorder {
    kind: Option<RobotKind>,
    half_track: Vec<f64>,
    t: Vec<f64>,
    poses: Vec<f64>,
    velocities: Vec<f64>,
    estimates: Vec<f64>,
    forces: Vec<f64>,
}

impl Recorder {
    pub(crate) fn new(model: &Model) -> Self {
        Self {
            kind: Some(model.kind()),
            half_track: model
                .robots()
                .iter()
                .map(|r| match r {
                    flotilla::plant::RobotModel::Unicycle(p) => p.half_track,
                    flotilla::plant::RobotModel::PointMass { .. } => 0.0,
                })
                .collect(),
            ..Self::default()
        }
    }
}

impl Observer for Recorder {
    fn observe(&mut self, s: &Snapshot<'_>) -> Result<(), ObserverError> {
        self.t.push(s.t);
        for (i, r) in s.robots.iter().enumerate() {
            self.poses
                .extend_from_slice(&[r.position.x, r.position.y, r.heading]);
            let th = &s.theta_hat[i];
            // the columns of trajectory.csv: (u, ω) and θ̂ = (m11, m12, c), or (v_x, v_y) and m̂
            match self.kind {
                Some(RobotKind::Unicycle) => {
                    let (u, w) = r.speed_turn(self.half_track[i]);
                    self.velocities.extend_from_slice(&[u, w]);
                    self.estimates.extend_from_slice(&[th.x, th.y, th.z]);
                }
                _ => {
                    self.velocities.extend_from_slice(&[r.nu.x, r.nu.y]);
                    self.estimates.push(th.x);
                }
            }
            let f = s.applied_force(i);
            self.forces.extend_from_slice(&[f.x, f.y]);
        }
        Ok(())
    }
}

/// What a run hands back to Python (numpy arrays are made once the GIL is held again).
#[derive(Clone)]
pub(crate) struct Finished {
    rec: Recorder,
    metrics_json: String,
    status: String,
    error: Option<String>,
    viewer_error: Option<String>,
}

impl Finished {
    pub(crate) fn of(
        rec: Recorder,
        result: sim::RunResult,
        viewer_error: Option<String>,
    ) -> Result<Self, String> {
        let metrics_json =
            serde_json::to_string_pretty(&result.metrics).map_err(|e| e.to_string())?;
        Ok(Self {
            rec,
            metrics_json,
            status: result.metrics.status.to_string(),
            error: result.error.map(|e| e.to_string()),
            viewer_error,
        })
    }
}

/// A finished run as the dict `flotilla.Result` is made from.
pub(crate) fn result_dict<'py>(
    py: Python<'py>,
    model: &Model,
    kind: PlantKind,
    f: Finished,
    law_calls: Option<u64>,
) -> PyResult<Bound<'py, PyDict>> {
    let n = model.len();
    let p = parameters(model.kind());
    let samples = f.rec.t.len();
    let out = PyDict::new(py);
    out.set_item("t", PyArray1::from_vec(py, f.rec.t))?;
    out.set_item(
        "poses",
        PyArray1::from_vec(py, f.rec.poses).reshape([samples, n, 3])?,
    )?;
    out.set_item(
        "velocities",
        PyArray1::from_vec(py, f.rec.velocities).reshape([samples, n, 2])?,
    )?;
    out.set_item(
        "estimates",
        PyArray1::from_vec(py, f.rec.estimates).reshape([samples, n, p])?,
    )?;
    out.set_item(
        "forces",
        PyArray1::from_vec(py, f.rec.forces).reshape([samples, n, 2])?,
    )?;
    out.set_item("metrics_json", f.metrics_json)?;
    out.set_item("status", f.status)?;
    out.set_item("error", f.error)?;
    out.set_item("viewer_error", f.viewer_error)?;
    out.set_item("plant", kind.name())?;
    out.set_item("kind", kind_name(model.kind()))?;
    out.set_item("law_calls", law_calls)?;
    Ok(out)
}
