//! The Rerun observer: what a saved recording holds, and that logging never changes a run.

use std::collections::BTreeMap;
use std::path::Path;

use flotilla::sim::{self, PlantKind, RunOptions};
use flotilla::viewer::{Layout, Sink, Viewer};
use flotilla::{Model, Overrides};
use rerun::external::re_log_encoding::DecoderApp;
use rerun::log::{Chunk, LogMsg};

fn short(name: &str, duration: f64) -> Model {
    flotilla::scenario::load(
        &crate::scenario(name),
        Overrides {
            duration_secs: Some(duration),
            dt_secs: Some(0.01),
            dt_is_physics: false,
            ..Default::default()
        },
    )
    .expect("asset scenario loads")
}

/// Per entity of the recording store: (temporal rows, static rows, scalar samples, has sim_time).
#[derive(Debug, Default, Clone, Copy, PartialEq)]
struct EntityStats {
    rows: usize,
    static_rows: usize,
    scalars: u64,
    on_sim_time: bool,
}

fn read_rrd(path: &Path) -> anyhow::Result<BTreeMap<String, EntityStats>> {
    let scalars = rerun::Scalars::descriptor_scalars().component;
    let sim_time = rerun::TimelineName::from("sim_time");
    let mut out: BTreeMap<String, EntityStats> = BTreeMap::new();
    let reader = std::io::BufReader::new(std::fs::File::open(path)?);
    for msg in DecoderApp::decode_eager(reader)? {
        let LogMsg::ArrowMsg(store_id, arrow_msg) = msg? else {
            continue;
        };
        if !store_id.is_recording() {
            continue;
        }
        let chunk = Chunk::from_arrow_msg(&arrow_msg)?;
        let e = out
            .entry(
                chunk
                    .entity_path()
                    .to_string()
                    .trim_start_matches('/')
                    .to_string(),
            )
            .or_default();
        if chunk.is_static() {
            e.static_rows += chunk.num_rows();
        } else {
            e.rows += chunk.num_rows();
            e.scalars += chunk.num_events_for_component(scalars).unwrap_or(0);
            e.on_sim_time |= chunk.timelines().contains_key(&sim_time);
        }
    }
    Ok(out)
}

fn has_blueprint(path: &Path) -> anyhow::Result<bool> {
    let reader = std::io::BufReader::new(std::fs::File::open(path)?);
    for msg in DecoderApp::decode_eager(reader)? {
        if let LogMsg::ArrowMsg(store_id, _) = msg?
            && store_id.is_blueprint()
        {
            return Ok(true);
        }
    }
    Ok(false)
}

/// What a saved recording of one run holds.
struct Recorded {
    stats: BTreeMap<String, EntityStats>,
    blueprint: bool,
}

/// Runs `model` on `plant` with one Rerun observer (entities under `prefix`) saving to a
/// temporary file, and reads the file back.
fn record(model: &Model, plant: PlantKind, prefix: &str) -> anyhow::Result<Recorded> {
    let dir = tempfile::tempdir()?;
    let path = dir.path().join("run.rrd");
    let viewer = Viewer::new(Sink::Save(path.clone()), &Layout::run(model))?;
    {
        let mut obs = viewer.observer(model, prefix, false);
        let r = sim::run(model, plant, &mut [&mut obs], RunOptions::default());
        anyhow::ensure!(r.error.is_none(), "the run stopped: {:?}", r.error);
    }
    viewer.finish()?;
    Ok(Recorded {
        stats: read_rrd(&path)?,
        blueprint: has_blueprint(&path)?,
    })
}

