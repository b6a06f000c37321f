//! The ideal plant's error-controlled integrators (issue 14): the default RK4 path keeps its
//! bytes, the tolerance is met on real scenarios, the projection (16) is crossed without a
//! stall, a run that cannot go on stops with its reason, `compare` keeps an accurate reference,
//! and the settings are validated like every other field.

use flotilla::app::{CompareOptions, compare, deviation, run_to_dir};
use flotilla::plant::{Pair, Tolerance};
use flotilla::recording::MemoryObserver;
use flotilla::recording::RecordFilter;
use flotilla::scenario::file::IntegratorName;
use flotilla::scenario::{self, Integrator, Model, Overrides};
use flotilla::sim::{self, PlantKind, RunError, RunOptions};

fn load(name: &str, duration: Option<f64>) -> Model {
    scenario::load(
        &crate::scenario(name),
        Overrides {
            duration_secs: duration,
            ..Default::default()
        },
    )
    .expect("asset loads")
}

fn dop853(m: &Model, rtol: f64) -> Model {
    m.with_overrides(&Overrides {
        integrator: Some(IntegratorName::Dop853),
        rtol: Some(rtol),
        atol: Some(rtol),
        ..Default::default()
    })
    .expect("a valid tolerance")
}

fn record(m: &Model) -> (MemoryObserver, flotilla::metrics::Metrics) {
    let mut rec = MemoryObserver::default();
    let r = sim::run(m, PlantKind::Ideal, &mut [&mut rec], RunOptions::default());
    assert!(r.error.is_none(), "{}: {:?}", m.name(), r.error);
    (rec, r.metrics)
}

fn max_deviation(a: &MemoryObserver, b: &MemoryObserver) -> f64 {
    assert_eq!(a.t, b.t, "the same output times");
    deviation(a, b)
        .0
        .iter()
        .map(|r| r.max_position_deviation_m)
        .fold(0.0, f64::max)
}

/// FNV-1a, 64 bits: enough to notice that one byte moved.
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// The default `integrator = "rk4"` writes the same bytes as before error control existed:
/// `trajectory.csv` and `metrics.json` (without its wall-clock line) of 20-s runs on both
/// plants, hashed. The hashes are those of the binary built from the commit before issue 14
/// (`flotilla run S --plant P --duration 20`); every one of the 24 shipped scenario/plant runs
/// was also compared whole, before and after (README).
#[test]
fn the_rk4_path_keeps_its_bytes() {
    let expected = [
        (
            "paper_circle",
            PlantKind::Ideal,
            0x0535_8885_c2bb_3f84_u64,
            0xa4c6_ef56_e1fa_75aa_u64,
        ),
        (
            "paper_circle",
            PlantKind::Physics,
            0xac3d_7096_0d4c_8b92,
            0x11ab_f83c_e8e9_2d8e,
        ),
        (
            "holonomic_square",
            PlantKind::Ideal,
            0x5728_c7f0_6a2f_4e52,
            0x4c40_7999_4d6b_0311,
        ),
        (
            "holonomic_square",
            PlantKind::Physics,
            0x4f0f_295d_a385_76d5,
            0xaca6_06fb_fe95_bbd2,
        ),
        (
            "obstacle_course",
            PlantKind::Ideal,
            0x6045_a7d9_88b3_4efd,
            0xd5d3_a714_79e0_14a7,
        ),
        (
            "obstacle_course",
            PlantKind::Physics,
            0x5367_5ef1_9058_2ed2,
            0x5a16_34a5_5bec_f34f,
        ),
    ];
    let dir = tempfile::tempdir().expect("temp dir");
    for (name, plant, traj, metrics) in expected {
        let m = load(&format!("{name}.toml"), Some(20.0));
        assert_eq!(m.integrator(), Integrator::Rk4);
        let out = dir.path().join(format!("{name}-{}", plant.name()));
        let files = run_to_dir(
            &m,
            plant,
            &out,
            RecordFilter::default(),
            &mut [],
            RunOptions::default(),
        )
        .expect("writes");
        let t = std::fs::read(&files.trajectory).expect("trajectory");
        let text = std::fs::read_to_string(&files.metrics).expect("metrics");
        let kept: String = text
            .split_inclusive('\n')
            .filter(|l| !l.contains("wall_time_secs"))
            .collect();
        assert!(
            !text.contains("\"integrator\""),
            "{name}: no integrator block for RK4"
        );
        let (ht, hm) = (fnv1a(&t), fnv1a(kept.as_bytes()));
        // a change that means to move these bytes updates the hashes printed here
        assert!(
            ht == traj && hm == metrics,
            "{name} on {plant:?}: trajectory.csv {ht:#018x} (expected {traj:#018x}), metrics.json {hm:#018x} (expected {metrics:#018x})"
        );
    }
}

