//! PNG figures: every file exists, is a PNG of the advertised size, is not blank, and no
//! `.partial` file is left behind.

use std::path::{Path, PathBuf};

use flotilla::app::MemoryObserver;
use flotilla::plots::{
    FIGURE_SIZE, FIGURE1_FILE, FIGURE2_FILE, FIGURE3_FILE, PARAMETERS_FILE, PlotError,
    write_deviation_plot, write_run_plots,
};
use flotilla::scenario::Overrides;
use flotilla::sim::{Observer, PlantKind, RunOptions};
use plotters::prelude::*;

/// `(width, height)` from a PNG's signature and IHDR chunk, or a message.
fn png_size(bytes: &[u8]) -> Result<(u32, u32), String> {
    const SIG: [u8; 8] = [0x89, b'P', b'N', b'G', 0x0d, 0x0a, 0x1a, 0x0a];
    if bytes.len() < 33 || bytes[..8] != SIG {
        return Err("no PNG signature".into());
    }
    if &bytes[12..16] != b"IHDR" {
        return Err("first chunk is not IHDR".into());
    }
    let be = |b: &[u8]| u32::from_be_bytes([b[0], b[1], b[2], b[3]]);
    Ok((be(&bytes[16..20]), be(&bytes[20..24])))
}

/// Size in bytes of a blank white PNG of [`FIGURE_SIZE`], drawn with plotters like the figures.
fn blank_png_len(dir: &Path) -> u64 {
    let path = dir.join("blank_baseline.png");
    {
        let root = BitMapBackend::new(&path, FIGURE_SIZE).into_drawing_area();
        root.fill(&WHITE).expect("fill");
        root.present().expect("present");
    }
    let len = std::fs::metadata(&path).expect("blank baseline").len();
    std::fs::remove_file(&path).expect("remove baseline");
    len
}

/// Asserts `path` is a non-blank PNG of [`FIGURE_SIZE`].
fn assert_figure(path: &Path, blank: u64) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let size = png_size(&bytes).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(size, FIGURE_SIZE, "{}", path.display());
    assert!(
        bytes.len() as u64 > 4 * blank,
        "{}: {} bytes, barely more than a blank figure ({blank} bytes)",
        path.display(),
        bytes.len()
    );
}

fn no_partial_files(dir: &Path) {
    let left: Vec<PathBuf> = std::fs::read_dir(dir)
        .expect("read dir")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.to_string_lossy().contains(".partial"))
        .collect();
    assert!(left.is_empty(), "left behind: {left:?}");
}

/// Runs `model` on the ideal plant, keeping every output sample.
fn remembered(model: flotilla::Model) -> (flotilla::Model, MemoryObserver) {
    let mut mem = MemoryObserver::default();
    let result = flotilla::sim::run(
        &model,
        PlantKind::Ideal,
        &mut [&mut mem as &mut dyn Observer],
        RunOptions::default(),
    );
    assert!(result.error.is_none(), "{:?}", result.error);
    (model, mem)
}

fn short_paper_run() -> (flotilla::Model, MemoryObserver) {
    remembered(
        flotilla::scenario::load(
            &crate::scenario("paper_circle.toml"),
            Overrides {
                duration_secs: Some(60.0),
                dt_secs: Some(0.01),
                dt_is_physics: false,
            },
        )
        .expect("scenario"),
    )
}

#[test]
fn run_plots_are_written_whole_and_not_blank() {
    let (model, mem) = short_paper_run();
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("plots"); // created by write_run_plots
    let written = write_run_plots(&model, &mem, &out).expect("plots");
    let names = [FIGURE1_FILE, FIGURE2_FILE, FIGURE3_FILE, PARAMETERS_FILE];
    assert_eq!(
        written,
        names.iter().map(|n| out.join(n)).collect::<Vec<_>>()
    );
    assert_eq!(FIGURE1_FILE, "figure1_trajectories.png");
    assert_eq!(FIGURE2_FILE, "figure2_tracking_error.png");
    assert_eq!(FIGURE3_FILE, "figure3_formation_error.png");
    assert_eq!(PARAMETERS_FILE, "parameter_estimates.png");
    let blank = blank_png_len(dir.path());
    for p in &written {
        assert_figure(p, blank);
    }
    no_partial_files(&out);
    // the four figures are different pictures
    let bytes: Vec<Vec<u8>> = written
        .iter()
        .map(|p| std::fs::read(p).expect("read"))
        .collect();
    for a in 0..bytes.len() {
        for b in a + 1..bytes.len() {
            assert_ne!(bytes[a], bytes[b], "{:?} and {:?}", written[a], written[b]);
        }
    }
}

