//! Laws of one's own through the public API only (issue 20): the paper's law re-implemented
//! from the raw view, law state on both plants and both integrators, every robot its own law,
//! the sensed entries, and the kinematic adapter.

use std::sync::Mutex;

use flotilla::adaptation::{Regressor, Theta};
use flotilla::control::{
    Body, Command, FOLLOWER_TURN_DEADBAND, FormationLaw, Gains, Kinematic, KinematicLaw, LawState,
    LawView, PairTerm, RobotController, SensedId, StateVar, Variant, Velocity,
};
use flotilla::potential::{self, PairPotential};
use flotilla::recording::MemoryObserver;
use flotilla::reference::perp;
use flotilla::scenario::file::IntegratorName;
use flotilla::scenario::{self, Model, Overrides};
use flotilla::sim::{self, Controllers, PlantKind, RunOptions, RunResult};
use nalgebra::{Matrix2, Vector2};

fn load(name: &str, o: Overrides) -> Model {
    scenario::load(&crate::scenario(name), o).expect("shipped scenario")
}

fn for_secs(duration: f64) -> Overrides {
    Overrides {
        duration_secs: Some(duration),
        ..Default::default()
    }
}

/// The paper's law (Sections 3 and 4) written again outside the crate from the raw view: each
/// neighbour's pair term is computed here from its sensed relative position `p_i − p_j`, not
/// read from the view, and every equation is this file's own.
struct PaperFromRaw {
    body: Body,
    gains: Gains,
    variant: Variant,
    is_leader: bool,
    /// The potential of the edge to each neighbour, by neighbour index.
    potentials: Vec<(usize, PairPotential)>,
}

impl PaperFromRaw {
    fn of(model: &Model, i: usize) -> Self {
        let c: &RobotController = &model.controllers()[i];
        Self {
            body: c.body,
            gains: c.gains,
            variant: c.variant,
            is_leader: c.is_leader,
            potentials: model
                .graph()
                .neighbours(i)
                .iter()
                .map(|nb| (nb.robot, model.edge_potentials()[nb.edge]))
                .collect(),
        }
    }

    fn potential(&self, j: usize) -> &PairPotential {
        &self
            .potentials
            .iter()
            .find(|(k, _)| *k == j)
            .expect("a neighbour")
            .1
    }

    /// `g = ∇_{p_i} J` and `ġ` along the robot's own motion `own_velocity`.
    fn field(
        &self,
        view: &LawView<'_>,
        own_velocity: Vector2<f64>,
    ) -> (Vector2<f64>, Vector2<f64>) {
        let use_nv = self.variant == Variant::WithNeighbourVelocity;
        let env = view.field;
        let mut g = env.gradient;
        let mut h_ii = env.hessian;
        let mut g_dot_others = if use_nv {
            env.rate_from_others
        } else {
            Vector2::zeros()
        };
        let (mut gx, mut gy) = (0.0, 0.0);
        let (mut hxx, mut hxy, mut hyy) = (0.0, 0.0, 0.0);
        for nb in view.neighbours() {
            // the raw measurement: z = p_i − p_j; the term 2∇J_ij(z), 2∂²J_ij(z) from it
            let t = PairTerm::at(self.potential(nb.index), nb.relative_position);
            gx += t.grad.x;
            gy += t.grad.y;
            hxx += t.hess[0];
            hxy += t.hess[1];
            hyy += t.hess[2];
            if use_nv {
                let v = nb.velocity;
                g_dot_others.x -= t.hess[0] * v.x + t.hess[1] * v.y;
                g_dot_others.y -= t.hess[1] * v.x + t.hess[2] * v.y;
            }
        }
        g += Vector2::new(gx, gy);
        h_ii += Matrix2::new(hxx, hxy, hxy, hyy);
        if let Some(r) = self.leader(view) {
            let ev = potential::tracking(view.own.position - r.position);
            g += ev.gradient;
            h_ii += ev.hessian;
            g_dot_others -= 2.0 * r.velocity;
        }
        (g, h_ii * own_velocity + g_dot_others)
    }

    fn leader<'a>(&self, view: &LawView<'a>) -> Option<&'a flotilla::reference::LeaderState> {
        if self.is_leader { view.leader } else { None }
    }
}

impl FormationLaw for PaperFromRaw {
    fn reads_neighbour_velocities(&self) -> bool {
        self.variant == Variant::WithNeighbourVelocity
    }

