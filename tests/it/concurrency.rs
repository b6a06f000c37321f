//! Two writers on one output folder (two shells, two array tasks with the same `--out`): one
//! proceeds, the other is refused with exit code 2 before it changes anything, and the folder
//! holds one run's files, whole. A writer that dies releases the folder. A write that fails (a
//! full disk) leaves no `.partial` file behind.

use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

fn flotilla() -> Command {
    Command::new(env!("CARGO_BIN_EXE_flotilla"))
}

fn scen(name: &str) -> String {
    crate::scenario(name).to_str().expect("utf-8").to_string()
}

fn spawn(args: &[&str]) -> Child {
    flotilla()
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("flotilla starts")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Waits until `path` exists (the run holding the folder has started writing), at most 60 s.
fn wait_for(path: &Path, child: &mut Child) {
    let t0 = Instant::now();
    while !path.exists() {
        assert!(
            child.try_wait().expect("try_wait").is_none(),
            "the first run ended before it wrote {}",
            path.display()
        );
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "no {}",
            path.display()
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// What a whole run of `scenario` leaves in `dir`: `metrics.json` of that scenario, completed
/// at `duration` s, and a `trajectory.csv` of `robots` robots with a row per robot per second
/// from 0 to `duration` (both scenarios used here write every 1 s), and no `.partial` file.
fn assert_one_whole_run(dir: &Path, scenario: &str, robots: usize, duration: f64) {
    let metrics: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("metrics.json")).expect("metrics.json"))
            .expect("metrics.json is JSON");
    assert_eq!(metrics["scenario"], scenario, "{metrics}");
    assert_eq!(metrics["status"], "completed", "{metrics}");
    assert_eq!(metrics["t_end_secs"].as_f64(), Some(duration), "{metrics}");
    let csv = std::fs::read_to_string(dir.join("trajectory.csv")).expect("trajectory.csv");
    let mut lines = csv.lines();
    let header = lines.next().expect("header");
    let columns = header.split(',').count();
    // unicycles: t,robot,x,y,psi,u,omega,θ̂ (3); point masses: t,robot,x,y,vx,vy,θ̂ (1)
    assert_eq!(columns, if robots == 3 { 10 } else { 7 }, "{header}");
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    let samples = duration as usize + 1;
    assert_eq!(rows.len(), samples * robots, "rows of {scenario}");
    for (k, row) in rows.iter().enumerate() {
        assert_eq!(row.len(), columns, "row {k}: {row:?}");
        assert_eq!(
            row[0].parse::<f64>().ok(),
            Some((k / robots) as f64),
            "row {k}"
        );
        assert_eq!(row[1].parse::<usize>().ok(), Some(k % robots), "row {k}");
    }
    let partials: Vec<_> = std::fs::read_dir(dir)
        .expect("dir")
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().ends_with(".partial"))
        .map(|e| e.file_name())
        .collect();
    assert!(partials.is_empty(), "{partials:?}");
}

#[test]
fn a_second_writer_is_refused_while_the_first_runs_and_a_dead_writer_frees_the_folder() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = tmp.path().join("out");
    let out_s = out.to_str().expect("utf-8");
    // the first run: paper_circle on the physics plant, 600 s (seconds of wall time)
    let mut first = spawn(&[
        "run",
        &scen("paper_circle.toml"),
        "--plant",
        "physics",
        "--quiet",
        "--out",
        out_s,
    ]);
    wait_for(&out.join("trajectory.csv.partial"), &mut first);
    for (what, args) in [
        (
            "run",
            vec![
                "run",
                &scen("holonomic_square.toml"),
                "--duration",
                "5",
                "--quiet",
                "--out",
                out_s,
            ],
        ),
        (
            "compare",
            vec![
                "compare",
                &scen("holonomic_square.toml"),
                "--duration",
                "5",
                "--out",
                out_s,
            ],
        ),
    ] {
        let o = flotilla().args(&args).output().expect("flotilla runs");
        assert_eq!(o.status.code(), Some(2), "{what}: {}", stderr(&o));
        let msg = stderr(&o);
        assert!(
            msg.contains("another flotilla process")
                && msg.contains(&format!("(pid {})", first.id()))
                && msg.contains("nothing was written"),
            "{what}: {msg}"
        );
        assert!(
            first.try_wait().expect("try_wait").is_none(),
            "the refusal of the {what} was seen while the first run still ran"
        );
        // it left the first run's partial file alone and wrote none of its own
        assert!(out.join("trajectory.csv.partial").exists(), "{what}");
        assert!(!out.join("comparison.json").exists(), "{what}");
    }
    // killed, the first run holds nothing: the OS released its lock with the process
    first.kill().expect("kill");
    let _ = first.wait();
    let o = flotilla()
        .args([
            "run",
            &scen("holonomic_square.toml"),
            "--duration",
            "5",
            "--quiet",
            "--out",
            out_s,
        ])
        .output()
        .expect("flotilla runs");
    assert!(o.status.success(), "{}", stderr(&o));
    assert_one_whole_run(&out, "holonomic_square", 4, 5.0);
}

#[test]
fn two_runs_started_together_into_one_folder_leave_one_runs_files() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = tmp.path().join("out");
    let out_s = out.to_str().expect("utf-8");
    // each takes about a second or more of wall time, so the two overlap
    let runs = [("paper_circle", 3, "300"), ("holonomic_square", 4, "120")];
    let children: Vec<Child> = runs
        .iter()
        .map(|(name, _, duration)| {
            spawn(&[
                "run",
                &scen(&format!("{name}.toml")),
                "--plant",
                "physics",
                "--duration",
                duration,
                "--quiet",
                "--out",
                out_s,
            ])
        })
        .collect();
    let outputs: Vec<Output> = children
        .into_iter()
        .map(|c| c.wait_with_output().expect("wait"))
        .collect();
    let codes: Vec<_> = outputs.iter().map(|o| o.status.code()).collect();
    let winner = match codes.as_slice() {
        [Some(0), Some(2)] => 0,
        [Some(2), Some(0)] => 1,
        _ => panic!(
            "exit codes {codes:?}: {}; {}",
            stderr(&outputs[0]),
            stderr(&outputs[1])
        ),
    };
    let loser = &outputs[1 - winner];
    assert!(
        stderr(loser).contains("another flotilla process"),
        "{}",
        stderr(loser)
    );
    let (name, robots, duration) = runs[winner];
    assert_one_whole_run(&out, name, robots, duration.parse().expect("number"));
}

#[test]
fn a_full_disk_leaves_no_partial_file() {
    // a file-size limit of 64 blocks (32 KiB with dash's 512-byte blocks, 64 KiB with bash's
    // 1024-byte ones) against paper_circle's 299-KB trajectory: the write fails with EFBIG, as
    // on a full disk (SIGXFSZ ignored, so the write returns the error instead of a kill)
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = tmp.path().join("out");
    let o = Command::new("sh")
        .arg("-c")
        .arg("trap '' XFSZ; ulimit -f 64 && exec \"$0\" \"$@\"")
        .arg(env!("CARGO_BIN_EXE_flotilla"))
        .args(["run", &scen("paper_circle.toml"), "--quiet", "--out"])
        .arg(&out)
        .output()
        .expect("sh runs");
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let msg = stderr(&o);
    assert!(
        msg.contains("writing to") && msg.contains("trajectory.csv"),
        "{msg}"
    );
    let left: Vec<String> = std::fs::read_dir(&out)
        .expect("out")
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n != flotilla::recording::LOCK_FILE)
        .collect();
    assert!(
        left.is_empty(),
        "an output that could not be written whole leaves nothing: {left:?}"
    );
}
