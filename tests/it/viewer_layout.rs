//! What a user sees in a recording, read back from the `.rrd`: the world drawn y up, a view that
//! fits every logged position, labels that never sit on each other, and in `compare` the
//! physics robots on top in colour with the ideal ghosts as grey outlines under them.

use std::collections::BTreeMap;
use std::path::Path;

use flotilla::app::{CompareOptions, compare};
use flotilla::sim::{self, PlantKind, RunOptions};
use flotilla::viewer::{Layout, Sink, Viewer};
use flotilla::{Model, Overrides};
use rerun::external::re_log_encoding::DecoderApp;
use rerun::external::re_sdk_types::blueprint::archetypes::{
    ViewBlueprint, ViewContents, VisualBounds2D,
};
use rerun::external::re_sdk_types::blueprint::components as bp;
use rerun::log::{Chunk, LogMsg};
use rerun::{Arrows2D, LineStrips2D, Points2D, Transform3D, components as c};

/// Two labels closer than this are "at one position", m.
const SAME_PLACE_M: f64 = 1e-3;

/// Scenario `name` for `duration` s at the ideal step `dt` (`None`: the scenario's own).
fn load(name: &str, duration: f64, dt: impl Into<Option<f64>>) -> Model {
    flotilla::scenario::load(
        &crate::scenario(name),
        Overrides {
            duration_secs: Some(duration),
            dt_secs: dt.into(),
            dt_is_physics: false,
            ..Default::default()
        },
    )
    .expect("asset scenario loads")
}

/// The chunks of a recording file: `(is_blueprint, chunk)`.
fn chunks(path: &Path) -> anyhow::Result<Vec<(bool, Chunk)>> {
    let reader = std::io::BufReader::new(std::fs::File::open(path)?);
    let mut out = Vec::new();
    for msg in DecoderApp::decode_eager(reader)? {
        if let LogMsg::ArrowMsg(store_id, arrow_msg) = msg? {
            out.push((store_id.is_blueprint(), Chunk::from_arrow_msg(&arrow_msg)?));
        }
    }
    Ok(out)
}

fn entity(chunk: &Chunk) -> String {
    chunk
        .entity_path()
        .to_string()
        .trim_start_matches('/')
        .to_string()
}

/// `(sim_time in ns, or None for static and blueprint data, values)` of every row of `chunk`
/// holding component `C` under `id`.
fn rows<C: rerun::Component + Clone>(
    chunk: &Chunk,
    id: rerun::ComponentIdentifier,
) -> Vec<(Option<i64>, Vec<C>)> {
    let values: Vec<Vec<C>> = chunk
        .iter_component::<C>(id)
        .map(|batch| batch.to_vec())
        .collect();
    let sim_time = rerun::TimelineName::from("sim_time");
    // static data, and blueprint data (on its own timeline), hold for every sample
    if chunk.is_static() || !chunk.timelines().contains_key(&sim_time) {
        return values.into_iter().map(|v| (None, v)).collect();
    }
    let times: Vec<i64> = chunk
        .iter_component_indices(sim_time, id)
        .map(|(t, _)| t.as_i64())
        .collect();
    times.into_iter().map(Some).zip(values).collect()
}

fn xy(p: &c::Position2D) -> (f64, f64) {
    (f64::from(p.x()), f64::from(p.y()))
}

/// Every position logged under `world/` (points, strip vertices, arrow origins), world frame.
fn world_positions(chunks: &[(bool, Chunk)]) -> Vec<(String, (f64, f64))> {
    let mut out = Vec::new();
    for (_, ch) in chunks
        .iter()
        .filter(|(bp, ch)| !bp && entity(ch).starts_with("world/"))
    {
        let e = entity(ch);
        for (_, ps) in rows::<c::Position2D>(ch, Points2D::descriptor_positions().component) {
            out.extend(ps.iter().map(|p| (e.clone(), xy(p))));
        }
        for (_, ps) in rows::<c::Position2D>(ch, Arrows2D::descriptor_origins().component) {
            out.extend(ps.iter().map(|p| (e.clone(), xy(p))));
        }
        for (_, strips) in rows::<c::LineStrip2D>(ch, LineStrips2D::descriptor_strips().component) {
            for s in strips {
                out.extend(
                    s.0.iter()
                        .map(|v| (e.clone(), (f64::from(v.x()), f64::from(v.y())))),
                );
            }
        }
    }
    out
}

