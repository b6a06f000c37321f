//! A uniform grid over points, the spatial index of the non-neighbour repulsion and of the
//! every-step separation metrics.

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
        for yy in cy.saturating_sub(1)..=(cy + 1).min(ny - 1) {
            for xx in cx.saturating_sub(1)..=(cx + 1).min(nx - 1) {
                let cell = yy * nx + xx;
                for &j in &self.cell_items[self.cell_start[cell]..self.cell_start[cell + 1]] {
                    f(j);
                }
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
