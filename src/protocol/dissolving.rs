//! Dissolving: stages of { shrink R ← R − α(ΣF_N)^β Δt for `shrink_steps` steps, equilibrate
//! until the unbalanced-force ratio and the inertial number are below their limits }, until the
//! target mass loss or the stage cap.

use super::phase::{Phase, PhaseState, Progress, Transition};
use super::{CHECK_EVERY, Event, Protocol};
use crate::math::Dim;
use crate::scene::{PaperProtocol, Rng};

/// The state of the dissolving phase: the current stage's shrinkage bookkeeping.
#[derive(Clone, Debug, Default)]
pub(super) struct Dissolving {
    /// Shrink steps left in this stage (then it equilibrates).
    shrink_left: u64,
    /// Each grain's shrinkage so far this stage (m).
    stage_shrink: Vec<f64>,
    /// Each grain's largest shrinkage this stage (m): the radius and overlap caps.
    stage_cap: Vec<f64>,
    /// Stage size by mass: each grain's shrinkage per step this stage (m), from the forces at
    /// the stage start; empty when the law is applied with the current forces.
    stage_plan: Vec<f64>,
    /// Equilibration steps taken in this stage.
    steps: u64,
}

impl Dissolving {
    /// Begin dissolution: hindered rotation applied, the reference state (radii, mass,
    /// positions, height) taken, and the first stage set up.
    pub(super) fn begin<D: Dim>(p: &mut Protocol<D>) -> Self {
        p.apply_hindered_rotation();
        p.world.material.damping.local = p.params().relax_damping.max(p.damping);
        let g = &mut p.world.grains;
        g.radius0.clone_from(&g.radius);
        p.m0_sum = g.radius.iter().map(|&r| r.powi(D::DIM as i32)).sum();
        p.ref_pos.clone_from(&g.pos);
        p.strain_history.clear();
        p.note_strain_reference();
        p.h0 = p.height();
        p.stage = 0;
        let mut s = Self {
            shrink_left: p.scene.file.dissolution.shrink_steps,
            ..Self::default()
        };
        s.begin_stage(p);
        let by_mass = p
            .scene
            .file
            .dissolution
            .stage_mass_loss
            .map_or(String::new(), |m| {
                format!(", stages of ΔM/M0 = {:.2e}", m * p.alpha / p.alpha_scene)
            });
        p.events.push(Event::info(format!(
            "dissolution begins: α = {:.3e}, β = {}, HR = {:.0} %, {}{by_mass}",
            p.alpha,
            p.beta,
            p.hr * 100.0,
            p.boundary.label()
        )));
        s
    }

    /// Reset the per-stage shrinkage and set each grain's cap for the stage: the smaller of
    /// `max_shrink_fraction` of its initial radius and `max_shrink_overlap` of its largest
    /// contact overlap now.
    fn begin_stage<D: Dim>(&mut self, p: &mut Protocol<D>) {
        let ds = &p.scene.file.dissolution;
        let overlaps = p.world.max_overlaps();
        let g = &p.world.grains;
        self.stage_shrink = vec![0.0; g.len()];
        self.stage_cap = (0..g.len())
            .map(|k| {
                (ds.max_shrink_fraction * g.radius0[k]).min(ds.max_shrink_overlap * overlaps[k])
            })
            .collect();
        self.stage_plan.clear();
        if let Some(m) = ds.stage_mass_loss {
            let scale = if p.alpha_scene > 0.0 {
                p.alpha / p.alpha_scene
            } else {
                1.0
            };
            let left = (ds.target_mass_loss - p.mass_loss()).max(0.0);
            let want = (m * scale).min(left) * p.m0_sum;
            let rates: Vec<f64> = g.sum_fn.iter().map(|&f| p.rate(f)).collect();
            let (tau, dr) = plan_stage::<D>(&g.radius, &rates, &self.stage_cap, want);
            let steps = ds.shrink_steps.max(1) as f64;
            self.stage_plan = dr.into_iter().map(|d| d / steps).collect();
            p.last_stage_time = tau;
        }
    }

    /// Apply one step of the dissolution law with a per-stage cap on each grain's shrinkage.
    fn shrink<D: Dim>(&mut self, p: &mut Protocol<D>) {
        let dt = p.world.dt;
        let planned = !self.stage_plan.is_empty();
        let density = p.world.material.density;
        for k in 0..p.world.grains.len() {
            let step = if planned {
                self.stage_plan[k]
            } else {
                p.rate(p.world.grains.sum_fn[k]) * dt
            };
            let dr = step.min(self.stage_cap[k] - self.stage_shrink[k]);
            if dr > 0.0 {
                let g = &mut p.world.grains;
                g.radius[k] -= dr;
                self.stage_shrink[k] += dr;
                g.update_mass(k, density);
            }
        }
    }

