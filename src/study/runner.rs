//! Running a study on one machine: its runs (or one shard of them) spread over `jobs` threads,
//! each run on one thread, every run written whole or not at all, and `--resume`.
//!
//! Layout of the output folder:
//!
//! | path | content |
//! |------|---------|
//! | `study.json` | manifest: study name, SHA-256 of the study file and of the base scenario, run count, shard, axes |
//! | `runs/0000007/scenario.toml` | run 7's scenario: `flotilla run` on it makes the same run |
//! | `runs/0000007/<plant>/metrics.json` | its metrics (`trajectory.csv` too with `--keep-trajectories`) |
//! | `runs/0000007/rows.csv` | its rows of `runs.csv` |
//! | `runs/0000007/timing.csv` | its wall-clock times |
//! | `runs.csv`, `summary.csv` | all runs of this folder, in run order; the same bytes whatever the jobs, shards and resumes |
//! | `timing.csv` | wall-clock time of each run and plant (not deterministic, so kept out of the two above) |
//! | `paired.csv` | paired differences (physics − ideal on the same runs; each grid point against the axis's first value on the same samples) with their intervals |
//! | `study.lock` | held (an advisory lock) by the one process writing into the folder |
//!
//! A run is built in `runs/0000007.partial/` and renamed to `runs/0000007/` when every file of
//! it is written, so a killed study loses at most the runs in flight; `--resume` removes the
//! `.partial` folders and runs what is missing.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use super::manifest::{Manifest, Shard};
use super::summary::{self, METRICS, csv_field};
use super::{Study, StudyError};
use crate::metrics::Metrics;
use crate::recording::MemoryObserver;
use crate::recording::{RecordFilter, write_atomic, write_json};
use crate::sim::{self, Observer, PlantKind, RunOptions};

/// How a study reports progress.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ProgressMode {
    /// Nothing.
    #[default]
    Quiet,
    /// A line on stderr every few seconds (not a terminal).
    Lines,
    /// An indicatif bar on stderr.
    Bar,
}

/// Options of [`run_study`].
#[derive(Debug, Clone, Default)]
pub struct StudyOptions {
    /// Runs at once (0: one per core).
    pub jobs: usize,
    /// Which part.
    pub shard: Shard,
    /// Finish the study already in the folder.
    pub resume: bool,
    /// Write the figures into `plots/`.
    pub plots: bool,
    /// Keep each run's `trajectory.csv`.
    pub keep_trajectories: bool,
    /// Progress reports.
    pub progress: ProgressMode,
    /// Raised by another thread (a Ctrl-C handler): no run starts after it, the runs under
    /// way stop after their current step and are discarded, and the study returns
    /// [`StudyError::Interrupted`]. The runs finished before stay in the folder, so
    /// `resume` finishes the study later; the tables are not written.
    pub stop: Option<crate::sim::StopFlag>,
}

/// What a study did.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct StudyReport {
    /// Runs in this folder's part.
    pub runs: u64,
    /// Runs done now (not before a resume).
    pub ran: u64,
    /// Runs with a plant stopped or the scenario invalid.
    pub failed: u64,
    /// Files written at the top of the folder.
    pub files: Vec<PathBuf>,
}

/// Folder of run `k`.
pub fn run_dir(out: &Path, k: u64) -> PathBuf {
    out.join("runs").join(format!("{k:07}"))
}

/// The runs `0..total` of `shard`.
fn shard_runs(total: u64, shard: Shard) -> Vec<u64> {
    (shard.index..total).step_by(shard.count as usize).collect()
}

/// Why a run's scenario is refused: the message, and the same without the place in the
/// run's file (which differs between runs whose documents differ in length).
#[derive(Debug, Clone, PartialEq)]
struct Refusal {
    message: String,
    what: String,
}

