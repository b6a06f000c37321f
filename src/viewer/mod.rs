//! Rerun logging of runs: the world in 2-D and the paper's error signals as time series, on one
//! timeline of simulated seconds (`sim_time`).
//!
//! A [`Viewer`] owns one recording (application id `flotilla`) sent to a [`Sink`]; each run that
//! should appear in it gets a [`RerunObserver`] from [`Viewer::observer`]. The observer only
//! reads the [`Snapshot`](crate::sim::Snapshot)s it is shown, so a run gives the same numbers to the bit with or
//! without it.
//!
//! # Entity paths
//!
//! `{p}` below is `/<prefix>` for a non-empty prefix and nothing for an empty one; with
//! `flotilla compare` the physics plant is e.g. `world/physics/...` and the ideal plant, drawn as a
//! grey outline (a ghost, drawn under the physics robots), `world/ideal/...`.
//!
//! The world is drawn y up, as in the paper's Fig. 1: a `Transform3D` on `world` scales y by
//! −1 for everything below it (see `blueprint`).
//!
//! | path | archetype | what |
//! |------|-----------|------|
//! | `world` | Transform3D | scale `(1, −1, 1)`: y up in Rerun's y-down 2-D view, static |
//! | `world/obstacles/<k>` | Points2D (discs) / LineStrips2D | obstacle `k`'s shape, static |
//! | `world/reference/<k>` | LineStrips2D | virtual leader `k`'s path over the run, static |
//! | `world{p}/robots/<i>/shape` | Points2D (disc, filled) / LineStrips2D (box, capsule, polygon, and a ghost's disc) | robot `i`'s collision shape at its pose, labelled `i` (ghosts: no label) |
//! | `world{p}/robots/<i>/heading` | Arrows2D | unicycles: heading `h(ψ)`; point masses: velocity × 1 s |
//! | `world{p}/robots/<i>/trail` | LineStrips2D | the last positions (bounded ring buffer) |
//! | `world{p}/robots/<i>/force` | Arrows2D | unicycles: `F_R`, `F_L` along `h` at the wheel contacts `P ∓ b n`; point masses: `τ`; [`FORCE_SCALE`] m per N |
//! | `world{p}/leaders/<k>/marker`, `.../heading` | Points2D, Arrows2D | virtual leader `k`, in the colour of the robot that tracks it |
//! | `world{p}/graph` | LineStrips2D | the graph's edges, green (`|‖p_i − p_j‖ − d_ij|` = 0) to red (≥ ¼ `d_ij`) |
//! | `world{p}/contacts` | Points2D | physics plant: contact points touching at the last step, red |
//! | `plots/tracking_error{p}/<k>` | Scalars | `|p_i − p_rk|` of the robot that tracks leader `k`, m |
//! | `plots/formation_error{p}/<i>-<j>` | Scalars | `|‖p_i − p_j‖ − d_ij|` per edge, m |
//! | `plots/formation_error_max{p}` | Scalars | the largest over all edges, m |
//! | `plots/orientation_error{p}` | Scalars | angle between `p_{l1} − p_{l0}` and `p_r1 − p_r0`, rad (two or more leaders) |
//! | `plots/clearance{p}` | Scalars | smallest distance between robot shapes, m (two or more robots) |
//! | `plots/theta_hat{p}/<i>/<slot>`, `plots/theta_star{p}/<i>/<slot>` | Scalars | `θ̂_i` and the true `θ*_i` |
//! | `plots/control_effort{p}/<i>` | Scalars | `|τ_i|`, N (the force that acted: [`crate::sim::Snapshot::applied_force`]) |
//! | `plots/lyapunov{p}` | Scalars | `V` of (17) or (46) ([`crate::lyapunov`]) with `α` = [`LYAPUNOV_ALPHA`] |
//! | `plots/deviation/<i>` | Scalars | [`Viewer::log_deviation`]: robot `i`'s distance between two plants, m |
//! | `scenario{p}/parameters`, `scenario{p}/graph` | TextDocument | the scenario file as TOML, the edge list, static |
//!
//! Formations of more than [`BATCH_ABOVE`] robots are drawn with one archetype for all robots
//! per sample instead of one entity per robot: `world{p}/robots/discs` (Points2D) and/or
//! `world{p}/robots/outlines` (LineStrips2D), `world{p}/robots/headings`, `.../trails`,
//! `.../forces`, and `world{p}/leaders/markers`, `.../headings`. Per-robot, per-leader and
//! per-edge plots are kept only for the first [`MAX_PLOTTED`] robots or leaders and
//! [`MAX_PLOTTED_EDGES`] edges in every formation; the graph draws at most [`MAX_DRAWN_EDGES`]
//! edges.
//!
//! A default blueprint ([`blueprint::Layout`]: a 2-D view of `world` that fits the scene,
//! time-series views of `plots` over the whole run, a text view of `scenario`, the time panel on
//! `sim_time`) is sent with the recording, so a saved `.rrd` opens laid out.
//!
//! Labels never sit on each other: only robots carry labels in the world (their index, at their
//! centre; ghosts carry none) and obstacles (their name); a virtual leader and its path are
//! drawn in the colour of the robot that tracks it, and the scenario text says which robot
//! tracks which virtual leader.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use rerun::{RecordingStream, RecordingStreamBuilder};

