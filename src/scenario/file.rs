//! The scenario file as the user writes it (TOML, parsed with serde, unknown keys rejected).
//! Nothing here is checked beyond types; `super::validate` turns it into a [`super::Model`].

use serde::{Deserialize, Serialize};

/// Top level of a scenario file.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ScenarioFile {
    /// Name of the scenario (default: the file's stem); names the output folder.
    pub name: Option<String>,
    /// Free text.
    #[serde(default)]
    pub description: String,
    /// Time settings.
    pub simulation: SimulationSection,
    /// The robot model shared by every robot (each may override its mass).
    pub robot: RobotSection,
    /// A generated formation (lattice, ring, line or given points): replaces `[[robots]]`,
    /// `[graph]` and `[[leaders]]`, which must then be absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub formation: Option<FormationSection>,
    /// One entry per robot, in index order (absent with `[formation]`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub robots: Vec<RobotEntry>,
    /// Communication graph (absent with `[formation]`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub graph: Option<GraphSection>,
    /// Pair potential `J_ij`.
    pub potential: PotentialSection,
    /// Gains and variant of the law.
    pub controller: ControllerSection,
    /// B-MRAC adaptive law.
    pub adaptation: AdaptationSection,
    /// Trajectory of virtual leader 1.
    pub reference: ReferenceSection,
    /// Which robots lead, and their virtual leaders' offsets (absent with `[formation]`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub leaders: Vec<LeaderEntry>,
    /// Further named references, for leaders of other formations (`leaders[k].reference`).
    #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub references: std::collections::BTreeMap<String, ReferenceSection>,
    /// Physics-plant settings (defaults when absent).
    #[serde(default)]
    pub physics: PhysicsSection,
    /// Fixed obstacles.
    #[serde(default)]
    pub obstacles: Vec<ObstacleEntry>,
    /// Obstacle-avoidance and non-neighbour repulsion settings.
    #[serde(default)]
    pub avoidance: AvoidanceSection,
    /// The safety filter between the laws' desired velocity and the dynamic layer, and the
    /// safety figures of `metrics.json` (absent: no filter, no figures).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub safety: Option<SafetySection>,
}

/// `[simulation]`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SimulationSection {
    /// Length of the run, s.
    pub duration_secs: f64,
    /// RK4 step of the ideal plant, s. With an error-controlled `integrator` it only sets
    /// the budget: such a run may take at most `duration_secs / dt_secs` steps.
    pub dt_secs: f64,
    /// Interval between output samples, s (a whole multiple of every step used).
    pub output_every_secs: f64,
    /// How the ideal plant integrates: `rk4` (fixed step `dt_secs`, the default), or the
    /// error-controlled pairs `dopri5` (Dormand–Prince 5(4)) and `dop853` (8(5,3)) on
    /// `rtol`/`atol`. The physics plant ignores it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub integrator: Option<IntegratorName>,
    /// Relative tolerance of the local error (error-controlled integrators only; default
    /// 1e-6, accepted from 1e-13 to 0.1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rtol: Option<f64>,
    /// Absolute tolerance of the local error, in each state component's unit (m, rad, m/s,
    /// the estimates' units); default: `rtol`; accepted from 1e-16 to 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub atol: Option<f64>,
}

/// `[simulation] integrator`.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum IntegratorName {
    /// Classical Runge–Kutta at the fixed step `dt_secs`.
    Rk4,
    /// Dormand–Prince 5(4) with error control and 4th-order dense output.
    Dopri5,
    /// Hairer's DOP853, 8(5,3), with error control and 7th-order dense output.
    Dop853,
}

impl IntegratorName {
    /// Every integrator, in the order the CLI lists them.
    pub const ALL: [IntegratorName; 3] = [Self::Rk4, Self::Dopri5, Self::Dop853];

    /// `rk4`, `dopri5`, `dop853`: the name in a scenario file.
    pub fn name(self) -> &'static str {
        match self {
            Self::Rk4 => "rk4",
            Self::Dopri5 => "dopri5",
            Self::Dop853 => "dop853",
        }
    }
}

