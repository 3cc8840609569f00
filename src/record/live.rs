//! Live streaming: a run's recording sent to a viewer while it is written to its `.rrd` file.
//!
//! `--connect [URL]` sends every message to a viewer (or any Rerun gRPC proxy) listening at
//! `URL`, Rerun's default `rerun+http://127.0.0.1:9876/proxy` when none is given; `--serve`
//! hosts a gRPC proxy of psdem's own that viewers connect to (`rerun --connect`), which keeps
//! what was logged for viewers that come late. Either way the file sink stays: the stream is a
//! second sink beside it, so the `.rrd` is the same with or without a viewer.
//!
//! A viewer is looked for once, before the run starts: when none listens at `URL` the run says
//! so and goes on writing the file only (Rerun's client would otherwise queue messages until
//! its queue is full and then block the run). A viewer closed during the run is reported once;
//! the run goes on, the file is still written.

use std::net::{TcpListener, TcpStream, ToSocketAddrs};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use rerun::external::re_uri;
use rerun::log::{ChunkBatcherConfig, LogMsg};
use rerun::sink::{GrpcSink, LogSink, SinkFlushError};

/// Rerun's default URL of a viewer's gRPC proxy.
pub const DEFAULT_CONNECT_URL: &str = rerun::DEFAULT_CONNECT_URL;

/// Rerun's default gRPC port (what `--serve` listens on unless told otherwise).
pub const DEFAULT_SERVE_PORT: u16 = rerun::DEFAULT_SERVER_PORT;

/// How long one attempt of the look for a listening viewer may take.
const PROBE_TIMEOUT: Duration = Duration::from_secs(2);

/// Attempts of the probe, and the pause between two (a refused connection fails at once, so
/// with nothing listening the probe costs about (tries − 1) × gap).
const PROBE_TRIES: usize = 3;
const PROBE_GAP: Duration = Duration::from_millis(250);

/// Where a run's recording is streamed besides its file.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Live {
    /// Connect to a viewer's gRPC proxy at this URL.
    Connect(String),
    /// Host a gRPC proxy on this port (all interfaces) for viewers to connect to.
    Serve(u16),
}

/// A live sink, ready to go beside the file sink, and what to tell the user about it.
pub struct LiveSink {
    /// The sink (none when no viewer listens).
    pub sink: Option<Box<dyn LogSink>>,
    /// One line for the user: where the stream goes, or why it does not.
    pub note: String,
}

impl Live {
    /// Open the stream. A bad URL, or a port that cannot be listened on, is an error; a
    /// viewer that is not there is not (the note says so and the sink is `None`).
    pub fn open(&self) -> Result<LiveSink, String> {
        match self {
            Live::Connect(url) => connect(url),
            Live::Serve(port) => serve(*port),
        }
    }
}

fn connect(url: &str) -> Result<LiveSink, String> {
    let uri = match url.parse::<re_uri::RedapUri>() {
        Ok(re_uri::RedapUri::Proxy(uri)) => uri,
        Ok(_) => {
            return Err(format!(
                "--connect {url}: not a viewer's proxy URL (it must end in /proxy, e.g. {DEFAULT_CONNECT_URL})"
            ));
        }
        Err(e) => {
            return Err(format!(
                "--connect {url}: not a Rerun URL ({e}); e.g. {DEFAULT_CONNECT_URL}"
            ));
        }
    };
    let addr = format!("{}:{}", uri.origin.format_host(), uri.origin.port);
    if !listening(&addr) {
        return Ok(LiveSink {
            sink: None,
            note: format!(
                "warning: no viewer is listening at {url}; the run goes on without streaming \
                 (start a viewer first: `rerun`, or `psdem view` with no file)"
            ),
        });
    }
    Ok(LiveSink {
        sink: Some(Box::new(ViewerSink {
            inner: Some(GrpcSink::new(uri)),
            url: url.to_owned(),
            lost: AtomicBool::new(false),
            missed: AtomicU64::new(0),
        })),
        note: format!("streaming to the viewer at {url}"),
    })
}

