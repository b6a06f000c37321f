//! What a study promises beyond its answer (issues 18 and 19): every grid point keeps its row,
//! names that clash with fixed columns, counts, reads and `--jobs` are refused before anything
//! runs, ranges are round, intervals are in the tables, one writer per folder, and a merge that
//! checks every input before it writes.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

use super::study::{BIN, crossing, flotilla, ok, read, refused, s, tiny, write_study};

fn text(p: &Path) -> String {
    String::from_utf8(read(p)).expect("utf-8")
}

/// `summary.csv` as rows of named cells.
fn csv_rows(p: &Path) -> Vec<std::collections::BTreeMap<String, String>> {
    let mut r = csv::Reader::from_path(p).expect("csv");
    let h: Vec<String> = r
        .headers()
        .expect("header")
        .iter()
        .map(str::to_string)
        .collect();
    r.records()
        .map(|rec| {
            let rec = rec.expect("record");
            h.iter()
                .cloned()
                .zip(rec.iter().map(str::to_string))
                .collect()
        })
        .collect()
}

/// A study of the crossing, `secs` long, both plants, with `extra` appended (axes, samples).
fn study_with(secs: f64, extra: &str) -> String {
    format!(
        "name = \"g\"\nscenario = \"{}\"\nplants = [\"ideal\", \"physics\"]\nseed = 3\n\n[set]\n\"simulation.duration_secs\" = {secs:?}\n\n{extra}",
        crossing()
    )
}

// ---- issue 18 item 5: every grid point keeps its rows ----

#[test]
fn a_point_whose_runs_all_failed_keeps_its_summary_rows() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let f = write_study(
        tmp.path(),
        "g.toml",
        &study_with(
            1.0,
            "[[axes]]\npath = \"controller.k_d\"\nvalues = [100.0, -1.0]\n\n[samples]\ncount = 2\n\n[[samples.draws]]\npath = \"robots[*].pose\"\napply = \"offset\"\ndistribution = \"uniform\"\nlow = -0.01\nhigh = 0.01\n",
        ),
    );
    let out = tmp.path().join("out");
    ok(&["study", s(&f), "--out", s(&out), "--jobs", "2"]);
    let rows = csv_rows(&out.join("summary.csv"));
    for plant in ["ideal", "physics"] {
        let bad: Vec<_> = rows
            .iter()
            .filter(|r| r["point"] == "1" && r["plant"] == plant)
            .collect();
        assert!(!bad.is_empty(), "no row for the failed point on {plant}");
        // the same metrics as the point that ran
        let good = rows
            .iter()
            .filter(|r| r["point"] == "0" && r["plant"] == plant)
            .count();
        assert_eq!(bad.len(), good, "{plant}");
        for r in bad {
            assert_eq!(
                (
                    &r["runs"][..],
                    &r["ok"][..],
                    &r["invalid"][..],
                    &r["count"][..]
                ),
                ("2", "0", "2", "0")
            );
            for c in ["mean", "sd", "median", "min", "max", "mean_ci95_low"] {
                assert_eq!(r[c], "", "{c} of a point with no ok run");
            }
            // Wilson 95% for 2 of 2, by hand with z = 1.96: centre (1 + z²/4)/(1 + z²/2) =
            // 1.9604/2.9208 = 0.671187, half = z/(1 + z²/2)·√(z²/16) = 0.328813 → 0.342374
            let lo: f64 = r["invalid_ci95_low"].parse().expect("number");
            assert!((lo - 0.342_374).abs() < 1e-4, "{lo}");
            assert_eq!(r["invalid_ci95_high"], "1");
        }
    }
    // and the figures mark it (the figures draw without the point's runs)
    let out2 = tmp.path().join("out2");
    ok(&["study", s(&f), "--out", s(&out2), "--plots"]);
    assert!(out2.join("plots/contact_rate.png").is_file());
}

// ---- issue 18 item 6, issue 19 items 9, 3, 7, 13: refusals at load ----