pub(crate) mod blueprint;
pub(crate) mod live;
mod observer;

pub use blueprint::{Bounds, Layout};
pub use observer::RerunObserver;

use crate::scenario::Model;

/// Rerun application id of every recording.
pub const APP_ID: &str = "flotilla";
/// Name of the timeline of simulated seconds.
pub const TIMELINE: &str = "sim_time";
/// Above this many robots, one archetype holds all robots of a sample.
pub const BATCH_ABOVE: usize = 200;
/// Per-robot (and per-leader) plots are logged for the first this many.
pub const MAX_PLOTTED: usize = 16;
/// Per-edge formation-error plots are logged for the first this many edges.
pub const MAX_PLOTTED_EDGES: usize = 32;
/// The graph drawn in the world shows at most this many edges (the first ones).
pub const MAX_DRAWN_EDGES: usize = 5000;
/// Length of force arrows, m per N.
pub const FORCE_SCALE: f64 = 0.01;
/// `α` of the logged Lyapunov function. Any `α > 0` gives a valid candidate; 1 weighs the
/// potential terms like the kinetic and estimate terms, so none of them hides the others.
pub const LYAPUNOV_ALPHA: f64 = 1.0;
/// How long [`Viewer::new`] waits for a viewer to accept a connection before it says none
/// listens.
pub const CONNECT_TIMEOUT: Duration = Duration::from_secs(3);
/// How long [`Viewer::finish`] waits for a viewer to take the rest of a live recording.
pub const LIVE_FLUSH_TIMEOUT: Duration = Duration::from_secs(5);
/// How long [`Sink::Spawn`] waits for the viewer it started to answer.
pub const SPAWN_TIMEOUT: Duration = Duration::from_secs(20);

/// How to start a viewer, for messages.
const START_A_VIEWER: &str = "start one with `rerun` (it listens on 127.0.0.1:9876; install it with `pip install rerun-sdk==0.36.3` or `cargo install rerun-cli --version 0.36.3 --locked`), or use --rerun-spawn, or --rerun-save FILE.rrd to open later";

/// Where the recording goes.
#[derive(Debug, Clone, PartialEq, Eq)]
#[non_exhaustive]
pub enum Sink {
    /// Write an `.rrd` file.
    Save(PathBuf),
    /// Start a Rerun viewer (`rerun` on `PATH`) and stream to it. If a viewer already listens on
    /// the default port, stream to that one. Refused at once where no viewer can show (Linux
    /// without `DISPLAY` or `WAYLAND_DISPLAY`); a viewer that does not come up within
    /// [`SPAWN_TIMEOUT`] is [`ViewerError::NotListening`].
    Spawn,
    /// Stream to a running viewer at this gRPC URL (`rerun+http://host:port/proxy`); a bare
    /// `host:port` is accepted too. Nothing there that answers as a Rerun viewer within
    /// [`CONNECT_TIMEOUT`] is [`ViewerError::NotListening`].
    Connect(String),
    /// Stream to a running viewer (as [`Sink::Connect`]) and write the same recording to a file.
    ConnectAndSave {
        /// The viewer's URL.
        url: String,
        /// The `.rrd` file.
        path: PathBuf,
    },
}

