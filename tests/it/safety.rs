//! The CBF safety filter (issue 23): its exact solver against Clarabel and the KKT conditions,
//! the filter's constraints in closed form, infeasible programs, the scenario's `[safety]`
//! checks, and the certificate on the ideal plant.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SecondOrderConeT,
    SolverStatus, SupportedConeT,
};
use flotilla::adaptation::{AdaptiveLaw, Theta};
use flotilla::control::{Body, LawView, LocalField, OwnView, SensedEntry, SensedId};
use flotilla::safety::qp::{HalfPlane, Solution};
use flotilla::safety::{self, CbfConfig, ClassK};
use flotilla::sim::{self, PlantKind, RunOptions};
use nalgebra::{DMatrix, DVector, Vector2, Vector3};
use rand::{Rng as _, SeedableRng as _};

/// Clarabel run with gap and feasibility tolerances of 1e-11 (the defaults, 1e-8, left its
/// answers up to 4e-6 m/s off on the speed-bound cone, where ours was exact): on numbers of
/// order 1 its answer is then within ~1e-6 of the optimum; the exact solver is within rounding.
const CLARABEL_AGREEMENT: f64 = 1e-6;
/// The KKT residuals of an exact answer: a few roundings of numbers of order 1.
const KKT_RESIDUAL: f64 = 1e-9;

/// `min |v − v_d|²` s.t. `a_kᵀv ≥ b_k`, `|v| ≤ v_max` with Clarabel: `½vᵀ(2I)v − 2v_dᵀv`,
/// `−a_kᵀv + s = −b_k, s ≥ 0`, `(v_max, v) − (0, −v)… ∈ SOC(3)`.
/// Clarabel's answer, and whether it met its tolerances (`Solved`) or only nearly
/// (`AlmostSolved`: then only its cost is compared); `None`: infeasible.
fn clarabel(v_d: Vector2<f64>, cons: &[HalfPlane], v_max: f64) -> Option<(Vector2<f64>, bool)> {
    let p = CscMatrix::from(&[[2.0, 0.0], [0.0, 2.0]]);
    let q = vec![-2.0 * v_d.x, -2.0 * v_d.y];
    let mut rows: Vec<[f64; 2]> = cons.iter().map(|c| [-c.normal.x, -c.normal.y]).collect();
    let mut b: Vec<f64> = cons.iter().map(|c| -c.bound).collect();
    rows.extend([[0.0, 0.0], [-1.0, 0.0], [0.0, -1.0]]);
    b.extend([v_max, 0.0, 0.0]);
    let a = CscMatrix::from(&rows);
    let cones: Vec<SupportedConeT<f64>> = vec![NonnegativeConeT(cons.len()), SecondOrderConeT(3)];
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .tol_gap_abs(1e-11)
        .tol_gap_rel(1e-11)
        .tol_feas(1e-11)
        .max_iter(200)
        .build()
        .expect("settings");
    let mut s = DefaultSolver::new(&p, &q, &a, &b, &cones, settings).expect("solver");
    s.solve();
    match s.solution.status {
        st @ (SolverStatus::Solved | SolverStatus::AlmostSolved) => Some((
            Vector2::new(s.solution.x[0], s.solution.x[1]),
            st == SolverStatus::Solved,
        )),
        SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => None,
        other => panic!("Clarabel: {other:?} on {v_d} {cons:?} {v_max}"),
    }
}

/// Random programs like the filter's: up to 6 robots (normals `2Δp`, `|Δp|` up to 1 m) with
/// bounds `−½γh`, `h` of either sign, and a speed bound.
fn random_program(rng: &mut rand_chacha::ChaCha8Rng) -> (Vector2<f64>, Vec<HalfPlane>, f64) {
    let m = rng.random_range(0..=6);
    let cons = (0..m)
        .map(|_| {
            let dp = Vector2::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
            let h = dp.norm_squared() - 0.3f64.powi(2);
            HalfPlane {
                normal: 2.0 * dp,
                bound: -0.5 * h,
            }
        })
        .collect();
    let v_d = Vector2::new(rng.random_range(-1.5..1.5), rng.random_range(-1.5..1.5));
    (v_d, cons, rng.random_range(0.2..1.5))
}

