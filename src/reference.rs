//! Reference trajectories and the virtual leaders built on them.
//!
//! Virtual leader 1 follows a reference `z_r1(t)`: a unicycle (41) with piecewise-constant
//! `(u_r, ω_r)`, a lemniscate (figure eight), or a smooth path through timed waypoints. Every
//! other virtual leader `k` sits at a constant offset `δ_k` in leader 1's frame,
//! `p_rk = p_r1 + Rot(ψ_r1) δ_k` ((40), spec erratum 8), so (8) holds by construction.
//! Everything is analytic: position and its first four derivatives, heading, `u_r`, `ω_r` and
//! their rates.
//!
//! | code name   | symbol         | unit   |
//! |-------------|----------------|--------|
//! | `position`  | `p_r`          | m      |
//! | `velocity`  | `ṗ_r`          | m/s    |
//! | `accel`     | `p̈_r`          | m/s²   |
//! | `heading`   | `ψ_r`          | rad    |
//! | `speed`     | `u_r`          | m/s    |
//! | `turn_rate` | `ω_r`          | rad/s  |

use nalgebra::{Matrix2, Vector2};

/// Below this speed (m/s) a reference counts as resting (spec erratum 8).
pub const REST_SPEED: f64 = 1e-12;

/// The state of one virtual leader at one time.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LeaderState {
    /// `p_r`, m.
    pub position: Vector2<f64>,
    /// `ṗ_r`, m/s.
    pub velocity: Vector2<f64>,
    /// `p̈_r`, m/s².
    pub accel: Vector2<f64>,
    /// `p⃛_r`, m/s³.
    pub jerk: Vector2<f64>,
    /// `p⁗_r`, m/s⁴ (used only to carry offsets through rotation).
    pub snap: Vector2<f64>,
    /// `ψ_r`, rad.
    pub heading: f64,
    /// `u_r`, m/s.
    pub speed: f64,
    /// `u̇_r`, m/s².
    pub speed_rate: f64,
    /// `ω_r`, rad/s.
    pub turn_rate: f64,
    /// `ω̇_r`, rad/s².
    pub turn_accel: f64,
    /// `ω̈_r`, rad/s³.
    pub turn_jerk: f64,
}

/// One piece of a unicycle reference: constant `(u_r, ω_r)` for `duration_secs`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UnicycleSegment {
    /// Length of the piece, s; `f64::INFINITY` for the last one.
    pub duration_secs: f64,
    /// `u_r`, m/s.
    pub speed: f64,
    /// `ω_r`, rad/s.
    pub turn_rate: f64,
}

/// The trajectory of virtual leader 1.
#[derive(Debug, Clone, PartialEq)]
pub enum Trajectory {
    /// (41) with piecewise-constant `(u_r, ω_r)`, starting at `start = (x, y, ψ)`. After the
    /// last segment the reference stops.
    Unicycle {
        /// `(x, y, ψ)` at `t = 0`.
        start: [f64; 3],
        /// Pieces, in order, with the pose at the start of each precomputed.
        segments: Vec<(f64, [f64; 3], UnicycleSegment)>,
    },
    /// Lemniscate of Gerono: `p = c + (A sin Ωt, (B/2) sin 2Ωt)` rotated by `rotation`.
    Lemniscate {
        /// Centre `c`, m.
        centre: Vector2<f64>,
        /// Half-width `A`, m.
        half_width: f64,
        /// `B`, m: the figure spans `±B/2` across its axis.
        half_height: f64,
        /// `Ω = 2π / period`, rad/s.
        angular_freq: f64,
        /// Rotation of the figure, rad.
        rotation: f64,
    },
    /// A natural cubic spline in time through waypoints `(t_k, p_k)`; resting before the first
    /// and after the last waypoint, with the heading of the nearest end.
    Spline(Spline),
}

/// Natural cubic spline through `(t_k, p_k)`, one per coordinate.
#[derive(Debug, Clone, PartialEq)]
pub struct Spline {
    times: Vec<f64>,
    points: Vec<Vector2<f64>>,
    /// Second derivatives at the knots.
    second: Vec<Vector2<f64>>,
}