#[test]
fn axis_names_that_are_fixed_columns_are_refused_at_load() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = tmp.path().join("never");
    for name in [
        "seed",
        "plant",
        "status",
        "min_clearance_m",
        "mean",
        "point",
    ] {
        let f = write_study(
            tmp.path(),
            "n.toml",
            &study_with(
                1.0,
                &format!(
                    "[[axes]]\npath = \"controller.k_d\"\nname = \"{name}\"\nvalues = [1.0, 2.0]\n"
                ),
            ),
        );
        let started = Instant::now();
        let err = refused(&["study", s(&f), "--out", s(&out)]);
        assert!(
            err.contains("n.toml")
                && err.contains("axes[0].name")
                && err.contains("line 11, column 8")
                && err.contains(&format!("`{name}` is a fixed column")),
            "{name}: {err}"
        );
        assert!(started.elapsed().as_secs() < 10, "{name}: refused late");
        assert!(!out.exists(), "{name}: wrote");
    }
    // the default name is the path: a path that is a column name is refused too
    let f = write_study(
        tmp.path(),
        "p.toml",
        &study_with(1.0, "[[axes]]\npath = \"seed\"\nvalues = [1, 2]\n"),
    );
    let err = refused(&["study", s(&f), "--out", s(&out)]);
    assert!(err.contains("fixed column"), "{err}");
}

#[test]
fn unknown_plot_metrics_and_bad_draws_are_refused_at_load() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = tmp.path().join("never");
    let base = tiny(1.0, 1);
    let cases: Vec<(&str, String, Vec<&str>)> = vec![
        (
            "unknown plot metric",
            format!("{base}\n[plot]\nmetrics = [\"min_clearance_m\", \"clearance\"]\n"),
            vec![
                "plot.metrics[1]",
                "`clearance` is not a metric",
                "line 33, column 31",
            ],
        ),
        (
            "low above high",
            base.replace("low = -0.05\nhigh = 0.05", "low = 0.05\nhigh = -0.05"),
            vec!["samples.draws[0].low", "above high", "line 22"],
        ),
        (
            "element low above high",
            base.replace(
                "low = -0.05\nhigh = 0.05",
                "low = [-0.05, 0.1, 0.0]\nhigh = [0.05, 0.05, 0.0]",
            ),
            vec!["samples.draws[0].low", "element 1"],
        ),
        (
            "negative std_dev",
            base.replace(
                "distribution = \"uniform\"\nlow = -0.05\nhigh = 0.05",
                "distribution = \"normal\"\nstd_dev = -0.01",
            ),
            vec!["samples.draws[0].std_dev", "negative"],
        ),
        (
            "lengths differ",
            base.replace(
                "low = -0.05\nhigh = 0.05",
                "low = [-0.05, -0.05]\nhigh = [0.05, 0.05, 0.0]",
            ),
            vec!["samples.draws[0].high", "3 values"],
        ),
    ];
    for (what, t, words) in &cases {
        let f = write_study(tmp.path(), "bad.toml", t);
        let err = refused(&["study", s(&f), "--out", s(&out)]);
        for w in words {
            assert!(err.contains(w), "{what}: `{w}` not in: {err}");
        }
        assert!(!out.exists(), "{what}: wrote");
    }
    // equal ends draw a constant: accepted
    let f = write_study(
        tmp.path(),
        "eq.toml",
        &base.replace("low = -0.05\nhigh = 0.05", "low = 0.0\nhigh = 0.0"),
    );
    assert!(flotilla::study::load(&f, false).is_ok());
}

