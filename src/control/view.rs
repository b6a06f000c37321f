//! The local view a law is evaluated on ([`LawView`]): robot `i`'s index, the time, its own
//! state, each graph neighbour (index, sensed relative position, velocity when asked, and the
//! pair term the paper's law sums), every robot and obstacle within its sensing radius as its
//! own entry ([`SensedEntry`], closest points from parry), the summed field of today's
//! avoidance ([`LocalField`]), its virtual leader's full reference ([`LeaderState`]), its
//! estimate `θ̂` and its own state.
//!
//! What a law does not read costs (almost) nothing: neighbours are produced one by one as the
//! law iterates ([`Neighbours`]), from data the edge pass computes anyway (each edge's pair term
//! and relative position `z`); sensed entries are computed only when the law asks
//! ([`LawView::for_each_sensed`]) and only for laws that declare a sensing radius
//! ([`crate::control::FormationLaw::sensing_radius`]).

use nalgebra::Vector2;

use crate::adaptation::{AdaptiveLaw, Theta};
use crate::control::{LocalField, NeighbourView, OwnView, PairTerm};
use crate::geometry::NearLists;
use crate::geometry::sensing::SensingShapes;
use crate::plant::RobotState;
use crate::reference::LeaderState;

/// What a sensed entry is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SensedId {
    /// Robot `j` (its index).
    Robot(usize),
    /// Obstacle `k` of the scenario's `[[obstacles]]` (its index in [`crate::Model::obstacles`]).
    Obstacle(usize),
}

/// A robot or obstacle within a law's sensing radius, seen from robot `i`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensedEntry {
    /// Which robot or obstacle.
    pub id: SensedId,
    /// Whether it is one of `i`'s graph neighbours (a robot also listed by
    /// [`LawView::neighbours`]).
    pub neighbour: bool,
    /// `p_i − p_j` for a robot; `p_i − q` for an obstacle, `q` its point closest to `i`'s
    /// shape, m.
    pub relative_position: Vector2<f64>,
    /// Closest-point distance between `i`'s shape and the other's (parry), negative when they
    /// overlap (the penetration depth), m.
    pub distance: f64,
    /// Unit normal at the other's closest point, pointing towards robot `i`.
    pub normal: Vector2<f64>,
    /// The other robot's world velocity `ṗ_j` (zero for obstacles), m/s.
    pub velocity: Vector2<f64>,
}

/// One neighbour link of the pass: the neighbour and the edge to it.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Link {
    pub(crate) robot: u32,
    pub(crate) edge: u32,
}

/// An edge's sensed data, seen from its lower endpoint `i < j`: the pair term at
/// `z = p_i − p_j`, and `z`.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct EdgeSense {
    pub(crate) term: PairTerm,
    pub(crate) z: Vector2<f64>,
}

/// What the pass hands the sensed entries of robot `i`.
#[derive(Clone, Copy)]
pub(crate) struct SensingPass<'a> {
    pub(crate) shapes: &'a SensingShapes,
    pub(crate) near: &'a NearLists,
    /// Every robot's position (the near lists' points).
    pub(crate) positions: &'a [Vector2<f64>],
    pub(crate) robots: &'a [RobotState],
    pub(crate) velocities: &'a [Vector2<f64>],
    pub(crate) links: &'a [Link],
    pub(crate) radius: f64,
    /// The pass evaluates at the full state of the last sampled-state update.
    pub(crate) at_sample: bool,
}

/// `distance` is not above `radius` (a NaN is not): the CBF filter's test of a sensed entry.
#[inline(always)]
fn not_above(distance: f64, radius: f64) -> bool {
    distance.partial_cmp(&radius) != Some(std::cmp::Ordering::Greater)
}