#[test]
fn run_plots_refuse_a_recording_of_another_scenario() {
    let (model, mut mem) = short_paper_run();
    for robots in &mut mem.robots {
        robots.pop();
    }
    let dir = tempfile::tempdir().expect("tempdir");
    let err = write_run_plots(&model, &mem, dir.path()).expect_err("mismatch");
    assert!(matches!(err, PlotError::Data { .. }), "{err}");
    assert!(err.to_string().contains("robots"), "{err}");
    let err = write_run_plots(&model, &MemoryObserver::default(), dir.path()).expect_err("empty");
    assert!(err.to_string().contains("no samples"), "{err}");
    no_partial_files(dir.path());
}

#[test]
fn deviation_plot_is_written() {
    let dir = tempfile::tempdir().expect("tempdir");
    let t: Vec<f64> = (0..=300).map(|k| k as f64 * 0.1).collect();
    let deviation: Vec<Vec<f64>> = (0..3)
        .map(|i| {
            t.iter()
                .map(|&t| 1e-6 * (i + 1) as f64 * (1.0 + t * t))
                .collect()
        })
        .collect();
    let path = dir.path().join("deviation.png");
    let written = write_deviation_plot(
        &path,
        &t,
        &deviation,
        "ideal vs physics: position deviation",
    )
    .expect("deviation plot");
    assert_eq!(written, path);
    assert_figure(&path, blank_png_len(dir.path()));
    no_partial_files(dir.path());

    // many robots: summarised, still a figure
    let many: Vec<Vec<f64>> = (0..200)
        .map(|i| {
            t.iter()
                .map(|&t| 1e-3 * (i as f64 * 0.01 + t).sin().abs())
                .collect()
        })
        .collect();
    let path = dir.path().join("deviation_many.png");
    write_deviation_plot(&path, &t, &many, "200 robots").expect("many robots");
    assert_figure(&path, blank_png_len(dir.path()));

    // refusals name the file and leave nothing behind
    let bad = dir.path().join("bad.png");
    let err = write_deviation_plot(&bad, &t, &[vec![0.0; 3]], "x").expect_err("lengths");
    assert!(matches!(err, PlotError::Data { .. }), "{err}");
    assert!(err.to_string().contains("bad.png"), "{err}");
    let err =
        write_deviation_plot(&dir.path().join("x.jpg"), &t, &deviation, "x").expect_err("not png");
    assert!(err.to_string().contains(".png"), "{err}");
    let err = write_deviation_plot(&dir.path().join("missing/dev.png"), &t, &deviation, "x")
        .expect_err("no folder");
    assert!(matches!(err, PlotError::Draw { .. }), "{err}");
    assert!(!bad.exists());
    no_partial_files(dir.path());
}

/// `n` point masses on a grid (rows of 40, 0.5 m apart), ring graph, robots 0 and 1 leaders,
/// one box obstacle; run for `secs` s.
fn grid_run(n: usize, secs: f64) -> (flotilla::Model, MemoryObserver) {
    let mut toml = String::from(
        r#"name = "grid"
[simulation]
duration_secs = 1.0
dt_secs = 0.01
output_every_secs = 0.1
[robot]
kind = "point_mass"
mass_kg = 10.0
shape = { kind = "disc", radius_m = 0.125 }
[graph]
kind = "ring"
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
start = [0.0, 0.0, 1.5707963267948966]
segments = [{ speed_mps = 0.1, turn_rate_radps = 0.0 }]
[[leaders]]
robot = 0
[[leaders]]
robot = 1
offset_m = [0.0, -0.5]
[[obstacles]]
position_m = [-2.0, 2.0]
angle_rad = 0.3
shape = { kind = "box", half_extents_m = [0.5, 0.25] }
"#,
    );
    for k in 0..n {
        let (x, y) = ((k % 40) as f64 * 0.5, (k / 40) as f64 * 0.5);
        toml.push_str(&format!("[[robots]]\npose = [{x}, {y}]\n"));
    }
    let model = flotilla::scenario::parse(
        &toml,
        Path::new("grid.toml"),
        Overrides {
            duration_secs: Some(secs),
            ..Overrides::default()
        },
    )
    .expect("grid scenario");
    remembered(model)
}

#[test]
fn large_formations_are_summarised_and_still_drawn() {
    // 60 robots and 60 edges: above both thresholds, with an obstacle
    let (model, mem) = grid_run(60, 1.0);
    assert!(model.len() > flotilla::plots::MAX_LABELLED_ROBOTS);
    assert!(model.graph.edges().len() > flotilla::plots::MAX_LABELLED_EDGES);
    let dir = tempfile::tempdir().expect("tempdir");
    let written = write_run_plots(&model, &mem, dir.path()).expect("plots");
    assert_eq!(written.len(), 4);
    let blank = blank_png_len(dir.path());
    for p in &written {
        assert_figure(p, blank);
    }
    no_partial_files(dir.path());
}