    fn command(&self, view: &LawView<'_>, _rate: &mut [f64]) -> Command {
        let own = view.own;
        let Gains { k_d, k_f, k_w, k_r } = self.gains;
        let leader = self.leader(view);
        match self.body {
            Body::PointMass => {
                let (g, g_dot) = self.field(view, own.velocity);
                let mut z_d_dot = -k_f * g; // (11)
                let mut z_r_ddot = Vector2::zeros();
                if let Some(r) = leader {
                    z_d_dot += r.velocity;
                    z_r_ddot = r.accel;
                }
                let s = own.velocity - z_d_dot; // (9)
                let y_col = match self.variant {
                    Variant::WithNeighbourVelocity => -k_f * g_dot + z_r_ddot, // (12)
                    Variant::WithoutNeighbourVelocity => z_r_ddot,             // (23)
                };
                let mut y = Regressor::zeros();
                y.set_column(0, &y_col);
                Command {
                    force: y * view.theta_hat - k_d * s, // (13)/(24)
                    regressor: y,
                    s,
                    nu_d: z_d_dot,
                    grad: g,
                }
            }
            Body::Unicycle { half_track: b } => {
                let h = own.facing;
                let n = perp(h);
                let w = own.turn_rate;
                let u = 0.5 * (own.nu.x + own.nu.y);
                let (g, g_dot) = self.field(view, u * h);
                let e_f = g.dot(&h);
                let e_f_dot = g_dot.dot(&h) + w * g.dot(&n);
                let (u_d, u_d_dot, w_d, w_d_dot);
                if let Some(r) = leader {
                    let dpsi = r.heading - own.heading;
                    let (sin_d, cos_d) = dpsi.sin_cos();
                    let dpsi_dot = r.turn_rate - w;
                    u_d = -k_f * e_f + r.speed * cos_d; // (36)
                    u_d_dot = -k_f * e_f_dot + r.speed_rate * cos_d - r.speed * sin_d * dpsi_dot;
                    let rel = r.position - own.position;
                    let e_bar = rel.dot(&n);
                    let e_bar_dot = r.velocity.dot(&n) - w * rel.dot(&h);
                    w_d = r.turn_rate + k_r * r.speed * e_bar + k_w * sin_d; // (37)
                    w_d_dot = r.turn_accel
                        + k_r * (r.speed_rate * e_bar + r.speed * e_bar_dot)
                        + k_w * cos_d * dpsi_dot;
                } else {
                    u_d = -k_f * e_f; // (38)
                    u_d_dot = -k_f * e_f_dot;
                    let gn = g.norm();
                    if gn < FOLLOWER_TURN_DEADBAND {
                        w_d = 0.0;
                        w_d_dot = 0.0;
                    } else {
                        let g_n = g.dot(&n);
                        let g_n_dot = g_dot.dot(&n) - w * e_f;
                        w_d = -k_w * g_n / gn; // (39)
                        w_d_dot = -k_w * (g_n_dot / gn - g_n * g.dot(&g_dot) / (gn * gn * gn));
                    }
                }
                let nu_d = Vector2::new(u_d + b * w_d, u_d - b * w_d);
                let nu_d_dot = Vector2::new(u_d_dot + b * w_d_dot, u_d_dot - b * w_d_dot);
                let s = own.nu - nu_d; // (42)
                let y = Regressor::new(
                    nu_d_dot.x,
                    nu_d_dot.y,
                    w * nu_d.y,
                    nu_d_dot.y,
                    nu_d_dot.x,
                    -w * nu_d.x,
                );
                Command {
                    force: y * view.theta_hat - k_d * s, // (44)
                    regressor: y,
                    s,
                    nu_d,
                    grad: g,
                }
            }
        }
    }
}

/// Largest distance between the two runs' robots over every output sample, m.
fn max_deviation(a: &MemoryObserver, b: &MemoryObserver) -> f64 {
    assert_eq!(a.t, b.t);
    (a.robots.iter().zip(&b.robots))
        .flat_map(|(ra, rb)| {
            ra.iter()
                .zip(rb)
                .map(|(x, y)| (x.position - y.position).norm())
        })
        .fold(0.0, f64::max)
}

