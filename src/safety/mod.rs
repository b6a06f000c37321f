//! Safety filters: a stage between a law's kinematic part (the desired velocity it asks for) and
//! the dynamic adaptive layer that tracks it, chosen in the scenario's `[safety]` section.
//!
//! ```text
//! law's kinematic part ──ṗ_d──▶ safety filter ──ṗ_d*──▶ dynamic adaptive layer ──τ──▶ plant
//!   (11)/(36)-(39), or         (this module:          (Kinematic adapter: (42)-(45)
//!    a KinematicLaw)            none | cbf)             with (15)-(16))
//! ```
//!
//! **The CBF filter** (Ames et al. 2017, "Control barrier function based quadratic programs for
//! safety critical systems"; Wang, Ames and Egerstedt 2017, "Safety barrier certificates for
//! collision-free multirobot systems"). For every robot `j` and obstacle `o` that robot `i`
//! senses within `sensing_radius_m`, with the barrier
//!
//! ```text
//! h_ij = |p_i − p_j|² − D²          (robots; D = safety_distance_m, a centre distance)
//! h_io = |p_i − q_io|² − D_o²       (obstacles; q_io the obstacle's point closest to i's shape
//!                                    (parry), D_o = obstacle_distance_m)
//! ```
//!
//! robot `i` changes its desired velocity `v_d` as little as it can:
//!
//! ```text
//! v* = argmin |v − v_d|²  s.t.  2 (p_i − p_j)ᵀ v ≥ −½ γ(h_ij)   (half the responsibility,
//!                                                                  as Wang–Ames–Egerstedt)
//!                               2 (p_i − q_io)ᵀ v ≥ −γ(h_io)     (all of it: obstacles do not move)
//!                               |v| ≤ v_max                      (max_speed_mps)
//! ```
//!
//! If both robots of a pair comply, `ḣ_ij = 2 (p_i − p_j)ᵀ(ṗ_i − ṗ_j) ≥ −γ(h_ij)`, so `h ≥ 0` is
//! forward invariant for the *kinematic* model `ṗ = v*` (Ames et al. 2017, Prop. 1). Sampled
//! every `dt` and held (the kinematic plant, the physics plant's control period), the same
//! constraint gives `h_{k+1} ≥ h_k − γ(h_k) dt` (`h` is convex), the discrete-time condition of
//! Agrawal and Sreenath 2017: it keeps `h ≥ 0` only with `γ dt < 1` (linear) or
//! `γ dt h_reach² < 1` (cubic), which validation checks (`scenario::validate`,
//! `check_sampled_certificate`). `γ` is the
//! class-K function: `linear`, `γ(h) = γ h`, or `cubic`, `γ(h) = γ h³` (the Robotarium's
//! barrier certificates). The gradient of `|p_i − q_io|²` is `2(p_i − q_io)` exactly for a
//! convex obstacle (the squared distance to a convex set is differentiable with that gradient)
//! and a disc robot; for other shapes it is the gradient at the closest points.
//!
//! **Unicycles.** The decision variable is the velocity of the point a look-ahead `ℓ` ahead of
//! the axle (as the Robotarium does); the axle point moves with `ṗ = h hᵀ v`
//! (`u = hᵀv`, `crate::control::kinematic`), so each constraint `aᵀṗ ≥ b` on the axle is the
//! linear constraint `(h hᵀ a)ᵀ v ≥ b` on `v`: the barrier is kept on the axle positions that
//! the scenario's `h` is written in, not on the look-ahead points.
//!
//! **Infeasible programs** ([`qp::Solution::Infeasible`]: a robot boxed in by constraints it
//! cannot meet together within the speed bound; only possible once some `h < 0`, since `v = 0`
//! meets every constraint with `h ≥ 0`): the fallback is to brake, `v* = 0`, and the event is
//! counted (`cbf_infeasible` in the law state and `metrics.json`'s `safety`). Never a panic, never
//! NaN.
//!
//! **Where the paper's law gets the filter.** With `[safety] filter = "cbf"`, each robot runs
//! the paper's kinematic part ([`PaperKinematic`]: `ż_d` of (11) for point masses, `(u_d, ω_d)`
//! of (36)-(39) for unicycles) through the filter and then the [`Kinematic`](crate::control::Kinematic) adapter's dynamic
//! adaptive layer ((13) / (42)-(45) with (15)-(16)). The filtered velocity has no analytic rate,
//! so the regressor's `ν̇_d` is the adapter's dirty derivative (time constant
//! `crate::control::kinematic::DEFAULT_FILTER`). A law of one's own gets the same filter from
//! the scenario through [`Model::guarded`](crate::Model::guarded). With `filter = "none"` (the default, and
//! with no `[safety]` section) the paper's laws run exactly as before.
//!
//! | code name            | symbol  | unit            |
//! |----------------------|---------|-----------------|
//! | `safety_distance`    | `D`     | m               |
//! | `obstacle_distance`  | `D_o`   | m               |
//! | `gamma`              | `γ`     | 1/s (linear), 1/(s·m⁴) (cubic) |
//! | `max_speed`          | `v_max` | m/s             |
//! | `h`                  | `h`     | m²              |
//! | `look_ahead`         | `ℓ`     | m               |

