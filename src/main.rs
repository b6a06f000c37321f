//! `flotilla`: run, check and compare formation-control scenarios from the command line.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use flotilla::metrics::Metrics;
use flotilla::plots::PlotFormat;
use flotilla::recording::RecordFilter;
use flotilla::scenario::{self, FieldOverrides, FieldValue, Model, Overrides};
use flotilla::sim::{PlantKind, RunOptions};

/// Co-simulation of decentralized adaptive formation control (ideal model and Rapier physics).
#[derive(Parser, Debug)]
#[command(name = "flotilla", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
    /// Threads that evaluate the robots' laws (scenarios of 1,000 robots and more; the results
    /// do not depend on it). Default: RAYON_NUM_THREADS, else one per core.
    #[arg(long, global = true, value_name = "N", value_parser = clap::value_parser!(u16).range(1..))]
    threads: Option<u16>,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Run a scenario and write DIR/trajectory.csv and DIR/metrics.json.
    Run(RunArgs),
    /// Run the ideal and the physics plant on the same scenario and compare them:
    /// DIR/comparison.json and DIR/comparison.csv.
    Compare(CompareArgs),
    /// Time one plant step against a bare Rapier world for several robot counts.
    Bench(BenchArgs),
    /// Run a study (sweeps, Monte Carlo) into DIR: runs.csv, summary.csv, one folder per run;
    /// or `study merge OUT DIR...` to join the parts of a sharded study.
    Study(StudyArgs),
    /// Validate a scenario without running it.
    Check {
        /// Scenario file (TOML).
        scenario: PathBuf,
        /// Check only what this plant needs (its step's budget); default: every plant.
        #[arg(long, value_name = "PLANT", value_parser = plant_kind)]
        plant: Option<PlantKind>,
    },
}

/// `flotilla bench`'s flags ([`flotilla::internals::BenchOptions`]).
#[derive(Debug, Clone, clap::Args)]
struct BenchArgs {
    /// Robot counts (3 is the paper scenario, the others lattices), comma-separated.
    #[arg(
        long,
        value_delimiter = ',',
        value_name = "N,..",
        default_value = "3,100,1000,10000"
    )]
    sizes: Vec<usize>,
    /// Interleaved repetitions of every case; the table shows medians.
    #[arg(long, value_name = "K", default_value_t = 9)]
    reps: usize,
    /// Wall time of one repetition of one case, s.
    #[arg(long, value_name = "S", default_value_t = 0.05)]
    rep_secs: f64,
}

impl From<BenchArgs> for flotilla::internals::BenchOptions {
    fn from(a: BenchArgs) -> Self {
        Self {
            sizes: a.sizes,
            reps: a.reps,
            rep_secs: a.rep_secs,
        }
    }
}

#[derive(clap::Args, Debug)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
struct StudyArgs {
    #[command(subcommand)]
    merge: Option<StudyCommand>,
    /// Study file (TOML).
    #[arg(required = true)]
    file: Option<PathBuf>,
    /// Output folder.
    #[arg(long, required = true)]
    out: Option<PathBuf>,
    /// Runs at once, each on one thread [default: one per core].
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u16).range(1..))]
    jobs: Option<u16>,
    /// Run only the K-th of N disjoint parts (K from 0, as Slurm array indices), into its own
    /// folder; join the parts with `study merge`.
    #[arg(long, value_name = "K/N", value_parser = parse_shard)]
    shard: Option<flotilla::study::Shard>,
    /// Finish the study already in --out without redoing its complete runs.
    #[arg(long)]
    resume: bool,
    /// Write the study's figures into DIR/plots.
    #[arg(long)]
    plots: bool,
    /// Keep each run's trajectory.csv (only metrics.json otherwise).
    #[arg(long)]
    keep_trajectories: bool,
    /// Accept a study of more than a million runs.
    #[arg(long)]
    allow_large: bool,
}

#[derive(Subcommand, Debug)]
enum StudyCommand {
    /// Join the parts of a sharded study: OUT/runs.csv and OUT/summary.csv, the same bytes as
    /// the study made on one machine.
    Merge {
        /// Output folder (new or empty).
        out: PathBuf,
        /// The parts' folders.
        #[arg(required = true)]
        parts: Vec<PathBuf>,
        /// Write the figures into OUT/plots.
        #[arg(long)]
        plots: bool,
    },
}

fn parse_shard(s: &str) -> Result<flotilla::study::Shard, String> {
    s.parse()
}

fn study_failure(e: flotilla::study::StudyError) -> Failure {
    Failure {
        code: if e.is_bad_input() { 2 } else { 1 },
        message: e.to_string(),
    }
}