#[test]
fn huge_counts_are_refused_at_once() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = tmp.path().join("never");
    let range = |count: &str| {
        study_with(
            1.0,
            &format!(
                "[[axes]]\npath = \"controller.k_d\"\nrange = {{ from = 1.0, to = 2.0, count = {count} }}\n"
            ),
        )
    };
    // 2,000,000 values in 8,000,000 bytes (within the 8 MiB file limit)
    let values = vec!["1.0"; 2_000_000].join(",");
    let cases = [
        (
            "u64::MAX",
            range("18446744073709551615"),
            "values; an axis has at most",
        ),
        (
            "10^12",
            range("1000000000000"),
            "values; an axis has at most",
        ),
        ("2,000,000", range("2000000"), "values; an axis has at most"),
        (
            "2,000,000 values",
            study_with(
                1.0,
                &format!("[[axes]]\npath = \"controller.k_d\"\nvalues = [{values}]\n"),
            ),
            "values; an axis has at most",
        ),
        (
            "1000 × 1000 × 2",
            study_with(
                1.0,
                "[[axes]]\npath = \"controller.k_d\"\nrange = { from = 1.0, to = 2.0, count = 1000 }\n[[axes]]\npath = \"controller.k_f\"\nrange = { from = 1.0, to = 2.0, count = 1000 }\n[samples]\ncount = 2\n",
            ),
            "2000000 runs, more than 1000000",
        ),
        (
            "samples 10^13",
            study_with(1.0, "[samples]\ncount = 10000000000000\n"),
            "more than the 10000000 any study may have",
        ),
    ];
    for (what, t, word) in &cases {
        let f = write_study(tmp.path(), "big.toml", t);
        let started = Instant::now();
        // --allow-large lifts the million, not the hard limit nor an axis's
        let large = !word.contains("more than 1000000");
        let mut args = vec!["study", s(&f), "--out", s(&out)];
        if large {
            args.push("--allow-large");
        }
        let o = flotilla(&args);
        let secs = started.elapsed().as_secs_f64();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{what}: {err}");
        assert!(err.contains(word), "{what}: {err}");
        // measured: 2,000,000 values were refused after 204 s before the check came first
        assert!(secs < 20.0, "{what}: refused after {secs:.1} s");
        assert!(!out.exists(), "{what}: wrote");
    }
}

#[test]
fn jobs_are_capped_per_core() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let f = write_study(tmp.path(), "t.toml", &tiny(1.0, 1));
    let out = tmp.path().join("never");
    let started = Instant::now();
    let err = refused(&["study", s(&f), "--out", s(&out), "--jobs", "65535"]);
    assert!(
        err.contains("--jobs 65535") && err.contains("per core"),
        "{err}"
    );
    assert!(started.elapsed().as_secs() < 10);
    assert!(!out.exists());
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let most = (4 * cores).to_string();
    ok(&["study", s(&f), "--out", s(&out), "--jobs", &most]);
}

#[test]
fn reads_are_bounded() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = tmp.path().join("never");
    // a study file without an end
    let err = refused(&["study", "/dev/zero", "--out", s(&out)]);
    assert!(
        err.contains("/dev/zero") && err.contains("larger than the limit"),
        "{err}"
    );
    // a base scenario without an end, and one of 9 MiB
    let t = tiny(1.0, 1).replace(&crossing(), "/dev/zero");
    let f = write_study(tmp.path(), "z.toml", &t);
    // (the base scenario is read as `flotilla run` reads a scenario, with its words)
    let err = refused(&["study", s(&f), "--out", s(&out)]);
    assert!(
        err.contains("scenario") && err.contains("more than 8388608 bytes"),
        "{err}"
    );
    let big = tmp.path().join("big.toml");
    let mut scen = text(Path::new(&crossing()));
    scen.push_str(&format!("\n# {}\n", "x".repeat(9 << 20)));
    std::fs::write(&big, scen).expect("write");
    let f = write_study(
        tmp.path(),
        "b.toml",
        &tiny(1.0, 1).replace(&crossing(), s(&big)),
    );
    let err = refused(&["study", s(&f), "--out", s(&out)]);
    assert!(err.contains("more than 8388608 bytes"), "{err}");
    assert!(!out.exists());
}

#[test]
fn a_study_whose_every_run_is_invalid_exits_1() {
    let tmp = tempfile::tempdir().expect("tempdir");
    // each value invalid for its own reason (the value is in the reason): not one refusal
    let f = write_study(
        tmp.path(),
        "inv.toml",
        &study_with(
            1.0,
            "[[axes]]\npath = \"controller.k_d\"\nvalues = [-1.0, -2.0]\n",
        ),
    );
    let out = tmp.path().join("out");
    let o = flotilla(&["study", s(&f), "--out", s(&out)]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("every one of the 2 runs is invalid"), "{err}");
    // the tables are there, with the reasons
    let runs = text(&out.join("runs.csv"));
    assert_eq!(runs.lines().count(), 1 + 2 * 2, "{runs}");
    assert!(
        runs.lines().skip(1).all(|l| l.contains(",invalid,")),
        "{runs}"
    );
}

