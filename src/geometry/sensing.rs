//! What a law's sensed entries carry ([`crate::control::SensedEntry`]): the closest-point
//! distance and normal between a robot's real shape and another robot's or an obstacle's, from
//! parry's contact query (exact for discs, boxes, capsules and convex polygons alike).

use nalgebra::Vector2;
use parry2d_f64::glamx::{DPose2, DVec2};
use parry2d_f64::query;
use parry2d_f64::shape::SharedShape;

use crate::shape::{BodyShape, Obstacle, ShapeKind};

use super::{body_shape_pose, shared_shape};

fn g(v: Vector2<f64>) -> DVec2 {
    DVec2::new(v.x, v.y)
}

fn n(v: DVec2) -> Vector2<f64> {
    Vector2::new(v.x, v.y)
}

/// How close two shapes are.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Proximity {
    /// Closest-point distance between the shapes, m; the negative penetration depth when they
    /// overlap.
    pub distance: f64,
    /// Unit normal at the other shape's closest point, pointing from it towards this robot.
    pub normal: Vector2<f64>,
    /// The other shape's point closest to this robot's shape, m.
    pub point: Vector2<f64>,
}

/// Every robot's and obstacle's parry shape, placed for proximity queries.
#[derive(Clone)]
pub struct SensingShapes {
    robots: Vec<SharedShape>,
    bodies: Vec<BodyShape>,
    /// How far each robot's shape reaches from its reference point, m.
    reach: Vec<f64>,
    /// The largest of `reach` (0 without robots), m: read at every evaluation of a sensing
    /// law, so kept rather than folded over every robot each time.
    max_reach: f64,
    /// Each robot's radius when its shape is a disc on its reference point (`None`: any other
    /// shape or placement).
    centred_discs: Vec<Option<f64>>,
    obstacles: Vec<(SharedShape, DPose2)>,
}

/// The relative margin of [`SensingShapes::robot_clearly_within`] around its bound.
const CLEARLY: f64 = 1e-9;

/// Two discs of radii `ri` and `rj` centred at `ci` and `cj`, when closer than `within`:
/// parry's ball–ball contact in closed form (what its dispatcher ends in for two balls, tested
/// against it below), without the dispatch and the frame changes, since a sensing law asks for
/// it at every evaluation.
#[inline]
fn discs(ci: Vector2<f64>, ri: f64, cj: Vector2<f64>, rj: f64, within: f64) -> Option<Proximity> {
    let d = cj - ci;
    let len = d.norm();
    let distance = len - ri - rj;
    if distance >= within || distance.is_nan() {
        return None;
    }
    let towards = if len > 0.0 { d / len } else { Vector2::x() };
    Some(Proximity {
        distance,
        normal: -towards,
        point: cj - rj * towards,
    })
}

impl std::fmt::Debug for SensingShapes {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SensingShapes")
            .field("robots", &self.robots.len())
            .field("obstacles", &self.obstacles.len())
            .finish()
    }
}

impl SensingShapes {
    /// The robots with these `shapes` among `obstacles`.
    pub fn new(shapes: &[BodyShape], obstacles: &[Obstacle]) -> Self {
        let reach: Vec<f64> = shapes
            .iter()
            .map(|s| s.offset.norm() + s.kind.bounding_radius())
            .collect();
        Self {
            robots: shapes.iter().map(|s| shared_shape(&s.kind)).collect(),
            bodies: shapes.to_vec(),
            max_reach: reach.iter().copied().fold(0.0, f64::max),
            reach,
            centred_discs: shapes
                .iter()
                .map(|s| match s.kind {
                    ShapeKind::Disc { radius } if s.offset == Vector2::zeros() => Some(radius),
                    _ => None,
                })
                .collect(),
            obstacles: obstacles
                .iter()
                .map(|o| (shared_shape(&o.kind), DPose2::new(g(o.position), o.angle)))
                .collect(),
        }
    }

