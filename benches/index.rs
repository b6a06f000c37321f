//! Issue 5, "measure and pick": the spatial index behind the non-neighbour repulsion. Each step
//! the index is brought up to date for all robots and every robot asks for the robots within
//! the cutoff, as `world::NeighbourGrid` does. Candidates:
//!
//! * **grid**: `geometry::CellGrid`, a uniform grid with cells of the cutoff, rebuilt by counting
//!   sort (what flotilla uses);
//! * **bvh rebuild**: parry's `Bvh` built from the robots' cutoff boxes every step;
//! * **bvh refit**: the same tree kept between steps, leaves moved in place and refitted;
//! * **all pairs** (1,000 only): the reference the others must beat.
//!
//! The positions are `swarm_1000`'s perturbed hexagonal lattice (0.5 m, cutoff 0.5 m) and the
//! same lattice grown to 10,000 robots, moved a little every step. After each `N` one line gives
//! the cost per robot-step of each, measured interleaved in one run.
//!
//! `cargo bench --bench index` (quick look: `-- --quick`).

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use flotilla::internals::CellGrid;
use nalgebra::Vector2;
use parry2d_f64::bounding_volume::Aabb;
use parry2d_f64::math::Vector;
use parry2d_f64::partitioning::{Bvh, BvhBuildStrategy, BvhWorkspace};

const CUTOFF: f64 = 0.5;

/// `n` points of a hexagonal lattice of 0.5 m (rows of √n), each moved by a fixed pseudo-random
/// amount of up to 2 cm.
fn lattice(n: usize) -> Vec<Vector2<f64>> {
    let side = (n as f64).sqrt().ceil() as usize;
    (0..n)
        .map(|k| {
            let (i, j) = ((k % side) as f64, (k / side) as f64);
            let jit = |s: usize| 0.02 * (((k * s) % 101) as f64 / 50.0 - 1.0);
            Vector2::new(
                0.5 * (i + 0.5 * (j % 2.0)) + jit(7919),
                0.5 * 0.75f64.sqrt() * j + jit(104729),
            )
        })
        .collect()
}

/// Moves every point a little (a slow drift and a wobble), so each step sees new positions.
fn drift(p: &mut [Vector2<f64>], step: usize) {
    let s = (step as f64 * 0.01).sin() * 1e-3;
    for (k, x) in p.iter_mut().enumerate() {
        x.x += 1e-3 + s * ((k % 7) as f64 - 3.0);
        x.y += s * ((k % 5) as f64 - 2.0);
    }
}

fn cutoff_box(p: &Vector2<f64>) -> Aabb {
    Aabb::from_half_extents(Vector::new(p.x, p.y), Vector::splat(0.5 * CUTOFF))
}

/// Pairs closer than the cutoff, counted from each side (the work the controllers do).
fn near(p: &[Vector2<f64>], i: usize, j: usize) -> usize {
    usize::from(j != i && (p[i] - p[j]).norm_squared() < CUTOFF * CUTOFF)
}

struct Grid {
    grid: CellGrid,
}

impl Grid {
    fn step(&mut self, p: &[Vector2<f64>]) -> usize {
        self.grid.rebuild(p, CUTOFF);
        let mut count = 0;
        for i in 0..p.len() {
            self.grid.for_each_near(i, |j| count += near(p, i, j));
        }
        count
    }
}

fn bvh_query(bvh: &Bvh, p: &[Vector2<f64>]) -> usize {
    let mut count = 0;
    for (i, x) in p.iter().enumerate() {
        let q = cutoff_box(x);
        for j in bvh.intersect_aabb(&q) {
            count += near(p, i, j as usize);
        }
    }
    count
}

fn bvh_rebuild(p: &[Vector2<f64>]) -> usize {
    let boxes: Vec<Aabb> = p.iter().map(cutoff_box).collect();
    let bvh = Bvh::from_leaves(BvhBuildStrategy::Binned, &boxes);
    bvh_query(&bvh, p)
}

struct Refit {
    bvh: Bvh,
    ws: BvhWorkspace,
}