// ---- issue 18 item 7: round ranges, readable numbers ----

#[test]
fn range_values_are_round_decades_and_zero_exact() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let f = write_study(
        tmp.path(),
        "r.toml",
        &study_with(
            1.0,
            "[[axes]]\npath = \"simulation.rtol\"\nrange = { from = 1e-10, to = 1e-6, count = 3, scale = \"log\" }\n\n[[axes]]\npath = \"robots[*].pose\"\nname = \"shift\"\napply = \"offset\"\nrange = { from = -0.3, to = 0.1, count = 5 }\n",
        )
        .replace(
            "[set]\n",
            "[set]\n\"simulation.integrator\" = \"dopri5\"\n",
        ),
    );
    let study = flotilla::study::load(&f, false).expect("loads");
    let v = |i: usize| -> Vec<f64> {
        flotilla::internals::axis_values(&study.plan, i)
            .iter()
            .map(|x| x.as_float().expect("float"))
            .collect()
    };
    assert_eq!(v(0), [1e-10, 1e-8, 1e-6]);
    assert_eq!(v(1), [-0.3, -0.2, -0.1, 0.0, 0.1]);
    let out = tmp.path().join("out");
    ok(&["study", s(&f), "--out", s(&out), "--jobs", "2"]);
    // run 8: rtol 1e-8 and shift 0: the written scenario holds 1e-8 and the base poses exactly
    let run: toml::Table =
        toml::from_str(&text(&out.join("runs/0000008/scenario.toml"))).expect("toml");
    assert_eq!(run["simulation"]["rtol"].as_float(), Some(1e-8));
    let base: toml::Table = toml::from_str(&text(Path::new(&crossing()))).expect("toml");
    assert_eq!(run["robots"][0]["pose"], base["robots"][0]["pose"]);
    let runs = text(&out.join("runs.csv"));
    let row = runs
        .lines()
        .find(|l| l.starts_with("8,8,0,"))
        .expect("run 8");
    assert!(row.starts_with("8,8,0,1e-8,0,"), "{row}");
    assert!(!runs.contains("0000000"), "unreadable numbers:\n{runs}");
}

// ---- issue 18 item 11: intervals and paired comparisons in the tables ----

