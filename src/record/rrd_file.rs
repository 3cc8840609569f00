//! The `.rrd` file of a run: Rerun's encoder writing on the thread that forwards the messages,
//! so that a write that fails is known at once and nothing ever waits on a writer that has
//! stopped.
//!
//! Rerun's own `FileSink` (0.36.3) writes from a thread of its own. When a write fails (a full
//! disk) that thread stops, and the run's end could block forever: dropping the recording
//! stream joins Rerun's forwarding thread, which waited in `FileSink::flush_blocking` for the
//! writer that had already stopped. [`RrdFile`] has no thread: each message is encoded and
//! written in [`LogSink::send`], the first failure is kept (the file's name and the OS error),
//! every later message is dropped, and [`LogSink::flush_blocking`] returns that failure at once.
//! The file is then cut back to the end of its last complete message, so it reads as the
//! recording of everything logged before the failure (as a killed run's file does: only the
//! footer, Rerun's index, is missing). [`RrdFileHandle::finish`] writes the footer and reports
//! whether that worked; dropping the sink unfinished writes it too, silently.
//!
//! What Rerun would need instead: `FileSink::flush_blocking` returning the writer's error once
//! the writer has stopped (rather than waiting), and a way to close a `RecordingStream` with a
//! deadline (its `Drop` flushes and joins without one).

use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::time::Duration;

use rerun::external::re_log_encoding::{EncodeError, Encoder, EncodingOptions};
use rerun::log::LogMsg;
use rerun::sink::{LogSink, SinkFlushError};

/// Where a recording's bytes go: the file, or a test's writer.
pub trait RrdTarget: Write + Send + 'static {
    /// Keep only the first `len` bytes written (after a failed write: up to the end of the
    /// last complete message). A target that cannot cut keeps what it has.
    fn truncate(&mut self, len: u64) -> std::io::Result<()>;
}

impl RrdTarget for File {
    fn truncate(&mut self, len: u64) -> std::io::Result<()> {
        self.set_len(len)
    }
}

/// Counts the bytes that reached the target.
struct Counting {
    inner: Box<dyn RrdTarget>,
    written: Arc<AtomicU64>,
}

impl Write for Counting {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.written.fetch_add(n as u64, Ordering::Relaxed);
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

/// The sink's state, shared with its [`RrdFileHandle`].
struct State {
    /// `None` once finished or failed.
    encoder: Option<Encoder<Counting>>,
    /// Bytes up to the end of the last complete message.
    complete: u64,
    /// The first failure, as said to the user.
    failure: Option<String>,
}

struct Shared {
    path: PathBuf,
    written: Arc<AtomicU64>,
    state: Mutex<State>,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Note the first failure, stop the encoder and cut the target back to its complete
    /// messages.
    fn fail(&self, st: &mut State, e: &EncodeError) {
        let message = match e {
            EncodeError::Write(io) => {
                format!("cannot write the recording {}: {io}", self.path.display())
            }
            other => format!(
                "cannot encode the recording {}: {other}",
                self.path.display()
            ),
        };
        st.failure.get_or_insert(message);
        if let Some(enc) = st.encoder.take()
            && let Ok(mut w) = enc.into_inner()
        {
            // Best effort: a target that cannot be cut keeps a partial last message, which
            // readers skip as a truncated end.
            w.inner.truncate(st.complete).ok();
        }
    }

    fn error(&self, st: &State) -> Option<SinkFlushError> {
        st.failure.clone().map(SinkFlushError::failed)
    }
}

/// A Rerun sink writing an `.rrd` file (see the module documentation).
pub struct RrdFile {
    shared: Arc<Shared>,
}

/// What the recorder keeps of its file sink: its failure, and the footer to write at the end.
#[derive(Clone)]
pub struct RrdFileHandle {
    shared: Arc<Shared>,
}

impl std::fmt::Debug for RrdFileHandle {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RrdFileHandle")
            .field("path", &self.shared.path)
            .finish_non_exhaustive()
    }
}

impl RrdFile {
    /// Create (truncate) the file at `path` and write the stream header.
    pub fn create(path: &Path) -> std::io::Result<(Self, RrdFileHandle)> {
        let file = File::create(path)?;
        Self::to_target(path, Box::new(file))
    }

