//! Collision shapes of robots and obstacles, in SI units and the body frame.
//!
//! A robot's shape is given in its body frame (origin P for unicycles, x along the heading).
//! The physics plant turns these into Rapier colliders, and clearance metrics into parry shapes.

use nalgebra::Vector2;

/// A planar shape, centred on its own origin.
#[derive(Debug, Clone, PartialEq)]
pub enum ShapeKind {
    /// Disc of radius `r` (m).
    Disc {
        /// m.
        radius: f64,
    },
    /// Rectangle with half extents along x and y (m).
    Box {
        /// m.
        half_extents: Vector2<f64>,
    },
    /// Capsule along x: segment of half length `half_length` swept by a disc of `radius`.
    Capsule {
        /// m.
        half_length: f64,
        /// m.
        radius: f64,
    },
    /// Convex polygon, vertices counter-clockwise (m).
    Polygon {
        /// Vertices in the shape's frame.
        vertices: Vec<Vector2<f64>>,
    },
}

impl ShapeKind {
    /// Radius of the smallest origin-centred disc that holds the shape, m.
    pub fn bounding_radius(&self) -> f64 {
        match self {
            Self::Disc { radius } => *radius,
            Self::Box { half_extents } => half_extents.norm(),
            Self::Capsule {
                half_length,
                radius,
            } => half_length + radius,
            Self::Polygon { vertices } => vertices.iter().map(|v| v.norm()).fold(0.0, f64::max),
        }
    }

    /// Its thickness as a radius, m: the disc's or the capsule's radius, a box's smaller half
    /// extent, and for a polygon the smallest distance from the mean of its vertices to an
    /// edge. How deep two shapes may overlap at the start is stated in these terms
    /// ([`crate::scenario::limits::MAX_START_OVERLAP`]).
    pub fn inner_radius(&self) -> f64 {
        match self {
            Self::Disc { radius } | Self::Capsule { radius, .. } => *radius,
            Self::Box { half_extents } => half_extents.x.min(half_extents.y),
            Self::Polygon { vertices } => {
                let n = vertices.len().max(1) as f64;
                let mean = vertices.iter().fold(Vector2::zeros(), |a, v| a + v) / n;
                (0..vertices.len())
                    .map(|k| {
                        let (a, b) = (vertices[k], vertices[(k + 1) % vertices.len()]);
                        let edge = b - a;
                        let len = edge.norm();
                        if len > 0.0 {
                            edge.perp(&(mean - a)).abs() / len
                        } else {
                            (mean - a).norm()
                        }
                    })
                    .fold(f64::INFINITY, f64::min)
            }
        }
    }
}

/// A robot's collision shape: a [`ShapeKind`] placed at `offset` (m) in the body frame, turned
/// by `angle` (rad).
#[derive(Debug, Clone, PartialEq)]
pub struct BodyShape {
    /// The shape.
    pub kind: ShapeKind,
    /// Position of the shape's origin in the body frame, m.
    pub offset: Vector2<f64>,
    /// Rotation of the shape in the body frame, rad.
    pub angle: f64,
}

impl BodyShape {
    /// A disc of `radius` (m) centred on the body's origin.
    pub fn disc(radius: f64) -> Self {
        Self {
            kind: ShapeKind::Disc { radius },
            offset: Vector2::zeros(),
            angle: 0.0,
        }
    }

    /// World position of the shape's centre for a body at `position` with `heading`.
    pub fn centre(&self, position: Vector2<f64>, heading: f64) -> Vector2<f64> {
        let (s, c) = heading.sin_cos();
        position
            + Vector2::new(
                c * self.offset.x - s * self.offset.y,
                s * self.offset.x + c * self.offset.y,
            )
    }
}

/// A fixed obstacle in the world.
#[derive(Debug, Clone, PartialEq)]
pub struct Obstacle {
    /// Name for messages and the viewer.
    pub name: String,
    /// Shape.
    pub kind: ShapeKind,
    /// World position of the shape's origin, m.
    pub position: Vector2<f64>,
    /// World rotation, rad.
    pub angle: f64,
}