    /// How far robot `i`'s shape reaches from its reference point, m.
    pub fn reach(&self, i: usize) -> f64 {
        self.reach[i]
    }

    /// Largest [`Self::reach`], m (0 without robots).
    pub fn max_reach(&self) -> f64 {
        self.max_reach
    }

    /// Number of obstacles.
    pub fn obstacle_count(&self) -> usize {
        self.obstacles.len()
    }

    /// Robot `i` at `pose_i` (reference point, heading) and robot `j` at `pose_j`, when their
    /// shapes are closer than `within`.
    #[inline]
    pub fn robot(
        &self,
        i: usize,
        pose_i: (Vector2<f64>, f64),
        j: usize,
        pose_j: (Vector2<f64>, f64),
        within: f64,
    ) -> Option<Proximity> {
        // two discs on their reference points (every shipped point mass): the closed form on
        // the positions themselves, inlined into the sensing pass, whose callers mostly read
        // the distance only
        if let (Some(ri), Some(rj)) = (self.centred_discs[i], self.centred_discs[j]) {
            return discs(pose_i.0, ri, pose_j.0, rj, within);
        }
        self.robot_placed(i, pose_i, j, pose_j, within)
    }

    /// Whether robot `j` at `p_j` is closer to robot `i` at `p_i` than `within` with a distance
    /// of at most `radius` (what [`Self::robot`] and a check of its distance decide), when
    /// both are discs on their reference points and the squared centre distance lies clear of
    /// the bound (by a relative 10⁻⁹, far above the rounding of the square root and the two
    /// subtractions of [`Self::robot`]'s distance): the same answer without a square root.
    /// `None`: not clear, or other shapes; ask [`Self::robot`].
    #[inline]
    pub fn robot_clearly_within(
        &self,
        i: usize,
        p_i: Vector2<f64>,
        j: usize,
        p_j: Vector2<f64>,
        within: f64,
        radius: f64,
    ) -> Option<bool> {
        let (Some(ri), Some(rj)) = (self.centred_discs[i], self.centred_discs[j]) else {
            return None;
        };
        // the centre distance below which both hold: |d| − r_i − r_j < within, ≤ radius (an
        // infinite one takes every finite distance, as the distance's own test does)
        let bound = within.min(radius) + ri + rj;
        if bound.is_nan() || bound <= 0.0 {
            return None;
        }
        let (d2, b2) = ((p_j - p_i).norm_squared(), bound * bound);
        if d2 < b2 * (1.0 - CLEARLY) {
            Some(true)
        } else if d2 > b2 * (1.0 + CLEARLY) {
            Some(false)
        } else {
            None
        }
    }

    /// [`Self::robot`] for any two shapes.
    fn robot_placed(
        &self,
        i: usize,
        pose_i: (Vector2<f64>, f64),
        j: usize,
        pose_j: (Vector2<f64>, f64),
        within: f64,
    ) -> Option<Proximity> {
        let (bi, bj) = (&self.bodies[i], &self.bodies[j]);
        if let (ShapeKind::Disc { radius: ri }, ShapeKind::Disc { radius: rj }) =
            (&bi.kind, &bj.kind)
        {
            // a disc on its reference point needs no rotation (two sine/cosine pairs a pair)
            let centre = |b: &BodyShape, (p, h): (Vector2<f64>, f64)| {
                if b.offset == Vector2::zeros() {
                    p
                } else {
                    b.centre(p, h)
                }
            };
            return discs(centre(bi, pose_i), *ri, centre(bj, pose_j), *rj, within);
        }
        let pj = body_shape_pose(bj, pose_j.0, pose_j.1);
        self.against(i, pose_i, &pj, &self.robots[j], within)
    }

