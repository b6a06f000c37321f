//! `[formation]`: the robots, graph and leaders generated from a shape (lattice points, their
//! neighbour edges, the leaders' offsets), written out as if the file had listed them.

use nalgebra::Vector2;

use super::diagnostics::Ctx;
use super::file::{self, RobotKind, ScenarioFile};
use super::references::reference_trajectory;
use super::{ScenarioError, limits, vec2};
use crate::graph::{Graph, GraphError};

/// Largest number of robots a `[formation]` may generate (the same as for `[[robots]]`).
pub const MAX_FORMATION_ROBOTS: usize = limits::MAX_ROBOTS;
/// Largest number of edges a `[formation]` may generate (the same as for `[graph]`).
const MAX_FORMATION_EDGES: usize = limits::MAX_EDGES;
/// Default `formation.neighbour_radius`: nearest neighbours only.
pub const DEFAULT_NEIGHBOUR_RADIUS: f64 = 1.01;
/// Default `formation.neighbour_radius` of a square lattice: sides and diagonals, the smallest
/// rigid neighbourhood (a square grid of sides only can shear).
pub const DEFAULT_SQUARE_NEIGHBOUR_RADIUS: f64 = 1.5;

/// A formation's points in its frame and its edges `(i, j, d_ij)`, `i < j`, sorted.
struct Layout {
    points: Vec<Vector2<f64>>,
    edges: Vec<(usize, usize, f64)>,
}

fn shape_name(s: file::FormationShape) -> &'static str {
    use file::FormationShape as S;
    match s {
        S::Hexagonal => "hexagonal",
        S::Square => "square",
        S::Ring => "ring",
        S::Line => "line",
        S::Points => "points",
    }
}

/// The first entries of a list of robots, for messages about large formations.
fn some_of(v: &[usize]) -> String {
    const SHOWN: usize = 10;
    let head: Vec<String> = v.iter().take(SHOWN).map(|i| i.to_string()).collect();
    if v.len() > SHOWN {
        format!("[{}, …] ({} in all)", head.join(", "), v.len())
    } else {
        format!("[{}]", head.join(", "))
    }
}

/// Pairs of `points` at most `reach` apart in x (a superset of the pairs at most `reach` apart),
/// found with a sweep along x: `f(i, j)` is called once per candidate pair, `i < j`. The sweep
/// stops once more than [`MAX_FORMATION_EDGES`] pairs were kept (`f` returns whether it kept one).
fn sweep_pairs(points: &[Vector2<f64>], reach: f64, mut f: impl FnMut(usize, usize) -> bool) {
    let mut kept = 0usize;
    let mut order: Vec<usize> = (0..points.len()).collect();
    order.sort_by(|&a, &b| points[a].x.total_cmp(&points[b].x).then(a.cmp(&b)));
    for (k, &a) in order.iter().enumerate() {
        for &b in &order[k + 1..] {
            if points[b].x - points[a].x > reach {
                break;
            }
            if f(a.min(b), a.max(b)) {
                kept += 1;
                if kept > MAX_FORMATION_EDGES {
                    return;
                }
            }
        }
    }
}

/// The points of a triangular lattice nearest to its centre point, as integer coordinates
/// `(a, b)` on the basis `(1, 0)`, `(1/2, √3/2)`: ordered by distance from the centre (exact,
/// `a² + ab + b²`), then by angle in `[0, 2π)`, so index 0 is the centre and the patch grows
/// shell by shell.
fn hexagonal_cells(count: usize) -> Vec<(i64, i64)> {
    let angle = |a: i64, b: i64| {
        let (x, y) = (a as f64 + 0.5 * b as f64, b as f64 * 0.75f64.sqrt());
        let t = y.atan2(x);
        if t < 0.0 {
            t + std::f64::consts::TAU
        } else {
            t
        }
    };
    // a disc of radius r holds about 3.6 r² lattice points
    let mut r = (count as f64 / 3.0).sqrt().ceil() as i64 + 1;
    loop {
        // a² + ab + b² ≥ 3b²/4 (and 3a²/4), so |a|, |b| ≤ 2r/√3 < 2r on the disc
        let mut cells = Vec::new();
        for a in -2 * r..=2 * r {
            for b in -2 * r..=2 * r {
                let norm = a * a + a * b + b * b;
                if norm <= r * r {
                    cells.push((norm, angle(a, b), a, b));
                }
            }
        }
        if cells.len() >= count {
            cells.sort_by(|x, y| x.0.cmp(&y.0).then(x.1.total_cmp(&y.1)));
            return cells
                .into_iter()
                .take(count)
                .map(|(_, _, a, b)| (a, b))
                .collect();
        }
        r *= 2;
    }
}

