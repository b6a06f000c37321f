//! The communication graph: undirected, with a desired spacing `d_ij` per edge.
//!
//! Robot `i`'s controller may read only the robots in `N_i` (Section 2). The graph must be
//! connected (the paper's standing assumption) and an edge between two leaders must agree with
//! their virtual leaders' offsets, `d_ij = ‖z_ri − z_rj‖` (8).

use std::collections::BTreeSet;

/// One undirected edge `i – j` with its desired distance `d_ij` (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Edge {
    /// Lower endpoint index.
    pub i: usize,
    /// Higher endpoint index.
    pub j: usize,
    /// Desired distance `d_ij`, m.
    pub spacing: f64,
}

/// A neighbour of a robot, as that robot's controller sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Neighbour {
    /// Index of the neighbour robot.
    pub robot: usize,
    /// Index of the edge in [`Graph::edges`].
    pub edge: usize,
}

/// Why a graph was refused (the fields are the ones the message names).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[allow(missing_docs)]
pub enum GraphError {
    /// An edge names a robot that does not exist.
    #[error("edge {edge} ({i}–{j}) names robot {missing}, but there are only {n} robots (0..{n})")]
    NoSuchRobot {
        edge: usize,
        i: usize,
        j: usize,
        missing: usize,
        n: usize,
    },
    /// An edge from a robot to itself.
    #[error("edge {edge} is a self-loop on robot {i}")]
    SelfLoop { edge: usize, i: usize },
    /// The same unordered pair twice.
    #[error("edge {edge} ({i}–{j}) repeats edge {first}")]
    Duplicate {
        edge: usize,
        first: usize,
        i: usize,
        j: usize,
    },
    /// A spacing that is not a finite positive length.
    #[error("edge {edge} ({i}–{j}) has spacing {spacing} m; it must be finite and > 0")]
    BadSpacing {
        edge: usize,
        i: usize,
        j: usize,
        spacing: f64,
    },
    /// Not every robot can be reached from robot 0.
    #[error("the graph is not connected: robots {unreached:?} cannot be reached from robot 0")]
    Disconnected { unreached: Vec<usize> },
}

/// An undirected graph over `n` robots with per-edge spacing and neighbour lists.
#[derive(Debug, Clone, PartialEq)]
pub struct Graph {
    n: usize,
    edges: Vec<Edge>,
    neighbours: Vec<Vec<Neighbour>>,
}

impl Graph {
    /// Builds and checks a graph from an explicit edge list `(i, j, d_ij)`; it must be connected.
    pub fn new(n: usize, edges: &[(usize, usize, f64)]) -> Result<Self, GraphError> {
        let g = Self::with_components(n, edges)?;
        let unreached = g.unreached_from_0();
        if !unreached.is_empty() {
            return Err(GraphError::Disconnected { unreached });
        }
        Ok(g)
    }

    /// Like [`Self::new`] but accepts several connected components (several formations).
    pub fn with_components(n: usize, edges: &[(usize, usize, f64)]) -> Result<Self, GraphError> {
        let mut seen = std::collections::BTreeMap::new();
        let mut out = Vec::with_capacity(edges.len());
        for (k, &(a, b, spacing)) in edges.iter().enumerate() {
            for m in [a, b] {
                if m >= n {
                    return Err(GraphError::NoSuchRobot {
                        edge: k,
                        i: a,
                        j: b,
                        missing: m,
                        n,
                    });
                }
            }
            if a == b {
                return Err(GraphError::SelfLoop { edge: k, i: a });
            }
            let (i, j) = (a.min(b), a.max(b));
            if let Some(&first) = seen.get(&(i, j)) {
                return Err(GraphError::Duplicate {
                    edge: k,
                    first,
                    i: a,
                    j: b,
                });
            }
            if !(spacing.is_finite() && spacing > 0.0) {
                return Err(GraphError::BadSpacing {
                    edge: k,
                    i: a,
                    j: b,
                    spacing,
                });
            }
            seen.insert((i, j), k);
            out.push(Edge { i, j, spacing });
        }
        let mut neighbours = vec![Vec::new(); n];
        for (k, e) in out.iter().enumerate() {
            neighbours[e.i].push(Neighbour {
                robot: e.j,
                edge: k,
            });
            neighbours[e.j].push(Neighbour {
                robot: e.i,
                edge: k,
            });
        }
        Ok(Self {
            n,
            edges: out,
            neighbours,
        })
    }