fn run_mem<L: FormationLaw>(
    m: &Model,
    laws: &[L],
    plant: PlantKind,
) -> (RunResult, MemoryObserver) {
    let mut mem = MemoryObserver::default();
    let r = sim::run_with_laws(m, laws, plant, &mut [&mut mem], RunOptions::default());
    assert!(r.error.is_none(), "{plant:?}: {:?}", r.error);
    (r, mem)
}

/// Deliverable 5: the paper's law from relative positions, outside the crate, is the built-in
/// law to within 1e-12 m over the whole 600-s paper run, on both plants.
#[test]
fn the_papers_law_from_the_raw_view_reproduces_the_built_in_one() {
    let m = load("paper_circle.toml", Overrides::default());
    assert_eq!(m.duration(), 600.0);
    let raw: Vec<PaperFromRaw> = (0..m.len()).map(|i| PaperFromRaw::of(&m, i)).collect();
    for plant in [PlantKind::Ideal, PlantKind::Physics] {
        let (_, built_in) = run_mem(&m, m.controllers(), plant);
        let (_, outside) = run_mem(&m, &raw, plant);
        let dev = max_deviation(&built_in, &outside);
        eprintln!(
            "paper law from the raw view, {}: max deviation {dev:e} m",
            plant.name()
        );
        assert!(dev <= 1e-12, "{plant:?}: {dev}");
    }
}

/// Point masses: `τ = −k_p e − k_i ∫e − k_v ṗ_i + (robot 0) tracking`, `e` the sum over the
/// neighbours of `p_i − p_j − (c_i − c_j)`: integral action with the integral as continuous
/// state. Only robot 0 tracks its virtual leader (the square's places are fixed in the world).
struct Integral {
    /// This robot's place in the formation, and every robot's.
    places: Vec<Vector2<f64>>,
    k_p: f64,
    k_i: f64,
    k_v: f64,
}

impl FormationLaw for Integral {
    fn state(&self) -> LawState {
        LawState {
            continuous: vec![StateVar::new("int_ex", 0.0), StateVar::new("int_ey", 0.0)],
            sampled: Vec::new(),
        }
    }

    fn command(&self, view: &LawView<'_>, rate: &mut [f64]) -> Command {
        let c_i = self.places[view.index];
        let mut e = Vector2::zeros();
        for nb in view.neighbours() {
            e += nb.relative_position - (c_i - self.places[nb.index]);
        }
        let mut v_ref = Vector2::zeros();
        if let (0, Some(r)) = (view.index, view.leader) {
            e += view.own.position - r.position;
            v_ref = r.velocity;
        }
        rate[0] = e.x;
        rate[1] = e.y;
        let int = Vector2::new(view.state[0], view.state[1]);
        Command {
            force: -self.k_p * e - self.k_i * int - self.k_v * (view.own.velocity - v_ref),
            ..Command::default()
        }
    }
}

fn integral_laws(m: &Model) -> Vec<Integral> {
    let places: Vec<Vector2<f64>> = [(0.0, 0.0), (0.5, 0.0), (0.5, -0.5), (0.0, -0.5)]
        .iter()
        .map(|&(x, y)| Vector2::new(x, y))
        .collect();
    (0..m.len())
        .map(|_| Integral {
            places: places.clone(),
            k_p: 20.0,
            k_i: 5.0,
            k_v: 30.0,
        })
        .collect()
}

/// Target: a law with state on the ideal plant at `rtol = 1e-9` stays within 1e-8 m of the same
/// law with RK4 at 1 ms.
#[test]
fn law_state_at_rtol_1e_9_stays_within_1e_8_m_of_rk4_at_1_ms() {
    let rk4 = load(
        "holonomic_square.toml",
        Overrides {
            duration_secs: Some(60.0),
            dt_secs: Some(0.001),
            integrator: Some(IntegratorName::Rk4),
            ..Default::default()
        },
    );
    let tight = load(
        "holonomic_square.toml",
        Overrides {
            duration_secs: Some(60.0),
            integrator: Some(IntegratorName::Dopri5),
            rtol: Some(1e-9),
            ..Default::default()
        },
    );
    let laws = integral_laws(&rk4);
    let (ra, a) = run_mem(&rk4, &laws, PlantKind::Ideal);
    let (rb, b) = run_mem(&tight, &laws, PlantKind::Ideal);
    let dev = max_deviation(&a, &b);
    let state_dev = (ra.law_state.iter().zip(&rb.law_state))
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max);
    eprintln!(
        "integral law, dopri5 rtol 1e-9 vs RK4 1 ms: max deviation {dev:e} m, state {state_dev:e} m·s"
    );
    assert!(dev < 1e-8, "{dev}");
    // the integral moved (it is state the integrator carries, not a constant)
    assert!(
        ra.law_state.iter().any(|v| v.abs() > 1e-3),
        "{:?}",
        ra.law_state
    );
    // and it is on the physics plant too, one step per control period
    let (rp, _) = run_mem(&rk4, &laws, PlantKind::Physics);
    let phys_dev = (rp.law_state.iter().zip(&ra.law_state))
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max);
    assert!(
        phys_dev < 2e-2,
        "{phys_dev}: {:?} vs {:?}",
        rp.law_state,
        ra.law_state
    );
}