impl Spline {
    /// Builds the spline; needs at least two waypoints with strictly increasing times.
    pub fn new(times: Vec<f64>, points: Vec<Vector2<f64>>) -> Self {
        let n = times.len();
        let mut second = vec![Vector2::zeros(); n];
        if n > 2 {
            // Tridiagonal system for natural end conditions (Thomas algorithm).
            let mut c_prime = vec![0.0; n];
            let mut d_prime = vec![Vector2::zeros(); n];
            for k in 1..n - 1 {
                let h0 = times[k] - times[k - 1];
                let h1 = times[k + 1] - times[k];
                let rhs =
                    6.0 * ((points[k + 1] - points[k]) / h1 - (points[k] - points[k - 1]) / h0);
                let diag = 2.0 * (h0 + h1) - h0 * c_prime[k - 1];
                c_prime[k] = h1 / diag;
                d_prime[k] = (rhs - h0 * d_prime[k - 1]) / diag;
            }
            for k in (1..n - 1).rev() {
                second[k] = d_prime[k] - c_prime[k] * second[k + 1];
            }
        }
        Self {
            times,
            points,
            second,
        }
    }

    /// Position and its first three derivatives at `t`, and whether `t` is inside the path.
    fn eval(&self, t: f64) -> ([Vector2<f64>; 4], bool) {
        let n = self.times.len();
        if t <= self.times[0] {
            return (
                [
                    self.points[0],
                    Vector2::zeros(),
                    Vector2::zeros(),
                    Vector2::zeros(),
                ],
                false,
            );
        }
        if t >= self.times[n - 1] {
            return (
                [
                    self.points[n - 1],
                    Vector2::zeros(),
                    Vector2::zeros(),
                    Vector2::zeros(),
                ],
                false,
            );
        }
        let k = self.times.partition_point(|&tk| tk <= t) - 1;
        let (t0, t1) = (self.times[k], self.times[k + 1]);
        let h = t1 - t0;
        let (a, b) = ((t1 - t) / h, (t - t0) / h);
        let (p0, p1, m0, m1) = (
            self.points[k],
            self.points[k + 1],
            self.second[k],
            self.second[k + 1],
        );
        let pos = a * p0 + b * p1 + ((a * a * a - a) * m0 + (b * b * b - b) * m1) * (h * h / 6.0);
        let vel = (p1 - p0) / h + ((1.0 - 3.0 * a * a) * m0 + (3.0 * b * b - 1.0) * m1) * (h / 6.0);
        let acc = a * m0 + b * m1;
        let jerk = (m1 - m0) / h;
        ([pos, vel, acc, jerk], true)
    }

    /// Heading of the path at its ends, for the resting reference.
    fn end_heading(&self, at_start: bool) -> f64 {
        let n = self.times.len();
        let ([_, v, _, _], _) = if at_start {
            self.eval_inside(self.times[0])
        } else {
            self.eval_inside(self.times[n - 1])
        };
        v.y.atan2(v.x)
    }

    fn eval_inside(&self, t: f64) -> ([Vector2<f64>; 4], bool) {
        let eps = 1e-9 * (self.times[self.times.len() - 1] - self.times[0]);
        let t = t.clamp(self.times[0] + eps, self.times[self.times.len() - 1] - eps);
        self.eval(t)
    }
}

fn rot(angle: f64) -> Matrix2<f64> {
    let (s, c) = angle.sin_cos();
    Matrix2::new(c, -s, s, c)
}

/// `J v`: `v` turned by +90°.
pub fn perp(v: Vector2<f64>) -> Vector2<f64> {
    Vector2::new(-v.y, v.x)
}

fn cross(a: Vector2<f64>, b: Vector2<f64>) -> f64 {
    a.x * b.y - a.y * b.x
}

/// `sin(x)/x`, exact at 0.
fn sinc(x: f64) -> f64 {
    if x.abs() < 1e-8 {
        1.0 - x * x / 6.0
    } else {
        x.sin() / x
    }
}

impl Trajectory {
    /// A unicycle reference with the given pieces (the last lasts forever when its duration is
    /// infinite).
    pub fn unicycle(start: [f64; 3], pieces: &[UnicycleSegment]) -> Self {
        let mut segments = Vec::with_capacity(pieces.len());
        let mut t0 = 0.0;
        let mut pose = start;
        for seg in pieces {
            segments.push((t0, pose, *seg));
            if seg.duration_secs.is_finite() {
                pose = unicycle_pose(pose, seg, seg.duration_secs);
                t0 += seg.duration_secs;
            }
        }
        Self::Unicycle { start, segments }
    }

    /// Samples virtual leader 1 at time `t` (s).
    pub fn sample(&self, t: f64) -> LeaderState {
        self.sample_facing(t).0
    }

