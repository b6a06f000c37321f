//! Large formations from `[formation]`: the generator (counts, edge lengths, connectivity, seeded
//! perturbation), its refusals, and a 1000-robot lattice on the physics plant.

use std::path::Path;

use flotilla::scenario::{self, Model, Overrides};
use flotilla::sim::{self, PlantKind, RunOptions};
use nalgebra::Vector2;

/// Rounding only: positions are `p_r1 + Rot(ψ)(q_i − q_l1)` of values of order 10 m.
const EXACT: f64 = 1e-12;

fn asset(name: &str) -> String {
    std::fs::read_to_string(crate::scenario(name)).expect("asset readable")
}

/// `swarm_hex.toml` with its `[formation]` section replaced by `formation` (a whole section).
fn with_formation(formation: &str) -> String {
    let text = asset("swarm_hex.toml");
    let start = text.find("\n[formation]\n").expect("[formation]") + 1;
    let end = text
        .find("# the paper's potential")
        .expect("after [formation]");
    format!("{}{formation}\n{}", &text[..start], &text[end..])
}

fn load(text: &str) -> Model {
    scenario::parse(text, Path::new("formation.toml"), Overrides::default())
        .unwrap_or_else(|e| panic!("{e}\n{text}"))
}

fn refusal(text: &str) -> String {
    match scenario::parse(text, Path::new("bad.toml"), Overrides::default()) {
        Ok(_) => panic!("accepted a bad scenario:\n{text}"),
        Err(e) => e.to_string(),
    }
}

/// Asserts that `text` is refused naming `field` at the line holding `at` and saying `words`.
fn check(text: &str, field: &str, at: &str, words: &[&str]) {
    let msg = refusal(text);
    let pos = text
        .find(at)
        .unwrap_or_else(|| panic!("`{at}` not in the text"));
    let line = text[..pos].matches('\n').count() + 1;
    assert!(
        msg.starts_with(&format!("bad.toml: {field} (line {line}, column ")),
        "field `{field}` at line {line} not named in: {msg}"
    );
    for w in words {
        assert!(msg.contains(w), "`{w}` not said in: {msg}");
    }
}

fn positions(m: &Model) -> Vec<Vector2<f64>> {
    m.initial().iter().map(|s| s.position).collect()
}

/// The largest `|‖p_i − p_j‖ − d_ij|` over the edges, at the initial positions.
fn edge_error(m: &Model) -> f64 {
    let p = positions(m);
    m.graph()
        .edges()
        .iter()
        .map(|e| ((p[e.i] - p[e.j]).norm() - e.spacing).abs())
        .fold(0.0, f64::max)
}

/// Every pair at most `reach` apart, by brute force: what the graph must be.
fn pairs_within(p: &[Vector2<f64>], reach: f64) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    for i in 0..p.len() {
        for j in i + 1..p.len() {
            if (p[i] - p[j]).norm() <= reach {
                out.push((i, j));
            }
        }
    }
    out
}

fn edge_pairs(m: &Model) -> Vec<(usize, usize)> {
    m.graph().edges().iter().map(|e| (e.i, e.j)).collect()
}

/// Checks what holds for every generated formation at zero perturbation: the graph is connected,
/// every edge has its d_ij, and every leader sits on its virtual leader (so (8) holds).
fn check_exact(m: &Model) {
    assert!(m.graph().is_connected());
    assert!(edge_error(m) < EXACT, "edge error {}", edge_error(m));
    for (k, &r) in m.leader_robots().iter().enumerate() {
        let vl = m.leaders().sample(k, 0.0).position;
        assert!((m.initial()[r].position - vl).norm() < EXACT, "leader {k}");
    }
}

