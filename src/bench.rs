//! `flotilla bench`: the cost of one plant step against a bare Rapier world, as a table.
//!
//! For each robot count `N` (3: the paper scenario; otherwise a square lattice of the paper's
//! unicycles, 4-neighbour graph at 0.5 m, two leaders on a slow circle) it measures, in one
//! process and with the repetitions of the cases interleaved so that machine noise hits all of
//! them alike:
//!
//! * **ideal**: one RK4 step of the closed loop (four controller evaluations);
//! * **physics**: one physics-plant step, sensing, controller, wheel forces, Rapier step,
//!   constraint and contact tracking included (one control period when the controller runs
//!   every step, as here);
//! * **concurrent**: the physics step with `physics.concurrent_control`: the controllers
//!   compute the next period's commands on a second rayon worker while Rapier steps;
//! * **plant only**: the same physics step with the controllers' last commands held (no
//!   controller evaluation): what the plant itself adds to Rapier;
//! * **bare**: a Rapier world with the same bodies and colliders and no controller: one force
//!   along the heading and one projection of the velocity per body, as in `benches/plants.rs`;
//! * **metrics**: the every-step metrics of a run (`MetricsAccumulator::observe_step`).
//!
//! Each figure is the median over the repetitions of the mean step time within a repetition;
//! `physics/bare` and `plant/bare` are the medians of the per-repetition ratios. Peak memory is the process's
//! resident high-water mark (`VmHWM`) while the row ran (all its worlds together), reset before
//! each `N` where the kernel allows it.
//!
//! The CLI wiring is `flotilla bench [--sizes 3,100,1000,10000] [--reps 9] [--rep-secs 0.05]`:
//! `println!("{}", run_bench(&opts)?)`.

use std::fmt;
use std::time::Instant;

use nalgebra::Vector2;

use crate::adaptation::Theta;
use crate::control::Command;
use crate::metrics::MetricsAccumulator;
use crate::plant::physics::BareWorld;
use crate::plant::{IdealPlant, PhysicsConfig, PhysicsPlant, Plant, RobotState};
use crate::scenario::Overrides;
use crate::scenario::{self, Model};
use crate::sim::{self, Controllers};

/// The paper scenario, built in so that the benchmark runs from any directory.
const PAPER_CIRCLE: &str = include_str!("../assets/scenarios/paper_circle.toml");

/// What `flotilla bench` measures (the CLI's flags of the same names).
#[derive(Debug, Clone, PartialEq)]
pub struct BenchOptions {
    /// Robot counts (3 is the paper scenario, the others lattices).
    pub sizes: Vec<usize>,
    /// Interleaved repetitions of every case; the table shows medians.
    pub reps: usize,
    /// Wall time of one repetition of one case, s.
    pub rep_secs: f64,
}

impl Default for BenchOptions {
    fn default() -> Self {
        Self {
            sizes: vec![3, 100, 1000, 10000],
            reps: 9,
            rep_secs: 0.05,
        }
    }
}

/// One robot count.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchRow {
    /// Number of robots.
    pub robots: usize,
    /// Scenario measured.
    pub scenario: String,
    /// One RK4 step of the ideal plant, s.
    pub ideal_step_secs: f64,
    /// One physics-plant step (controller included), s.
    pub physics_step_secs: f64,
    /// One step of the bare Rapier world, s.
    pub bare_step_secs: f64,
    /// Median of the per-repetition ratios physics / bare.
    pub physics_over_bare: f64,
    /// One physics-plant step with `physics.concurrent_control` (the next commands computed
    /// while Rapier steps), s.
    pub concurrent_step_secs: f64,
    /// Median of the per-repetition ratios concurrent / bare.
    pub concurrent_over_bare: f64,
    /// One physics-plant step with the commands held (no controller evaluation), s.
    pub plant_step_secs: f64,
    /// Median of the per-repetition ratios plant only / bare.
    pub plant_over_bare: f64,
    /// The every-step metrics of a run, per step, s.
    pub metrics_step_secs: f64,
    /// Steps per repetition: ideal, physics, plant only, bare, metrics, concurrent.
    pub steps_per_rep: [usize; 6],
    /// Peak resident memory while this row ran, bytes (`None` if unknown).
    pub peak_rss_bytes: Option<u64>,
}