#[test]
fn the_exact_solver_agrees_with_clarabel_on_a_thousand_programs() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(23);
    let (mut solved, mut infeasible) = (0, 0);
    for _ in 0..1000 {
        let (v_d, cons, v_max) = random_program(&mut rng);
        let ours = safety::qp::solve(v_d, &cons, v_max);
        match (ours, clarabel(v_d, &cons, v_max)) {
            (Solution::Optimal { velocity, .. }, Some((theirs, exact))) => {
                // never costlier than Clarabel's answer (it is the optimum)
                let cost = |v: Vector2<f64>| (v - v_d).norm_squared();
                assert!(cost(velocity) <= cost(theirs) + 1e-9);
                if !exact {
                    continue;
                }
                assert!(
                    (velocity - theirs).norm() < CLARABEL_AGREEMENT,
                    "{velocity} vs Clarabel {theirs} on {v_d} {cons:?} {v_max}"
                );
                solved += 1;
            }
            (Solution::Infeasible, None) => infeasible += 1,
            (o, c) => panic!("exact {o:?}, Clarabel {c:?} on {v_d} {cons:?} {v_max}"),
        }
    }
    // both kinds of answer were exercised
    assert!(
        solved > 500 && infeasible >= 10,
        "{solved} solved, {infeasible} infeasible"
    );
}

/// KKT of `min |v − v_d|²` s.t. `a_kᵀv ≥ b_k`, `|v|² ≤ v_max²` at the exact answer: primal
/// feasibility, and stationarity `2(v − v_d) = Σ λ_k a_k − 2μ v` with `λ, μ ≥ 0` on the active
/// constraints (complementary slackness: inactive ones get no multiplier), the multipliers
/// recovered by least squares.
#[test]
fn the_exact_answers_satisfy_kkt() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2017);
    let mut with_two_active = 0;
    for _ in 0..2000 {
        let (v_d, cons, v_max) = random_program(&mut rng);
        let Solution::Optimal { velocity: v, .. } = safety::qp::solve(v_d, &cons, v_max) else {
            continue;
        };
        assert!(v.norm() <= v_max * (1.0 + KKT_RESIDUAL));
        let mut cols: Vec<Vector2<f64>> = Vec::new();
        for c in &cons {
            let s = c.slack(v);
            assert!(s >= -KKT_RESIDUAL, "slack {s}");
            if s < 1e-9 {
                cols.push(c.normal);
            }
        }
        if v.norm() > v_max * (1.0 - 1e-9) {
            cols.push(-2.0 * v);
        }
        if cols.len() >= 2 {
            with_two_active += 1;
        }
        let g = DMatrix::from_fn(2, cols.len(), |r, c| cols[c][r]);
        let rhs = DVector::from_column_slice((2.0 * (v - v_d)).as_slice());
        if cols.is_empty() {
            assert!(rhs.norm() < KKT_RESIDUAL, "unconstrained but moved: {rhs}");
            continue;
        }
        let lambda = g
            .clone()
            .svd(true, true)
            .solve(&rhs, 1e-12)
            .expect("least squares");
        let residual = (&g * &lambda - &rhs).norm();
        assert!(residual < KKT_RESIDUAL, "stationarity residual {residual}");
        // with at most two active constraints the multipliers are unique: their signs count
        if cols.len() <= 2 {
            assert!(
                lambda.iter().all(|&l| l >= -1e-7),
                "negative multiplier {lambda} at {v} ({v_d}, {cons:?}, {v_max})"
            );
        }
    }
    assert!(
        with_two_active > 100,
        "{with_two_active} answers with two active"
    );
}

fn cfg(gamma: f64, d: f64, v_max: f64) -> CbfConfig {
    CbfConfig {
        gamma,
        class_k: ClassK::Linear,
        safety_distance: d,
        obstacle_distance: 0.5 * d,
        max_speed: v_max,
        sensing_radius: 10.0,
        look_ahead: 0.05,
        solve_every: safety::SolveEvery::Evaluation,
        right_hand: 0.0,
    }
}