#[test]
fn hexagonal_lattices_have_the_right_counts_and_edges() {
    // full hexagons of k rings: 1 + 3k(k + 1) points and 3k(3k + 1) edges
    for (count, edges) in [(1, 0), (7, 12), (19, 42), (37, 90), (91, 240)] {
        let leaders = if count == 1 { "[0]" } else { "[0, 1]" };
        let m = load(&with_formation(&format!(
            "[formation]\nshape = \"hexagonal\"\ncount = {count}\nspacing_m = 0.5\nleaders = {leaders}\n"
        )));
        assert_eq!(m.len(), count);
        assert_eq!(m.graph().edges().len(), edges, "count {count}");
        check_exact(&m);
    }
    // any count: a round patch; the graph is exactly the pairs at most 1.01 d apart, and every
    // edge is one spacing (nearest neighbours of a triangular lattice)
    for count in [2, 3, 50, 100, 333] {
        let m = load(&with_formation(&format!(
            "[formation]\nshape = \"hexagonal\"\ncount = {count}\nspacing_m = 0.5\n"
        )));
        assert_eq!(m.len(), count);
        assert_eq!(edge_pairs(&m), pairs_within(&positions(&m), 1.01 * 0.5));
        assert!(m.graph().edges().iter().all(|e| e.spacing == 0.5));
        check_exact(&m);
        // robot 0 is the centre; the patch grows from it: no point is farther than the
        // ⌈count/3.6⌉-th shell would need (a disc of radius r holds ~3.63 r² points)
        let p = positions(&m);
        let far = p.iter().map(|q| (q - p[0]).norm()).fold(0.0, f64::max);
        assert!(
            far <= 0.5 * ((count as f64 / 3.0).sqrt() + 1.0),
            "{count}: {far}"
        );
    }
    // second neighbours too (√3 d): 6 + 6 edges per interior point
    let m = load(&with_formation(
        "[formation]\nshape = \"hexagonal\"\ncount = 91\nspacing_m = 0.5\nneighbour_radius = 1.8\n",
    ));
    assert_eq!(edge_pairs(&m), pairs_within(&positions(&m), 0.9));
    assert!(
        m.graph()
            .edges()
            .iter()
            .any(|e| (e.spacing - 0.5 * 3f64.sqrt()).abs() < 1e-15)
    );
    check_exact(&m);
}

#[test]
fn square_ring_line_and_points() {
    // square: ⌈√10⌉ = 4 columns (rows of 4, 4, 2), sides and diagonals by default
    let m = load(&with_formation(
        "[formation]\nshape = \"square\"\ncount = 10\nspacing_m = 0.5\n",
    ));
    assert_eq!(m.len(), 10);
    assert_eq!(edge_pairs(&m), pairs_within(&positions(&m), 1.5 * 0.5));
    assert_eq!(m.graph().edges().len(), 22);
    check_exact(&m);
    // sides only
    let m = load(&with_formation(
        "[formation]\nshape = \"square\"\ncount = 10\nspacing_m = 0.5\nneighbour_radius = 1.01\n",
    ));
    assert_eq!(m.graph().edges().len(), 13);
    check_exact(&m);

    // ring: chord = spacing, every robot two neighbours
    for count in [2, 3, 12, 100] {
        let m = load(&with_formation(&format!(
            "[formation]\nshape = \"ring\"\ncount = {count}\nspacing_m = 0.5\n"
        )));
        assert_eq!(m.len(), count);
        assert_eq!(m.graph().edges().len(), if count == 2 { 1 } else { count });
        assert!((0..count).all(|i| m.graph().neighbours(i).len() == 2.min(count - 1)));
        check_exact(&m);
        // on a circle: every robot at the same distance from the centroid
        let p = positions(&m);
        let c = p.iter().sum::<Vector2<f64>>() / count as f64;
        let r = 0.5 / (2.0 * (std::f64::consts::PI / count as f64).sin());
        assert!(p.iter().all(|q| ((q - c).norm() - r).abs() < 1e-9));
    }

    // line: a chain
    let m = load(&with_formation(
        "[formation]\nshape = \"line\"\ncount = 5\nspacing_m = 0.5\n",
    ));
    assert_eq!(
        edge_pairs(&m),
        vec![(0, 1), (1, 2), (2, 3), (3, 4)],
        "a chain"
    );
    check_exact(&m);

    // points: edges between points at most 1.01 × the smallest distance apart
    let m = load(&with_formation(
        "[formation]\nshape = \"points\"\npoints_m = [[0.0, 0.0], [0.5, 0.0], [0.25, 0.4330127018922193], [1.5, 0.0], [1.0, 0.0]]\n",
    ));
    assert_eq!(m.len(), 5);
    assert_eq!(edge_pairs(&m), vec![(0, 1), (0, 2), (1, 2), (1, 4), (3, 4)]);
    check_exact(&m);
}

