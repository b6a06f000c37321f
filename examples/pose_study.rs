//! Time to converge and largest excursion of every run of the `pose_random_starts` study
//! (issue 24), from the trajectories it keeps:
//!
//! ```text
//! flotilla study assets/studies/pose_random_starts.toml --out out/pose_random_starts --jobs 2 --keep-trajectories
//! cargo run --release --example pose_study -- out/pose_random_starts [PLANT]
//! ```
//!
//! `PLANT` names the plant whose runs are read (default: every plant the study ran).
//!
//! Without a folder it runs the study itself first (into `out/pose_random_starts`, or its first
//! 4 starts into `out/pose_random_starts_short` with `FLOTILLA_EXAMPLE_SHORT=1`), and it fails
//! unless every run converges.
//!
//! A run has converged at the first sample from which on, to its end, every leader is within
//! 1 mm and 1 mrad of its virtual leader's pose, the follower within 1 mm of its place (the
//! point `d` from both leaders on its side) and the formation's orientation within 1 mrad.
//! The excursion of a robot is how much farther from its final place it ever gets than it
//! started (the detour a unicycle makes to reach a pose beside or behind it).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::Vector2;

/// Issue 24's ideal-plant targets, m and rad.
const TOL_M: f64 = 1e-3;
const TOL_RAD: f64 = 1e-3;

fn wrap(x: f64) -> f64 {
    let y = x.rem_euclid(std::f64::consts::TAU);
    if y > std::f64::consts::PI {
        y - std::f64::consts::TAU
    } else {
        y
    }
}

/// `(x, y, ψ)` of every robot at one time.
type Poses = Vec<(f64, f64, f64)>;

/// `(t, poses)` samples of a `trajectory.csv`.
fn read(path: &Path) -> Result<Vec<(f64, Poses)>, Box<dyn std::error::Error>> {
    let text = std::fs::read_to_string(path)?;
    let mut by_t: BTreeMap<u64, (f64, Poses)> = BTreeMap::new();
    for line in text.lines().skip(1) {
        let f: Vec<f64> = line
            .split(',')
            .take(5)
            .map(str::parse)
            .collect::<Result<_, _>>()?;
        let e = by_t.entry(f[0].to_bits()).or_insert((f[0], Vec::new()));
        e.1.push((f[2], f[3], f[4]));
    }
    let mut v: Vec<_> = by_t.into_values().collect();
    v.sort_by(|a, b| a.0.total_cmp(&b.0));
    Ok(v)
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    let x = q * (sorted.len() - 1) as f64;
    let (lo, hi) = (x.floor() as usize, x.ceil() as usize);
    sorted[lo] + (sorted[hi] - sorted[lo]) * (x - lo as f64)
}

/// Runs the study from code into `out` (its first 4 starts with `FLOTILLA_EXAMPLE_SHORT`, as
/// CI runs every example): what `flotilla study … --keep-trajectories` writes.
fn run_the_study(out: &Path) -> Result<(), Box<dyn std::error::Error>> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/studies/pose_random_starts.toml");
    let mut text = std::fs::read_to_string(&path)?;
    if std::env::var_os("FLOTILLA_EXAMPLE_SHORT").is_some() {
        text = text.replace("count = 150", "count = 4");
    }
    let study = flotilla::study::parse(&text, &path, false)?;
    let opts = flotilla::study::StudyOptions {
        keep_trajectories: true,
        ..Default::default()
    };
    let r = flotilla::study::run_study(&study, out, &opts)?;
    println!("ran the study into {}: {} runs", out.display(), r.runs);
    Ok(())
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = match std::env::args().nth(1) {
        Some(dir) => PathBuf::from(dir),
        None => {
            // no folder given: run the study first (a short one under FLOTILLA_EXAMPLE_SHORT)
            let short = std::env::var_os("FLOTILLA_EXAMPLE_SHORT").is_some();
            let out = PathBuf::from(if short {
                "out/pose_random_starts_short"
            } else {
                "out/pose_random_starts"
            });
            if !out.join("runs").is_dir() {
                run_the_study(&out)?;
            }
            out
        }
    };
    // the plants whose runs are read: the second argument, else every plant the study ran
    let plants: Vec<String> = match std::env::args().nth(2) {
        Some(p) => vec![p],
        None => ["ideal", "physics", "kinematic"]
            .into_iter()
            .filter(|p| {
                std::fs::read_dir(out.join("runs")).is_ok_and(|mut d| {
                    d.any(|e| e.is_ok_and(|e| e.path().join(p).join("trajectory.csv").exists()))
                })
            })
            .map(str::to_string)
            .collect(),
    };
    let mut failed = Vec::new();
    for plant in &plants {
        println!("{plant} plant:");
        if let Err(e) = analyse(&out, plant) {
            println!("  {e}");
            failed.push(plant.clone());
        }
    }
    if failed.is_empty() {
        Ok(())
    } else {
        Err(format!("not every run converged on {failed:?}").into())
    }
}