/// Why the recording could not be made.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ViewerError {
    /// [`Sink::Spawn`] found no viewer executable.
    #[error(
        "no Rerun viewer to spawn: the `rerun` executable is not on PATH. Install the viewer that matches this build with `pip install rerun-sdk==0.36.3` or `cargo install rerun-cli --version 0.36.3 --locked`, or save a recording file instead and open it later"
    )]
    NoViewer {
        /// Rerun's own message.
        #[source]
        source: rerun::RecordingStreamError,
    },
    /// The viewer could not be started.
    #[error("cannot start the Rerun viewer: {source}")]
    Spawn {
        /// Rerun's error.
        #[source]
        source: rerun::RecordingStreamError,
    },
    /// The recording file could not be created.
    #[error("cannot create the Rerun recording {}: {source}", path.display())]
    Save {
        /// The file.
        path: PathBuf,
        /// Rerun's error.
        #[source]
        source: rerun::RecordingStreamError,
    },
    /// Nothing answers as a Rerun viewer at the address of a [`Sink::Connect`] (nothing
    /// listens, a listener that never answers such as a stopped viewer, or a server of another
    /// kind), or a spawned viewer did not come up.
    #[error("no Rerun viewer answers at {url} ({reason}); {START_A_VIEWER}")]
    NotListening {
        /// The URL as used.
        url: String,
        /// What the connection attempt met.
        reason: String,
    },
    /// [`Sink::Spawn`] on a machine where no viewer window can open.
    #[error(
        "--rerun-spawn needs a display to show the viewer, and neither DISPLAY nor WAYLAND_DISPLAY is set: use --rerun-save FILE.rrd and open the file where a display is, or --rerun-connect URL to a viewer running elsewhere"
    )]
    NoDisplay,
    /// The viewer's thread could not be started.
    #[error("cannot start the thread that streams to the viewer: {0}")]
    Thread(std::io::Error),
    /// The URL was refused.
    #[error("cannot stream to the Rerun viewer at {url}: {source}")]
    Connect {
        /// The URL as used.
        url: String,
        /// Rerun's error.
        #[source]
        source: rerun::RecordingStreamError,
    },
    /// A live viewer did not take the whole recording within [`LIVE_FLUSH_TIMEOUT`] (it went
    /// away, was stopped, or fell behind and messages were dropped). The run is unaffected.
    #[error("the viewer did not take the whole recording: {0}")]
    Live(String),
    /// Data could not be logged.
    #[error("cannot log to the Rerun recording: {0}")]
    Log(#[from] rerun::RecordingStreamError),
    /// The recording file could not take everything logged.
    #[error("cannot flush the Rerun recording: {0}")]
    Flush(#[from] rerun::sink::SinkFlushError),
}

/// A Rerun recording of one or more runs.
pub struct Viewer {
    rec: RecordingStream,
    /// The live stream's health, when the recording goes to a viewer.
    live: Option<Arc<live::Health>>,
}

impl std::fmt::Debug for Viewer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Viewer")
            .field("live", &self.live.is_some())
            .finish_non_exhaustive()
    }
}

fn builder() -> RecordingStreamBuilder {
    // an explicit sink was asked for: the RERUN=off environment variable does not apply
    RecordingStreamBuilder::new(APP_ID).enabled(true)
}

/// `rerun+http://host:port/proxy` from a full URL or a bare `host:port`.
fn connect_url(s: &str) -> String {
    if s.contains("://") {
        s.to_string()
    } else {
        format!("rerun+http://{}/proxy", s.trim_end_matches('/'))
    }
}

/// `host:port` of a viewer URL (`scheme://host:port/path`).
fn authority(url: &str) -> &str {
    let rest = url.split_once("://").map_or(url, |(_, r)| r);
    rest.split('/').next().unwrap_or(rest)
}

/// Checks that a Rerun viewer answers at `url`'s address within `timeout` (see
/// [`live::probe`]): Rerun's gRPC client would otherwise buffer and retry for as long as the
/// run lasts.
fn probe(url: &str, timeout: Duration) -> Result<(), ViewerError> {
    live::probe(authority(url), timeout).map_err(|f| ViewerError::NotListening {
        url: url.to_string(),
        reason: f.to_string(),
    })
}

/// Whether a viewer window can open here: on Linux (and other X11/Wayland systems) only with
/// `DISPLAY` or `WAYLAND_DISPLAY` set.
fn has_display() -> bool {
    if cfg!(any(target_os = "macos", target_os = "windows")) {
        return true;
    }
    ["DISPLAY", "WAYLAND_DISPLAY"]
        .iter()
        .any(|v| std::env::var_os(v).is_some_and(|s| !s.is_empty()))
}

