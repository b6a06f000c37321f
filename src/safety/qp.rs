//! The CBF filter's quadratic program in the plane, solved exactly by enumeration:
//!
//! ```text
//! minimise  |v − v_d|²   over v ∈ ℝ²
//! subject to  a_kᵀ v ≥ b_k   (k = 1 … m)        half-planes: the barrier constraints
//!             |v| ≤ v_max                         the speed bound (a disc)
//! ```
//!
//! The feasible set is convex and the cost strictly convex, so the minimiser `v*` is unique
//! and lies on one face of the feasible set: its interior (`v* = v_d`), one line, the circle,
//! a vertex where two lines meet, or a vertex where a line meets the circle (in the plane, at
//! most two constraints are active at a vertex in general position). On each face `v*` is the
//! minimiser of the cost over that face's affine or circular hull, which has a closed form:
//!
//! | active set        | candidate                                                    |
//! |-------------------|--------------------------------------------------------------|
//! | none              | `v_d`                                                        |
//! | line `k`          | `v_d + (b_k − a_kᵀ v_d)/|a_k|² · a_k` (only if `v_d` violates `k`) |
//! | circle            | `v_max · v_d/|v_d|` (only if `|v_d| > v_max`)                |
//! | lines `k`, `l`    | the solution of `[a_kᵀ; a_lᵀ] v = (b_k, b_l)`                |
//! | line `k`, circle  | the two points where line `k` cuts the circle                |
//!
//! `v*` is one of the candidates, and every feasible candidate costs at least as much as `v*`:
//! so the feasible candidate of least cost is `v*` (Boyd and Vandenberghe, *Convex
//! Optimization*, §5.5.3, KKT conditions; the active-set enumeration of Wang, Ames and Egerstedt
//! 2017's two-dimensional QPs). With `m` constraints that is `1 + 3m + m(m−1)/2 + 1`
//! candidates, each checked in `O(m)`: for the handful of neighbours a robot senses, faster
//! than any iterative solver and exact to rounding (checked against Clarabel in the tests).
//!
//! No feasible candidate means the program is infeasible ([`Solution::Infeasible`]): the
//! caller chooses the fallback.
//!
//! **The short way to the same answer.** Most programs a robot poses have a clear answer: the
//! projection on one violated line, or the vertex of two lines meeting at a clear angle, with
//! every other constraint and the speed bound clearly slack there. [`solve`] tries those first
//! (a few candidates, each checked once) and returns one only when it is certified to be the
//! candidate the enumeration picks, computed by the enumeration's own formula, so to the bit;
//! anything else (the speed bound active, constraints nearly active, nearly parallel lines,
//! more than [`SHORT_WAY_MAX`] constraints) goes the whole way. [`solve_from`] tries a guessed
//! active set first (a robot's last one: its programs change little from one evaluation to the
//! next), under the same certificate, so the guess changes how soon the answer is found, never
//! the answer. Certified means: with `ρ` = [`CLEAR`] of the program's scale,
//!
//! - the answer `v` is feasible, every constraint not in its active set has slack `> ρ|a_j|`
//!   at `v` (its line lies farther than `ρ` from `v`) and `|v| < v_max − ρ`;
//! - for a vertex, the two lines meet at a sine `> `[`WELL`], at least one of them is violated
//!   at `v_d`, and each violated one's projection lies clearly (`ρ`) outside the other: the
//!   vertex is then the projection of `v_d` on the wedge of the two, so the optimum.
//!
//! Then every other candidate lies on a line or on the circle at least `ρ` from `v` (to its
//! rounding: Cramer's rule puts the intersection of two lines at sine `σ` off them by about
//! `ε/σ` of the scale, `ε` the unit roundoff, so at most about `2·10⁻⁴` of it at the parallel
//! cut-off `σ = 10⁻¹²`, fifteen times below `ρ`), and a point that far from the optimum of a
//! strictly convex program costs more by about `ρ²`, far above what the feasibility tolerance
//! and rounding can make up (`~10⁻⁹` of the scale squared). So no other feasible candidate is
//! as cheap, and the enumeration's choice is this one. Checked bit for bit against the
//! enumeration in the tests, on random and on degenerate programs, from right and wrong
//! guesses.

use nalgebra::Vector2;