/// A run's scenario text and whether it validates (the reason when it does not).
fn prepare(study: &Study, k: u64) -> (String, Result<crate::scenario::Model, Refusal>) {
    let spec = study.plan.spec(k);
    match study.plan.scenario_text(&spec) {
        Err(e) => (
            String::new(),
            Err(Refusal {
                message: e.clone(),
                what: e,
            }),
        ),
        Ok(text) => {
            // a point is refused as a whole when one of the study's plants cannot take its
            // steps (PlantKind::check): its rows are then all `invalid`, with that reason
            let m = crate::scenario::parse(
                &text,
                Path::new("scenario.toml"),
                crate::scenario::Overrides::default(),
            )
            .and_then(|m| {
                (study.plants.iter())
                    .try_for_each(|&p| PlantKind::from(p).check(&m))
                    .map(|()| m)
            })
            .map_err(|e| Refusal {
                message: e.to_string(),
                what: match &e {
                    crate::scenario::ScenarioError::Invalid { field, reason, .. } => {
                        format!("{field}: {reason}")
                    }
                    other => other.to_string(),
                },
            });
            (text, m)
        }
    }
}

/// Cores of this machine.
fn cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// Refuses `--jobs` above [`super::MAX_JOBS_PER_CORE`] per core (each job is a thread; more
/// than the cores only cost time and memory).
pub fn check_jobs(jobs: usize) -> Result<(), StudyError> {
    let most = super::MAX_JOBS_PER_CORE * cores();
    if jobs > most {
        return Err(StudyError::Refused(format!(
            "--jobs {jobs}: this machine has {} cores; at most {most} jobs ({} per core) are accepted, more only cost time",
            cores(),
            super::MAX_JOBS_PER_CORE
        )));
    }
    Ok(())
}

/// Threads for `jobs`.
pub fn jobs_or_cores(jobs: usize) -> usize {
    if jobs > 0 {
        jobs
    } else {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    }
}

/// Checks `out` for a new study or a resume, before anything is written.
/// `locked`: this process holds the folder's lock (the check under the lock).
fn check_out(
    study: &Study,
    out: &Path,
    opts: &StudyOptions,
    locked: bool,
) -> Result<(), StudyError> {
    if out.exists() && !out.is_dir() {
        return Err(StudyError::Refused(format!(
            "--out {}: exists and is not a folder",
            out.display()
        )));
    }
    if !locked && let Some(e) = super::lock::held_elsewhere(out, "--out") {
        return Err(e);
    }
    let manifest = out.join("study.json");
    if manifest.exists() {
        if !opts.resume {
            return Err(StudyError::Refused(format!(
                "--out {}: already holds a study; pass --resume to finish it, or choose another folder",
                out.display()
            )));
        }
        let m = Manifest::read(out)?;
        m.check_version(out, "--resume")?;
        let want = Manifest::of(study, opts.shard);
        if m.study_sha256 != want.study_sha256 || m.scenario_sha256 != want.scenario_sha256 {
            return Err(StudyError::Refused(format!(
                "--resume {}: the folder holds another study (or the study file or its base scenario changed since): study {} / scenario {} there, {} / {} now",
                out.display(),
                &m.study_sha256[..12.min(m.study_sha256.len())],
                &m.scenario_sha256[..12.min(m.scenario_sha256.len())],
                &want.study_sha256[..12],
                &want.scenario_sha256[..12]
            )));
        }
        if m.shard != opts.shard {
            return Err(StudyError::Refused(format!(
                "--resume {}: the folder holds shard {}/{}, not {}/{}",
                out.display(),
                m.shard.index,
                m.shard.count,
                opts.shard.index,
                opts.shard.count
            )));
        }
    } else if out.is_dir() && super::lock::holds_anything(out) {
        return Err(StudyError::Refused(format!(
            "--out {}: the folder is not empty and holds no study; choose an empty or new folder",
            out.display()
        )));
    }
    Ok(())
}

/// Is run `k` complete in `out`?
pub fn is_complete(out: &Path, k: u64) -> bool {
    run_dir(out, k).join("rows.csv").is_file()
}