#[test]
fn a_saved_recording_holds_the_world_and_the_plots() -> anyhow::Result<()> {
    let model = short("paper_circle.toml", 20.0);
    let rec = record(&model, PlantKind::Ideal, "")?;
    let stats = rec.stats;
    let samples = model.output_count() + 1;
    assert_eq!(samples, 21);
    for entity in [
        "world/robots/0/shape",
        "world/robots/2/heading",
        "world/robots/1/trail",
        "world/robots/1/force",
        "world/leaders/0/marker",
        "world/graph",
        "plots/tracking_error/0",
        "plots/tracking_error/1",
        "plots/formation_error/0-1",
        "plots/formation_error/1-2",
        "plots/orientation_error",
        "plots/clearance",
        "plots/theta_hat/0/2",
        "plots/theta_star/2/0",
        "plots/control_effort/1",
        "plots/lyapunov",
    ] {
        let e = stats
            .get(entity)
            .unwrap_or_else(|| panic!("{entity} missing; have {:?}", stats.keys()));
        assert_eq!(e.rows, samples, "{entity}: {e:?}");
        assert!(e.on_sim_time, "{entity}");
    }
    for series in [
        "plots/tracking_error/0",
        "plots/formation_error/0-1",
        "plots/lyapunov",
    ] {
        assert_eq!(stats[series].scalars, samples as u64, "{series}");
        assert!(
            stats[series].static_rows >= 1,
            "{series} has no SeriesLines style"
        );
    }
    // static scene: reference paths and scenario text, no time
    for entity in [
        "world/reference/0",
        "world/reference/1",
        "scenario/parameters",
        "scenario/graph",
    ] {
        let e = stats
            .get(entity)
            .unwrap_or_else(|| panic!("{entity} missing"));
        assert_eq!((e.rows, e.static_rows), (0, 1), "{entity}");
    }
    // the ideal plant has no contacts
    assert!(!stats.contains_key("world/contacts"));
    assert!(rec.blueprint, "the default blueprint is in the file");
    Ok(())
}

#[test]
fn a_ghost_with_a_prefix_fits_beside_the_main_run() -> anyhow::Result<()> {
    let model = short("holonomic_square.toml", 3.0);
    let dir = tempfile::tempdir()?;
    let path = dir.path().join("compare.rrd");
    let viewer = Viewer::new(Sink::Save(path.clone()), &Layout::compare(&model))?;
    {
        let mut main = viewer.observer(&model, "physics", false);
        let mut ghost = viewer.observer(&model, "ideal", true);
        sim::run(
            &model,
            PlantKind::Ideal,
            &mut [&mut main, &mut ghost],
            RunOptions::default(),
        );
    }
    for k in 0..=3 {
        viewer.log_deviation(k as f64, 0, 0.0);
    }
    viewer.finish()?;
    let stats = read_rrd(&path)?;
    let samples = model.output_count() + 1;
    for entity in [
        "world/physics/robots/2/shape",
        "world/ideal/robots/2/shape",
        "world/physics/robots/3/heading",
        "plots/tracking_error/physics/0",
        "plots/tracking_error/ideal/0",
        "plots/formation_error/physics/0-2",
        "plots/theta_hat/ideal/3/0",
        "plots/lyapunov/physics",
    ] {
        let e = stats
            .get(entity)
            .unwrap_or_else(|| panic!("{entity} missing; have {:?}", stats.keys()));
        assert_eq!(e.rows, samples, "{entity}");
    }
    // point masses use one estimate slot
    assert!(!stats.contains_key("plots/theta_hat/physics/0/1"));
    assert_eq!(stats["plots/deviation/0"].rows, 4);
    Ok(())
}

#[test]
fn logging_to_rerun_leaves_the_run_bit_identical() -> anyhow::Result<()> {
    let model = short("paper_circle.toml", 10.0);
    let plain = sim::run(&model, PlantKind::Ideal, &mut [], RunOptions::default());
    let dir = tempfile::tempdir()?;
    let viewer = Viewer::new(Sink::Save(dir.path().join("run.rrd")), &Layout::run(&model))?;
    let logged = {
        let mut obs = viewer.observer(&model, "", false);
        sim::run(
            &model,
            PlantKind::Ideal,
            &mut [&mut obs],
            RunOptions::default(),
        )
    };
    viewer.finish()?;
    assert_eq!(plain.robots.len(), logged.robots.len());
    for (a, b) in plain.robots.iter().zip(&logged.robots) {
        let bits = |r: &flotilla::plant::RobotState| {
            [r.position.x, r.position.y, r.heading, r.nu.x, r.nu.y].map(f64::to_bits)
        };
        assert_eq!(bits(a), bits(b));
    }
    for (a, b) in plain.theta_hat.iter().zip(&logged.theta_hat) {
        assert_eq!(a.map(f64::to_bits), b.map(f64::to_bits));
    }
    assert_eq!(
        plain.metrics.tracking_error_final.map_bits(),
        logged.metrics.tracking_error_final.map_bits()
    );
    Ok(())
}

trait Bits {
    fn map_bits(&self) -> Vec<u64>;
}

impl Bits for Vec<f64> {
    fn map_bits(&self) -> Vec<u64> {
        self.iter().map(|v| v.to_bits()).collect()
    }
}

#[test]
fn a_bad_save_path_is_an_error_not_a_panic() {
    let model = short("paper_circle.toml", 1.0);
    let err = Viewer::new(
        Sink::Save("/nonexistent-dir/for/sure/run.rrd".into()),
        &Layout::run(&model),
    )
    .expect_err("cannot create the file");
    assert!(err.to_string().contains("run.rrd"), "{err}");
}