/// `a_kᵀ v ≥ b_k`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct HalfPlane {
    /// `a_k`.
    pub normal: Vector2<f64>,
    /// `b_k`.
    pub bound: f64,
}

impl HalfPlane {
    /// `a_kᵀ v − b_k`: non-negative where the constraint holds.
    #[inline]
    pub fn slack(&self, v: Vector2<f64>) -> f64 {
        self.normal.dot(&v) - self.bound
    }
}

/// The program's answer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Solution {
    /// `v*`; `modified` is false when `v* = v_d` (no constraint was active).
    Optimal {
        /// `v*`.
        velocity: Vector2<f64>,
        /// Whether `v* ≠ v_d`.
        modified: bool,
    },
    /// No `v` satisfies every constraint and the speed bound.
    Infeasible,
}

/// Relative tolerance of the feasibility test of a candidate: a few hundred ulps of the
/// numbers it is computed from (a candidate is exact up to a handful of roundings).
const FEASIBILITY_TOL: f64 = 1e-12;

/// Below this `|det|` (relative to `|a_k||a_l|`), two lines are treated as parallel: their
/// intersection is not a candidate (when parallel lines are both active, the optimum is also
/// the candidate of one of them or of a line and the circle).
const PARALLEL_TOL: f64 = 1e-12;

/// The most constraints the short way of the module doc takes (its scratch lives on the stack).
pub const SHORT_WAY_MAX: usize = 16;

/// `ρ` of the short way, relative to the program's scale (`|v_d|` plus a bound on the farthest
/// line's distance from the origin, the largest `|b|` over the smallest `|a|`; at least
/// 1 mm/s). At `10⁻²` the swarm's programs fell back to the enumeration in 7 % of solves, at
/// `3·10⁻³` in 2 %, with the same answers to the bit (the module doc has the margin).
pub const CLEAR: f64 = 3e-3;

/// The smallest sine of the angle between the two lines of a vertex the short way certifies.
pub const WELL: f64 = 1e-3;

/// Solves the program of the module doc for `v_d`, `constraints` and `v_max` (`f64::INFINITY`:
/// no speed bound): the short way when it certifies its answer, else the enumeration; the same
/// answer to the bit either way.
pub fn solve(v_d: Vector2<f64>, constraints: &[HalfPlane], v_max: f64) -> Solution {
    solve_from(v_d, constraints, v_max, &mut ActiveSet::default())
}

/// A guess at a program's active set for [`solve_from`]: one constraint or two, by their places
/// in the list, or none. A robot's programs change little from one evaluation to the next, so
/// the last answer's active set is usually the next one's.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ActiveSet([u8; 2]);

impl ActiveSet {
    /// No guess.
    pub const NONE: Self = Self([u8::MAX; 2]);

    /// The guess as two bytes (for keeping it in an atomic).
    pub fn to_bits(self) -> u16 {
        u16::from_le_bytes(self.0)
    }

    /// [`Self::to_bits`] back.
    pub fn from_bits(bits: u16) -> Self {
        Self(bits.to_le_bytes())
    }
}

impl Default for ActiveSet {
    fn default() -> Self {
        Self::NONE
    }
}