fn robot(j: usize, rel: Vector2<f64>) -> SensedEntry {
    SensedEntry {
        id: SensedId::Robot(j),
        neighbour: false,
        relative_position: rel,
        distance: rel.norm() - 0.2,
        normal: rel.normalize(),
        velocity: Vector2::zeros(),
    }
}

/// Runs the CBF filter of robot 0 at the origin facing +x with `entries` sensed.
fn filter(
    c: &CbfConfig,
    body: Body,
    entries: &[SensedEntry],
    v_d: Vector2<f64>,
) -> safety::Outcome {
    let own = OwnView {
        facing: Vector2::new(1.0, 0.0),
        ..OwnView::default()
    };
    let field = LocalField::default();
    let theta = Theta::zeros();
    let adapt = AdaptiveLaw::paper(Vector3::repeat(1.0), 50.0);
    let view = LawView::new(0, 0.0, &own, &[], None, &field, &theta, &adapt).with_sensed(entries);
    safety::cbf(c, body, &view, v_d, &mut Vec::new())
}

#[test]
fn one_robot_ahead_caps_the_closing_speed_at_its_closed_form() {
    // p_i − p_j = (−1, 0), D = 0.5: h = 0.75, 2(−1, 0)·v ≥ −½·γ·h  ⇔  v_x ≤ γh/4 = 0.1875
    let o = filter(
        &cfg(1.0, 0.5, 10.0),
        Body::PointMass,
        &[robot(1, Vector2::new(-1.0, 0.0))],
        Vector2::new(1.0, 0.3),
    );
    assert!(o.active && !o.infeasible);
    assert!(
        (o.velocity - Vector2::new(0.1875, 0.3)).norm() < 1e-15,
        "{}",
        o.velocity
    );
    assert!((o.h_min - 0.75).abs() < 1e-15);
    // an obstacle's constraint is whole: 2(−1, 0)·v ≥ −γ(1 − 0.25²)  ⇔  v_x ≤ 0.46875
    let wall = SensedEntry {
        id: SensedId::Obstacle(0),
        ..robot(0, Vector2::new(-1.0, 0.0))
    };
    let o = filter(
        &cfg(1.0, 0.5, 10.0),
        Body::PointMass,
        &[wall],
        Vector2::new(1.0, 0.0),
    );
    assert!((o.velocity.x - 0.46875).abs() < 1e-15, "{}", o.velocity);
}

#[test]
fn two_robots_ahead_meet_at_the_vertex_of_their_constraints() {
    // Δp = (−1, −1) and (−1, 1), D = 1: h = 1 each, 2Δpᵀv ≥ −½:
    // −v_x − v_y ≥ −¼ and −v_x + v_y ≥ −¼: the vertex (¼, 0) for v_d = (1, 0)
    let o = filter(
        &cfg(1.0, 1.0, 10.0),
        Body::PointMass,
        &[
            robot(1, Vector2::new(-1.0, -1.0)),
            robot(2, Vector2::new(-1.0, 1.0)),
        ],
        Vector2::new(1.0, 0.0),
    );
    assert!(
        (o.velocity - Vector2::new(0.25, 0.0)).norm() < 1e-15,
        "{}",
        o.velocity
    );
}

#[test]
fn a_unicycle_constrains_its_axle_not_its_look_ahead_point() {
    // facing +x, robot ahead as before: only hᵀv (the axle's speed) is capped; the look-ahead
    // point's sideways velocity (the turn) passes unchanged
    let o = filter(
        &cfg(1.0, 0.5, 10.0),
        Body::Unicycle { half_track: 0.1 },
        &[robot(1, Vector2::new(-1.0, 0.0))],
        Vector2::new(1.0, 0.3),
    );
    assert!(
        (o.velocity - Vector2::new(0.1875, 0.3)).norm() < 1e-15,
        "{}",
        o.velocity
    );
    // a robot abeam (Δp ⟂ h) cannot be helped by the axle: the constraint is 0 ≥ −½γh, kept
    let o = filter(
        &cfg(1.0, 0.5, 10.0),
        Body::Unicycle { half_track: 0.1 },
        &[robot(1, Vector2::new(0.0, -1.0))],
        Vector2::new(0.2, 0.9),
    );
    assert!(!o.active && o.velocity == Vector2::new(0.2, 0.9));
}