    /// [`Self::robot`] through parry's contact query whatever the shapes (the yardstick of
    /// the closed form for two discs).
    #[cfg(test)]
    fn robot_by_parry(
        &self,
        i: usize,
        pose_i: (Vector2<f64>, f64),
        j: usize,
        pose_j: (Vector2<f64>, f64),
        within: f64,
    ) -> Option<Proximity> {
        let pj = body_shape_pose(&self.bodies[j], pose_j.0, pose_j.1);
        self.against(i, pose_i, &pj, &self.robots[j], within)
    }

    /// Robot `i` at `pose_i` and obstacle `k`, when closer than `within`.
    pub fn obstacle(
        &self,
        i: usize,
        pose_i: (Vector2<f64>, f64),
        k: usize,
        within: f64,
    ) -> Option<Proximity> {
        let (shape, pose) = &self.obstacles[k];
        self.against(i, pose_i, pose, shape, within)
    }

    fn against(
        &self,
        i: usize,
        pose_i: (Vector2<f64>, f64),
        other_pose: &DPose2,
        other: &SharedShape,
        within: f64,
    ) -> Option<Proximity> {
        let pi = body_shape_pose(&self.bodies[i], pose_i.0, pose_i.1);
        match query::contact(&pi, &*self.robots[i].0, other_pose, &*other.0, within) {
            Ok(Some(c)) if c.dist < within => Some(Proximity {
                distance: c.dist,
                // normal1 points from this robot's shape towards the other one
                normal: -n(c.normal1),
                point: n(c.point2),
            }),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The square-root-free decision is the distance's own: random centred discs, with the
    /// pairs drawn at, just inside and just outside the bound (a few ulps to a relative 10⁻⁶
    /// off) as well as anywhere, and the two radii in either order; where it decides, it says
    /// what `robot` and the distance test say, and it leaves the closest calls to them.
    #[test]
    fn a_clear_squared_distance_decides_as_the_distance_does() {
        use rand::{Rng as _, SeedableRng as _};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let (mut decided, mut left) = (0, 0);
        for n in 0..50_000 {
            let disc = |r: f64| BodyShape {
                kind: ShapeKind::Disc { radius: r },
                offset: Vector2::zeros(),
                angle: 0.0,
            };
            let (ri, rj) = (rng.random_range(0.01..0.3), rng.random_range(0.01..0.3));
            let s = SensingShapes::new(&[disc(ri), disc(rj)], &[]);
            let (within, radius): (f64, f64) =
                (rng.random_range(0.0..1.5), rng.random_range(0.0..1.5));
            let bound = within.min(radius) + ri + rj;
            let a = Vector2::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
            let turn = rng.random_range(-3.2..3.2f64);
            let len = match n % 4 {
                0 => rng.random_range(0.0..3.0),
                1 => bound * (1.0 + rng.random_range(-1e-6..1e-6)),
                2 => bound * (1.0 + f64::EPSILON * f64::from(rng.random_range(-8i32..8))),
                _ => bound * (1.0 + rng.random_range(-1e-8..1e-8)),
            };
            let b = a + len * Vector2::new(turn.cos(), turn.sin());
            let truth = s.robot(0, (a, 0.0), 1, (b, 0.0), within).is_some_and(|c| {
                c.distance.partial_cmp(&radius) != Some(std::cmp::Ordering::Greater)
            });
            match s.robot_clearly_within(0, a, 1, b, within, radius) {
                Some(said) => {
                    decided += 1;
                    assert_eq!(
                        said, truth,
                        "{a} {b} r {ri} {rj} within {within} radius {radius}"
                    );
                }
                None => left += 1,
            }
        }
        // the draws at the bound are left to the distance, the others decided
        assert!(
            decided > 35_000 && left > 5_000,
            "{decided} decided, {left} left"
        );
        // other shapes are never decided here
        let boxed = BodyShape {
            kind: ShapeKind::Box {
                half_extents: Vector2::new(0.1, 0.05),
            },
            offset: Vector2::zeros(),
            angle: 0.0,
        };
        let s = SensingShapes::new(&[boxed.clone(), boxed], &[]);
        assert_eq!(
            s.robot_clearly_within(0, Vector2::zeros(), 1, Vector2::new(5.0, 0.0), 1.0, 1.0),
            None
        );
    }

    /// The closed form for two discs is parry's ball–ball contact: random discs with offsets,
    /// headings and radii, apart and overlapping, agree to rounding in distance, normal and
    /// point, and on whether the pair is within the radius.
    #[test]
    fn the_disc_closed_form_is_parrys_contact() {
        use rand::{Rng as _, SeedableRng as _};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut seen = 0;
        for _ in 0..20_000 {
            let mut disc = || BodyShape {
                kind: ShapeKind::Disc {
                    radius: rng.random_range(0.01..0.3),
                },
                // half of them on their reference point, as the shipped robots are
                offset: if rng.random_bool(0.5) {
                    Vector2::zeros()
                } else {
                    Vector2::new(rng.random_range(-0.1..0.1), rng.random_range(-0.1..0.1))
                },
                angle: rng.random_range(-3.0..3.0),
            };
            let s = SensingShapes::new(&[disc(), disc()], &[]);
            let mut pose = || {
                (
                    Vector2::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)),
                    rng.random_range(-3.2..3.2),
                )
            };
            let (a, b) = (pose(), pose());
            let within = rng.random_range(0.0..1.5);
            let (mine, theirs) = (
                s.robot(0, a, 1, b, within),
                s.robot_by_parry(0, a, 1, b, within),
            );
            match (mine, theirs) {
                (Some(m), Some(t)) => {
                    seen += 1;
                    assert!((m.distance - t.distance).abs() < 1e-13, "{m:?} {t:?}");
                    assert!((m.normal - t.normal).norm() < 1e-12, "{m:?} {t:?}");
                    assert!((m.point - t.point).norm() < 1e-12, "{m:?} {t:?}");
                }
                (None, None) => {}
                // only at the radius itself, to rounding
                (m, t) => {
                    let d = m.or(t).expect("one").distance;
                    assert!((d - within).abs() < 1e-12, "{m:?} {t:?} within {within}");
                }
            }
        }
        assert!(seen > 5_000, "{seen} pairs within the radius");
    }

