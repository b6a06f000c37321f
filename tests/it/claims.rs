//! The paper's claims, checked on the reference scenarios (ideal plant).
//!
//! Tolerances, and why:
//! * `TRACKING_TOL` — 1 cm, 1 % of the 1 m circle: Theorems 1–3 promise a residual `O(α)`; a
//!   leader that is off by more than a percent of the path it tracks is not "tracking".
//! * `FORMATION_FRACTION` — no edge may be off by more than a third of its `d_ij`: the shape
//!   must still be the shape. The paper's soft potential (`a = 0.01`) is weak, so the
//!   follower settles with a visible but constant offset; "settled" is checked separately.
//! * `SETTLED_TOL` — 1 mm: over the last quarter the formation must be constant (the theorems'
//!   "tends asymptotically to some constant formation").
//! * orientation — geometry bounds it by the leaders' tracking errors: with leaders off by
//!   `e₁, e₂` on a baseline `d`, the angle is at most `asin((e₁ + e₂)/d)`.

use flotilla::Overrides;
use flotilla::recording::MemoryObserver;
use flotilla::scenario::{self, Model};
use flotilla::sim::{self, PlantKind, RunOptions};

const TRACKING_TOL: f64 = 0.01;
const FORMATION_FRACTION: f64 = 1.0 / 3.0;
const SETTLED_TOL: f64 = 1e-3;

pub fn load(name: &str) -> Model {
    scenario::load(&crate::scenario(name), Overrides::default()).expect("asset scenario loads")
}

fn run(model: &Model) -> (flotilla::RunResult, MemoryObserver) {
    run_on(model, PlantKind::Ideal)
}

/// `model` run on `plant`, completed, with its samples.
pub fn run_on(model: &Model, plant: PlantKind) -> (flotilla::RunResult, MemoryObserver) {
    let mut mem = MemoryObserver::default();
    let r = sim::run(model, plant, &mut [&mut mem], RunOptions::default());
    assert!(r.error.is_none(), "{plant}: {:?}", r.error);
    (r, mem)
}

/// Checks every claim of Theorems 1–3 on a finished run.
pub fn check_claims(model: &Model, r: &flotilla::RunResult, mem: &MemoryObserver) {
    let m = &r.metrics;
    for (k, (&fin, &lq)) in m
        .tracking_error_final
        .iter()
        .zip(&m.tracking_error_max_last_quarter)
        .enumerate()
    {
        assert!(
            fin < TRACKING_TOL,
            "{}: leader {k} ends {fin} m from its virtual leader",
            model.name()
        );
        assert!(
            lq < TRACKING_TOL,
            "{}: leader {k} strays {lq} m in the last quarter",
            model.name()
        );
    }
    // formation: every edge within a third of its spacing, and constant over the last quarter
    let from = (0.75 * model.duration() / model.output_every()).ceil() as usize;
    for (e, edge) in model.graph().edges().iter().enumerate() {
        let errs: Vec<f64> = mem.robots[from..]
            .iter()
            .map(|rs| (rs[edge.i].position - rs[edge.j].position).norm() - edge.spacing)
            .collect();
        let (lo, hi) = errs
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &x| {
                (l.min(x), h.max(x))
            });
        assert!(
            lo.abs().max(hi.abs()) < FORMATION_FRACTION * edge.spacing,
            "{}: edge {e} ({}–{}) off by up to {} m",
            model.name(),
            edge.i,
            edge.j,
            lo.abs().max(hi.abs())
        );
        assert!(
            hi - lo < SETTLED_TOL,
            "{}: edge {e} still changes by {} m in the last quarter",
            model.name(),
            hi - lo
        );
    }
    // orientation set by the two leaders
    let o = m.orientation_error_final.expect("two leaders");
    let d = (model.leaders().offsets[1] - model.leaders().offsets[0]).norm();
    let bound = ((m.tracking_error_final[0] + m.tracking_error_final[1]) / d).asin();
    assert!(
        o <= bound + 1e-9,
        "{}: orientation error {o} rad above the geometric bound {bound}",
        model.name()
    );
    assert!(o < 0.05, "{}: orientation error {o} rad", model.name());
    // |θ̂| ≤ M_θ at every step
    assert!(m.every_step.theta_norm_max <= model.adaptation().bound * (1.0 + 1e-9));
}

#[test]
fn paper_circle_meets_theorem_3() {
    let model = load("paper_circle.toml");
    let (r, mem) = run(&model);
    check_claims(&model, &r, &mem);
    // the two leaders' edge is fixed by (8): it holds far tighter than the follower's
    assert!(
        r.metrics.formation_error_final[0] < 1e-3,
        "{:?}",
        r.metrics.formation_error_final
    );
}

