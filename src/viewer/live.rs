//! Streaming to a live viewer without ever blocking the run.
//!
//! Rerun's gRPC sink applies backpressure: `send` blocks while the viewer does not take data, and
//! a viewer that is stopped (`kill -STOP`), a listener that accepts and never reads, or a viewer
//! that died after it was spawned would hold the whole simulation until it is killed. Here the
//! gRPC sink runs on a thread of its own behind a bounded queue:
//!
//! ```text
//! run ──log──▶ Rerun's batcher ──send──▶ LiveSink ──try_send──▶ queue ──▶ worker: GrpcSink::send
//!                                          │ queue full: the message is dropped and counted
//! finish ──flush(timeout)──────────────────┘ waits for the worker at most `timeout`
//! ```
//!
//! so the run never waits for the viewer, and the end of the run waits at most the flush's
//! timeout. What was dropped is counted and reported ([`Health`]). Before any of that, [`probe`]
//! checks that the address answers like a Rerun viewer (an HTTP/2 server: Rerun's viewer speaks
//! gRPC), so that a stopped viewer or a server of another kind is said at once.

use std::io::{Read, Write};
use std::net::{TcpStream, ToSocketAddrs};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc::{self, Receiver, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use rerun::log::LogMsg;
use rerun::sink::{LogSink, SinkFlushError};

/// Messages the queue to the viewer holds before new ones are dropped. Rerun batches what is
/// logged into chunks of a few milliseconds of the run, so this is several seconds of a run
/// that a viewer may lag behind before anything is lost.
const QUEUE_MESSAGES: usize = 4096;

/// The longest any flush of a [`LiveSink`] waits, whatever timeout it is given.
pub const MAX_FLUSH_WAIT: Duration = Duration::from_secs(10);

/// What happened to a live stream: how many messages the viewer could not take in time.
#[derive(Debug, Default)]
pub struct Health {
    dropped: AtomicUsize,
    failure: Mutex<Option<String>>,
}

impl Health {
    /// Messages dropped because the viewer did not take them in time.
    pub fn dropped(&self) -> usize {
        self.dropped.load(Ordering::Relaxed)
    }

    /// The first failure the sink reported (a flush that failed or timed out).
    pub fn failure(&self) -> Option<String> {
        self.failure.lock().ok().and_then(|f| f.clone())
    }

    fn fail(&self, why: String) {
        if let Ok(mut f) = self.failure.lock()
            && f.is_none()
        {
            *f = Some(why);
        }
    }
}

enum Job {
    Log(LogMsg),
    Flush(Duration, mpsc::Sender<Result<(), SinkFlushError>>),
}

/// A sink that hands every message to `inner` on a thread of its own and never blocks its
/// caller: see the module doc.
pub struct LiveSink {
    tx: SyncSender<Job>,
    health: Arc<Health>,
}

impl LiveSink {
    /// Starts the worker thread that owns `inner`; the thread ends when the sink is dropped and
    /// the queue is drained (or with the process, if `inner` never returns).
    pub fn new(inner: impl LogSink) -> std::io::Result<(Self, Arc<Health>)> {
        let (tx, rx) = mpsc::sync_channel(QUEUE_MESSAGES);
        std::thread::Builder::new()
            .name("flotilla-viewer".into())
            .spawn(move || worker(inner, rx))?;
        let health = Arc::new(Health::default());
        Ok((
            Self {
                tx,
                health: Arc::clone(&health),
            },
            health,
        ))
    }
}

fn worker(inner: impl LogSink, rx: Receiver<Job>) {
    for job in rx {
        match job {
            Job::Log(m) => inner.send(m),
            Job::Flush(timeout, reply) => {
                let _ = reply.send(inner.flush_blocking(timeout));
            }
        }
    }
}

impl LogSink for LiveSink {
    fn send(&self, msg: LogMsg) {
        match self.tx.try_send(Job::Log(msg)) {
            Ok(()) => {}
            Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {
                self.health.dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    fn flush_blocking(&self, timeout: Duration) -> Result<(), SinkFlushError> {
        // a viewer that failed a flush once is not waited for again (Rerun flushes a sink it
        // swaps out, on `disconnect`, with no timeout at all)
        if let Some(why) = self.health.failure() {
            return Err(SinkFlushError::failed(why));
        }
        let timeout = timeout.min(MAX_FLUSH_WAIT);
        let deadline = Instant::now() + timeout;
        let (reply, answer) = mpsc::channel();
        let mut job = Job::Flush(timeout, reply);
        // the flush waits behind everything queued; a full queue gets until the deadline
        loop {
            match self.tx.try_send(job) {
                Ok(()) => break,
                Err(TrySendError::Full(j)) if Instant::now() < deadline => {
                    job = j;
                    std::thread::sleep(Duration::from_millis(5));
                }
                Err(_) => {
                    let e = SinkFlushError::Timeout;
                    self.health.fail(e.to_string());
                    return Err(e);
                }
            }
        }
        let left = deadline.saturating_duration_since(Instant::now());
        let result = match answer.recv_timeout(left) {
            Ok(r) => r,
            Err(_) => Err(SinkFlushError::Timeout),
        };
        let result = result.and_then(|()| match self.health.dropped() {
            0 => Ok(()),
            n => Err(SinkFlushError::failed(format!(
                "{n} messages were dropped because the viewer did not take them in time"
            ))),
        });
        if let Err(e) = &result {
            self.health.fail(e.to_string());
        }
        result
    }
}

/// The HTTP/2 client preface and an empty SETTINGS frame (RFC 9113 §3.4).
const H2_PREFACE: &[u8] = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n\x00\x00\x00\x04\x00\x00\x00\x00\x00";

/// Why [`probe`] found no Rerun viewer at an address.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ProbeFailure {
    /// Nothing accepts connections there.
    NotListening(String),
    /// Something accepts connections but says nothing within the timeout: a stopped viewer, or
    /// a server that waits for another protocol.
    Silent(String),
    /// Something answers, but not as an HTTP/2 (gRPC) server.
    NotAViewer(String),
}

impl std::fmt::Display for ProbeFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::NotListening(s) | Self::Silent(s) | Self::NotAViewer(s) => f.write_str(s),
        }
    }
}

