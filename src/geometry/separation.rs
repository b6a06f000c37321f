//! Separation of the robots' real shapes: centre distances and clearances between every pair
//! (only the pairs whose bounding discs can be the closest are queried), and the clearance to
//! the obstacles.

use nalgebra::Vector2;
use parry2d_f64::shape::SharedShape;

use crate::geometry::{self, Pose};
use crate::shape::{BodyShape, Obstacle};

/// Separation figures of one configuration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Separation {
    /// Smallest centre distance, m.
    pub min_center_distance: f64,
    /// Pair that has it.
    pub closest_centres: (usize, usize),
    /// Smallest signed shape clearance (negative: the deepest overlap), m.
    pub min_clearance: f64,
    /// Pair that has it.
    pub closest_shapes: (usize, usize),
}

/// Clearance and centre distance with a sweep along x: pairs whose x-gap already exceeds the
/// best bound are skipped, so this is far below all-pairs for spread-out formations.
///
/// [`Self::lower_extremes`] is the every-step variant: it only looks for pairs that beat given
/// running minima, through a list of near pairs that is rebuilt only when the robots have moved
/// (linear in the robots and their near pairs, no allocation once the buffers have grown).
#[derive(Debug, Clone)]
pub struct SeparationProbe {
    shapes: Vec<SharedShape>,
    bodies: Vec<BodyShape>,
    radius: Vec<f64>,
    order: Vec<usize>,
    centres: Vec<Vector2<f64>>,
    positions: Vec<Vector2<f64>>,
    obstacles: Vec<geometry::PlacedShape>,
    /// Largest bounding radius of a robot's shape, m.
    r_max: f64,
    /// Largest offset of a shape's centre from the robot's reference point, m.
    off_max: f64,
    /// `|offset|` of each robot's shape, m.
    offset_norm: Vec<f64>,
    /// `|offset|` plus the bounding radius of each robot's shape, m.
    reach: Vec<f64>,
    /// Position of each robot in `order`.
    rank: Vec<usize>,
    /// Pose `(p, ψ)` at which `centres[i]` was computed: for another pose the centre is within
    /// `|offset| |Δψ|` of `centres[i] + Δp`.
    centre_pose: Vec<(Vector2<f64>, f64)>,
    near: NearPairs,
}

/// Pairs of robots whose reference points were within `reach` when the list was built at
/// `built_at`; it holds every pair now closer than `reach − skin` while no robot has moved
/// `skin / 2` (a Verlet list).
#[derive(Debug, Clone, Default)]
struct NearPairs {
    valid: bool,
    /// Distance the list was built for (without the skin), m.
    range: f64,
    skin: f64,
    built_at: Vec<Vector2<f64>>,
    pairs: Vec<(u32, u32)>,
    cells: geometry::CellGrid,
}

impl NearPairs {
    /// Still complete for pairs closer than `range` at `positions`?
    fn covers(&self, range: f64, positions: &[Vector2<f64>]) -> bool {
        if !self.valid || range > self.range || range < 0.5 * self.range {
            return false;
        }
        let lim = 0.5 * self.skin * (1.0 - 1e-9);
        let lim2 = lim * lim;
        positions
            .iter()
            .zip(&self.built_at)
            .all(|(p, b)| (p - b).norm_squared() < lim2)
    }

    /// Rebuilds the list for pairs closer than `range` (plus a skin) with a uniform grid.
    fn rebuild(&mut self, range: f64, positions: &[Vector2<f64>]) {
        let n = positions.len();
        self.range = range;
        self.skin = 0.25 * range;
        let reach = range + self.skin;
        self.built_at.clear();
        self.built_at.extend_from_slice(positions);
        self.cells.rebuild(positions, reach);
        self.pairs.clear();
        let reach2 = reach * reach;
        for i in 0..n {
            let pairs = &mut self.pairs;
            self.cells.for_each_near(i, |j| {
                if j > i && (positions[i] - positions[j]).norm_squared() < reach2 {
                    pairs.push((i as u32, j as u32));
                }
            });
        }
        self.valid = true;
    }
}