/// Robot model kinds.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum RobotKind {
    /// Dynamic unicycle (spec §2).
    Unicycle,
    /// Planar point mass (spec §5).
    PointMass,
}

impl RobotKind {
    /// Unknown parameters the adaptive law estimates: `θ* = (m11, m12, c)` for a unicycle
    /// (spec §4), the mass for a point mass (spec §5); the first this many slots of `θ̂`.
    pub fn n_params(self) -> usize {
        match self {
            Self::Unicycle => 3,
            Self::PointMass => 1,
        }
    }
}

/// `[robot]`: the shared physical model.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RobotSection {
    /// `unicycle` or `point_mass`.
    pub kind: RobotKind,
    /// `m`, kg.
    pub mass_kg: f64,
    /// `I_c`, kg·m² (unicycles).
    pub yaw_inertia_com_kgm2: Option<f64>,
    /// `d_c`, m (unicycles).
    pub com_offset_m: Option<f64>,
    /// `b`, m (unicycles).
    pub half_track_m: Option<f64>,
    /// Collision shape; default a disc of radius 0.125 m centred on the centre of mass.
    pub shape: Option<ShapeEntry>,
}

/// Fixed-length arrays of numbers that refuse extra values: serde's `[f64; N]` stops reading
/// after `N` values and would silently ignore `[1, 2, 3]` where a pair is expected.
mod exact {
    use serde::de::{Error, SeqAccess, Visitor};
    use serde::{Deserialize, Deserializer};

    struct Exact<const N: usize>([f64; N]);

    impl<'de, const N: usize> Deserialize<'de> for Exact<N> {
        fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
            struct V<const N: usize>;
            impl<'de, const N: usize> Visitor<'de> for V<N> {
                type Value = Exact<N>;
                fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                    write!(f, "an array of exactly {N} numbers")
                }
                fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Exact<N>, A::Error> {
                    let mut out = [0.0; N];
                    let mut len = 0;
                    while let Some(x) = seq.next_element::<f64>()? {
                        if len < N {
                            out[len] = x;
                        }
                        len += 1;
                    }
                    if len == N {
                        Ok(Exact(out))
                    } else {
                        Err(A::Error::invalid_length(len, &self))
                    }
                }
            }
            d.deserialize_seq(V::<N>)
        }
    }

    pub fn array<'de, D: Deserializer<'de>, const N: usize>(d: D) -> Result<[f64; N], D::Error> {
        Exact::<N>::deserialize(d).map(|e| e.0)
    }

    pub fn option<'de, D: Deserializer<'de>, const N: usize>(
        d: D,
    ) -> Result<Option<[f64; N]>, D::Error> {
        Option::<Exact<N>>::deserialize(d).map(|o| o.map(|e| e.0))
    }

    pub fn rows<'de, D: Deserializer<'de>, const N: usize>(
        d: D,
    ) -> Result<Vec<[f64; N]>, D::Error> {
        Vec::<Exact<N>>::deserialize(d).map(|v| v.into_iter().map(|e| e.0).collect())
    }
}

/// A shape as written in a file.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ShapeEntry {
    /// Disc.
    Disc {
        /// m.
        radius_m: f64,
        /// Centre in the body frame, m (default: the centre of mass).
        #[serde(default, deserialize_with = "exact::option")]
        offset_m: Option<[f64; 2]>,
    },
    /// Rectangle.
    Box {
        /// Half extents, m.
        #[serde(deserialize_with = "exact::array")]
        half_extents_m: [f64; 2],
        /// Centre in the body frame, m (default: the centre of mass).
        #[serde(default, deserialize_with = "exact::option")]
        offset_m: Option<[f64; 2]>,
    },
    /// Capsule along the body's x axis.
    Capsule {
        /// m.
        half_length_m: f64,
        /// m.
        radius_m: f64,
        /// Centre in the body frame, m (default: the centre of mass).
        #[serde(default, deserialize_with = "exact::option")]
        offset_m: Option<[f64; 2]>,
    },
    /// Convex polygon, vertices counter-clockwise in the body frame (m).
    Polygon {
        /// Vertices, m.
        #[serde(deserialize_with = "exact::rows")]
        vertices_m: Vec<[f64; 2]>,
    },
}

