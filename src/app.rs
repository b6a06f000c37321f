//! Jobs built from the pieces: run a scenario into a folder, compare the two plants. The
//! command-line tool and the examples both call these.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::recording::{CsvObserver, MemoryObserver, RecordFilter, write_json};
use crate::scenario::{Integrator, Model, Overrides, ScenarioError};
use crate::sim::{self, Observer, PlantKind, RunOptions, RunResult};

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
    // a stopped run keeps every row it wrote; a write that failed (a full disk) keeps nothing
    let trajectory = csv
        .finish()
        .map_err(|e| std::io::Error::new(e.kind(), format!("trajectory.csv: {e}")))?
        .unwrap_or_else(|| dir.join("trajectory.csv"));
    let metrics = dir.join("metrics.json");
    write_json(&metrics, &result.metrics)?;
    Ok(RunFiles {
        result,
        trajectory,
        metrics,
    })
}

/// [`run_to_dir`] with robot `i` running `laws[i]` ([`sim::run_with_laws`]): the laws' own
/// state goes into `trajectory.csv` under its names.
pub fn run_laws_to_dir<L: crate::control::FormationLaw>(
    model: &Model,
    laws: &[L],
    plant: PlantKind,
    dir: &Path,
    extra: &mut [&mut dyn Observer],
    opts: RunOptions,
) -> std::io::Result<RunFiles> {
    run_plant_to_dir(
        model,
        laws,
        |robots| plant.build(model, robots),
        dir,
        extra,
        opts,
    )
}

/// [`run_laws_to_dir`] on any plant, built by `build` from the robots ([`sim::run_plant`]):
/// a plant written outside the crate gets the same `trajectory.csv` and `metrics.json`.
pub fn run_plant_to_dir<L, P, B>(
    model: &Model,
    laws: &[L],
    build: B,
    dir: &Path,
    extra: &mut [&mut dyn Observer],
    opts: RunOptions,
) -> std::io::Result<RunFiles>
where
    L: crate::control::FormationLaw,
    P: crate::plant::Plant,
    B: FnOnce(crate::plant::Robots<'_>) -> P,
{
    std::fs::create_dir_all(dir)?;
    let layout = sim::Controllers::with_laws(model, laws).layout().clone();
    let mut csv = CsvObserver::create_for_laws(dir, model, RecordFilter::default(), &layout)?;
    let result = {
        let mut obs: Vec<&mut dyn Observer> = Vec::with_capacity(extra.len() + 1);
        obs.push(&mut csv);
        for o in extra.iter_mut() {
            obs.push(&mut **o);
        }
        sim::run_plant(model, laws, build, &mut obs, opts)
    };
    let trajectory = csv.finish()?.unwrap_or_else(|| dir.join("trajectory.csv"));
    let metrics = dir.join("metrics.json");
    write_json(&metrics, &result.metrics)?;
    Ok(RunFiles {
        result,
        trajectory,
        metrics,
    })
}

/// Ideal-vs-physics deviation of one robot.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct RobotDeviation {
    /// Robot index.
    pub robot: usize,
    /// Largest position deviation over the output samples, m.
    pub max_position_deviation_m: f64,
    /// Root mean square of the position deviation over the output samples, m.
    pub rms_position_deviation_m: f64,
    /// Largest heading deviation, rad (0 for point masses).
    pub max_heading_deviation_rad: f64,
}

/// One physics step of a `--dt-sweep`.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SweepPoint {
    /// Physics step, s.
    pub dt_secs: f64,
    /// Largest position deviation from the ideal plant over all robots and samples, m.
    pub max_position_deviation_m: f64,
    /// `log2(e(2h) / e(h))` against the previous (twice as large) step.
    pub observed_order: Option<f64>,
}

/// A compared plant's deviation from the reference plant (the first of
/// [`CompareOptions::plants`]).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct PlantDeviation {
    /// The plant compared.
    pub plant: String,
    /// Per robot.
    pub robots: Vec<RobotDeviation>,
    /// Largest position deviation over robots, m.
    pub max_position_deviation_m: f64,
}

