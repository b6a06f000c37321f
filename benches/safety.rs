//! The CBF safety filter's cost per robot-step (issue 23's target: at most 1 µs with up to 6
//! active neighbours): the whole filter on a view with `m` sensed robots (constraints built,
//! the program solved), the robots placed so that every constraint matters (inside `D`'s reach
//! and ahead of the desired velocity), and the exact solver alone.
//!
//! `cargo bench --no-default-features --bench safety`; quick look: add `-- --quick`.

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use flotilla::adaptation::{AdaptiveLaw, Theta};
use flotilla::control::{Body, LawView, LocalField, OwnView, SensedEntry, SensedId};
use flotilla::safety::qp::HalfPlane;
use flotilla::safety::{self, CbfConfig, ClassK};
use nalgebra::{Vector2, Vector3};

/// `m` robots on an arc ahead of robot 0 (at the origin, asked to move along +x), 0.3 m away:
/// with `D = 0.25` and `γ = 1` each constrains the desired velocity of 1 m/s.
fn crowd(m: usize) -> Vec<SensedEntry> {
    (0..m)
        .map(|k| {
            let a = std::f64::consts::PI + 0.9 * (k as f64 - 0.5 * (m as f64 - 1.0)) / m as f64;
            let rel = 0.3 * Vector2::new(a.cos(), a.sin()); // p_0 − p_j
            SensedEntry {
                id: SensedId::Robot(k + 1),
                neighbour: false,
                relative_position: rel,
                distance: rel.norm() - 0.25,
                normal: rel.normalize(),
                velocity: Vector2::zeros(),
            }
        })
        .collect()
}

fn bench_filter(c: &mut Criterion) {
    let cfg = CbfConfig {
        gamma: 1.0,
        class_k: ClassK::Linear,
        safety_distance: 0.25,
        obstacle_distance: 0.125,
        max_speed: 1.0,
        sensing_radius: 1.0,
        look_ahead: 0.05,
        solve_every: safety::SolveEvery::Evaluation,
        right_hand: 0.0,
    };
    let own = OwnView {
        facing: Vector2::new(1.0, 0.0),
        ..OwnView::default()
    };
    let field = LocalField::default();
    let theta = Theta::zeros();
    let adapt = AdaptiveLaw::paper(Vector3::repeat(1.0), 50.0);
    let v_d = Vector2::new(1.0, 0.05);
    let mut g = c.benchmark_group("cbf_filter");
    for m in [1usize, 2, 4, 6, 10] {
        let entries = crowd(m);
        let view =
            LawView::new(0, 0.0, &own, &[], None, &field, &theta, &adapt).with_sensed(&entries);
        let mut scratch = Vec::new();
        let o = safety::cbf(&cfg, Body::PointMass, &view, v_d, &mut scratch);
        assert!(o.active, "every case must constrain the velocity");
        g.bench_with_input(BenchmarkId::new("robot_step", m), &m, |b, _| {
            b.iter(|| {
                black_box(safety::cbf(
                    &cfg,
                    Body::PointMass,
                    black_box(&view),
                    black_box(v_d),
                    &mut scratch,
                ))
            })
        });
        let cons: Vec<HalfPlane> = scratch.clone();
        g.bench_with_input(BenchmarkId::new("qp_only", m), &m, |b, _| {
            b.iter(|| black_box(safety::qp::solve(black_box(v_d), black_box(&cons), 1.0)))
        });
        // the yardstick: the whole enumeration, which the short way's answers equal to the bit
        g.bench_with_input(BenchmarkId::new("qp_enumeration", m), &m, |b, _| {
            b.iter(|| black_box(safety::qp::enumerate(black_box(v_d), black_box(&cons), 1.0)))
        });
    }
    g.finish();
}

criterion_group!(benches, bench_filter);
criterion_main!(benches);
