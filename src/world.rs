//! The world around the robots that is not the communication graph: fixed obstacles and, for
//! large formations, robots that are close but not neighbours. It turns what a robot senses
//! into a [`LocalField`] (gradient and Hessian of the avoidance potential at the robot).
//!
//! Obstacle potential on the clearance `δ` between the robot's bounding disc and the
//! obstacle (parry's closest point): `J_o = (k_o/2)(1/δ − 1/δ_0)²` for `δ < δ_0`, else 0.
//! `∇_p J_o = J_o'(δ) n̂`, `n̂` the unit vector from the closest point to the robot's centre;
//! the Hessian by central differences of that gradient (exact for corners and faces alike).
//!
//! Non-neighbour repulsion: robots `j ∉ N_i` with `|p_i − p_j| < cutoff` add
//! `2 ∇J_rep(p_i − p_j)`, the repulsive part of the pair potential, found through a uniform
//! grid of cell size `cutoff` (never all pairs).

use nalgebra::{Matrix2, Vector2};

use crate::control::LocalField;
use crate::geometry::{CellGrid, PlacedShape};
use crate::graph::Graph;
use crate::potential::PairPotential;
use crate::shape::{BodyShape, Obstacle};

/// Obstacle and non-neighbour avoidance after validation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Avoidance {
    /// `k_o`.
    pub obstacle_gain: f64,
    /// `δ_0`, m.
    pub obstacle_range: f64,
    /// Cutoff for non-neighbour repulsion, m (0: off).
    pub robot_cutoff: f64,
}

/// Smallest clearance used in the obstacle potential, m (keeps it finite on contact).
pub const MIN_CLEARANCE: f64 = 1e-3;
/// Step of the finite-difference Hessian of the obstacle potential, m.
const HESS_STEP: f64 = 1e-6;

/// Obstacles as parry shapes, with the avoidance potential's settings.
#[derive(Debug, Clone)]
pub struct World {
    obstacles: Vec<PlacedShape>,
    gain: f64,
    range: f64,
    /// Bounding radius of each robot's shape, m.
    radii: Vec<f64>,
    /// Offset of each robot's shape centre in its body frame.
    offsets: Vec<Vector2<f64>>,
    grid: Option<NeighbourGrid>,
}

impl World {
    /// The world of robots with these `shapes` among `obstacles`, avoiding as `avoidance` says;
    /// the non-neighbour repulsion uses the closest-spaced of the graph's `edge_potentials`.
    pub fn new(
        avoidance: &Avoidance,
        obstacles: &[Obstacle],
        shapes: &[BodyShape],
        graph: &Graph,
        edge_potentials: &[PairPotential],
    ) -> Self {
        let cutoff = avoidance.robot_cutoff;
        let rep = edge_potentials
            .iter()
            .copied()
            .min_by(|a, b| a.spacing().total_cmp(&b.spacing()));
        Self {
            obstacles: obstacles.iter().map(PlacedShape::obstacle).collect(),
            gain: avoidance.obstacle_gain,
            range: avoidance.obstacle_range,
            radii: shapes.iter().map(|s| s.kind.bounding_radius()).collect(),
            offsets: shapes.iter().map(|s| s.offset).collect(),
            grid: match rep {
                Some(p) if cutoff > 0.0 => Some(NeighbourGrid::new(graph, cutoff, p)),
                _ => None,
            },
        }
    }

    /// True when nothing but the graph acts on the robots.
    pub fn is_empty(&self) -> bool {
        (self.obstacles.is_empty() || self.gain == 0.0) && self.grid.is_none()
    }

    fn obstacle_gradient(&self, robot: usize, c: Vector2<f64>) -> Vector2<f64> {
        let mut grad = Vector2::zeros();
        for o in &self.obstacles {
            let (q, inside) = o.closest_point(c);
            let diff = c - q;
            let dist = diff.norm();
            let mut dir = if dist > 0.0 {
                diff / dist
            } else {
                Vector2::zeros()
            };
            let mut delta = dist - self.radii[robot];
            if inside {
                dir = -dir;
                delta = -dist - self.radii[robot];
            }
            if delta >= self.range {
                continue;
            }
            let delta = delta.max(MIN_CLEARANCE);
            let inv = 1.0 / delta - 1.0 / self.range;
            // J_o'(δ) = −k_o (1/δ − 1/δ_0) / δ²
            grad += -self.gain * inv / (delta * delta) * dir;
        }
        grad
    }

