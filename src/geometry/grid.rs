//! A uniform grid over points, the spatial index of the non-neighbour repulsion and of the
//! every-step separation metrics, and the near lists (Verlet lists) built from it that sensing
//! laws read.

use nalgebra::Vector2;

/// A uniform grid over points with cells no smaller than a reach, built in O(N) with a counting
/// sort and no allocation once its buffers have grown; shared by the non-neighbour repulsion
/// and the every-step separation metrics.
#[derive(Debug, Clone, Default)]
pub struct CellGrid {
    dims: (usize, usize),
    cell_start: Vec<usize>,
    cell_items: Vec<usize>,
    cell_of: Vec<usize>,
    fill: Vec<usize>,
}

impl CellGrid {
    /// Rebuilds the cells for `positions`, each cell at least `reach` wide.
    ///
    /// Non-finite positions (an intermediate RK4 stage of a diverging run, which the run's
    /// finiteness check stops right after) all go to the first cell, and a span too wide for
    /// cells of `reach` gives one cell: the grid never indexes out of its bounds or loops.
    pub fn rebuild(&mut self, positions: &[Vector2<f64>], reach: f64) {
        let finite = |p: &Vector2<f64>| p.x.is_finite() && p.y.is_finite();
        let (mut lo, mut hi) = (
            Vector2::repeat(f64::INFINITY),
            Vector2::repeat(f64::NEG_INFINITY),
        );
        for p in positions.iter().filter(|p| finite(p)) {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        let span = hi - lo;
        // cap the grid at ~4 cells per robot so a spread-out swarm cannot blow up memory
        let cap = (4 * positions.len()).max(1) as f64;
        let cells = |cell: f64| ((span.x / cell).floor() + 1.0) * ((span.y / cell).floor() + 1.0);
        let (nx, ny, cell) = if span.x.is_finite() && span.y.is_finite() && reach > 0.0 {
            let mut cell = reach;
            while cells(cell) > cap && cell.is_finite() {
                cell *= 2.0;
            }
            let nx = (span.x / cell).floor() as usize + 1;
            let ny = (span.y / cell).floor() as usize + 1;
            (nx, ny, cell)
        } else {
            (1, 1, f64::INFINITY)
        };
        // the cell of a coordinate: its offset from `lo` in cells, clamped; NaN casts to 0
        let index = |v: f64, lo: f64, n: usize| {
            let k = (v - lo) / cell;
            if k.is_finite() && k > 0.0 {
                (k as usize).min(n - 1)
            } else {
                0
            }
        };
        self.dims = (nx, ny);
        self.cell_start.clear();
        self.cell_start.resize(nx * ny + 1, 0);
        self.cell_of.clear();
        for p in positions {
            let cx = index(p.x, lo.x, nx);
            let cy = index(p.y, lo.y, ny);
            let c = cy * nx + cx;
            self.cell_of.push(c);
            self.cell_start[c + 1] += 1;
        }
        for k in 0..nx * ny {
            self.cell_start[k + 1] += self.cell_start[k];
        }
        self.cell_items.clear();
        self.cell_items.resize(positions.len(), 0);
        self.fill.clear();
        self.fill.extend_from_slice(&self.cell_start);
        for (i, &c) in self.cell_of.iter().enumerate() {
            self.cell_items[self.fill[c]] = i;
            self.fill[c] += 1;
        }
    }

    /// Calls `f(j)` for every point `j` (including `i`) in `i`'s cell and the 8 around it,
    /// row by row: every point closer to `i` than the reach is among them.
    pub fn for_each_near(&self, i: usize, mut f: impl FnMut(usize)) {
        let (nx, ny) = self.dims;
        let c = self.cell_of[i];
        let (cx, cy) = (c % nx, c / nx);
        let (x0, x1) = (cx.saturating_sub(1), (cx + 1).min(nx - 1));
        for yy in cy.saturating_sub(1)..=(cy + 1).min(ny - 1) {
            // the row's cells are consecutive, and so are their points: one slice, in the
            // order cell by cell
            let (first, last) = (yy * nx + x0, yy * nx + x1);
            for &j in &self.cell_items[self.cell_start[first]..self.cell_start[last + 1]] {
                f(j);
            }
        }
    }

    /// Number of points in the grid.
    pub fn len(&self) -> usize {
        self.cell_of.len()
    }

    /// True when the grid holds no points.
    pub fn is_empty(&self) -> bool {
        self.cell_of.is_empty()
    }
}

/// The lists' margin beyond the reach they serve, as a fraction of it: [`NearLists`] hold,
/// for every point, the points within `(1 + SKIN)·reach` of it, and stay valid while no point
/// has moved farther than [`KEEP`] of the margin from where it was when they were built.
pub const SKIN: f64 = 0.25;

/// How far a point may move, as a fraction of the margin, before [`NearLists`] are rebuilt:
/// below half, so that two points moving towards each other by that much each are still in
/// each other's lists (`|p_j − p_i| < reach` then implies a distance below `reach + 2·KEEP·margin
/// < reach + margin` at the build, with room to spare for rounding).
pub const KEEP: f64 = 0.45;

/// Every point's near points (Verlet lists): built from a [`CellGrid`] on the first use after
/// a [`Self::reset`] that finds a point moved too far since the last build, and otherwise
/// kept from pass to pass, so that a swarm that moves little between passes (the stages of
/// an RK4 step, or control periods) pays for one grid scan in many. Each list holds, in
/// increasing order, every point `j ≠ i` closer to `i` than `(1 + `[`SKIN`]`)·reach` at the
/// build; so, while every point is within [`KEEP`] of the margin of where it was then, every
/// point now closer than `reach` is in it (the caller tests the distance).
///
/// Safe to share between a pass's threads: the first to ask checks (and if need be rebuilds)
/// the lists, the others wait for it, and every one gets the same lists.
#[derive(Debug, Default)]
pub struct NearLists {
    current: std::sync::OnceLock<Lists>,
    /// The last pass's lists, for the next pass to check (and keep or rebuild).
    kept: std::sync::Mutex<Option<Lists>>,
    reach: f64,
}

/// The lists of [`NearLists`], as of their last build.
#[derive(Debug, Default)]
pub struct Lists {
    grid: CellGrid,
    /// The points at the build.
    anchors: Vec<Vector2<f64>>,
    /// Point `i`'s list is `items[start[i]..start[i + 1]]`.
    start: Vec<usize>,
    items: Vec<usize>,
    /// The reach the lists serve.
    reach: f64,
    /// Builds so far (for the tests and the benches).
    builds: usize,
}

impl Lists {
    /// The points `j ≠ i` near `i`, increasing: a superset of those now closer than the reach.
    #[inline]
    pub fn near(&self, i: usize) -> &[usize] {
        &self.items[self.start[i]..self.start[i + 1]]
    }

