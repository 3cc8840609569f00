//! Settling: the grown packing's stress is released while still frictionless and weightless,
//! then friction and gravity come on and the packing relaxes.

use super::compacting::Compacting;
use super::phase::{Phase, PhaseState, Progress, Transition};
use super::{Boundary, CHECK_EVERY, Event, Protocol, RELEASE_STRESS};
use crate::math::Dim;
use crate::scene::PaperProtocol;
use crate::world::{Side, WallMode};

/// The state of the settling phase.
#[derive(Clone, Debug, Default)]
pub(super) struct Settling {
    /// The formation stress has been released (see [`Settling::begin`]).
    released: bool,
    /// Steps since the phase, or the relaxation after the release, began.
    steps: u64,
}

impl Settling {
    /// After growth: if the grown packing presses on the walls harder than a few % of the
    /// target, the top wall (every wall when isotropic) is servo-controlled to
    /// [`RELEASE_STRESS`] of the target, frictionless and weightless, before friction and gravity
    /// come on. Otherwise compaction would first unload the top and leave a locked-in
    /// horizontal stress (an overconsolidated packing, K0 > 1).
    pub(super) fn begin<D: Dim>(p: &mut Protocol<D>) -> Self {
        let mut s = Self::default();
        let stress = p.params().stress;
        let v = D::VERTICAL;
        let isotropic = p.boundary == Boundary::Isotropic;
        let mut any = false;
        for w in 0..p.world.walls.len() {
            let wall = &p.world.walls[w];
            let top = wall.axis == v && wall.side == Side::Upper;
            if wall.present()
                && (top || isotropic)
                && p.world.wall_stress(w) > 5.0 * RELEASE_STRESS * stress
            {
                p.world.walls[w].mode = WallMode::Servo {
                    stress: RELEASE_STRESS * stress,
                };
                any = true;
            }
        }
        s.released = !any;
        if any {
            p.events.push(Event::info(format!(
                "releasing the formation stress ({:.1} kPa on the top wall) to {:.1} kPa",
                p.top_stress() / 1e3,
                RELEASE_STRESS * stress / 1e3
            )));
        } else {
            s.end_release(p);
        }
        s
    }

    /// Walls fixed again; friction and gravity on.
    fn end_release<D: Dim>(&mut self, p: &mut Protocol<D>) {
        self.released = true;
        for wall in &mut p.world.walls {
            if matches!(wall.mode, WallMode::Servo { .. }) {
                wall.mode = WallMode::Fixed;
                wall.velocity = 0.0;
            }
        }
        p.world.material.friction = p.friction.0;
        for wall in &mut p.world.walls {
            wall.friction = p.friction.1;
        }
        p.world.gravity = p.gravity;
        self.steps = 0;
    }

    /// Up to `left` steps of settling.
    pub(super) fn tick<D: Dim>(
        &mut self,
        p: &mut Protocol<D>,
        pp: &PaperProtocol,
        left: u64,
    ) -> Transition {
        p.equilibrate(&mut self.steps, left, pp.max_steps);
        if !self.released {
            // Done when the packing has followed the wall: the servo wall(s) back at
            // the release stress (not merely out of contact) and in equilibrium.
            let target = RELEASE_STRESS * pp.stress;
            let low = self.steps.is_multiple_of(CHECK_EVERY)
                && p.servo_walls().iter().all(|&w| {
                    let s = p.world.wall_stress(w);
                    s >= 0.5 * target && s <= 2.0 * target
                })
                && p.balanced(Phase::Settling);
            if low || self.steps >= pp.max_steps {
                p.note_cap(
                    Phase::Settling,
                    "release of the formation stress",
                    self.steps,
                    low,
                );
                self.end_release(p);
            }
            return Transition::Stay(Progress::Running);
        }
        let relaxed = self.steps.is_multiple_of(CHECK_EVERY) && p.balanced(Phase::Settling);
        if relaxed || self.steps >= pp.max_steps {
            p.note_cap(Phase::Settling, "settling", self.steps, relaxed);
            let next = PhaseState::Compacting(Compacting::begin(p, pp));
            return Transition::To(next, Progress::PhaseChanged);
        }
        Transition::Stay(Progress::Running)
    }
}