/// True for the default plants of `compare`, which `comparison.json` does not list.
fn default_plants(p: &[String]) -> bool {
    p == ["ideal", "physics"]
}

/// The content of `comparison.json`. The first plant is the reference; `robots` and
/// `max_position_deviation_m` are the second plant's deviation from it, `others` those of any
/// further plants.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
#[non_exhaustive]
pub struct Comparison {
    /// Scenario name.
    pub scenario: String,
    /// The plants, reference first (left out for the default `ideal`, `physics`).
    #[serde(skip_serializing_if = "default_plants")]
    pub plants: Vec<String>,
    /// Each plant's step, as `<plant>_dt_secs`, s.
    #[serde(flatten)]
    pub steps: BTreeMap<String, f64>,
    /// The second plant's deviation from the first, per robot.
    pub robots: Vec<RobotDeviation>,
    /// Largest position deviation over robots, m.
    pub max_position_deviation_m: f64,
    /// Further plants' deviations from the first.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub others: Vec<PlantDeviation>,
    /// Metrics of each plant's run, under the plant's name.
    #[serde(flatten)]
    pub metrics: BTreeMap<String, crate::metrics::Metrics>,
    /// The `--dt-sweep`, if asked for.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub dt_sweep: Vec<SweepPoint>,
}

impl Comparison {
    /// The metrics of `plant`'s run, if it was compared.
    pub fn metrics_of(&self, plant: PlantKind) -> Option<&crate::metrics::Metrics> {
        self.metrics.get(plant.name())
    }
}

/// One row of `comparison.csv`: `(t, robot, position deviation m, heading deviation rad)`.
pub type DeviationRow = (f64, usize, f64, f64);

/// Position and heading deviation between two recordings of the same scenario, sample by
/// sample: `(per-robot summary, rows of (t, robot, position deviation, heading deviation))`.
pub fn deviation(
    a: &MemoryObserver,
    b: &MemoryObserver,
) -> (Vec<RobotDeviation>, Vec<DeviationRow>) {
    let n = a.robots.first().map_or(0, Vec::len);
    let samples = a.t.len().min(b.t.len());
    let mut rows = Vec::with_capacity(samples * n);
    let mut sum = vec![(0.0f64, 0.0f64, 0.0f64); n];
    for k in 0..samples {
        for (i, s) in sum.iter_mut().enumerate() {
            let (ra, rb) = (&a.robots[k][i], &b.robots[k][i]);
            let dp = (ra.position - rb.position).norm();
            let dpsi = ra.heading - rb.heading;
            let dpsi = (dpsi + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI)
                - std::f64::consts::PI;
            rows.push((a.t[k], i, dp, dpsi.abs()));
            s.0 = s.0.max(dp);
            s.1 += dp * dp;
            s.2 = s.2.max(dpsi.abs());
        }
    }
    let per = sum
        .iter()
        .enumerate()
        .map(|(i, &(mx, sq, mh))| RobotDeviation {
            robot: i,
            max_position_deviation_m: mx,
            rms_position_deviation_m: (sq / samples.max(1) as f64).sqrt(),
            max_heading_deviation_rad: mh,
        })
        .collect();
    (per, rows)
}

/// Options of [`compare`].
#[derive(Default)]
pub struct CompareOptions {
    /// The plants to run, the reference first (at least two, each once); empty: ideal and
    /// physics.
    pub plants: Vec<PlantKind>,
    /// Run the physics plant at 4h, 2h, h and h/2 too ([`DT_SWEEP_FACTORS`]), and report the
    /// observed order (needs the physics plant among `plants`, not as the reference).
    pub dt_sweep: bool,
    /// Extra observers of a plant's run (e.g. the viewer's).
    pub observers: Vec<(PlantKind, Box<dyn Observer>)>,
    /// Progress bar (one tick per output sample of each run).
    pub progress: Option<sim::Progress>,
    /// Raised by another thread (a Ctrl-C): the run under way stops after its current step and
    /// the comparison ends with its [`RunError::Interrupted`](sim::RunError::Interrupted).
    pub stop: Option<sim::StopFlag>,
}