/// Runs `study` (the part `opts.shard`) into `out`: see the module doc. Bad input is refused
/// before anything is written.
///
/// A study written in code: the paper's scenario for 2 s at two gains `k_f`, on two plants.
///
/// ```
/// use flotilla::study::{self, StudyOptions};
/// let here = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/studies/from_code.toml");
/// let text = r#"
/// name = "gain"
/// scenario = "../scenarios/paper_circle.toml"
/// plants = ["ideal", "physics"]
/// [set]
/// "simulation.duration_secs" = 2.0
/// [[axes]]
/// path = "controller.k_f"
/// values = [1.0, 2.0]
/// "#;
/// let st = study::parse(text, &here, false)?;
/// let out = std::env::temp_dir().join(format!("flotilla-doc-study-{}", std::process::id()));
/// let report = study::run_study(&st, &out, &StudyOptions { jobs: 1, ..Default::default() })?;
/// assert_eq!((report.runs, report.failed), (2, 0));
/// // runs.csv: a header and a row per run and plant
/// let runs = std::fs::read_to_string(out.join("runs.csv")).expect("runs.csv");
/// assert_eq!(runs.lines().count(), 1 + 2 * 2);
/// std::fs::remove_dir_all(&out).expect("clean up");
/// # Ok::<(), flotilla::study::StudyError>(())
/// ```
pub fn run_study(
    study: &Study,
    out: &Path,
    opts: &StudyOptions,
) -> Result<StudyReport, StudyError> {
    check_jobs(opts.jobs)?;
    check_out(study, out, opts, false)?;
    let jobs = jobs_or_cores(opts.jobs);
    let mine = shard_runs(study.plan.total(), opts.shard);
    // the runs' scenarios are validated before anything runs: a refusal common to all runs is
    // the study's, before a file is written (the check ends at the first run that validates)
    if let Some(first) = common_refusal(study, &mine, jobs) {
        return Err(StudyError::Refused(format!(
            "{}: every run's scenario is refused, for the same reason: {first}",
            study.path.display()
        )));
    }
    std::fs::create_dir_all(out).map_err(|e| StudyError::output(out, e))?;
    // one writer per folder: two studies started at once into one new folder both pass the
    // check above; the second to take the lock sees the first's study.json, or its lock
    let _lock = super::lock::FolderLock::acquire(out, "--out")?;
    check_out(study, out, opts, true)?;
    let runs_root = out.join("runs");
    std::fs::create_dir_all(&runs_root).map_err(|e| StudyError::output(&runs_root, e))?;
    let manifest_path = out.join("study.json");
    if !manifest_path.exists() {
        write_json(&manifest_path, &Manifest::of(study, opts.shard))
            .map_err(|e| StudyError::output(&manifest_path, e))?;
    }
    // what a killed study left half done
    if let Ok(rd) = std::fs::read_dir(&runs_root) {
        for e in rd.flatten() {
            if e.file_name().to_string_lossy().ends_with(".partial") {
                let _ = std::fs::remove_dir_all(e.path());
            }
        }
    }
    let todo: Vec<u64> = mine
        .iter()
        .copied()
        .filter(|&k| !is_complete(out, k))
        .collect();
    let (tx, rx) = mpsc::channel::<Result<bool, StudyError>>();
    let next = AtomicUsize::new(0);
    let total_todo = todo.len() as u64;
    let mut failed_now = 0;
    let mut first_error = None;
    std::thread::scope(|s| {
        for _ in 0..jobs.min(todo.len()).max(1) {
            let tx = tx.clone();
            let (todo, next) = (&todo, &next);
            s.spawn(move || {
                loop {
                    if stopped(opts) {
                        let _ = tx.send(Err(StudyError::Interrupted));
                        break;
                    }
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(&k) = todo.get(i) else { break };
                    let r = run_one(study, out, k, opts.keep_trajectories, opts.stop.as_ref());
                    let stop = r.is_err();
                    if tx.send(r).is_err() || stop {
                        // an output failure stops this worker; the others finish their runs
                        next.store(todo.len(), Ordering::Relaxed);
                        break;
                    }
                }
            });
        }
        drop(tx);
        let mut shown = Progress::start(opts.progress, &study.name, total_todo);
        for r in rx {
            match r {
                Ok(failed) => {
                    failed_now += u64::from(failed);
                    shown.tick(failed_now);
                }
                Err(e) => {
                    first_error.get_or_insert(e);
                }
            }
        }
        shown.finish(failed_now);
    });
    if let Some(e) = first_error {
        return Err(e);
    }
    if stopped(opts) {
        return Err(StudyError::Interrupted);
    }
    let (files, table) = write_tables_from(
        &Manifest::of(study, opts.shard),
        mine.iter().map(|&k| (k, out.to_path_buf())),
        out,
        opts.plots,
    )?;
    let failed = failed_runs(&table);
    let invalid = invalid_runs(&table);
    if !mine.is_empty() && invalid == mine.len() as u64 {
        let mut reasons: Vec<&str> = table.rows.iter().map(|r| r.reason.as_str()).collect();
        reasons.sort_unstable();
        reasons.dedup();
        return Err(StudyError::AllInvalid(format!(
            "{}: every one of the {} runs is invalid, for {} different reasons (the first: {}); see {}",
            study.path.display(),
            mine.len(),
            reasons.len(),
            table.rows.first().map_or("", |r| r.reason.as_str()),
            out.join("runs.csv").display()
        )));
    }
    Ok(StudyReport {
        runs: mine.len() as u64,
        ran: total_todo,
        failed,
        files,
    })
}