/// [`solve`], trying the active set `guess` first, and leaving in it the answer's active set
/// when the short way found it ([`ActiveSet::NONE`] otherwise). The guess only decides what is
/// tried first: the short way returns only the candidate it certifies, which is the
/// enumeration's, so the answer is [`solve`]'s to the bit whatever the guess (tested against
/// the enumeration with guesses right and wrong); a right guess saves the search.
///
/// ```
/// use flotilla::safety::qp::{self, ActiveSet, HalfPlane, Solution};
/// use nalgebra::Vector2;
///
/// // x ≥ 1 and y ≥ 2 from v_d = 0: the vertex (1, 2), whatever the guess
/// let line = |x: f64, y: f64, b: f64| HalfPlane { normal: Vector2::new(x, y), bound: b };
/// let cs = [line(1.0, 0.0, 1.0), line(0.0, 1.0, 2.0), line(-1.0, 0.0, -5.0)];
/// let answer = qp::solve(Vector2::zeros(), &cs, 10.0);
/// assert_eq!(answer, Solution::Optimal { velocity: Vector2::new(1.0, 2.0), modified: true });
/// let mut guess = ActiveSet::NONE;
/// assert_eq!(qp::solve_from(Vector2::zeros(), &cs, 10.0, &mut guess), answer);
/// // the answer's active set is left in the guess (and keeps in two bytes): the next program
/// // of the robot starts from it, with the same answer
/// let kept = ActiveSet::from_bits(guess.to_bits());
/// assert_ne!(kept, ActiveSet::NONE);
/// let mut again = kept;
/// assert_eq!(qp::solve_from(Vector2::zeros(), &cs, 10.0, &mut again), answer);
/// assert_eq!(again, kept);
/// ```
pub fn solve_from(
    v_d: Vector2<f64>,
    constraints: &[HalfPlane],
    v_max: f64,
    guess: &mut ActiveSet,
) -> Solution {
    let feasible = |v: Vector2<f64>| is_feasible(v, constraints, v_max);
    if feasible(v_d) {
        *guess = ActiveSet::NONE;
        return Solution::Optimal {
            velocity: v_d,
            modified: false,
        };
    }
    match short_way(v_d, constraints, v_max, guess) {
        Some(velocity) if feasible(velocity) => Solution::Optimal {
            velocity,
            modified: true,
        },
        _ => {
            *guess = ActiveSet::NONE;
            enumerate_outside(v_d, constraints, v_max)
        }
    }
}

/// Does `v` satisfy every constraint and the speed bound, to [`FEASIBILITY_TOL`]?
#[inline]
fn is_feasible(v: Vector2<f64>, constraints: &[HalfPlane], v_max: f64) -> bool {
    let v2 = v.norm_squared();
    v2 <= v_max * v_max * (1.0 + 4.0 * FEASIBILITY_TOL) && {
        // a constraint that holds needs no tolerance: the scale (two square roots) is
        // computed only for a negative slack, once |v| is
        let v_norm = v2.sqrt();
        constraints.iter().all(|c| {
            let slack = c.slack(v);
            slack >= 0.0
                || slack >= -FEASIBILITY_TOL * (1.0 + c.bound.abs() + c.normal.norm() * v_norm)
        })
    }
}

/// The answer when it is a clear one (see the module doc), by the enumeration's formula for
/// its candidate, `guess` first, and its active set left in `guess`; `None`: take the whole way.
#[inline]
fn short_way(
    v_d: Vector2<f64>,
    cs: &[HalfPlane],
    v_max: f64,
    guess: &mut ActiveSet,
) -> Option<Vector2<f64>> {
    let m = cs.len();
    if m > SHORT_WAY_MAX {
        return None;
    }
    // each line's slack at v_d and |a|²; the lines' largest |b| and smallest |a|² (no square
    // root or division per line: the tests below compare squares)
    let (mut s, mut a2) = ([0.0; SHORT_WAY_MAX], [0.0; SHORT_WAY_MAX]);
    let (mut b_max, mut a2_min) = (0.0_f64, f64::INFINITY);
    for (k, c) in cs.iter().enumerate() {
        s[k] = c.slack(v_d);
        a2[k] = c.normal.norm_squared();
        b_max = b_max.max(c.bound.abs());
        a2_min = a2_min.min(a2[k]);
    }
    if a2_min.is_nan() || a2_min <= 0.0 {
        // a line without a normal (or none finite): the whole way
        return None;
    }
    // max |b|/|a| over the lines is the farthest line's distance from the origin; the scale
    // takes an upper bound of it, which only makes ρ larger (the certificate stricter)
    let reach = b_max / a2_min.sqrt();
    let rho = CLEAR * (v_d.norm() + reach).max(1e-3);
    let rho2 = rho * rho;
    // v clearly inside every constraint but the active ones, and inside the speed bound:
    // `Some(true)`; feasible but not clearly (then it is the optimum, uncertified: the search
    // ends): `None`; infeasible: `Some(false)`
    let clear = |v: Vector2<f64>, active: [usize; 2]| {
        let mut clear = true;
        if v_max.is_finite() {
            let speed = v.norm();
            if speed.is_nan() || speed > v_max {
                return Some(false);
            }
            clear = speed < v_max - rho;
        }
        for j in (0..m).filter(|j| !active.contains(j)) {
            let slack = cs[j].slack(v);
            if slack.is_nan() || slack < 0.0 {
                return Some(false);
            }
            // slack > ρ|a_j|
            clear &= slack * slack > rho2 * a2[j];
        }
        clear.then_some(true)
    };
    // the enumeration's candidate of line k alone, if line k is violated
    let single = |k: usize| v_d - cs[k].normal * (s[k] / a2[k]);
    let violated = |k: usize| a2[k] > 0.0 && s[k] < 0.0;
    // the enumeration's candidate of lines k < l, if they meet at a clear angle and each
    // violated one's projection lies clearly outside the other
    let wedge = |k: usize, l: usize| {
        if !(a2[k] > 0.0 && a2[l] > 0.0 && (s[k] < 0.0 || s[l] < 0.0)) {
            return None;
        }
        let (c, d) = (&cs[k], &cs[l]);
        let det = c.normal.x * d.normal.y - c.normal.y * d.normal.x;
        // |det| > WELL |a_k||a_l|, and a slack below −ρ|a|
        let clear_angle = det * det > (WELL * WELL) * (a2[k] * a2[l]);
        let outside = |t: f64, a2: f64| t < 0.0 && t * t > rho2 * a2;
        let k_out = s[k] >= 0.0 || outside(d.slack(single(k)), a2[l]);
        let l_out = s[l] >= 0.0 || outside(c.slack(single(l)), a2[k]);
        (clear_angle && k_out && l_out).then(|| vertex(c, d, det))
    };
    // the guess: taken only when certified (else the search below decides, as without it)
    let [gk, gl] = guess.0.map(usize::from);
    let guessed = match (gk < m && gl < m, gk == gl) {
        (false, _) => None,
        (true, true) => violated(gk).then(|| single(gk)),
        (true, false) => wedge(gk, gl),
    };
    if let Some(v) = guessed
        && clear(v, [gk, gl]) == Some(true)
    {
        return Some(v);
    }
    let found = |k: usize, l: usize| ActiveSet([k, l].map(|x| x as u8));
    for k in (0..m).filter(|&k| violated(k)) {
        let v = single(k);
        if clear(v, [k, k])? {
            *guess = found(k, k);
            return Some(v);
        }
    }
    for k in 0..m {
        for l in k + 1..m {
            if let Some(v) = wedge(k, l)
                && clear(v, [k, l])?
            {
                *guess = found(k, l);
                return Some(v);
            }
        }
    }
    None
}