/// The table `flotilla bench` prints.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchTable {
    /// One row per robot count.
    pub rows: Vec<BenchRow>,
    /// Repetitions per case.
    pub reps: usize,
    /// Target wall time of one repetition, s.
    pub rep_secs: f64,
    /// Whether the peak memory was reset before each row (else it is the process's peak so far).
    pub peak_reset: bool,
    /// Threads that evaluated the laws (rayon's pool; the laws run in parallel from
    /// [`crate::sim::PARALLEL_MIN_ROBOTS`] robots).
    pub threads: usize,
}

/// Runs the benchmark.
pub fn run_bench(opts: &BenchOptions) -> Result<BenchTable, String> {
    if opts.sizes.is_empty() {
        return Err("--sizes: give at least one robot count".into());
    }
    if let Some(&n) = opts.sizes.iter().find(|&&n| n < 2) {
        return Err(format!(
            "--sizes: {n} robots; the benchmark needs at least 2"
        ));
    }
    if opts.reps == 0 {
        return Err("--reps: must be at least 1".into());
    }
    if !(opts.rep_secs.is_finite() && opts.rep_secs > 0.0) {
        return Err(format!(
            "--rep-secs: is {}; it must be a positive number of seconds",
            opts.rep_secs
        ));
    }
    let mut rows = Vec::with_capacity(opts.sizes.len());
    let mut peak_reset = true;
    for &n in &opts.sizes {
        peak_reset &= reset_peak_rss();
        let model = bench_model(n)?;
        rows.push(measure(&model, opts));
    }
    Ok(BenchTable {
        rows,
        reps: opts.reps,
        rep_secs: opts.rep_secs,
        peak_reset,
        threads: rayon::current_num_threads(),
    })
}

/// The model measured for `n` robots: the paper scenario for 3, a lattice otherwise.
pub fn bench_model(n: usize) -> Result<Model, String> {
    if n == 3 {
        scenario::parse(
            PAPER_CIRCLE,
            std::path::Path::new("paper_circle.toml"),
            Overrides::default(),
        )
        .map_err(|e| e.to_string())
    } else {
        scenario::lattice(n).map_err(|e| e.to_string())
    }
}

/// The physics plant with its controllers, stepped as `sim::run` does.
struct PhysicsCase<'m> {
    plant: PhysicsPlant,
    ctrl: Controllers<'m>,
    cmds: Vec<Command>,
}

impl<'m> PhysicsCase<'m> {
    fn new(m: &'m Model) -> Self {
        Self {
            plant: sim::physics_plant(m),
            ctrl: Controllers::new(m),
            cmds: vec![Command::default(); m.len()],
        }
    }

    fn step(&mut self) {
        let _ = self.plant.step(&mut self.ctrl);
    }

    /// The same step with the last commands held: no controller evaluation.
    fn step_plant_only(&mut self) {
        let cmds = &self.cmds;
        // controls that hold the commands and do not adapt (a closure is a `Control`)
        let mut held = |_: f64,
                        _: &[RobotState],
                        _: &[Vector2<f64>],
                        _: &[Theta],
                        forces: &mut [Vector2<f64>],
                        rates: &mut [Theta]| {
            for ((f, r), c) in forces.iter_mut().zip(rates.iter_mut()).zip(cmds) {
                *f = c.force;
                *r = Theta::zeros();
            }
        };
        let _ = self.plant.step(&mut held);
    }
}

/// The ideal plant: one RK4 step of the closed loop, as `sim::run` does.
struct IdealCase<'m> {
    plant: IdealPlant,
    ctrl: Controllers<'m>,
}

impl<'m> IdealCase<'m> {
    fn new(m: &'m Model) -> Self {
        Self {
            plant: sim::ideal_plant(m),
            ctrl: Controllers::new(m),
        }
    }

    fn step(&mut self) {
        let _ = self.plant.step(&mut self.ctrl);
    }
}

/// Mean wall time of `steps` calls of `f`, s.
fn time_steps(steps: usize, mut f: impl FnMut()) -> f64 {
    let t0 = Instant::now();
    for _ in 0..steps {
        f();
    }
    t0.elapsed().as_secs_f64() / steps as f64
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let k = v.len() / 2;
    if v.len() % 2 == 1 {
        v[k]
    } else {
        0.5 * (v[k - 1] + v[k])
    }
}

