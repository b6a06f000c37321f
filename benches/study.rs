//! Studies: the machinery's cost per run against the same runs made one by one with the
//! function `flotilla run` uses (paper scenario, each plant), and the parallel speed-up of a
//! 40-run study on two jobs against one. Quick: few samples, since one iteration is a study.

use std::path::Path;

use criterion::{BatchSize, Criterion, criterion_group, criterion_main};
use flotilla::recording::RecordFilter;
use flotilla::sim::{PlantKind, RunOptions};
use flotilla::study::{self, StudyOptions};

fn study_text(scenario: &str, plants: &str, runs: usize, secs: f64) -> String {
    let root = env!("CARGO_MANIFEST_DIR");
    format!(
        r#"name = "bench"
scenario = "{root}/assets/scenarios/{scenario}"
plants = [{plants}]
seed = 3

[set]
"simulation.duration_secs" = {secs:?}

[samples]
count = {runs}

[[samples.draws]]
path = "robots[*].pose"
apply = "offset"
distribution = "normal"
std_dev = [0.01, 0.01, 0.0]
"#
    )
}

fn load(dir: &Path, text: &str) -> study::Study {
    let p = dir.join("study.toml");
    std::fs::write(&p, text).expect("write");
    study::load(&p, false).expect("study")
}

fn overhead(c: &mut Criterion) {
    let tmp = tempfile::tempdir().expect("tempdir");
    let mut g = c.benchmark_group("study_overhead");
    g.sample_size(10);
    for (plant, name) in [
        (PlantKind::Ideal, "\"ideal\""),
        (PlantKind::Physics, "\"physics\""),
    ] {
        // 2 runs of the paper scenario as it is (600 s)
        let s = load(tmp.path(), &study_text("paper_circle.toml", name, 2, 600.0));
        g.bench_function(format!("{}/study_2_runs", plant.name()), |b| {
            b.iter_batched(
                || tempfile::tempdir().expect("tempdir"),
                |out| {
                    let opts = StudyOptions {
                        jobs: 1,
                        keep_trajectories: true,
                        ..Default::default()
                    };
                    study::run_study(&s, &out.path().join("s"), &opts).expect("study");
                    out
                },
                BatchSize::PerIteration,
            )
        });
        let texts: Vec<String> = (0..2)
            .map(|k| s.plan.scenario_text(&s.plan.spec(k)).expect("text"))
            .collect();
        g.bench_function(format!("{}/one_by_one_2_runs", plant.name()), |b| {
            b.iter_batched(
                || tempfile::tempdir().expect("tempdir"),
                |out| {
                    for (k, t) in texts.iter().enumerate() {
                        let d = out.path().join(format!("r{k}"));
                        std::fs::create_dir_all(&d).expect("dir");
                        let p = d.join("scenario.toml");
                        std::fs::write(&p, t).expect("write");
                        let m = flotilla::scenario::load(&p, Default::default()).expect("load");
                        flotilla::app::run_to_dir(
                            &m,
                            plant,
                            &d,
                            RecordFilter::default(),
                            &mut [],
                            RunOptions::default(),
                        )
                        .expect("run");
                    }
                    out
                },
                BatchSize::PerIteration,
            )
        });
    }
    g.finish();
}

fn parallel(c: &mut Criterion) {
    let tmp = tempfile::tempdir().expect("tempdir");
    let s = load(
        tmp.path(),
        &study_text("crossing_soft.toml", "\"ideal\", \"physics\"", 40, 8.0)
            .replace("[0.01, 0.01, 0.0]", "0.01"),
    );
    let mut g = c.benchmark_group("study_parallel");
    g.sample_size(10);
    for jobs in [1, 2] {
        g.bench_function(format!("40_runs_jobs_{jobs}"), |b| {
            b.iter_batched(
                || tempfile::tempdir().expect("tempdir"),
                |out| {
                    let opts = StudyOptions {
                        jobs,
                        ..Default::default()
                    };
                    study::run_study(&s, &out.path().join("s"), &opts).expect("study");
                    out
                },
                BatchSize::PerIteration,
            )
        });
    }
    g.finish();
}

criterion_group!(benches, overhead, parallel);
criterion_main!(benches);