/// DOP853 meets its tolerance on whole runs: the largest position deviation over robots and
/// output samples from a run at rtol 1e-12 is below a stated multiple of rtol (in metres, the
/// positions being of order 1 m), at 1e-6 and 1e-9, on the paper scenario, the point-mass
/// square and the obstacle course (obstacles' cutoffs switch on and off in it).
#[test]
fn the_tolerance_is_met_on_whole_runs() {
    /// The tolerance is per step, on every component (positions, headings, velocities and
    /// estimates of up to 50); the global position error of hundreds of steps is a modest
    /// multiple of it (measured on the first two: 0.1-11× rtol, README).
    const DEVIATION_OVER_RTOL: f64 = 20.0;
    for name in ["paper_circle", "holonomic_square", "obstacle_course"] {
        let m = load(&format!("{name}.toml"), None);
        let (reference, _) = record(&dop853(&m, 1e-12));
        for rtol in [1e-6, 1e-9] {
            let (rec, met) = record(&dop853(&m, rtol));
            let dev = max_deviation(&rec, &reference);
            let i = met.integrator.expect("counters");
            assert!(
                dev < DEVIATION_OVER_RTOL * rtol,
                "{name} at rtol {rtol:e}: deviation {dev:.3e} m ({i:?})"
            );
            assert!(i.accepted_steps > 0 && i.evaluations >= 12 * i.accepted_steps);
        }
    }
}

/// On `adaptive_lemniscate` with `M_θ` lowered below the estimates' peak, the projection (16)
/// switches on mid-run: the run completes, `|θ̂|` reaches the bound and stays on it (to the
/// tolerance), the switch costs a few rejected steps (measured 199 of 5,852, the smallest step
/// 5e-8 s), not a stall, and the trajectory stays of the tolerance's order from a tight run. (Fixed-step RK4 at the scenario's 1 ms is no reference here:
/// it is 7.8e-5 m off the converged solution even without the switch, and converges to it at
/// 4th order as the step halves.)
#[test]
fn the_projection_switch_is_crossed_without_a_stall() {
    /// Rejections the switch may cost over the run (each crossing of the sphere is a jump of
    /// θ̂̇'s radial part: a few rejections while the step shrinks to pass it).
    const MAX_REJECTED_FRACTION: f64 = 0.2;
    /// `|θ̂|` may exceed `M_θ` by the integrator's error along the sphere only.
    const BOUND_SLACK: f64 = 1e-5;
    /// Error control bounds the local error of the step that crosses the switch, not the
    /// kink it leaves in `θ̂`, which the loop then carries: across it the deviation is of the
    /// tolerance's order but above the smooth runs' (measured 28× rtol, against 0.1-11× on
    /// smooth runs); 100× says "of the tolerance's order".
    const SWITCH_DEVIATION_OVER_RTOL: f64 = 100.0;
    let m = load("adaptive_lemniscate.toml", None);
    let (_, free) = record(&dop853(&m, 1e-8));
    let peak = free.every_step.theta_norm_max;
    let m = m
        .with_overrides(&Overrides {
            theta_bound: Some(0.9 * peak),
            ..Default::default()
        })
        .expect("a valid bound");
    let (tight, _) = record(&dop853(&m, 1e-11));
    let rtol = 1e-8;
    let (rec, met) = record(&dop853(&m, rtol));
    let i = met.integrator.expect("counters");
    let top = met.every_step.theta_norm_max;
    assert!(
        top >= m.adaptation().bound * (1.0 - BOUND_SLACK),
        "the estimates reach the bound: {top} vs {}",
        m.adaptation().bound
    );
    assert!(
        top <= m.adaptation().bound * (1.0 + BOUND_SLACK),
        "{top} above {}",
        m.adaptation().bound
    );
    assert!(
        (i.rejected_steps as f64) < MAX_REJECTED_FRACTION * i.accepted_steps as f64,
        "{i:?}"
    );
    let dev = max_deviation(&rec, &tight);
    assert!(
        dev < SWITCH_DEVIATION_OVER_RTOL * rtol,
        "deviation from rtol 1e-11: {dev:.3e} m"
    );
}

/// A run that needs more steps than its budget (`duration / dt_secs`, what fixed-step RK4
/// would take) stops with the integrator's reason instead of crawling on.
#[test]
fn a_run_over_its_step_budget_stops_with_a_reason() {
    // dt_secs 0.1 s (the largest step a scenario accepts): a budget of 600 steps for the
    // 60-s run; Dormand–Prince at rtol 1e-12 takes about 48 steps a second here, so it runs
    // out of steps near t = 12.5 s
    let m = load("paper_circle.toml", Some(60.0))
        .with_overrides(&Overrides {
            integrator: Some(IntegratorName::Dopri5),
            rtol: Some(1e-12),
            atol: Some(1e-12),
            dt_secs: Some(0.1),
            ..Default::default()
        })
        .expect("a valid integrator and step");
    let r = sim::run(&m, PlantKind::Ideal, &mut [], RunOptions::default());
    match &r.error {
        Some(RunError::Integration {
            method,
            time,
            reason,
        }) => {
            assert_eq!(method, "dopri5");
            assert!(*time > 0.0 && *time < 30.0, "{time}");
            assert!(reason.contains("600 steps"), "{reason}");
            assert!(reason.contains("dt_secs = 0.1 s"), "{reason}");
        }
        other => panic!("expected an integration stop, got {other:?}"),
    }
    assert!(
        r.metrics
            .status
            .to_string()
            .starts_with("stopped: the dopri5 integrator stopped")
    );
}