/// `[[robots]]`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RobotEntry {
    /// `[x, y, ψ]` (m, m, rad) for unicycles, `[x, y]` for point masses.
    pub pose: Vec<f64>,
    /// Initial velocity: `[u, ω]` (m/s, rad/s) for unicycles, `[v_x, v_y]` for point masses.
    #[serde(default, deserialize_with = "exact::option")]
    pub velocity: Option<[f64; 2]>,
    /// Initial estimate, overriding `[adaptation] theta_hat0`.
    pub theta_hat0: Option<Vec<f64>>,
    /// Mass override, kg (point masses).
    pub mass_kg: Option<f64>,
}

/// Shapes of a generated formation.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum FormationShape {
    /// Triangular lattice (every robot has up to 6 neighbours at `spacing_m`): the `count`
    /// lattice points nearest the centre, a roughly round patch. Point 0 is the centre; the
    /// others follow by distance from it, then by angle from the +x axis (point 1 is `(d, 0)`).
    Hexagonal,
    /// Square lattice, `⌈√count⌉` columns filled row by row: point `k` at
    /// `d (k mod cols, k div cols)`.
    Square,
    /// `count` points on a circle whose chord between consecutive points is `spacing_m`:
    /// point `k` at angle `2πk/count` about the centre.
    Ring,
    /// `count` points along the formation frame's x axis, `spacing_m` apart: point `k` at
    /// `(k d, 0)`.
    Line,
    /// The points of `points_m`.
    Points,
}

/// How the initial positions are perturbed off the formation.
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum PerturbationKind {
    /// Each coordinate uniform in `[−perturbation_m, perturbation_m]`.
    #[default]
    Uniform,
    /// Each coordinate Gaussian with standard deviation `perturbation_m`.
    Gaussian,
}

/// `[formation]`: robots, graph and leaders generated from a shape.
///
/// Robot `i` is point `i`. The points `q_i` live in the formation frame, which is virtual
/// leader 1's frame at `t = 0`: robot `i` starts at `p_r1(0) + Rot(ψ_r1(0)) (q_i − q_l1)`, `l1`
/// being the first entry of `leaders`, plus the perturbation (in the world frame, drawn for
/// robot 0's x and y, then robot 1's, …). Virtual leader `k` sits at `δ_k = q_lk − q_l1`, so
/// (8) holds. Edges link pairs whose distance is at most `neighbour_radius` lattice constants,
/// with `d_ij` their distance in the shape.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct FormationSection {
    /// `hexagonal`, `square`, `ring`, `line` or `points`.
    pub shape: FormationShape,
    /// Number of robots (for `points`: optional, and if given, the number of points).
    pub count: Option<usize>,
    /// Lattice constant `d`, m: the nearest-neighbour distance (not for `points`).
    pub spacing_m: Option<f64>,
    /// For `points`: the points `[x, y]` in the formation frame, m.
    #[serde(
        default,
        deserialize_with = "exact::rows",
        skip_serializing_if = "Vec::is_empty"
    )]
    pub points_m: Vec<[f64; 2]>,
    /// Edges link every pair at most `neighbour_radius · spacing_m` apart (for `points`: this
    /// many times the smallest point distance). Default 1.01 (nearest neighbours; a rigid
    /// triangulation for `hexagonal`), but 1.5 for `square` (sides and diagonals: the sides
    /// alone would not be rigid). Not for `ring` (ring neighbours) or `line` (the chain).
    pub neighbour_radius: Option<f64>,
    /// Size of the seeded perturbation of the initial positions, m (default 0).
    #[serde(default)]
    pub perturbation_m: f64,
    /// `uniform` (default) or `gaussian`.
    #[serde(default)]
    pub perturbation: PerturbationKind,
    /// Seed of the perturbation (ChaCha8; same seed, same positions).
    #[serde(default)]
    pub seed: u64,
    /// Initial heading of unicycles in the formation frame, rad (default 0: along virtual
    /// leader 1's heading).
    pub heading_rad: Option<f64>,
    /// Indices of the shape's points whose robots lead, in virtual-leader order
    /// (default `[0, 1]`; `[0]` for a single robot).
    pub leaders: Option<Vec<usize>>,
}