/// 210 point masses on a path graph: one archetype for all robots, plots for the first few.
fn large_formation(n: usize) -> anyhow::Result<Model> {
    let mut text = String::from(
        r#"
[simulation]
duration_secs = 1.0
dt_secs = 0.01
output_every_secs = 0.5
[robot]
kind = "point_mass"
mass_kg = 10.0
[graph]
kind = "path"
spacing_m = 0.5
[potential]
kind = "paper"
attraction = 0.01
repulsion = 10.0
[controller]
variant = "without_neighbour_velocity"
k_d = 100.0
k_f = 1.0
[adaptation]
gamma = 20.0
bound = 50.0
theta_hat0 = [5.0]
[reference]
kind = "unicycle"
start = [0.0, 0.0, 0.0]
segments = [{ speed_mps = 0.01, turn_rate_radps = 0.0 }]
[[leaders]]
robot = 0
"#,
    );
    for i in 0..n {
        text.push_str(&format!("[[robots]]\npose = [{}, 0.1]\n", -0.5 * i as f64));
    }
    Ok(flotilla::scenario::parse(
        &text,
        Path::new("large.toml"),
        Overrides::default(),
    )?)
}

#[test]
fn a_large_formation_is_logged_in_batches() -> anyhow::Result<()> {
    let model = large_formation(210)?;
    let stats = record(&model, PlantKind::Ideal, "")?.stats;
    for entity in [
        "world/robots/discs",
        "world/robots/headings",
        "world/robots/trails",
        "world/robots/forces",
        "world/leaders/markers",
        "world/graph",
        "plots/theta_hat/15/0",
        "plots/control_effort/15",
        "plots/formation_error_max",
    ] {
        let e = stats
            .get(entity)
            .unwrap_or_else(|| panic!("{entity} missing"));
        assert_eq!(e.rows, 3, "{entity}");
    }
    assert!(!stats.contains_key("world/robots/0/shape"));
    assert!(!stats.contains_key("plots/theta_hat/16/0"));
    assert!(!stats.contains_key("plots/control_effort/200"));
    let per_robot = stats
        .keys()
        .filter(|k| k.starts_with("world/robots/"))
        .count();
    assert_eq!(per_robot, 4, "{:?}", stats.keys());
    Ok(())
}

#[test]
fn a_physics_run_logs_its_contact_points() -> anyhow::Result<()> {
    let model = flotilla::scenario::load(
        &crate::scenario("paper_circle.toml"),
        Overrides {
            duration_secs: Some(2.0),
            dt_secs: None,
            dt_is_physics: true,
            ..Default::default()
        },
    )?;
    let stats = record(&model, PlantKind::Physics, "physics")?.stats;
    let samples = model.output_count() + 1;
    // every output after t = 0 carries the plant's report (possibly no points)
    assert_eq!(stats["world/physics/contacts"].rows, samples - 1);
    assert_eq!(stats["world/physics/robots/0/shape"].rows, samples);
    Ok(())
}

#[test]
fn obstacles_and_polygonal_robots_are_drawn() -> anyhow::Result<()> {
    let text = std::fs::read_to_string(crate::scenario("holonomic_square.toml"))?.replace(
        "shape = { kind = \"disc\", radius_m = 0.125 }",
        "shape = { kind = \"box\", half_extents_m = [0.12, 0.08] }",
    ) + r#"
[[obstacles]]
name = "post"
position_m = [5.0, 5.0]
shape = { kind = "disc", radius_m = 0.2 }
[[obstacles]]
position_m = [-5.0, 5.0]
angle_rad = 0.5
shape = { kind = "capsule", half_length_m = 0.5, radius_m = 0.1 }
"#;
    let model = flotilla::scenario::parse(
        &text,
        Path::new("square_obstacles.toml"),
        Overrides {
            duration_secs: Some(2.0),
            dt_secs: Some(0.01),
            dt_is_physics: false,
            ..Default::default()
        },
    )?;
    assert_eq!(model.obstacles().len(), 2);
    // the parameters document is the file as TOML
    assert!(toml::to_string(model.file())?.contains("[simulation]"));
    let stats = record(&model, PlantKind::Ideal, "")?.stats;
    for entity in ["world/obstacles/0", "world/obstacles/1"] {
        assert_eq!(stats[entity].static_rows, 1, "{entity}");
    }
    assert_eq!(stats["world/robots/3/shape"].rows, model.output_count() + 1);
    Ok(())
}
