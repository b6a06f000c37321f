//! Figures: every file exists, is a PNG (or SVG) of the advertised size, is not blank, and no
//! `.partial` file is left behind.

use std::path::{Path, PathBuf};

use flotilla::plots::{
    FIGURE_SIZE, FIGURE1_FILE, FIGURE2_FILE, FIGURE3_FILE, PARAMETERS_FILE, PlotError, PlotFormat,
    write_deviation_plot, write_run_plots,
};
use flotilla::recording::MemoryObserver;
use flotilla::scenario::Overrides;
use flotilla::sim::{Observer, PlantKind, RunOptions};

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

/// Size in bytes of a blank white PNG of [`FIGURE_SIZE`], encoded as the figures are.
fn blank_png_len(_dir: &Path) -> u64 {
    let (w, h) = FIGURE_SIZE;
    let mut pixmap = resvg::tiny_skia::Pixmap::new(w, h).expect("pixmap");
    pixmap.fill(resvg::tiny_skia::Color::WHITE);
    pixmap.encode_png().expect("png").len() as u64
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
                ..Default::default()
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
    assert!(matches!(err, PlotError::Io { .. }), "{err}");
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
    assert!(model.graph().edges().len() > flotilla::plots::MAX_LABELLED_EDGES);
    let dir = tempfile::tempdir().expect("tempdir");
    let written = write_run_plots(&model, &mem, dir.path()).expect("plots");
    assert_eq!(written.len(), 4);
    let blank = blank_png_len(dir.path());
    for p in &written {
        assert_figure(p, blank);
    }
    no_partial_files(dir.path());
}

#[test]
fn figures_come_as_svg_too_with_the_same_text() {
    let (model, mem) = short_paper_run();
    let dir = tempfile::tempdir().expect("tempdir");
    let written = flotilla::plots::write_run_plots_as(&model, &mem, dir.path(), PlotFormat::Svg)
        .expect("svg plots");
    assert_eq!(written.len(), 4);
    for path in &written {
        assert_eq!(path.extension().and_then(|e| e.to_str()), Some("svg"));
        let text = std::fs::read_to_string(path).expect("svg text");
        assert!(text.starts_with("<svg"), "{}", path.display());
        // vector lines and real text, not pixels
        assert!(text.contains("<polyline"), "{}", path.display());
        assert!(text.contains("<text"), "{}", path.display());
    }
    let fig2 = std::fs::read_to_string(&written[1]).expect("fig 2");
    assert!(fig2.contains("Fig. 2"), "the title is text in the SVG");
    no_partial_files(dir.path());
}

/// The figures need no installed font: the shipped one draws every glyph, with fontconfig
/// pointed at an empty configuration and no font folders to find.
#[test]
fn plots_need_no_system_fonts() {
    let dir = tempfile::tempdir().expect("tempdir");
    let conf = dir.path().join("empty-fonts.conf");
    std::fs::write(
        &conf,
        "<?xml version=\"1.0\"?>\n<!DOCTYPE fontconfig SYSTEM \"fonts.dtd\">\n<fontconfig></fontconfig>\n",
    )
    .expect("conf");
    let plots = dir.path().join("plots");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_flotilla"))
        .arg("run")
        .arg(crate::scenario("paper_circle.toml"))
        .args(["--duration", "20", "--quiet", "--out"])
        .arg(dir.path().join("out"))
        .arg("--plots")
        .arg(&plots)
        .env("FONTCONFIG_FILE", &conf)
        .env("FONTCONFIG_PATH", dir.path())
        .env("XDG_DATA_HOME", dir.path())
        .env("XDG_DATA_DIRS", dir.path())
        .env("HOME", dir.path())
        .output()
        .expect("flotilla runs");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let blank = blank_png_len(dir.path());
    for name in [FIGURE1_FILE, FIGURE2_FILE, FIGURE3_FILE, PARAMETERS_FILE] {
        assert_figure(&plots.join(name), blank);
    }
}

#[test]
fn an_unwritable_plots_folder_is_refused_before_the_run() {
    let dir = tempfile::tempdir().expect("tempdir");
    let file = dir.path().join("a-file");
    std::fs::write(&file, b"x").expect("file");
    let t0 = std::time::Instant::now();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_flotilla"))
        .arg("run")
        .arg(crate::scenario("paper_circle.toml"))
        .args(["--quiet", "--out"])
        .arg(dir.path().join("out"))
        .arg("--plots")
        .arg(file.join("plots"))
        .output()
        .expect("flotilla runs");
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("--plots"), "{stderr}");
    // refused before the 600 s run, which takes about a second on the ideal plant
    assert!(
        !dir.path().join("out/trajectory.csv").exists(),
        "the run went ahead: {stderr} after {:?}",
        t0.elapsed()
    );
}

#[test]
fn a_negative_duration_gets_the_projects_own_message() {
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_flotilla"))
        .args(["check"])
        .arg(crate::scenario("paper_circle.toml"))
        .output()
        .expect("flotilla runs");
    assert!(o.status.success());
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_flotilla"))
        .arg("run")
        .arg(crate::scenario("paper_circle.toml"))
        .args(["--duration", "-1", "--quiet"])
        .output()
        .expect("flotilla runs");
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(!stderr.contains("use '-- -1'"), "{stderr}");
    assert!(stderr.contains("duration"), "{stderr}");
}