fn cmd_study(a: StudyArgs) -> Result<(), Failure> {
    use flotilla::study;
    if let Some(StudyCommand::Merge { out, parts, plots }) = a.merge {
        let files = study::merge(&out, &parts, plots).map_err(study_failure)?;
        println!(
            "merged {} parts into {} ({} files)",
            parts.len(),
            out.display(),
            files.len()
        );
        return Ok(());
    }
    let (Some(file), Some(out)) = (a.file, a.out) else {
        return Err(bad_input("study: give a study file and --out DIR"));
    };
    if let Some(j) = a.jobs {
        study::check_jobs(usize::from(j)).map_err(study_failure)?;
    }
    let s = study::load(&file, a.allow_large).map_err(study_failure)?;
    let opts = study::StudyOptions {
        jobs: a.jobs.map_or(0, usize::from),
        shard: a.shard.unwrap_or_default(),
        resume: a.resume,
        plots: a.plots,
        keep_trajectories: a.keep_trajectories,
        progress: if std::io::stderr().is_terminal() {
            study::ProgressMode::Bar
        } else {
            study::ProgressMode::Lines
        },
        stop: None,
    };
    let started = std::time::Instant::now();
    let r = study::run_study(&s, &out, &opts).map_err(study_failure)?;
    let secs = started.elapsed().as_secs_f64();
    println!(
        "study {}: {} runs, {} of them run now in {secs:.1} s ({:.2} runs/s; {} with a plant stopped or the scenario invalid), on {}",
        s.name,
        r.runs,
        r.ran,
        if secs > 0.0 { r.ran as f64 / secs } else { 0.0 },
        r.failed,
        s.plants
            .iter()
            .map(|&p| flotilla::sim::PlantKind::from(p).name())
            .collect::<Vec<_>>()
            .join(" and ")
    );
    for f in &r.files {
        println!("wrote {}", f.display());
    }
    Ok(())
}

#[derive(clap::Args, Debug)]
struct RunArgs {
    /// Scenario file (TOML).
    scenario: PathBuf,
    /// Output folder [default: out/<scenario name>/<plant>].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Which plant moves the robots: ideal (the paper's dynamic model, RK4), physics (Rapier
    /// rigid bodies) or kinematic (velocities as asked, no dynamics: Robotarium's and IR-SIM's
    /// model, stepped by the scenario's dt).
    #[arg(long, default_value = "ideal", value_parser = plant_kind)]
    plant: PlantKind,
    /// Set any scenario field by its path before validation, as a study's `[set]` does
    /// (repeatable): `--set controller.k_f=2.0 --set 'robots[2].pose=[1.1,-0.6,1.5]'`.
    #[arg(long = "set", value_name = "PATH=VALUE", value_parser = field_setting)]
    set: Vec<(String, FieldValue)>,
    /// Override the run's duration, s.
    #[arg(long, value_name = "S", allow_negative_numbers = true)]
    duration: Option<f64>,
    /// Override the plant's step, s (RK4 step on the ideal plant, Rapier step on the physics plant).
    #[arg(long, value_name = "S", allow_negative_numbers = true)]
    dt: Option<f64>,
    #[command(flatten)]
    integrator: IntegratorArgs,
    /// Keep every k-th output sample in trajectory.csv.
    #[arg(long, value_name = "K", default_value_t = 1)]
    record_every: usize,
    /// Keep only these robots in trajectory.csv (comma-separated indices).
    #[arg(long, value_delimiter = ',', value_name = "I,J,..")]
    record_robots: Option<Vec<usize>>,
    /// No summary table.
    #[arg(long)]
    quiet: bool,
    #[command(flatten)]
    view: ViewArgs,
}

/// How the ideal plant integrates, shared by `run` and `compare` (the physics plant ignores
/// it). Applied as overrides of `[simulation]`, so they are validated like the file's values.
#[derive(clap::Args, Debug, Default)]
struct IntegratorArgs {
    /// Override simulation.integrator: rk4 (fixed step dt), or the error-controlled pairs
    /// dopri5 and dop853.
    #[arg(long, value_name = "NAME", value_parser = integrator_name())]
    integrator: Option<scenario::file::IntegratorName>,
    /// Relative tolerance of the error-controlled integrator (selects dopri5 unless the
    /// scenario or --integrator names one).
    #[arg(long, value_name = "TOL", allow_negative_numbers = true)]
    rtol: Option<f64>,
    /// Absolute tolerance of the error-controlled integrator (default: rtol).
    #[arg(long, value_name = "TOL", allow_negative_numbers = true)]
    atol: Option<f64>,
}

/// Plots and the Rerun viewer, shared by `run` and `compare`.
#[derive(clap::Args, Debug, Default)]
struct ViewArgs {
    /// Write the paper's figures into DIR (created if missing; checked before the run). Without
    /// DIR: into the output folder's `plots/`.
    #[arg(long, value_name = "DIR", num_args = 0..=1)]
    plots: Option<Option<PathBuf>>,
    /// File format of the figures: anti-aliased PNG, or SVG (vector, for print).
    #[arg(long, default_value = "png", value_name = "FORMAT", value_parser = plot_format())]
    plots_format: PlotFormat,
    /// Log the run to a Rerun recording FILE.rrd (open it with `rerun FILE.rrd`); with
    /// --rerun-connect, also stream it live.
    #[arg(long, value_name = "FILE.rrd")]
    rerun_save: Option<PathBuf>,
    /// Start a Rerun viewer and log to it live (needs a display).
    #[arg(long, conflicts_with_all = ["rerun_save", "rerun_connect"])]
    rerun_spawn: bool,
    /// Log to a running Rerun viewer, e.g. rerun+http://127.0.0.1:9876/proxy (with
    /// --rerun-save, also to the file).
    #[arg(long, value_name = "URL")]
    rerun_connect: Option<String>,
}

