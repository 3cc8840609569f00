//! The loop of a headless run: advance, show progress, write checkpoints, stop when asked.

use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Result, bail};

use super::resume::CheckpointClock;
use super::{Outputs, RunOptions, Session};
use crate::math::Dim;
use crate::protocol::{Phase, Progress};

pub(super) fn progress_bar(show: bool) -> indicatif::ProgressBar {
    if !show {
        return indicatif::ProgressBar::hidden();
    }
    let b = indicatif::ProgressBar::new(1000);
    b.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} {elapsed_precise} [{bar:30}] {msg} (ETA {eta})",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    b
}

/// Stop as interrupted: write the checkpoint if dissolution has begun, and say so. A
/// checkpoint that cannot be written is the error.
fn interrupt<D: Dim>(s: &mut Session<D>, outputs: &Outputs, segment: u32, why: &str) -> Result<()> {
    s.summary.interrupted = true;
    let saved = s.save_resume(outputs, segment)?;
    let resumable = match saved {
        Some(_) => ", and psdem run --resume continues from here",
        None => "",
    };
    if let Err(e) = s.flush_events() {
        s.log.push(format!("cannot log to the recording: {e:#}"));
    }
    s.log.push(format!(
        "{why}: the outputs hold every completed stage{resumable}"
    ));
    Ok(())
}

/// Advance the session to its end, an interruption or an error, showing progress and writing
/// checkpoints as `opts` asks.
pub(super) fn drive<D: Dim>(
    s: &mut Session<D>,
    opts: &RunOptions,
    outputs: &Outputs,
    segment: u32,
    stop: &AtomicBool,
    bar: &indicatif::ProgressBar,
    printed: &mut usize,
) -> Result<()> {
    let target = s.protocol.scene.file.dissolution.target_mass_loss;
    let mut clock = CheckpointClock::new(opts.checkpoint_every, opts.checkpoint_minutes);
    loop {
        if stop.load(Ordering::SeqCst) {
            return interrupt(s, outputs, segment, "interrupted");
        }
        let progress = s.advance(2000)?;
        if let Some(e) = s.cache_failure.take() {
            bail!("{e} (psdem run --no-cache runs without the cache)");
        }
        let dissolving = s.protocol.phase() == Phase::Dissolving;
        if dissolving && opts.stop_at_stage.is_some_and(|n| s.protocol.stage >= n) {
            return interrupt(s, outputs, segment, "stopped at the requested stage");
        }
        if dissolving && clock.due(s.protocol.stage, progress == Progress::StageDone) {
            s.save_resume(outputs, segment)?;
            clock.written(s.protocol.stage);
            s.flush_events()?;
        }
        for line in &s.log[*printed..] {
            bar.println(format!("  {line}"));
        }
        *printed = s.log.len();
        let p = &s.protocol;
        if p.phase() == Phase::Dissolving || p.phase() == Phase::Done {
            bar.set_position(((p.mass_loss() / target).clamp(0.0, 1.0) * 1000.0) as u64);
            let k0 = s.last.as_ref().map_or(f64::NAN, |r| r.metrics.k0);
            bar.set_message(format!(
                "stage {} ΔM/M0 = {:.4} K0 = {:.3}",
                p.stage,
                p.mass_loss(),
                k0
            ));
        } else {
            bar.set_message(format!("{} — step {}", p.phase().label(), p.world.steps));
            bar.tick();
        }
        if progress == Progress::Finished || s.finished() {
            return Ok(());
        }
    }
}