impl SensingPass<'_> {
    /// Calls `f(j, robot j)` for every robot `j ≠ i`, increasing, whose reference point is
    /// closer to `p_i` than robot `i`'s sensing radius plus both shapes' largest reach: a
    /// superset of those sensed (the caller asks the shapes). The near lists hold every robot
    /// that close; the squared comparison (no square root per candidate) only prefilters.
    #[inline(always)]
    fn for_each_close_robot(
        &self,
        i: usize,
        p_i: Vector2<f64>,
        mut f: impl FnMut(usize, &RobotState),
    ) {
        let reach = self.radius + self.shapes.reach(i) + self.shapes.max_reach();
        let reach_sq = reach * reach;
        for &j in self.near.get(self.positions).near(i) {
            let r = &self.robots[j];
            if (r.position - p_i).norm_squared() < reach_sq {
                f(j, r);
            }
        }
    }

    /// Calls `f(k, proximity)` for every obstacle `k` closer to robot `i`'s shape than its
    /// sensing radius, increasing.
    #[inline(always)]
    fn for_each_obstacle(
        &self,
        i: usize,
        me: (Vector2<f64>, f64),
        mut f: impl FnMut(usize, crate::geometry::sensing::Proximity),
    ) {
        for k in 0..self.shapes.obstacle_count() {
            if let Some(c) = self.shapes.obstacle(i, me, k, self.radius) {
                f(k, c);
            }
        }
    }
}

#[derive(Clone, Copy)]
enum NeighbourSource<'a> {
    Pass {
        links: &'a [Link],
        edges: &'a [EdgeSense],
        velocities: Option<&'a [Vector2<f64>]>,
    },
    Given(&'a [NeighbourView]),
}

#[derive(Clone, Copy)]
enum SensedSource<'a> {
    None,
    Pass(SensingPass<'a>),
    Given(&'a [SensedEntry]),
}

/// Robot `i`'s local view at time `t` (see the module doc).
///
/// Built by the simulator for every robot at every evaluation; [`LawView::new`] builds one by
/// hand, for testing a law on its own:
///
/// ```
/// use flotilla::adaptation::{AdaptiveLaw, Theta};
/// use flotilla::control::{LawView, LocalField, NeighbourView, OwnView};
/// use nalgebra::{Vector2, Vector3};
///
/// let own = OwnView { position: Vector2::new(1.0, 0.0), ..OwnView::default() };
/// let nbrs = [NeighbourView {
///     index: 3,
///     relative_position: Vector2::new(1.0, -0.5), // p_i − p_3
///     ..NeighbourView::default()
/// }];
/// let field = LocalField::default();
/// let theta = Theta::zeros();
/// let adapt = AdaptiveLaw::paper(Vector3::repeat(1.0), 50.0);
/// let view = LawView::new(0, 2.5, &own, &nbrs, None, &field, &theta, &adapt);
/// let nb = view.neighbours().next().expect("one neighbour");
/// assert_eq!((nb.index, nb.distance()), (3, 1.25f64.sqrt()));
/// assert_eq!(view.time, 2.5);
/// assert!(view.sensed().is_empty());
/// ```
#[derive(Clone, Copy)]
pub struct LawView<'a> {
    /// `i`, the robot's index in the scenario.
    pub index: usize,
    /// `t`, s.
    pub time: f64,
    /// What the robot measures about itself.
    pub own: &'a OwnView,
    /// Its virtual leader's reference (pose, velocity, acceleration and their rates): `Some`
    /// exactly for the robots that track one.
    pub leader: Option<&'a LeaderState>,
    /// The summed field of obstacles and non-neighbour robots (the paper's avoidance terms).
    pub field: &'a LocalField,
    /// Its estimate `θ̂` (continuous state integrated with the plant, moved by
    /// [`crate::control::FormationLaw::estimate_rate`]).
    pub theta_hat: &'a Theta,
    /// Its continuous state, in the order of [`crate::control::LawState::continuous`].
    pub state: &'a [f64],
    /// Its sampled state, in the order of [`crate::control::LawState::sampled`].
    pub sampled: &'a [f64],
    /// The scenario's adaptive law (15)-(16) (`[adaptation]`).
    pub adaptation: &'a AdaptiveLaw,
    neighbours: NeighbourSource<'a>,
    sensed: SensedSource<'a>,
}