impl ViewArgs {
    /// The figures' folder, if asked for: the one given, or `out/plots`. Fixed once the output
    /// folder is known, so a bare `--plots` keeps the figures next to the run they show.
    fn resolve_plots(&mut self, out: &Path) {
        if let Some(p @ None) = &mut self.plots {
            *p = Some(out.join(PLOTS_SUBDIR));
        }
    }

    /// The figures' folder (after [`Self::resolve_plots`]).
    fn plots_dir(&self) -> Option<&Path> {
        self.plots.as_ref().and_then(|p| p.as_deref())
    }
}

/// Where a bare `--plots` writes, inside the output folder.
const PLOTS_SUBDIR: &str = "plots";

/// Completes the recording and says where it went. A live viewer that went away costs a
/// warning, not the run (whose files are already written); a recording file that cannot be
/// completed is an error.
#[cfg(feature = "rerun")]
fn finish_viewer(v: flotilla::viewer::Viewer, args: &ViewArgs) -> Result<(), Failure> {
    match v.finish() {
        Ok(()) => {}
        Err(e @ flotilla::viewer::ViewerError::Live(_)) => {
            // the run and its files (the recording file too) are complete: a warning only
            eprintln!("warning: rerun: {e}");
        }
        Err(e) => {
            return Err(Failure {
                code: 1,
                message: format!("rerun: {e}"),
            });
        }
    }
    if let Some(p) = &args.rerun_save {
        println!(
            "wrote {} (open it with `rerun {}`)",
            p.display(),
            p.display()
        );
    }
    Ok(())
}

/// The Rerun side of [`ViewArgs`] with the blueprint of `layout`, or `None` when no flag asks
/// for it; and, when no viewer listens at `--rerun-connect`'s address, the failure to report
/// once the run (which goes on without the viewer, and writes its files) is over.
#[cfg(feature = "rerun")]
fn open_viewer(
    v: &ViewArgs,
    layout: impl FnOnce() -> flotilla::viewer::Layout,
) -> Result<(Option<flotilla::viewer::Viewer>, Option<Failure>), Failure> {
    use flotilla::viewer::{Sink, Viewer, ViewerError};
    let sink = if let (Some(p), Some(u)) = (&v.rerun_save, &v.rerun_connect) {
        check_rrd_folder(p)?;
        Sink::ConnectAndSave {
            url: u.clone(),
            path: p.clone(),
        }
    } else if let Some(p) = &v.rerun_save {
        check_rrd_folder(p)?;
        Sink::Save(p.clone())
    } else if v.rerun_spawn {
        Sink::Spawn
    } else if let Some(u) = &v.rerun_connect {
        Sink::Connect(u.clone())
    } else {
        return Ok((None, None));
    };
    match Viewer::new(sink, &layout()) {
        Ok(v) => Ok((Some(v), None)),
        Err(e @ ViewerError::NotListening { .. }) => {
            eprintln!("warning: rerun: {e}. The run goes on without the viewer.");
            Ok((
                None,
                Some(Failure {
                    code: 1,
                    message: format!("rerun: {e}. The run's files were written."),
                }),
            ))
        }
        Err(e) => Err(bad_input(format!("rerun: {e}"))),
    }
}

/// Creates the folder of `--rerun-save`'s file, or says why it cannot.
#[cfg(feature = "rerun")]
fn check_rrd_folder(p: &Path) -> Result<(), Failure> {
    if let Some(parent) = p.parent().filter(|d| !d.as_os_str().is_empty()) {
        if let Some(file) = parent.ancestors().find(|a| a.is_file()) {
            return Err(bad_input(format!(
                "--rerun-save {}: {} is a file, not a folder",
                p.display(),
                file.display()
            )));
        }
        std::fs::create_dir_all(parent).map_err(|e| {
            bad_input(format!(
                "--rerun-save {}: cannot create the folder: {e}",
                p.display()
            ))
        })?;
    }
    Ok(())
}

#[cfg(not(feature = "rerun"))]
fn open_viewer<L>(
    v: &ViewArgs,
    _layout: impl FnOnce() -> L,
) -> Result<(Option<()>, Option<Failure>), Failure> {
    if v.rerun_save.is_some() || v.rerun_spawn || v.rerun_connect.is_some() {
        return Err(bad_input(
            "this flotilla was built without Rerun support (the `rerun` cargo feature); rebuild with default features",
        ));
    }
    Ok((None, None))
}

#[derive(clap::Args, Debug)]
struct CompareArgs {
    /// Scenario file (TOML).
    scenario: PathBuf,
    /// Output folder [default: out/<scenario name>/compare].
    #[arg(long)]
    out: Option<PathBuf>,
    /// The plants to compare, the reference first: any two or three of ideal, physics and
    /// kinematic, comma-separated.
    #[arg(long, value_name = "P,P[,P]", value_delimiter = ',', value_parser = plant_kind, default_value = "ideal,physics")]
    plants: Vec<PlantKind>,
    /// Set any scenario field by its path before validation, as a study's `[set]` does
    /// (repeatable): `--set controller.k_f=2.0 --set 'robots[2].pose=[1.1,-0.6,1.5]'`.
    #[arg(long = "set", value_name = "PATH=VALUE", value_parser = field_setting)]
    set: Vec<(String, FieldValue)>,
    /// Physics step, s (the ideal and kinematic plants keep the scenario's RK4 step).
    #[arg(long, value_name = "S", allow_negative_numbers = true)]
    dt: Option<f64>,
    /// Override the run's duration, s.
    #[arg(long, value_name = "S", allow_negative_numbers = true)]
    duration: Option<f64>,
    /// Also run the physics plant at 4, 2, 1 and 1/2 times the step (and a written control
    /// period with it) and report the observed order of convergence toward the ideal model; a
    /// step that `run` would refuse refuses the sweep before anything runs.
    #[arg(long)]
    dt_sweep: bool,
    /// The ideal run's integrator (an error-controlled one runs at rtol and atol no looser
    /// than 1e-9 here, so that the deviation reported is the physics plant's).
    #[command(flatten)]
    integrator: IntegratorArgs,
    #[command(flatten)]
    view: ViewArgs,
}