/// Whether [`StudyOptions::stop`] is raised.
fn stopped(opts: &StudyOptions) -> bool {
    opts.stop
        .as_ref()
        .is_some_and(|s| s.load(Ordering::Relaxed))
}

/// Runs whose rows are all `invalid`.
pub fn invalid_runs(t: &summary::RunsTable) -> u64 {
    let mut runs: Vec<(u64, bool)> = Vec::new();
    for r in &t.rows {
        match runs.last_mut() {
            Some(last) if last.0 == r.run => last.1 &= r.status == "invalid",
            _ => runs.push((r.run, r.status == "invalid")),
        }
    }
    runs.iter().filter(|r| r.1).count() as u64
}

/// Is every run of `runs` refused for the same reason? That reason. Stops at the first run
/// that validates (or the second reason), over `jobs` threads.
fn common_refusal(study: &Study, runs: &[u64], jobs: usize) -> Option<String> {
    #[derive(Default)]
    struct State {
        first: Option<(usize, String)>,
        differ: bool,
    }
    if runs.is_empty() {
        return None;
    }
    let next = AtomicUsize::new(0);
    let state = std::sync::Mutex::new(State::default());
    let done = std::sync::atomic::AtomicBool::new(false);
    std::thread::scope(|s| {
        for _ in 0..jobs.min(runs.len()).max(1) {
            s.spawn(|| {
                while !done.load(Ordering::Relaxed) {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(&k) = runs.get(i) else { break };
                    let why = prepare(study, k).1.err().map(|r| r.what);
                    let Ok(mut st) = state.lock() else { break };
                    match why {
                        None => {
                            st.differ = true;
                            done.store(true, Ordering::Relaxed);
                        }
                        Some(w) => match &st.first {
                            Some((_, f)) if *f != w => {
                                st.differ = true;
                                done.store(true, Ordering::Relaxed);
                            }
                            Some((j, _)) if *j <= i => {}
                            _ => st.first = Some((i, w)),
                        },
                    }
                }
            });
        }
    });
    let st = state.into_inner().ok()?;
    if st.differ {
        None
    } else {
        st.first.map(|f| f.1)
    }
}

/// Runs with a row whose status is not `ok`.
pub fn failed_runs(t: &summary::RunsTable) -> u64 {
    let mut bad: Vec<u64> = t
        .rows
        .iter()
        .filter(|r| r.status != "ok")
        .map(|r| r.run)
        .collect();
    bad.dedup();
    bad.len() as u64
}