/// The 2-D view of the blueprint.
struct WorldView {
    origin: String,
    contents: Vec<String>,
    /// Visual bounds in the view's (flipped) frame.
    x: [f64; 2],
    y: [f64; 2],
}

fn world_view(chunks: &[(bool, Chunk)]) -> anyhow::Result<WorldView> {
    let blueprint: Vec<&Chunk> = chunks.iter().filter(|(b, _)| *b).map(|(_, c)| c).collect();
    let mut views: BTreeMap<String, (String, String)> = BTreeMap::new();
    for ch in &blueprint {
        let classes =
            rows::<bp::ViewClass>(ch, ViewBlueprint::descriptor_class_identifier().component);
        let origins =
            rows::<bp::ViewOrigin>(ch, ViewBlueprint::descriptor_space_origin().component);
        if let (Some((_, class)), Some((_, origin))) = (classes.first(), origins.first()) {
            views.insert(
                entity(ch),
                (class[0].0.to_string(), origin[0].0.to_string()),
            );
        }
    }
    let (path, (_, origin)) = views
        .iter()
        .find(|(_, (class, _))| class == "2D")
        .ok_or_else(|| anyhow::anyhow!("no 2-D view in the blueprint: {views:?}"))?;
    let mut contents = Vec::new();
    let mut range = None;
    for ch in &blueprint {
        let e = entity(ch);
        if e == format!("{path}/ViewContents") {
            for (_, q) in
                rows::<bp::QueryExpression>(ch, ViewContents::descriptor_query().component)
            {
                contents.extend(q.iter().map(|q| q.0.to_string()));
            }
        }
        if e == format!("{path}/VisualBounds2D") {
            for (_, r) in
                rows::<bp::VisualBounds2D>(ch, VisualBounds2D::descriptor_range().component)
            {
                range = r.first().map(|r| (r.0.x_range.0, r.0.y_range.0));
            }
        }
    }
    let (x, y) = range.ok_or_else(|| anyhow::anyhow!("the 2-D view has no visual bounds"))?;
    Ok(WorldView {
        origin: origin.clone(),
        contents,
        x,
        y,
    })
}

/// A saved recording of `model` run on `plant`.
fn recorded(model: &Model, plant: PlantKind) -> anyhow::Result<Vec<(bool, Chunk)>> {
    let dir = tempfile::tempdir()?;
    let path = dir.path().join("run.rrd");
    let viewer = Viewer::new(Sink::Save(path.clone()), &Layout::run(model))?;
    {
        let mut obs = viewer.observer(model, "", false);
        let r = sim::run(model, plant, &mut [&mut obs], RunOptions::default());
        anyhow::ensure!(r.error.is_none(), "the run stopped: {:?}", r.error);
    }
    viewer.finish()?;
    chunks(&path)
}

/// A saved recording of `compare` on `model`, logged as `flotilla compare` logs it.
fn recorded_compare(model: &Model) -> anyhow::Result<Vec<(bool, Chunk)>> {
    let dir = tempfile::tempdir()?;
    let path = dir.path().join("compare.rrd");
    let viewer = Viewer::new(Sink::Save(path.clone()), &Layout::compare(model))?;
    let mut opts = CompareOptions::default();
    opts.observers.push((
        PlantKind::Ideal,
        Box::new(viewer.observer(model, "ideal", true)),
    ));
    opts.observers.push((
        PlantKind::Physics,
        Box::new(viewer.observer(model, "physics", false)),
    ));
    let c = compare(model, opts)?;
    for &(t, i, dp, _) in &c.rows {
        viewer.log_deviation(t, i, dp);
    }
    viewer.finish()?;
    chunks(&path)
}