/// A failure with its exit code: 2 for bad input, 1 for a run that could not finish.
struct Failure {
    code: u8,
    message: String,
}

fn bad_input(message: impl Into<String>) -> Failure {
    Failure {
        code: 2,
        message: message.into(),
    }
}

/// `--integrator NAME`: the library's integrators, by their scenario-file names.
fn integrator_name() -> impl clap::builder::TypedValueParser<Value = scenario::file::IntegratorName>
{
    use clap::builder::TypedValueParser as _;
    let names = scenario::file::IntegratorName::ALL.map(|i| i.name());
    clap::builder::PossibleValuesParser::new(names).map(|s| {
        scenario::file::IntegratorName::ALL
            .into_iter()
            .find(|i| i.name() == s)
            .expect("one of the possible values")
    })
}

/// `--plots-format FORMAT`: the figures' formats, by their extensions.
fn plot_format() -> impl clap::builder::TypedValueParser<Value = PlotFormat> {
    use clap::builder::TypedValueParser as _;
    let names = PlotFormat::ALL.map(|f| f.extension());
    clap::builder::PossibleValuesParser::new(names)
        .map(|s| PlotFormat::from_extension(&s).expect("one of the possible values"))
}

/// `--plant NAME`: one of the crate's plants.
fn plant_kind(s: &str) -> Result<PlantKind, String> {
    s.parse()
        .map_err(|e: flotilla::sim::UnknownPlant| e.to_string())
}

fn load(path: &Path, ov: Overrides) -> Result<Model, Failure> {
    load_setting(path, ov, &[])
}

/// [`load`] with the fields of `--set`.
fn load_setting(
    path: &Path,
    ov: Overrides,
    set: &[(String, FieldValue)],
) -> Result<Model, Failure> {
    let mut fields = FieldOverrides::default();
    for (p, v) in set {
        fields.set(p.clone(), v.clone());
    }
    scenario::load_with(path, ov, &fields).map_err(|e| bad_input(e.to_string()))
}

/// `--set PATH=VALUE`.
fn field_setting(s: &str) -> Result<(String, FieldValue), String> {
    let Some((path, value)) = s.split_once('=') else {
        return Err(format!("`{s}` is not PATH=VALUE (e.g. controller.k_f=2.0)"));
    };
    let path = path.trim();
    if path.is_empty() {
        return Err(format!("`{s}` has no field path before `=`"));
    }
    Ok((path.to_string(), value.trim().parse()?))
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // the main thread is one of the pool's workers: a parallel evaluation does not have to wake
    // it up again when the work is done
    let mut pool = rayon::ThreadPoolBuilder::new().use_current_thread();
    if let Some(n) = cli.threads {
        let cores = std::thread::available_parallelism().map_or(1, |c| c.get());
        let most = flotilla::scenario::limits::MAX_THREADS_PER_CORE * cores;
        if usize::from(n) > most {
            eprintln!(
                "error: --threads {n}: this machine has {cores} cores; at most {most} threads ({} per core) are accepted, more only cost time",
                flotilla::scenario::limits::MAX_THREADS_PER_CORE
            );
            return ExitCode::from(2);
        }
        pool = pool.num_threads(n.into());
    }
    if let Err(e) = pool.build_global() {
        eprintln!("error: --threads: could not start the thread pool: {e}");
        return ExitCode::from(2);
    }
    let result = match cli.command {
        Command::Run(args) => cmd_run(args),
        Command::Compare(args) => cmd_compare(args),
        Command::Study(args) => cmd_study(args),
        Command::Check { scenario, plant } => cmd_check(&scenario, plant),
        Command::Bench(a) => flotilla::internals::run_bench(&a.into())
            .map(|t| println!("{t}"))
            .map_err(bad_input),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(f) => {
            eprintln!("error: {}", f.message);
            ExitCode::from(f.code)
        }
    }
}

fn cmd_check(path: &Path, plant: Option<PlantKind>) -> Result<(), Failure> {
    let m = load(path, Overrides::default())?;
    // every plant's step unless one is named: a refusal says which plant and how to ask for another
    let plants = plant.map_or(PlantKind::ALL.to_vec(), |p| vec![p]);
    for p in plants {
        p.check(&m).map_err(|e| match plant {
            Some(_) => bad_input(e.to_string()),
            None => {
                let takers: Vec<&str> = (PlantKind::ALL.iter())
                    .filter(|q| q.step() == p.step())
                    .map(|q| q.name())
                    .collect();
                bad_input(format!(
                    "{e} (the step of the {} plant{}; `flotilla check --plant NAME` checks what one plant needs)",
                    takers.join(" and "),
                    if takers.len() > 1 { "s" } else { "" }
                ))
            }
        })?;
    }
    // "1 edge", "2 edges"
    let count = |n: usize, one: &str| format!("{n} {one}{}", if n == 1 { "" } else { "s" });
    println!(
        "{}: ok — scenario `{}`, {}, {}, {}, {} s at dt = {} s ({})",
        path.display(),
        m.name(),
        count(
            m.len(),
            match m.kind() {
                scenario::file::RobotKind::Unicycle => "unicycle robot",
                scenario::file::RobotKind::PointMass => "point-mass robot",
            }
        ),
        count(m.graph().edges().len(), "edge"),
        count(m.leader_robots().len(), "leader"),
        m.duration(),
        m.dt(),
        count(m.output_count() + 1, "output sample")
    );
    Ok(())
}

