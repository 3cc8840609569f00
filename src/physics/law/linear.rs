//! Linear springs: F_n = k_n δ, an incremental tangential spring of stiffness k_s.

use serde::{Deserialize, Serialize};

use super::{ContactStyle, LawError, positive};
use crate::physics::LawConsts;

/// The linear law's parameters (`style = "linear"`), which are also its coefficients.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Linear {
    /// Normal stiffness k_n (N/m).
    pub kn: f64,
    /// Tangential (shear) stiffness k_s (N/m).
    pub ks: f64,
}

impl ContactStyle for Linear {
    type Coeffs = Linear;

    fn validate(&self) -> Result<(), LawError> {
        positive("kn", self.kn)?;
        positive("ks", self.ks)
    }

    fn coeffs(&self) -> Linear {
        *self
    }

    /// 2ζ: the normal dashpot c_n = 2ζ √(m* k_n).
    #[inline]
    fn dashpot_factor(zeta: f64) -> f64 {
        2.0 * zeta
    }

    /// The paper's Δt = 0.6 √(m/K) uses PFC's particle stiffness K, the sum of the grain's
    /// contact stiffnesses (≈ 5–6 k in a dense packing): ≈ 0.25 √(m/k) per contact.
    fn default_fraction(&self) -> f64 {
        0.25
    }

    /// Δt = f √(m_min / k), k the larger of k_n and k_s (the paper's Δt = 0.6 √(m/K)).
    fn critical_time_step(&self, _density: f64, m_min: f64, _r_min: f64, fraction: f64) -> f64 {
        fraction * (m_min / self.kn.max(self.ks)).sqrt()
    }

    #[inline(always)]
    fn contact_radius(_rstar: f64, _delta: f64) -> f64 {
        0.0
    }

    #[inline(always)]
    fn normal_stiffness(k: &Linear, _a: f64, _wall: bool) -> f64 {
        k.kn
    }

    /// k_n δ.
    #[inline(always)]
    fn normal_force(sn: f64, delta: f64) -> f64 {
        sn * delta
    }

    #[inline(always)]
    fn tangential_stiffness(k: &Linear, _a: f64, _wall: bool) -> f64 {
        k.ks
    }

    /// c_n = γ_n m* with a mass-proportional dashpot, else 2ζ √(m* k_n); c_t = γ_t m*.
    #[inline(always)]
    fn dashpots(c: &LawConsts<Self>, sn: f64, _st: f64, _a: f64, mstar: f64) -> (f64, f64) {
        let cn = if c.gamma_n > 0.0 {
            c.gamma_n * mstar
        } else {
            c.restitution_factor * (mstar * sn).sqrt()
        };
        (cn, c.gamma_t * mstar)
    }

    /// ½ k_n δ².
    fn normal_energy(k: &Linear, delta: f64, _rstar: f64, _wall: bool) -> f64 {
        0.5 * k.kn * delta * delta
    }
}
