//! Compacting: servo wall(s) load the packing to the target stress (zero lateral strain: the
//! top wall; isotropic: every wall); the compacted packing is kept for restarts and checkpoints.

use super::dissolving::Dissolving;
use super::phase::{Phase, PhaseState, Progress, Transition};
use super::unloading::Unloading;
use super::{Boundary, CHECK_EVERY, Event, Protocol};
use crate::math::Dim;
use crate::scene::PaperProtocol;
use crate::world::{Side, WallMode};

/// The state of the compacting phase.
#[derive(Clone, Debug, Default)]
pub(super) struct Compacting {
    /// Steps taken in this phase.
    steps: u64,
}

impl Compacting {
    /// Servo the top wall (every wall when isotropic) to the target stress.
    pub(super) fn begin<D: Dim>(p: &mut Protocol<D>, pp: &PaperProtocol) -> Self {
        let v = D::VERTICAL;
        let isotropic = p.boundary == Boundary::Isotropic;
        for wall in &mut p.world.walls {
            let top = wall.axis == v && wall.side == Side::Upper;
            if wall.present() && (top || isotropic) {
                wall.mode = WallMode::Servo { stress: pp.stress };
            }
        }
        p.world.servo_soft = true;
        Self::default()
    }

    /// Up to `left` steps of compaction.
    pub(super) fn tick<D: Dim>(
        &mut self,
        p: &mut Protocol<D>,
        pp: &PaperProtocol,
        left: u64,
    ) -> Transition {
        p.equilibrate(&mut self.steps, left, pp.max_steps);
        let done = self.steps.is_multiple_of(CHECK_EVERY)
            && stress_reached(p, pp)
            && p.balanced(Phase::Compacting);
        if done || self.steps >= pp.max_steps {
            p.note_cap(Phase::Compacting, "compaction", self.steps, done);
            p.events.push(Event::info(format!(
                "target stress reached: σ = {:.1} kPa on the servo wall(s) after {} steps",
                servo_stress(p) / 1e3,
                self.steps
            )));
            p.compacted = Some(Box::new(p.world.clone()));
            let next = p.after_compaction();
            return Transition::To(next, Progress::PhaseChanged);
        }
        Transition::Stay(Progress::Running)
    }
}

impl<D: Dim> Protocol<D> {
    /// Leave a compacted packing: remove the top wall (free surface, then unloading) or begin
    /// dissolving at once.
    pub(super) fn after_compaction(&mut self) -> PhaseState {
        self.world.servo_soft = false;
        if self.boundary == Boundary::FreeSurface {
            let v = D::VERTICAL;
            for wall in &mut self.world.walls {
                if wall.axis == v && wall.side == Side::Upper {
                    wall.mode = WallMode::Absent;
                    wall.velocity = 0.0;
                }
            }
            self.world.invalidate_neighbours();
            self.events
                .push(Event::info("top wall removed: free surface"));
            PhaseState::Unloading(Unloading::default())
        } else {
            PhaseState::Dissolving(Dissolving::begin(self))
        }
    }
}

/// Mean normal stress on the servo walls (Pa).
fn servo_stress<D: Dim>(p: &Protocol<D>) -> f64 {
    let ws = p.servo_walls();
    if ws.is_empty() {
        return 0.0;
    }
    ws.iter().map(|&w| p.world.wall_stress(w)).sum::<f64>() / ws.len() as f64
}

/// Every servo wall within `stress_tolerance` of the target stress.
fn stress_reached<D: Dim>(p: &Protocol<D>, pp: &PaperProtocol) -> bool {
    p.servo_walls()
        .iter()
        .all(|&w| (p.world.wall_stress(w) - pp.stress).abs() <= pp.stress_tolerance * pp.stress)
}