/// A law that pushes its robot along its own direction and claims every law equal: each robot
/// still runs its own (the bug of issue 20: all ran robot 0's).
#[derive(PartialEq)]
struct Push(Vector2<f64>);

impl FormationLaw for Push {
    fn command(&self, _view: &LawView<'_>, _rate: &mut [f64]) -> Command {
        Command {
            force: self.0,
            ..Command::default()
        }
    }
}

/// A law that holds its robot still.
struct Hold;

impl FormationLaw for Hold {
    fn command(&self, view: &LawView<'_>, _rate: &mut [f64]) -> Command {
        Command {
            force: -100.0 * view.own.velocity,
            ..Command::default()
        }
    }
}

#[test]
fn every_robot_runs_its_own_law_and_laws_mix_behind_dyn() {
    let m = load("holonomic_square.toml", for_secs(1.0));
    // outwards from the square: nobody meets anybody
    let dirs = [(0.0, 1.0), (1.0, 0.0), (0.0, -1.0), (0.0, 0.0)];
    let laws: Vec<Box<dyn FormationLaw>> = (0..m.len())
        .map(|i| -> Box<dyn FormationLaw> {
            if i == 3 {
                Box::new(Hold)
            } else {
                Box::new(Push(10.0 * Vector2::new(dirs[i].0, dirs[i].1)))
            }
        })
        .collect();
    for plant in [PlantKind::Ideal, PlantKind::Physics] {
        let r = sim::run_with_laws(&m, &laws, plant, &mut [], RunOptions::default());
        assert!(r.error.is_none(), "{:?}", r.error);
        for (i, d) in dirs.iter().enumerate().take(3) {
            let moved = r.robots[i].position - m.initial()[i].position;
            let want: Vector2<f64> = Vector2::new(d.0, d.1);
            // a = F/m = 1 m/s², 1 s: 0.5 m along its own direction
            // (Rapier's bodies lose a few per cent to damping)
            assert!(
                (moved - 0.5 * want).norm() < 3e-2,
                "{plant:?} robot {i}: {moved}"
            );
        }
        let held = r.robots[3].position - m.initial()[3].position;
        assert!(held.norm() < 1e-9, "{plant:?}: {held}");
    }
}

/// What a law saw: robot, time, neighbours (index, relative position, term), sensed entries.
type View = (
    usize,
    f64,
    Vec<(usize, Vector2<f64>, PairTerm)>,
    Vec<flotilla::control::SensedEntry>,
);

/// What the laws saw.
#[derive(Default)]
struct Seen {
    views: Mutex<Vec<View>>,
}

struct Recorder<'a> {
    seen: &'a Seen,
    radius: f64,
}

impl FormationLaw for Recorder<'_> {
    fn sensing_radius(&self) -> f64 {
        self.radius
    }

    fn command(&self, view: &LawView<'_>, _rate: &mut [f64]) -> Command {
        let nbrs = view
            .neighbours()
            .map(|n| (n.index, n.relative_position, n.term))
            .collect();
        self.seen
            .views
            .lock()
            .expect("lock")
            .push((view.index, view.time, nbrs, view.sensed()));
        Command::default()
    }
}

