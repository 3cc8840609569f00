//! The equilibrium measures: the unbalanced-force ratio, mean |net force on a grain| /
//! mean |contact force|, and the agitation number A = v_rms √(ρ/p) (the inertial number
//! I = γ̇ d̄ √(ρ/p) with γ̇ replaced by the grains' own v_rms / d̄), p the confining pressure.
//! The inertial number proper, from the wall motion, is the protocol's (`gauge.rs`).

use crate::math::{Dim, VectorOps};
use crate::world::World;

/// How far from static equilibrium a world is.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Balance {
    /// Mean |net force on a grain| / mean |contact force| (gravity included, damping excluded).
    pub unbalanced_ratio: f64,
    /// Agitation number A = v_rms √(ρ/p): zero only when every grain is still.
    pub agitation: f64,
    /// Root-mean-square grain speed (m/s).
    pub v_rms: f64,
    /// Mean contact force magnitude (N).
    pub mean_contact_force: f64,
    /// Number of grain–grain contacts.
    pub contacts: usize,
}

impl<D: Dim> World<D> {
    /// The quasi-static measures of the current state; `pressure` (Pa) sets the inertial
    /// number's confinement.
    pub fn balance(&self, pressure: f64) -> Balance {
        let g = &self.grains;
        let n = g.len();
        if n == 0 {
            return Balance::default();
        }
        let mut f_sum = 0.0;
        let mut v2 = 0.0;
        for k in 0..n {
            f_sum += g.force[k].length();
            v2 += g.vel[k].length_squared();
        }
        let (mut c_sum, mut count) = (0.0, 0usize);
        for p in 0..self.pairs.len() {
            let fnp = self.pairs.fn_[p];
            if !fnp.is_nan() {
                c_sum += (fnp * fnp + self.pairs.ft[p].length_squared()).sqrt();
                count += 1;
            }
        }
        for &f in &self.wall_fn {
            if f > 0.0 {
                c_sum += f;
                count += 1;
            }
        }
        let mean_c = if count > 0 { c_sum / count as f64 } else { 0.0 };
        let mean_f = f_sum / n as f64;
        let v_rms = (v2 / n as f64).sqrt();
        Balance {
            unbalanced_ratio: if mean_c > 0.0 {
                mean_f / mean_c
            } else if mean_f > 0.0 {
                f64::INFINITY
            } else {
                0.0
            },
            agitation: crate::measure::agitation_number(
                v_rms,
                self.material.density,
                pressure.max(1.0),
            ),
            v_rms,
            mean_contact_force: mean_c,
            contacts: self.pairs.fn_.iter().filter(|f| !f.is_nan()).count(),
        }
    }

    /// Mean compressive stress on the present walls (Pa), the confinement for I.
    pub fn mean_wall_stress(&self) -> f64 {
        let (mut s, mut n) = (0.0, 0);
        for (w, wall) in self.walls.iter().enumerate() {
            if wall.present() {
                s += self.wall_stress(w);
                n += 1;
            }
        }
        if n > 0 { s / n as f64 } else { 0.0 }
    }
}