#[test]
fn holonomic_square_meets_theorem_2() {
    let model = load("holonomic_square.toml");
    let (r, mem) = run(&model);
    check_claims(&model, &r, &mem);
}

#[test]
fn holonomic_square_nv_meets_theorem_1() {
    let model = load("holonomic_square_nv.toml");
    let (r, mem) = run(&model);
    check_claims(&model, &r, &mem);
}

/// RMS of `|s|` (distance from the desired velocity `ż_d`) over the second half of a run.
fn rms_s(mem: &MemoryObserver) -> f64 {
    let from = mem.t.len() / 2;
    let mut sum = 0.0;
    let mut count = 0.0;
    for cmds in &mem.commands[from..] {
        for c in cmds {
            sum += c.s.norm_squared();
            count += 1.0;
        }
    }
    (sum / count).sqrt()
}

/// With θ̂(0) = 1 kg for 10 kg robots, the adaptive law ends closer to the desired motion than
/// the same law with adaptation off; required: at least a factor 2 on RMS |s| and a smaller
/// tracking error, so that the gain is not noise.
#[test]
fn adaptation_beats_fixed_gains_under_mass_mismatch() {
    let path = crate::scenario("adaptive_lemniscate.toml");
    let text = std::fs::read_to_string(&path).expect("asset");
    let adaptive = scenario::parse(&text, &path, Overrides::default()).expect("loads");
    let frozen_text = text.replace("theta_hat0 = [1.0]", "theta_hat0 = [1.0]\nenabled = false");
    let frozen = scenario::parse(&frozen_text, &path, Overrides::default()).expect("loads");
    assert!(!frozen.adaptation().enabled);
    let (ra, ma) = run(&adaptive);
    let (rf, mf) = run(&frozen);
    let (sa, sf) = (rms_s(&ma), rms_s(&mf));
    eprintln!(
        "RMS |s|: adaptive {sa:.3e}, frozen {sf:.3e}; tracking {:?} vs {:?}",
        ra.metrics.tracking_error_max_last_quarter, rf.metrics.tracking_error_max_last_quarter
    );
    assert!(sa < 0.5 * sf, "adaptive RMS |s| {sa} vs frozen {sf}");
    let worst = |r: &flotilla::RunResult| {
        r.metrics
            .tracking_error_max_last_quarter
            .iter()
            .copied()
            .fold(0.0, f64::max)
    };
    assert!(
        worst(&ra) < worst(&rf),
        "tracking: adaptive {} vs frozen {}",
        worst(&ra),
        worst(&rf)
    );
    // estimates move toward the true 10 kg and stay in the ball
    for th in &ra.metrics.theta_hat_final {
        assert!(
            th[0] > 5.0 && th[0] <= adaptive.adaptation().bound,
            "{th:?}"
        );
    }
}

/// RK4 on the closed loop: halving the step cuts the error about 2⁴ = 16×. 20 s of the paper
/// scenario (its fastest part, the transient), against a 4× finer reference; 12–20 allows
/// for the higher-order terms at these steps.
#[test]
fn rk4_is_fourth_order_on_the_closed_loop() {
    let path = crate::scenario("paper_circle.toml");
    let end = |dt: f64| {
        let m = scenario::load(
            &path,
            Overrides {
                duration_secs: Some(20.0),
                dt_secs: Some(dt),
                dt_is_physics: false,
                ..Default::default()
            },
        )
        .expect("loads");
        let r = sim::run(&m, PlantKind::Ideal, &mut [], RunOptions::default());
        r.robots
            .iter()
            .zip(&r.theta_hat)
            .flat_map(|(s, th)| {
                [
                    s.position.x,
                    s.position.y,
                    s.heading,
                    s.nu.x,
                    s.nu.y,
                    th.x,
                    th.y,
                    th.z,
                ]
            })
            .collect::<Vec<f64>>()
    };
    let reference = end(0.0025);
    let err = |dt: f64| {
        end(dt)
            .iter()
            .zip(&reference)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max)
    };
    let (e1, e2, e3) = (err(0.04), err(0.02), err(0.01));
    for (ratio, what) in [(e1 / e2, "0.04→0.02"), (e2 / e3, "0.02→0.01")] {
        assert!(
            (12.0..20.0).contains(&ratio),
            "error ratio {ratio} for {what} (errors {e1:e}, {e2:e}, {e3:e})"
        );
    }
}