    /// Obstacle field at robot `i` whose reference point is at `p`, facing `facing`
    /// (`(cos ψ, sin ψ)`).
    pub fn obstacle_field(
        &self,
        robot: usize,
        p: Vector2<f64>,
        facing: Vector2<f64>,
    ) -> LocalField {
        if self.obstacles.is_empty() || self.gain == 0.0 {
            return LocalField::default();
        }
        let (c, s) = (facing.x, facing.y);
        let off = self.offsets[robot];
        let centre = p + Vector2::new(c * off.x - s * off.y, s * off.x + c * off.y);
        let grad = self.obstacle_gradient(robot, centre);
        let mut hess = Matrix2::zeros();
        if grad != Vector2::zeros() {
            for k in 0..2 {
                let mut d = Vector2::zeros();
                d[k] = HESS_STEP;
                let col = (self.obstacle_gradient(robot, centre + d)
                    - self.obstacle_gradient(robot, centre - d))
                    / (2.0 * HESS_STEP);
                hess.set_column(k, &col);
            }
            hess = 0.5 * (hess + hess.transpose());
        }
        LocalField {
            gradient: grad,
            hessian: hess,
            rate_from_others: Vector2::zeros(),
        }
    }

    /// Whether the non-neighbour repulsion is on (it reads every robot's position and velocity).
    pub fn has_robot_repulsion(&self) -> bool {
        self.grid.is_some()
    }

    /// Rebuilds the non-neighbour index for the current positions (no-op when off).
    pub fn update_index(&mut self, positions: &[Vector2<f64>]) {
        if let Some(g) = &mut self.grid {
            g.rebuild(positions);
        }
    }

    /// Adds the non-neighbour repulsion on robot `i` to `field`; `velocities` feed
    /// `rate_from_others` (pass the robots' world velocities).
    pub fn add_robot_repulsion(
        &self,
        i: usize,
        positions: &[Vector2<f64>],
        velocities: &[Vector2<f64>],
        field: &mut LocalField,
    ) {
        if let Some(g) = &self.grid {
            g.accumulate(i, positions, velocities, field);
        }
    }
}

/// A uniform grid over robot positions with cell size equal to the cutoff, rebuilt each
/// control update in O(N) with counting sort (no allocation after the first build).
#[derive(Debug, Clone)]
pub struct NeighbourGrid {
    cutoff: f64,
    potential: PairPotential,
    /// Sorted neighbour lists of the graph, to skip graph neighbours.
    graph_nbrs: Vec<Vec<usize>>,
    cells: CellGrid,
}

impl NeighbourGrid {
    fn new(graph: &Graph, cutoff: f64, potential: PairPotential) -> Self {
        let graph_nbrs = (0..graph.len())
            .map(|i| {
                let mut v: Vec<usize> = graph.neighbours(i).iter().map(|n| n.robot).collect();
                v.sort_unstable();
                v
            })
            .collect();
        Self {
            cutoff,
            potential,
            graph_nbrs,
            cells: CellGrid::default(),
        }
    }

    /// Rebuilds the cell lists.
    pub fn rebuild(&mut self, positions: &[Vector2<f64>]) {
        self.cells.rebuild(positions, self.cutoff);
    }

    fn accumulate(
        &self,
        i: usize,
        positions: &[Vector2<f64>],
        velocities: &[Vector2<f64>],
        field: &mut LocalField,
    ) {
        let pi = positions[i];
        let cut2 = self.cutoff * self.cutoff;
        self.cells.for_each_near(i, |j| {
            if j == i {
                return;
            }
            // the distance first: most robots of the near cells lie beyond the cutoff, and the
            // search of the neighbour list was 19% of an ideal run of swarm_1000 (perf)
            let z = pi - positions[j];
            if z.norm_squared() >= cut2 || self.graph_nbrs[i].binary_search(&j).is_ok() {
                return;
            }
            let (g, h) = repulsive(&self.potential, z);
            field.gradient += 2.0 * g;
            field.hessian += 2.0 * h;
            field.rate_from_others -= 2.0 * h * velocities[j];
        });
    }
}

/// Gradient and Hessian of the repulsive part of a pair potential.
fn repulsive(p: &PairPotential, z: Vector2<f64>) -> (Vector2<f64>, Matrix2<f64>) {
    match *p {
        PairPotential::PaperSoft {
            repulsion, width, ..
        } => {
            let e = (-z.norm_squared() / width).exp();
            (
                -repulsion * e * z,
                Matrix2::identity() * (-repulsion * e)
                    + z * z.transpose() * (2.0 * repulsion * e / width),
            )
        }
        PairPotential::Barrier { spacing, .. } => {
            if z.norm_squared() >= spacing * spacing {
                (Vector2::zeros(), Matrix2::zeros())
            } else {
                let ev = p.eval(z);
                (ev.gradient, ev.hessian)
            }
        }
    }
}