    /// [`Self::sample`], with `(sin ψ_r, cos ψ_r)` of its heading when the sample computed
    /// them on the way (a unicycle path does), so that offset leaders need not compute them
    /// again (the same bits: the same functions of the same angle).
    pub fn sample_facing(&self, t: f64) -> (LeaderState, Option<(f64, f64)>) {
        let state = match self {
            Self::Unicycle { start, segments } => {
                // the active piece: the last one that has started
                let active = segments.iter().rev().find(|(t0, _, _)| t >= *t0);
                let Some(&(t0, pose, seg)) = active.or(segments.first()) else {
                    return (resting(Vector2::new(start[0], start[1]), start[2]), None);
                };
                let tau = (t - t0).max(0.0);
                if tau > seg.duration_secs {
                    let end = unicycle_pose(pose, &seg, seg.duration_secs);
                    return (resting(Vector2::new(end[0], end[1]), end[2]), None);
                }
                let p = unicycle_pose(pose, &seg, tau);
                let (u, w) = (seg.speed, seg.turn_rate);
                let h = Vector2::new(p[2].cos(), p[2].sin());
                let n = perp(h);
                // (41) with constant (u, ω): a circle arc or a line
                let state = LeaderState {
                    position: Vector2::new(p[0], p[1]),
                    velocity: u * h,
                    accel: u * w * n,
                    jerk: -u * w * w * h,
                    snap: -u * w * w * w * n,
                    heading: p[2],
                    speed: u,
                    speed_rate: 0.0,
                    turn_rate: w,
                    turn_accel: 0.0,
                    turn_jerk: 0.0,
                };
                return (state, Some((h.y, h.x)));
            }
            Self::Lemniscate {
                centre,
                half_width,
                half_height,
                angular_freq,
                rotation,
            } => {
                let (a, b, w) = (*half_width, *half_height, *angular_freq);
                let (s1, c1) = (w * t).sin_cos();
                let (s2, c2) = (2.0 * w * t).sin_cos();
                let r = rot(*rotation);
                // x = A sin Ωt, y = B sin Ωt cos Ωt = (B/2) sin 2Ωt
                let d = [
                    Vector2::new(a * s1, 0.5 * b * s2),
                    Vector2::new(a * w * c1, b * w * c2),
                    Vector2::new(-a * w * w * s1, -2.0 * b * w * w * s2),
                    Vector2::new(-a * w.powi(3) * c1, -4.0 * b * w.powi(3) * c2),
                    Vector2::new(a * w.powi(4) * s1, 8.0 * b * w.powi(4) * s2),
                ];
                from_derivatives(
                    centre + r * d[0],
                    [r * d[1], r * d[2], r * d[3], r * d[4]],
                    rotation + b.atan2(a),
                )
            }
            Self::Spline(sp) => {
                let ([p, v, a, j], inside) = sp.eval(t);
                if !inside {
                    return (resting(p, sp.end_heading(t <= sp.times[0])), None);
                }
                from_derivatives(p, [v, a, j, Vector2::zeros()], sp.end_heading(true))
            }
        };
        (state, None)
    }
}

fn unicycle_pose(pose: [f64; 3], seg: &UnicycleSegment, tau: f64) -> [f64; 3] {
    let half = 0.5 * seg.turn_rate * tau;
    let chord = seg.speed * tau * sinc(half);
    let mid = pose[2] + half;
    [
        pose[0] + chord * mid.cos(),
        pose[1] + chord * mid.sin(),
        pose[2] + seg.turn_rate * tau,
    ]
}

fn resting(position: Vector2<f64>, heading: f64) -> LeaderState {
    LeaderState {
        position,
        heading,
        ..LeaderState::default()
    }
}

/// `u, ψ, ω` and their rates from the derivatives of a path (erratum 8's formulas), with
/// `rest_heading` where the path rests.
fn from_derivatives(p: Vector2<f64>, d: [Vector2<f64>; 4], rest_heading: f64) -> LeaderState {
    let [v, a, j, s] = d;
    let q = v.norm_squared();
    let u = q.sqrt();
    if u < REST_SPEED {
        return LeaderState {
            position: p,
            velocity: v,
            accel: a,
            jerk: j,
            snap: s,
            heading: rest_heading,
            ..LeaderState::default()
        };
    }
    let c = cross(v, a);
    let dd = v.dot(&a);
    let c_dot = cross(v, j);
    let d_dot = a.norm_squared() + v.dot(&j);
    let c_ddot = cross(a, j) + cross(v, s);
    LeaderState {
        position: p,
        velocity: v,
        accel: a,
        jerk: j,
        snap: s,
        heading: v.y.atan2(v.x),
        speed: u,
        speed_rate: dd / u,
        turn_rate: c / q,
        turn_accel: c_dot / q - 2.0 * c * dd / (q * q),
        turn_jerk: c_ddot / q - 4.0 * c_dot * dd / (q * q) - 2.0 * c * d_dot / (q * q)
            + 8.0 * c * dd * dd / (q * q * q),
    }
}

