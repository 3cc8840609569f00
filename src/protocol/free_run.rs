//! A free run: no protocol, the world steps until `duration`, with a frame every
//! `frame_interval` of simulated time.

use super::Protocol;
use super::phase::{PhaseState, Progress, Transition};
use crate::math::Dim;

/// The state of a free run.
#[derive(Clone, Debug, Default)]
pub(super) struct FreeRun {
    /// Simulated time at which the run ends (s).
    duration: f64,
    /// Simulated time between frames (s); none when not positive.
    interval: f64,
    /// Simulated time of the next frame (s).
    frame_next: f64,
}

impl FreeRun {
    /// A free run of `duration` with a frame every `interval`.
    pub(super) fn new(duration: f64, interval: f64) -> Self {
        Self {
            duration,
            interval,
            frame_next: interval,
        }
    }

    /// One step; a frame ends as the simulated time passes the next frame time.
    pub(super) fn tick<D: Dim>(&mut self, p: &mut Protocol<D>) -> Transition {
        if p.world.time >= self.duration {
            return Transition::To(PhaseState::Done, Progress::Finished);
        }
        p.world.step();
        if self.interval > 0.0 && p.world.time >= self.frame_next {
            self.frame_next += self.interval;
            p.stage += 1;
            return Transition::Stay(Progress::StageDone);
        }
        Transition::Stay(Progress::Running)
    }
}
