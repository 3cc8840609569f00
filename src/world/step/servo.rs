//! Stage 4, servo: servo walls set the velocity they move at in the next drift from the stress
//! they measured in the contacts.

use super::super::{WallMode, World};
use crate::math::Dim;

/// Servo gain `a` of v = a A (σ_target − σ) / (k_sum Δt), and the cap on a servo wall's travel
/// per step, as a fraction of the mean grain radius.
pub const SERVO_GAIN: f64 = 0.5;
/// See [`SERVO_GAIN`].
pub const SERVO_MAX_STEP: f64 = 1e-3;
/// Smallest relative stress error used for the soft servo's cap (so it never stalls).
pub const SERVO_SOFT_FLOOR: f64 = 3e-3;

impl<D: Dim> World<D> {
    /// Servo walls: v = a A (σ_target − σ) / (k_sum Δt) towards the grains, with a =
    /// [`SERVO_GAIN`], A the wall's area, σ the stress it measured and k_sum the summed normal
    /// stiffness of its contacts, capped at [`SERVO_MAX_STEP`] mean radii per step. With
    /// `servo_soft` (compaction) the cap shrinks with the square of the relative stress error,
    /// so that the wall arrives at the target slowly: a wall still moving fast when the target
    /// is reached overshoots it (the stress it measures lags the packing by a wave transit), and
    /// backing off leaves a locked-in horizontal stress (K0 > 1).
    pub(super) fn servo(&mut self) {
        if !self
            .walls
            .iter()
            .any(|w| matches!(w.mode, WallMode::Servo { .. }))
        {
            return;
        }
        let (lo, hi) = self.wall_box();
        let n = self.grains.len().max(1) as f64;
        let r_mean = self.grains.radius.iter().sum::<f64>() / n;
        let cap = SERVO_MAX_STEP * r_mean / self.dt;
        for wall in &mut self.walls {
            if let WallMode::Servo { stress } = wall.mode {
                let area = D::cross_section(hi - lo, wall.axis);
                let measured = wall.force / area;
                let cap = if self.servo_soft && stress > 0.0 {
                    let e = ((stress - measured) / stress)
                        .abs()
                        .clamp(SERVO_SOFT_FLOOR, 1.0);
                    cap * e * e
                } else {
                    cap
                };
                let inward = if wall.stiffness > 0.0 {
                    SERVO_GAIN * area * (stress - measured) / (wall.stiffness * self.dt)
                } else {
                    cap
                };
                wall.velocity = wall.side.inward() * inward.clamp(-cap, cap);
            }
        }
    }

    /// The box spanned by the present walls (absent walls: the grains' extent).
    pub fn wall_box(&self) -> (D::Vector, D::Vector) {
        self.bounds()
    }

    /// Normal stress on wall `w` (Pa; force per unit length in 2D of unit thickness).
    pub fn wall_stress(&self, w: usize) -> f64 {
        let (lo, hi) = self.wall_box();
        let wall = &self.walls[w];
        wall.force / D::cross_section(hi - lo, wall.axis)
    }
}