/// Edges of a lattice given as integer cells: every pair whose squared lattice distance
/// `norm(Δa, Δb)` (in units of `d²`) is at most `radius²`; `d_ij = d √norm`.
fn lattice_edges(
    cells: &[(i64, i64)],
    points: &[Vector2<f64>],
    d: f64,
    radius: f64,
    norm: impl Fn(i64, i64) -> i64,
) -> Vec<(usize, usize, f64)> {
    let mut edges = Vec::new();
    sweep_pairs(points, radius * d * (1.0 + 1e-9), |i, j| {
        let n = norm(cells[j].0 - cells[i].0, cells[j].1 - cells[i].1);
        let keep = n as f64 <= radius * radius;
        if keep {
            edges.push((i, j, d * (n as f64).sqrt()));
        }
        keep
    });
    edges
}

fn formation_layout(ctx: &Ctx, fo: &file::FormationSection) -> Result<Layout, ScenarioError> {
    use file::FormationShape as S;
    let name = shape_name(fo.shape);
    if fo.count == Some(0) {
        return Err(ctx.err(
            "formation.count",
            "is 0; a formation needs at least one robot",
        ));
    }
    if let Some(c) = fo.count.filter(|&c| c > MAX_FORMATION_ROBOTS) {
        return Err(ctx.err(
            "formation.count",
            format!("is {c}; at most {MAX_FORMATION_ROBOTS} robots are accepted"),
        ));
    }
    let radius = match (fo.shape, fo.neighbour_radius) {
        (S::Ring | S::Line, Some(_)) => {
            return Err(ctx.err(
                "formation.neighbour_radius",
                format!(
                    "is not used with shape = \"{name}\": a {} links each robot to the next; remove it",
                    if fo.shape == S::Ring { "ring" } else { "line" }
                ),
            ));
        }
        (_, Some(r)) => ctx.positive("formation.neighbour_radius", r)?,
        (S::Square, None) => DEFAULT_SQUARE_NEIGHBOUR_RADIUS,
        (_, None) => DEFAULT_NEIGHBOUR_RADIUS,
    };
    let (points, edges, unit) = if fo.shape == S::Points {
        if fo.spacing_m.is_some() {
            return Err(ctx.err(
                "formation.spacing_m",
                "is not used with shape = \"points\": points_m are in metres and each edge's d_ij is its points' distance; remove it",
            ));
        }
        let n = fo.points_m.len();
        if n == 0 {
            return Err(ctx.err(
                "formation.points_m",
                "is missing or empty; shape = \"points\" needs at least one point [x, y] (m)",
            ));
        }
        if n > MAX_FORMATION_ROBOTS {
            return Err(ctx.err(
                "formation.points_m",
                format!("has {n} points; at most {MAX_FORMATION_ROBOTS} robots are accepted"),
            ));
        }
        if let Some(c) = fo.count.filter(|&c| c != n) {
            return Err(ctx.err(
                "formation.count",
                format!(
                    "is {c}, but points_m has {n} points; give the same number or leave count out"
                ),
            ));
        }
        let points: Vec<Vector2<f64>> = fo.points_m.iter().map(|&p| vec2(p)).collect();
        // the smallest point distance, with a sweep that narrows as it finds closer pairs
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&a, &b| points[a].x.total_cmp(&points[b].x).then(a.cmp(&b)));
        let mut closest = (f64::INFINITY, 0, 0);
        for (k, &a) in order.iter().enumerate() {
            for &b in &order[k + 1..] {
                if points[b].x - points[a].x > closest.0 {
                    break;
                }
                let dist = (points[b] - points[a]).norm();
                if dist < closest.0 {
                    closest = (dist, a.min(b), a.max(b));
                }
            }
        }
        let (dmin, a, b) = closest;
        if dmin == 0.0 {
            return Err(ctx.err(
                &format!("formation.points_m[{b}]"),
                format!("is the same point as points_m[{a}]; two robots cannot start in one place"),
            ));
        }
        let mut edges = Vec::new();
        if n > 1 {
            let reach = radius * dmin;
            sweep_pairs(&points, reach, |i, j| {
                let dist = (points[j] - points[i]).norm();
                let keep = dist <= reach;
                if keep {
                    edges.push((i, j, dist));
                }
                keep
            });
        }
        (
            points,
            edges,
            format!("the smallest point distance {dmin} m"),
        )
    } else {
        if !fo.points_m.is_empty() {
            return Err(ctx.err(
                "formation.points_m",
                format!("is only for shape = \"points\"; a {name} formation places its robots from count and spacing_m"),
            ));
        }
        let count = fo.count.ok_or_else(|| {
            ctx.err(
                "formation.count",
                format!("is missing; a {name} formation needs the number of robots"),
            )
        })?;
        let d = ctx.positive(
            "formation.spacing_m",
            fo.spacing_m.ok_or_else(|| {
                ctx.err(
                    "formation.spacing_m",
                    format!("is missing; a {name} formation needs its lattice constant (m)"),
                )
            })?,
        )?;
        let (points, edges) = match fo.shape {
            S::Hexagonal => {
                let cells = hexagonal_cells(count);
                let h = 0.75f64.sqrt();
                let points: Vec<_> = cells
                    .iter()
                    .map(|&(a, b)| d * Vector2::new(a as f64 + 0.5 * b as f64, h * b as f64))
                    .collect();
                let edges = lattice_edges(&cells, &points, d, radius, |a, b| a * a + a * b + b * b);
                (points, edges)
            }
            S::Square => {
                // count ≤ MAX_FORMATION_ROBOTS, so the casts are exact
                let cols = (count as f64).sqrt().ceil() as usize;
                let cells: Vec<(i64, i64)> = (0..count)
                    .map(|k| ((k % cols) as i64, (k / cols) as i64))
                    .collect();
                let points: Vec<_> = cells
                    .iter()
                    .map(|&(a, b)| d * Vector2::new(a as f64, b as f64))
                    .collect();
                let edges = lattice_edges(&cells, &points, d, radius, |a, b| a * a + b * b);
                (points, edges)
            }
            S::Ring => {
                let points: Vec<_> = if count == 1 {
                    vec![Vector2::zeros()]
                } else {
                    // the chord 2R sin(π/N) between consecutive points is d
                    let r = d / (2.0 * (std::f64::consts::PI / count as f64).sin());
                    (0..count)
                        .map(|k| {
                            let a = std::f64::consts::TAU * k as f64 / count as f64;
                            r * Vector2::new(a.cos(), a.sin())
                        })
                        .collect()
                };
                let mut edges: Vec<_> = (0..count.saturating_sub(1))
                    .map(|i| (i, i + 1, d))
                    .collect();
                if count > 2 {
                    edges.push((0, count - 1, d));
                }
                (points, edges)
            }
            S::Line | S::Points => {
                let points = (0..count)
                    .map(|k| Vector2::new(d * k as f64, 0.0))
                    .collect();
                let edges = (0..count.saturating_sub(1))
                    .map(|i| (i, i + 1, d))
                    .collect();
                (points, edges)
            }
        };
        (points, edges, format!("spacing_m = {d} m"))
    };
    if edges.len() > MAX_FORMATION_EDGES {
        return Err(ctx.err(
            "formation.neighbour_radius",
            format!("is {radius}; it links more than the {MAX_FORMATION_EDGES} pairs accepted"),
        ));
    }
    let mut edges = edges;
    edges.sort_by_key(|&(i, j, _)| (i, j));
    // connected, as the paper assumes (only a small neighbour_radius can break it)
    let n = points.len();
    if let Err(e) = Graph::new(n, &edges) {
        let reason = match &e {
            GraphError::Disconnected { unreached } => format!(
                "is {radius}; edges link points at most {radius} × {unit} apart, which leaves robots {} unreachable from robot 0: the graph must be connected",
                some_of(unreached)
            ),
            _ => e.to_string(),
        };
        return Err(ctx.err("formation.neighbour_radius", reason));
    }
    Ok(Layout { points, edges })
}

