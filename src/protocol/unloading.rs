//! Unloading (free surface only): the top wall is gone and the packing relaxes under its own
//! weight before dissolution begins.

use super::dissolving::Dissolving;
use super::phase::{Phase, PhaseState, Progress, Transition};
use super::{CHECK_EVERY, Protocol};
use crate::math::Dim;
use crate::scene::PaperProtocol;

/// The state of the unloading phase.
#[derive(Clone, Debug, Default)]
pub(super) struct Unloading {
    /// Steps taken in this phase.
    steps: u64,
}

impl Unloading {
    /// Up to `left` steps of relaxation; dissolution begins once in equilibrium.
    pub(super) fn tick<D: Dim>(
        &mut self,
        p: &mut Protocol<D>,
        pp: &PaperProtocol,
        left: u64,
    ) -> Transition {
        p.equilibrate(&mut self.steps, left, pp.max_steps);
        let relaxed = self.steps.is_multiple_of(CHECK_EVERY) && p.balanced(Phase::Unloading);
        if relaxed || self.steps >= pp.max_steps {
            p.note_cap(Phase::Unloading, "unloading", self.steps, relaxed);
            let next = PhaseState::Dissolving(Dissolving::begin(p));
            return Transition::To(next, Progress::StageDone);
        }
        Transition::Stay(Progress::Running)
    }
}