#[test]
fn intervals_and_paired_differences_are_in_the_tables() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let f = write_study(tmp.path(), "t.toml", &tiny(2.0, 6));
    let out = tmp.path().join("out");
    ok(&["study", s(&f), "--out", s(&out), "--jobs", "2"]);
    let runs = csv_rows(&out.join("runs.csv"));
    let summary = csv_rows(&out.join("summary.csv"));
    let metric = "min_center_distance_m";
    let values = |point: &str, plant: &str| -> Vec<f64> {
        runs.iter()
            .filter(|r| r["point"] == point && r["plant"] == plant)
            .map(|r| r[metric].parse().expect("number"))
            .collect()
    };
    for (point, plant) in [("0", "ideal"), ("1", "physics")] {
        let x = values(point, plant);
        assert_eq!(x.len(), 6);
        let n = x.len() as f64;
        let mean = x.iter().sum::<f64>() / n;
        let sd = (x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        // Student's t, 5 degrees of freedom, 0.975: 2.570582 (any table)
        let half = 2.570_582 * sd / n.sqrt();
        let row = summary
            .iter()
            .find(|r| r["point"] == point && r["plant"] == plant && r["metric"] == metric)
            .expect("row");
        let get = |c: &str| -> f64 { row[c].parse().unwrap_or_else(|_| panic!("{c}: {row:?}")) };
        assert!((get("mean_ci95_low") - (mean - half)).abs() <= 1e-6 * (1.0 + half));
        assert!((get("mean_ci95_high") - (mean + half)).abs() <= 1e-6 * (1.0 + half));
        // median of 6: ranks 1 and 6 (P(B(6, ½) = 0) = 1/64 ≤ 0.025 < 7/64)
        let lo = x.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = x.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        assert_eq!((get("median_ci95_low"), get("median_ci95_high")), (lo, hi));
        assert_eq!(row["stopped_ci95_low"], "0");
    }
    // paired.csv: physics − ideal on the same runs, and barrier − soft on the same starts
    let paired = csv_rows(&out.join("paired.csv"));
    let (ideal, physics) = (values("1", "ideal"), values("1", "physics"));
    let d: Vec<f64> = physics.iter().zip(&ideal).map(|(p, i)| p - i).collect();
    let mean = d.iter().sum::<f64>() / 6.0;
    let row = paired
        .iter()
        .find(|r| r["comparison"] == "plants" && r["point_a"] == "1" && r["metric"] == metric)
        .expect("plants row");
    assert_eq!(row["pairs"], "6");
    let got: f64 = row["mean_diff"].parse().expect("number");
    assert!(
        (got - mean).abs() <= 1e-12 + 1e-9 * mean.abs(),
        "{got} vs {mean}"
    );
    let (soft, barrier) = (values("0", "ideal"), values("1", "ideal"));
    let d: Vec<f64> = barrier.iter().zip(&soft).map(|(b, a)| b - a).collect();
    let mean = d.iter().sum::<f64>() / 6.0;
    let row = paired
        .iter()
        .find(|r| {
            r["comparison"] == "axis"
                && r["axis"] == "potential"
                && r["label_a"] == "soft"
                && r["label_b"] == "barrier"
                && r["plant_a"] == "ideal"
                && r["metric"] == metric
        })
        .expect("axis row");
    let got: f64 = row["mean_diff"].parse().expect("number");
    assert!(
        (got - mean).abs() <= 1e-12 + 1e-9 * mean.abs(),
        "{got} vs {mean}"
    );
    let lo: f64 = row["ci95_low"].parse().expect("number");
    let hi: f64 = row["ci95_high"].parse().expect("number");
    assert!(lo <= mean && mean <= hi);
}

// ---- issue 18 item 10: the version in study.json ----

fn set_version(dir: &Path, v: &str) {
    let p = dir.join("study.json");
    let mut j: serde_json::Value = serde_json::from_slice(&read(&p)).expect("json");
    j["flotilla_version"] = serde_json::Value::String(v.into());
    std::fs::write(&p, serde_json::to_vec_pretty(&j).expect("json")).expect("write");
}

#[test]
fn resume_and_merge_refuse_another_version() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let f = write_study(tmp.path(), "t.toml", &tiny(1.0, 2));
    let part0 = tmp.path().join("p0");
    let part1 = tmp.path().join("p1");
    ok(&["study", s(&f), "--out", s(&part0), "--shard", "0/2"]);
    ok(&["study", s(&f), "--out", s(&part1), "--shard", "1/2"]);
    let j: serde_json::Value =
        serde_json::from_slice(&read(&part0.join("study.json"))).expect("json");
    assert_eq!(j["flotilla_version"], env!("CARGO_PKG_VERSION"));
    set_version(&part1, "0.0.1-other");
    let err = refused(&[
        "study",
        s(&f),
        "--out",
        s(&part1),
        "--shard",
        "1/2",
        "--resume",
    ]);
    assert!(
        err.contains("flotilla 0.0.1-other") && err.contains(env!("CARGO_PKG_VERSION")),
        "{err}"
    );
    let m = tmp.path().join("m");
    let err = refused(&["study", "merge", s(&m), s(&part0), s(&part1)]);
    assert!(err.contains("0.0.1-other"), "{err}");
    assert!(!m.exists());
}

// ---- issue 19 item 2: one writer per folder ----