/// `[graph]`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum GraphSection {
    /// Every pair linked.
    Complete {
        /// `d_ij` of every edge, m.
        spacing_m: f64,
    },
    /// `0–1–…–(N−1)–0`.
    Ring {
        /// m.
        spacing_m: f64,
    },
    /// `0–1–…–(N−1)`.
    Path {
        /// m.
        spacing_m: f64,
    },
    /// Explicit edge list.
    Edges {
        /// The edges.
        edges: Vec<EdgeEntry>,
    },
}

/// One explicit edge.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct EdgeEntry {
    /// One end.
    pub i: usize,
    /// Other end.
    pub j: usize,
    /// `d_ij`, m.
    pub spacing_m: f64,
}

/// `[potential]`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum PotentialSection {
    /// The paper's potential (erratum 6), `c_ij = d_ij²/ln(b/a)` per edge.
    Paper {
        /// `a`.
        attraction: f64,
        /// `b`.
        repulsion: f64,
    },
    /// The Definition-1 barrier potential.
    Barrier {
        /// `k`.
        gain: f64,
    },
}

/// `[controller]`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ControllerSection {
    /// `with_neighbour_velocity` or `without_neighbour_velocity`.
    pub variant: crate::control::Variant,
    /// `K_D`.
    pub k_d: f64,
    /// `k_f`.
    pub k_f: f64,
    /// `k_w` (unicycles).
    pub k_w: Option<f64>,
    /// `k_r` (unicycles).
    pub k_r: Option<f64>,
    /// The kinematic layer of unicycles: `paper` ((36)-(39), the default) or `aicardi` (pose
    /// regulation, `crate::control::pose`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub unicycle_law: Option<UnicycleLawKind>,
    /// `γ` of the `aicardi` law, 1/s (default 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub aicardi_gamma: Option<f64>,
    /// `k` of the `aicardi` law, 1/s (default 3.5).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub aicardi_k: Option<f64>,
    /// `h` of the `aicardi` law (default 3).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub aicardi_h: Option<f64>,
    /// `ε_L` of the `aicardi` law's terminal blend, m (`crate::control::pose`): absent, the
    /// blend weighs the distance alone.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub aicardi_lateral_m: Option<f64>,
}

/// `controller.unicycle_law`.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum UnicycleLawKind {
    /// The paper's (36)-(39).
    Paper,
    /// Aicardi et al.'s polar-coordinate pose regulation.
    Aicardi,
}

/// A scalar or one value per estimate slot.
///
/// Deserialized by hand (not `untagged`) so that a wrong value gets a clear message and keeps
/// its position in the file.
#[derive(Debug, Clone, Serialize, PartialEq)]
#[serde(untagged)]
pub enum ScalarOrVec {
    /// Same for every slot.
    Scalar(f64),
    /// One per slot.
    Vec(Vec<f64>),
}

impl<'de> Deserialize<'de> for ScalarOrVec {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = ScalarOrVec;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a number or an array of numbers")
            }
            fn visit_f64<E: serde::de::Error>(self, v: f64) -> Result<ScalarOrVec, E> {
                Ok(ScalarOrVec::Scalar(v))
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<ScalarOrVec, E> {
                Ok(ScalarOrVec::Scalar(v as f64))
            }
            fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<ScalarOrVec, E> {
                Ok(ScalarOrVec::Scalar(v as f64))
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(
                self,
                mut seq: A,
            ) -> Result<ScalarOrVec, A::Error> {
                let mut v = Vec::with_capacity(seq.size_hint().unwrap_or(0));
                while let Some(x) = seq.next_element::<f64>()? {
                    v.push(x);
                }
                Ok(ScalarOrVec::Vec(v))
            }
        }
        d.deserialize_any(V)
    }
}