/// The time left, once there is a rate to estimate it from (indicatif's `{eta}` says `0s`
/// before the first step).
fn eta_known(state: &indicatif::ProgressState, w: &mut dyn std::fmt::Write) {
    let _ = if state.pos() == 0 {
        write!(w, "eta …")
    } else {
        write!(w, "eta {:#}", indicatif::HumanDuration(state.eta()))
    };
}

/// A run's progress reported to `pb`, one tick per output sample.
fn ticks(pb: &Option<indicatif::ProgressBar>) -> Option<flotilla::sim::Progress> {
    pb.clone()
        .map(|pb| std::sync::Arc::new(move || pb.inc(1)) as flotilla::sim::Progress)
}

/// A progress bar over `len` output samples, on a terminal only; `what` says what is simulated.
fn progress_bar(len: u64, what: String) -> Option<indicatif::ProgressBar> {
    if !std::io::stderr().is_terminal() {
        return None;
    }
    let pb = indicatif::ProgressBar::new(len);
    pb.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} {msg} [{bar:40}] {pos}/{len} output samples, {percent}%, {eta_known}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .with_key("eta_known", eta_known)
        .progress_chars("=> "),
    );
    pb.set_message(what);
    Some(pb)
}

fn cmd_compare(a: CompareArgs) -> Result<(), Failure> {
    let ov = Overrides {
        duration_secs: a.duration,
        dt_secs: a.dt,
        dt_is_physics: true,
        integrator: a.integrator.integrator,
        rtol: a.integrator.rtol,
        atol: a.integrator.atol,
        ..Default::default()
    };
    let m = load_setting(&a.scenario, ov, &a.set)?;
    let plants = flotilla::app::compare_plants(&a.plants, a.dt_sweep)
        .map_err(|e| bad_input(e.to_string()))?;
    if a.dt_sweep {
        // every step of the sweep is refused here, as `run` would refuse it, before any
        // folder, viewer or run is started (`compare` checks again)
        flotilla::app::sweep_models(&m).map_err(|e| bad_input(e.to_string()))?;
    }
    let mut a = a;
    // held until the comparison's files are written
    let (dir, _lock) = out_dir(a.out.take(), &m, "compare")?;
    a.view.resolve_plots(&dir);
    check_plots_dir(&a.view)?;
    #[cfg(feature = "rerun")]
    let (viewer, no_viewer) = open_viewer(&a.view, || flotilla::viewer::Layout::compare(&m))?;
    #[cfg(not(feature = "rerun"))]
    let (viewer, no_viewer) = open_viewer(&a.view, || ())?;
    let pb = pb_compare(&m, &plants);
    #[cfg_attr(not(feature = "rerun"), allow(unused_mut))]
    let mut opts = flotilla::app::CompareOptions {
        plants: plants.clone(),
        dt_sweep: a.dt_sweep,
        progress: ticks(&pb),
        ..Default::default()
    };
    #[cfg(feature = "rerun")]
    if let Some(v) = &viewer {
        // the reference is the grey ghost under the plants compared with it
        for (k, &p) in plants.iter().enumerate() {
            opts.observers
                .push((p, Box::new(v.observer(&m, p.name(), k == 0))));
        }
    }
    let c = flotilla::app::compare(&m, opts).map_err(|e| match e {
        // refused before anything ran, as `run` refuses a scenario
        flotilla::app::CompareError::SweepStep { .. }
        | flotilla::app::CompareError::Reference(_)
        | flotilla::app::CompareError::Refused(_) => bad_input(e.to_string()),
        e => Failure {
            code: 1,
            message: e.to_string(),
        },
    })?;
    if let Some(pb) = pb {
        pb.finish_and_clear();
    }
    #[cfg(feature = "rerun")]
    if let Some(v) = viewer {
        for &(t, i, dp, _) in &c.rows {
            v.log_deviation(t, i, dp);
        }
        finish_viewer(v, &a.view)?;
    }
    #[cfg(not(feature = "rerun"))]
    let _ = viewer;
    if let Some(pdir) = a.view.plots_dir() {
        let fail = |e: flotilla::plots::PlotError| Failure {
            code: 1,
            message: format!("plots: {e}"),
        };
        let (compared, compared_run) = c.compared();
        let (reference, reference_run) = c.reference();
        let mut n =
            flotilla::plots::write_run_plots_as(&m, compared_run, pdir, a.view.plots_format)
                .map_err(fail)?
                .len();
        let samples = compared_run.t.len();
        let dev: Vec<Vec<f64>> = (0..m.len())
            .map(|i| {
                c.rows
                    .iter()
                    .filter(|r| r.1 == i)
                    .map(|r| r.2)
                    .take(samples)
                    .collect()
            })
            .collect();
        let t: Vec<f64> = reference_run.t.clone();
        flotilla::plots::write_deviation_plot(
            &pdir
                .join(DEVIATION_FILE)
                .with_extension(a.view.plots_format.extension()),
            &t,
            &dev,
            &format!("{}: {compared} plant − {reference} plant", m.name()),
        )
        .map_err(|e| Failure {
            code: 1,
            message: format!("plots: {e}"),
        })?;
        n += 1;
        println!("wrote {n} plots into {}", pdir.display());
    }
    let (json, csv) = flotilla::app::write_comparison(&dir, &c).map_err(|e| Failure {
        code: 1,
        message: format!("writing to {}: {e}", dir.display()),
    })?;
    let cmp = &c.comparison;
    let describe = |p: PlantKind| -> String {
        let mm = cmp.metrics_of(p).expect("every plant compared has metrics");
        match (p, &mm.integrator) {
            (_, Some(i)) => format!(
                "{} plant ({}, rtol = {:e}, atol = {:e}, {} steps)",
                p, i.method, i.rtol, i.atol, i.accepted_steps
            ),
            (PlantKind::Ideal, None) => format!("ideal plant (RK4, dt = {} s)", mm.dt_secs),
            (PlantKind::Physics, None) => format!("physics plant (Rapier, dt = {} s)", mm.dt_secs),
            (_, None) => format!("{p} plant (dt = {} s)", mm.dt_secs),
        }
    };
    println!(
        "{}: {} vs {}, {} s",
        cmp.scenario,
        describe(plants[0]),
        plants[1..]
            .iter()
            .map(|&p| describe(p))
            .collect::<Vec<_>>()
            .join(" and "),
        m.duration()
    );
    let deviations = std::iter::once((plants[1], &cmp.robots)).chain(
        plants[2..]
            .iter()
            .zip(&cmp.others)
            .map(|(&p, o)| (p, &o.robots)),
    );
    for (p, robots) in deviations {
        println!("  {p} plant − {} plant:", plants[0]);
        println!(
            "  {:<6} {:>22} {:>22} {:>22}",
            "robot", "max |Δp| [m]", "RMS |Δp| [m]", "max |Δψ| [rad]"
        );
        for r in robots {
            println!(
                "  {:<6} {:>22.3e} {:>22.3e} {:>22.3e}",
                r.robot,
                r.max_position_deviation_m,
                r.rms_position_deviation_m,
                r.max_heading_deviation_rad
            );
        }
    }
    let metrics: Vec<_> = plants
        .iter()
        .map(|&p| cmp.metrics_of(p).expect("every plant compared has metrics"))
        .collect();
    print!("  {:<26}", "");
    for p in &plants {
        print!(" {:>14}", p.name());
    }
    println!();
    let row = |name: &str, f: &dyn Fn(&flotilla::metrics::Metrics) -> f64| {
        print!("  {name:<26}");
        for mm in &metrics {
            print!(" {:>14.6}", f(mm));
        }
        println!();
    };
    row("formation err, last qtr [m]", &|mm| {
        mm.formation_error_max_abs_last_quarter
    });
    row("min centre distance [m]", &|mm| mm.min_center_distance);
    row("min clearance [m]", &|mm| mm.min_clearance);
    row("max |θ̂|", &|mm| mm.theta_norm_max);
    for (p, mm) in plants.iter().zip(&metrics) {
        if let Some(c) = mm.contact_count {
            println!("  {p} contacts: {c}");
        }
    }
    if !cmp.dt_sweep.is_empty() {
        println!("  dt sweep (physics step → max |Δp| from the ideal plant, observed order):");
        for p in &cmp.dt_sweep {
            println!(
                "    dt = {:<10} max |Δp| = {:.3e} m{}",
                p.dt_secs,
                p.max_position_deviation_m,
                p.observed_order
                    .map_or(String::new(), |o| format!("   order {o:.2}"))
            );
        }
    }
    let mut wrote = vec![json.display().to_string(), csv.display().to_string()];
    wrote.extend(plants[2..].iter().map(|p| {
        dir.join(format!("comparison_{p}.csv"))
            .display()
            .to_string()
    }));
    println!("wrote {}", wrote.join(", "));
    no_viewer.map_or(Ok(()), Err)
}