/// The virtual leaders: the reference trajectories and every leader's offset `δ_k` in the frame
/// of its own reference. The paper has one reference (`z_r1`); several references make several
/// formations in one scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct VirtualLeaders {
    /// The references; `trajectories[0]` is `z_r1(t)`.
    pub trajectories: Vec<Trajectory>,
    /// Index into `trajectories` of each virtual leader.
    pub family: Vec<usize>,
    /// `δ_k` for each virtual leader, m (leader 1's is normally zero).
    pub offsets: Vec<Vector2<f64>>,
}

impl VirtualLeaders {
    /// One reference for every leader (the paper's case).
    pub fn single(trajectory: Trajectory, offsets: Vec<Vector2<f64>>) -> Self {
        Self {
            trajectories: vec![trajectory],
            family: vec![0; offsets.len()],
            offsets,
        }
    }

    /// Virtual leader `k` (0-based) at time `t`: (40) with `d_k(t) = Rot(ψ_r1(t)) δ_k`.
    pub fn sample(&self, k: usize, t: f64) -> LeaderState {
        let (r1, mut facing) = self.trajectories[self.family[k]].sample_facing(t);
        offset_leader_facing(&r1, self.offsets[k], &mut facing)
    }

    /// All virtual leaders at `t`, into `out` (no allocation once `out` has the capacity).
    pub fn sample_all(&self, t: f64, out: &mut Vec<LeaderState>) {
        out.clear();
        if self.trajectories.len() == 1 {
            // leader 1's heading's sine and cosine once, for every offset leader
            let (r1, mut facing) = self.trajectories[0].sample_facing(t);
            for &d in &self.offsets {
                out.push(offset_leader_facing(&r1, d, &mut facing));
            }
        } else {
            out.extend((0..self.offsets.len()).map(|k| self.sample(k, t)));
        }
    }
}

/// Leader at offset `delta` in `r1`'s frame (spec erratum 8).
pub fn offset_leader(r1: &LeaderState, delta: Vector2<f64>) -> LeaderState {
    offset_leader_facing(r1, delta, &mut None)
}