    /// How many times the lists have been built.
    #[cfg(test)]
    pub fn builds(&self) -> usize {
        self.builds
    }

    /// Whether the lists still serve `reach` over `positions`: every point within [`KEEP`] of
    /// the margin of its anchor (a non-finite point never is).
    fn cover(&self, positions: &[Vector2<f64>], reach: f64) -> bool {
        let keep = KEEP * SKIN * reach;
        self.reach == reach
            && self.anchors.len() == positions.len()
            && positions
                .iter()
                .zip(&self.anchors)
                .all(|(p, a)| (p - a).norm_squared() <= keep * keep)
    }

    fn rebuild(&mut self, positions: &[Vector2<f64>], reach: f64) {
        let outer = (1.0 + SKIN) * reach;
        let outer_sq = outer * outer;
        self.grid.rebuild(positions, outer);
        self.anchors.clear();
        self.anchors.extend_from_slice(positions);
        self.start.clear();
        self.items.clear();
        self.start.push(0);
        for (i, p) in positions.iter().enumerate() {
            let first = self.items.len();
            let items = &mut self.items;
            self.grid.for_each_near(i, |j| {
                if j != i && (positions[j] - p).norm_squared() < outer_sq {
                    items.push(j);
                }
            });
            self.items[first..].sort_unstable();
            self.start.push(self.items.len());
        }
        self.reach = reach;
        self.builds += 1;
    }
}

impl NearLists {
    /// Starts a pass over new positions: the next [`Self::get`] checks the lists against them,
    /// for points closer than `reach`.
    pub fn reset(&mut self, reach: f64) {
        if let Some(l) = self.current.take() {
            *self
                .kept
                .get_mut()
                .unwrap_or_else(std::sync::PoisonError::into_inner) = Some(l);
        }
        self.reach = reach;
    }