#[test]
fn a_robot_squeezed_inside_d_brakes_and_says_so() {
    // two robots at ±0.1 m, D = 0.5: h = −0.24 each, v_x ≤ −0.6 and v_x ≥ 0.6
    let o = filter(
        &cfg(1.0, 0.5, 10.0),
        Body::PointMass,
        &[
            robot(1, Vector2::new(-0.1, 0.0)),
            robot(2, Vector2::new(0.1, 0.0)),
        ],
        Vector2::new(0.3, 0.1),
    );
    assert!(o.infeasible && o.active);
    assert_eq!(o.velocity, Vector2::zeros());
    assert!((o.h_min + 0.24).abs() < 1e-15);
}

fn swap_8(extra: &str, duration: f64) -> flotilla::Model {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/studies/safety/swap_8.toml");
    let text = std::fs::read_to_string(&path)
        .expect("swap_8")
        .replace("filter = \"none\"", extra);
    flotilla::scenario::parse(
        &text,
        &path,
        flotilla::Overrides {
            duration_secs: Some(duration),
            ..Default::default()
        },
    )
    .expect("valid")
}

/// The certificate on the ideal plant: with the filter, `h = d² − D² ≥ 0` at every RK4 step of
/// the antipodal swap, to the dynamic layer's tracking (measured 2.9·10⁻⁷ m² at the worst: the
/// robots graze D); without it the soft potential lets the discs pass through each other.
#[test]
fn the_cbf_keeps_h_non_negative_on_the_ideal_plant_and_the_soft_potential_does_not() {
    let on = sim::run(
        &swap_8("filter = \"cbf\"\ngamma = 1.0\nmax_speed_mps = 1.0", 20.0),
        PlantKind::Ideal,
        &mut [],
        RunOptions::default(),
    );
    assert!(on.error.is_none(), "{:?}", on.error);
    let s = on.metrics.safety.expect("report");
    let h = s.h_min_m2.expect("pairs");
    // to integration accuracy: RK4 at 1 ms moves a distance by ~1e-12 m per step
    assert!(h >= -1e-9, "h_min {h}");
    assert!(s.cbf_active_steps.expect("cbf") > 1000);
    assert_eq!(s.cbf_infeasible, Some(0));
    assert_eq!(s.cbf_robot_steps, Some(8 * 20_000));
    let off = sim::run(
        &swap_8("filter = \"none\"", 20.0),
        PlantKind::Ideal,
        &mut [],
        RunOptions::default(),
    );
    let s = off.metrics.safety.expect("report");
    assert_eq!((s.cbf_active_steps, s.filter.as_str()), (None, "none"));
    assert!(s.h_min_m2.expect("pairs") < -0.04, "{:?}", s.h_min_m2);
}

/// The certificate on the kinematic plant, where it is exact in discrete time: a point mass
/// holds its filtered velocity over the step, so a pair's `h` moves by
/// `2 dpᵀ Δv dt + |Δv|² dt² ≥ −γ h dt` (each robot takes half of `−γh` and the quadratic term is
/// never negative), and `h ≥ 0` stays `h ≥ 0` up to rounding.
#[test]
fn the_cbf_keeps_h_non_negative_on_the_kinematic_plant() {
    let on = sim::run(
        &swap_8("filter = \"cbf\"\ngamma = 1.0\nmax_speed_mps = 1.0", 20.0),
        PlantKind::Kinematic,
        &mut [],
        RunOptions::default(),
    );
    assert!(on.error.is_none(), "{:?}", on.error);
    let s = on.metrics.safety.expect("report");
    let h = s.h_min_m2.expect("pairs");
    // rounding of |p_i − p_j|² − D² at |p| ≈ 1.5 m: a few 1e-16 m²
    assert!(h >= -1e-12, "h_min {h}");
    assert!(s.cbf_active_steps.expect("cbf") > 1000);
    assert_eq!(s.cbf_infeasible, Some(0));
}