/// With a `[formation]`, the file with the robots, graph and leaders it generates, as if they
/// had been written out (the same checks then apply); `None` without one.
pub(super) fn expand_formation(
    ctx: &Ctx,
    f: &ScenarioFile,
) -> Result<Option<ScenarioFile>, ScenarioError> {
    let Some(fo) = &f.formation else {
        return Ok(None);
    };
    if !f.robots.is_empty() {
        return Err(ctx.err(
            "robots",
            "cannot be given together with [formation], which generates the robots; remove the [[robots]] entries or the [formation] section",
        ));
    }
    if f.graph.is_some() {
        return Err(ctx.err(
            "graph",
            "cannot be given together with [formation], which generates the graph (formation.neighbour_radius); remove [graph] or the [formation] section",
        ));
    }
    if !f.leaders.is_empty() {
        return Err(ctx.err(
            "leaders",
            "cannot be given together with [formation], which places the leaders (formation.leaders) and their offsets; remove the [[leaders]] entries",
        ));
    }
    let layout = formation_layout(ctx, fo)?;
    let n = layout.points.len();

    // leaders: indices of points; offsets δ_k = q_lk − q_l1, so (8) holds
    let leaders = match &fo.leaders {
        Some(l) => l.clone(),
        None if n >= 2 => vec![0, 1],
        None => vec![0],
    };
    if leaders.is_empty() {
        return Err(ctx.err(
            "formation.leaders",
            "is empty; at least one leader is needed (an index of the formation's points)",
        ));
    }
    for (k, &l) in leaders.iter().enumerate() {
        if l >= n {
            return Err(ctx.err(
                &format!("formation.leaders[{k}]"),
                format!(
                    "is {l}, which does not exist: the formation has {n} robots (indices 0 to {})",
                    n - 1
                ),
            ));
        }
        if let Some(prev) = leaders[..k].iter().position(|&p| p == l) {
            return Err(ctx.err(
                &format!("formation.leaders[{k}]"),
                format!("repeats formation.leaders[{prev}] = {l}; each robot tracks at most one virtual leader"),
            ));
        }
    }
    let q1 = layout.points[leaders[0]];

    // initial poses: leader 1's point on virtual leader 1 at t = 0, the formation frame turned
    // to its heading, plus the seeded perturbation
    let unicycle = f.robot.kind == RobotKind::Unicycle;
    let heading = match fo.heading_rad {
        Some(_) if !unicycle => {
            return Err(ctx.err(
                "formation.heading_rad",
                "only unicycles have a heading; remove it for point masses",
            ));
        }
        h => h.unwrap_or(0.0),
    };
    let amp = ctx.non_negative("formation.perturbation_m", fo.perturbation_m)?;
    let r1 = reference_trajectory(ctx, "reference", &f.reference)?.sample(0.0);
    let (s, c) = r1.heading.sin_cos();
    let rot = |v: Vector2<f64>| Vector2::new(c * v.x - s * v.y, s * v.x + c * v.y);
    let mut rng = {
        use rand::SeedableRng;
        rand_chacha::ChaCha8Rng::seed_from_u64(fo.seed)
    };
    let mut draw = || -> f64 {
        use rand::Rng;
        match fo.perturbation {
            file::PerturbationKind::Uniform => amp * (2.0 * rng.random::<f64>() - 1.0),
            file::PerturbationKind::Gaussian => {
                amp * rng.sample::<f64, _>(rand_distr::StandardNormal)
            }
        }
    };
    let robots = layout
        .points
        .iter()
        .map(|&q| {
            let mut p = r1.position + rot(q - q1);
            if amp > 0.0 {
                p.x += draw();
                p.y += draw();
            }
            file::RobotEntry {
                pose: if unicycle {
                    vec![p.x, p.y, r1.heading + heading]
                } else {
                    vec![p.x, p.y]
                },
                velocity: None,
                theta_hat0: None,
                mass_kg: None,
            }
        })
        .collect();
    let edges = layout
        .edges
        .iter()
        .map(|&(i, j, d)| file::EdgeEntry { i, j, spacing_m: d })
        .collect();
    let leaders = leaders
        .iter()
        .map(|&l| {
            let delta = layout.points[l] - q1;
            file::LeaderEntry {
                robot: l,
                offset_m: [delta.x, delta.y],
                reference: None,
            }
        })
        .collect();
    let mut out = f.clone();
    out.robots = robots;
    out.graph = Some(file::GraphSection::Edges { edges });
    out.leaders = leaders;
    Ok(Some(out))
}