impl SeparationProbe {
    /// For robots of these shapes, among `obstacles`.
    pub fn new(shapes: &[BodyShape], obstacles: &[Obstacle]) -> Self {
        let n = shapes.len();
        let radius: Vec<f64> = shapes.iter().map(|s| s.kind.bounding_radius()).collect();
        Self {
            shapes: shapes
                .iter()
                .map(|s| geometry::shared_shape(&s.kind))
                .collect(),
            bodies: shapes.to_vec(),
            r_max: radius.iter().copied().fold(0.0, f64::max),
            off_max: shapes.iter().map(|b| b.offset.norm()).fold(0.0, f64::max),
            offset_norm: shapes.iter().map(|b| b.offset.norm()).collect(),
            reach: shapes
                .iter()
                .zip(&radius)
                .map(|(b, r)| b.offset.norm() + r)
                .collect(),
            radius,
            order: (0..n).collect(),
            rank: (0..n).collect(),
            centres: vec![Vector2::zeros(); n],
            centre_pose: vec![(Vector2::zeros(), f64::NAN); n],
            positions: vec![Vector2::zeros(); n],
            obstacles: obstacles
                .iter()
                .map(geometry::PlacedShape::obstacle)
                .collect(),
            near: NearPairs::default(),
        }
    }

    /// Whether there are obstacles to measure against.
    pub fn has_obstacles(&self) -> bool {
        !self.obstacles.is_empty()
    }

    /// Smallest clearance between any robot's shape and any obstacle, m (∞ without obstacles).
    pub fn obstacle_clearance(&self, robots: &[impl Pose]) -> f64 {
        let mut best = f64::INFINITY;
        for o in &self.obstacles {
            for (i, r) in robots.iter().enumerate() {
                best = best.min(geometry::obstacle_clearance(
                    &self.shapes[i],
                    &self.bodies[i],
                    (r.position(), r.heading()),
                    o,
                ));
            }
        }
        best
    }

    /// Exact figures for the configuration `robots`.
    pub fn measure(&mut self, robots: &[impl Pose]) -> Separation {
        let n = robots.len();
        let mut out = Separation {
            min_center_distance: f64::INFINITY,
            closest_centres: (0, 0),
            min_clearance: f64::INFINITY,
            closest_shapes: (0, 0),
        };
        if n < 2 {
            return out;
        }
        for (c, (r, b)) in self.centres.iter_mut().zip(robots.iter().zip(&self.bodies)) {
            *c = b.centre(r.position(), r.heading());
        }
        for (cp, r) in self.centre_pose.iter_mut().zip(robots) {
            *cp = (r.position(), r.heading());
        }
        for (p, r) in self.positions.iter_mut().zip(robots) {
            *p = r.position();
        }
        let pos = &self.positions;
        self.order.sort_by(|&a, &b| pos[a].x.total_cmp(&pos[b].x));
        for (k, &i) in self.order.iter().enumerate() {
            self.rank[i] = k;
        }
        let (r_max, off_max) = (self.r_max, self.off_max);
        for a in 0..n {
            let i = self.order[a];
            for &j in &self.order[a + 1..] {
                let dx = pos[j].x - pos[i].x;
                // beyond this gap neither figure can improve
                if dx > out.min_center_distance && dx > out.min_clearance + 2.0 * (r_max + off_max)
                {
                    break;
                }
                let d = (pos[i] - pos[j]).norm();
                if d < out.min_center_distance {
                    out.min_center_distance = d;
                    out.closest_centres = (i.min(j), i.max(j));
                }
                let bound =
                    (self.centres[i] - self.centres[j]).norm() - self.radius[i] - self.radius[j];
                if bound < out.min_clearance {
                    let c = geometry::robot_clearance(
                        &self.shapes[i],
                        &self.bodies[i],
                        (robots[i].position(), robots[i].heading()),
                        &self.shapes[j],
                        &self.bodies[j],
                        (robots[j].position(), robots[j].heading()),
                    );
                    if c < out.min_clearance {
                        out.min_clearance = c;
                        out.closest_shapes = (i.min(j), i.max(j));
                    }
                }
            }
        }
        out
    }
}