/// `[adaptation]`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct AdaptationSection {
    /// `Γ` (diagonal).
    pub gamma: ScalarOrVec,
    /// `M_θ`.
    pub bound: f64,
    /// `θ̂(0)` for every robot (3 values for unicycles, 1 for point masses).
    pub theta_hat0: Vec<f64>,
    /// `false` freezes `θ̂` (default `true`).
    #[serde(default = "yes")]
    pub enabled: bool,
    /// With `theta_max`: keep `θ̂` in the box `theta_min ≤ θ̂ ≤ theta_max` slot by slot instead
    /// of the ball `|θ̂| ≤ bound` (`crate::adaptation::ParameterSet::Box`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub theta_min: Option<Vec<f64>>,
    /// Upper corner of the box (with `theta_min`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub theta_max: Option<Vec<f64>>,
    /// `δ`, m/s: no adaptation while `|s| ≤ δ` (default 0: none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dead_zone_mps: Option<f64>,
}

fn yes() -> bool {
    true
}

/// `[reference]`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ReferenceSection {
    /// Unicycle reference (41).
    Unicycle {
        /// `[x, y, ψ]` at `t = 0`.
        #[serde(deserialize_with = "exact::array")]
        start: [f64; 3],
        /// Pieces of constant `(u_r, ω_r)`; the last may omit its duration (forever).
        segments: Vec<SegmentEntry>,
    },
    /// Lemniscate of Gerono.
    Lemniscate {
        /// Centre, m.
        #[serde(deserialize_with = "exact::array")]
        centre_m: [f64; 2],
        /// Half-width `A`, m.
        half_width_m: f64,
        /// `B`, m (the figure spans ±B/2 across).
        height_m: f64,
        /// Time for one figure eight, s.
        period_secs: f64,
        /// Rotation of the figure, rad.
        #[serde(default)]
        rotation_rad: f64,
    },
    /// Natural cubic spline through timed waypoints.
    Waypoints {
        /// `[t, x, y]` rows (s, m, m), times strictly increasing.
        #[serde(deserialize_with = "exact::rows")]
        points: Vec<[f64; 3]>,
    },
}

/// One piece of a unicycle reference.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SegmentEntry {
    /// s; absent = forever (last piece only).
    pub duration_secs: Option<f64>,
    /// `u_r`, m/s.
    pub speed_mps: f64,
    /// `ω_r`, rad/s.
    pub turn_rate_radps: f64,
}

/// `[[leaders]]`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct LeaderEntry {
    /// Index of the robot that tracks this virtual leader.
    pub robot: usize,
    /// `δ_k` in the frame of this leader's reference, m (default `[0, 0]`).
    #[serde(default, deserialize_with = "exact::array")]
    pub offset_m: [f64; 2],
    /// Name of an entry of `[references]` to follow instead of `[reference]`: leaders on another
    /// reference form another formation (e.g. two formations crossing each other).
    pub reference: Option<String>,
}

/// `[physics]`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PhysicsSection {
    /// Rapier step, s.
    #[serde(default = "default_physics_dt")]
    pub dt_secs: f64,
    /// Controller period, s: a whole multiple of `dt_secs` (default: equal to it).
    pub control_period_secs: Option<f64>,
    /// Coulomb friction coefficient of robot and obstacle colliders.
    #[serde(default = "default_friction")]
    pub friction: f64,
    /// Restitution of colliders.
    #[serde(default)]
    pub restitution: f64,
    /// Saturation of each traction force, N (absent: none).
    pub traction_limit_n: Option<f64>,
    /// Wheel slip: lateral impulses beyond `μ m g dt` are not given (absent: no slip).
    pub slip: Option<SlipEntry>,
    /// Seeded sensor noise (absent: exact sensing).
    pub sensor_noise: Option<NoiseEntry>,
    /// The controllers compute the next control period's commands while the engine steps
    /// through this one, as a controller on its own processor beside the actuators would: each
    /// command is applied one control period after the sample it was computed from (default:
    /// false, the command of a sample is applied from that sample on).
    #[serde(default)]
    pub concurrent_control: bool,
}

fn default_physics_dt() -> f64 {
    1e-3
}
fn default_friction() -> f64 {
    0.5
}

impl Default for PhysicsSection {
    fn default() -> Self {
        Self {
            dt_secs: default_physics_dt(),
            control_period_secs: None,
            friction: default_friction(),
            restitution: 0.0,
            traction_limit_n: None,
            slip: None,
            sensor_noise: None,
            concurrent_control: false,
        }
    }
}