    /// Component index of every robot (components numbered from 0 in order of their lowest robot).
    pub fn components(&self) -> Vec<usize> {
        let mut comp = vec![usize::MAX; self.n];
        let mut next = 0;
        for start in 0..self.n {
            if comp[start] != usize::MAX {
                continue;
            }
            comp[start] = next;
            let mut stack = vec![start];
            while let Some(v) = stack.pop() {
                for nb in &self.neighbours[v] {
                    if comp[nb.robot] == usize::MAX {
                        comp[nb.robot] = next;
                        stack.push(nb.robot);
                    }
                }
            }
            next += 1;
        }
        comp
    }

    /// Complete graph, every pair at the same spacing.
    pub fn complete(n: usize, spacing: f64) -> Result<Self, GraphError> {
        let mut e = Vec::new();
        for i in 0..n {
            for j in i + 1..n {
                e.push((i, j, spacing));
            }
        }
        Self::new(n, &e)
    }

    /// Ring `0–1–…–(n−1)–0` (a path for `n = 2`).
    pub fn ring(n: usize, spacing: f64) -> Result<Self, GraphError> {
        let mut e: Vec<_> = (0..n.saturating_sub(1))
            .map(|i| (i, i + 1, spacing))
            .collect();
        if n > 2 {
            e.push((n - 1, 0, spacing));
        }
        Self::new(n, &e)
    }

    /// Path `0–1–…–(n−1)`.
    pub fn path(n: usize, spacing: f64) -> Result<Self, GraphError> {
        let e: Vec<_> = (0..n.saturating_sub(1))
            .map(|i| (i, i + 1, spacing))
            .collect();
        Self::new(n, &e)
    }

    /// Number of robots.
    pub fn len(&self) -> usize {
        self.n
    }

    /// True when there are no robots.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// The edges, lower index first in each.
    pub fn edges(&self) -> &[Edge] {
        &self.edges
    }

    /// `N_i`: the neighbours of robot `i`.
    pub fn neighbours(&self, i: usize) -> &[Neighbour] {
        &self.neighbours[i]
    }

    /// True when every robot is reachable from every other.
    pub fn is_connected(&self) -> bool {
        self.unreached_from_0().is_empty()
    }

    fn unreached_from_0(&self) -> Vec<usize> {
        if self.n == 0 {
            return Vec::new();
        }
        let mut seen = vec![false; self.n];
        let mut stack = vec![0];
        seen[0] = true;
        while let Some(v) = stack.pop() {
            for nb in &self.neighbours[v] {
                if !seen[nb.robot] {
                    seen[nb.robot] = true;
                    stack.push(nb.robot);
                }
            }
        }
        (0..self.n).filter(|&v| !seen[v]).collect()
    }

    /// The edges whose both ends are in `set`.
    pub fn edges_within(&self, set: &BTreeSet<usize>) -> impl Iterator<Item = (usize, &Edge)> {
        self.edges
            .iter()
            .enumerate()
            .filter(move |(_, e)| set.contains(&e.i) && set.contains(&e.j))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_have_the_right_edges() {
        assert_eq!(Graph::complete(4, 1.0).unwrap().edges().len(), 6);
        assert_eq!(Graph::ring(5, 1.0).unwrap().edges().len(), 5);
        assert_eq!(Graph::ring(2, 1.0).unwrap().edges().len(), 1);
        let p = Graph::path(4, 1.0).unwrap();
        assert_eq!(p.edges().len(), 3);
        assert_eq!(p.neighbours(1).len(), 2);
        assert_eq!(p.neighbours(0).len(), 1);
    }

    #[test]
    fn bad_graphs_are_refused() {
        assert!(matches!(
            Graph::new(3, &[(0, 3, 1.0)]),
            Err(GraphError::NoSuchRobot { missing: 3, .. })
        ));
        assert!(matches!(
            Graph::new(2, &[(1, 1, 1.0)]),
            Err(GraphError::SelfLoop { .. })
        ));
        assert!(matches!(
            Graph::new(2, &[(0, 1, 1.0), (1, 0, 1.0)]),
            Err(GraphError::Duplicate { first: 0, .. })
        ));
        assert!(matches!(
            Graph::new(2, &[(0, 1, 0.0)]),
            Err(GraphError::BadSpacing { .. })
        ));
        assert_eq!(
            Graph::new(4, &[(0, 1, 1.0), (2, 3, 1.0)]),
            Err(GraphError::Disconnected {
                unreached: vec![2, 3]
            })
        );
    }
}