/// Checks within `timeout` that `addr` (`host:port`) answers the HTTP/2 preface with a
/// SETTINGS frame, as Rerun's gRPC viewer does at once.
pub fn probe(addr: &str, timeout: Duration) -> Result<(), ProbeFailure> {
    let addrs: Vec<_> = addr
        .to_socket_addrs()
        .map_err(|e| ProbeFailure::NotListening(format!("cannot resolve `{addr}`: {e}")))?
        .collect();
    let mut last = ProbeFailure::NotListening(format!("`{addr}` resolves to no address"));
    for a in addrs {
        let mut s = match TcpStream::connect_timeout(&a, timeout) {
            Ok(s) => s,
            Err(e) => {
                last = ProbeFailure::NotListening(format!("{a}: {e}"));
                continue;
            }
        };
        return answer(&mut s, timeout).map_err(|f| match f {
            ProbeFailure::Silent(why) => ProbeFailure::Silent(format!("{a}: {why}")),
            ProbeFailure::NotAViewer(why) => ProbeFailure::NotAViewer(format!("{a}: {why}")),
            other => other,
        });
    }
    Err(last)
}

fn answer(s: &mut TcpStream, timeout: Duration) -> Result<(), ProbeFailure> {
    let silent = |e: std::io::Error| {
        ProbeFailure::Silent(format!(
            "it accepts connections but does not answer within {} s ({e}): a stopped viewer, or a server that is not a Rerun viewer",
            timeout.as_secs_f64()
        ))
    };
    s.set_write_timeout(Some(timeout)).map_err(silent)?;
    s.set_read_timeout(Some(timeout)).map_err(silent)?;
    s.write_all(H2_PREFACE).map_err(silent)?;
    // the first frame header of the server: 3 bytes length, 1 byte type (4 = SETTINGS)
    let mut head = [0u8; 9];
    let mut got = 0;
    let deadline = Instant::now() + timeout;
    while got < head.len() {
        match s.read(&mut head[got..]) {
            Ok(0) => break,
            Ok(k) => got += k,
            Err(e) if Instant::now() < deadline && e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(silent(e)),
        }
    }
    if got == head.len() && head[3] == 0x4 {
        return Ok(());
    }
    let text: String = String::from_utf8_lossy(&head[..got])
        .chars()
        .filter(|c| !c.is_control())
        .collect();
    Err(ProbeFailure::NotAViewer(if got == 0 {
        "it closed the connection without an answer: not a Rerun viewer".to_string()
    } else {
        format!("it answered `{text}…`, not as a Rerun viewer (gRPC over HTTP/2) would")
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::net::TcpListener;

    fn listener() -> (TcpListener, String) {
        let l = TcpListener::bind("127.0.0.1:0").expect("bind");
        let a = l.local_addr().expect("addr").to_string();
        (l, a)
    }

    #[test]
    fn a_listener_that_never_answers_is_silent_within_the_timeout() {
        let (_l, a) = listener();
        let t = Instant::now();
        let e = probe(&a, Duration::from_millis(300)).expect_err("no viewer");
        assert!(matches!(e, ProbeFailure::Silent(_)), "{e:?}");
        assert!(t.elapsed() < Duration::from_secs(3), "{:?}", t.elapsed());
    }

    #[test]
    fn an_http1_server_is_not_a_viewer() {
        let (l, a) = listener();
        let h = std::thread::spawn(move || {
            let (mut s, _) = l.accept().expect("accept");
            let mut buf = [0u8; 64];
            let _ = s.read(&mut buf);
            let _ = s.write_all(b"HTTP/1.1 400 Bad Request\r\n\r\n");
        });
        let e = probe(&a, Duration::from_secs(2)).expect_err("not a viewer");
        assert!(
            matches!(&e, ProbeFailure::NotAViewer(w) if w.contains("HTTP/1.1")),
            "{e:?}"
        );
        h.join().expect("server");
    }

    #[test]
    fn an_http2_server_passes() {
        let (l, a) = listener();
        let h = std::thread::spawn(move || {
            let (mut s, _) = l.accept().expect("accept");
            // an empty SETTINGS frame, as any HTTP/2 server sends first
            let _ = s.write_all(&[0, 0, 0, 4, 0, 0, 0, 0, 0]);
            let mut buf = [0u8; 64];
            let _ = s.read(&mut buf);
        });
        probe(&a, Duration::from_secs(2)).expect("an HTTP/2 server");
        h.join().expect("server");
    }

    /// A sink that blocks for ever on every message, as the gRPC sink does for a stopped
    /// viewer.
    struct Stuck;
    impl LogSink for Stuck {
        fn send(&self, _msg: LogMsg) {
            std::thread::sleep(Duration::from_secs(3600));
        }
        fn flush_blocking(&self, _timeout: Duration) -> Result<(), SinkFlushError> {
            std::thread::sleep(Duration::from_secs(3600));
            Ok(())
        }
    }

    #[test]
    fn a_stuck_viewer_costs_dropped_messages_and_a_bounded_flush_never_a_hang() {
        let (sink, health) = LiveSink::new(Stuck).expect("thread");
        let rec = rerun::RecordingStreamBuilder::new("flotilla_test")
            .buffered()
            .expect("stream");
        rec.set_sink(Box::new(sink));
        let t = Instant::now();
        for k in 0..20_000 {
            rec.set_duration_secs("t", k as f64);
            rec.log("x", &rerun::Scalars::single(k as f64))
                .expect("log");
        }
        let flushed = rec.flush_with_timeout(Duration::from_millis(500));
        assert!(flushed.is_err(), "a stuck viewer cannot take everything");
        rec.disconnect();
        drop(rec);
        assert!(
            t.elapsed() < Duration::from_secs(30),
            "logging and flushing took {:?}",
            t.elapsed()
        );
        assert!(health.failure().is_some());
    }
}
