//! Forming: grains grow from their placement size to full size, frictionless and weightless,
//! then relax briefly before settling.

use super::phase::{Phase, PhaseState, Progress, Transition};
use super::settling::Settling;
use super::{CHECK_EVERY, Event, Protocol};
use crate::math::{Dim, VectorOps};
use crate::scene::PaperProtocol;

/// The state of the forming phase.
#[derive(Clone, Debug, Default)]
pub(super) struct Forming {
    /// Each grain's radius increment per growth step (m).
    growth: Vec<f64>,
    /// Some grain is still below its full size.
    growing: bool,
    /// Growth waits for the packing to relax.
    paused: bool,
    /// Growth increments applied so far.
    grown_steps: u64,
    /// Steps growth has waited in all.
    paused_steps: u64,
    /// The phase step at which growth ended.
    growth_end: Option<u64>,
    /// Steps taken in this phase.
    steps: u64,
}

impl Forming {
    /// Friction, gravity and the dissolution damping off; each grain's growth increment set.
    pub(super) fn begin<D: Dim>(p: &mut Protocol<D>, pp: &PaperProtocol) -> Self {
        let w = &mut p.world;
        w.material.friction = 0.0;
        for wall in &mut w.walls {
            wall.friction = 0.0;
        }
        w.gravity = D::Vector::ZERO;
        w.material.damping.local = pp.relax_damping;
        let steps = pp.growth_steps.max(1) as f64;
        let growth: Vec<f64> = (0..w.grains.len())
            .map(|k| (w.grains.radius0[k] - w.grains.radius[k]).max(0.0) / steps)
            .collect();
        let growing = growth.iter().any(|&g| g > 0.0);
        Self {
            growth,
            growing,
            ..Self::default()
        }
    }

    /// One step of formation.
    pub(super) fn tick<D: Dim>(&mut self, p: &mut Protocol<D>, pp: &PaperProtocol) -> Transition {
        // Grow by 1/`growth_steps` of the size gap per step, and only while no contact
        // carries more than twice the force the target stress puts on a grain: growth
        // then never stores more elastic energy than compaction will, whatever the
        // stiffness (a stiff law has a small time step, so growth per step would
        // otherwise outrun the packing's relaxation).
        // Pauses are capped at `growth_steps` steps in all, so growth into a jammed
        // state (a box sized near the jamming density) still finishes.
        if self.growing {
            if self.steps.is_multiple_of(10) {
                self.paused = self.paused_steps < pp.growth_steps
                    && p.world.max_contact_force() > growth_force_limit(p, pp);
            }
            if self.paused {
                self.paused_steps += 1;
            } else {
                self.grow(p);
            }
        }
        p.world.step();
        self.steps += 1;
        // After growth, a short relaxation: a loose packing is a frictionless gas whose
        // grains never come to rest without gravity (local damping acts on forces), so
        // the paper's next step — friction and gravity on — follows after at most
        // growth_steps/10 steps, or as soon as a jammed packing is in equilibrium.
        if !self.growing && self.growth_end.is_none() {
            self.growth_end = Some(self.steps);
        }
        let after = self.growth_end.map_or(0, |e| self.steps - e);
        let relaxed = !self.growing
            && (after >= (pp.growth_steps / 10).max(CHECK_EVERY)
                || (self.steps.is_multiple_of(CHECK_EVERY) && p.balanced(Phase::Forming)));
        if relaxed || self.steps >= 2 * pp.growth_steps.max(1) + pp.max_steps {
            p.note_cap(Phase::Forming, "formation", self.steps, relaxed);
            let next = PhaseState::Settling(Settling::begin(p));
            return Transition::To(next, Progress::PhaseChanged);
        }
        Transition::Stay(Progress::Running)
    }

    /// One growth increment; the last one lands every grain exactly on its final radius.
    fn grow<D: Dim>(&mut self, p: &mut Protocol<D>) {
        let density = p.world.material.density;
        let g = &mut p.world.grains;
        let mut all_done = true;
        for k in 0..g.len() {
            if g.radius[k] < g.radius0[k] {
                g.radius[k] = (g.radius[k] + self.growth[k]).min(g.radius0[k]);
                g.update_mass(k, density);
                all_done &= g.radius[k] >= g.radius0[k];
            }
        }
        self.grown_steps += 1;
        if all_done {
            self.growing = false;
            p.events.push(Event::info(format!(
                "grains at full size after {} steps",
                self.steps
            )));
        }
        if all_done || self.grown_steps.is_multiple_of(100) {
            p.world.update_time_step(p.scene.file.time.dt, p.fraction);
        }
    }
}

/// Contact force above which growth waits: 2 σ d^(dim−1) (a unit thickness in 2D).
fn growth_force_limit<D: Dim>(p: &Protocol<D>, pp: &PaperProtocol) -> f64 {
    let g = &p.world.grains;
    let d = 2.0 * g.radius0.iter().sum::<f64>() / g.len().max(1) as f64;
    2.0 * pp.stress * d.powi(D::DIM as i32 - 1)
}