/// `solve_every = "control_period"`: the physics and kinematic plants evaluate their commands
/// at the samples only, so their runs are the default's to the byte; on the ideal plant the
/// filtered velocity is held over each period (RK4's other stages reuse the sample's answer),
/// the run differs, and `h ≥ 0` holds at every step all the same on the swap (measured
/// 8.1·10⁻⁵ m² at the worst, against 3.9·10⁻⁷ m² with a solve at every stage).
#[test]
fn a_filter_solved_once_per_period_is_held_and_keeps_h_non_negative() {
    let cbf = "filter = \"cbf\"\ngamma = 1.0\nmax_speed_mps = 1.0";
    let held = format!("{cbf}\nsolve_every = \"control_period\"");
    for plant in [PlantKind::Physics, PlantKind::Kinematic] {
        let a = sim::run(&swap_8(cbf, 5.0), plant, &mut [], RunOptions::default());
        let b = sim::run(&swap_8(&held, 5.0), plant, &mut [], RunOptions::default());
        assert!(a.error.is_none() && b.error.is_none());
        assert_eq!(a.robots, b.robots, "{plant:?}: the same run");
        assert_eq!(a.metrics.safety, b.metrics.safety, "{plant:?}");
    }
    let every = sim::run(
        &swap_8(cbf, 20.0),
        PlantKind::Ideal,
        &mut [],
        RunOptions::default(),
    );
    let once = sim::run(
        &swap_8(&held, 20.0),
        PlantKind::Ideal,
        &mut [],
        RunOptions::default(),
    );
    assert!(once.error.is_none(), "{:?}", once.error);
    let s = once.metrics.safety.expect("report");
    assert!(s.h_min_m2.expect("pairs") >= 0.0, "h_min {:?}", s.h_min_m2);
    assert!(s.cbf_active_steps.expect("cbf") > 1000);
    assert_eq!(s.cbf_infeasible, Some(0));
    assert_ne!(
        every.robots, once.robots,
        "the held filter is another run on the ideal plant"
    );
}

#[test]
fn bad_safety_sections_are_refused_naming_the_field() {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/studies/safety/swap_8.toml");
    let text = std::fs::read_to_string(&path).expect("swap_8");
    for (replace, field, says) in [
        ("filter = \"cbf\"\ngamma = -1.0", "safety.gamma", "> 0"),
        (
            "filter = \"cbf\"\nmax_speed_mps = inf",
            "safety.max_speed_mps",
            "finite",
        ),
        (
            "filter = \"none\"\ngamma = 2.0",
            "safety.gamma",
            "CBF filter",
        ),
        (
            "filter = \"cbf\"\nsensing_radius_m = 0.0",
            "safety.sensing_radius_m",
            "> 0",
        ),
        (
            "filter = \"none\"\nstall_distance_m = -1.0",
            "safety.stall_distance_m",
            "≥ 0",
        ),
        (
            "filter = \"none\"\nsolve_every = \"control_period\"",
            "safety.solve_every",
            "CBF filter",
        ),
    ] {
        let t = text.replace("filter = \"none\"", replace);
        let e = flotilla::scenario::parse(&t, &path, flotilla::Overrides::default())
            .expect_err(replace)
            .to_string();
        assert!(e.contains(field) && e.contains(says), "{replace}: {e}");
    }
    let t = text.replace("deadlock_secs = 5.0", "deadlock_secs = 100.0");
    let e = flotilla::scenario::parse(&t, &path, flotilla::Overrides::default())
        .expect_err("deadlock longer than the run")
        .to_string();
    assert!(
        e.contains("safety.deadlock_secs") && e.contains("longer than the run"),
        "{e}"
    );
    let t = text.replace("filter = \"none\"", "filter = \"cbff\"");
    let e = flotilla::scenario::parse(&t, &path, flotilla::Overrides::default())
        .expect_err("unknown filter")
        .to_string();
    assert!(e.contains("cbf") && e.contains("none"), "{e}");
}

