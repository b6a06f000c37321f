//! Exact geometry from parry: shapes, closest points and clearances.
//!
//! This module and the physics plant ([`crate::plant::PhysicsPlant`]) are the only places that speak parry/glam; every
//! function here takes and returns nalgebra types.

use nalgebra::Vector2;
use parry2d_f64::glamx::{DPose2, DVec2};
use parry2d_f64::query;
use parry2d_f64::shape::SharedShape;

use crate::shape::{BodyShape, Obstacle, ShapeKind};

pub(crate) mod grid;
pub(crate) mod sensing;
pub(crate) mod separation;

pub(crate) use grid::{CellGrid, NearLists, for_each_close_pair};

/// Where a body is: its reference point and heading (a robot's state is one).
pub trait Pose {
    /// Reference point, m.
    fn position(&self) -> Vector2<f64>;
    /// Heading, rad.
    fn heading(&self) -> f64;
}

pub use separation::{Separation, SeparationProbe};

fn g(v: Vector2<f64>) -> DVec2 {
    DVec2::new(v.x, v.y)
}

fn n(v: DVec2) -> Vector2<f64> {
    Vector2::new(v.x, v.y)
}

/// The parry shape of a [`ShapeKind`].
pub(crate) fn shared_shape(kind: &ShapeKind) -> SharedShape {
    match kind {
        ShapeKind::Disc { radius } => SharedShape::ball(*radius),
        ShapeKind::Box { half_extents } => SharedShape::cuboid(half_extents.x, half_extents.y),
        ShapeKind::Capsule {
            half_length,
            radius,
        } => SharedShape::capsule_x(*half_length, *radius),
        ShapeKind::Polygon { vertices } => {
            let pts: Vec<DVec2> = vertices.iter().map(|&v| g(v)).collect();
            // validated convex and counter-clockwise; the hull of its vertices is the polygon
            SharedShape::convex_hull(&pts).unwrap_or_else(|| SharedShape::ball(1e-6))
        }
    }
}

/// World pose of a robot's shape for a body at `position` with `heading`.
pub(crate) fn body_shape_pose(shape: &BodyShape, position: Vector2<f64>, heading: f64) -> DPose2 {
    DPose2::new(g(shape.centre(position, heading)), heading + shape.angle)
}

/// A set of shapes placed in the world, for distance queries.
#[derive(Clone)]
pub(crate) struct PlacedShape {
    shape: SharedShape,
    pose: DPose2,
}

impl std::fmt::Debug for PlacedShape {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PlacedShape")
            .field("pose", &self.pose)
            .finish()
    }
}

impl PlacedShape {
    /// An obstacle in the world.
    pub(crate) fn obstacle(o: &Obstacle) -> Self {
        Self {
            shape: shared_shape(&o.kind),
            pose: DPose2::new(g(o.position), o.angle),
        }
    }

    /// Closest point of the shape's boundary to `p`, and whether `p` is inside.
    pub(crate) fn closest_point(&self, p: Vector2<f64>) -> (Vector2<f64>, bool) {
        let proj = self.shape.project_point(&self.pose, g(p), false);
        (n(proj.point), proj.is_inside)
    }
}

/// Signed distance between two robots' collision shapes: their distance when apart, minus
/// their penetration depth when they overlap (`-depth`), m. Two shapes that overlap by 2 cm
/// give −0.02 m, not the 0 of a graze, so that a study can tell them apart.
pub(crate) fn robot_clearance(
    shape_a: &SharedShape,
    body_a: &BodyShape,
    pos_a: (Vector2<f64>, f64),
    shape_b: &SharedShape,
    body_b: &BodyShape,
    pos_b: (Vector2<f64>, f64),
) -> f64 {
    let pa = body_shape_pose(body_a, pos_a.0, pos_a.1);
    let pb = body_shape_pose(body_b, pos_b.0, pos_b.1);
    signed_distance(&pa, &*shape_a.0, &pb, &*shape_b.0)
}

