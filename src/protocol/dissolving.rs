//! Dissolving: the law R ← R − α (ΣF_N)^β Δt applied by one of two schemes
//! (`dissolution.scheme`), until the target mass loss or the stage cap:
//!
//! - **continuous** (`continuous.rs`): the law at every step, its rate lowered whenever the
//!   inertial number would exceed `inertial_target`; a stage is the interval between two
//!   measurement points, every `stage_interval` of ΔM/M0;
//! - **staged** (`staged.rs`), the paper's: stages of `shrink_steps` steps of the law, then an
//!   equilibration.
//!
//! Both share the set-up (hindered rotation, the reference state) and the end of a stage
//! (removal of dissolved grains, the time step, the strain reference), here.

use super::continuous::Continuous;
use super::phase::{PhaseState, Progress, Transition};
use super::staged::Staged;
use super::{Event, Protocol};
use crate::math::Dim;
use crate::scene::{DissolutionScheme, PaperProtocol, Rng};

/// The dissolving phase's state: the scheme's own.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub(super) enum Dissolving {
    /// The paper's stages.
    Staged(Staged),
    /// Continuous, rate-controlled dissolution.
    Continuous(Continuous),
}

impl Dissolving {
    /// Begin dissolution: hindered rotation applied, the reference state (radii, mass,
    /// positions, height) taken, and the scheme's first stage set up.
    pub(super) fn begin<D: Dim>(p: &mut Protocol<D>) -> Self {
        p.apply_hindered_rotation();
        p.world.material.damping.local = p.params().relax_damping.max(p.damping);
        p.world.free_fall = true;
        let g = &mut p.world.grains;
        g.radius0.clone_from(&g.radius);
        p.m0_sum = g.radius.iter().map(|&r| r.powi(D::DIM as i32)).sum();
        p.ref_pos.clone_from(&g.pos);
        p.ref_box = p.measured_box();
        p.strain_history.clear();
        p.note_strain_reference();
        p.h0 = p.height();
        p.stage = 0;
        p.dissolution_time = 0.0;
        p.last_stage_time = 0.0;
        p.peaks = Default::default();
        p.last_peaks = Default::default();
        p.gauge = Some(p.gauge());
        let ds = &p.scene.file.dissolution;
        let how = match ds.scheme {
            DissolutionScheme::Continuous => format!(
                "continuous, I ≤ {:.1e}{}, measured every ΔM/M0 = {:.1e}{}",
                ds.inertial_target,
                ds.unbalanced_target
                    .map_or(String::new(), |u| format!(", unbalanced ratio ≤ {u:.1e}")),
                ds.stage_interval,
                if ds.equilibrate {
                    " after an equilibration"
                } else {
                    ""
                }
            ),
            DissolutionScheme::Staged => {
                let by_mass = ds.stage_mass_loss.map_or(String::new(), |m| {
                    format!(", stages of ΔM/M0 = {:.2e}", m * p.alpha / p.alpha_scene)
                });
                format!("staged, {} shrink steps{by_mass}", ds.shrink_steps)
            }
        };
        p.events.push(Event::info(format!(
            "dissolution begins: α = {:.3e}, β = {}, HR = {:.0} %, {}, {how}",
            p.alpha,
            p.beta,
            p.hr * 100.0,
            p.boundary.label()
        )));
        match p.scene.file.dissolution.scheme {
            DissolutionScheme::Staged => Self::Staged(Staged::begin(p)),
            DissolutionScheme::Continuous => Self::Continuous(Continuous::begin(p)),
        }
    }

    /// The scheme's tick (see [`Staged::tick`], [`Continuous::tick`]).
    pub(super) fn tick<D: Dim>(
        &mut self,
        p: &mut Protocol<D>,
        pp: &PaperProtocol,
        left: u64,
    ) -> Transition {
        match self {
            Self::Staged(s) => s.tick(p, pp, left),
            Self::Continuous(s) => s.tick(p, pp, left),
        }
    }
}

impl<D: Dim> Protocol<D> {
    /// End a stage: count it, keep its peaks, remove the dissolved grains, move the strain
    /// reference and set the time step from the new masses. Returns the transition to `Done`
    /// when dissolution is over (target mass loss, stage cap or no grain left).
    pub(super) fn finish_stage(&mut self) -> Option<Transition> {
        self.stage += 1;
        self.dissolution_time += self.last_stage_time;
        self.reset_peaks();
        self.remove_dissolved();
        self.note_strain_reference();
        self.world
            .update_time_step(self.scene.file.time.dt, self.fraction);
        let ds = &self.scene.file.dissolution;
        // A stage sized by mass lands on the target up to rounding: a relative 1e-9 counts.
        if self.mass_loss() >= ds.target_mass_loss * (1.0 - 1e-9)
            || self.stage >= ds.max_stages
            || self.world.grains.is_empty()
        {
            self.events.push(Event::info(format!(
                "dissolution done: ΔM/M0 = {:.3} after {} stages ({} capped)",
                self.mass_loss(),
                self.stage,
                self.capped_stages
            )));
            return Some(Transition::To(PhaseState::Done, Progress::StageDone));
        }
        None
    }

    /// Block rotation of a seeded random fraction `hr` of the grains (and free the others).
    fn apply_hindered_rotation(&mut self) {
        let n = self.world.grains.len();
        let count = (self.hr * n as f64).round() as usize;
        let mut order: Vec<usize> = (0..n).collect();
        let mut rng = Rng::new(self.scene.file.seed ^ 0x4852_4852);
        for k in 0..count.min(n) {
            let j = k + (rng.next_u64() % (n - k) as u64) as usize;
            order.swap(k, j);
        }
        let density = self.world.material.density;
        let mut blocked = vec![false; n];
        for &k in &order[..count.min(n)] {
            blocked[k] = true;
        }
        for (k, &b) in blocked.iter().enumerate() {
            self.world.grains.set_blocked(k, b, density);
        }
    }

    /// The law's shrink rate α (ΣF_N)^β (m/s) for a grain's normal-force sum (tension ignored).
    pub(super) fn rate(&self, sum_fn: f64) -> f64 {
        let f = sum_fn.max(0.0);
        if self.beta == 1.0 {
            self.alpha * f
        } else {
            self.alpha * f.powf(self.beta)
        }
    }

    /// Remove the grains dissolved below `removal_fraction` of their initial radius.
    fn remove_dissolved(&mut self) {
        let frac = self.scene.file.dissolution.removal_fraction;
        let g = &self.world.grains;
        let keep: Vec<bool> = (0..g.len())
            .map(|k| g.radius[k] >= frac * g.radius0[k] && g.radius[k] > 0.0)
            .collect();
        if keep.iter().all(|&k| k) {
            return;
        }
        // Removed grains keep counting in M0 (their mass is lost), so mass loss stays exact.
        let mut k = 0;
        self.ref_pos.retain(|_| {
            k += 1;
            keep[k - 1]
        });
        for r in &mut self.strain_history {
            let mut k = 0;
            r.pos.retain(|_| {
                k += 1;
                keep[k - 1]
            });
        }
        let n = self.world.remove_grains(&keep);
        self.removed_grains += n;
        self.events.push(Event::info(format!(
            "{n} grain(s) dissolved away and were removed"
        )));
    }
}
