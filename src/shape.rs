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