/// Signed distance between a robot's shape and an obstacle (negative penetration depth when
/// they overlap, as [`robot_clearance`]), m.
pub(crate) fn obstacle_clearance(
    shape: &SharedShape,
    body: &BodyShape,
    pos: (Vector2<f64>, f64),
    obstacle: &PlacedShape,
) -> f64 {
    let pa = body_shape_pose(body, pos.0, pos.1);
    signed_distance(&pa, &*shape.0, &obstacle.pose, &*obstacle.shape.0)
}

/// Signed distance between the collision shapes of two bodies at `pose_a` and `pose_b`
/// (reference point, heading): their distance when apart, minus their penetration depth when
/// they overlap, m (parry's exact geometry, as the metrics' smallest clearance).
///
/// ```
/// use flotilla::geometry::clearance_between;
/// use flotilla::shape::{BodyShape, ShapeKind};
/// use nalgebra::Vector2;
/// let disc = BodyShape { kind: ShapeKind::Disc { radius: 0.1 }, offset: Vector2::zeros(), angle: 0.0 };
/// let gap = clearance_between(&disc, (Vector2::zeros(), 0.0), &disc, (Vector2::new(0.5, 0.0), 0.0));
/// assert!((gap - 0.3).abs() < 1e-12);
/// let overlap = clearance_between(&disc, (Vector2::zeros(), 0.0), &disc, (Vector2::new(0.15, 0.0), 0.0));
/// assert!((overlap + 0.05).abs() < 1e-12);
/// ```
pub fn clearance_between(
    a: &BodyShape,
    pose_a: (Vector2<f64>, f64),
    b: &BodyShape,
    pose_b: (Vector2<f64>, f64),
) -> f64 {
    robot_clearance(
        &shared_shape(&a.kind),
        a,
        pose_a,
        &shared_shape(&b.kind),
        b,
        pose_b,
    )
}

/// Signed distance between a body's collision shape at `pose` and an obstacle (negative
/// penetration depth when they overlap, as [`clearance_between`]), m.
pub fn clearance_to_obstacle(
    body: &BodyShape,
    pose: (Vector2<f64>, f64),
    obstacle: &Obstacle,
) -> f64 {
    obstacle_clearance(
        &shared_shape(&body.kind),
        body,
        pose,
        &PlacedShape::obstacle(obstacle),
    )
}

/// parry's distance when the shapes are apart (bit for bit what a distance query gives), and
/// minus the depth of their deepest contact when they touch or overlap, m.
pub(crate) fn signed_distance(
    pa: &DPose2,
    a: &dyn parry2d_f64::shape::Shape,
    pb: &DPose2,
    b: &dyn parry2d_f64::shape::Shape,
) -> f64 {
    match query::distance(pa, a, pb, b).map(|d| d.distance) {
        Ok(d) if d > 0.0 => d,
        Ok(_) => match query::contact(pa, a, pb, b, 0.0) {
            Ok(Some(c)) => c.dist.min(0.0),
            _ => 0.0,
        },
        Err(_) => f64::NAN,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn disc_clearance_is_centre_distance_minus_radii() {
        let disc = BodyShape {
            kind: ShapeKind::Disc { radius: 0.125 },
            offset: Vector2::new(0.03, 0.0),
            angle: 0.0,
        };
        let s = shared_shape(&disc.kind);
        // centres at (0.03, 0) and (1.0 + 0.03·cos(π), 0.03·sin(π)) = (0.97, 0)
        let d = robot_clearance(
            &s,
            &disc,
            (Vector2::zeros(), 0.0),
            &s,
            &disc,
            (Vector2::new(1.0, 0.0), std::f64::consts::PI),
        );
        assert!((d - (0.94 - 0.25)).abs() < 1e-12, "{d}");
    }

    #[test]
    fn closest_point_on_a_box() {
        let o = PlacedShape::obstacle(&Obstacle {
            name: "b".into(),
            kind: ShapeKind::Box {
                half_extents: Vector2::new(0.5, 1.0),
            },
            position: Vector2::new(2.0, 0.0),
            angle: 0.0,
        });
        let (c, inside) = o.closest_point(Vector2::new(0.0, 0.3));
        assert!(!inside);
        assert!((c - Vector2::new(1.5, 0.3)).norm() < 1e-12);
    }
}