/// Starts a viewer (or finds one on the default port) and waits until it answers.
fn spawn_viewer() -> Result<String, ViewerError> {
    if !has_display() {
        return Err(ViewerError::NoDisplay);
    }
    let opts = rerun::SpawnOptions::default();
    let port = rerun::spawn(&opts)
        .map_err(|e| spawn_error(rerun::RecordingStreamError::SpawnViewer(e)))?
        .port;
    let url = format!("rerun+http://127.0.0.1:{port}/proxy");
    let deadline = std::time::Instant::now() + SPAWN_TIMEOUT;
    loop {
        match probe(&url, Duration::from_secs(1)) {
            Ok(()) => return Ok(url),
            Err(ViewerError::NotListening { reason, .. })
                if std::time::Instant::now() >= deadline =>
            {
                return Err(ViewerError::NotListening {
                    url,
                    reason: format!(
                        "the viewer started by --rerun-spawn did not answer within {} s: {reason}",
                        SPAWN_TIMEOUT.as_secs()
                    ),
                });
            }
            Err(_) => std::thread::sleep(Duration::from_millis(200)),
        }
    }
}

/// A gRPC sink to `url` behind the non-blocking [`live::LiveSink`].
fn live_sink(url: &str) -> Result<(live::LiveSink, Arc<live::Health>), ViewerError> {
    let connect = |source| ViewerError::Connect {
        url: url.to_string(),
        source,
    };
    let rerun::external::re_uri::RedapUri::Proxy(uri) = url
        .parse()
        .map_err(|e| connect(rerun::RecordingStreamError::from(e)))?
    else {
        return Err(connect(rerun::RecordingStreamError::NotAProxyEndpoint));
    };
    live::LiveSink::new(rerun::sink::GrpcSink::new(uri)).map_err(ViewerError::Thread)
}

fn spawn_error(e: rerun::RecordingStreamError) -> ViewerError {
    use rerun::{RecordingStreamError as E, SpawnError as S};
    match e {
        E::SpawnViewer(S::ExecutableNotFoundInPath { .. } | S::ExecutableNotFound { .. }) => {
            ViewerError::NoViewer { source: e }
        }
        _ => ViewerError::Spawn { source: e },
    }
}

impl Viewer {
    /// Opens a recording on `sink` and sends it the blueprint of `layout`
    /// ([`Layout::run`] or [`Layout::compare`] of the scenario).
    pub fn new(sink: Sink, layout: &Layout) -> Result<Self, ViewerError> {
        let save_err = |path: &PathBuf, source| ViewerError::Save {
            path: path.clone(),
            source,
        };
        let (rec, live) = match sink {
            Sink::Save(path) => (
                builder()
                    .save(&path)
                    .map_err(|source| save_err(&path, source))?,
                None,
            ),
            Sink::Spawn => {
                let url = spawn_viewer()?;
                let (sink, health) = live_sink(&url)?;
                let rec = builder().buffered()?;
                rec.set_sink(Box::new(sink));
                (rec, Some(health))
            }
            Sink::Connect(url) => {
                let url = connect_url(&url);
                probe(&url, CONNECT_TIMEOUT)?;
                let (sink, health) = live_sink(&url)?;
                let rec = builder().buffered()?;
                rec.set_sink(Box::new(sink));
                (rec, Some(health))
            }
            Sink::ConnectAndSave { url, path } => {
                let url = connect_url(&url);
                probe(&url, CONNECT_TIMEOUT)?;
                let file =
                    rerun::sink::FileSink::new(&path).map_err(|e| save_err(&path, e.into()))?;
                let (sink, health) = live_sink(&url)?;
                let rec = builder().buffered()?;
                let sinks: Vec<Box<dyn rerun::sink::LogSink>> =
                    vec![Box::new(file), Box::new(sink)];
                rec.set_sinks(sinks);
                (rec, Some(health))
            }
        };
        // only simulated time matters; wall-clock log time would only clutter the timelines
        rec.set_log_time_enabled(false);
        blueprint::send(&rec, layout)?;
        Ok(Self { rec, live })
    }

    /// True when the recording streams to a viewer (spawned or connected), with or without a
    /// file.
    pub fn is_live(&self) -> bool {
        self.live.is_some()
    }

    /// The underlying Rerun stream (to log more).
    pub fn recording(&self) -> &RecordingStream {
        &self.rec
    }