/// Everything a comparison produced.
#[non_exhaustive]
pub struct CompareResult {
    /// The summary (`comparison.json`).
    pub comparison: Comparison,
    /// Each plant's samples, reference first.
    pub runs: Vec<(PlantKind, MemoryObserver)>,
    /// The second plant's deviation from the first: `(t, robot, position deviation, heading
    /// deviation)` rows (`comparison.csv`).
    pub rows: Vec<DeviationRow>,
    /// Further plants' rows (`comparison_<plant>.csv`).
    pub other_rows: Vec<(PlantKind, Vec<DeviationRow>)>,
}

impl CompareResult {
    /// The samples of `plant`'s run, if it was compared.
    pub fn samples(&self, plant: PlantKind) -> Option<&MemoryObserver> {
        self.runs.iter().find(|(p, _)| *p == plant).map(|(_, m)| m)
    }

    /// The reference plant and its samples.
    pub fn reference(&self) -> (PlantKind, &MemoryObserver) {
        (self.runs[0].0, &self.runs[0].1)
    }

    /// The second plant (the first compared with the reference) and its samples.
    pub fn compared(&self) -> (PlantKind, &MemoryObserver) {
        (self.runs[1].0, &self.runs[1].1)
    }
}

/// Loosest `rtol` and `atol` of `compare`'s ideal run with an error-controlled integrator.
///
/// The ideal run is the reference the physics plant is measured against, so its own error must
/// be negligible next to the deviation reported. At 1e-9 DOP853's deviation from a run at
/// rtol 1e-12 is below 1e-9 m on `paper_circle` (README, "Error-controlled integration"),
/// under 0.01% of the 8.2e-5 m physics deviation at the scenario's 1 ms physics step and under
/// 0.1% of it at the finest step of `--dt-sweep`; `tests/it/ode.rs` checks that the deviation
/// reported is the RK4 comparison's to 0.1%.
pub const COMPARE_MAX_TOL: f64 = 1e-9;

/// `model` with its error-controlled integrator (if any) tightened to [`COMPARE_MAX_TOL`]
/// (both tolerances at most that), through [`Model::with_overrides`]; `model` itself when
/// nothing needs tightening (RK4, or tolerances already as tight).
pub fn reference_model(model: &Model) -> Result<Cow<'_, Model>, ScenarioError> {
    match model.integrator() {
        Integrator::Embedded { tol, .. }
            if tol.rtol > COMPARE_MAX_TOL || tol.atol > COMPARE_MAX_TOL =>
        {
            let capped = model.with_overrides(&Overrides {
                max_tolerance: Some(COMPARE_MAX_TOL),
                ..Default::default()
            })?;
            Ok(Cow::Owned(capped))
        }
        _ => Ok(Cow::Borrowed(model)),
    }
}

/// The factors of the physics step that `--dt-sweep` runs: 4h, 2h, h and h/2.
pub const DT_SWEEP_FACTORS: [f64; 4] = [4.0, 2.0, 1.0, 0.5];

/// Why a comparison did not finish.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum CompareError {
    /// A step of `--dt-sweep` is one that `run` refuses; nothing was run.
    #[error(
        "--dt-sweep: the physics step {dt_secs} s ({factor} × {base_secs} s) is refused, as `flotilla run --plant physics` refuses it: {error}"
    )]
    SweepStep {
        /// The refused physics step, s.
        dt_secs: f64,
        /// Its factor of the scenario's physics step.
        factor: f64,
        /// The scenario's physics step, s.
        base_secs: f64,
        /// The validator's refusal.
        error: ScenarioError,
    },
    /// The scenario with the reference run's tolerances is refused (not expected: the cap
    /// lies in every tolerance's range).
    #[error("the ideal reference run: {0}")]
    Reference(ScenarioError),
    /// A plant asked for cannot run the scenario in the step budget ([`PlantKind::check`]);
    /// nothing was run.
    #[error("{0}")]
    Refused(ScenarioError),
    /// The plants asked for cannot be compared: fewer than two, one twice, or a `--dt-sweep`
    /// without the physics plant after the reference.
    #[error("{0}")]
    Plants(String),
    /// A run stopped.
    #[error("the comparison stopped: {0}")]
    Run(#[from] crate::sim::RunError),
}