/// Deliverable 1: neighbours by index with their exact relative positions next to their pair
/// terms; robots and obstacles within the sensing radius as entries with parry's distances.
#[test]
fn the_view_shows_neighbours_by_index_and_sensed_robots_and_obstacles() {
    let m = load("obstacle_course.toml", for_secs(1.0));
    let seen = Seen::default();
    let laws: Vec<Recorder<'_>> = (0..m.len())
        .map(|_| Recorder {
            seen: &seen,
            radius: 3.0,
        })
        .collect();
    let n = m.len();
    let mut ctrl = Controllers::with_laws(&m, &laws);
    let mut cmds = vec![Command::default(); n];
    let mut rates = vec![Theta::zeros(); n];
    ctrl.evaluate(0.25, m.initial(), m.theta_hat0(), &mut cmds, &mut rates);
    let views = seen.views.lock().expect("lock");
    assert_eq!(views.len(), n);
    let mut obstacles_seen = 0;
    for (i, t, nbrs, sensed) in views.iter() {
        assert_eq!(*t, 0.25);
        let graph: Vec<usize> = m.graph().neighbours(*i).iter().map(|nb| nb.robot).collect();
        assert_eq!(nbrs.iter().map(|n| n.0).collect::<Vec<_>>(), graph);
        for (k, (j, z, term)) in nbrs.iter().enumerate() {
            let exact = m.initial()[*i].position - m.initial()[*j].position;
            assert_eq!(z, &exact, "robot {i}'s neighbour {j}");
            let pot = &m.edge_potentials()[m.graph().neighbours(*i)[k].edge];
            assert_eq!(term.grad, PairTerm::at(pot, exact).grad);
        }
        for e in sensed {
            assert!(e.distance < 3.0);
            assert!((e.normal.norm() - 1.0).abs() < 1e-12);
            match e.id {
                SensedId::Robot(j) => {
                    assert_ne!(j, *i);
                    let z = m.initial()[*i].position - m.initial()[j].position;
                    assert_eq!(e.relative_position, z);
                    assert_eq!(
                        e.neighbour,
                        m.graph().neighbours(*i).iter().any(|nb| nb.robot == j)
                    );
                }
                SensedId::Obstacle(k) => {
                    obstacles_seen += 1;
                    let r = &m.initial()[*i];
                    let d = flotilla::geometry::clearance_to_obstacle(
                        &m.shapes()[*i],
                        (r.position, r.heading),
                        &m.obstacles()[k],
                    );
                    assert!(
                        (d - e.distance.max(0.0)).abs() < 1e-9,
                        "{d} vs {}",
                        e.distance
                    );
                }
            }
        }
        // every other robot within 3 m of this one is there
        let near = (0..n)
            .filter(|&j| {
                j != *i && (m.initial()[*i].position - m.initial()[j].position).norm() < 2.5
            })
            .count();
        let robots_seen = sensed
            .iter()
            .filter(|e| matches!(e.id, SensedId::Robot(_)))
            .count();
        assert!(robots_seen >= near, "robot {i}: {robots_seen} < {near}");
    }
    assert!(
        obstacles_seen > 0,
        "the course's obstacles are within 3 m of someone"
    );
}

/// A law that counts its sampling instants (sampled state) and holds still.
struct Counter;

impl FormationLaw for Counter {
    fn state(&self) -> LawState {
        LawState {
            continuous: Vec::new(),
            sampled: vec![StateVar::new("periods", 0.0), StateVar::new("t_last", -1.0)],
        }
    }

    fn update_sampled(&self, view: &LawView<'_>, sampled: &mut [f64]) {
        assert!(view.time > view.sampled[1], "in time order");
        sampled[0] += 1.0;
        sampled[1] = view.time;
    }

    fn command(&self, view: &LawView<'_>, _rate: &mut [f64]) -> Command {
        Command {
            force: -10.0 * view.own.velocity,
            ..Command::default()
        }
    }
}

/// Sampled state is updated once per control period, in time order, on both plants and with
/// both kinds of integrator.
#[test]
fn sampled_state_is_updated_once_per_control_period() {
    let rk4 = load("holonomic_square.toml", for_secs(2.0));
    let pair = load(
        "holonomic_square.toml",
        Overrides {
            duration_secs: Some(2.0),
            rtol: Some(1e-6),
            ..Default::default()
        },
    );
    let laws: Vec<Counter> = (0..rk4.len()).map(|_| Counter).collect();
    for (m, plant, period) in [
        (&rk4, PlantKind::Ideal, rk4.dt()),
        (&pair, PlantKind::Ideal, pair.dt()),
        (&rk4, PlantKind::Physics, rk4.physics().control_period()),
    ] {
        let r = sim::run_with_laws(m, &laws, plant, &mut [], RunOptions::default());
        assert!(r.error.is_none(), "{:?}", r.error);
        let want = (2.0 / period).round();
        for s in r.law_sampled.chunks(2) {
            assert_eq!(s[0], want, "{plant:?} at {period}");
            assert!((s[1] - (2.0 - period)).abs() < 1e-9, "{}", s[1]);
        }
    }
}