fn measure(m: &Model, opts: &BenchOptions) -> BenchRow {
    let mut physics = PhysicsCase::new(m);
    // a world of its own: the held commands must not disturb the physics case
    let mut held = PhysicsCase::new(m);
    let mut bare = BareWorld::new(sim::robots_of(m), m.physics().dt);
    let mut ideal = IdealCase::new(m);
    let mut conc = PhysicsCase::new(m);
    // the same plant with concurrent control (a plant setting, not a change of the scenario)
    let concurrent = PhysicsConfig {
        concurrent_control: true,
        ..m.physics().clone()
    };
    conc.plant = PhysicsPlant::new(&concurrent, sim::robots_of(m), m.obstacles());
    let mut acc = MetricsAccumulator::new(m, "physics", m.physics().dt);
    // the first sample of a run: the every-step metrics start from the output-time figures
    let mut rates = vec![Theta::zeros(); m.len()];
    physics.ctrl.evaluate(
        0.0,
        m.initial(),
        m.theta_hat0(),
        &mut physics.cmds,
        &mut rates,
    );
    acc.observe(0.0, m.initial(), m.theta_hat0(), physics.ctrl.leaders());
    // warm up (caches, buffers, the first contact pairs) and size the repetitions
    let warm = 3usize;
    let size = |t: f64| ((opts.rep_secs / t.max(1e-9)).ceil() as usize).clamp(1, 10_000_000);
    let steps = [
        size(time_steps(warm, || ideal.step())),
        size(time_steps(warm, || physics.step())),
        size(time_steps(warm, || held.step_plant_only())),
        size(time_steps(warm, || bare.step())),
        size(time_steps(warm, || {
            acc.observe_step(
                &physics.plant.state().robots,
                &physics.plant.state().theta_hat,
                None,
            )
        })),
        size(time_steps(warm, || conc.step())),
    ];
    let mut times: [Vec<f64>; 6] = std::array::from_fn(|_| Vec::with_capacity(opts.reps));
    let (mut ratio_physics, mut ratio_plant, mut ratio_conc) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..opts.reps {
        times[0].push(time_steps(steps[0], || ideal.step()));
        let tp = time_steps(steps[1], || physics.step());
        let tb = time_steps(steps[3], || bare.step());
        let tq = time_steps(steps[2], || held.step_plant_only());
        times[1].push(tp);
        times[2].push(tq);
        times[3].push(tb);
        ratio_physics.push(tp / tb);
        ratio_plant.push(tq / tb);
        times[4].push(time_steps(steps[4], || {
            acc.observe_step(
                &physics.plant.state().robots,
                &physics.plant.state().theta_hat,
                None,
            )
        }));
        let tc = time_steps(steps[5], || conc.step());
        times[5].push(tc);
        ratio_conc.push(tc / tb);
    }
    let [ti, tp, tq, tb, tm, tc] = &mut times;
    BenchRow {
        robots: m.len(),
        scenario: m.name().to_string(),
        ideal_step_secs: median(ti),
        physics_step_secs: median(tp),
        bare_step_secs: median(tb),
        physics_over_bare: median(&mut ratio_physics),
        concurrent_step_secs: median(tc),
        concurrent_over_bare: median(&mut ratio_conc),
        plant_step_secs: median(tq),
        plant_over_bare: median(&mut ratio_plant),
        metrics_step_secs: median(tm),
        steps_per_rep: steps,
        peak_rss_bytes: peak_rss_bytes(),
    }
}

/// Resets the process's resident high-water mark to its current size (Linux ≥ 4.0).
fn reset_peak_rss() -> bool {
    std::fs::write("/proc/self/clear_refs", "5").is_ok()
}

/// `VmHWM` of this process, bytes.
fn peak_rss_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: u64 = line
        .trim_start_matches("VmHWM:")
        .trim()
        .trim_end_matches("kB")
        .trim()
        .parse()
        .ok()?;
    Some(kib * 1024)
}

/// A duration in the unit that suits it.
fn duration(secs: f64) -> String {
    if secs >= 1.0 {
        format!("{secs:.2} s")
    } else if secs >= 1e-3 {
        format!("{:.2} ms", secs * 1e3)
    } else if secs >= 1e-6 {
        format!("{:.2} µs", secs * 1e6)
    } else {
        format!("{:.0} ns", secs * 1e9)
    }
}