/// The models of a `--dt-sweep` (the physics step scaled by [`DT_SWEEP_FACTORS`], the control
/// period with it), each validated as `run` validates its scenario; the first step `run`
/// would refuse refuses the sweep.
pub fn sweep_models(model: &Model) -> Result<Vec<Model>, CompareError> {
    DT_SWEEP_FACTORS
        .iter()
        .map(|&factor| {
            model
                .with_overrides(&Overrides {
                    physics_step_factor: Some(factor),
                    ..Default::default()
                })
                .and_then(|m| PlantKind::Physics.check(&m).map(|()| m))
                .map_err(|error| CompareError::SweepStep {
                    dt_secs: model.physics().dt * factor,
                    factor,
                    base_secs: model.physics().dt,
                    error,
                })
        })
        .collect()
}

/// The plants `compare` runs when none are named: the ideal and the physics plant.
pub const DEFAULT_COMPARE_PLANTS: [PlantKind; 2] = [PlantKind::Ideal, PlantKind::Physics];

/// The step a plant of the crate takes on `model`, s.
fn plant_step(model: &Model, plant: PlantKind) -> f64 {
    match plant {
        PlantKind::Physics => model.physics().dt,
        _ => model.dt(),
    }
}

/// The plants of `opts`, checked: at least two, none twice, the sweep's physics plant after
/// the reference.
pub fn compare_plants(
    plants: &[PlantKind],
    dt_sweep: bool,
) -> Result<Vec<PlantKind>, CompareError> {
    let plants = if plants.is_empty() {
        DEFAULT_COMPARE_PLANTS.to_vec()
    } else {
        plants.to_vec()
    };
    if plants.len() < 2 {
        return Err(CompareError::Plants(format!(
            "--plants {}: a comparison needs at least two plants (the first is the reference)",
            names(&plants)
        )));
    }
    if let Some(twice) = plants
        .iter()
        .enumerate()
        .find_map(|(k, p)| plants[..k].contains(p).then_some(p))
    {
        return Err(CompareError::Plants(format!(
            "--plants {}: the {twice} plant is named twice; name each plant once",
            names(&plants)
        )));
    }
    if dt_sweep && !plants[1..].contains(&PlantKind::Physics) {
        return Err(CompareError::Plants(format!(
            "--dt-sweep sweeps the physics plant's step against the reference plant, and --plants {} has no physics plant after the reference",
            names(&plants)
        )));
    }
    Ok(plants)
}

fn names(plants: &[PlantKind]) -> String {
    plants
        .iter()
        .map(|p| p.name())
        .collect::<Vec<_>>()
        .join(",")
}