#[test]
fn the_world_is_drawn_y_up_from_its_root() -> anyhow::Result<()> {
    let model = load("paper_circle.toml", 5.0, 0.01);
    let chunks = recorded(&model, PlantKind::Ideal)?;
    let scale: Vec<c::Scale3D> = chunks
        .iter()
        .filter(|(b, ch)| !b && entity(ch) == "world" && ch.is_static())
        .flat_map(|(_, ch)| rows::<c::Scale3D>(ch, Transform3D::descriptor_scale().component))
        .flat_map(|(_, v)| v)
        .collect();
    assert_eq!(scale.len(), 1, "one static flip on `world`");
    assert_eq!(scale[0].0.0, [1.0, -1.0, 1.0]);
    // the view's origin is above `world`, so the flip applies to everything drawn
    let WorldView {
        origin, contents, ..
    } = world_view(&chunks)?;
    assert_eq!(origin, "/");
    assert_eq!(contents, ["+ /world/**"]);
    // and nothing is logged beside `world` that the view would show unflipped
    assert!(
        world_positions(&chunks)
            .iter()
            .all(|(e, _)| e.starts_with("world/"))
    );
    Ok(())
}

/// Every logged position lies inside the world view's bounds (mapped through the flip).
fn assert_view_covers(chunks: &[(bool, Chunk)], what: &str) -> anyhow::Result<()> {
    let WorldView { x, y, .. } = world_view(chunks)?;
    let positions = world_positions(chunks);
    assert!(
        positions.len() > 100,
        "{what}: {} positions",
        positions.len()
    );
    for (e, (px, py)) in positions {
        let (vx, vy) = (px, -py);
        assert!(
            (x[0]..=x[1]).contains(&vx) && (y[0]..=y[1]).contains(&vy),
            "{what}: {e} at ({px}, {py}) is outside the view x {x:?}, y (flipped) {y:?}"
        );
    }
    Ok(())
}

#[test]
fn the_world_view_fits_every_logged_position() -> anyhow::Result<()> {
    // the whole 600 s circle of the paper, and the square through the wall gap
    let paper = load("paper_circle.toml", 600.0, 0.01);
    assert_view_covers(&recorded(&paper, PlantKind::Ideal)?, "paper_circle")?;
    let course = load("obstacle_course.toml", 60.0, None);
    assert_view_covers(&recorded(&course, PlantKind::Ideal)?, "obstacle_course")?;
    // and not needlessly wide: the virtual leaders' circles (radii 1 and 1.3 m) span at least
    // 60% of it, the rest being one robot and one edge length around them and a 5% margin
    let WorldView { x, y, .. } = world_view(&recorded(&paper, PlantKind::Ideal)?)?;
    let widest = (x[1] - x[0]).max(y[1] - y[0]);
    assert!(2.6 / widest > 0.6, "{x:?} {y:?}");
    Ok(())
}

/// `(time, position)` of every label shown: static ones at every time, temporal ones from
/// their time on until the entity's next value.
fn label_positions(chunks: &[(bool, Chunk)]) -> Vec<(Option<i64>, String, (f64, f64))> {
    let mut out = Vec::new();
    for (_, ch) in chunks
        .iter()
        .filter(|(b, ch)| !b && entity(ch).starts_with("world"))
    {
        let e = entity(ch);
        let labels = rows::<c::Text>(ch, Points2D::descriptor_labels().component);
        let points = rows::<c::Position2D>(ch, Points2D::descriptor_positions().component);
        for ((t, ls), (_, ps)) in labels.iter().zip(&points) {
            for (_, p) in ls.iter().zip(ps) {
                out.push((*t, e.clone(), xy(p)));
            }
        }
        let labels = rows::<c::Text>(ch, LineStrips2D::descriptor_labels().component);
        let strips = rows::<c::LineStrip2D>(ch, LineStrips2D::descriptor_strips().component);
        for ((t, ls), (_, ss)) in labels.iter().zip(&strips) {
            for (_, s) in ls.iter().zip(ss) {
                // a strip's label sits at the middle of its bounding box
                let (xs, ys): (Vec<f64>, Vec<f64>) =
                    s.0.iter()
                        .map(|v| (f64::from(v.x()), f64::from(v.y())))
                        .unzip();
                let mid = |v: &[f64]| {
                    (v.iter().copied().fold(f64::INFINITY, f64::min)
                        + v.iter().copied().fold(f64::NEG_INFINITY, f64::max))
                        / 2.0
                };
                out.push((*t, e.clone(), (mid(&xs), mid(&ys))));
            }
        }
    }
    out
}

