//! The in-memory link from the simulation's recording stream to the embedded viewer, and the
//! copy of everything sent that "Save recording…" writes out.
//!
//! [`ViewerSink`] forwards every [`LogMsg`] into a `re_log_channel` whose receiving end the
//! viewer owns — no network, no second process. Two traps are avoided here:
//! - its `flush_blocking` returns at once instead of waiting for the viewer to drain the
//!   channel (a paused or minimised viewer would otherwise stall the simulation thread on every
//!   flush, and on exit);
//! - it keeps a [`RecordingTap`]: a list of the same messages. Messages hold Arrow buffers
//!   behind reference counts, so the copy shares memory with the viewer's store rather than
//!   doubling it, and saving needs nothing from the viewer (whose store may have been
//!   garbage-collected under its memory limit).

use std::io::Write as _;
use std::path::Path;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use anyhow::Context as _;
use rerun::external::re_log_channel::{self, LogReceiver, LogSender, LogSource};
use rerun::external::{re_build_info, re_log, re_log_encoding};
use rerun::log::{ChunkBatcherConfig, LogMsg};
use rerun::sink::{LogSink, SinkFlushError};

/// Every message sent to the viewer so far, in order.
#[derive(Clone, Default)]
pub struct RecordingTap {
    msgs: Arc<Mutex<Vec<LogMsg>>>,
}

impl RecordingTap {
    fn lock(&self) -> MutexGuard<'_, Vec<LogMsg>> {
        self.msgs
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Messages recorded so far.
    pub fn len(&self) -> usize {
        self.lock().len()
    }

    /// True before anything was recorded.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Writes everything `rec` has logged so far to an `.rrd` file at `path` and returns a
    /// line for the user. Flushes `rec`'s batcher first so the latest stage is included.
    pub fn save(&self, rec: &rerun::RecordingStream, path: &Path) -> anyhow::Result<String> {
        match rec.flush_with_timeout(Duration::from_secs(2)) {
            Ok(()) | Err(SinkFlushError::Timeout) => {}
            Err(err) => re_log::warn!("flushing before saving: {err}"),
        }
        // Clone the list (cheap: reference counts) so the lock is not held while encoding.
        let msgs = self.lock().clone();
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)
                .with_context(|| format!("could not create the folder {}", dir.display()))?;
        }
        let file = std::fs::File::create(path)
            .with_context(|| format!("could not create {}", path.display()))?;
        let mut encoder = re_log_encoding::Encoder::new_eager(
            re_build_info::CrateVersion::LOCAL,
            re_log_encoding::EncodingOptions::PROTOBUF_COMPRESSED,
            std::io::BufWriter::new(file),
        )?;
        encoder.extend(msgs.iter().map(Ok))?;
        encoder.finish()?;
        encoder
            .into_inner()?
            .flush()
            .with_context(|| format!("could not write {}", path.display()))?;
        let bytes = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
        Ok(format!(
            "Saved {} messages ({:.1} MB) to {}",
            msgs.len(),
            bytes as f64 / 1e6,
            path.display()
        ))
    }
}

/// A [`LogSink`] that feeds the embedded viewer and the [`RecordingTap`].
pub struct ViewerSink {
    tx: LogSender,
    tap: RecordingTap,
}

impl LogSink for ViewerSink {
    fn send(&self, msg: LogMsg) {
        self.tap.lock().push(msg.clone());
        if self.tx.send(msg.into()).is_err() {
            re_log::debug_once!("the viewer is gone; live messages are only kept for saving");
        }
    }

    fn flush_blocking(&self, _timeout: Duration) -> Result<(), SinkFlushError> {
        // Deliberately not `self.tx.flush_blocking`: that waits for the viewer to drain.
        Ok(())
    }

    fn default_batcher_config(&self) -> ChunkBatcherConfig {
        ChunkBatcherConfig::LOW_LATENCY
    }
}

/// A recording stream whose messages go to the returned viewer receiver and tap.
pub fn live_stream(
    application_id: &'static str,
) -> anyhow::Result<(rerun::RecordingStream, LogReceiver, RecordingTap)> {
    let (tx, rx) = re_log_channel::log_channel(LogSource::Sdk);
    let tap = RecordingTap::default();
    let rec = rerun::RecordingStreamBuilder::new(application_id)
        .buffered()
        .context("could not create the recording stream")?;
    // Swapping in the sink forwards the buffered store info to it.
    rec.set_sink(Box::new(ViewerSink {
        tx,
        tap: tap.clone(),
    }));
    Ok((rec, rx, tap))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tap_saves_a_readable_rrd_and_flush_does_not_wait_for_the_viewer() {
        let (rec, rx, tap) = live_stream("psdem_channel_test").unwrap();
        for i in 0..5 {
            rec.set_time_sequence("stage", i);
            rec.log("plots/x", &rerun::Scalars::single(i as f64))
                .unwrap();
        }
        // Nobody drains `rx`; a flush must still return promptly.
        let start = std::time::Instant::now();
        rec.flush_blocking().unwrap();
        assert!(start.elapsed() < Duration::from_secs(1));
        assert!(!tap.is_empty());

        let dir = std::env::temp_dir().join(format!("psdem-tap-{}", std::process::id()));
        let path = dir.join("saved.rrd");
        let line = tap.save(&rec, &path).unwrap();
        assert!(line.contains("saved.rrd"), "{line}");
        let bytes = std::fs::read(&path).unwrap();
        assert!(bytes.starts_with(b"RRF2"), "an rrd stream header");
        std::fs::remove_dir_all(dir).ok();
        drop(rx);
    }
}