/// [`offset_leader`] with `(sin ψ_r1, cos ψ_r1)` in `facing` if known; computed (and kept
/// there for the next offset) if not.
fn offset_leader_facing(
    r1: &LeaderState,
    delta: Vector2<f64>,
    facing: &mut Option<(f64, f64)>,
) -> LeaderState {
    if delta == Vector2::zeros() {
        return *r1;
    }
    let (w, wd, wdd) = (r1.turn_rate, r1.turn_accel, r1.turn_jerk);
    let (s, c) = *facing.get_or_insert_with(|| r1.heading.sin_cos());
    // rot(ψ_r1) δ
    let q = Matrix2::new(c, -s, s, c) * delta;
    let jq = perp(q);
    // derivatives of q = Rot(ψ) δ: q̇ = ω Jq, q̈ = ω̇ Jq − ω² q, q⃛ = (ω̈ − ω³) Jq − 3ωω̇ q
    let qd = w * jq;
    let qdd = wd * jq - w * w * q;
    let qddd = (wdd - w * w * w) * jq - 3.0 * w * wd * q;
    // q⁗ enters only ω̈ of this leader, which nothing downstream uses: leave it out
    let mut s = from_derivatives(
        r1.position + q,
        [r1.velocity + qd, r1.accel + qdd, r1.jerk + qddd, r1.snap],
        r1.heading,
    );
    if s.speed < REST_SPEED {
        // erratum 8: a resting offset leader takes leader 1's heading and turn rate
        s.heading = r1.heading;
        s.turn_rate = r1.turn_rate;
        s.turn_accel = r1.turn_accel;
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    const FD: f64 = 1e-4;

    fn fd_check(tr: &Trajectory, delta: Vector2<f64>, t: f64) {
        let vl = VirtualLeaders::single(tr.clone(), vec![delta]);
        let s = vl.sample(0, t);
        let sp = vl.sample(0, t + FD);
        let sm = vl.sample(0, t - FD);
        let tol = 1e-6;
        assert!(((sp.position - sm.position) / (2.0 * FD) - s.velocity).norm() < tol);
        assert!(((sp.velocity - sm.velocity) / (2.0 * FD) - s.accel).norm() < tol);
        assert!(((sp.accel - sm.accel) / (2.0 * FD) - s.jerk).norm() < tol);
        assert!(((sp.speed - sm.speed) / (2.0 * FD) - s.speed_rate).abs() < tol);
        let dpsi = (sp.heading - sm.heading + std::f64::consts::PI)
            .rem_euclid(2.0 * std::f64::consts::PI)
            - std::f64::consts::PI;
        assert!((dpsi / (2.0 * FD) - s.turn_rate).abs() < tol, "{t}");
        assert!(((sp.turn_rate - sm.turn_rate) / (2.0 * FD) - s.turn_accel).abs() < tol);
        assert!((s.velocity.norm() - s.speed).abs() < 1e-12);
    }

    #[test]
    fn unicycle_reference_is_the_circle_of_the_paper() {
        let tr = Trajectory::unicycle(
            [1.0, 0.0, std::f64::consts::FRAC_PI_2],
            &[UnicycleSegment {
                duration_secs: f64::INFINITY,
                speed: 0.01,
                turn_rate: 0.01,
            }],
        );
        for t in [0.0, 10.0, 157.0, 600.0] {
            let s = tr.sample(t);
            assert!((s.position.norm() - 1.0).abs() < 1e-12);
            let ang = 0.01 * t;
            assert!((s.position - Vector2::new(ang.cos(), ang.sin())).norm() < 1e-12);
        }
        // leader 2 at (0, −0.3) in leader 1's frame rides the 1.3 m circle at 0.013 m/s
        let l2 = offset_leader(&tr.sample(100.0), Vector2::new(0.0, -0.3));
        assert!((l2.position.norm() - 1.3).abs() < 1e-12);
        assert!((l2.speed - 0.013).abs() < 1e-12);
        assert!((l2.turn_rate - 0.01).abs() < 1e-12);
        fd_check(&tr, Vector2::new(0.0, -0.3), 50.0);
    }

    #[test]
    fn piecewise_unicycle_is_continuous_and_stops_at_the_end() {
        let tr = Trajectory::unicycle(
            [0.0, 0.0, 0.0],
            &[
                UnicycleSegment {
                    duration_secs: 10.0,
                    speed: 0.1,
                    turn_rate: 0.0,
                },
                UnicycleSegment {
                    duration_secs: 5.0,
                    speed: 0.1,
                    turn_rate: 0.2,
                },
            ],
        );
        let a = tr.sample(10.0 - 1e-9);
        let b = tr.sample(10.0 + 1e-9);
        assert!((a.position - b.position).norm() < 1e-9);
        assert!((a.position - Vector2::new(1.0, 0.0)).norm() < 1e-9);
        let end = tr.sample(100.0);
        assert_eq!(end.speed, 0.0);
        assert!((end.heading - 1.0).abs() < 1e-12);
        fd_check(&tr, Vector2::new(0.1, -0.2), 12.0);
    }

    #[test]
    fn lemniscate_and_spline_derivatives_match_finite_differences() {
        let lem = Trajectory::Lemniscate {
            centre: Vector2::new(1.0, 2.0),
            half_width: 2.0,
            half_height: 1.0,
            angular_freq: 0.05,
            rotation: 0.3,
        };
        for t in [1.0, 17.0, 40.0, 77.0] {
            fd_check(&lem, Vector2::zeros(), t);
            fd_check(&lem, Vector2::new(0.0, -0.5), t);
        }
        let sp = Trajectory::Spline(Spline::new(
            vec![0.0, 10.0, 25.0, 40.0],
            vec![
                Vector2::new(0.0, 0.0),
                Vector2::new(1.0, 0.5),
                Vector2::new(2.0, -0.5),
                Vector2::new(3.0, 0.0),
            ],
        ));
        for t in [3.0, 12.0, 30.0] {
            fd_check(&sp, Vector2::zeros(), t);
        }
        // passes through the waypoints
        assert!((sp.sample(25.0).position - Vector2::new(2.0, -0.5)).norm() < 1e-12);
        assert_eq!(sp.sample(50.0).speed, 0.0);
    }
}