/// A law with sampled state whose command reads it (the periods counted so far) and counts its
/// own calls; `pure` is what it says of itself (`FormationLaw::is_function_of_view`).
struct Tally<'a> {
    calls: &'a std::sync::atomic::AtomicUsize,
    pure: bool,
}

impl FormationLaw for Tally<'_> {
    fn is_function_of_view(&self) -> bool {
        self.pure
    }

    fn state(&self) -> LawState {
        LawState {
            continuous: Vec::new(),
            sampled: vec![StateVar::new("periods", 0.0)],
        }
    }

    fn update_sampled(&self, _view: &LawView<'_>, sampled: &mut [f64]) {
        sampled[0] += 1.0;
    }

    fn command(&self, view: &LawView<'_>, _rate: &mut [f64]) -> Command {
        self.calls
            .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        Command {
            force: view.sampled[0] * view.own.position - view.theta_hat[0] * view.own.velocity,
            ..Command::default()
        }
    }
}

/// A law that is a function of its view gets, at the sample, the command computed with its
/// sampled-state update (one call per robot, not two), equal to the bit to what a fresh
/// evaluation computes; any other input (here `θ̂`) is evaluated afresh; a law that is not
/// (`is_function_of_view` false) is called at every evaluation.
#[test]
fn the_evaluation_at_the_sample_gets_the_commands_computed_with_the_update() {
    use std::sync::atomic::{AtomicUsize, Ordering};
    let m = load("holonomic_square.toml", for_secs(1.0));
    let n = m.len();
    let robots: Vec<_> = m
        .initial()
        .iter()
        .enumerate()
        .map(|(i, r)| flotilla::plant::RobotState {
            nu: Vector2::new(0.1, -0.05 * i as f64),
            ..*r
        })
        .collect();
    let th = m.theta_hat0().to_vec();
    let other: Vec<Theta> = th.iter().map(|t| t * 2.0).collect();
    let evaluate = |pure: bool, theta: &[Theta]| {
        let calls = AtomicUsize::new(0);
        let laws: Vec<Tally<'_>> = (0..n)
            .map(|_| Tally {
                calls: &calls,
                pure,
            })
            .collect();
        let mut ctrl = Controllers::with_laws(&m, &laws);
        let (mut cmds, mut rates) = (vec![Command::default(); n], vec![Theta::zeros(); n]);
        ctrl.update_sampled_state(0.5, &robots, None, &th, &[]);
        let after_update = calls.load(Ordering::Relaxed);
        ctrl.evaluate(0.5, &robots, theta, &mut cmds, &mut rates);
        (after_update, calls.load(Ordering::Relaxed), cmds)
    };
    let (updated, total, held) = evaluate(true, &th);
    assert_eq!(
        (updated, total),
        (n, n),
        "one call per robot, with the update"
    );
    let (updated, total, fresh) = evaluate(false, &th);
    assert_eq!((updated, total), (0, n), "called at the evaluation only");
    for (a, b) in held.iter().zip(&fresh) {
        assert_eq!(a.force.x.to_bits(), b.force.x.to_bits());
        assert_eq!(a.force.y.to_bits(), b.force.y.to_bits());
    }
    // the sampled state read by the command is the updated one (1 period), not the initial 0
    assert!(
        held.iter()
            .zip(&robots)
            .all(|(c, r)| c.force.x != 0.0 || r.position.x == 0.0)
    );
    let (_, total, moved) = evaluate(true, &other);
    assert_eq!(total, 2 * n, "another θ̂ is evaluated afresh");
    let (_, _, moved_fresh) = evaluate(false, &other);
    assert!(
        moved
            .iter()
            .zip(&moved_fresh)
            .all(|(a, b)| a.force == b.force)
    );
    assert!(moved.iter().zip(&held).any(|(a, b)| a.force != b.force));
}