pub(crate) mod law;
pub mod qp;
pub(crate) mod report;

use nalgebra::Vector2;

use crate::control::view::{LawView, SensedId};
use crate::control::{Body, Velocity};
pub use law::{Filtered, Guarded, PaperKinematic};
pub(crate) use qp::{HalfPlane, Solution};
pub use report::{SafetyAccumulator, SafetyReport};

/// The class-K function `γ(·)` of `ḣ ≥ −γ(h)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ClassK {
    /// `γ(h) = γ h`.
    Linear,
    /// `γ(h) = γ h³` (the Robotarium's barrier certificates).
    Cubic,
}

/// The CBF filter's parameters (`[safety]` with `filter = "cbf"`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CbfConfig {
    /// `γ` (see [`ClassK`]); typical: 1–5 /s linear, and well below `K_D/m` on the ideal and
    /// physics plants, whose dynamic layer lags the filtered velocity (validation refuses
    /// `γ·dt ≥ 1` at the sampled step, see the module doc).
    pub gamma: f64,
    /// The class-K function.
    pub class_k: ClassK,
    /// `D`, the centre distance two robots keep, m (typical: the two radii plus a margin).
    pub safety_distance: f64,
    /// `D_o`, the distance a robot's centre keeps from an obstacle's closest point, m.
    pub obstacle_distance: f64,
    /// `v_max`, m/s.
    pub max_speed: f64,
    /// Robots and obstacles closer than this (closest-point distance between shapes) are
    /// constrained, m.
    pub sensing_radius: f64,
    /// `ℓ`, unicycles' look-ahead, m.
    pub look_ahead: f64,
    /// When the program is solved (see [`SolveEvery`]).
    pub solve_every: SolveEvery,
    /// `κ`, the right-hand rule's bias (0: none; [`right_hand`]).
    pub right_hand: f64,
}

/// How far ahead the right-hand rule looks, in units of `D`.
const RH_REACH: f64 = 4.0;

/// The right-hand rule of deadlock resolution: the desired velocity `v_d` bent to the right of
/// every robot it heads for within `4D`, before the filter, `v_d + κ |v_d| Σ_j w_j r̂_j⊥`, with
/// `r̂_j` the unit vector to robot `j`, `r̂_j⊥` it turned by −90°, and
/// `w_j = max(0, cos∠(v_d, r̂_j)) · clamp((4 − |r_j|/D)/3, 0, 1)`. Every robot yields to the right,
/// so robots that meet head-on pass each other and a ring of them swirls instead of stopping
/// face to face (the right-hand rule of Zhou, Wang, Bandyopadhyay and Schwager, "Fast, on-line
/// collision avoidance for dynamic vehicles using buffered Voronoi cells", IEEE RA-L 2(2), 2017;
/// a decentralized, deterministic form of the perturbation Wang, Ames and Egerstedt 2017 apply
/// to leave a deadlock). The filter then acts on the bent velocity as on any other: what it
/// keeps is `h ≥ 0` (the constraints are the same), what it gives up is the minimal change to
/// the law's own velocity near other robots.
///
/// In a scenario, `[safety] right_hand = κ` with `filter = "cbf"`: the exact swap of 8 robots,
/// which the filter alone leaves stopped, then finishes with `h ≥ 0`.
///
/// ```
/// use flotilla::sim::{self, PlantKind, RunOptions};
/// let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/studies/safety/swap_8.toml");
/// let text = std::fs::read_to_string(&path)?.replace(
///     "filter = \"none\"",
///     "filter = \"cbf\"\nmax_speed_mps = 1.0\nsensing_radius_m = 1.0\nright_hand = 1.0",
/// );
/// let o = flotilla::Overrides { duration_secs: Some(60.0), ..Default::default() };
/// let model = flotilla::scenario::parse(&text, &path, o)?;
/// let r = sim::run(&model, PlantKind::Kinematic, &mut [], RunOptions::default());
/// let s = r.metrics.safety.expect("a [safety] section reports");
/// assert_eq!(s.reached_goal_fraction, 1.0);
/// assert!(s.h_min_m2.expect("pairs") >= -1e-12);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn right_hand(cfg: &CbfConfig, view: &LawView<'_>, v_d: Vector2<f64>) -> Vector2<f64> {
    let speed = v_d.norm();
    if cfg.right_hand == 0.0 || speed == 0.0 {
        return v_d;
    }
    let d = cfg.safety_distance;
    let mut bend = Vector2::zeros();
    view.for_each_sensed(|e| {
        if let SensedId::Robot(_) = e.id {
            let r = -e.relative_position; // p_j − p_i
            let dist = r.norm();
            if dist > 0.0 {
                let ahead = (v_d.dot(&r) / (speed * dist)).max(0.0);
                let near = ((RH_REACH - dist / d) / (RH_REACH - 1.0)).clamp(0.0, 1.0);
                bend += ahead * near * Vector2::new(r.y, -r.x) / dist;
            }
        }
    });
    v_d + cfg.right_hand * speed * bend
}