#[test]
fn two_studies_into_one_new_folder_at_once_one_is_refused() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let a = write_study(tmp.path(), "a.toml", &tiny(2.0, 4));
    let b = write_study(
        tmp.path(),
        "b.toml",
        &tiny(2.0, 4).replace("seed = 7", "seed = 8"),
    );
    for round in 0..3 {
        let out = tmp.path().join(format!("shared{round}"));
        let spawn = |f: &Path| {
            Command::new(BIN)
                .args(["study", s(f), "--out", s(&out), "--jobs", "1"])
                .stdout(Stdio::null())
                .stderr(Stdio::piped())
                .spawn()
                .expect("spawn")
        };
        let (pa, pb) = (spawn(&a), spawn(&b));
        let (oa, ob) = (
            pa.wait_with_output().expect("wait"),
            pb.wait_with_output().expect("wait"),
        );
        let codes = (oa.status.code(), ob.status.code());
        let (winner, loser) = match codes {
            (Some(0), Some(2)) => (&a, &ob),
            (Some(2), Some(0)) => (&b, &oa),
            _ => panic!(
                "round {round}: exit codes {codes:?}, want one 0 and one 2:\n{}\n{}",
                String::from_utf8_lossy(&oa.stderr),
                String::from_utf8_lossy(&ob.stderr)
            ),
        };
        let err = String::from_utf8_lossy(&loser.stderr);
        assert!(
            err.contains("another flotilla process") || err.contains("already holds a study"),
            "{err}"
        );
        // the folder holds the winner's study alone: its manifest and its rows
        let alone = tmp.path().join(format!("alone{round}"));
        ok(&["study", s(winner), "--out", s(&alone)]);
        assert!(
            read(&out.join("runs.csv")) == read(&alone.join("runs.csv")),
            "round {round}"
        );
        let j = |d: &Path| -> serde_json::Value {
            serde_json::from_slice(&read(&d.join("study.json"))).expect("json")
        };
        assert_eq!(j(&out)["study_sha256"], j(&alone)["study_sha256"]);
        ok(&["study", s(winner), "--out", s(&out), "--resume"]);
    }
}

#[test]
fn a_held_lock_refuses_a_second_writer_and_a_dead_holder_does_not() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let f = write_study(tmp.path(), "t.toml", &tiny(1.0, 1));
    let out = tmp.path().join("out");
    std::fs::create_dir(&out).expect("mkdir");
    {
        let _held = flotilla::internals::StudyLock::acquire(&out, "test").expect("lock");
        let err = refused(&["study", s(&f), "--out", s(&out)]);
        assert!(
            err.contains("another flotilla process")
                && err.contains(&format!("pid {}", std::process::id())),
            "{err}"
        );
        assert!(!out.join("study.json").exists());
        let m = refused(&["study", "merge", s(&out), s(&out)]);
        assert!(!m.is_empty());
    }
    // the holder is gone (its lock released with it): the folder is usable, the lock file stays
    ok(&["study", s(&f), "--out", s(&out)]);
    assert!(out.join("study.lock").is_file());
}

// ---- issue 19 item 6: merges check every input before writing ----

fn parts(tmp: &Path, f: &Path) -> (PathBuf, PathBuf) {
    let (p0, p1) = (tmp.join("p0"), tmp.join("p1"));
    ok(&["study", s(f), "--out", s(&p0), "--shard", "0/2"]);
    ok(&["study", s(f), "--out", s(&p1), "--shard", "1/2"]);
    (p0, p1)
}

fn edit_json(p: &Path, key: &str, v: serde_json::Value) {
    let mut j: serde_json::Value = serde_json::from_slice(&read(p)).expect("json");
    j[key] = v;
    std::fs::write(p, serde_json::to_vec_pretty(&j).expect("json")).expect("write");
}