#[test]
fn the_formation_frame_is_virtual_leader_1s_frame() {
    // the paper's triangle as points, on unicycles: the same leaders, offsets and graph as the
    // explicit paper_circle.toml
    let text = asset("paper_circle.toml");
    let start = text.find("[[robots]]").expect("robots");
    let end = text.find("[potential]").expect("potential");
    let text = format!(
        "{}[formation]\nshape = \"points\"\npoints_m = [[0.0, 0.0], [0.0, -0.3], [{}, -0.15]]\nheading_rad = 0.25\n\n{}",
        &text[..start],
        -0.15 * 3f64.sqrt(),
        &text[end..text.find("[[leaders]]").expect("leaders")]
    );
    let m = load(&text);
    let explicit = scenario::load(&crate::scenario("paper_circle.toml"), Overrides::default())
        .expect("paper_circle");
    assert_eq!(m.leader_robots(), explicit.leader_robots());
    assert_eq!(m.leaders().offsets, explicit.leaders().offsets);
    assert_eq!(edge_pairs(&m), edge_pairs(&explicit));
    for (a, b) in m.graph().edges().iter().zip(explicit.graph().edges()) {
        assert!((a.spacing - b.spacing).abs() < 1e-15);
    }
    check_exact(&m);
    // leader 1 on (1, 0) heading +y: leader 2's point (0, −0.3) lands 0.3 m to its right
    assert!((m.initial()[1].position - Vector2::new(1.3, 0.0)).norm() < EXACT);
    for s in m.initial() {
        assert!((s.heading - (std::f64::consts::FRAC_PI_2 + 0.25)).abs() < EXACT);
    }
    // the other leaders' points may be anywhere in the lattice: (8) holds by construction
    let m = load(&with_formation(
        "[formation]\nshape = \"hexagonal\"\ncount = 61\nspacing_m = 0.5\nleaders = [7, 30, 0, 5]\n",
    ));
    assert_eq!(m.leader_robots(), vec![7, 30, 0, 5]);
    assert_eq!(m.leaders().offsets[0], Vector2::zeros());
    check_exact(&m);
}

#[test]
fn perturbation_is_seeded() {
    let text = |seed: u64, kind: &str| {
        with_formation(&format!(
            "[formation]\nshape = \"hexagonal\"\ncount = 91\nspacing_m = 0.5\nperturbation_m = 0.05\nperturbation = \"{kind}\"\nseed = {seed}\n"
        ))
    };
    let bits = |m: &Model| -> Vec<[u64; 2]> {
        positions(m)
            .iter()
            .map(|p| [p.x.to_bits(), p.y.to_bits()])
            .collect()
    };
    let exact = load(&with_formation(
        "[formation]\nshape = \"hexagonal\"\ncount = 91\nspacing_m = 0.5\n",
    ));
    for kind in ["uniform", "gaussian"] {
        let a = load(&text(7, kind));
        // same seed, same positions, bit for bit
        assert_eq!(bits(&a), bits(&load(&text(7, kind))), "{kind}");
        // another seed, other positions (every robot moves)
        let b = load(&text(8, kind));
        let (pa, pb) = (positions(&a), positions(&b));
        assert!((0..91).all(|i| pa[i] != pb[i]), "{kind}");
        // the perturbation is what was asked for, about the unperturbed lattice
        let off: Vec<Vector2<f64>> = positions(&a)
            .iter()
            .zip(positions(&exact))
            .map(|(p, q)| p - q)
            .collect();
        assert!(off.iter().all(|o| o.norm() > 0.0));
        let rms = (off.iter().map(|o| o.norm_squared()).sum::<f64>() / (2.0 * 91.0)).sqrt();
        if kind == "uniform" {
            assert!(off.iter().all(|o| o.amax() <= 0.05));
            // uniform on ±a has standard deviation a/√3 = 0.0289 m
            assert!((rms - 0.05 / 3f64.sqrt()).abs() < 0.005, "{rms}");
        } else {
            // 182 normal samples of σ = 0.05: the sample RMS is within ±15 % (about 3 σ)
            assert!((rms - 0.05).abs() < 0.0075, "{rms}");
        }
        // the graph and d_ij do not move with the robots
        assert_eq!(a.graph(), exact.graph());
    }
}