/// Runs `model` on each of `opts.plants` (default: ideal and physics) and compares every plant
/// with the first. An ideal run uses the scenario's RK4 step, or its error-controlled
/// integrator at tolerances no looser than [`COMPARE_MAX_TOL`]. With `dt_sweep`, every step of
/// the sweep is validated before anything runs. Writes nothing.
///
/// ```
/// use flotilla::app::{CompareOptions, compare};
/// use flotilla::sim::PlantKind;
/// let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scenarios/paper_circle.toml");
/// let model = flotilla::load(&path, flotilla::Overrides { duration_secs: Some(5.0), ..Default::default() })?;
/// let opts = CompareOptions { plants: vec![PlantKind::Ideal, PlantKind::Physics], ..Default::default() };
/// let c = compare(&model, opts)?;
/// // Rapier's bodies follow the ideal model's ODE to a tenth of a millimetre (README, "Ideal vs physics")
/// assert!(c.comparison.max_position_deviation_m < 1e-4, "{}", c.comparison.max_position_deviation_m);
/// assert_eq!(c.samples(PlantKind::Physics).map(|m| m.t.len()), Some(model.output_count() + 1));
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn compare(model: &Model, mut opts: CompareOptions) -> Result<CompareResult, CompareError> {
    let plants = compare_plants(&opts.plants, opts.dt_sweep)?;
    for plant in &plants {
        plant.check(model).map_err(CompareError::Refused)?;
    }
    let reference = reference_model(model).map_err(CompareError::Reference)?;
    let sweep_models = if opts.dt_sweep {
        sweep_models(model)?
    } else {
        Vec::new()
    };
    let mut runs = Vec::with_capacity(plants.len());
    let mut metrics = BTreeMap::new();
    let mut steps = BTreeMap::new();
    for &plant in &plants {
        let mut mem = MemoryObserver::default();
        let mut obs: Vec<&mut dyn Observer> = vec![&mut mem];
        obs.extend(
            opts.observers
                .iter_mut()
                .filter(|(p, _)| *p == plant)
                .map(|(_, o)| &mut **o as &mut dyn Observer),
        );
        let run_model: &Model = if plant == PlantKind::Ideal {
            &reference
        } else {
            model
        };
        let r = sim::run(
            run_model,
            plant,
            &mut obs,
            RunOptions {
                progress: opts.progress.clone(),
                stop: opts.stop.clone(),
                ..Default::default()
            },
        );
        if let Some(e) = r.error {
            return Err(e.into());
        }
        steps.insert(
            format!("{}_dt_secs", plant.name()),
            plant_step(model, plant),
        );
        metrics.insert(plant.name().to_string(), r.metrics);
        runs.push((plant, mem));
    }
    let reference_run = &runs[0].1;
    let (robots, rows) = deviation(reference_run, &runs[1].1);
    let max_of = |per: &[RobotDeviation]| {
        per.iter()
            .map(|r| r.max_position_deviation_m)
            .fold(0.0, f64::max)
    };
    let max_dev = max_of(&robots);
    let mut others = Vec::new();
    let mut other_rows = Vec::new();
    for (plant, mem) in &runs[2..] {
        let (per, rows) = deviation(reference_run, mem);
        others.push(PlantDeviation {
            plant: plant.name().to_string(),
            max_position_deviation_m: max_of(&per),
            robots: per,
        });
        other_rows.push((*plant, rows));
    }
    let mut sweep = Vec::with_capacity(sweep_models.len());
    let mut prev: Option<f64> = None;
    for m in &sweep_models {
        let mut rec = MemoryObserver::default();
        let r = sim::run(
            m,
            PlantKind::Physics,
            &mut [&mut rec],
            RunOptions {
                stop: opts.stop.clone(),
                ..Default::default()
            },
        );
        if let Some(e) = r.error {
            return Err(e.into());
        }
        let (per, _) = deviation(reference_run, &rec);
        let e = max_of(&per);
        sweep.push(SweepPoint {
            dt_secs: m.physics().dt,
            max_position_deviation_m: e,
            observed_order: prev.map(|p| (p / e).log2()),
        });
        prev = Some(e);
    }
    Ok(CompareResult {
        comparison: Comparison {
            scenario: model.name().to_string(),
            plants: plants.iter().map(|p| p.name().to_string()).collect(),
            steps,
            robots,
            max_position_deviation_m: max_dev,
            others,
            metrics,
            dt_sweep: sweep,
        },
        runs,
        rows,
        other_rows,
    })
}

/// Writes `comparison.json` and `comparison.csv` into `dir`.
pub fn write_comparison(dir: &Path, c: &CompareResult) -> std::io::Result<(PathBuf, PathBuf)> {
    use std::fmt::Write as _;
    std::fs::create_dir_all(dir)?;
    let json = dir.join("comparison.json");
    write_json(&json, &c.comparison)?;
    let mut text = String::from("t,robot,position_deviation_m,heading_deviation_rad\n");
    for (t, i, dp, dh) in &c.rows {
        let _ = writeln!(text, "{t},{i},{dp},{dh}");
    }
    let csv = dir.join("comparison.csv");
    crate::recording::write_atomic(&csv, text.as_bytes())?;
    for (plant, rows) in &c.other_rows {
        let mut text = String::from("t,robot,position_deviation_m,heading_deviation_rad\n");
        for (t, i, dp, dh) in rows {
            let _ = writeln!(text, "{t},{i},{dp},{dh}");
        }
        let path = dir.join(format!("comparison_{}.csv", plant.name()));
        crate::recording::write_atomic(&path, text.as_bytes())?;
    }
    Ok((json, csv))
}