    /// The lists over `positions` (the same positions at every call between two resets).
    #[inline]
    pub fn get(&self, positions: &[Vector2<f64>]) -> &Lists {
        match self.current.get() {
            Some(l) => l,
            None => self.check(positions),
        }
    }

    /// The first [`Self::get`] after a reset (kept out of its callers' code).
    #[cold]
    #[inline(never)]
    fn check(&self, positions: &[Vector2<f64>]) -> &Lists {
        self.current.get_or_init(|| {
            let mut l = self
                .kept
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner)
                .take()
                .unwrap_or_default();
            if !l.cover(positions, self.reach) {
                l.rebuild(positions, self.reach);
            }
            l
        })
    }
}

/// Calls `f(i, j)` (`i < j`) once for every pair of `points` closer than `reach`, and for some
/// a little farther (the pairs of neighbouring cells of side `reach`); stops at the first
/// `Break`. The cells are sorted, not allocated over the points' span, so the work is
/// O(N log N) plus the pairs found however far apart the points lie; non-finite points are
/// skipped.
pub fn for_each_close_pair<B>(
    points: &[Vector2<f64>],
    reach: f64,
    mut f: impl FnMut(usize, usize) -> std::ops::ControlFlow<B>,
) -> std::ops::ControlFlow<B> {
    use std::ops::ControlFlow;
    if !(reach > 0.0 && reach.is_finite()) {
        return ControlFlow::Continue(());
    }
    // `as` saturates: cells beyond ±2^63 merge, which only adds pairs to look at
    let cell = |p: &Vector2<f64>| ((p.x / reach).floor() as i64, (p.y / reach).floor() as i64);
    let mut order: Vec<((i64, i64), usize)> = points
        .iter()
        .enumerate()
        .filter(|(_, p)| p.x.is_finite() && p.y.is_finite())
        .map(|(i, p)| (cell(p), i))
        .collect();
    order.sort_unstable();
    let keys: Vec<(i64, i64)> = order.iter().map(|(k, _)| *k).collect();
    let run = |key: (i64, i64)| {
        let lo = keys.partition_point(|k| *k < key);
        let hi = lo + keys[lo..].partition_point(|k| *k == key);
        lo..hi
    };
    let pair = |a: usize, b: usize| (a.min(b), a.max(b));
    let mut start = 0;
    while start < order.len() {
        let key = keys[start];
        let here = start..start + keys[start..].partition_point(|k| *k == key);
        for a in here.clone() {
            for b in a + 1..here.end {
                let (i, j) = pair(order[a].1, order[b].1);
                f(i, j)?;
            }
            // half of the 8 neighbours, so that each pair of cells is seen once
            for (dx, dy) in [(1, 0), (-1, 1), (0, 1), (1, 1)] {
                let other = (key.0.saturating_add(dx), key.1.saturating_add(dy));
                if other == key {
                    continue;
                }
                for b in run(other) {
                    let (i, j) = pair(order[a].1, order[b].1);
                    f(i, j)?;
                }
            }
        }
        start = here.end;
    }
    ControlFlow::Continue(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Near lists, reset and asked again over moved points, always hold every point closer
    /// than the reach, in increasing order, whether they were kept (small moves) or rebuilt
    /// (a move beyond their margin), also when threads ask at once; and a move within the
    /// margin keeps them.
    #[test]
    fn near_lists_hold_every_close_point_as_the_points_move() {
        let reach = 0.5;
        let lattice = |shift: f64, wobble: f64| -> Vec<Vector2<f64>> {
            (0..40)
                .map(|k| {
                    let w = wobble * f64::from(k % 5 - 2);
                    Vector2::new(
                        f64::from(k % 7) * 0.45 + shift + w,
                        f64::from(k / 7) * 0.4 - w,
                    )
                })
                .collect()
        };
        let mut lists = NearLists::default();
        let mut builds = Vec::new();
        // the margin is SKIN·reach = 0.125: each point may move up to KEEP of it (0.056)
        for (shift, wobble) in [
            (0.0, 0.0),
            (0.02, 0.0),
            (0.02, 0.012),
            (0.3, 0.0),
            (0.3, 0.03),
            (f64::NAN, 0.0),
        ] {
            let points = lattice(shift, wobble);
            lists.reset(reach);
            let seen: Vec<Vec<Vec<usize>>> = std::thread::scope(|s| {
                let asks: Vec<_> = (0..3)
                    .map(|_| {
                        s.spawn(|| {
                            (0..40)
                                .map(|i| lists.get(&points).near(i).to_vec())
                                .collect()
                        })
                    })
                    .collect();
                asks.into_iter()
                    .map(|h| h.join().expect("no panic"))
                    .collect()
            });
            builds.push(lists.get(&points).builds());
            for per_thread in seen {
                for (i, got) in per_thread.iter().enumerate() {
                    assert!(got.windows(2).all(|w| w[0] < w[1]), "increasing: {got:?}");
                    assert!(!got.contains(&i));
                    let close: Vec<usize> = (0..40)
                        .filter(|&j| j != i && (points[j] - points[i]).norm() < reach)
                        .collect();
                    let listed: Vec<usize> = got
                        .iter()
                        .copied()
                        .filter(|&j| (points[j] - points[i]).norm() < reach)
                        .collect();
                    assert_eq!(listed, close, "shift {shift}, wobble {wobble}, point {i}");
                }
            }
        }
        // built at the start; kept for a shift of 0.02, and with a wobble of up to 0.024 on
        // top (every point within 0.050 of its anchor); rebuilt for the shift of 0.3, and for
        // its wobble of up to 0.06 in x and y (0.085 from the anchors); a point that is not
        // finite forces a build
        assert_eq!(builds, [1, 1, 1, 2, 3, 4]);
    }

    #[test]
    fn close_pairs_are_all_found_once() {
        // a 7 × 7 lattice 1 m apart, one point far away and one not finite
        let mut points: Vec<Vector2<f64>> = (0..49)
            .map(|k| Vector2::new(f64::from(k % 7), f64::from(k / 7)))
            .collect();
        points.push(Vector2::new(1e12, -1e12));
        points.push(Vector2::new(f64::NAN, 0.0));
        let mut seen = Vec::new();
        let _ = for_each_close_pair::<()>(&points, 1.5, |i, j| {
            if (points[i] - points[j]).norm() < 1.5 {
                seen.push((i, j));
            }
            std::ops::ControlFlow::Continue(())
        });
        seen.sort_unstable();
        let mut want = Vec::new();
        for i in 0..points.len() {
            for j in i + 1..points.len() {
                if (points[i] - points[j]).norm() < 1.5 {
                    want.push((i, j));
                }
            }
        }
        // 6 · 7 horizontal, 6 · 7 vertical and 2 · 6 · 6 diagonal neighbours
        assert_eq!(want.len(), 42 + 42 + 72);
        assert_eq!(seen, want);
    }
}