#[test]
fn bad_formations_are_refused_with_the_field() {
    let hex = "[formation]\nshape = \"hexagonal\"\ncount = 19\nspacing_m = 0.5\n";
    // together with the explicit form
    let t = with_formation(&format!("{hex}\n[[robots]]\npose = [0.0, 0.0]\n"));
    check(&t, "robots", "[[robots]]\npose", &["[formation]", "remove"]);
    let t = with_formation(&format!(
        "{hex}\n[graph]\nkind = \"ring\"\nspacing_m = 0.5\n"
    ));
    check(&t, "graph", "[graph]\nkind", &["[formation]"]);
    let t = with_formation(&format!("{hex}\n[[leaders]]\nrobot = 0\n"));
    check(&t, "leaders", "[[leaders]]\nrobot", &["formation.leaders"]);

    // unknown shape, unknown field
    let t = with_formation(&hex.replace("\"hexagonal\"", "\"hexagon\""));
    check(
        &t,
        "formation.shape",
        "\"hexagon\"",
        &["unknown variant `hexagon`", "`hexagonal`"],
    );
    let t = with_formation(&format!("{hex}colour = 1\n"));
    check(
        &t,
        "formation.colour",
        "colour",
        &["unknown field `colour`"],
    );

    // counts and spacing
    let t = with_formation(&hex.replace("count = 19", "count = 0"));
    check(
        &t,
        "formation.count",
        "count = 0",
        &["is 0", "at least one robot"],
    );
    for bad in ["0.0", "-0.5"] {
        let t = with_formation(&hex.replace("spacing_m = 0.5", &format!("spacing_m = {bad}")));
        check(
            &t,
            "formation.spacing_m",
            &format!("spacing_m = {bad}"),
            &["must be > 0"],
        );
    }
    let t = with_formation(&hex.replace("spacing_m = 0.5\n", ""));
    check(
        &t,
        "formation.spacing_m",
        "[formation]\nshape",
        &["is missing"],
    );
    let t = with_formation(&hex.replace("count = 19\n", ""));
    check(&t, "formation.count", "[formation]\nshape", &["is missing"]);

    // a neighbourhood too small to connect the lattice
    let t = with_formation(&format!("{hex}neighbour_radius = 0.9\n"));
    check(
        &t,
        "formation.neighbour_radius",
        "neighbour_radius",
        &["is 0.9", "connected"],
    );

    // leaders
    let t = with_formation(&format!("{hex}leaders = [0, 19]\n"));
    check(
        &t,
        "formation.leaders[1]",
        "leaders = [0, 19]",
        &["is 19", "does not exist", "19 robots"],
    );
    let t = with_formation(&format!("{hex}leaders = [3, 3]\n"));
    check(&t, "formation.leaders[1]", "leaders = [3, 3]", &["repeats"]);

    // fields of other shapes
    let t = with_formation(
        "[formation]\nshape = \"ring\"\ncount = 6\nspacing_m = 0.5\nneighbour_radius = 2.0\n",
    );
    check(
        &t,
        "formation.neighbour_radius",
        "neighbour_radius",
        &["ring"],
    );
    let t = with_formation(
        "[formation]\nshape = \"points\"\ncount = 3\npoints_m = [[0.0, 0.0], [0.5, 0.0]]\n",
    );
    check(
        &t,
        "formation.count",
        "count = 3",
        &["points_m has 2 points"],
    );
    let t = with_formation(
        "[formation]\nshape = \"points\"\npoints_m = [[0.0, 0.0], [0.5, 0.0], [0.0, 0.0]]\n",
    );
    check(
        &t,
        "formation.points_m[2]",
        "[0.0, 0.0]]",
        &["same point as points_m[0]"],
    );
    let t = with_formation(&format!("{hex}heading_rad = 0.1\n"));
    check(&t, "formation.heading_rad", "heading_rad", &["unicycles"]);
}