impl Refit {
    fn new(p: &[Vector2<f64>]) -> Self {
        let boxes: Vec<Aabb> = p.iter().map(cutoff_box).collect();
        Self {
            bvh: Bvh::from_leaves(BvhBuildStrategy::Binned, &boxes),
            ws: BvhWorkspace::default(),
        }
    }

    fn step(&mut self, p: &[Vector2<f64>]) -> usize {
        for (i, x) in p.iter().enumerate() {
            self.bvh
                .insert_or_update_partially(cutoff_box(x), i as u32, 0.0);
        }
        self.bvh.refit(&mut self.ws);
        bvh_query(&self.bvh, p)
    }
}

fn all_pairs(p: &[Vector2<f64>]) -> usize {
    let mut count = 0;
    for i in 0..p.len() {
        for j in 0..p.len() {
            count += near(p, i, j);
        }
    }
    count
}

/// Median over `rounds` interleaved rounds of each case's mean time per call, s.
fn interleaved(rounds: usize, cases: &mut [&mut dyn FnMut()]) -> Vec<f64> {
    let mut times = vec![Vec::new(); cases.len()];
    for _ in 0..rounds {
        for (c, t) in cases.iter_mut().zip(&mut times) {
            let reps = 20;
            let t0 = std::time::Instant::now();
            for _ in 0..reps {
                c();
            }
            t.push(t0.elapsed().as_secs_f64() / reps as f64);
        }
    }
    times
        .into_iter()
        .map(|mut t| {
            t.sort_by(f64::total_cmp);
            t[t.len() / 2]
        })
        .collect()
}

fn bench_index(c: &mut Criterion) {
    let mut g = c.benchmark_group("neighbour_index");
    g.sample_size(20);
    for n in [1000usize, 10_000] {
        g.throughput(Throughput::Elements(n as u64));
        let mut p = lattice(n);
        let mut grid = Grid {
            grid: CellGrid::default(),
        };
        let mut refit = Refit::new(&p);
        // the three indices find the same pairs
        let expected = grid.step(&p);
        assert!(expected > 2 * n, "the lattice must have close pairs");
        assert_eq!(bvh_rebuild(&p), expected);
        assert_eq!(refit.step(&p), expected);
        if n <= 1000 {
            assert_eq!(all_pairs(&p), expected);
        }
        let mut k = 0;
        g.bench_function(BenchmarkId::new("grid", n), |b| {
            b.iter(|| {
                drift(&mut p, k);
                k += 1;
                black_box(grid.step(&p))
            })
        });
        g.bench_function(BenchmarkId::new("bvh_rebuild", n), |b| {
            b.iter(|| {
                drift(&mut p, k);
                k += 1;
                black_box(bvh_rebuild(&p))
            })
        });
        g.bench_function(BenchmarkId::new("bvh_refit", n), |b| {
            b.iter(|| {
                drift(&mut p, k);
                k += 1;
                black_box(refit.step(&p))
            })
        });
        let p = std::cell::RefCell::new(p);
        let t = interleaved(
            7,
            &mut [
                &mut || {
                    black_box(grid.step(&p.borrow()));
                },
                &mut || {
                    black_box(bvh_rebuild(&p.borrow()));
                },
                &mut || {
                    black_box(refit.step(&p.borrow()));
                },
            ],
        );
        let ns = |s: f64| s * 1e9 / n as f64;
        let mut line = format!(
            "neighbour_index/{n}: grid {:.0} ns, bvh rebuild {:.0} ns ({:.1}×), bvh refit {:.0} ns ({:.1}×)",
            ns(t[0]),
            ns(t[1]),
            t[1] / t[0],
            ns(t[2]),
            t[2] / t[0]
        );
        if n <= 1000 {
            let pb = p.borrow();
            let t_all = interleaved(
                3,
                &mut [&mut || {
                    black_box(all_pairs(&pb));
                }],
            );
            line += &format!(
                ", all pairs {:.0} ns ({:.1}×)",
                ns(t_all[0]),
                t_all[0] / t[0]
            );
        }
        println!("{line} per robot-step (median of interleaved runs)");
    }
    g.finish();
}

criterion_group!(benches, bench_index);
criterion_main!(benches);