impl SeparationProbe {
    /// Lowers `min_center_distance` and `min_clearance` to the smallest centre distance and
    /// shape clearance of the configuration `robots` where those are smaller: the figures of
    /// [`Self::measure`] (the same distances, each pair taken in the same orientation), but only
    /// pairs that can beat the given minima are examined.
    ///
    /// The centre distance is exactly `measure`'s. The clearance is the exact minimum over the
    /// pairs; `measure`'s sweep, which skips a pair when a lower bound already exceeds its best
    /// so far, could differ from it only in the last bits, where that bound and the pair's
    /// clearance straddle the best by a rounding error.
    pub fn lower_extremes(
        &mut self,
        robots: &[impl Pose],
        min_center_distance: &mut f64,
        min_clearance: &mut f64,
    ) {
        let n = robots.len();
        if n < 2 {
            return;
        }
        for (p, r) in self.positions.iter_mut().zip(robots) {
            *p = r.position();
        }
        self.sort_order();
        // a pair farther apart than this can lower neither figure: the clearance is at least
        // the distance of the reference points minus both offsets and both bounding radii
        let range = min_center_distance.max(*min_clearance + 2.0 * (self.r_max + self.off_max));
        if !range.is_finite() {
            let sep = self.measure(robots);
            *min_center_distance = min_center_distance.min(sep.min_center_distance);
            *min_clearance = min_clearance.min(sep.min_clearance);
            return;
        }
        if !self.near.covers(range, &self.positions) {
            self.near.rebuild(range, &self.positions);
        }
        let (mut best_c, mut best_l) = (*min_center_distance, *min_clearance);
        for &(a, b) in &self.near.pairs {
            let (a, b) = (a as usize, b as usize);
            // cheap squared tests first (with a margin far above rounding): can the pair beat
            // the centre distance, and can it beat the clearance given that the clearance is
            // at least |p_a − p_b| minus both offsets and both bounding radii?
            let d2 = (self.positions[a] - self.positions[b]).norm_squared();
            let beat_c = d2 < best_c * best_c * (1.0 + 1e-12);
            let t = (best_l + self.reach[a] + self.reach[b]) * (1.0 + 1e-9) + 1e-9;
            let beat_l = d2 < t * t;
            if !beat_c && !beat_l {
                continue;
            }
            // the sweep of `measure` takes the pair with the robot first in x order first
            let (i, j) = if self.rank[a] < self.rank[b] {
                (a, b)
            } else {
                (b, a)
            };
            let d = (self.positions[i] - self.positions[j]).norm();
            if d < best_c {
                best_c = d;
            }
            if !beat_l {
                continue;
            }
            let margin = 1e-9 * (1.0 + d);
            // the centres as last computed, moved with the robots, are within
            // |offset| |Δψ| of the true ones: often enough to rule the pair out
            let (ci, ei) = self.centre_estimate(i, &robots[i]);
            let (cj, ej) = self.centre_estimate(j, &robots[j]);
            let lim = best_l + margin + self.radius[i] + self.radius[j] + ei + ej;
            if (ci - cj).norm_squared() >= lim * lim * (1.0 + 1e-9) {
                continue;
            }
            for k in [i, j] {
                self.centres[k] = self.bodies[k].centre(robots[k].position(), robots[k].heading());
                self.centre_pose[k] = (robots[k].position(), robots[k].heading());
            }
            let bound =
                (self.centres[i] - self.centres[j]).norm() - self.radius[i] - self.radius[j];
            if bound < best_l + margin {
                let c = geometry::robot_clearance(
                    &self.shapes[i],
                    &self.bodies[i],
                    (robots[i].position(), robots[i].heading()),
                    &self.shapes[j],
                    &self.bodies[j],
                    (robots[j].position(), robots[j].heading()),
                );
                if c < best_l {
                    best_l = c;
                }
            }
        }
        *min_center_distance = best_c;
        *min_clearance = best_l;
    }

    /// Estimate of robot `k`'s shape centre at `r` from the last computed one, and its error
    /// bound (NaN before the first computation).
    fn centre_estimate(&self, k: usize, r: &impl Pose) -> (Vector2<f64>, f64) {
        let (p0, psi0) = self.centre_pose[k];
        (
            self.centres[k] + (r.position() - p0),
            self.offset_norm[k] * (r.heading() - psi0).abs(),
        )
    }

    /// Brings `order` (robots by x, ties in their previous order) up to date for `positions`
    /// by insertion: the same permutation as the stable sort of [`Self::measure`], in linear
    /// time when the robots have moved little since the last call.
    fn sort_order(&mut self) {
        let pos = &self.positions;
        let n = self.order.len();
        let mut moves = 0usize;
        for k in 1..n {
            let item = self.order[k];
            let x = pos[item].x;
            let mut m = k;
            while m > 0 && pos[self.order[m - 1]].x.total_cmp(&x).is_gt() {
                self.order[m] = self.order[m - 1];
                self.rank[self.order[m]] = m;
                m -= 1;
            }
            if m != k {
                self.order[m] = item;
                self.rank[item] = m;
                moves += k - m;
                if moves > 8 * n {
                    // far from sorted: the stable sort finishes it (insertion kept ties in order)
                    self.order.sort_by(|&a, &b| pos[a].x.total_cmp(&pos[b].x));
                    for (r, &i) in self.order.iter().enumerate() {
                        self.rank[i] = r;
                    }
                    return;
                }
            }
        }
    }
}
