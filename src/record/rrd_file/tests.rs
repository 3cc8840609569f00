//! The file sink against a writer that fails after N bytes, as a disk that fills up does.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::io::Write;
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use rerun::external::re_log_encoding::DecoderApp;
use rerun::log::LogMsg;

use super::RrdTarget;
use crate::record::{RecordError, Recorder};

/// Bytes kept in memory; once `limit` bytes are written, a write fails as a full disk does
/// (the write that crosses the limit writes what fits first).
#[derive(Clone)]
struct FillingDisk {
    bytes: Arc<Mutex<Vec<u8>>>,
    limit: usize,
}

impl FillingDisk {
    fn new(limit: usize) -> Self {
        Self {
            bytes: Arc::default(),
            limit,
        }
    }

    fn contents(&self) -> Vec<u8> {
        self.bytes.lock().unwrap().clone()
    }
}

impl Write for FillingDisk {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let mut b = self.bytes.lock().unwrap();
        let room = self.limit.saturating_sub(b.len());
        if room == 0 && !buf.is_empty() {
            return Err(std::io::Error::from_raw_os_error(28));
        }
        let n = room.min(buf.len());
        b.extend_from_slice(&buf[..n]);
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl RrdTarget for FillingDisk {
    fn truncate(&mut self, len: u64) -> std::io::Result<()> {
        self.bytes.lock().unwrap().truncate(len as usize);
        Ok(())
    }
}

/// Log stage `k`: a few hundred points, so that every stage is some kilobytes.
fn log_stage(r: &Recorder, k: i64) {
    let rec = r.stream();
    rec.set_time_sequence("stage", k);
    let pts: Vec<[f32; 2]> = (0..400)
        .map(|i| [i as f32 * 0.37 + k as f32, (i * i) as f32])
        .collect();
    rec.log("world/grains", &rerun::Points2D::new(pts)).unwrap();
    rec.log("plots/k0", &rerun::Scalars::single(k as f64))
        .unwrap();
}

/// Every message of an `.rrd` held in `bytes` (decoding must not fail) and the stages of
/// `/plots/k0` among them.
fn decode(bytes: &[u8]) -> (usize, Vec<i64>) {
    let mut messages = 0;
    let mut stages = Vec::new();
    for msg in DecoderApp::decode_lazy(std::io::BufReader::new(bytes)) {
        let msg = msg.expect("every message decodes");
        messages += 1;
        if let LogMsg::ArrowMsg(_, arrow) = msg {
            let chunk = rerun::log::Chunk::from_arrow_msg(&arrow).unwrap();
            if chunk.entity_path().to_string() == "/plots/k0"
                && let Some(t) = chunk
                    .timelines()
                    .get(&rerun::TimelineName::from_static_str("stage"))
            {
                stages.extend_from_slice(t.times_raw());
            }
        }
    }
    (messages, stages)
}

/// Drop `r` on another thread, failing if that takes more than 10 s (the hang this sink
/// replaced blocked in the stream's drop for ever).
fn drop_within_seconds(r: Recorder) {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        drop(r);
        tx.send(()).ok();
    });
    assert!(
        rx.recv_timeout(Duration::from_secs(10)).is_ok(),
        "dropping the recorder hung"
    );
}

#[test]
fn a_write_that_fails_is_an_error_naming_the_file_and_the_file_keeps_what_was_complete() {
    // Find how many bytes two stages take, then give the disk room for a little more.
    let full = FillingDisk::new(usize::MAX);
    let r = Recorder::to_target(Path::new("roomy.rrd"), Box::new(full.clone()), "t", "t").unwrap();
    for k in 0..2 {
        log_stage(&r, k);
        r.flush().unwrap();
    }
    let two_stages = full.contents().len();
    r.finish_file().unwrap();
    drop_within_seconds(r);
    let (_, stages) = decode(&full.contents());
    assert_eq!(stages, [0, 1], "a finished file holds every stage");

    let disk = FillingDisk::new(two_stages + 300);
    let path = Path::new("/somewhere/full.rrd");
    let r = Recorder::to_target(path, Box::new(disk.clone()), "t", "t").unwrap();
    let start = Instant::now();
    let mut failed = None;
    for k in 0..10 {
        log_stage(&r, k);
        if let Err(e) = r.flush() {
            failed = Some((k, e));
            break;
        }
    }
    let (k, e) = failed.expect("the disk fills up");
    assert!(k >= 2, "two stages fit, failed at stage {k}");
    assert!(matches!(e, RecordError::Write(_)), "{e:?}");
    let text = e.to_string();
    assert!(
        text.contains("/somewhere/full.rrd") && text.contains("No space left on device"),
        "{text}"
    );
    // Later flushes and the footer fail the same way, at once.
    assert!(r.flush().is_err());
    assert!(r.finish_file().is_err());
    drop_within_seconds(r);
    assert!(start.elapsed() < Duration::from_secs(10));
    // The file was cut back to its last complete message: it all decodes, and holds the
    // stages that were flushed before the failure.
    let bytes = disk.contents();
    // The disk took bytes up to its limit, the last message cut short; that part is gone.
    assert!(bytes.len() < two_stages + 300, "{} bytes", bytes.len());
    let (messages, stages) = decode(&bytes);
    assert!(messages > 0);
    assert!(stages.starts_with(&[0, 1]), "{stages:?}");
}

#[test]
fn a_disk_full_from_the_start_fails_at_creation() {
    let e = Recorder::to_target(
        Path::new("nothing.rrd"),
        Box::new(FillingDisk::new(0)),
        "t",
        "t",
    )
    .expect_err("not even the header fits");
    let text = e.to_string();
    assert!(
        text.contains("nothing.rrd") && text.contains("No space left on device"),
        "{text}"
    );
}