fn assert_labels_apart(chunks: &[(bool, Chunk)], what: &str) {
    let labels = label_positions(chunks);
    assert!(!labels.is_empty(), "{what}: no labels at all");
    let statics: Vec<_> = labels.iter().filter(|l| l.0.is_none()).collect();
    let mut times: Vec<i64> = labels.iter().filter_map(|l| l.0).collect();
    times.sort_unstable();
    times.dedup();
    for t in times {
        let shown: Vec<_> = statics
            .iter()
            .copied()
            .chain(labels.iter().filter(|l| l.0 == Some(t)))
            .collect();
        for (a, la) in shown.iter().enumerate() {
            for lb in &shown[a + 1..] {
                let d = ((la.2.0 - lb.2.0).powi(2) + (la.2.1 - lb.2.1).powi(2)).sqrt();
                assert!(
                    d > SAME_PLACE_M,
                    "{what}: at t = {} s the labels of {} and {} are {d} m apart",
                    t as f64 * 1e-9,
                    la.1,
                    lb.1
                );
            }
        }
    }
}

#[test]
fn no_two_labels_sit_at_one_position() -> anyhow::Result<()> {
    let paper = load("paper_circle.toml", 120.0, 0.01);
    assert_labels_apart(&recorded(&paper, PlantKind::Ideal)?, "paper_circle");
    let course = load("obstacle_course.toml", 30.0, None);
    assert_labels_apart(&recorded(&course, PlantKind::Ideal)?, "obstacle_course");
    let compare = load("paper_circle.toml", 20.0, 0.01);
    assert_labels_apart(&recorded_compare(&compare)?, "compare paper_circle");
    Ok(())
}

/// The draw order and colours logged for robot 0's shape under `prefix`, and whether it is a
/// filled disc (Points2D) or an outline (LineStrips2D) and has a label.
fn shape_style(chunks: &[(bool, Chunk)], prefix: &str) -> (f32, Vec<u32>, bool, bool) {
    let path = format!("world/{prefix}/robots/0/shape");
    let mut order = None;
    let mut colours = Vec::new();
    let (mut filled, mut labelled) = (false, false);
    for (_, ch) in chunks.iter().filter(|(b, ch)| !b && entity(ch) == path) {
        for (_, o) in rows::<c::DrawOrder>(ch, Points2D::descriptor_draw_order().component)
            .into_iter()
            .chain(rows::<c::DrawOrder>(
                ch,
                LineStrips2D::descriptor_draw_order().component,
            ))
        {
            order = o.first().map(|o| o.0.0);
        }
        for (_, cs) in rows::<c::Color>(ch, Points2D::descriptor_colors().component)
            .into_iter()
            .chain(rows::<c::Color>(
                ch,
                LineStrips2D::descriptor_colors().component,
            ))
        {
            colours.extend(cs.iter().map(|c| c.0.0));
        }
        filled |= !rows::<c::Position2D>(ch, Points2D::descriptor_positions().component).is_empty();
        labelled |= rows::<c::Text>(ch, Points2D::descriptor_labels().component)
            .iter()
            .chain(&rows::<c::Text>(
                ch,
                LineStrips2D::descriptor_labels().component,
            ))
            .any(|(_, l)| !l.is_empty());
    }
    (order.unwrap_or(f32::NAN), colours, filled, labelled)
}