/// Creates the `--plots` folder and checks that it takes files, before any run: a folder
/// that cannot hold the figures is bad input, said at once rather than after the run.
fn check_plots_dir(v: &ViewArgs) -> Result<(), Failure> {
    let Some(dir) = v.plots_dir() else {
        return Ok(());
    };
    let fail = |what: &str, e: std::io::Error| {
        bad_input(format!("--plots {}: {what}: {e}", dir.display()))
    };
    std::fs::create_dir_all(dir).map_err(|e| fail("cannot create the folder", e))?;
    let probe = dir.join(".flotilla-write-test.partial");
    std::fs::write(&probe, b"").map_err(|e| fail("cannot write into the folder", e))?;
    std::fs::remove_file(&probe).map_err(|e| fail("cannot write into the folder", e))?;
    Ok(())
}

fn pb_compare(m: &Model, plants: &[PlantKind]) -> Option<indicatif::ProgressBar> {
    let names: Vec<&str> = plants.iter().map(|p| p.name()).collect();
    progress_bar(
        (plants.len() * m.output_count()) as u64,
        format!(
            "{}: {} plant, {} s each",
            m.name(),
            names.join(" then "),
            m.duration()
        ),
    )
}

/// The output folder: `--out`, or `out/<scenario>/<what>` (the plant, or `compare`), so that
/// runs of one scenario on different plants never share a folder. Created, locked against
/// other writers for as long as the returned lock lives (a second `run` or `compare` into it is
/// refused with exit code 2, before it changes anything), and cleared of an earlier run's
/// outputs.
fn out_dir(
    arg: Option<PathBuf>,
    m: &Model,
    what: &str,
) -> Result<(PathBuf, flotilla::recording::FolderLock), Failure> {
    let dir = arg.unwrap_or_else(|| Path::new("out").join(m.name()).join(what));
    if dir.exists() && !dir.is_dir() {
        return Err(bad_input(format!(
            "--out {}: exists and is not a folder",
            dir.display()
        )));
    }
    std::fs::create_dir_all(&dir).map_err(|e| {
        bad_input(format!(
            "--out {}: cannot create the folder: {e}",
            dir.display()
        ))
    })?;
    // busy or not lockable: refused before anything is written, as a folder that cannot be
    // created is
    let lock =
        flotilla::recording::lock_folder(&dir).map_err(|e| bad_input(format!("--out {e}")))?;
    clear_outputs(&dir)?;
    Ok((dir, lock))
}