/// 1000 point masses (swarm_1000.toml, 30 s, 32 leaders) on the physics plant: the lattice holds
/// its shape and no two robots ever overlap.
///
/// The bound on the formation error: a follower moves only down the gradient (11), so to keep
/// up at `v = 0.02` m/s each needs `|∇J_i| = v/k_f`; the ~30 followers of a leader add up to
/// `F ≈ 30 v/k_f = 0.2` m of gradient that the leader's tracking term balances (a 0.1 m lag)
/// and its six edges carry. An edge stretched by `Δ` adds `2 J''(d) Δ = 4 a ln(b/a) Δ = 27.6 Δ`
/// along itself, and six edges carry `27.6 Δ Σcos² = 83 Δ`, so `Δ ≈ 2.4` mm next to a leader.
/// 1 cm (2 % of the spacing) leaves room for the uneven share of leaders near the rim (measured:
/// 4.6 mm), and a lattice that sheared, slid or buckled would be off by a good part of 0.5 m.
#[test]
fn a_thousand_robots_hold_their_lattice_without_touching() {
    let m = scenario::load(&crate::scenario("swarm_1000.toml"), Overrides::default())
        .expect("swarm_1000");
    assert_eq!(m.len(), 1000);
    assert!(m.graph().is_connected());
    assert!(m.avoidance().robot_cutoff > 0.0);
    let r = sim::run(&m, PlantKind::Physics, &mut [], RunOptions::default());
    let me = &r.metrics;
    assert!(r.error.is_none(), "{:?}", r.error);
    assert!(
        (me.t_end_secs - m.duration()).abs() < 1e-9,
        "ran to {} s",
        me.t_end_secs
    );
    assert!(
        me.formation_error_max_abs_last_quarter < 0.01,
        "formation error {} m over the last quarter",
        me.formation_error_max_abs_last_quarter
    );
    assert!(
        me.formation_error_final.iter().all(|&e| e < 0.01),
        "formation error at the end"
    );
    // discs of 0.125 m never overlap: clearance over every physics step, and no contact at all
    assert!(
        me.every_step.min_clearance > 0.0,
        "min clearance {} m",
        me.every_step.min_clearance
    );
    assert_eq!(me.contact_count, Some(0), "{:?}", me.contacts);
    // the formation keeps its orientation (32 leaders pin it)
    assert!(me.orientation_error_final.is_some_and(|e| e < 1e-3));
}

