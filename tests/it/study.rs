//! Studies: a run of a study is `flotilla run` on its written scenario, to the byte; shards,
//! merges, job counts and a resume after a kill give the same `runs.csv` and `summary.csv`;
//! every refusal exits with 2 and writes nothing.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

pub(crate) const BIN: &str = env!("CARGO_BIN_EXE_flotilla");

pub(crate) fn flotilla(args: &[&str]) -> Output {
    Command::new(BIN)
        .args(args)
        .output()
        .expect("flotilla runs")
}

pub(crate) fn ok(args: &[&str]) -> Output {
    let o = flotilla(args);
    assert!(
        o.status.success(),
        "flotilla {args:?} failed:\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

/// Exit code 2, and the message on stderr.
pub(crate) fn refused(args: &[&str]) -> String {
    let o = flotilla(args);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(
        o.status.code(),
        Some(2),
        "flotilla {args:?} was not refused with 2:\n{err}"
    );
    err
}

pub(crate) fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

pub(crate) fn crossing() -> String {
    crate::scenario("crossing_soft.toml").display().to_string()
}

/// A small study: the crossing, `secs` long, soft and barrier, `samples` random starts each,
/// both plants, sensor-noise seeds drawn per run.
pub(crate) fn tiny(secs: f64, samples: usize) -> String {
    format!(
        r#"name = "tiny"
scenario = "{}"
plants = ["ideal", "physics"]
seed = 7

[set]
"simulation.duration_secs" = {secs:?}
"physics.sensor_noise" = {{ position_m = 0.001 }}

[[axes]]
path = "potential"
values = [
  {{ kind = "paper", attraction = 0.01, repulsion = 10.0 }},
  {{ kind = "barrier", gain = 1.0 }},
]
labels = ["soft", "barrier"]

[samples]
count = {samples}

[[samples.draws]]
path = "robots[*].pose"
apply = "offset"
distribution = "uniform"
low = -0.05
high = 0.05

[[samples.draws]]
path = "physics.sensor_noise.seed"
apply = "seed"
"#,
        crossing()
    )
}

pub(crate) fn write_study(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).expect("write study");
    p
}

pub(crate) fn read(p: &Path) -> Vec<u8> {
    std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// `metrics.json` without its wall-clock time (the one figure that is not deterministic).
fn metrics_without_wall_time(p: &Path) -> String {
    let text = String::from_utf8(read(p)).expect("utf-8");
    assert!(text.contains("\"wall_time_secs\""), "{}", p.display());
    text.lines()
        .filter(|l| !l.trim_start().starts_with("\"wall_time_secs\""))
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn run_k_of_a_study_is_flotilla_run_on_its_written_scenario() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let study = write_study(tmp.path(), "tiny.toml", &tiny(12.0, 2));
    let out = tmp.path().join("out");
    ok(&[
        "study",
        s(&study),
        "--out",
        s(&out),
        "--jobs",
        "2",
        "--keep-trajectories",
    ]);
    // run 3: barrier, sample 1 (perturbed starts, a drawn noise seed)
    let run = out.join("runs/0000003");
    let scen = run.join("scenario.toml");
    let text = String::from_utf8(read(&scen)).expect("utf-8");
    assert!(text.contains("kind = \"barrier\""), "{text}");
    assert!(
        !text.contains("pose = [-1.5, 0.0]"),
        "starts not perturbed:\n{text}"
    );
    for plant in ["ideal", "physics"] {
        let alone = tmp.path().join(format!("alone-{plant}"));
        ok(&[
            "run",
            s(&scen),
            "--plant",
            plant,
            "--out",
            s(&alone),
            "--quiet",
        ]);
        assert!(
            read(&run.join(plant).join("trajectory.csv")) == read(&alone.join("trajectory.csv")),
            "{plant}: trajectory.csv differs"
        );
        assert_eq!(
            metrics_without_wall_time(&run.join(plant).join("metrics.json")),
            metrics_without_wall_time(&alone.join("metrics.json")),
            "{plant}: metrics.json differs"
        );
    }
    // runs.csv: one row per run and plant, axis labels, the physics deviation, a real figure
    let runs = String::from_utf8(read(&out.join("runs.csv"))).expect("utf-8");
    let lines: Vec<&str> = runs.lines().collect();
    assert_eq!(lines.len(), 1 + 4 * 2, "{runs}");
    assert!(lines[0].starts_with("run,point,sample,potential,seed,plant,status,reason,"));
    assert!(lines[7].starts_with("3,1,1,barrier,"), "{}", lines[7]);
    let t = flotilla::internals::RunsTable::parse(runs.as_bytes()).expect("parse");
    let dev = flotilla::internals::STUDY_METRICS
        .iter()
        .position(|&m| m == "deviation_max_m")
        .expect("column");
    for r in &t.rows {
        assert_eq!(r.status, "ok");
        assert_eq!(r.metrics[dev].is_some(), r.plant == "physics");
        if let Some(d) = r.metrics[dev] {
            assert!(d > 0.0 && d < 0.1, "deviation {d}");
        }
    }
    // sample 1 has the same draws at both grid points (paired), other samples other draws
    let seeds: Vec<&str> = lines[1..]
        .iter()
        .map(|l| l.split(',').nth(4).expect("seed"))
        .collect();
    assert_eq!(seeds[2], seeds[6]);
    assert_ne!(seeds[0], seeds[2]);
    let summary = String::from_utf8(read(&out.join("summary.csv"))).expect("utf-8");
    assert!(summary.contains(",contact,2,"), "{summary}");
}

fn tables(dir: &Path) -> (Vec<u8>, Vec<u8>) {
    (read(&dir.join("runs.csv")), read(&dir.join("summary.csv")))
}

#[test]
fn jobs_shards_and_merges_give_the_same_bytes() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let study = write_study(tmp.path(), "tiny.toml", &tiny(6.0, 3));
    let one = tmp.path().join("one");
    ok(&["study", s(&study), "--out", s(&one), "--jobs", "1"]);
    let two = tmp.path().join("two");
    ok(&["study", s(&study), "--out", s(&two), "--jobs", "2"]);
    assert!(tables(&one) == tables(&two), "--jobs 1 and --jobs 2 differ");
    for n in 1..=3u32 {
        let parts: Vec<PathBuf> = (0..n)
            .map(|k| {
                let d = tmp.path().join(format!("part{k}of{n}"));
                ok(&[
                    "study",
                    s(&study),
                    "--out",
                    s(&d),
                    "--shard",
                    &format!("{k}/{n}"),
                ]);
                d
            })
            .collect();
        let merged = tmp.path().join(format!("merged{n}"));
        let mut args = vec!["study", "merge", s(&merged)];
        args.extend(parts.iter().map(|p| s(p)));
        ok(&args);
        assert!(tables(&one) == tables(&merged), "{n} shards merged differ");
        if n == 3 {
            // a part holds its own runs only
            let part1 = String::from_utf8(read(&parts[1].join("runs.csv"))).expect("utf-8");
            let runs: Vec<&str> = part1
                .lines()
                .skip(1)
                .map(|l| l.split(',').next().unwrap_or(""))
                .collect();
            assert_eq!(runs, ["1", "1", "4", "4"]);
            // refusals: a run missing, a run twice
            let missing = tmp.path().join("missing");
            let err = refused(&["study", "merge", s(&missing), s(&parts[0]), s(&parts[2])]);
            assert!(err.contains("runs 1, 4"), "{err}");
            assert!(!missing.exists());
            let dup = tmp.path().join("dup");
            let err = refused(&[
                "study",
                "merge",
                s(&dup),
                s(&parts[0]),
                s(&parts[1]),
                s(&parts[2]),
                s(&parts[1]),
            ]);
            assert!(
                err.contains("more than one part") && err.contains("runs 1, 4"),
                "{err}"
            );
            assert!(!dup.exists());
        }
    }
    // parts of another study
    let other = write_study(
        tmp.path(),
        "other.toml",
        &tiny(6.0, 3).replace("seed = 7", "seed = 8"),
    );
    let o1 = tmp.path().join("o1");
    ok(&["study", s(&other), "--out", s(&o1), "--shard", "1/2"]);
    let p0 = tmp.path().join("part0of2");
    let mixed = tmp.path().join("mixed");
    let err = refused(&["study", "merge", s(&mixed), s(&p0), s(&o1)]);
    assert!(err.contains("different studies"), "{err}");
    assert!(!mixed.exists());
}

#[test]
fn a_resume_after_a_kill_gives_the_same_bytes() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let study = write_study(tmp.path(), "tiny.toml", &tiny(20.0, 6));
    let whole = tmp.path().join("whole");
    ok(&["study", s(&study), "--out", s(&whole), "--jobs", "2"]);
    let cut = tmp.path().join("cut");
    let mut child = Command::new(BIN)
        .args(["study", s(&study), "--out", s(&cut), "--jobs", "1"])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("spawn");
    let complete = |d: &Path| {
        std::fs::read_dir(d.join("runs"))
            .map(|r| {
                r.flatten()
                    .filter(|e| e.path().join("rows.csv").is_file())
                    .count()
            })
            .unwrap_or(0)
    };
    let started = std::time::Instant::now();
    while complete(&cut) < 2 {
        assert!(started.elapsed().as_secs() < 120, "no run finished");
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    child.kill().expect("kill");
    let _ = child.wait();
    let done = complete(&cut);
    assert!(
        done < 12,
        "the study finished before the kill ({done} runs)"
    );
    assert!(!cut.join("runs.csv").exists());
    // without --resume the folder is refused, untouched
    let err = refused(&["study", s(&study), "--out", s(&cut)]);
    assert!(err.contains("--resume"), "{err}");
    let out = ok(&[
        "study",
        s(&study),
        "--out",
        s(&cut),
        "--resume",
        "--jobs",
        "2",
    ]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains(&format!("{} of them run now", 12 - done)),
        "{text}"
    );
    assert!(tables(&whole) == tables(&cut), "resumed study differs");
}

#[test]
fn the_mass_mismatch_axis_moves_the_true_mass_and_not_the_estimate() {
    let study = flotilla::study::load(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/studies/mass_mismatch.toml"),
        false,
    )
    .expect("loads");
    assert_eq!(study.plan.total(), 14);
    // run 0: ×0.5, adaptation on; run 13: ×2, off
    for (k, mass, enabled) in [(0, 5.0, true), (13, 20.0, false)] {
        let text = study.plan.scenario_text(&study.plan.spec(k)).expect("text");
        let m = flotilla::scenario::parse(&text, Path::new("run.toml"), Default::default())
            .expect("valid");
        assert_eq!(m.theta_hat0()[0][0], 10.0, "estimate's start");
        assert_eq!(m.file().robot.mass_kg, mass);
        assert_eq!(m.file().adaptation.enabled, enabled);
    }
}

#[test]
fn bad_studies_are_refused_with_exit_2_and_nothing_written() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let base = tiny(6.0, 1);
    let out = tmp.path().join("never");
    let cases: Vec<(&str, String, Vec<&str>)> = vec![
        (
            "unknown path",
            base.replace("path = \"potential\"", "path = \"potential.repulsoin\"")
                .replace("labels = [\"soft\", \"barrier\"]", "")
                .replace(
                    "values = [\n  { kind = \"paper\", attraction = 0.01, repulsion = 10.0 },\n  { kind = \"barrier\", gain = 1.0 },\n]",
                    "values = [1.0, 2.0]",
                ),
            vec!["potential.repulsoin", "`potential.repulsion`", "line 11, column 8"],
        ),
        (
            "unknown section",
            base.replace("path = \"robots[*].pose\"", "path = \"robts[*].pose\""),
            vec!["robts[*].pose", "`robots[*].pose`", "line 22, column 8"],
        ),
        (
            "wrong type",
            base.replace("{ kind = \"barrier\", gain = 1.0 },", "{ kind = \"barrier\", gain = \"high\" },"),
            vec!["axes[0] `potential`", "line 14, column 3", "invalid type"],
        ),
        (
            "index out of range",
            base.replace("path = \"robots[*].pose\"", "path = \"robots[6].pose\""),
            vec!["robots[6]", "6 entries"],
        ),
        (
            "every run invalid",
            base.replace("\"simulation.duration_secs\" = 6.0", "\"simulation.duration_secs\" = -6.0"),
            vec!["every run's scenario is refused", "simulation.duration_secs"],
        ),
        (
            // issue 34, item 2: the physics plant cannot take a step of 1e-12 s; a study on
            // the kinematic plant alone runs it (below)
            "a step the physics plant cannot take",
            base.replace("[set]\n", "[set]\n\"physics.dt_secs\" = 1e-12\n"),
            vec!["every run's scenario is refused", "physics.dt_secs", "gives 6.000e12 steps"],
        ),
        (
            "too many runs",
            base.replace("count = 1", "count = 600000"),
            vec!["1200000 runs", "allow_more_than_a_million_runs"],
        ),
        (
            "unknown study key",
            base.replace("seed = 7", "seed = 7\nsed = 8"),
            vec!["unknown field `sed`", "line 5"],
        ),
    ];
    for (what, text, words) in &cases {
        let f = write_study(tmp.path(), "bad.toml", text);
        let err = refused(&["study", s(&f), "--out", s(&out)]);
        for w in words {
            assert!(err.contains(w), "{what}: `{w}` not in: {err}");
        }
        assert!(!out.exists(), "{what}: wrote {}", out.display());
    }
    let kinematic = base
        .replace("[set]\n", "[set]\n\"physics.dt_secs\" = 1e-12\n")
        .replace(
            "plants = [\"ideal\", \"physics\"]",
            "plants = [\"kinematic\"]",
        );
    let f = write_study(tmp.path(), "kinematic.toml", &kinematic);
    let k_out = tmp.path().join("kinematic");
    ok(&["study", s(&f), "--out", s(&k_out)]);
    let runs = std::fs::read_to_string(k_out.join("runs.csv")).expect("runs.csv");
    assert_eq!(
        runs.lines().skip(1).filter(|l| l.contains(",ok,")).count(),
        2,
        "{runs}"
    );
    let good = write_study(tmp.path(), "good.toml", &base);
    for shard in ["3/2", "0/0", "1", "a/2", "-1/2"] {
        let err = refused(&[
            "study",
            s(&good),
            "--out",
            s(&out),
            &format!("--shard={shard}"),
        ]);
        assert!(err.contains("shard"), "{shard}: {err}");
        assert!(!out.exists(), "{shard}: wrote");
    }
    // a million runs and more are fine when asked for (nothing is run here)
    let big = base.replace("count = 1", "count = 600000");
    let f = write_study(tmp.path(), "big.toml", &big);
    assert!(flotilla::study::load(&f, false).is_err());
    assert_eq!(
        flotilla::study::load(&f, true)
            .expect("allowed")
            .plan
            .total(),
        1_200_000
    );
    let f = write_study(
        tmp.path(),
        "big2.toml",
        &big.replace(
            "seed = 7",
            "seed = 7\nallow_more_than_a_million_runs = true",
        ),
    );
    assert!(flotilla::study::load(&f, false).is_ok());
}