    /// An observer that logs a run of `model` into this recording, under `world{/prefix}` and
    /// `plots/<quantity>{/prefix}` (see the module doc). `ghost` draws the robots as grey
    /// outlines under the others, for a second plant drawn with the first. Logs the static
    /// scene (the y flip, obstacles, reference paths, scenario text) now.
    ///
    /// The observer holds a weak handle: once [`Self::finish`] has run, it logs nothing.
    pub fn observer(&self, model: &Model, prefix: &str, ghost: bool) -> RerunObserver {
        RerunObserver::new(self.rec.clone_weak(), model, prefix, ghost)
    }

    /// Logs robot `robot`'s deviation between two plants at `t` (s) under
    /// `plots/deviation/<robot>`. Rerun only fails here on malformed data, which this cannot
    /// produce; a failing sink shows up in [`Self::finish`].
    pub fn log_deviation(&self, t: f64, robot: usize, deviation_m: f64) {
        self.rec.set_duration_secs(TIMELINE, t);
        let _ = self.rec.log(
            format!("plots/deviation/{robot}"),
            &rerun::Scalars::single(deviation_m),
        );
    }

    /// Flushes everything to the sink and closes the recording (an `.rrd` gets its footer). A
    /// live viewer gets [`LIVE_FLUSH_TIMEOUT`] to take what is left: a viewer that went away,
    /// stopped or fell behind costs an error here ([`ViewerError::Flush`]), never a hang; the
    /// file of [`Sink::ConnectAndSave`] is complete either way, and its own failure is reported
    /// first.
    pub fn finish(self) -> Result<(), ViewerError> {
        let flushed = if self.live.is_some() {
            self.rec.flush_with_timeout(LIVE_FLUSH_TIMEOUT)
        } else {
            self.rec.flush_blocking()
        };
        // the file sink (if any) is dropped here, which writes its footer; the live sink's
        // thread is left to end on its own
        self.rec.disconnect();
        drop(self.rec);
        match (flushed, self.live.and_then(|h| h.failure())) {
            (Ok(()), _) => Ok(()),
            // the viewer did not take everything: said as such, whatever the file did
            (Err(_), Some(why)) => Err(ViewerError::Live(why)),
            (Err(e), None) => Err(ViewerError::Flush(e)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Viewers and their errors can move to worker threads.
    #[test]
    fn viewer_is_send() {
        fn send<T: Send>() {}
        send::<RerunObserver>();
        send::<Viewer>();
        send::<ViewerError>();
    }

    #[test]
    fn bare_host_port_becomes_a_proxy_url() {
        assert_eq!(
            connect_url("127.0.0.1:9876"),
            "rerun+http://127.0.0.1:9876/proxy"
        );
        assert_eq!(
            connect_url("rerun+http://h:1/proxy"),
            "rerun+http://h:1/proxy"
        );
        assert_eq!(
            authority("rerun+http://127.0.0.1:9876/proxy"),
            "127.0.0.1:9876"
        );
        assert_eq!(authority("h:1"), "h:1");
    }

    #[test]
    fn nothing_listening_is_said_quickly_with_the_address_and_what_to_do() {
        // a port that was just free: bind, read the port, close
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .and_then(|l| l.local_addr())
            .map(|a| a.port())
            .unwrap_or(9);
        let url = format!("rerun+http://127.0.0.1:{port}/proxy");
        let t0 = std::time::Instant::now();
        let e = probe(&url, CONNECT_TIMEOUT).expect_err("nothing listens");
        assert!(t0.elapsed() < CONNECT_TIMEOUT + Duration::from_secs(1));
        let msg = e.to_string();
        assert!(msg.contains(&url), "{msg}");
        assert!(msg.contains("start one with `rerun`"), "{msg}");
        let e = probe(
            "rerun+http://no-such-host.invalid:9876/proxy",
            CONNECT_TIMEOUT,
        )
        .expect_err("no such host");
        assert!(e.to_string().contains("cannot resolve"), "{e}");
    }

    #[test]
    fn a_missing_viewer_says_how_to_get_one() {
        let e = spawn_error(rerun::RecordingStreamError::SpawnViewer(
            rerun::SpawnError::ExecutableNotFoundInPath {
                message: "tips".into(),
                executable_name: "rerun".into(),
                search_path: "/usr/bin".into(),
            },
        ));
        assert!(matches!(e, ViewerError::NoViewer { .. }));
        let msg = e.to_string();
        assert!(msg.contains("pip install rerun-sdk==0.36.3"), "{msg}");
        assert!(
            msg.contains("cargo install rerun-cli --version 0.36.3 --locked"),
            "{msg}"
        );
    }
}