/// The tables of a study as `(file name, text)`, and `runs.csv` read back.
pub(crate) type Tables = (Vec<(&'static str, String)>, summary::RunsTable);

/// Reads run `k`'s `rows.csv` in `from` and checks it: at most
/// [`super::MAX_PART_FILE_BYTES`], one row per plant of `meta` in order, each of run `k` with
/// the columns of `runs.csv`, a known status and numbers where numbers belong.
pub(crate) fn read_run_rows(meta: &Manifest, from: &Path, k: u64) -> Result<String, String> {
    let p = run_dir(from, k).join("rows.csv");
    let text = super::read_limited(&p, super::MAX_PART_FILE_BYTES).map_err(|e| e.to_string())?;
    let axes: Vec<String> = meta.axes.iter().map(|a| a.name.clone()).collect();
    let header = summary::runs_header(&axes)
        .iter()
        .map(|h| csv_field(h))
        .collect::<Vec<_>>()
        .join(",");
    let table = summary::RunsTable::parse(format!("{header}\n{text}").as_bytes())
        .map_err(|e| format!("{}: {e}", p.display()))?;
    if text.contains('\r') {
        return Err(format!(
            "{}: a row ends in CR LF; a study writes its rows with LF alone (the file was edited, or copied by a tool that changed its line endings)",
            p.display()
        ));
    }
    let plants: Vec<&str> = table.rows.iter().map(|r| r.plant.as_str()).collect();
    if plants != meta.plants {
        return Err(format!(
            "{}: rows for plants {plants:?}, the study has {:?}",
            p.display(),
            meta.plants
        ));
    }
    for r in &table.rows {
        if r.run != k || r.sample >= meta.samples.max(1) {
            return Err(format!(
                "{}: a row of run {} (sample {}) in the folder of run {k}",
                p.display(),
                r.run,
                r.sample
            ));
        }
        if !["ok", "stopped", "invalid"].contains(&r.status.as_str()) {
            return Err(format!("{}: unknown status `{}`", p.display(), r.status));
        }
        // run k is grid point k div S and sample k mod S (super::axes)
        let per_point = meta.samples.max(1);
        if (r.point, r.sample) != (k / per_point, k % per_point) {
            return Err(format!(
                "{}: run {k} is grid point {} and sample {} of this study, and its {} row says point {} and sample {} (the file was edited)",
                p.display(),
                k / per_point,
                k % per_point,
                r.plant,
                r.point,
                r.sample
            ));
        }
        // the axis values and the seed are the study's for run k (a row edited, or copied
        // from another run, would regroup the summary): from study.json's labels and seed
        if let Some(want) = axis_labels_of(meta, k)
            && r.axes != want
        {
            return Err(format!(
                "{}: run {k} has axis values {want:?} in this study, and its {} row says {:?} (the file was edited)",
                p.display(),
                r.plant,
                r.axes
            ));
        }
        if let Some(seed) = meta.seed {
            let want = super::axes::run_seed(seed, if meta.paired { k % per_point } else { k });
            if r.seed != want.to_string() {
                return Err(format!(
                    "{}: run {k} has seed {want} in this study, and its {} row says `{}` (the file was edited)",
                    p.display(),
                    r.plant,
                    r.seed
                ));
            }
        }
        // a run that completed has finite figures: a NaN or infinity there was written by hand,
        // and would make the summary's statistics NaN
        if r.status == "ok"
            && let Some((i, x)) = (r.metrics.iter().enumerate())
                .find_map(|(i, m)| m.filter(|x| !x.is_finite()).map(|x| (i, x)))
        {
            return Err(format!(
                "{}: the ok row of plant {} has {} = {x}; the figures of a completed run are finite (the file was edited)",
                p.display(),
                r.plant,
                summary::METRICS[i]
            ));
        }
    }
    if !text.is_empty() && !text.ends_with('\n') {
        return Err(format!("{}: the last row is cut short", p.display()));
    }
    Ok(text)
}

/// Run `k`'s axis values as `runs.csv` writes them, from the labels in `meta` (the grid's
/// first axis varies slowest, as in [`super::axes::Plan::spec`]); `None` when `meta` does not
/// record the labels.
fn axis_labels_of(meta: &Manifest, k: u64) -> Option<Vec<String>> {
    if meta.axes.iter().any(|a| a.labels.is_empty()) {
        return None;
    }
    let mut rest = k / meta.samples.max(1);
    let mut labels = vec![String::new(); meta.axes.len()];
    for (slot, a) in labels.iter_mut().zip(&meta.axes).rev() {
        let n = a.labels.len() as u64;
        *slot = a.labels[(rest % n) as usize].clone();
        rest /= n;
    }
    Some(labels)
}

/// The tables of the runs given as `(k, folder holding runs/k)`, in that order: `(file name,
/// text)` of `runs.csv`, `summary.csv`, `timing.csv`, and `paired.csv` and
/// `observed_order.csv` where they apply. `Err` names a run whose files are not a study's.
pub(crate) fn build_tables(
    meta: &Manifest,
    runs: impl Iterator<Item = (u64, PathBuf)>,
) -> Result<Tables, String> {
    let axes: Vec<String> = meta.axes.iter().map(|a| a.name.clone()).collect();
    let mut runs_csv = summary::runs_header(&axes)
        .iter()
        .map(|h| csv_field(h))
        .collect::<Vec<_>>()
        .join(",");
    runs_csv.push('\n');
    let mut timing = String::from("run,plant,wall_time_secs\n");
    for (k, from) in runs {
        runs_csv.push_str(&read_run_rows(meta, &from, k)?);
        let tp = run_dir(&from, k).join("timing.csv");
        if let Ok(t) = super::read_limited(&tp, super::MAX_PART_FILE_BYTES) {
            timing.push_str(&t);
        }
    }
    let table = summary::RunsTable::parse(runs_csv.as_bytes())?;
    let mut files = vec![
        ("runs.csv", runs_csv),
        ("summary.csv", summary::summary_csv(&table)),
        ("timing.csv", timing),
    ];
    if let Some(p) = summary::paired_csv(&table, meta.paired) {
        files.push(("paired.csv", p));
    }
    if let Some(order) = summary::observed_order_csv(&table) {
        files.push(("observed_order.csv", order));
    }
    Ok((files, table))
}

/// Writes `files` (and the figures of `table`) into `dest`, each as `NAME.partial` renamed when
/// complete; returns the paths.
pub(crate) fn write_tables(
    meta: &Manifest,
    files: &[(&'static str, String)],
    table: &summary::RunsTable,
    dest: &Path,
    plots: bool,
) -> Result<Vec<PathBuf>, StudyError> {
    let mut written = Vec::new();
    for (name, text) in files {
        let p = dest.join(name);
        write_atomic(&p, text.as_bytes()).map_err(|e| StudyError::output(&p, e))?;
        written.push(p);
    }
    if plots {
        let pd = dest.join("plots");
        let figs =
            super::plots::write_plots(table, meta, &pd).map_err(|e| StudyError::output(&pd, e))?;
        written.extend(figs);
    }
    Ok(written)
}

/// Writes `runs.csv`, `summary.csv`, `timing.csv` (and the figures) into `dest` from the runs
/// given as `(k, folder holding runs/k)`, in that order.
pub(crate) fn write_tables_from(
    meta: &Manifest,
    runs: impl Iterator<Item = (u64, PathBuf)>,
    dest: &Path,
    plots: bool,
) -> Result<(Vec<PathBuf>, summary::RunsTable), StudyError> {
    let (files, table) =
        build_tables(meta, runs).map_err(|e| StudyError::output(&dest.join("runs.csv"), e))?;
    let written = write_tables(meta, &files, &table, dest, plots)?;
    Ok((written, table))
}

/// A figure over pairs of robots: none (`None`) where there is no pair, which leaves it at its
/// start, infinity.
fn pair(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

/// The scalar metrics of one plant's run, in [`METRICS`] order.
fn metric_values(m: &Metrics, deviation: Option<(f64, f64)>) -> Vec<Option<f64>> {
    let max = |v: &[f64]| v.iter().copied().reduce(f64::max);
    let physics = m.plant == "physics";
    METRICS
        .iter()
        .map(|&name| match name {
            "tracking_error_final_m" => max(&m.tracking_error_final),
            "tracking_error_last_quarter_m" => max(&m.tracking_error_max_last_quarter),
            "formation_error_last_quarter_m" => Some(m.formation_error_max_abs_last_quarter),
            "orientation_error_final_rad" => m.orientation_error_final,
            // absent (empty), as in metrics.json, with no pair of robots (they stay infinite)
            "min_center_distance_m" => pair(m.min_center_distance),
            "min_clearance_m" => pair(m.min_clearance),
            "min_clearance_every_step_m" => pair(m.every_step.min_clearance),
            // physics: Rapier reported a contact; ideal: the shapes overlapped at some step
            "contact" => Some(if physics {
                f64::from(u8::from(m.contact_count.unwrap_or(0) > 0))
            } else {
                f64::from(u8::from(m.every_step.min_clearance <= 0.0))
            }),
            "contact_count" => m.contact_count.map(|c| c as f64),
            "theta_norm_max" => Some(m.theta_norm_max),
            "deviation_max_m" => deviation.map(|d| d.0),
            "deviation_rms_m" => deviation.map(|d| d.1),
            "t_end_secs" => Some(m.t_end_secs),
            // [safety] only (crate::safety::report)
            "h_min_m2" => m.safety.as_ref().and_then(|s| s.h_min_m2),
            "cbf_active_fraction" => m
                .safety
                .as_ref()
                .and_then(|s| Some(s.cbf_active_steps? as f64 / s.cbf_robot_steps?.max(1) as f64)),
            "cbf_infeasible" => m
                .safety
                .as_ref()
                .and_then(|s| s.cbf_infeasible.map(|c| c as f64)),
            "deadlocked_robots" => m.safety.as_ref().map(|s| s.deadlocked_robots as f64),
            "goal_reached_secs" => m.safety.as_ref().and_then(|s| s.goal_reached_secs),
            "time_to_goals_secs" => m.safety.as_ref().and_then(|s| s.time_to_goals_secs),
            "reached_goal_fraction" => m.safety.as_ref().map(|s| s.reached_goal_fraction),
            _ => None,
        })
        .collect()
}

fn row(
    study: &Study,
    spec: &super::RunSpec,
    plant: &str,
    status: &str,
    reason: &str,
    metrics: &[Option<f64>],
) -> String {
    let mut s = format!("{},{},{}", spec.index, spec.point, spec.sample);
    for (a, &i) in study.plan.axes.iter().zip(&spec.axis_values) {
        s.push(',');
        s.push_str(&csv_field(&a.labels[i]));
    }
    let _ = write!(s, ",{},{plant},{status},{}", spec.seed, csv_field(reason));
    for m in metrics {
        s.push(',');
        if let Some(x) = m {
            s.push_str(&super::axes::fmt_number(*x));
        }
    }
    s.push('\n');
    s
}

/// Makes run `k` in `out`: `Ok(true)` when a plant stopped or the scenario is invalid.
/// `stop` raised stops it ([`StudyError::Interrupted`], the run's folder removed).
fn run_one(
    study: &Study,
    out: &Path,
    k: u64,
    keep_trajectories: bool,
    stop: Option<&crate::sim::StopFlag>,
) -> Result<bool, StudyError> {
    let spec = study.plan.spec(k);
    let fin = run_dir(out, k);
    let tmp = fin.with_extension("partial");
    let io = |p: &Path, e: std::io::Error| StudyError::output(p, e);
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(|e| io(&tmp, e))?;
    }
    std::fs::create_dir_all(&tmp).map_err(|e| io(&tmp, e))?;
    let (text, model) = prepare(study, k);
    std::fs::write(tmp.join("scenario.toml"), &text).map_err(|e| io(&tmp, e))?;
    let mut rows = String::new();
    let mut timing = String::new();
    let mut failed = false;
    match model {
        Err(Refusal {
            message: reason, ..
        }) => {
            failed = true;
            for &p in &study.plants {
                rows.push_str(&row(
                    study,
                    &spec,
                    PlantKind::from(p).name(),
                    "invalid",
                    &reason,
                    &vec![None; METRICS.len()],
                ));
            }
        }
        Ok(model) => {
            // every plant after the first is measured against the first
            let both = study.plants.len() >= 2;
            let mut results = Vec::new();
            for &p in &study.plants {
                let kind = PlantKind::from(p);
                let sub = tmp.join(kind.name());
                let mut mem = MemoryObserver::default();
                let opts = RunOptions {
                    progress: None,
                    // one thread per run: the study runs runs in parallel, not laws
                    parallel_from: Some(usize::MAX),
                    stop: stop.cloned(),
                };
                let result = if keep_trajectories {
                    let mut extra: Vec<&mut dyn Observer> = Vec::new();
                    if both {
                        extra.push(&mut mem);
                    }
                    crate::app::run_to_dir(
                        &model,
                        kind,
                        &sub,
                        RecordFilter::default(),
                        &mut extra,
                        opts,
                    )
                    .map_err(|e| io(&sub, e))?
                    .result
                } else {
                    std::fs::create_dir_all(&sub).map_err(|e| io(&sub, e))?;
                    let r = if both {
                        sim::run(&model, kind, &mut [&mut mem], opts)
                    } else {
                        sim::run(&model, kind, &mut [], opts)
                    };
                    let mp = sub.join("metrics.json");
                    write_json(&mp, &r.metrics).map_err(|e| io(&mp, e))?;
                    r
                };
                if let Some(sim::RunError::Interrupted { .. }) = result.error {
                    let _ = std::fs::remove_dir_all(&tmp);
                    return Err(StudyError::Interrupted);
                }
                let _ = writeln!(
                    timing,
                    "{k},{},{}",
                    kind.name(),
                    result.metrics.wall_time_secs
                );
                results.push((p, result, mem));
            }
            let deviation = |b: &sim::RunResult, mb: &MemoryObserver| match results.first() {
                Some((_, a, ma)) if a.error.is_none() && b.error.is_none() => {
                    let (per, _) = crate::app::deviation(ma, mb);
                    Some((
                        per.iter()
                            .map(|r| r.max_position_deviation_m)
                            .fold(0.0, f64::max),
                        per.iter()
                            .map(|r| r.rms_position_deviation_m)
                            .fold(0.0, f64::max),
                    ))
                }
                _ => None,
            };
            for (at, (p, r, mem)) in results.iter().enumerate() {
                let (status, reason) = match &r.error {
                    None => ("ok", String::new()),
                    Some(e) => {
                        failed = true;
                        ("stopped", e.to_string())
                    }
                };
                let dev = if at > 0 { deviation(r, mem) } else { None };
                rows.push_str(&row(
                    study,
                    &spec,
                    PlantKind::from(*p).name(),
                    status,
                    &reason,
                    &metric_values(&r.metrics, dev),
                ));
            }
        }
    }
    std::fs::write(tmp.join("timing.csv"), &timing).map_err(|e| io(&tmp, e))?;
    std::fs::write(tmp.join("rows.csv"), &rows).map_err(|e| io(&tmp, e))?;
    std::fs::rename(&tmp, &fin).map_err(|e| io(&fin, e))?;
    Ok(failed)
}

/// Progress on stderr.
struct Progress {
    mode: ProgressMode,
    bar: Option<indicatif::ProgressBar>,
    name: String,
    total: u64,
    done: u64,
    started: Instant,
    last_line: Instant,
}

/// The time left once a run has ended to estimate it from (indicatif's `{eta}` says `0s` at
/// 0%).
fn eta_known(state: &indicatif::ProgressState, w: &mut dyn std::fmt::Write) {
    let _ = if state.pos() == 0 {
        write!(w, "eta …")
    } else {
        write!(w, "eta {:#}", indicatif::HumanDuration(state.eta()))
    };
}

impl Progress {
    fn start(mode: ProgressMode, name: &str, total: u64) -> Self {
        let bar = (mode == ProgressMode::Bar).then(|| {
            let pb = indicatif::ProgressBar::new(total);
            pb.set_style(
                indicatif::ProgressStyle::with_template(
                    "{spinner} runs {pos}/{len} ({msg}) [{bar:40}] {percent}% {eta_known}",
                )
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
                .with_key("eta_known", eta_known)
                .progress_chars("=> "),
            );
            pb.set_message("0 failed");
            pb
        });
        Self {
            mode,
            bar,
            name: name.to_string(),
            total,
            done: 0,
            started: Instant::now(),
            last_line: Instant::now(),
        }
    }

    fn tick(&mut self, failed: u64) {
        self.done += 1;
        if let Some(b) = &self.bar {
            b.set_message(format!("{failed} failed"));
            b.inc(1);
        } else if self.mode == ProgressMode::Lines
            && self.last_line.elapsed() >= Duration::from_secs(5)
        {
            self.last_line = Instant::now();
            self.line(failed);
        }
    }

    fn line(&self, failed: u64) {
        let el = self.started.elapsed().as_secs_f64();
        let eta = if self.done > 0 {
            el / self.done as f64 * (self.total - self.done) as f64
        } else {
            0.0
        };
        eprintln!(
            "study {}: {}/{} runs done, {failed} failed, {el:.0} s elapsed, eta {eta:.0} s",
            self.name, self.done, self.total
        );
    }

    fn finish(self, failed: u64) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
        if self.mode != ProgressMode::Quiet {
            self.line(failed);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_parse_and_refuse() {
        assert_eq!("1/3".parse::<Shard>(), Ok(Shard { index: 1, count: 3 }));
        for bad in ["3/2", "0/0", "2/2", "a/b", "1", "-1/2", "1/2/3", ""] {
            assert!(bad.parse::<Shard>().is_err(), "{bad}");
        }
    }

    #[test]
    fn shards_are_disjoint_and_cover() {
        let total = 10;
        let mut all: Vec<u64> = (0..3)
            .flat_map(|i| shard_runs(total, Shard { index: i, count: 3 }))
            .collect();
        all.sort_unstable();
        assert_eq!(all, (0..total).collect::<Vec<_>>());
    }
}