/// `compare` with an error-controlled integrator tightens it to `COMPARE_MAX_TOL`, so the
/// deviation it reports is the physics plant's: within 0.1% of the comparison against RK4 at
/// 1 ms (the ideal runs differ by far less than the 1e-5 m physics deviation over 60 s).
#[test]
fn compare_keeps_an_accurate_reference() {
    /// The reference's own error must be below 1% of the reported deviation; 0.1% is what
    /// the measured 1e-9 m against 1e-5 m gives with room to spare.
    const SAME_DEVIATION: f64 = 1e-3;
    let m = load("paper_circle.toml", Some(60.0));
    let rk4 = compare(&m, CompareOptions::default()).expect("runs");
    // through the overrides: compare builds its reference run from them, and a field set on a
    // validated model would not reach it
    let loose = m
        .with_overrides(&Overrides {
            integrator: Some(scenario::file::IntegratorName::Dop853),
            rtol: Some(1e-4),
            atol: Some(1e-4),
            ..Default::default()
        })
        .expect("valid");
    assert_eq!(loose.integrator(), dop853(&m, 1e-4).integrator());
    let c = compare(&loose, CompareOptions::default()).expect("runs");
    let i = c
        .comparison
        .metrics_of(flotilla::sim::PlantKind::Ideal)
        .expect("an ideal run")
        .integrator
        .as_ref()
        .expect("dop853 ideal run");
    assert!(i.rtol <= flotilla::app::COMPARE_MAX_TOL && i.atol <= flotilla::app::COMPARE_MAX_TOL);
    let (a, b) = (
        rk4.comparison.max_position_deviation_m,
        c.comparison.max_position_deviation_m,
    );
    assert!(
        (a - b).abs() < SAME_DEVIATION * a,
        "RK4 {a:.6e} m, DOP853 {b:.6e} m"
    );
}

/// The settings are validated like every other field: file values with their line and column,
/// command-line values naming the flag; `--rtol` alone selects Dormand–Prince.
#[test]
fn integrator_settings_are_validated() {
    let path = crate::scenario("paper_circle.toml");
    let text = std::fs::read_to_string(&path).expect("asset");
    let with = |extra: &str| {
        text.replacen(
            "output_every_secs = 1.0",
            &format!("output_every_secs = 1.0\n{extra}"),
            1,
        )
    };
    let err = |t: &str, ov: Overrides| {
        scenario::parse(t, &path, ov)
            .expect_err("refused")
            .to_string()
    };
    let line = text
        .lines()
        .position(|l| l.starts_with("output_every_secs"))
        .expect("line")
        + 2;
    let e = err(&with("rtol = 1e-8"), Overrides::default());
    assert!(
        e.contains(&format!("simulation.rtol (line {line}, column 8)")) && e.contains("rk4"),
        "{e}"
    );
    let e = err(
        &with("integrator = \"dop853\"\nrtol = 0.5"),
        Overrides::default(),
    );
    assert!(
        e.contains("simulation.rtol (line") && e.contains("from 1e-13 to 1e-1"),
        "{e}"
    );
    let e = err(
        &with("integrator = \"dopri5\"\natol = 0.0"),
        Overrides::default(),
    );
    assert!(
        e.contains("simulation.atol (line") && e.contains("must be > 0"),
        "{e}"
    );
    let e = err(
        &text,
        Overrides {
            rtol: Some(-1e-6),
            ..Default::default()
        },
    );
    assert!(e.contains("--rtol (overrides simulation.rtol)"), "{e}");
    let e = err(
        &text,
        Overrides {
            atol: Some(f64::NAN),
            ..Default::default()
        },
    );
    assert!(e.contains("--atol (overrides simulation.atol)"), "{e}");
    let m = scenario::parse(
        &text,
        &path,
        Overrides {
            rtol: Some(1e-7),
            ..Default::default()
        },
    )
    .expect("valid");
    assert_eq!(
        m.integrator(),
        Integrator::Embedded {
            pair: Pair::Dopri5,
            tol: Tolerance {
                rtol: 1e-7,
                atol: 1e-7
            }
        }
    );
    let m = scenario::parse(
        &with("integrator = \"dopri5\"\natol = 1e-9"),
        &path,
        Overrides::default(),
    )
    .expect("valid");
    assert_eq!(
        m.integrator(),
        Integrator::Embedded {
            pair: Pair::Dopri5,
            tol: Tolerance {
                rtol: scenario::DEFAULT_RTOL,
                atol: 1e-9
            }
        }
    );
}