impl std::fmt::Debug for LawView<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LawView")
            .field("index", &self.index)
            .field("time", &self.time)
            .field("own", self.own)
            .field("leader", &self.leader)
            .field("state", &self.state)
            .field("sampled", &self.sampled)
            .finish_non_exhaustive()
    }
}

impl<'a> LawView<'a> {
    /// A view built by hand (no state, nothing sensed; see [`Self::with_state`] and
    /// [`Self::with_sensed`]).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        index: usize,
        time: f64,
        own: &'a OwnView,
        neighbours: &'a [NeighbourView],
        leader: Option<&'a LeaderState>,
        field: &'a LocalField,
        theta_hat: &'a Theta,
        adaptation: &'a AdaptiveLaw,
    ) -> Self {
        Self {
            index,
            time,
            own,
            leader,
            field,
            theta_hat,
            state: &[],
            sampled: &[],
            adaptation,
            neighbours: NeighbourSource::Given(neighbours),
            sensed: SensedSource::None,
        }
    }

    /// This view with continuous state `state` and sampled state `sampled`.
    pub fn with_state(mut self, state: &'a [f64], sampled: &'a [f64]) -> Self {
        self.state = state;
        self.sampled = sampled;
        self
    }

    /// This view with `entries` sensed around the robot.
    pub fn with_sensed(mut self, entries: &'a [SensedEntry]) -> Self {
        self.sensed = SensedSource::Given(entries);
        self
    }

    /// The view the pass builds.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    pub(crate) fn of_pass(
        index: usize,
        time: f64,
        own: &'a OwnView,
        leader: Option<&'a LeaderState>,
        field: &'a LocalField,
        theta_hat: &'a Theta,
        state: &'a [f64],
        sampled: &'a [f64],
        adaptation: &'a AdaptiveLaw,
        links: &'a [Link],
        edges: &'a [EdgeSense],
        velocities: Option<&'a [Vector2<f64>]>,
        sensing: Option<SensingPass<'a>>,
    ) -> Self {
        Self {
            index,
            time,
            own,
            leader,
            field,
            theta_hat,
            state,
            sampled,
            adaptation,
            neighbours: NeighbourSource::Pass {
                links,
                edges,
                velocities,
            },
            sensed: sensing.map_or(SensedSource::None, SensedSource::Pass),
        }
    }

    /// Every graph neighbour `j ∈ N_i`, in graph order.
    #[inline(always)]
    pub fn neighbours(&self) -> Neighbours<'a> {
        match self.neighbours {
            NeighbourSource::Pass {
                links,
                edges,
                velocities,
            } => Neighbours {
                i: self.index,
                links: links.iter(),
                edges,
                velocities,
                given: &[],
            },
            NeighbourSource::Given(v) => Neighbours {
                i: self.index,
                links: [].iter(),
                edges: &[],
                velocities: None,
                given: v,
            },
        }
    }

    /// The number of graph neighbours.
    pub fn neighbour_count(&self) -> usize {
        match self.neighbours {
            NeighbourSource::Pass { links, .. } => links.len(),
            NeighbourSource::Given(v) => v.len(),
        }
    }

    /// Is this view the evaluation that follows a sampled-state update at exactly the same
    /// time and robots (every robot's state equal to the bit)? Then what a law computed from
    /// its view at the sample is what it would compute now (the CBF filter reuses its outcome).
    pub(crate) fn at_sample(&self) -> bool {
        matches!(self.sensed, SensedSource::Pass(p) if p.at_sample)
    }

    /// Calls `f` for every robot `j ≠ i` and every obstacle whose shape is closer to robot
    /// `i`'s than its law's sensing radius (robots first, by index; then obstacles, by index).
    /// Computed now, from parry's closest points: a law that never calls it pays nothing.
    #[inline(always)]
    pub fn for_each_sensed(&self, mut f: impl FnMut(&SensedEntry)) {
        match self.sensed {
            SensedSource::None => {}
            SensedSource::Given(v) => v.iter().for_each(f),
            SensedSource::Pass(p) => {
                let (i, me) = (self.index, (self.own.position, self.own.heading));
                p.for_each_close_robot(i, me.0, |j, r| {
                    if let Some(c) = p.shapes.robot(i, me, j, (r.position, r.heading), p.radius) {
                        f(&SensedEntry {
                            id: SensedId::Robot(j),
                            neighbour: p.links.iter().any(|l| l.robot as usize == j),
                            relative_position: me.0 - r.position,
                            distance: c.distance,
                            normal: c.normal,
                            velocity: p.velocities[j],
                        });
                    }
                });
                p.for_each_obstacle(i, me, |k, c| {
                    f(&SensedEntry {
                        id: SensedId::Obstacle(k),
                        neighbour: false,
                        relative_position: me.0 - c.point,
                        distance: c.distance,
                        normal: c.normal,
                        velocity: Vector2::zeros(),
                    });
                });
            }
        }
    }

    /// The entries of [`Self::for_each_sensed`] whose distance is not above `radius`, as their
    /// id and relative position, in the same order: what the CBF filter reads. The same
    /// entries, decided without a square root for two centred discs whose squared centre
    /// distance is clear of the bound ([`SensingShapes::robot_clearly_within`]).
    #[inline(always)]
    pub(crate) fn for_each_sensed_within(
        &self,
        radius: f64,
        mut f: impl FnMut(SensedId, Vector2<f64>),
    ) {
        let SensedSource::Pass(p) = self.sensed else {
            return self.for_each_sensed(|e| {
                if not_above(e.distance, radius) {
                    f(e.id, e.relative_position);
                }
            });
        };
        let (i, me) = (self.index, (self.own.position, self.own.heading));
        p.for_each_close_robot(i, me.0, |j, r| {
            let within = match p
                .shapes
                .robot_clearly_within(i, me.0, j, r.position, p.radius, radius)
            {
                Some(within) => within,
                None => p
                    .shapes
                    .robot(i, me, j, (r.position, r.heading), p.radius)
                    .is_some_and(|c| not_above(c.distance, radius)),
            };
            if within {
                f(SensedId::Robot(j), me.0 - r.position);
            }
        });
        p.for_each_obstacle(i, me, |k, c| {
            if not_above(c.distance, radius) {
                f(SensedId::Obstacle(k), me.0 - c.point);
            }
        });
    }

    /// [`Self::for_each_sensed`] collected.
    pub fn sensed(&self) -> Vec<SensedEntry> {
        let mut v = Vec::new();
        self.for_each_sensed(|e| v.push(*e));
        v
    }
}

