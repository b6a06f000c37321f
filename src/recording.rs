//! Output files: `trajectory.csv` and `metrics.json` (spec §7), written whole or not at all.
//!
//! Each file is streamed to `NAME.partial` beside its final place and renamed when complete, so a
//! reader never sees half a file, and memory stays flat however long the run. A run that stops on
//! a non-finite state still renames what it wrote (every row up to the stop) and says so in
//! `metrics.json`.
//!
//! A folder has one writer at a time: [`lock_folder`] takes an exclusive OS lock on
//! `DIR/.flotilla.lock` for as long as the writer runs, and a second writer is refused.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::adaptation::Theta;
use crate::plant::RobotState;
use crate::scenario::{Model, RobotKind};
use crate::sim::{LawSample, Observer, ObserverError, Snapshot};

/// Which rows a trajectory file keeps.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RecordFilter {
    /// Keep every k-th output sample (1 or 0: all).
    pub every: usize,
    /// Keep only these robots (`None`: all).
    pub robots: Option<Vec<usize>>,
}

/// Streams `trajectory.csv`.
///
/// Dropped before [`Self::finish`] renamed it (a write failed, the disk is full, the caller
/// gave up), it removes its `.partial` file: an output that could not be written whole leaves
/// nothing behind.
pub struct TrajectoryWriter {
    out: BufWriter<File>,
    /// Set once the file is in its final place.
    renamed: bool,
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
pub(crate) fn partial_path(path: &Path) -> PathBuf {
    let mut s = path.as_os_str().to_owned();
    s.push(".partial");
    PathBuf::from(s)
}

/// Writes `bytes` to `path` through a `.partial` file and a rename; on any failure the
/// `.partial` file is removed (a full disk leaves nothing behind).
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let tmp = partial_path(path);
    let written = File::create(&tmp).and_then(|mut f| {
        f.write_all(bytes)?;
        f.sync_all()?;
        drop(f);
        std::fs::rename(&tmp, path)
    });
    if written.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    written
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
        let out = BufWriter::with_capacity(1 << 16, File::create(&partial)?);
        let half_track = model
            .robots()
            .iter()
            .map(|r| match r {
                crate::plant::RobotModel::Unicycle(p) => p.half_track,
                crate::plant::RobotModel::PointMass { .. } => 0.0,
            })
            .collect();
        // built before the header is written, so that a failed write removes the file
        let mut w = Self {
            out,
            renamed: false,
            partial,
            target: path.to_path_buf(),
            kind: model.kind(),
            half_track,
            filter,
            samples_seen: 0,
            line: String::with_capacity(256),
            law_columns,
        };
        match model.kind() {
            RobotKind::Unicycle => {
                write!(w.out, "t,robot,x,y,psi,u,omega,theta_0,theta_1,theta_2")?
            }
            RobotKind::PointMass => write!(w.out, "t,robot,x,y,vx,vy,theta_0")?,
        }
        for c in &w.law_columns {
            write!(w.out, ",{c}")?;
        }
        writeln!(w.out)?;
        Ok(w)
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

    /// Flushes and renames into place; on failure the `.partial` file is removed.
    pub fn finish(mut self) -> std::io::Result<PathBuf> {
        self.out.flush()?;
        self.out.get_ref().sync_all()?;
        std::fs::rename(&self.partial, &self.target)?;
        self.renamed = true;
        Ok(self.target.clone())
    }
}

impl Drop for TrajectoryWriter {
    fn drop(&mut self) {
        if !self.renamed {
            let _ = std::fs::remove_file(&self.partial);
        }
    }
}

/// Writes any serializable value as pretty JSON, atomically.
pub fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> std::io::Result<()> {
    let mut bytes = serde_json::to_vec_pretty(value).map_err(std::io::Error::other)?;
    bytes.push(b'\n');
    write_atomic(path, &bytes)
}

/// Name of the lock file [`lock_folder`] keeps in an output folder.
pub const LOCK_FILE: &str = ".flotilla.lock";

/// An exclusive hold on an output folder: while it lives, no other [`lock_folder`] on the same
/// folder succeeds, in this process or another. Dropping it (or the process ending, however it
/// ends: the OS releases the lock with the last open handle) lets the next writer in.
///
/// The lock file itself stays in the folder: removing it on release would let a writer that
/// opened the old file and one that created a new one both hold "the" lock.
#[derive(Debug)]
pub struct FolderLock {
    file: File,
    path: PathBuf,
}

impl FolderLock {
    /// Path of the lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for FolderLock {
    fn drop(&mut self) {
        // closing the handle releases the lock as well; this only makes it explicit
        let _ = self.file.unlock();
    }
}