/// When the CBF filter solves its program: `[safety] solve_every`.
///
/// ```
/// use flotilla::safety::{Filter, SolveEvery};
/// use flotilla::sim::{self, PlantKind, RunOptions};
///
/// let square = std::fs::read_to_string(concat!(
///     env!("CARGO_MANIFEST_DIR"),
///     "/assets/scenarios/holonomic_square.toml"
/// ))?;
/// let with = |every: &str| {
///     let text = format!("{square}\n[safety]\nfilter = \"cbf\"\nsafety_distance_m = 0.35\nsolve_every = \"{every}\"\n");
///     let o = flotilla::Overrides { duration_secs: Some(3.0), ..Default::default() };
///     flotilla::scenario::parse(&text, std::path::Path::new("square.toml"), o)
/// };
/// let (every, held) = (with("evaluation")?, with("control_period")?);
/// let Some(Filter::Cbf(cfg)) = held.safety().map(|s| s.filter) else { panic!("a CBF") };
/// assert_eq!(cfg.solve_every, SolveEvery::ControlPeriod);
/// // the physics plant evaluates its commands at the samples only: the same run
/// let run = |m, plant| sim::run(m, plant, &mut [], RunOptions::default());
/// assert_eq!(run(&every, PlantKind::Physics).robots, run(&held, PlantKind::Physics).robots);
/// // the ideal plant holds the filtered velocity between samples: another run
/// assert_ne!(run(&every, PlantKind::Ideal).robots, run(&held, PlantKind::Ideal).robots);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SolveEvery {
    /// At every evaluation of the laws (the default): a continuous-time feedback, solved at
    /// each stage of the ideal plant's integrator, as the certificate `h ≥ 0` of the module
    /// doc assumes.
    #[default]
    Evaluation,
    /// Once per control period, at its sample, and the filtered velocity held until the next
    /// (a zero-order hold, as a robot's controller running at the control rate does). The same
    /// as [`Self::Evaluation`] wherever the laws are evaluated only at the samples (the
    /// physics and kinematic plants' commands); on the ideal plant the integrator's other
    /// stages reuse the sample's answer, which costs one filter per period instead of one
    /// per stage, and `h ≥ 0` then holds at the samples, with the hold's `O(dt)` in between.
    ControlPeriod,
}

impl CbfConfig {
    /// `γ(h)`.
    #[inline]
    pub fn class_k(&self, h: f64) -> f64 {
        match self.class_k {
            ClassK::Linear => self.gamma * h,
            ClassK::Cubic => self.gamma * h * h * h,
        }
    }
}

/// Which filter runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Filter {
    /// None: the law's desired velocity goes to the dynamic layer unchanged.
    None,
    /// The CBF filter of the module doc.
    Cbf(CbfConfig),
}