/// The laws' state goes into `trajectory.csv` under its names.
#[test]
fn law_state_is_written_under_its_names() {
    let m = load("holonomic_square.toml", for_secs(3.0));
    let laws = integral_laws(&m);
    let dir = tempfile::tempdir().expect("tempdir");
    let files = flotilla::app::run_laws_to_dir(
        &m,
        &laws,
        PlantKind::Ideal,
        dir.path(),
        &mut [],
        RunOptions::default(),
    )
    .expect("written");
    let text = std::fs::read_to_string(&files.trajectory).expect("csv");
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some("t,robot,x,y,vx,vy,theta_0,int_ex,int_ey")
    );
    let last: Vec<&str> = text.lines().last().expect("rows").split(',').collect();
    let int_ex: f64 = last[7].parse().expect("a number");
    assert_eq!(int_ex, files.result.law_state[6]);
}

/// A law with no potential leaves `grad` NaN, and the unicycle `V` of (46) is NaN: not a zero.
#[test]
fn a_law_without_potential_has_no_lyapunov_value() {
    let m = load("paper_circle.toml", for_secs(1.0));
    let laws: Vec<Hold> = (0..m.len()).map(|_| Hold).collect();
    let (_, mem) = run_mem(&m, &laws, PlantKind::Ideal);
    let snap = sim::Snapshot {
        t: mem.t[1],
        index: 1,
        robots: &mem.robots[1],
        theta_hat: &mem.theta_hat[1],
        leaders: &mem.leaders[1],
        commands: &mem.commands[1],
        plant: Default::default(),
        law: Default::default(),
    };
    assert!(mem.commands[1].iter().all(|c| c.grad.x.is_nan()));
    assert!(flotilla::lyapunov::lyapunov(&m, &snap, 0.1).is_nan());
}

/// A velocity-level distance-based law, closed by the adapter on both plants with the mass
/// unknown (θ̂ starts at (10, 0, 0) against θ* = (22.02, 0.86, 7.94)).
struct Consensus {
    /// Neighbour index and desired distance.
    spacing: Vec<(usize, f64)>,
}

impl KinematicLaw for Consensus {
    fn velocity(&self, view: &LawView<'_>) -> Velocity {
        let mut v = Vector2::zeros();
        for nb in view.neighbours() {
            let d = self
                .spacing
                .iter()
                .find(|o| o.0 == nb.index)
                .map_or(0.0, |o| o.1);
            let r = nb.distance();
            v -= 10.0 * (r * r - d * d) * nb.relative_position;
        }
        if let Some(r) = view.leader {
            v += r.velocity - 2.0 * (view.own.position - r.position);
        }
        Velocity::Point(v)
    }
}

#[test]
fn a_kinematic_law_runs_through_the_adapter_on_both_plants() {
    let m = load("paper_circle.toml", for_secs(60.0));
    let laws: Vec<Kinematic<Consensus>> = (0..m.len())
        .map(|i| {
            let c = &m.controllers()[i];
            let spacing = m
                .graph()
                .neighbours(i)
                .iter()
                .map(|nb| (nb.robot, m.edge_potentials()[nb.edge].spacing()))
                .collect();
            Kinematic::new(Consensus { spacing }, c.body, c.gains.k_d)
        })
        .collect();
    for plant in [PlantKind::Ideal, PlantKind::Physics] {
        let (r, _) = run_mem(&m, &laws, plant);
        let tracking = r
            .metrics
            .tracking_error_final
            .iter()
            .copied()
            .fold(0.0, f64::max);
        assert!(tracking < 0.05, "{plant:?}: {tracking}");
        // the adapter's filter state is law state, ν_d to within its lag
        assert_eq!(r.law_state.len(), 2 * m.len());
        // θ̂ adapted
        assert!(
            r.theta_hat
                .iter()
                .any(|t| (t - m.theta_hat0()[0]).norm() > 1e-3)
        );
    }
}

/// A point-mass law that holds its robot and drives its own `θ̂` outward at a constant rate
/// (`θ̂̇ = (20, 10, 0)` per second, overriding (15)) and keeps it in a ball of its own
/// (`bound: Some(b)`), none (`None`), or the scenario's `M_θ` (`Paper`: the default
/// projection, (16)'s discrete counterpart).
struct OwnEstimator {
    bound: Bound,
}

#[derive(Clone, Copy, PartialEq)]
enum Bound {
    Own(f64),
    Unbounded,
    Paper,
}