/// The files a run or comparison writes into its folder.
const OUTPUT_FILES: [&str; 4] = [
    "trajectory.csv",
    "metrics.json",
    "comparison.json",
    "comparison.csv",
];

/// The figures a run or comparison writes into its `plots/` folder (as PNG; SVG alike).
const FIGURES: [&str; 5] = [
    flotilla::plots::FIGURE1_FILE,
    flotilla::plots::FIGURE2_FILE,
    flotilla::plots::FIGURE3_FILE,
    flotilla::plots::PARAMETERS_FILE,
    DEVIATION_FILE,
];

/// The figure of `compare`'s deviation between the plants.
const DEVIATION_FILE: &str = "deviation.png";

/// Removes an earlier run's outputs (and any `.partial` file left by a killed one) from `dir`,
/// and the figures it drew into `dir/plots/`, so that the folder never mixes the files of two
/// runs; other files are left alone.
fn clear_outputs(dir: &Path) -> Result<(), Failure> {
    let plots = dir.join(PLOTS_SUBDIR);
    if plots.is_dir() {
        for name in FIGURES {
            for ext in ["png", "svg"] {
                let f = plots.join(name).with_extension(ext);
                if f.is_file() {
                    std::fs::remove_file(&f).map_err(|e| Failure {
                        code: 1,
                        message: format!(
                            "--out {}: cannot replace the earlier run's {}: {e}",
                            dir.display(),
                            f.display()
                        ),
                    })?;
                }
            }
        }
    }
    let entries = std::fs::read_dir(dir).map_err(|e| {
        bad_input(format!(
            "--out {}: cannot read the folder: {e}",
            dir.display()
        ))
    })?;
    for entry in entries.flatten() {
        let name = entry.file_name();
        let name = name.to_string_lossy();
        let ours = OUTPUT_FILES.contains(&name.as_ref())
            || OUTPUT_FILES
                .iter()
                .any(|f| name.starts_with(f) && name.ends_with(".partial"));
        if ours && entry.path().is_file() {
            std::fs::remove_file(entry.path()).map_err(|e| Failure {
                code: 1,
                message: format!(
                    "--out {}: cannot replace the earlier run's {name}: {e}",
                    dir.display()
                ),
            })?;
        }
    }
    Ok(())
}