#[test]
fn a_value_invalid_for_some_runs_marks_those_runs() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let text = tiny(4.0, 1).replace(
        "[samples]",
        "[[axes]]\npath = \"controller.k_d\"\nvalues = [100.0, -1.0]\n\n[samples]",
    );
    let f = write_study(tmp.path(), "mixed.toml", &text);
    let out = tmp.path().join("out");
    ok(&["study", s(&f), "--out", s(&out), "--jobs", "2"]);
    let runs = String::from_utf8(read(&out.join("runs.csv"))).expect("utf-8");
    let rows: Vec<&str> = runs.lines().skip(1).collect();
    assert_eq!(rows.len(), 8);
    for r in &rows {
        let invalid = r.contains(",-1,");
        assert_eq!(r.contains(",invalid,"), invalid, "{r}");
        if invalid {
            assert!(r.contains("controller.k_d"), "{r}");
        }
    }
}

/// A study of one robot: the figures over pairs of robots (centre distance, clearance) are
/// empty cells in its tables, as they are absent from `metrics.json`, not `inf`.
#[test]
fn a_one_robot_study_leaves_the_pair_figures_empty() {
    let tmp = tempfile::tempdir().expect("tempdir");
    // unicycle_pose with its first robot and leader only
    let text = std::fs::read_to_string(crate::scenario("unicycle_pose.toml")).expect("asset");
    let text = text.replace(
        "[[robots]]\npose = [1.8, 0.4, 0.9]\n[[robots]]\npose = [1.4, 0.3, 0.0]\n",
        "",
    );
    let text = &text[..text.find("[[leaders]]\nrobot = 1").expect("second leader")];
    let scenario = write_study(tmp.path(), "one.toml", text);
    let study = format!(
        "name = \"one\"\nscenario = \"{}\"\nplants = [\"ideal\", \"physics\"]\n\n[set]\n\"simulation.duration_secs\" = 2.0\n\n[[axes]]\npath = \"controller.k_f\"\nvalues = [0.5, 1.0]\n",
        s(&scenario)
    );
    let f = write_study(tmp.path(), "study.toml", &study);
    let out = tmp.path().join("out");
    ok(&["study", s(&f), "--out", s(&out)]);
    let runs = String::from_utf8(read(&out.join("runs.csv"))).expect("utf-8");
    let summary = String::from_utf8(read(&out.join("summary.csv"))).expect("utf-8");
    let infinite = |csv: &str| {
        csv.split([',', '\n'])
            .any(|cell| cell.trim_start_matches('-') == "inf")
    };
    assert!(!infinite(&runs) && !infinite(&summary), "{runs}\n{summary}");
    let header: Vec<&str> = runs.lines().next().expect("header").split(',').collect();
    let rows: Vec<Vec<&str>> = runs
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    assert_eq!(rows.len(), 4);
    for name in [
        "min_center_distance_m",
        "min_clearance_m",
        "min_clearance_every_step_m",
    ] {
        let c = header.iter().position(|h| *h == name).expect(name);
        assert!(rows.iter().all(|r| r[c].is_empty()), "{name}: {runs}");
    }
    // the rest is there: the leader's tracking error
    let c = header
        .iter()
        .position(|h| *h == "tracking_error_final_m")
        .expect("tracking column");
    assert!(
        rows.iter()
            .all(|r| r[c].parse::<f64>().is_ok_and(f64::is_finite))
    );
}