    /// One shrink step, or up to `left` steps of the stage's equilibration; a stage ends in
    /// equilibrium or at the step cap, and dissolution at the target mass loss or stage cap.
    pub(super) fn tick<D: Dim>(
        &mut self,
        p: &mut Protocol<D>,
        pp: &PaperProtocol,
        left: u64,
    ) -> Transition {
        if self.shrink_left > 0 {
            self.shrink(p);
            self.shrink_left -= 1;
            p.world.step();
            return Transition::Stay(Progress::Running);
        }
        p.equilibrate(&mut self.steps, left, pp.max_steps);
        let balanced = self.steps.is_multiple_of(CHECK_EVERY) && p.balanced(Phase::Dissolving);
        if !(balanced || self.steps >= pp.max_steps) {
            return Transition::Stay(Progress::Running);
        }
        if !balanced {
            p.capped_stages += 1;
        }
        p.last_equilibration_steps = self.steps;
        p.stage += 1;
        p.remove_dissolved();
        p.note_strain_reference();
        p.world.update_time_step(p.scene.file.time.dt, p.fraction);
        let ds = &p.scene.file.dissolution;
        if p.mass_loss() >= ds.target_mass_loss
            || p.stage >= ds.max_stages
            || p.world.grains.is_empty()
        {
            p.events.push(Event::info(format!(
                "dissolution done: ΔM/M0 = {:.3} after {} stages ({} capped)",
                p.mass_loss(),
                p.stage,
                p.capped_stages
            )));
            return Transition::To(PhaseState::Done, Progress::StageDone);
        }
        self.steps = 0;
        self.shrink_left = ds.shrink_steps;
        self.begin_stage(p);
        Transition::Stay(Progress::StageDone)
    }
}

impl<D: Dim> Protocol<D> {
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
    fn rate(&self, sum_fn: f64) -> f64 {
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
        for (_, pos) in &mut self.strain_history {
            let mut k = 0;
            pos.retain(|_| {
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

/// Size a stage by mass: the dissolution time τ at which shrinking every grain by
/// min(rate·τ, cap) removes `want` (in units of ΣR^D), and those shrinkages. When even the caps
/// remove less, τ is the time at which the last grain reaches its cap and every loaded grain
/// shrinks by its cap; with no grain loaded (or nothing wanted) τ = 0 and nothing shrinks.
fn plan_stage<D: Dim>(radius: &[f64], rate: &[f64], cap: &[f64], want: f64) -> (f64, Vec<f64>) {
    let d = D::DIM as i32;
    let shrink = |tau: f64| -> Vec<f64> {
        (0..radius.len())
            .map(|k| (rate[k] * tau).min(cap[k].max(0.0)).min(radius[k]))
            .collect()
    };
    let removed = |dr: &[f64]| -> f64 {
        (0..radius.len())
            .map(|k| radius[k].powi(d) - (radius[k] - dr[k]).powi(d))
            .sum()
    };
    // Beyond the longest time to reach a cap, nothing changes.
    let t_max = (0..radius.len())
        .filter(|&k| rate[k] > 0.0)
        .map(|k| cap[k].max(0.0).min(radius[k]) / rate[k])
        .fold(0.0_f64, f64::max);
    if t_max <= 0.0 || want <= 0.0 {
        return (0.0, vec![0.0; radius.len()]);
    }
    let full = shrink(t_max);
    if removed(&full) <= want {
        return (t_max, full);
    }
    // Removed mass grows monotonically with τ: bisect to a relative 1e-12.
    let (mut lo, mut hi) = (0.0, t_max);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if removed(&shrink(mid)) < want {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo <= 1e-12 * hi {
            break;
        }
    }
    (hi, shrink(hi))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::{D2, D3};

    fn removed(d: i32, r: &[f64], dr: &[f64]) -> f64 {
        r.iter()
            .zip(dr)
            .map(|(&r, &x)| r.powi(d) - (r - x).powi(d))
            .sum()
    }

    #[test]
    fn a_stage_sized_by_mass_removes_that_mass_in_proportion_to_the_rates() {
        let r = [1e-3, 0.8e-3, 0.5e-3, 1.2e-3];
        let rate = [2.0, 1.0, 0.0, 4.0];
        let cap = [1.0; 4];
        let m0: f64 = r.iter().map(|x: &f64| x * x).sum();
        let (tau, dr) = plan_stage::<D2>(&r, &rate, &cap, 1e-3 * m0);
        assert!((removed(2, &r, &dr) / (1e-3 * m0) - 1.0).abs() < 1e-9);
        for k in 0..4 {
            assert!((dr[k] - rate[k] * tau).abs() <= 1e-12 * dr[0], "grain {k}");
        }
        assert_eq!(dr[2], 0.0, "an unloaded grain does not dissolve");
        let m03: f64 = r.iter().map(|x: &f64| x.powi(3)).sum();
        let (_, dr3) = plan_stage::<D3>(&r, &rate, &cap, 2e-3 * m03);
        assert!((removed(3, &r, &dr3) / (2e-3 * m03) - 1.0).abs() < 1e-9);
    }

    #[test]
    fn capped_grains_stop_at_their_cap_and_the_others_make_up_the_mass() {
        let r = [1e-3; 3];
        let rate = [1.0, 1.0, 10.0];
        let cap = [1e-5, 1e-5, 1e-6];
        let want = removed(2, &r, &[5e-6, 5e-6, 1e-6]);
        let (tau, dr) = plan_stage::<D2>(&r, &rate, &cap, want);
        assert_eq!(dr[2], 1e-6, "the fast grain is held at its cap");
        assert!((dr[0] / 5e-6 - 1.0).abs() < 1e-9 && dr[1] == dr[0] && dr[0] == tau);
        assert!((removed(2, &r, &dr) / want - 1.0).abs() < 1e-9);
        // More than the caps allow: every loaded grain at its cap.
        let (_, all) = plan_stage::<D2>(&r, &rate, &cap, 1.0);
        assert_eq!(all, cap.to_vec());
        // Nothing loaded: nothing shrinks, and τ = 0.
        assert_eq!(
            plan_stage::<D2>(&r, &[0.0; 3], &cap, want),
            (0.0, vec![0.0; 3])
        );
    }
}