/// The scenario's `[safety]`: the filter, and the settings of the safety figures of
/// `metrics.json` (present exactly when the scenario has a `[safety]` section).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Safety {
    /// The filter.
    pub filter: Filter,
    /// `D` of the reported `h_min` (the filter's when it is on), m.
    pub safety_distance: f64,
    /// A leader is at its goal within this distance of its reference point, and a follower at
    /// its place when every edge to a neighbour is within it of its spacing, m; the formation
    /// is reached when every leader is and every edge is within it of its spacing (see
    /// `report`'s module doc).
    pub goal_tolerance: f64,
    /// A robot short of its goal or place that moved less than `stall_distance` over the last
    /// `deadlock_secs` of the run is deadlocked, s.
    pub deadlock_secs: f64,
    /// See `deadlock_secs`, m.
    pub stall_distance: f64,
}

/// What the filter did at one evaluation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Outcome {
    /// `v*` (the braking fallback `0` when infeasible), m/s.
    pub velocity: Vector2<f64>,
    /// Whether `v* ≠ v_d`.
    pub active: bool,
    /// Whether the program was infeasible.
    pub infeasible: bool,
    /// The smallest `h` over the sensed robots and obstacles (`+∞`: none), m².
    pub h_min: f64,
}

/// The CBF filter of robot `i` on its view: `v_d` (for unicycles, the look-ahead point's
/// velocity) in, [`Outcome`] out. `scratch` holds the constraints (kept by the caller so
/// that an evaluation allocates nothing once it has grown).
pub fn cbf(
    cfg: &CbfConfig,
    body: Body,
    view: &LawView<'_>,
    v_d: Vector2<f64>,
    scratch: &mut Vec<HalfPlane>,
) -> Outcome {
    cbf_from(cfg, body, view, v_d, scratch, &mut qp::ActiveSet::default())
}

/// [`cbf`] with the program solved by [`qp::solve_from`] from `guess` (the robot's last
/// active set, left updated in it): the same outcome to the bit, found sooner when the guess
/// is right. The constraints are in the order of [`LawView::for_each_sensed`], so a guess
/// stays right while the robot senses the same robots and obstacles.
pub(crate) fn cbf_from(
    cfg: &CbfConfig,
    body: Body,
    view: &LawView<'_>,
    v_d: Vector2<f64>,
    scratch: &mut Vec<HalfPlane>,
    guess: &mut qp::ActiveSet,
) -> Outcome {
    scratch.clear();
    let mut h_min = f64::INFINITY;
    let facing = view.own.facing;
    view.for_each_sensed_within(cfg.sensing_radius, |id, dp| {
        let (h, share) = match id {
            // Wang–Ames–Egerstedt 2017: each robot of a pair takes half of −γ(h)
            SensedId::Robot(_) => (
                dp.norm_squared() - cfg.safety_distance * cfg.safety_distance,
                0.5,
            ),
            SensedId::Obstacle(_) => (
                dp.norm_squared() - cfg.obstacle_distance * cfg.obstacle_distance,
                1.0,
            ),
        };
        h_min = h_min.min(h);
        // ḣ = 2 dpᵀ ṗ_i ≥ −share·γ(h)
        let a = 2.0 * dp;
        let normal = match body {
            Body::PointMass => a,
            // ṗ_axle = h hᵀ v (see the module doc)
            Body::Unicycle { .. } => facing * facing.dot(&a),
        };
        scratch.push(HalfPlane {
            normal,
            bound: -share * cfg.class_k(h),
        });
    });
    match qp::solve_from(v_d, scratch, cfg.max_speed, guess) {
        Solution::Optimal { velocity, modified } => Outcome {
            velocity,
            active: modified,
            infeasible: false,
            h_min,
        },
        Solution::Infeasible => Outcome {
            velocity: Vector2::zeros(),
            active: true,
            infeasible: true,
            h_min,
        },
    }
}

/// The velocity the filter works on for a law's [`Velocity`]: `ṗ_d` for point masses (a
/// unicycle command becomes `u_d h`), the look-ahead point's `u_d h + ℓ ω_d n` for unicycles.
pub fn filtered_variable(
    body: Body,
    facing: Vector2<f64>,
    look_ahead: f64,
    v: Velocity,
) -> Vector2<f64> {
    match (body, v) {
        (_, Velocity::Point(p)) => p,
        (Body::PointMass, Velocity::Unicycle { speed, .. }) => speed * facing,
        (Body::Unicycle { .. }, Velocity::Unicycle { speed, turn_rate }) => {
            speed * facing + look_ahead * turn_rate * crate::reference::perp(facing)
        }
    }
}