/// The grid that finds non-neighbours within the cutoff gives exactly the all-pairs sum: on the
/// 91-robot lattice squeezed to 60 % (so that many non-neighbours are inside the cutoff), the
/// repulsion gradient and Hessian of every robot equal the brute-force sum to rounding.
#[test]
fn non_neighbour_grid_equals_all_pairs() {
    use flotilla::control::LocalField;
    use flotilla::potential::PairPotential;
    let m = load(&asset("swarm_hex.toml"));
    let cutoff = m.avoidance().robot_cutoff;
    assert!(
        cutoff > 0.0,
        "swarm_hex must enable non-neighbour repulsion"
    );
    let pot = m
        .edge_potentials()
        .iter()
        .copied()
        .min_by(|a, b| a.spacing().total_cmp(&b.spacing()))
        .expect("edges");
    let PairPotential::PaperSoft {
        repulsion: b,
        width: c,
        ..
    } = pot
    else {
        panic!("swarm_hex uses the paper potential")
    };
    let p: Vec<Vector2<f64>> = positions(&m).iter().map(|x| 0.6 * x).collect();
    let v: Vec<Vector2<f64>> = (0..p.len())
        .map(|i| Vector2::new((i as f64).sin(), (i as f64).cos()))
        .collect();
    let mut world = flotilla::world::World::new(
        m.avoidance(),
        m.obstacles(),
        m.shapes(),
        m.graph(),
        m.edge_potentials(),
    );
    world.update_index(&p);
    let mut checked_pairs = 0;
    for i in 0..p.len() {
        let mut grid = LocalField::default();
        world.add_robot_repulsion(i, &p, &v, &mut grid);
        let mut brute = LocalField::default();
        let nbrs: Vec<usize> = m.graph().neighbours(i).iter().map(|n| n.robot).collect();
        for j in 0..p.len() {
            let z = p[i] - p[j];
            if j == i || nbrs.contains(&j) || z.norm() >= cutoff {
                continue;
            }
            checked_pairs += 1;
            let e = (-z.norm_squared() / c).exp();
            let h =
                nalgebra::Matrix2::identity() * (-b * e) + z * z.transpose() * (2.0 * b * e / c);
            brute.gradient += 2.0 * (-b * e * z);
            brute.hessian += 2.0 * h;
            brute.rate_from_others -= 2.0 * h * v[j];
        }
        let scale = 1.0 + brute.hessian.norm();
        assert!(
            (grid.gradient - brute.gradient).norm() <= 1e-12 * scale,
            "robot {i}"
        );
        assert!(
            (grid.hessian - brute.hessian).norm() <= 1e-12 * scale,
            "robot {i}"
        );
        assert!(
            (grid.rate_from_others - brute.rate_from_others).norm() <= 1e-12 * scale,
            "robot {i}"
        );
    }
    assert!(
        checked_pairs > 50,
        "only {checked_pairs} non-neighbour pairs inside the cutoff"
    );
}

/// Every bit of a run's outcome: final states, estimates, the metrics without the wall time, and
/// how it ended (swarm_1000 with concurrent control cannot be resolved at its 2-ms step: its
/// discs sink 0.12 m into each other, and the physics plant stops at t = 1.076 s; the stop
/// must be the same one whatever the threads).
fn fingerprint(r: &flotilla::RunResult) -> (Vec<u64>, serde_json::Value) {
    let mut bits = Vec::new();
    for (s, th) in r.robots.iter().zip(&r.theta_hat) {
        bits.extend([s.position.x, s.position.y, s.heading, s.nu.x, s.nu.y].map(f64::to_bits));
        bits.extend(th.iter().map(|v| v.to_bits()));
    }
    let mut metrics = serde_json::to_value(&r.metrics).expect("serializes");
    metrics
        .as_object_mut()
        .expect("object")
        .remove("wall_time_secs");
    metrics["error"] = serde_json::Value::String(format!("{:?}", r.error));
    (bits, metrics)
}

/// swarm_1000 (1,000 robots, non-neighbour repulsion on) for `secs`, and the same with
/// concurrent control.
fn swarm_1000(secs: f64) -> (Model, Model) {
    let m = scenario::load(
        &crate::scenario("swarm_1000.toml"),
        Overrides {
            duration_secs: Some(secs),
            ..Default::default()
        },
    )
    .expect("loads");
    let concurrent = m
        .with_overrides(&Overrides {
            concurrent_control: Some(true),
            ..Default::default()
        })
        .expect("concurrent control");
    (m, concurrent)
}

/// Issue 5: with the laws evaluated in parallel, the number of threads changes not a single bit
/// of the outcome, on either plant (the physics plant also with concurrent control, whose
/// controller runs beside the engine), with the non-neighbour repulsion on.
#[test]
fn thread_count_changes_not_a_bit() {
    let (m, concurrent) = swarm_1000(2.0);
    for (m, plant) in [
        (&m, PlantKind::Ideal),
        (&m, PlantKind::Physics),
        (&concurrent, PlantKind::Physics),
    ] {
        let run_on = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .expect("thread pool");
            pool.install(|| {
                assert_eq!(rayon::current_num_threads(), threads);
                // the parallel path from 64 robots up, whatever the default threshold
                let opts = RunOptions {
                    parallel_from: Some(64),
                    ..Default::default()
                };
                fingerprint(&sim::run(m, plant, &mut [], opts))
            })
        };
        let one = run_on(1);
        for threads in [2, 3] {
            let other = run_on(threads);
            assert!(
                one.0 == other.0,
                "{plant:?}: final state differs between 1 and {threads} threads"
            );
            assert_eq!(one.1, other.1, "{plant:?}: metrics, 1 vs {threads} threads");
        }
    }
}