impl fmt::Display for BenchTable {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "flotilla bench: one plant step, median of {} interleaved repetitions of ~{} s each",
            self.reps, self.rep_secs
        )?;
        writeln!(
            f,
            "  laws evaluated on {} thread(s) from {} robots up (--threads)",
            self.threads,
            crate::sim::PARALLEL_MIN_ROBOTS
        )?;
        for l in [
            "  ideal   = one RK4 step of the closed loop (4 controller evaluations)",
            "  physics = one Rapier step with sensing, controller, wheel forces, constraint, contacts",
            "  concurrent = the same with physics.concurrent_control: the next period's commands
               computed while Rapier steps (one control period of computation delay)",
            "  plant   = the same with the last commands held (no controller evaluation)",
            "  bare    = a Rapier world with the same bodies, no controller (one force, one projection;
            heading from the body's rotation)",
            "  metrics = the every-step metrics of a run (separation, clearance, |θ̂|)",
            "  /robot  = per robot-step; ratios are medians of per-repetition ratios",
        ] {
            writeln!(f, "{l}")?;
        }
        writeln!(f)?;
        let head = [
            "N",
            "ideal/step",
            "/robot",
            "physics/step",
            "/robot",
            "bare/step",
            "/robot",
            "physics/bare",
            "concurrent/bare",
            "plant/bare",
            "metrics/robot",
            "peak RSS",
        ];
        let widths = [6, 11, 9, 13, 9, 11, 9, 13, 16, 11, 14, 10];
        let line = |cells: &[String], f: &mut fmt::Formatter<'_>| -> fmt::Result {
            for (k, (c, w)) in cells.iter().zip(widths).enumerate() {
                let sep = if k == 0 { "" } else { " " };
                write!(f, "{sep}{c:>w$}")?;
            }
            Ok(())
        };
        line(&head.map(String::from), f)?;
        for r in &self.rows {
            writeln!(f)?;
            let per = |t: f64| duration(t / r.robots as f64);
            line(
                &[
                    r.robots.to_string(),
                    duration(r.ideal_step_secs),
                    per(r.ideal_step_secs),
                    duration(r.physics_step_secs),
                    per(r.physics_step_secs),
                    duration(r.bare_step_secs),
                    per(r.bare_step_secs),
                    format!("{:.2}×", r.physics_over_bare),
                    format!("{:.2}×", r.concurrent_over_bare),
                    format!("{:.2}×", r.plant_over_bare),
                    per(r.metrics_step_secs),
                    r.peak_rss_bytes.map_or_else(
                        || "?".into(),
                        |b| format!("{:.1} MiB", b as f64 / (1024.0 * 1024.0)),
                    ),
                ],
                f,
            )?;
        }
        if !self.peak_reset {
            write!(
                f,
                "\n(peak RSS could not be reset between rows: it is the process's peak so far)"
            )?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_small_bench_gives_a_full_table() {
        let t = run_bench(&BenchOptions {
            sizes: vec![3, 4],
            reps: 1,
            rep_secs: 0.001,
        })
        .expect("runs");
        assert_eq!(t.rows.len(), 2);
        assert_eq!(t.rows[0].scenario, "paper_circle");
        assert_eq!(t.rows[1].robots, 4);
        for r in &t.rows {
            assert!(r.physics_step_secs > 0.0 && r.bare_step_secs > 0.0);
            assert!(r.ideal_step_secs > 0.0 && r.plant_step_secs > 0.0);
            assert!(r.physics_over_bare.is_finite() && r.plant_over_bare.is_finite());
        }
        let text = t.to_string();
        assert!(text.contains("physics/bare"), "{text}");
        assert_eq!(
            text.lines().filter(|l| l.contains('×')).count(),
            2,
            "{text}"
        );
        assert!(!text.ends_with('\n'), "println! adds the last newline");
    }

    #[test]
    fn bad_options_are_refused() {
        let bad = |o: BenchOptions| run_bench(&o).expect_err("refused");
        assert!(
            bad(BenchOptions {
                sizes: vec![],
                ..Default::default()
            })
            .contains("--sizes")
        );
        assert!(
            bad(BenchOptions {
                sizes: vec![1],
                ..Default::default()
            })
            .contains("at least 2")
        );
        assert!(
            bad(BenchOptions {
                reps: 0,
                ..Default::default()
            })
            .contains("--reps")
        );
        assert!(
            bad(BenchOptions {
                rep_secs: -1.0,
                ..Default::default()
            })
            .contains("--rep-secs")
        );
    }

    /// The lattice is the scenario of `benches/plants.rs`: one robot per lattice site.
    #[test]
    fn lattice_has_the_asked_robots_and_edges() {
        let m = scenario::lattice(10).expect("lattice");
        assert_eq!(m.len(), 10);
        // side 4: rows of 4, 4, 2 → horizontal 3 + 3 + 1, vertical 4 + 2
        assert_eq!(m.graph().edges().len(), 13);
    }
}
