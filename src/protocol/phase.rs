//! The protocol's phases: the plain [`Phase`] tag, the [`PhaseState`] each phase carries, and
//! the [`Transition`] a phase's tick returns.

use super::compacting::Compacting;
use super::dissolving::Dissolving;
use super::forming::Forming;
use super::free_run::FreeRun;
use super::settling::Settling;
use super::unloading::Unloading;

/// Where the protocol is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Phase {
    /// Grains growing to full size.
    Forming,
    /// Friction and gravity on, relaxing.
    Settling,
    /// Servo walls compacting to the target stress.
    Compacting,
    /// Top wall removed (free surface), relaxing under self weight.
    Unloading,
    /// Staged dissolution.
    Dissolving,
    /// A free run (no protocol).
    FreeRun,
    /// Finished.
    Done,
}

impl Phase {
    /// A label for people.
    pub fn label(self) -> &'static str {
        match self {
            Phase::Forming => "forming",
            Phase::Settling => "settling",
            Phase::Compacting => "compacting",
            Phase::Unloading => "unloading",
            Phase::Dissolving => "dissolving",
            Phase::FreeRun => "free run",
            Phase::Done => "done",
        }
    }
}

/// What [`Protocol::advance`](super::Protocol::advance) stopped at.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Progress {
    /// The step budget ran out mid-phase.
    Running,
    /// A phase ended (the new phase is [`Protocol::phase`](super::Protocol::phase)).
    PhaseChanged,
    /// A dissolution stage (or a free-run frame) ended: measure and record now.
    StageDone,
    /// The protocol finished.
    Finished,
}

/// The current phase with the state only that phase uses.
#[derive(Clone, Debug)]
pub(super) enum PhaseState {
    /// Grains growing, then a short relaxation.
    Forming(Forming),
    /// Formation stress released, then relaxing with friction and gravity.
    Settling(Settling),
    /// Servo walls compacting to the target stress.
    Compacting(Compacting),
    /// Free surface: relaxing under self weight.
    Unloading(Unloading),
    /// Staged dissolution.
    Dissolving(Dissolving),
    /// A free run, recorded in frames.
    FreeRun(FreeRun),
    /// Finished.
    Done,
}

impl PhaseState {
    /// The plain tag of this state.
    pub(super) fn phase(&self) -> Phase {
        match self {
            PhaseState::Forming(_) => Phase::Forming,
            PhaseState::Settling(_) => Phase::Settling,
            PhaseState::Compacting(_) => Phase::Compacting,
            PhaseState::Unloading(_) => Phase::Unloading,
            PhaseState::Dissolving(_) => Phase::Dissolving,
            PhaseState::FreeRun(_) => Phase::FreeRun,
            PhaseState::Done => Phase::Done,
        }
    }
}

/// What one tick of a phase leads to, and what [`Protocol::advance`](super::Protocol::advance)
/// reports for it.
#[derive(Debug)]
pub(super) enum Transition {
    /// The phase goes on.
    Stay(Progress),
    /// The phase ended; the protocol goes on in the given state.
    To(PhaseState, Progress),
}