/// The neighbours of a [`LawView`], produced as they are read.
#[derive(Clone)]
pub struct Neighbours<'a> {
    i: usize,
    /// The pass's links (empty for a view built by hand).
    links: std::slice::Iter<'a, Link>,
    edges: &'a [EdgeSense],
    velocities: Option<&'a [Vector2<f64>]>,
    /// A view built by hand: its neighbours (empty for the pass's views).
    given: &'a [NeighbourView],
}

impl Iterator for Neighbours<'_> {
    type Item = NeighbourView;

    #[inline(always)]
    fn next(&mut self) -> Option<NeighbourView> {
        let Some(nb) = self.links.next() else {
            let (first, rest) = self.given.split_first()?;
            self.given = rest;
            return Some(*first);
        };
        let j = nb.robot as usize;
        let e = &self.edges[nb.edge as usize];
        // the edge's term and z are at p_lower − p_higher; −z is p_i − p_j exactly
        let flip = j < self.i;
        Some(NeighbourView {
            index: j,
            relative_position: if flip { -e.z } else { e.z },
            term: if flip {
                e.term.seen_from_other_end()
            } else {
                e.term
            },
            velocity: match self.velocities {
                Some(v) => v[j],
                None => Vector2::zeros(),
            },
        })
    }

    #[inline]
    fn size_hint(&self) -> (usize, Option<usize>) {
        let n = self.links.len() + self.given.len();
        (n, Some(n))
    }
}

impl ExactSizeIterator for Neighbours<'_> {}