/// The edge pass (each edge's term once, read by both ends) against each robot summing its own
/// neighbours' potentials, on a perturbed 100-robot lattice with two leaders; and the plant's
/// lean entry point (`Controllers::forces`) against the full commands, to the bit.
#[test]
fn edge_terms_and_forces_match_the_per_robot_law() {
    use flotilla::adaptation::Theta;
    use flotilla::control::Command;
    let m = flotilla::scenario::lattice(100).expect("lattice");
    let mut robots = m.initial().to_vec();
    for (k, r) in robots.iter_mut().enumerate() {
        let a = k as f64;
        r.position += Vector2::new(0.03 * a.sin(), 0.02 * (1.7 * a).cos());
        r.nu = Vector2::new(0.01 * (a * 0.3).sin(), 0.012);
    }
    let theta: Vec<Theta> = (0..m.len())
        .map(|k| Theta::new(10.0 + k as f64 * 0.1, 0.5, 1.0))
        .collect();
    let mut ctrl = sim::Controllers::new(&m);
    let mut cmds = vec![Command::default(); m.len()];
    let mut rates = vec![Theta::zeros(); m.len()];
    let t = 3.25;
    ctrl.evaluate(t, &robots, &theta, &mut cmds, &mut rates);
    for (i, cmd) in cmds.iter().enumerate() {
        let p = robots[i].position;
        let mut g = Vector2::zeros();
        for nb in m.graph().neighbours(i) {
            let pot = &m.edge_potentials()[nb.edge];
            g += 2.0 * pot.gradient(p - robots[nb.robot].position);
        }
        if let Some(k) = m.leader_of()[i] {
            g += flotilla::potential::tracking(p - ctrl.leaders()[k].position).gradient;
        }
        assert!(
            (cmd.grad - g).norm() <= 1e-12 * (1.0 + g.norm()),
            "robot {i}: {} against {g}",
            cmd.grad
        );
    }
    let mut forces = vec![Vector2::zeros(); m.len()];
    let mut lean_rates = vec![Theta::zeros(); m.len()];
    ctrl.forces(t, &robots, None, &theta, &mut forces, &mut lean_rates);
    for i in 0..m.len() {
        assert_eq!(
            forces[i].map(f64::to_bits),
            cmds[i].force.map(f64::to_bits),
            "robot {i}"
        );
        assert_eq!(
            lean_rates[i].map(f64::to_bits),
            rates[i].map(f64::to_bits),
            "robot {i}"
        );
    }
}

/// Several runs sharing one pool (a parameter sweep): each run's polling task may be picked up
/// by a thread that waits inside another run's `join`. Every run still finishes, each with the
/// bits it has alone.
#[test]
fn runs_sharing_a_pool_finish_with_their_own_results() {
    let (base, concurrent) = swarm_1000(0.5);
    let cases = [
        (&base, PlantKind::Ideal),
        (&base, PlantKind::Physics),
        (&concurrent, PlantKind::Physics),
        (&base, PlantKind::Physics),
    ];
    let opts = || RunOptions {
        parallel_from: Some(64),
        ..Default::default()
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .expect("thread pool");
    let alone: Vec<_> = cases
        .iter()
        .map(|(m, plant)| pool.install(|| fingerprint(&sim::run(m, *plant, &mut [], opts()))))
        .collect();
    let shared: Vec<_> = pool.install(|| {
        use rayon::prelude::*;
        cases
            .par_iter()
            .map(|(m, plant)| fingerprint(&sim::run(m, *plant, &mut [], opts())))
            .collect()
    });
    for (k, (a, s)) in alone.iter().zip(&shared).enumerate() {
        assert!(
            a.0 == s.0,
            "case {k}: final state differs when runs share the pool"
        );
        assert_eq!(
            a.1, s.1,
            "case {k}: metrics differ when runs share the pool"
        );
    }
}