/// Whether something accepts TCP connections at `addr` (`host:port`): up to [`PROBE_TRIES`]
/// attempts, [`PROBE_GAP`] apart, so that a viewer still starting up, or a loaded machine that
/// drops one attempt, is not taken for no viewer at all.
fn listening(addr: &str) -> bool {
    let Ok(addrs) = addr.to_socket_addrs() else {
        return false;
    };
    let addrs: Vec<_> = addrs.collect();
    for attempt in 0..PROBE_TRIES {
        if attempt > 0 {
            std::thread::sleep(PROBE_GAP);
        }
        if addrs
            .iter()
            .any(|a| TcpStream::connect_timeout(a, PROBE_TIMEOUT).is_ok())
        {
            return true;
        }
    }
    false
}

fn serve(port: u16) -> Result<LiveSink, String> {
    let bind = "0.0.0.0";
    // Rerun's server reports a port it cannot bind only in its own log: try it first.
    TcpListener::bind((bind, port))
        .map_err(|e| format!("--serve {port}: cannot listen on port {port}: {e}"))?;
    let options = rerun::ServerOptions {
        memory_limit: rerun::MemoryLimit::from_fraction_of_total(0.25),
        ..Default::default()
    };
    let sink = rerun::grpc_server::GrpcServerSink::new(bind, port, options)
        .map_err(|e| format!("--serve {port}: {e}"))?;
    Ok(LiveSink {
        note: format!(
            "serving the recording at rerun+http://127.0.0.1:{port}/proxy \
             (connect a viewer with `rerun --connect rerun+http://HOST:{port}/proxy`)"
        ),
        sink: Some(Box::new(sink)),
    })
}

/// How long a flush may wait for the viewer before the viewer is taken for gone.
const VIEWER_FLUSH_TIMEOUT: Duration = Duration::from_secs(15);

/// Rerun's gRPC client sink, made harmless to the run: once the viewer is gone (its flush
/// fails, or does not end within [`VIEWER_FLUSH_TIMEOUT`]) that is reported once and then
/// nothing more is sent to it.
struct ViewerSink {
    /// `None` only while dropping.
    inner: Option<GrpcSink>,
    url: String,
    lost: AtomicBool,
    /// Messages not sent since the viewer was lost.
    missed: AtomicU64,
}

impl LogSink for ViewerSink {
    fn send(&self, msg: LogMsg) {
        if let Some(inner) = &self.inner
            && !self.lost.load(Ordering::Relaxed)
        {
            inner.send(msg);
        } else {
            self.missed.fetch_add(1, Ordering::Relaxed);
        }
    }

    fn flush_blocking(&self, timeout: Duration) -> Result<(), SinkFlushError> {
        let Some(inner) = &self.inner else {
            return Ok(());
        };
        if self.lost.load(Ordering::Relaxed) {
            return Ok(());
        }
        if let Err(e) = inner.flush_blocking(timeout.min(VIEWER_FLUSH_TIMEOUT)) {
            self.lost.store(true, Ordering::Relaxed);
            eprintln!(
                "warning: lost the viewer at {} ({e}); the run goes on, the recording file is \
                 still written",
                self.url
            );
        }
        Ok(())
    }

    fn default_batcher_config(&self) -> ChunkBatcherConfig {
        self.inner.as_ref().map_or(
            ChunkBatcherConfig::LOW_LATENCY,
            LogSink::default_batcher_config,
        )
    }
}

impl Drop for ViewerSink {
    fn drop(&mut self) {
        if self.lost.load(Ordering::Relaxed) {
            eprintln!(
                "{} recording message(s) were not streamed to the viewer at {} once it was \
                 gone; the recording file holds them all",
                self.missed.load(Ordering::Relaxed),
                self.url
            );
            // Rerun's gRPC client flushes without a deadline when dropped: a viewer that
            // stopped answering but kept its connection open would hold the run's end for
            // ever. The client of a lost viewer is leaked instead (the process is ending).
            std::mem::forget(self.inner.take());
        }
    }
}