/// Why a folder could not be locked.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LockError {
    /// Another writer holds the folder.
    #[error(
        "{}: another flotilla process{} is writing into this folder (it holds {}); nothing was written. Wait for it to end, or choose another folder",
        dir.display(),
        holder.as_ref().map_or(String::new(), |p| format!(" (pid {p})")),
        lock.display()
    )]
    Busy {
        /// The folder.
        dir: PathBuf,
        /// Its lock file.
        lock: PathBuf,
        /// The pid the holder wrote into the lock file, if it could be read.
        holder: Option<String>,
    },
    /// The lock file could not be opened or locked.
    #[error("{}: cannot lock the folder through {}: {source}", dir.display(), lock.display())]
    Io {
        /// The folder.
        dir: PathBuf,
        /// Its lock file.
        lock: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
}

/// Takes the exclusive lock of output folder `dir` (which must exist) without waiting:
/// [`LockError::Busy`] when another writer holds it. The holder's pid is written into the
/// lock file, for the message of the writer refused.
pub fn lock_folder(dir: &Path) -> Result<FolderLock, LockError> {
    let lock = dir.join(LOCK_FILE);
    let io = |source: std::io::Error| LockError::Io {
        dir: dir.to_path_buf(),
        lock: lock.clone(),
        source,
    };
    let mut file = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(&lock)
        .map_err(io)?;
    match file.try_lock() {
        Ok(()) => {}
        Err(std::fs::TryLockError::WouldBlock) => {
            let holder = std::fs::read_to_string(&lock)
                .ok()
                .map(|s| s.trim().to_string())
                .filter(|s| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit()));
            return Err(LockError::Busy {
                dir: dir.to_path_buf(),
                lock,
                holder,
            });
        }
        Err(std::fs::TryLockError::Error(e)) => return Err(io(e)),
    }
    // informational only: the lock is the OS's, not this text
    let _ = file
        .set_len(0)
        .and_then(|()| writeln!(file, "{}", std::process::id()));
    Ok(FolderLock { file, path: lock })
}

/// Observer that streams `trajectory.csv`.
///
/// ```
/// use flotilla::recording::{CsvObserver, RecordFilter};
/// let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scenarios/paper_circle.toml");
/// let model = flotilla::load(&path, flotilla::Overrides { duration_secs: Some(2.0), ..Default::default() })?;
/// let dir = std::env::temp_dir().join(format!("flotilla-doc-csv-{}", std::process::id()));
/// std::fs::create_dir_all(&dir)?;
/// let mut csv = CsvObserver::create(&dir, &model, RecordFilter::default())?;
/// let r = flotilla::run(&model, flotilla::PlantKind::Physics, &mut [&mut csv], Default::default());
/// assert!(r.error.is_none());
/// // the file takes its name only once complete
/// let file = csv.finish()?.expect("every row written");
/// let text = std::fs::read_to_string(&file)?;
/// // a header, then a row per robot at t = 0 and at every output sample
/// assert_eq!(text.lines().count(), 1 + model.len() * (model.output_count() + 1));
/// std::fs::remove_dir_all(&dir)?;
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub struct CsvObserver {
    writer: Option<TrajectoryWriter>,
    /// The first write that failed: the file is then incomplete and is not renamed.
    error: Option<std::io::Error>,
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
            error: None,
        })
    }

    /// Starts `dir/trajectory.csv` with the laws' state as more columns, named by `layout`
    /// (see [`crate::sim::LawLayout::columns`]).
    pub fn create_for_laws(
        dir: &Path,
        model: &Model,
        filter: RecordFilter,
        layout: &crate::sim::LawLayout,
    ) -> std::io::Result<Self> {
        Ok(Self {
            writer: Some(TrajectoryWriter::create_with_law_state(
                &dir.join("trajectory.csv"),
                model,
                filter,
                layout.columns(),
            )?),
            error: None,
        })
    }

    /// Renames the file into place; if a write failed, removes the `.partial` file instead and
    /// returns that failure (a file that misses rows never takes the final name).
    pub fn finish(mut self) -> std::io::Result<Option<PathBuf>> {
        if let Some(e) = self.error.take() {
            drop(self.writer.take());
            return Err(e);
        }
        self.writer.take().map(|w| w.finish()).transpose()
    }
}

impl Observer for CsvObserver {
    fn observe(&mut self, s: &Snapshot<'_>) -> Result<(), ObserverError> {
        if let Some(w) = &mut self.writer
            && let Err(e) = w.write_with_law_state(s.t, s.robots, s.theta_hat, &s.law)
        {
            let message = e.to_string();
            self.error = Some(e);
            return Err(format!("writing trajectory.csv: {message}").into());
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