/// Issue 36, item 2: the right-hand rule bends the desired velocity to the right of a robot
/// straight ahead, by `κ |v_d|` at `D` and not at all beyond `4D`; a robot behind, or `κ = 0`,
/// leaves it exactly as it is (so a scenario without `right_hand` keeps its bytes).
#[test]
fn the_right_hand_rule_bends_right_of_a_robot_ahead_only() {
    let own = OwnView::default();
    let field = LocalField::default();
    let theta = Theta::zeros();
    let adapt = AdaptiveLaw::paper(Vector3::repeat(1.0), 50.0);
    let bend = |kappa: f64, rel: Vector2<f64>, v_d: Vector2<f64>| {
        let c = CbfConfig {
            right_hand: kappa,
            ..cfg(1.0, 0.5, 10.0)
        };
        let entries = [robot(1, rel)];
        let view =
            LawView::new(0, 0.0, &own, &[], None, &field, &theta, &adapt).with_sensed(&entries);
        safety::right_hand(&c, &view, v_d)
    };
    let v = Vector2::new(2.0, 0.0);
    // robot 1 at (D, 0), straight ahead: full weight, to the right (−y)
    assert_eq!(
        bend(0.5, Vector2::new(-0.5, 0.0), v),
        Vector2::new(2.0, -1.0)
    );
    // at 2.5 D, half way through the reach: half the bend
    assert!((bend(0.5, Vector2::new(-1.25, 0.0), v) - Vector2::new(2.0, -0.5)).norm() < 1e-15);
    // beyond 4D, behind, or κ = 0: unchanged, to the bit
    assert_eq!(bend(0.5, Vector2::new(-2.1, 0.0), v), v);
    assert_eq!(bend(0.5, Vector2::new(0.5, 0.0), v), v);
    assert_eq!(bend(0.0, Vector2::new(-0.5, 0.0), v), v);
}

/// Issue 36, item 2: the exact antipodal swap of 8 robots with the CBF filter does not finish
/// in 60 s on the kinematic plant (2 of 8 robots at their goals); with the right-hand rule
/// (`right_hand = 1`) every robot reaches its goal, in 29.6 s, and `h ≥ 0` throughout.
#[test]
fn the_right_hand_rule_finishes_the_exact_swap() {
    let run = |rule: &str| {
        let m = swap_8(
            &format!(
                "filter = \"cbf\"\ngamma = 1.0\nmax_speed_mps = 1.0\nsensing_radius_m = 1.0{rule}"
            ),
            60.0,
        );
        let r = sim::run(&m, PlantKind::Kinematic, &mut [], RunOptions::default());
        assert!(r.error.is_none(), "{:?}", r.error);
        r.metrics.safety.expect("report")
    };
    let without = run("");
    assert!(
        without.reached_goal_fraction < 0.5,
        "{:?}",
        without.reached_goal_fraction
    );
    assert_eq!(without.time_to_goals_secs, None);
    let with = run("\nright_hand = 1.0");
    assert_eq!(with.reached_goal_fraction, 1.0);
    let t = with.time_to_goals_secs.expect("every robot home");
    assert!(t < 40.0, "{t}");
    assert!(
        with.h_min_m2.expect("pairs") >= -1e-12,
        "{:?}",
        with.h_min_m2
    );
    assert_eq!(with.cbf_infeasible, Some(0));
}

/// `right_hand` is a CBF filter's: a negative bias and one without the filter are refused.
#[test]
fn a_bad_right_hand_bias_is_refused() {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/studies/safety/swap_8.toml");
    let text = std::fs::read_to_string(&path).expect("swap_8");
    for (edit, words) in [
        ("filter = \"cbf\"\nright_hand = -1.0", "safety.right_hand"),
        ("filter = \"none\"\nright_hand = 1.0", "right_hand"),
    ] {
        let e = flotilla::scenario::parse(
            &text.replace("filter = \"none\"", edit),
            &path,
            Default::default(),
        )
        .expect_err("refused")
        .to_string();
        assert!(e.contains(words) && e.contains("(line "), "{e}");
    }
}
