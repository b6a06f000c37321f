//! `study.json`: what a study folder holds (the study, its shard, its axes), so that a resume,
//! a merge and the figures can check and describe a folder without the study file.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::{PlotSection, Study, StudyError};
use crate::sim::PlantKind;

/// The part of a study a folder holds: runs `k` with `k mod count = index`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// `K`, from 0.
    pub index: u64,
    /// `N` ≥ 1.
    pub count: u64,
}

impl Default for Shard {
    fn default() -> Self {
        Self { index: 0, count: 1 }
    }
}

impl std::str::FromStr for Shard {
    type Err = String;
    /// `K/N` with `0 ≤ K < N`.
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || {
            format!(
                "`{s}` is not a shard: write K/N with 0 ≤ K < N, e.g. 0/4 (K counts from 0, as Slurm array indices do)"
            )
        };
        let (k, n) = s.split_once('/').ok_or_else(bad)?;
        let k: u64 = k.trim().parse().map_err(|_| bad())?;
        let n: u64 = n.trim().parse().map_err(|_| bad())?;
        if n == 0 {
            return Err(format!("`{s}`: the number of shards must be ≥ 1"));
        }
        if k >= n {
            return Err(format!(
                "`{s}`: shard {k} of {n} does not exist (shards count from 0 to {})",
                n - 1
            ));
        }
        Ok(Self { index: k, count: n })
    }
}

impl Shard {
    /// Does run `k` belong to this shard?
    pub fn holds(&self, k: u64) -> bool {
        k % self.count == self.index
    }
}

/// Axis description kept in the manifest (for plots after a merge).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AxisMeta {
    /// Column name.
    pub name: String,
    /// Field path.
    pub path: String,
    /// Numbers without labels.
    pub numeric: bool,
    /// A log range.
    pub log: bool,
    /// Unit of the values, where known (`s`, `m`, `× base value` for a factor).
    #[serde(default)]
    pub unit: Option<String>,
    /// The values as `runs.csv` writes them, in the axis's order (empty in folders of a
    /// flotilla that did not record them): a merge checks every row's against them.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub labels: Vec<String>,
}

fn one() -> u64 {
    1
}

fn yes() -> bool {
    true
}

/// `study.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// Layout version.
    pub format: u32,
    /// The flotilla that made the folder ([`super::VERSION`]); absent in folders of flotilla
    /// before it was recorded.
    #[serde(default)]
    pub flotilla_version: Option<String>,
    /// Study name.
    pub study: String,
    /// Study file as given.
    pub study_file: String,
    /// SHA-256 of the study file.
    pub study_sha256: String,
    /// SHA-256 of the base scenario.
    pub scenario_sha256: String,
    /// Runs in the whole study.
    pub total_runs: u64,
    /// This folder's part.
    pub shard: Shard,
    /// The axes.
    pub axes: Vec<AxisMeta>,
    /// The plants.
    pub plants: Vec<String>,
    /// Samples per grid point.
    #[serde(default = "one")]
    pub samples: u64,
    /// Paired samples (sample `s` draws the same numbers at every grid point).
    #[serde(default = "yes")]
    pub paired: bool,
    /// The study's seed, from which every run's is made (`run_seed` of the study engine; absent in
    /// folders of a flotilla that did not record it): a merge checks every row's against it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// Figures.
    pub plot: PlotSection,
}

impl Manifest {
    /// Of `study` for `shard`.
    pub fn of(study: &Study, shard: Shard) -> Self {
        Self {
            format: 1,
            flotilla_version: Some(super::VERSION.to_string()),
            study: study.name.clone(),
            study_file: study.path.display().to_string(),
            study_sha256: study.study_hash.clone(),
            scenario_sha256: study.scenario_hash.clone(),
            total_runs: study.plan.total(),
            shard,
            axes: study
                .plan
                .axes
                .iter()
                .map(|a| AxisMeta {
                    name: a.name.clone(),
                    path: a.path.text.clone(),
                    numeric: a.numeric,
                    log: a.log,
                    unit: match a.apply {
                        super::Apply::Factor => Some("× base value".to_string()),
                        _ if a.numeric => unit_of_path(&a.path.text).map(str::to_string),
                        _ => None,
                    },
                    labels: a.labels.clone(),
                })
                .collect(),
            plants: study
                .plants
                .iter()
                .map(|&p| PlantKind::from(p).name().to_string())
                .collect(),
            samples: study.plan.samples,
            paired: study.plan.paired,
            seed: Some(study.plan.seed),
            plot: study.plot.clone(),
        }
    }

    /// Refuses a folder made by another flotilla version (`what` says who asks: `--resume`,
    /// `merge`).
    pub fn check_version(&self, dir: &Path, what: &str) -> Result<(), StudyError> {
        match self.flotilla_version.as_deref() {
            Some(v) if v == super::VERSION => Ok(()),
            v => {
                let there = v.unwrap_or("of a version that records none");
                Err(StudyError::Refused(format!(
                    "{what} {}: the folder was made by flotilla {there}, this is flotilla {}; runs of two versions may differ, so they are not mixed (finish or merge it with the flotilla that made it, or start a new folder)",
                    dir.display(),
                    super::VERSION
                )))
            }
        }
    }

    /// Reads `dir/study.json`.
    pub fn read(dir: &Path) -> Result<Self, StudyError> {
        let p = dir.join("study.json");
        let text = super::read_limited(&p, super::MAX_PART_FILE_BYTES).map_err(|e| {
            let why = match e {
                StudyError::Read { reason, .. } => reason,
                other => other.to_string(),
            };
            StudyError::Refused(format!(
                "{}: not a study folder (no readable study.json: {why})",
                dir.display()
            ))
        })?;
        serde_json::from_str(&text)
            .map_err(|e| StudyError::Refused(format!("{}: {e}", p.display())))
    }
}

/// The unit of a scenario field from its name's suffix (`dt_secs` → s), `None` if it has none
/// that is known.
pub fn unit_of_path(path: &str) -> Option<&'static str> {
    let key = path.rsplit('.').next().unwrap_or(path);
    let key = key.split('[').next().unwrap_or(key);
    [
        ("_secs", "s"),
        ("_s", "s"),
        ("_m", "m"),
        ("_kg", "kg"),
        ("_rad", "rad"),
        ("_mps", "m/s"),
        ("_hz", "Hz"),
    ]
    .iter()
    .find(|(suffix, _)| key.ends_with(suffix))
    .map(|(_, u)| *u)
}