#[test]
fn in_compare_the_physics_robots_are_on_top_and_the_ghosts_are_grey_outlines() -> anyhow::Result<()>
{
    let model = load("paper_circle.toml", 10.0, 0.01);
    let chunks = recorded_compare(&model)?;
    let (phys_order, phys_colours, phys_filled, phys_label) = shape_style(&chunks, "physics");
    let (ghost_order, ghost_colours, ghost_filled, ghost_label) = shape_style(&chunks, "ideal");
    assert!(phys_order > ghost_order, "{phys_order} vs {ghost_order}");
    assert!(
        phys_filled && !ghost_filled,
        "physics discs filled, ghosts outlined"
    );
    assert!(
        phys_label && !ghost_label,
        "only the physics robots carry labels"
    );
    // grey: r = g = b; coloured: not
    let grey = |c: u32| {
        let [r, g, b, _] = c.to_be_bytes();
        r == g && g == b
    };
    assert!(!ghost_colours.is_empty() && ghost_colours.iter().all(|&c| grey(c)));
    assert!(!phys_colours.is_empty() && phys_colours.iter().all(|&c| !grey(c)));
    // every other ghost entity lies under every physics entity of a robot
    let orders = |prefix: &str| -> Vec<f32> {
        chunks
            .iter()
            .filter(|(b, ch)| !b && entity(ch).starts_with(&format!("world/{prefix}/")))
            .flat_map(|(_, ch)| {
                [
                    Points2D::descriptor_draw_order().component,
                    LineStrips2D::descriptor_draw_order().component,
                    Arrows2D::descriptor_draw_order().component,
                ]
                .into_iter()
                .flat_map(|id| rows::<c::DrawOrder>(ch, id))
                .flat_map(|(_, o)| o.into_iter().map(|o| o.0.0))
                .collect::<Vec<_>>()
            })
            .collect()
    };
    let ghost_max = orders("ideal").into_iter().fold(f32::MIN, f32::max);
    let phys_min = orders("physics").into_iter().fold(f32::MAX, f32::min);
    assert!(
        ghost_max < phys_min,
        "ghost up to {ghost_max}, physics from {phys_min}"
    );
    // the compare layout has the deviation tab, a plain run's has none
    assert!(has_view(&chunks, "Plant deviation (m)"));
    let plain = recorded(&model, PlantKind::Ideal)?;
    assert!(!has_view(&plain, "Plant deviation (m)"));
    Ok(())
}

fn has_view(chunks: &[(bool, Chunk)], name: &str) -> bool {
    chunks.iter().filter(|(b, _)| *b).any(|(_, ch)| {
        rows::<c::Name>(ch, ViewBlueprint::descriptor_display_name().component)
            .iter()
            .any(|(_, n)| n.iter().any(|n| n.as_str() == name))
    })
}

#[test]
fn a_viewer_address_where_nothing_listens_fails_fast_and_the_files_are_written()
-> anyhow::Result<()> {
    let dir = tempfile::tempdir()?;
    let out = dir.path().join("out");
    // a port that was free a moment ago
    let port = std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port();
    let url = format!("rerun+http://127.0.0.1:{port}/proxy");
    let t0 = std::time::Instant::now();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_flotilla"))
        .arg("run")
        .arg(crate::scenario("paper_circle.toml"))
        .args(["--duration", "5", "--quiet", "--out"])
        .arg(&out)
        .args(["--rerun-connect", &url])
        .output()?;
    let took = t0.elapsed();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(took.as_secs_f64() < 15.0, "took {took:?}");
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains(&url), "{stderr}");
    assert!(stderr.contains("start one with `rerun`"), "{stderr}");
    assert!(out.join("trajectory.csv").is_file(), "{stderr}");
    assert!(out.join("metrics.json").is_file(), "{stderr}");
    Ok(())
}

#[test]
fn the_world_view_fits_followers_several_spacings_from_any_leader() -> anyhow::Result<()> {
    // swarm_hex: 8 of 91 robots lead; followers up to two spacings from the nearest leader
    // robot used to be cut off at the view's edge (the view was widened by one edge only)
    let hex = load("swarm_hex.toml", 60.0, None);
    assert_view_covers(&recorded(&hex, PlantKind::Ideal)?, "swarm_hex")
}