/// Wheel slip settings.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SlipEntry {
    /// Lateral friction coefficient `μ`.
    pub mu: f64,
    /// Gravity, m/s² (default 9.81).
    #[serde(default = "default_g")]
    pub gravity_mps2: f64,
}

fn default_g() -> f64 {
    9.81
}

/// Sensor noise settings (Gaussian, standard deviations).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct NoiseEntry {
    /// On each position coordinate, m.
    #[serde(default)]
    pub position_m: f64,
    /// On the heading, rad.
    #[serde(default)]
    pub heading_rad: f64,
    /// On each velocity component, m/s.
    #[serde(default)]
    pub velocity_mps: f64,
    /// Seed of the generator.
    #[serde(default)]
    pub seed: u64,
}

/// `[[obstacles]]`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ObstacleEntry {
    /// Name (default `obstacle<k>`).
    pub name: Option<String>,
    /// World position, m.
    #[serde(deserialize_with = "exact::array")]
    pub position_m: [f64; 2],
    /// World rotation, rad.
    #[serde(default)]
    pub angle_rad: f64,
    /// Shape.
    pub shape: ShapeEntry,
}

/// `[avoidance]`: obstacle potential and repulsion between robots that are not neighbours.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct AvoidanceSection {
    /// Gain `k_o` of the obstacle potential `(k_o/2)(1/δ − 1/δ_0)²` on the clearance `δ`.
    #[serde(default = "default_obstacle_gain")]
    pub obstacle_gain: f64,
    /// Clearance `δ_0` below which obstacles repel, m.
    #[serde(default = "default_obstacle_range")]
    pub obstacle_range_m: f64,
    /// Non-neighbour robots closer than this (centre distance, m) feel the repulsive part of the
    /// pair potential; 0 turns it off.
    #[serde(default)]
    pub robot_cutoff_m: f64,
}

fn default_obstacle_gain() -> f64 {
    1e-3
}
fn default_obstacle_range() -> f64 {
    0.3
}

impl Default for AvoidanceSection {
    fn default() -> Self {
        Self {
            obstacle_gain: default_obstacle_gain(),
            obstacle_range_m: default_obstacle_range(),
            robot_cutoff_m: 0.0,
        }
    }
}

/// `[safety]`: the safety filter (see [`crate::safety`]) and the settings of the safety figures.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SafetySection {
    /// `none` (default) or `cbf`.
    #[serde(default)]
    pub filter: SafetyFilterName,
    /// `γ` of `ḣ ≥ −γ(h)` (default 1; 1/s linear, 1/(s·m⁴) cubic).
    pub gamma: Option<f64>,
    /// `linear` (default) or `cubic`.
    pub class_k: Option<crate::safety::ClassK>,
    /// `D`, the centre distance robots keep, m (default: twice the robot's bounding radius).
    pub safety_distance_m: Option<f64>,
    /// `D_o`, the distance a robot's centre keeps from an obstacle, m (default `D/2`).
    pub obstacle_distance_m: Option<f64>,
    /// `v_max`, m/s (default 1).
    pub max_speed_mps: Option<f64>,
    /// Robots and obstacles closer than this (between shapes) are constrained, m (default 1).
    pub sensing_radius_m: Option<f64>,
    /// `ℓ`, unicycles' look-ahead, m (default 0.05).
    pub look_ahead_m: Option<f64>,
    /// `evaluation` (default: at every evaluation of the laws) or `control_period` (once per
    /// period, held; see [`crate::safety::SolveEvery`]).
    pub solve_every: Option<crate::safety::SolveEvery>,
    /// `κ` of the right-hand rule (`crate::safety::right_hand`; default 0: none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub right_hand: Option<f64>,
    /// At-goal tolerance of the reported figures, m (default 0.05).
    pub goal_tolerance_m: Option<f64>,
    /// Stall time of a deadlock, s (default 5).
    pub deadlock_secs: Option<f64>,
    /// A stalled robot moved less than this over `deadlock_secs`, m (default 0.02).
    pub stall_distance_m: Option<f64>,
}

/// `[safety] filter`.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum SafetyFilterName {
    /// No filter.
    #[default]
    None,
    /// The decentralized CBF filter.
    Cbf,
}
