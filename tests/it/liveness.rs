//! Liveness as a metric (issue "Safety that still gets there", item 3): `deadlocked_robots`
//! counts every robot stalled short of its goal (a leader: its virtual leader's point) or its
//! place (a follower: every edge to its neighbours at its spacing), and `metrics.json`'s
//! `safety` gives the time until every robot is there (`time_to_goals_secs`) and the fraction
//! that is there at the end (`reached_goal_fraction`), as do the studies' tables.
//!
//! The scenario: a leader at rest at its goal (2.5, 0) and one follower starting at the origin,
//! its place 0.5 m from the leader; a wall (x from 0.9 to 1.1 m, |y| ≤ 2 m) stands between them.
//! Everything lies on the x axis and the wall is symmetric about it, so every force and every
//! velocity has y = 0 exactly: the follower moves along the axis until the wall's potential
//! balances the pair's attraction (the CBF filter would stop it 0.15 m from the wall anyway),
//! and stays there, 1.43 m short of its place. Without the wall it gets there.

use flotilla::recording::MemoryObserver;
use flotilla::sim::{self, PlantKind, RunOptions};
use flotilla::{Model, Overrides};

const BLOCKED: &str = r#"name = "blocked_follower"
[simulation]
duration_secs = 20.0
dt_secs = 0.001
output_every_secs = 0.1
[robot]
kind = "point_mass"
mass_kg = 10.0
shape = { kind = "disc", radius_m = 0.125 }
[[robots]]
pose = [2.5, 0.0]
[[robots]]
pose = [0.0, 0.0]
[graph]
kind = "edges"
edges = [{ i = 0, j = 1, spacing_m = 0.5 }]
[potential]
kind = "paper"
attraction = 0.01
repulsion = 10.0
[controller]
variant = "without_neighbour_velocity"
k_d = 100.0
k_f = 10.0
[adaptation]
gamma = 20.0
bound = 50.0
theta_hat0 = [10.0]
[reference]
kind = "unicycle"
start = [2.5, 0.0, 0.0]
segments = [{ speed_mps = 0.0, turn_rate_radps = 0.0 }]
[[leaders]]
robot = 0
[[obstacles]]
name = "wall"
shape = { kind = "box", half_extents_m = [0.1, 2.0] }
position_m = [1.0, 0.0]
[safety]
filter = "cbf"
safety_distance_m = 0.27
obstacle_distance_m = 0.15
"#;

/// The wall's face towards the follower, m.
const WALL_FACE_X: f64 = 0.9;
/// The robots' disc radius, m.
const RADIUS: f64 = 0.125;
/// The defaults of `[safety]` (`goal_tolerance_m`, `deadlock_secs`, `stall_distance_m`).
const TOL: f64 = 0.05;
const DEADLOCK_SECS: f64 = 5.0;
const STALL: f64 = 0.02;

fn model(text: &str) -> Model {
    flotilla::scenario::parse(
        text,
        std::path::Path::new("blocked_follower.toml"),
        Overrides::default(),
    )
    .expect("valid")
}

/// The scenario without its wall.
fn free() -> String {
    let (a, b) = (
        BLOCKED.find("[[obstacles]]").expect("wall"),
        BLOCKED.find("[safety]").expect("safety"),
    );
    format!("{}{}", &BLOCKED[..a], &BLOCKED[b..])
}

fn run(m: &Model, plant: PlantKind) -> (flotilla::RunResult, MemoryObserver) {
    let mut mem = MemoryObserver::default();
    let r = sim::run(m, plant, &mut [&mut mem], RunOptions::default());
    assert!(r.error.is_none(), "{plant}: {:?}", r.error);
    (r, mem)
}

/// Each robot's distance from its goal (the leader, robot 0) or place (the follower, robot 1)
/// at every sample, computed here from the samples, independently of the report.
fn errors(mem: &MemoryObserver) -> Vec<[f64; 2]> {
    (mem.robots.iter().zip(&mem.leaders))
        .map(|(r, l)| {
            [
                (r[0].position - l[0].position).norm(),
                ((r[1].position - r[0].position).norm() - 0.5).abs(),
            ]
        })
        .collect()
}