#[test]
fn merges_refuse_bad_parts_and_write_nothing() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let f = write_study(tmp.path(), "t.toml", &tiny(1.0, 2));
    let (p0, p1) = parts(tmp.path(), &f);
    let good = tmp.path().join("good");
    ok(&["study", "merge", s(&good), s(&p0), s(&p1)]);
    let fresh = |name: &str| {
        let d = tmp.path().join(format!("copy-{name}"));
        for (from, to) in [(&p0, d.join("p0")), (&p1, d.join("p1"))] {
            copy_dir(from, &to);
        }
        (d.join("p0"), d.join("p1"), d.join("out"))
    };
    // total_runs = 10^15 in one part: refused at once (it used to abort on the allocation)
    let (a, b, out) = fresh("huge");
    edit_json(
        &b.join("study.json"),
        "total_runs",
        serde_json::json!(1_000_000_000_000_000u64),
    );
    let started = Instant::now();
    let err = refused(&["study", "merge", s(&out), s(&a), s(&b)]);
    assert!(err.contains("study.json differ"), "{err}");
    assert!(started.elapsed().as_secs() < 10);
    assert!(!out.exists());
    edit_json(
        &a.join("study.json"),
        "total_runs",
        serde_json::json!(1_000_000_000_000_000u64),
    );
    let err = refused(&["study", "merge", s(&out), s(&a), s(&b)]);
    assert!(err.contains("more than any study may have"), "{err}");
    assert!(!out.exists());
    // a corrupt rows.csv: refused (exit 2), OUT not made; mended, the merge goes through
    let (a, b, out) = fresh("corrupt");
    let rows = b.join("runs/0000001/rows.csv");
    let kept = read(&rows);
    std::fs::write(&rows, b"1,0,1,soft,12,ideal,ok,,not a number\n").expect("write");
    let err = refused(&["study", "merge", s(&out), s(&a), s(&b)]);
    assert!(err.contains("0000001") && err.contains("rows.csv"), "{err}");
    assert!(!out.exists());
    std::fs::write(&rows, &kept).expect("write");
    ok(&["study", "merge", s(&out), s(&a), s(&b)]);
    assert!(read(&out.join("runs.csv")) == read(&good.join("runs.csv")));
    // issue 34, item 5: rows edited by hand (a point that is not the run's, a NaN figure in an
    // ok row, CR LF line endings) were merged, the summary regrouped or made NaN
    let edit_row = |dir: &Path, f: &dyn Fn(&mut Vec<String>)| {
        let rows = dir.join("runs/0000001/rows.csv");
        let text = String::from_utf8(read(&rows)).expect("utf-8");
        let mut out = String::new();
        for line in text.lines() {
            let mut fields: Vec<String> = line.split(',').map(str::to_string).collect();
            f(&mut fields);
            out.push_str(&fields.join(","));
            out.push('\n');
        }
        std::fs::write(&rows, out).expect("write");
    };
    let (a, b, out) = fresh("point");
    edit_row(&b, &|f| f[1] = "4".into());
    let err = refused(&["study", "merge", s(&out), s(&a), s(&b)]);
    assert!(
        err.contains("0000001")
            && err.contains("run 1 is grid point 0 and sample 1")
            && err.contains("says point 4"),
        "{err}"
    );
    assert!(!out.exists());
    // an axis value or a seed that is not the run's (study.json records the labels and the
    // study's seed)
    let (a, b, out) = fresh("axis");
    edit_row(&b, &|f| {
        assert_eq!(f[3], "soft");
        f[3] = "barrier".into();
    });
    let err = refused(&["study", "merge", s(&out), s(&a), s(&b)]);
    assert!(
        err.contains("0000001")
            && err.contains(r#"run 1 has axis values ["soft"] in this study"#)
            && err.contains(r#"says ["barrier"]"#),
        "{err}"
    );
    assert!(!out.exists());
    let (a, b, out) = fresh("seed");
    let rows = String::from_utf8(read(&p1.join("runs/0000001/rows.csv"))).expect("utf-8");
    let was = rows.split(',').nth(4).expect("a seed column").to_string();
    edit_row(&b, &|f| f[4] = "12".into());
    let err = refused(&["study", "merge", s(&out), s(&a), s(&b)]);
    assert!(
        err.contains("0000001")
            && err.contains(&format!("run 1 has seed {was} in this study"))
            && err.contains("says `12`"),
        "{err}"
    );
    assert!(!out.exists());
    let (a, b, out) = fresh("nan");
    edit_row(&b, &|f| {
        let ok = f.iter().position(|x| x == "ok").expect("an ok row");
        f[ok + 2] = "NaN".into();
    });
    let err = refused(&["study", "merge", s(&out), s(&a), s(&b)]);
    assert!(
        err.contains("0000001") && err.contains("= NaN; the figures of a completed run are finite"),
        "{err}"
    );
    assert!(!out.exists());
    let (a, b, out) = fresh("crlf");
    let rows = b.join("runs/0000001/rows.csv");
    let crlf = String::from_utf8(read(&rows))
        .expect("utf-8")
        .replace('\n', "\r\n");
    std::fs::write(&rows, crlf).expect("write");
    let err = refused(&["study", "merge", s(&out), s(&a), s(&b)]);
    assert!(err.contains("0000001") && err.contains("CR LF"), "{err}");
    assert!(!out.exists());
    // an empty rows.csv: the run is missing its rows
    let (a, b, out) = fresh("empty");
    std::fs::write(b.join("runs/0000003/rows.csv"), b"").expect("write");
    let err = refused(&["study", "merge", s(&out), s(&a), s(&b)]);
    assert!(err.contains("0000003"), "{err}");
    assert!(!out.exists());
    // a row of another run in a run's folder
    let (a, b, out) = fresh("moved");
    let r1 = read(&b.join("runs/0000001/rows.csv"));
    std::fs::write(b.join("runs/0000003/rows.csv"), r1).expect("write");
    let err = refused(&["study", "merge", s(&out), s(&a), s(&b)]);
    assert!(err.contains("a row of run 1"), "{err}");
    // a non-empty OUT, as `flotilla study` refuses it
    let (a, b, out) = fresh("nonempty");
    std::fs::create_dir(&out).expect("mkdir");
    std::fs::write(out.join("notes.txt"), b"mine").expect("write");
    let err = refused(&["study", "merge", s(&out), s(&a), s(&b)]);
    assert!(err.contains("not empty"), "{err}");
    assert_eq!(
        std::fs::read_dir(&out).expect("dir").count(),
        1,
        "OUT changed"
    );
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).expect("mkdir");
    for e in std::fs::read_dir(from).expect("dir").flatten() {
        let p = e.path();
        if p.is_dir() {
            copy_dir(&p, &to.join(e.file_name()));
        } else {
            std::fs::copy(&p, to.join(e.file_name())).expect("copy");
        }
    }
}