/// Runs `paper_circle` for 5 s with `args` and returns (exit code, stderr, time taken); the run's
/// files must be written whatever the viewer did.
fn run_with_viewer(args: &[&str]) -> anyhow::Result<(Option<i32>, String, f64)> {
    let dir = tempfile::tempdir()?;
    let out = dir.path().join("out");
    let t0 = std::time::Instant::now();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_flotilla"))
        .arg("run")
        .arg(crate::scenario("paper_circle.toml"))
        .args(["--duration", "5", "--quiet", "--out"])
        .arg(&out)
        .args(args)
        .output()?;
    let took = t0.elapsed().as_secs_f64();
    let stderr = String::from_utf8_lossy(&o.stderr).to_string();
    if o.status.code() != Some(2) {
        assert!(out.join("trajectory.csv").is_file(), "{stderr}");
        assert!(out.join("metrics.json").is_file(), "{stderr}");
    }
    Ok((o.status.code(), stderr, took))
}

/// A listener on a free port that accepts connections and, per connection, writes `reply`
/// (if any) and then never reads: a stopped viewer (`kill -STOP`), or a server that waits.
fn listener(reply: Option<&'static [u8]>) -> anyhow::Result<String> {
    let l = std::net::TcpListener::bind("127.0.0.1:0")?;
    let url = format!("rerun+http://{}/proxy", l.local_addr()?);
    std::thread::spawn(move || {
        let mut held = Vec::new();
        for s in l.incoming().flatten() {
            if let Some(r) = reply {
                use std::io::Write;
                let mut s = &s;
                let _ = s.write_all(r);
            }
            held.push(s);
        }
    });
    Ok(url)
}

#[test]
fn a_listener_that_never_answers_is_no_viewer_said_within_seconds() -> anyhow::Result<()> {
    let url = listener(None)?;
    let (code, stderr, took) = run_with_viewer(&["--rerun-connect", &url])?;
    assert!(took < 20.0, "took {took} s: {stderr}");
    assert_eq!(code, Some(1), "{stderr}");
    assert!(stderr.contains("does not answer"), "{stderr}");
    Ok(())
}

#[test]
fn an_http_server_is_no_viewer() -> anyhow::Result<()> {
    let url = listener(Some(
        b"HTTP/1.1 400 Bad Request\r\ncontent-length: 0\r\n\r\n",
    ))?;
    let (code, stderr, took) = run_with_viewer(&["--rerun-connect", &url])?;
    assert!(took < 20.0, "took {took} s: {stderr}");
    assert_eq!(code, Some(1), "{stderr}");
    assert!(stderr.contains("not as a Rerun viewer"), "{stderr}");
    Ok(())
}

#[test]
fn a_viewer_that_stalls_after_the_handshake_costs_a_warning_never_a_hang() -> anyhow::Result<()> {
    // answers the HTTP/2 preface with a SETTINGS frame (so it passes for a viewer), then takes
    // nothing: what a viewer stopped during the run looks like
    let url = listener(Some(&[0, 0, 0, 4, 0, 0, 0, 0, 0]))?;
    let dir = tempfile::tempdir()?;
    let rrd = dir.path().join("kept.rrd");
    let rrd_arg = rrd.to_string_lossy().to_string();
    let (code, stderr, took) =
        run_with_viewer(&["--rerun-connect", &url, "--rerun-save", &rrd_arg])?;
    // the run, the 5-s flush of what is left, and the process start
    assert!(took < 40.0, "took {took} s: {stderr}");
    assert_eq!(code, Some(0), "{stderr}");
    assert!(
        stderr.contains("the viewer did not take the whole recording"),
        "{stderr}"
    );
    // the file kept with it is complete: it reads back, robots and all
    let chunks = chunks(&rrd)?;
    assert!(
        world_positions(&chunks).len() > 10,
        "{} chunks",
        chunks.len()
    );
    Ok(())
}

#[test]
fn spawning_a_viewer_without_a_display_is_refused_at_once() -> anyhow::Result<()> {
    let t0 = std::time::Instant::now();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_flotilla"))
        .arg("run")
        .arg(crate::scenario("paper_circle.toml"))
        .args(["--duration", "1", "--quiet", "--rerun-spawn", "--out"])
        .arg(tempfile::tempdir()?.path().join("out"))
        .env_remove("DISPLAY")
        .env_remove("WAYLAND_DISPLAY")
        .output()?;
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(t0.elapsed().as_secs_f64() < 10.0, "{stderr}");
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("needs a display"), "{stderr}");
    assert!(stderr.contains("--rerun-save"), "{stderr}");
    Ok(())
}