    #[test]
    fn two_discs_and_a_box_are_seen_at_their_closest_points() {
        let disc = BodyShape {
            kind: ShapeKind::Disc { radius: 0.1 },
            offset: Vector2::zeros(),
            angle: 0.0,
        };
        let wall = Obstacle {
            name: "wall".into(),
            kind: ShapeKind::Box {
                half_extents: Vector2::new(0.5, 2.0),
            },
            position: Vector2::new(2.0, 0.0),
            angle: 0.0,
        };
        let s = SensingShapes::new(&[disc.clone(), disc], &[wall]);
        let p = s
            .robot(
                0,
                (Vector2::zeros(), 0.0),
                1,
                (Vector2::new(0.0, 1.0), 0.3),
                1.0,
            )
            .expect("within 1 m");
        assert!((p.distance - 0.8).abs() < 1e-12, "{p:?}");
        assert!((p.normal - Vector2::new(0.0, -1.0)).norm() < 1e-12);
        assert!(
            s.robot(
                0,
                (Vector2::zeros(), 0.0),
                1,
                (Vector2::new(0.0, 1.0), 0.0),
                0.5
            )
            .is_none()
        );
        let o = s
            .obstacle(0, (Vector2::new(1.0, 0.3), 0.0), 0, 1.0)
            .expect("the wall");
        assert!((o.distance - 0.4).abs() < 1e-12, "{o:?}");
        assert!((o.normal - Vector2::new(-1.0, 0.0)).norm() < 1e-12);
        assert!((o.point - Vector2::new(1.5, 0.3)).norm() < 1e-12);
    }
}