    /// Write to `target`, called `path` in messages (a test injects a failing writer here).
    pub fn to_target(
        path: &Path,
        target: Box<dyn RrdTarget>,
    ) -> std::io::Result<(Self, RrdFileHandle)> {
        let written = Arc::new(AtomicU64::new(0));
        let counting = Counting {
            inner: target,
            written: written.clone(),
        };
        let encoder = Encoder::new_eager(
            rerun::build_info().version,
            EncodingOptions::PROTOBUF_COMPRESSED,
            counting,
        )
        .map_err(|e| match e {
            EncodeError::Write(io) => io,
            other => std::io::Error::other(other.to_string()),
        })?;
        let complete = written.load(Ordering::Relaxed);
        let shared = Arc::new(Shared {
            path: path.to_owned(),
            written,
            state: Mutex::new(State {
                encoder: Some(encoder),
                complete,
                failure: None,
            }),
        });
        Ok((
            Self {
                shared: shared.clone(),
            },
            RrdFileHandle { shared },
        ))
    }
}

impl RrdFileHandle {
    /// The file's first failure, if it had one.
    pub fn failure(&self) -> Option<String> {
        self.shared.lock().failure.clone()
    }

    /// The file (for messages).
    pub fn path(&self) -> &Path {
        &self.shared.path
    }

    /// Write the footer (Rerun's index of the file) and end the file; later messages are
    /// dropped. Call after the stream's last flush. An error names the file and the OS error.
    pub fn finish(&self) -> Result<(), String> {
        let mut st = self.shared.lock();
        if let Some(f) = &st.failure {
            return Err(f.clone());
        }
        let Some(mut enc) = st.encoder.take() else {
            return Ok(());
        };
        let result = enc.finish().and_then(|()| enc.flush_blocking());
        if let Err(e) = result {
            st.encoder = Some(enc);
            self.shared.fail(&mut st, &e);
            return Err(st.failure.clone().unwrap_or_default());
        }
        // The footer is written: nothing is left for the encoder's drop to do.
        enc.into_inner().ok();
        Ok(())
    }
}

/// A recording stream writing the `.rrd` file `path` through an [`RrdFile`] (for a recording
/// that is not a run's: `compare`, `converge`), and the file's handle for [`finish_stream`].
pub fn stream_to_file(
    path: &Path,
    app_id: &'static str,
    recording_name: String,
) -> Result<(rerun::RecordingStream, RrdFileHandle), String> {
    let cannot = |e: &dyn std::fmt::Display| format!("cannot write {}: {e}", path.display());
    let (sink, handle) = RrdFile::create(path).map_err(|e| cannot(&e))?;
    let sinks: Vec<Box<dyn LogSink>> = vec![Box::new(sink)];
    let rec = rerun::RecordingStreamBuilder::new(app_id)
        .recording_name(recording_name)
        .set_sinks(sinks)
        .map_err(|e| cannot(&e))?;
    rec.set_log_tick_enabled(false);
    Ok((rec, handle))
}

/// Flush `rec` (at most `timeout`) and end its file `file` with the footer: the error names the
/// file and the OS error. A flush that does not end in time leaks the stream, whose drop would
/// block (see the module documentation).
pub fn finish_stream(
    rec: rerun::RecordingStream,
    file: &RrdFileHandle,
    timeout: Duration,
) -> Result<(), String> {
    let flushed = rec.flush_with_timeout(timeout);
    if let Some(f) = file.failure() {
        return Err(f);
    }
    if let Err(rerun::sink::SinkFlushError::Timeout) = flushed {
        std::mem::forget(rec);
        return Err(format!(
            "the recording {} could not be written within {} s",
            file.path().display(),
            timeout.as_secs()
        ));
    }
    flushed.map_err(|e| format!("cannot write {}: {e}", file.path().display()))?;
    file.finish()
}

impl LogSink for RrdFile {
    fn send(&self, msg: LogMsg) {
        let sh = &self.shared;
        let mut st = sh.lock();
        let Some(enc) = st.encoder.as_mut() else {
            return;
        };
        match enc.append(&msg) {
            Ok(_) => st.complete = sh.written.load(Ordering::Relaxed),
            Err(e) => sh.fail(&mut st, &e),
        }
    }

    fn flush_blocking(&self, _timeout: Duration) -> Result<(), SinkFlushError> {
        let sh = &self.shared;
        let mut st = sh.lock();
        if let Some(e) = sh.error(&st) {
            return Err(e);
        }
        if let Some(enc) = st.encoder.as_mut()
            && let Err(e) = enc.flush_blocking()
        {
            sh.fail(&mut st, &e);
        }
        sh.error(&st).map_or(Ok(()), Err)
    }

    fn defers_finalization_to_shutdown(&self) -> bool {
        true
    }
}

impl Drop for RrdFile {
    fn drop(&mut self) {
        // An unfinished file gets its footer; a failure was reported by the flushes.
        let handle = RrdFileHandle {
            shared: self.shared.clone(),
        };
        if handle.failure().is_none() {
            handle.finish().ok();
        }
    }
}

#[cfg(test)]
mod tests;
