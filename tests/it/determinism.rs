//! Two runs of the same scenario give byte-identical files; the physics plant too.

use std::process::Command;

fn run_cli(args: &[&str]) {
    let out = Command::new(env!("CARGO_BIN_EXE_flotilla"))
        .args(args)
        .output()
        .expect("binary runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn two_runs_write_identical_bytes() {
    let dir = tempfile::tempdir().expect("tempdir");
    for plant in ["ideal", "physics"] {
        let scen = crate::scenario("paper_circle.toml");
        let a = dir.path().join(format!("{plant}-a"));
        let b = dir.path().join(format!("{plant}-b"));
        for d in [&a, &b] {
            run_cli(&[
                "run",
                scen.to_str().expect("utf-8 path"),
                "--plant",
                plant,
                "--duration",
                "30",
                "--quiet",
                "--out",
                d.to_str().expect("utf-8 path"),
            ]);
        }
        let ta = std::fs::read(a.join("trajectory.csv")).expect("written");
        let tb = std::fs::read(b.join("trajectory.csv")).expect("written");
        assert!(ta.len() > 1000);
        assert!(ta == tb, "{plant}: trajectory.csv differs between two runs");
        // metrics.json differs only in the wall time: compare everything else
        let strip = |p: std::path::PathBuf| {
            let mut v: serde_json::Value =
                serde_json::from_slice(&std::fs::read(p).expect("written")).expect("json");
            v.as_object_mut().expect("object").remove("wall_time_secs");
            v
        };
        assert_eq!(
            strip(a.join("metrics.json")),
            strip(b.join("metrics.json")),
            "{plant}"
        );
        // nothing half-written is left behind
        assert!(!a.join("trajectory.csv.partial").exists());
    }
}