// ---- issue 18 item 16: one notation per axis, units ----

#[test]
fn figure_axes_use_one_notation_and_name_units() {
    use flotilla::internals::axis_labels;
    let studies = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/studies");
    let step = flotilla::study::load(&studies.join("physics_step.toml"), false).expect("loads");
    let values: Vec<f64> = flotilla::internals::axis_values(&step.plan, 0)
        .iter()
        .map(|v| v.as_float().expect("number"))
        .collect();
    // 0.25 ms … 8 ms: every label in exponents (it was `2.5e-4, 5.0e-4, 0.00100, …`)
    let labels = axis_labels(&values);
    assert_eq!(
        labels,
        ["2.5e-4", "5.0e-4", "1.0e-3", "2.0e-3", "4.0e-3", "8.0e-3"]
    );
    // the mass factors: one number of decimals for all
    let labels = axis_labels(&[0.5, 0.63, 0.794, 1.0, 1.26, 1.587, 2.0]);
    assert_eq!(
        labels,
        ["0.50", "0.63", "0.79", "1.00", "1.26", "1.59", "2.00"]
    );
    assert_eq!(axis_labels(&[100.0, -1.0, 50.0]), ["100", "-1", "50"]);
    // units from the field's name, and a factor says it is one
    let m = flotilla::internals::Manifest::of(&step, Default::default());
    assert_eq!(m.axes[0].unit.as_deref(), Some("s"));
    let mass = flotilla::study::load(&studies.join("mass_mismatch.toml"), false).expect("loads");
    let m = flotilla::internals::Manifest::of(&mass, Default::default());
    assert_eq!(m.axes[0].unit.as_deref(), Some("× base value"));
    assert_eq!(m.axes[1].unit, None);
}
