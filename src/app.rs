//! Jobs built from the pieces: run a scenario into a folder, compare the two plants. The
//! command-line tool and the examples both call these.

use std::path::{Path, PathBuf};

use crate::recording::{RecordFilter, TrajectoryWriter, write_json};
use crate::scenario::Model;
use crate::sim::{self, Observer, ObserverError, PlantKind, RunOptions, RunResult, Snapshot};

/// Observer that streams `trajectory.csv`.
pub struct CsvObserver {
    writer: Option<TrajectoryWriter>,
}

impl CsvObserver {
    /// Starts `dir/trajectory.csv` (as a `.partial` file until [`Self::finish`]).
    pub fn create(dir: &Path, model: &Model, filter: RecordFilter) -> std::io::Result<Self> {
        Ok(Self {
            writer: Some(TrajectoryWriter::create(
                &dir.join("trajectory.csv"),
                model,
                filter,
            )?),
        })
    }

    /// Renames the file into place.
    pub fn finish(mut self) -> std::io::Result<Option<PathBuf>> {
        self.writer.take().map(|w| w.finish()).transpose()
    }
}

impl Observer for CsvObserver {
    fn observe(&mut self, s: &Snapshot<'_>) -> Result<(), ObserverError> {
        if let Some(w) = &mut self.writer {
            w.write(s.t, s.robots, s.theta_hat)?;
        }
        Ok(())
    }
}

/// Observer that keeps every sample in memory (tests, plots, comparisons).
#[derive(Debug, Clone, Default)]
pub struct MemoryObserver {
    /// Output times, s.
    pub t: Vec<f64>,
    /// Robot states per sample.
    pub robots: Vec<Vec<crate::plant::RobotState>>,
    /// Estimates per sample.
    pub theta_hat: Vec<Vec<crate::adaptation::Theta>>,
    /// Virtual leaders per sample.
    pub leaders: Vec<Vec<crate::reference::LeaderState>>,
    /// Commands per sample.
    pub commands: Vec<Vec<crate::control::Command>>,
}

impl Observer for MemoryObserver {
    fn observe(&mut self, s: &Snapshot<'_>) -> Result<(), ObserverError> {
        self.t.push(s.t);
        self.robots.push(s.robots.to_vec());
        self.theta_hat.push(s.theta_hat.to_vec());
        self.leaders.push(s.leaders.to_vec());
        self.commands.push(s.commands.to_vec());
        Ok(())
    }
}

/// Where a run's files went, and its result.
#[derive(Debug)]
pub struct RunFiles {
    /// The run.
    pub result: RunResult,
    /// `trajectory.csv`.
    pub trajectory: PathBuf,
    /// `metrics.json`.
    pub metrics: PathBuf,
}

/// Runs `model` on `plant`, writing `dir/trajectory.csv` and `dir/metrics.json`; `extra`
/// observers (viewer, memory) see the same samples.
pub fn run_to_dir(
    model: &Model,
    plant: PlantKind,
    dir: &Path,
    filter: RecordFilter,
    extra: &mut [&mut dyn Observer],
    opts: RunOptions,
) -> std::io::Result<RunFiles> {
    std::fs::create_dir_all(dir)?;
    let mut csv = CsvObserver::create(dir, model, filter)?;
    let result = {
        let mut obs: Vec<&mut dyn Observer> = Vec::with_capacity(extra.len() + 1);
        obs.push(&mut csv);
        for o in extra.iter_mut() {
            obs.push(&mut **o);
        }
        sim::run(model, plant, &mut obs, opts)
    };
    // a stopped run keeps every row it wrote
    let trajectory = csv.finish()?.unwrap_or_else(|| dir.join("trajectory.csv"));
    let metrics = dir.join("metrics.json");
    write_json(&metrics, &result.metrics)?;
    Ok(RunFiles {
        result,
        trajectory,
        metrics,
    })
}