#[test]
fn a_follower_blocked_by_a_wall_is_counted_deadlocked() {
    let m = model(BLOCKED);
    for plant in PlantKind::ALL {
        let (r, mem) = run(&m, plant);
        let s = r
            .metrics
            .safety
            .clone()
            .expect("a [safety] section reports");
        let e = errors(&mem);
        let last = e.last().expect("samples");
        // the leader is at its goal (the pair's attraction moves it by a · |z| ≈ 0.02 m), the
        // follower behind the wall, far from its place
        assert!(last[0] <= TOL, "{plant}: leader {}", last[0]);
        let p = r.robots[1].position;
        assert_eq!(p.y, 0.0, "{plant}: the motion stays on the axis");
        assert!(p.x < WALL_FACE_X - RADIUS, "{plant}: follower at {p}");
        assert!(
            last[1] > 1.4,
            "{plant}: follower {} from its place",
            last[1]
        );
        // and it has stopped: it moved less than the stall distance over the last 5 s
        let from = mem.t.iter().position(|&t| t >= 20.0 - DEADLOCK_SECS - 1e-9);
        let moved = (mem.robots[from.expect("a sample 5 s before the end")..].iter())
            .map(|r| (r[1].position - p).norm())
            .fold(0.0, f64::max);
        assert!(moved < STALL, "{plant}: moved {moved} m");
        // before: only leaders were counted, and this run reported 0
        assert_eq!(s.deadlocked_robots, 1, "{plant}: {s:?}");
        assert_eq!(s.reached_goal_fraction, 0.5, "{plant}");
        assert_eq!(s.time_to_goals_secs, None, "{plant}");
        assert_eq!(s.goal_reached_secs, None, "{plant}");
        // the follower's desired velocity points into the wall: the filter acted
        assert!(s.cbf_active_steps.expect("cbf") > 0, "{plant}");
    }
}

#[test]
fn without_the_wall_the_follower_reaches_its_place_at_the_time_the_samples_say() {
    let m = model(&free());
    for plant in PlantKind::ALL {
        let (r, mem) = run(&m, plant);
        let s = r.metrics.safety.clone().expect("report");
        assert_eq!(s.deadlocked_robots, 0, "{plant}");
        assert_eq!(s.reached_goal_fraction, 1.0, "{plant}");
        // the first sample from which both robots are within the tolerance, to the end
        let e = errors(&mem);
        let k = e
            .iter()
            .rposition(|e| e[0] > TOL || e[1] > TOL)
            .map_or(0, |k| k + 1);
        assert!(k < e.len(), "{plant}: never there");
        let t = s.time_to_goals_secs.expect("finite");
        assert_eq!(t, mem.t[k], "{plant}");
        // measured 7.7 s on all three plants: the follower starts 2 m short
        assert!((5.0..15.0).contains(&t), "{plant}: {t}");
        // with one edge between a leader and a follower, the formation is the same criterion
        assert_eq!(s.goal_reached_secs, Some(t), "{plant}");
    }
}

/// `metrics.json` carries the new keys beside the old ones, `null` where the goals are not
/// held at the end.
#[test]
fn metrics_json_has_the_liveness_figures() {
    let (r, _) = run(&model(BLOCKED), PlantKind::Kinematic);
    let json = serde_json::to_value(&r.metrics).expect("json");
    let s = &json["safety"];
    assert_eq!(s["deadlocked_robots"], 1);
    assert_eq!(s["reached_goal_fraction"], 0.5);
    assert!(s["time_to_goals_secs"].is_null(), "{s}");
    let (r, _) = run(&model(&free()), PlantKind::Kinematic);
    let json = serde_json::to_value(&r.metrics).expect("json");
    assert!(json["safety"]["time_to_goals_secs"].is_f64());
}

/// The studies' tables have the figures as columns: the wall in the way, and moved aside.
#[test]
fn a_study_tabulates_the_liveness_figures() {
    use crate::study::{ok, read, s, write_study};
    let tmp = tempfile::tempdir().expect("tempdir");
    let scenario = write_study(tmp.path(), "blocked.toml", BLOCKED);
    let study = format!(
        "name = \"liveness\"\nscenario = \"{}\"\nplants = [\"kinematic\"]\n\n[[axes]]\npath = \"obstacles[0].position_m\"\nvalues = [[1.0, 0.0], [1.0, 10.0]]\nlabels = [\"in_the_way\", \"aside\"]\n",
        s(&scenario)
    );
    let f = write_study(tmp.path(), "study.toml", &study);
    let out = tmp.path().join("out");
    ok(&["study", s(&f), "--out", s(&out)]);
    let runs = String::from_utf8(read(&out.join("runs.csv"))).expect("utf-8");
    let header: Vec<&str> = runs.lines().next().expect("header").split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).expect(name);
    let (dead, frac, time) = (
        col("deadlocked_robots"),
        col("reached_goal_fraction"),
        col("time_to_goals_secs"),
    );
    let rows: Vec<Vec<&str>> = runs
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    assert_eq!(rows.len(), 2, "{runs}");
    assert_eq!(
        (rows[0][dead], rows[0][frac], rows[0][time]),
        ("1", "0.5", "")
    );
    assert_eq!((rows[1][dead], rows[1][frac]), ("0", "1"), "{runs}");
    let t: f64 = rows[1][time].parse().expect("a time");
    assert!((5.0..15.0).contains(&t), "{t}");
}
