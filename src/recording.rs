//! Output files: `trajectory.csv` and `metrics.json` (spec §7), written whole or not at all.
//!
//! Each file is streamed to `NAME.partial` beside its final place and renamed when complete, so a
//! reader never sees half a file, and memory stays flat however long the run. A run that stops on
//! a non-finite state still renames what it wrote (every row up to the stop) and says so in
//! `metrics.json`.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::adaptation::Theta;
use crate::plant::RobotState;
use crate::scenario::{Model, RobotKind};
use crate::sim::LawSample;

/// Which rows a trajectory file keeps.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RecordFilter {
    /// Keep every k-th output sample (1 or 0: all).
    pub every: usize,
    /// Keep only these robots (`None`: all).
    pub robots: Option<Vec<usize>>,
}

/// Streams `trajectory.csv`.
pub struct TrajectoryWriter {
    out: BufWriter<File>,
    partial: PathBuf,
    target: PathBuf,
    kind: RobotKind,
    half_track: Vec<f64>,
    filter: RecordFilter,
    samples_seen: usize,
    line: String,
    /// The laws' state columns after the estimates' (see [`crate::sim::LawLayout::columns`]).
    law_columns: Vec<String>,
}

/// `path` with `.partial` appended.
pub fn partial_path(path: &Path) -> PathBuf {
    let mut s = path.as_os_str().to_owned();
    s.push(".partial");
    PathBuf::from(s)
}

/// Writes `bytes` to `path` through a `.partial` file and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let tmp = partial_path(path);
    {
        let mut f = File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
    }
    std::fs::rename(&tmp, path)
}

impl TrajectoryWriter {
    /// Starts `path` (as `path.partial`) and writes the header.
    pub fn create(path: &Path, model: &Model, filter: RecordFilter) -> std::io::Result<Self> {
        Self::create_with_law_state(path, model, filter, Vec::new())
    }

    /// [`Self::create`] with the laws' state as more columns, named `law_columns`, after the
    /// estimates (a robot whose law has no such state leaves its cell empty).
    pub fn create_with_law_state(
        path: &Path,
        model: &Model,
        filter: RecordFilter,
        law_columns: Vec<String>,
    ) -> std::io::Result<Self> {
        let partial = partial_path(path);
        let mut out = BufWriter::with_capacity(1 << 16, File::create(&partial)?);
        match model.kind {
            RobotKind::Unicycle => write!(out, "t,robot,x,y,psi,u,omega,theta_0,theta_1,theta_2")?,
            RobotKind::PointMass => write!(out, "t,robot,x,y,vx,vy,theta_0")?,
        }
        for c in &law_columns {
            write!(out, ",{c}")?;
        }
        writeln!(out)?;
        let half_track = model
            .robots
            .iter()
            .map(|r| match r {
                crate::plant::RobotModel::Unicycle(p) => p.half_track,
                crate::plant::RobotModel::PointMass { .. } => 0.0,
            })
            .collect();
        Ok(Self {
            out,
            partial,
            target: path.to_path_buf(),
            kind: model.kind,
            half_track,
            filter,
            samples_seen: 0,
            line: String::with_capacity(256),
            law_columns,
        })
    }

    /// Writes one output sample (all kept robots at time `t`).
    pub fn write(
        &mut self,
        t: f64,
        robots: &[RobotState],
        theta_hat: &[Theta],
    ) -> std::io::Result<()> {
        self.write_with_law_state(t, robots, theta_hat, &LawSample::default())
    }

    /// [`Self::write`] with the laws' state in its columns.
    pub fn write_with_law_state(
        &mut self,
        t: f64,
        robots: &[RobotState],
        theta_hat: &[Theta],
        law: &LawSample<'_>,
    ) -> std::io::Result<()> {
        use std::fmt::Write as _;
        let k = self.samples_seen;
        self.samples_seen += 1;
        if self.filter.every > 1 && !k.is_multiple_of(self.filter.every) {
            return Ok(());
        }
        let write_row = |i: usize, this: &mut Self| -> std::io::Result<()> {
            let r = &robots[i];
            let th = &theta_hat[i];
            this.line.clear();
            // `{}` on f64 is the shortest text that reads back to the same bits
            let _ = match this.kind {
                RobotKind::Unicycle => {
                    let b = this.half_track[i];
                    let (u, w) = r.speed_turn(b);
                    writeln!(
                        this.line,
                        "{t},{i},{},{},{},{u},{w},{},{},{}",
                        r.position.x, r.position.y, r.heading, th.x, th.y, th.z
                    )
                }
                RobotKind::PointMass => writeln!(
                    this.line,
                    "{t},{i},{},{},{},{},{}",
                    r.position.x, r.position.y, r.nu.x, r.nu.y, th.x
                ),
            };
            if !this.law_columns.is_empty() {
                this.line.pop();
                let mine = law.of(i);
                for c in &this.law_columns {
                    this.line.push(',');
                    if let Some((_, v)) = mine.iter().find(|(n, _)| n == c) {
                        let _ = write!(this.line, "{v}");
                    }
                }
                this.line.push('\n');
            }
            this.out.write_all(this.line.as_bytes())
        };
        match self.filter.robots.clone() {
            Some(list) => {
                for i in list {
                    write_row(i, self)?;
                }
            }
            None => {
                for i in 0..robots.len() {
                    write_row(i, self)?;
                }
            }
        }
        Ok(())
    }

    /// Flushes and renames into place.
    pub fn finish(mut self) -> std::io::Result<PathBuf> {
        self.out.flush()?;
        self.out.get_ref().sync_all()?;
        std::fs::rename(&self.partial, &self.target)?;
        Ok(self.target)
    }
}

/// Writes any serializable value as pretty JSON, atomically.
pub fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> std::io::Result<()> {
    let mut bytes = serde_json::to_vec_pretty(value).map_err(std::io::Error::other)?;
    bytes.push(b'\n');
    write_atomic(path, &bytes)
}