/// Where the lines of `c` and `d` meet, `det` their normals' determinant: Cramer's rule on
/// `[a_kᵀ; a_lᵀ] v = (b_k, b_l)`.
#[inline(always)]
fn vertex(c: &HalfPlane, d: &HalfPlane, det: f64) -> Vector2<f64> {
    Vector2::new(
        (c.bound * d.normal.y - d.bound * c.normal.y) / det,
        (c.normal.x * d.bound - d.normal.x * c.bound) / det,
    )
}

/// The program solved by enumerating every candidate of the module doc (the yardstick of the
/// short way, and its fallback).
pub fn enumerate(v_d: Vector2<f64>, constraints: &[HalfPlane], v_max: f64) -> Solution {
    if is_feasible(v_d, constraints, v_max) {
        return Solution::Optimal {
            velocity: v_d,
            modified: false,
        };
    }
    enumerate_outside(v_d, constraints, v_max)
}

/// [`enumerate`] for a `v_d` already found infeasible.
fn enumerate_outside(v_d: Vector2<f64>, constraints: &[HalfPlane], v_max: f64) -> Solution {
    let feasible = |v: Vector2<f64>| is_feasible(v, constraints, v_max);
    let mut best: Option<(f64, Vector2<f64>)> = None;
    let mut offer = |v: Vector2<f64>| {
        let cost = (v - v_d).norm_squared();
        if best.is_none_or(|(c, _)| cost < c) && feasible(v) {
            best = Some((cost, v));
        }
    };
    let r2 = v_max * v_max;
    if v_max.is_finite() {
        let n = v_d.norm();
        if n > v_max {
            offer(v_d * (v_max / n));
        }
    }
    for (k, c) in constraints.iter().enumerate() {
        let a2 = c.normal.norm_squared();
        if a2 == 0.0 {
            continue;
        }
        let s = c.slack(v_d);
        if s < 0.0 {
            offer(v_d - c.normal * (s / a2));
        }
        if v_max.is_finite() {
            // the line a·v = b: foot point a b/|a|², direction a⊥; cuts the circle where
            // |foot|² + t²|a|² = v_max²
            let foot = c.normal * (c.bound / a2);
            let rest = r2 - foot.norm_squared();
            if rest >= 0.0 {
                let t = (rest / a2).sqrt();
                let dir = Vector2::new(-c.normal.y, c.normal.x);
                offer(foot + dir * t);
                offer(foot - dir * t);
            }
        }
        for d in &constraints[k + 1..] {
            let det = c.normal.x * d.normal.y - c.normal.y * d.normal.x;
            if det.abs() <= PARALLEL_TOL * c.normal.norm() * d.normal.norm() {
                continue;
            }
            offer(vertex(c, d, det));
        }
    }
    match best {
        Some((_, velocity)) => Solution::Optimal {
            velocity,
            modified: true,
        },
        None => Solution::Infeasible,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn hp(ax: f64, ay: f64, b: f64) -> HalfPlane {
        HalfPlane {
            normal: Vector2::new(ax, ay),
            bound: b,
        }
    }

    fn optimal(s: Solution) -> Vector2<f64> {
        match s {
            Solution::Optimal { velocity, .. } => velocity,
            Solution::Infeasible => panic!("infeasible"),
        }
    }

    /// Exact to rounding: the closed forms are a few operations on numbers of order 1.
    const EXACT: f64 = 1e-14;

    #[test]
    fn an_inactive_constraint_leaves_the_velocity_alone_to_the_bit() {
        let v_d = Vector2::new(0.3, -0.2);
        let s = solve(v_d, &[hp(1.0, 0.0, -1.0)], 1.0);
        assert_eq!(
            s,
            Solution::Optimal {
                velocity: v_d,
                modified: false
            }
        );
    }

    #[test]
    fn one_active_line_is_the_projection_onto_it() {
        // x ≥ 0.5 from v_d = (0, 0.25): the answer is (0.5, 0.25)
        let v = optimal(solve(
            Vector2::new(0.0, 0.25),
            &[hp(2.0, 0.0, 1.0)],
            f64::INFINITY,
        ));
        assert!((v - Vector2::new(0.5, 0.25)).norm() < EXACT, "{v}");
    }

    #[test]
    fn two_active_lines_meet_at_their_vertex() {
        // x ≥ 1, y ≥ 2 from the origin: (1, 2)
        let v = optimal(solve(
            Vector2::zeros(),
            &[hp(1.0, 0.0, 1.0), hp(0.0, 1.0, 2.0)],
            10.0,
        ));
        assert!((v - Vector2::new(1.0, 2.0)).norm() < EXACT, "{v}");
    }

    #[test]
    fn the_speed_bound_alone_scales_the_velocity_down() {
        let v = optimal(solve(Vector2::new(3.0, 4.0), &[], 1.0));
        assert!((v - Vector2::new(0.6, 0.8)).norm() < EXACT, "{v}");
    }

    #[test]
    fn a_line_and_the_circle_meet_where_the_line_cuts_it() {
        // y ≥ 0.6 on the unit disc from v_d = (2, 0): (0.8, 0.6)
        let v = optimal(solve(Vector2::new(2.0, 0.0), &[hp(0.0, 1.0, 0.6)], 1.0));
        assert!((v - Vector2::new(0.8, 0.6)).norm() < EXACT, "{v}");
    }

    #[test]
    fn conflicting_constraints_are_infeasible_not_nan() {
        assert_eq!(
            solve(
                Vector2::zeros(),
                &[hp(1.0, 0.0, 1.0), hp(-1.0, 0.0, 1.0)],
                5.0
            ),
            Solution::Infeasible
        );
        // feasible lines, but beyond the speed bound
        assert_eq!(
            solve(Vector2::zeros(), &[hp(1.0, 0.0, 2.0)], 1.0),
            Solution::Infeasible
        );
    }

    fn same_bits(a: Solution, b: Solution) -> bool {
        match (a, b) {
            (Solution::Infeasible, Solution::Infeasible) => true,
            (
                Solution::Optimal {
                    velocity: x,
                    modified: p,
                },
                Solution::Optimal {
                    velocity: y,
                    modified: q,
                },
            ) => p == q && x.x.to_bits() == y.x.to_bits() && x.y.to_bits() == y.y.to_bits(),
            _ => false,
        }
    }

    #[test]
    fn the_short_way_takes_clear_answers_and_leaves_degenerate_ones() {
        // x ≥ 1, y ≥ 2 from the origin, a third line far off: the vertex, the short way
        let clear = [hp(1.0, 0.0, 1.0), hp(0.0, 1.0, 2.0), hp(-1.0, 0.0, -5.0)];
        let v = short_way(Vector2::zeros(), &clear, 10.0, &mut ActiveSet::default())
            .expect("a clear vertex");
        assert_eq!(v, Vector2::new(1.0, 2.0));
        // one violated line whose projection is clear of the rest
        let one = [hp(1.0, 0.0, 1.0), hp(0.0, 1.0, -3.0)];
        assert_eq!(
            short_way(Vector2::zeros(), &one, 10.0, &mut ActiveSet::default()),
            Some(Vector2::new(1.0, 0.0))
        );
        // a third line through the vertex (three active, the candidates tie): the whole way
        let tied = [clear[0], clear[1], hp(1.0, 1.0, 3.0)];
        assert_eq!(
            short_way(Vector2::zeros(), &tied, 10.0, &mut ActiveSet::default()),
            None
        );
        // the same line twice: the whole way
        assert_eq!(
            short_way(
                Vector2::zeros(),
                &[one[0], one[0]],
                10.0,
                &mut ActiveSet::default()
            ),
            None
        );
        // the speed bound active at the answer: the whole way
        assert_eq!(
            short_way(Vector2::zeros(), &clear, 2.0, &mut ActiveSet::default()),
            None
        );
        // nearly parallel lines (sine 10⁻⁴ < WELL): the whole way
        let thin = [hp(1.0, 0.0, 1.0), hp(1.0, 1e-4, 1.0 + 1e-4)];
        assert_eq!(
            short_way(
                Vector2::new(0.0, -3.0),
                &thin,
                10.0,
                &mut ActiveSet::default()
            ),
            None
        );
        // a guess: the right one is kept and taken; a wrong one gives way to the answer's
        let mut guess = ActiveSet([0, 1]);
        assert_eq!(
            short_way(Vector2::zeros(), &clear, 10.0, &mut guess),
            Some(v)
        );
        assert_eq!(guess, ActiveSet([0, 1]));
        for wrong in [[0, 0], [1, 2], [0, 2], [7, 9], [u8::MAX; 2]] {
            let mut guess = ActiveSet(wrong);
            assert_eq!(
                short_way(Vector2::zeros(), &clear, 10.0, &mut guess),
                Some(v)
            );
            assert_eq!(guess, ActiveSet([0, 1]), "from {wrong:?}");
        }
        let mut guess = ActiveSet([0, 1]);
        assert_eq!(
            solve_from(Vector2::zeros(), &tied, 10.0, &mut guess),
            solve(Vector2::zeros(), &tied, 10.0)
        );
        assert_eq!(guess, ActiveSet::NONE, "the whole way leaves no guess");
        for cs in [&clear[..], &one, &tied, &thin] {
            for v_max in [2.0, 10.0, f64::INFINITY] {
                let v_d = Vector2::new(0.0, -3.0);
                assert!(same_bits(solve(v_d, cs, v_max), enumerate(v_d, cs, v_max)));
            }
        }
    }

    proptest! {
        /// The answer is feasible and no feasible point of a polar grid of the disc is cheaper;
        /// an infeasible answer has no feasible grid point (the KKT residuals and the
        /// comparison with Clarabel are in `tests/it/safety.rs`).
        #[test]
        fn the_answer_is_feasible_and_no_grid_point_is_cheaper(
            vx in -2.0f64..2.0, vy in -2.0f64..2.0,
            cs in proptest::collection::vec((-1.0f64..1.0, -1.0f64..1.0, -1.0f64..0.3), 0..6),
            v_max in 0.2f64..2.0,
        ) {
            let v_d = Vector2::new(vx, vy);
            let cons: Vec<_> = cs.iter().map(|&(a, b, c)| hp(a, b, c)).collect();
            prop_assume!(cons.iter().all(|c| c.normal.norm() > 0.05));
            match solve(v_d, &cons, v_max) {
                Solution::Infeasible => {
                    // then no point of a fine polar grid of the disc is feasible either
                    for i in 0..=40 {
                        for j in 0..64 {
                            let r = v_max * f64::from(i) / 40.0;
                            let a = std::f64::consts::TAU * f64::from(j) / 64.0;
                            let v = Vector2::new(r * a.cos(), r * a.sin());
                            prop_assert!(cons.iter().any(|c| c.slack(v) < 1e-9), "{v} is feasible");
                        }
                    }
                }
                Solution::Optimal { velocity: v, .. } => {
                    prop_assert!(v.norm() <= v_max * (1.0 + 1e-12));
                    for c in &cons {
                        prop_assert!(c.slack(v) >= -1e-12, "slack {}", c.slack(v));
                    }
                    let cost = (v - v_d).norm_squared();
                    for i in 0..=20 {
                        for j in 0..32 {
                            let r = v_max * f64::from(i) / 20.0;
                            let a = std::f64::consts::TAU * f64::from(j) / 32.0;
                            let w = Vector2::new(r * a.cos(), r * a.sin());
                            if cons.iter().all(|c| c.slack(w) >= 0.0) {
                                prop_assert!((w - v_d).norm_squared() >= cost - 1e-12,
                                    "{w} is cheaper than {v}");
                            }
                        }
                    }
                }
            }
        }

        /// The short way gives the enumeration's answer to the bit, on random programs and on
        /// degenerate ones: lines repeated (scaled), lines through one point (a vertex where
        /// three meet, ties between candidates), nearly parallel pairs, barely violated lines
        /// and the speed bound nearly active.
        #[test]
        fn solve_is_the_enumeration_to_the_bit(
            vx in -3.0f64..3.0, vy in -3.0f64..3.0,
            cs in proptest::collection::vec((-1.0f64..1.0, -1.0f64..1.0, -1.0f64..0.5), 0..9),
            repeat in proptest::collection::vec((0usize..9, 0.5f64..2.0), 0..3),
            through in proptest::option::of((-1.0f64..1.0, -1.0f64..1.0, 0usize..3)),
            thin in proptest::option::of((0usize..9, -12i32..-2)),
            barely in proptest::option::of((0usize..9, -16i32..-6)),
            v_max in prop_oneof![Just(f64::INFINITY), 0.05f64..3.0],
            guess in (0u8..12, 0u8..12),
        ) {
            let v_d = Vector2::new(vx, vy);
            let mut cons: Vec<_> = cs.iter().map(|&(a, b, c)| hp(a, b, c)).collect();
            if !cons.is_empty() {
                for &(k, f) in &repeat {
                    let c = cons[k % cons.len()];
                    cons.push(hp(c.normal.x * f, c.normal.y * f, c.bound * f));
                }
                if let Some((px, py, count)) = through {
                    // lines through (px, py): a vertex where several meet
                    let p = Vector2::new(px, py);
                    for j in 0..count.min(cons.len()) {
                        let a = cons[j].normal;
                        cons.push(hp(a.y, -a.x + 0.3, Vector2::new(a.y, -a.x + 0.3).dot(&p)));
                        cons[j].bound = a.dot(&p);
                    }
                }
                if let Some((k, e)) = thin {
                    // a line nearly parallel to line k, turned by 10^e
                    let c = cons[k % cons.len()];
                    let t = 10f64.powi(e);
                    let a = Vector2::new(c.normal.x - t * c.normal.y, c.normal.y + t * c.normal.x);
                    cons.push(hp(a.x, a.y, c.bound + t));
                }
                if let Some((k, e)) = barely {
                    // line k violated at v_d by 10^e
                    let k = k % cons.len();
                    cons[k].bound = cons[k].normal.dot(&v_d) + 10f64.powi(e);
                }
            }
            let (fast, whole) = (solve(v_d, &cons, v_max), enumerate(v_d, &cons, v_max));
            prop_assert!(same_bits(fast, whole), "{fast:?} against {whole:?} for {cons:?}");
            // from any guess, right or wrong, in range or not: the same bits; and the active
            // set it leaves, guessed again, is taken
            let mut guess = ActiveSet([guess.0, guess.1]);
            let guessed = solve_from(v_d, &cons, v_max, &mut guess);
            prop_assert!(same_bits(guessed, whole), "{guessed:?} against {whole:?} for {cons:?}");
            let again = solve_from(v_d, &cons, v_max, &mut guess);
            prop_assert!(same_bits(again, whole));
        }
    }
}