impl FormationLaw for OwnEstimator {
    fn command(&self, view: &LawView<'_>, _rate: &mut [f64]) -> Command {
        Command {
            force: -100.0 * view.own.velocity,
            ..Command::default()
        }
    }
    fn estimate_rate(&self, _view: &LawView<'_>, _command: &Command) -> Theta {
        Theta::new(20.0, 10.0, 0.0)
    }
    fn project_state(
        &self,
        adaptation: &flotilla::adaptation::AdaptiveLaw,
        theta_hat: &mut Theta,
        _state: &mut [f64],
    ) -> bool {
        match self.bound {
            Bound::Own(b) => flotilla::adaptation::keep_in_ball(theta_hat, b),
            Bound::Unbounded => false,
            Bound::Paper => flotilla::adaptation::keep_in_ball(theta_hat, adaptation.bound),
        }
    }
}

/// A law with no estimator: `θ̂` stays at `θ̂(0)`, to the bit.
struct NoEstimator;

impl FormationLaw for NoEstimator {
    fn command(&self, view: &LawView<'_>, _rate: &mut [f64]) -> Command {
        Command {
            force: -100.0 * view.own.velocity,
            ..Command::default()
        }
    }
    fn estimate_rate(&self, _view: &LawView<'_>, _command: &Command) -> Theta {
        Theta::zeros()
    }
    fn project_state(
        &self,
        _adaptation: &flotilla::adaptation::AdaptiveLaw,
        _theta_hat: &mut Theta,
        _state: &mut [f64],
    ) -> bool {
        false
    }
}

/// Issue 20, item 2: `θ̂` is one law's state. Its rate and its bound are the law's: the
/// scenario's `M_θ = 50` holds only for a law that keeps the paper's projection; a law of its
/// own keeps its own bound or none, and a law with no estimator keeps `θ̂(0)`. On RK4 at 10 ms,
/// on dopri5 (whose accepted steps and dense output are projected) and on physics.
#[test]
fn the_estimate_and_its_bound_are_the_laws() {
    let setups = [
        ("rk4", IntegratorName::Rk4, PlantKind::Ideal),
        ("dopri5", IntegratorName::Dopri5, PlantKind::Ideal),
        ("physics", IntegratorName::Rk4, PlantKind::Physics),
    ];
    for (name, integrator, plant) in setups {
        let m = load(
            "holonomic_square.toml",
            Overrides {
                duration_secs: Some(4.0),
                integrator: Some(integrator),
                ..Default::default()
            },
        );
        let bound = m.adaptation().bound;
        assert_eq!(bound, 50.0);
        let theta0 = m.theta_hat0()[0];
        // |θ̂(0) + t (20, 10, 0)| passes 50 at t ≈ 2 s and reaches ≈ 89 at 4 s unbounded
        let peak = |law: Bound| {
            let laws: Vec<OwnEstimator> =
                (0..m.len()).map(|_| OwnEstimator { bound: law }).collect();
            let (r, mem) = run_mem(&m, &laws, plant);
            let along = (mem.theta_hat.iter().flatten())
                .map(|t| t.norm())
                .fold(0.0, f64::max);
            let end = r.theta_hat.iter().map(|t| t.norm()).fold(0.0, f64::max);
            (along, end)
        };
        let (along, end) = peak(Bound::Paper);
        assert!(
            along <= bound * (1.0 + 1e-15) && end > bound * (1.0 - 1e-12),
            "{name}: paper bound: {along} {end}"
        );
        let (along, end) = peak(Bound::Own(30.0));
        assert!(
            along <= 30.0 * (1.0 + 1e-15) && end > 30.0 * (1.0 - 1e-12),
            "{name}: own bound: {along} {end}"
        );
        let (_, end) = peak(Bound::Unbounded);
        let free = (theta0 + 4.0 * Theta::new(20.0, 10.0, 0.0)).norm();
        assert!(
            (end - free).abs() < 1e-9 * free,
            "{name}: unbounded: {end} vs {free}"
        );

        let laws: Vec<NoEstimator> = (0..m.len()).map(|_| NoEstimator).collect();
        let (r, mem) = run_mem(&m, &laws, plant);
        for th in mem.theta_hat.iter().flatten().chain(&r.theta_hat) {
            assert_eq!(
                th.map(f64::to_bits),
                theta0.map(f64::to_bits),
                "{name}: no estimator"
            );
        }
    }
}