fn cmd_run(a: RunArgs) -> Result<(), Failure> {
    let ov = Overrides {
        duration_secs: a.duration,
        dt_secs: a.dt,
        dt_is_physics: a.plant == PlantKind::Physics,
        integrator: a.integrator.integrator,
        rtol: a.integrator.rtol,
        atol: a.integrator.atol,
        ..Default::default()
    };
    let m = load_setting(&a.scenario, ov, &a.set)?;
    a.plant.check(&m).map_err(|e| bad_input(e.to_string()))?;
    if let Some(list) = &a.record_robots {
        if let Some(&bad) = list.iter().find(|&&i| i >= m.len()) {
            return Err(bad_input(format!(
                "--record-robots: robot {bad} does not exist (the scenario has {} robots)",
                m.len()
            )));
        }
        let mut seen = std::collections::BTreeSet::new();
        if let Some(&twice) = list.iter().find(|&&i| !seen.insert(i)) {
            return Err(bad_input(format!(
                "--record-robots: robot {twice} is listed twice; give each robot once"
            )));
        }
    }
    let mut a = a;
    // held until the run's files are written
    let (dir, _lock) = out_dir(a.out.take(), &m, a.plant.name())?;
    a.view.resolve_plots(&dir);
    let filter = RecordFilter {
        every: a.record_every,
        robots: a.record_robots,
    };
    check_plots_dir(&a.view)?;
    #[cfg(feature = "rerun")]
    let (viewer, no_viewer) = open_viewer(&a.view, || flotilla::viewer::Layout::run(&m))?;
    #[cfg(not(feature = "rerun"))]
    let (viewer, no_viewer) = open_viewer(&a.view, || ())?;
    let mut mem = a
        .view
        .plots_dir()
        .map(|_| flotilla::recording::MemoryObserver::default());
    let pb = progress_bar(
        m.output_count() as u64,
        format!(
            "{}: {} s on the {:?} plant",
            m.name(),
            m.duration(),
            a.plant
        )
        .to_lowercase(),
    );
    let files = {
        let mut extra: Vec<&mut dyn flotilla::sim::Observer> = Vec::new();
        #[cfg(feature = "rerun")]
        let mut rr = viewer.as_ref().map(|v| v.observer(&m, "", false));
        #[cfg(feature = "rerun")]
        if let Some(o) = rr.as_mut() {
            extra.push(o);
        }
        if let Some(o) = mem.as_mut() {
            extra.push(o);
        }
        flotilla::app::run_to_dir(
            &m,
            a.plant,
            &dir,
            filter,
            &mut extra,
            RunOptions {
                progress: ticks(&pb),
                ..Default::default()
            },
        )
        .map_err(|e| Failure {
            code: 1,
            message: format!("writing to {}: {e}", dir.display()),
        })?
    };
    if let Some(pb) = pb {
        pb.finish_and_clear();
    }
    #[cfg(feature = "rerun")]
    if let Some(v) = viewer {
        finish_viewer(v, &a.view)?;
    }
    #[cfg(not(feature = "rerun"))]
    let _ = viewer;
    if let (Some(dir), Some(mem)) = (a.view.plots_dir(), &mem) {
        let written = flotilla::plots::write_run_plots_as(&m, mem, dir, a.view.plots_format)
            .map_err(|e| Failure {
                code: 1,
                message: format!("plots: {e}"),
            })?;
        println!("wrote {} plots into {}", written.len(), dir.display());
    }
    if !a.quiet {
        print_summary(&m, &files.result.metrics);
        println!(
            "wrote {} and {}",
            files.trajectory.display(),
            files.metrics.display()
        );
    }
    match files.result.error {
        Some(e) => Err(Failure {
            code: 1,
            message: format!(
                "the run stopped early: {e}; the files hold everything up to that point"
            ),
        }),
        None => no_viewer.map_or(Ok(()), Err),
    }
}

fn print_summary(m: &Model, r: &Metrics) {
    let rt = if r.wall_time_secs > 0.0 {
        r.t_end_secs / r.wall_time_secs
    } else {
        f64::INFINITY
    };
    let how = match &r.integrator {
        Some(i) => format!(
            "{}, rtol = {:e}, atol = {:e}: {} steps ({} rejected), {} evaluations, steps {:.3e} to {:.3e} s",
            i.method,
            i.rtol,
            i.atol,
            i.accepted_steps,
            i.rejected_steps,
            i.evaluations,
            i.min_step_secs,
            i.max_step_secs
        ),
        None => format!("dt = {} s", r.dt_secs),
    };
    println!(
        "{} on the {} plant: {} s simulated in {:.2} s ({:.0}× real time), {how}",
        m.name(),
        r.plant,
        r.t_end_secs,
        r.wall_time_secs,
        rt
    );
    println!(
        "  {:<8} {:<6} {:>18} {:>26}",
        "leader", "robot", "tracking error [m]", "max, last quarter [m]"
    );
    for (k, &robot) in r.leader_robots.iter().enumerate() {
        println!(
            "  {:<8} {:<6} {:>18.6} {:>26.6}",
            // numbered from 0, as robots, edges, the viewer and metrics.json number them
            k,
            robot,
            r.tracking_error_final[k],
            r.tracking_error_max_last_quarter[k]
        );
    }
    println!(
        "  formation error, max over edges in the last quarter: {:.6} m",
        r.formation_error_max_abs_last_quarter
    );
    if let Some(o) = r.orientation_error_final {
        println!(
            "  orientation error at the end: {o:.6} rad ({:.3}°)",
            o.to_degrees()
        );
    }
    let contacts = match r.contact_count {
        Some(c) => format!(", {c} contact(s)"),
        None => String::new(),
    };
    if m.len() < 2 {
        println!("  one robot: no distance between robots{contacts}");
    } else {
        println!(
            "  min centre distance {:.4} m, min shape clearance {:.4} m (negative: overlap){contacts}",
            r.min_center_distance, r.min_clearance,
        );
    }
    if let Some(oc) = r.min_obstacle_clearance {
        println!("  min clearance to obstacles {oc:.4} m");
    }
    if let Some(p) = &r.plant_figures {
        let slip = match p.get("slip_distance_m") {
            Some(flotilla::plant::Figure::Value(v)) => v,
            _ => 0.0,
        };
        let sat = match p.get("saturated_steps") {
            Some(flotilla::plant::Figure::Count(c)) => c,
            _ => 0,
        };
        if slip > 0.0 || sat > 0 {
            println!(
                "  wheel slip {slip:.3e} m sideways, {sat} physics steps with saturated traction"
            );
        }
    }
    println!(
        "  max |θ̂| = {:.4} (bound M_θ = {})",
        r.theta_norm_max, r.theta_bound
    );
    if !r.status.is_completed() {
        println!("  status: {}", r.status);
    }
}
