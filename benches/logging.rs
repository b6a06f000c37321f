//! The cost of logging to Rerun: the paper scenario (ideal plant, 600 s, dt = 1 ms) with and
//! without a `.rrd` recording, measured in one run so the ratio is meaningful.
//!
//! `cargo bench --bench logging`.

use std::hint::black_box;
use std::path::Path;

use criterion::{Criterion, criterion_group, criterion_main};
use flotilla::sim::{self, PlantKind, RunOptions};
use flotilla::viewer::{Layout, Sink, Viewer};
use flotilla::{Overrides, scenario};

fn bench_logging(c: &mut Criterion) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scenarios/paper_circle.toml");
    let m = scenario::load(&path, Overrides::default()).expect("asset");
    let dir = std::env::temp_dir().join("flotilla-bench-logging");
    std::fs::create_dir_all(&dir).expect("temp dir");
    let mut g = c.benchmark_group("paper_circle_ideal_600s");
    g.sample_size(10);
    g.bench_function("no_logging", |b| {
        b.iter(|| black_box(sim::run(&m, PlantKind::Ideal, &mut [], RunOptions::default()).robots))
    });
    g.bench_function("rerun_save", |b| {
        b.iter(|| {
            let viewer = Viewer::new(Sink::Save(dir.join("bench.rrd")), &Layout::run(&m))
                .expect("recording");
            let mut obs = viewer.observer(&m, "", false);
            let r = sim::run(&m, PlantKind::Ideal, &mut [&mut obs], RunOptions::default());
            drop(obs);
            viewer.finish().expect("flushed");
            black_box(r.robots)
        })
    });
    g.finish();
}

criterion_group!(benches, bench_logging);
criterion_main!(benches);