/// Convergence, times and excursions of the runs of `plant` in the study folder `out`.
fn analyse(out: &Path, plant: &str) -> Result<(), Box<dyn std::error::Error>> {
    let scenario =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scenarios/unicycle_pose_aicardi.toml");
    let model = flotilla::load(&scenario, flotilla::Overrides::default())?;
    let goals: Vec<_> = (0..model.leader_robots().len())
        .map(|k| model.leaders().sample(k, model.duration()))
        .collect();
    let leaders = model.leader_robots().to_vec();
    let follower = (0..model.len())
        .find(|i| !leaders.contains(i))
        .ok_or("no follower")?;
    let spacing = (goals[1].position - goals[0].position).norm();
    let want = goals[1].position - goals[0].position;
    let place = |a: Vector2<f64>, b: Vector2<f64>, f: Vector2<f64>| {
        let ab = b - a;
        let half = 0.5 * ab.norm();
        let h = (spacing * spacing - half * half).max(0.0).sqrt();
        let n = Vector2::new(-ab.y, ab.x) / ab.norm();
        let m = 0.5 * (a + b);
        let (p, q) = (m + h * n, m - h * n);
        if (f - p).norm() < (f - q).norm() {
            p
        } else {
            q
        }
    };
    let (mut times, mut excursions, mut far) = (Vec::new(), Vec::new(), 0.0f64);
    let (mut runs, mut unconverged) = (0, Vec::new());
    let mut touching = (0u64, 0u64);
    let mut dirs: Vec<_> = std::fs::read_dir(out.join("runs"))?
        .filter_map(Result::ok)
        .map(|e| e.path())
        .collect();
    dirs.sort();
    for dir in dirs {
        let traj = dir.join(plant).join("trajectory.csv");
        if !traj.exists() {
            continue; // a start the loader refused (shapes overlapping): no run
        }
        runs += 1;
        // contacts the physics plant reported (none elsewhere)
        let metrics: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(
            dir.join(plant).join("metrics.json"),
        )?)?;
        if let Some(c) = metrics["contact_count"].as_u64().filter(|&c| c > 0) {
            touching.0 += 1;
            touching.1 += c;
        }
        let samples = read(&traj)?;
        let last = &samples.last().ok_or("empty trajectory")?.1;
        let pos = |s: &[(f64, f64, f64)], i: usize| Vector2::new(s[i].0, s[i].1);
        let final_place = place(
            pos(last, leaders[0]),
            pos(last, leaders[1]),
            pos(last, follower),
        );
        let mut settled_at = None;
        let mut max_excursion = 0.0f64;
        let start = &samples[0].1;
        let target = |i: usize| {
            leaders
                .iter()
                .position(|&l| l == i)
                .map_or(final_place, |k| goals[k].position)
        };
        for (t, s) in &samples {
            let mut ok = true;
            for (k, &i) in leaders.iter().enumerate() {
                ok &= (pos(s, i) - goals[k].position).norm() < TOL_M
                    && wrap(s[i].2 - goals[k].heading).abs() < TOL_RAD;
            }
            let q = place(pos(s, leaders[0]), pos(s, leaders[1]), pos(s, follower));
            ok &= (pos(s, follower) - q).norm() < TOL_M;
            let ab = pos(s, leaders[1]) - pos(s, leaders[0]);
            ok &= wrap(ab.y.atan2(ab.x) - want.y.atan2(want.x)).abs() < TOL_RAD;
            match (ok, settled_at) {
                (true, None) => settled_at = Some(*t),
                (false, Some(_)) => settled_at = None,
                _ => {}
            }
            for i in 0..s.len() {
                let d = (pos(s, i) - target(i)).norm();
                far = far.max(d);
                max_excursion = max_excursion.max(d - (pos(start, i) - target(i)).norm());
            }
        }
        excursions.push(max_excursion);
        match settled_at {
            Some(t) => times.push(t),
            None => unconverged.push(dir.display().to_string()),
        }
    }
    if runs == 0 {
        return Err(format!("{}: no run with a trajectory", out.display()).into());
    }
    times.sort_by(f64::total_cmp);
    excursions.sort_by(f64::total_cmp);
    println!(
        "{runs} runs, {} converged (1 mm, 1 mrad), not: {unconverged:?}",
        times.len()
    );
    if !times.is_empty() {
        println!(
            "time to converge: median {:.1} s, 95th percentile {:.1} s, max {:.1} s",
            quantile(&times, 0.5),
            quantile(&times, 0.95),
            times[times.len() - 1]
        );
    }
    if plant == "physics" {
        println!(
            "runs with a contact: {} ({} contacts)",
            touching.0, touching.1
        );
    }
    if !excursions.is_empty() {
        println!(
            "largest excursion beyond the start distance: {:.3} m (median over runs {:.3} m); farthest from a place at any time {:.3} m",
            excursions[excursions.len() - 1],
            quantile(&excursions, 0.5),
            far
        );
    }
    // the claim of issue 24: every start converges
    if !unconverged.is_empty() {
        return Err(format!(
            "{} runs did not converge: {unconverged:?}",
            unconverged.len()
        )
        .into());
    }
    Ok(())
}