/// `StudyOptions::stop` raised while a study runs: it returns `Interrupted` soon after, the run
/// under way is discarded (no `.partial` folder left), no tables are written, and a resume
/// afterwards finishes the study with the tables of an uninterrupted one.
#[test]
fn a_stopped_study_keeps_its_finished_runs_and_resumes() {
    use flotilla::study::{self, StudyError, StudyOptions};
    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, Ordering};
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("tiny.toml");
    // runs long enough (60 s on both plants, about half a second each here) that the study
    // cannot end between the first run's end and the flag
    std::fs::write(&path, tiny(60.0, 2)).expect("write");
    let st = study::load(&path, false).expect("study");
    let out = dir.path().join("stopped");
    let flag = Arc::new(AtomicBool::new(false));
    let opts = StudyOptions {
        jobs: 1,
        stop: Some(Arc::clone(&flag)),
        ..Default::default()
    };
    // raised once the first run is done, so that one run is kept and the next is under way
    let done = |out: &Path| {
        std::fs::read_dir(out.join("runs")).map_or(0, |rd| {
            rd.flatten()
                .filter(|e| !e.file_name().to_string_lossy().ends_with(".partial"))
                .count()
        })
    };
    let (r, raised_after) = std::thread::scope(|s| {
        let h = s.spawn(|| study::run_study(&st, &out, &opts));
        while done(&out) == 0 && !h.is_finished() {
            std::thread::sleep(std::time::Duration::from_millis(2));
        }
        flag.store(true, Ordering::Relaxed);
        let raised = std::time::Instant::now();
        let r = h.join().expect("no panic");
        (r, raised.elapsed())
    });
    assert!(matches!(r, Err(StudyError::Interrupted)), "{r:?}");
    // the run under way stops after its current step
    assert!(raised_after.as_secs_f64() < 1.0, "{raised_after:?}");
    let kept = done(&out);
    assert!((1..4).contains(&kept), "{kept} of 4 runs kept");
    assert!(!out.join("runs.csv").exists());
    let runs: Vec<_> = std::fs::read_dir(out.join("runs"))
        .expect("runs")
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    assert!(runs.iter().all(|r| !r.ends_with(".partial")), "{runs:?}");
    // resumed, it is the study run in one go
    let resume = StudyOptions {
        jobs: 1,
        resume: true,
        ..Default::default()
    };
    study::run_study(&st, &out, &resume).expect("resumed");
    let whole = dir.path().join("whole");
    study::run_study(
        &st,
        &whole,
        &StudyOptions {
            jobs: 1,
            ..Default::default()
        },
    )
    .expect("whole");
    assert_eq!(tables(&out), tables(&whole));
}
