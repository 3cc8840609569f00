//! Hertz normal force with Mindlin's no-slip tangential stiffness.
//!
//! With E = 2G(1 + ν), the effective moduli are E* = E / (2(1 − ν²)) and G* = G / (2(2 − ν))
//! between two grains, E* = E / (1 − ν²) and G* = G / (2 − ν) against a rigid wall. At overlap δ
//! the contact radius is a = √(R* δ), the normal force F_n = 4/3 E* √R* δ^{3/2} with stiffness
//! S_n = 2E* a, the tangential stiffness S_t = 8G* a, and the restitution dashpots follow
//! Tsuji's form, c = 2√(5/6) ζ √(S m*).
//!
//! **Tangential rescale on unloading** (`tangential_rescale`, on by default). The tangential
//! spring is incremental: F_t ← F_t + S_t v_t Δt. With S_t = 8G* a following the overlap, a
//! contact whose contact radius shrinks (every contact of a dissolving grain) would keep the
//! force it built up on a larger area, more than its stiffness now carries: held at a fixed
//! tangential displacement u_t, its F_t would stay at S_t(a_old) u_t instead of S_t(a) u_t, and a
//! load–unload cycle could give back more energy than it took. So, as Thornton's treatment and
//! LAMMPS's `pair_style granular … tangential mindlin_rescale/force` do, when the contact
//! radius falls from a_old (the contact's last step) to a (now), the stored spring is scaled by
//! S_t(a)/S_t(a_old) = a/a_old before this step's increment is added:
//!
//!   F_t ← F_t · a/a_old  if a < a_old (unloading),   F_t unchanged if a ≥ a_old (loading),
//!
//! then rotated, incremented and capped at μ F_n as usual. At a held tangential displacement
//! the spring then follows Mindlin's no-slip value F_t = 8G* √(R* δ) u_t as δ falls (until it
//! reaches μ F_n and slides), and its elastic energy ½ F_t²/S_t = ½ S_t u_t² falls with S_t
//! instead of growing. On loading the new annulus of the contact carries no tangential traction
//! yet, so the spring is left as it is. The kernel keeps each contact's a of its last step
//! beside the spring (per grain pair and per grain–wall pair) and reuses the a it computes
//! anyway with the overlap: the rescale costs a compare and a division, no square root.

use serde::{Deserialize, Serialize};

use super::{ContactStyle, LawError, in_range, positive};
use crate::physics::LawConsts;

/// The Hertz–Mindlin law's parameters (`style = "hertz_mindlin"`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HertzMindlin {
    /// Shear modulus G of the grains (Pa).
    pub shear_modulus: f64,
    /// Poisson's ratio ν.
    pub poisson: f64,
    /// Scale the tangential spring by a/a_old when the contact radius shrinks from a_old to a
    /// (see the module documentation); `true` unless the scene sets it `false`.
    #[serde(default = "rescale_default")]
    pub tangential_rescale: bool,
}

fn rescale_default() -> bool {
    true
}

/// The effective moduli of [`HertzMindlin`] (Pa).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HertzMindlinCoeffs {
    /// Effective Young's modulus E* between two grains.
    pub e_gg: f64,
    /// E* against a rigid wall.
    pub e_gw: f64,
    /// Effective shear modulus G* between two grains.
    pub g_gg: f64,
    /// G* against a rigid wall.
    pub g_gw: f64,
    /// [`HertzMindlin::tangential_rescale`].
    pub rescale: bool,
}

impl ContactStyle for HertzMindlin {
    type Coeffs = HertzMindlinCoeffs;

    fn validate(&self) -> Result<(), LawError> {
        positive("shear_modulus", self.shear_modulus)?;
        in_range("poisson", self.poisson, 0.0, 0.499)
    }

    fn coeffs(&self) -> HertzMindlinCoeffs {
        let (g, nu) = (self.shear_modulus, self.poisson);
        let e = 2.0 * g * (1.0 + nu);
        HertzMindlinCoeffs {
            e_gg: e / (2.0 * (1.0 - nu * nu)),
            e_gw: e / (1.0 - nu * nu),
            g_gg: g / (2.0 * (2.0 - nu)),
            g_gw: g / (2.0 - nu),
            rescale: self.tangential_rescale,
        }
    }

    /// 2√(5/6) ζ (Tsuji's form).
    #[inline]
    fn dashpot_factor(zeta: f64) -> f64 {
        2.0 * (5.0f64 / 6.0).sqrt() * zeta
    }

    fn default_fraction(&self) -> f64 {
        0.2
    }

    /// `fraction` × the Rayleigh step of the smallest grain, [`rayleigh_time_step`].
    fn critical_time_step(&self, density: f64, _m_min: f64, r_min: f64, fraction: f64) -> f64 {
        fraction * rayleigh_time_step(r_min, density, self.shear_modulus, self.poisson)
    }

    /// a = √(R* δ).
    #[inline(always)]
    fn contact_radius(rstar: f64, delta: f64) -> f64 {
        (rstar * delta).sqrt()
    }

    const KEEPS_CONTACT_RADIUS: bool = true;

    /// a/a_old when the contact unloads (a < a_old) and the rescale is on, else 1: S_t ∝ a, so
    /// this is S_t(a)/S_t(a_old) (see the module documentation). A new contact has a_old = 0.
    #[inline(always)]
    fn spring_scale(k: &HertzMindlinCoeffs, a_old: f64, a: f64) -> f64 {
        if k.rescale && a < a_old {
            a / a_old
        } else {
            1.0
        }
    }

    /// S_n = 2E* a.
    #[inline(always)]
    fn normal_stiffness(k: &HertzMindlinCoeffs, a: f64, wall: bool) -> f64 {
        let e = if wall { k.e_gw } else { k.e_gg };
        2.0 * e * a
    }

    /// ⅔ S_n δ = 4/3 E* √R* δ^{3/2}.
    #[inline(always)]
    fn normal_force(sn: f64, delta: f64) -> f64 {
        2.0 / 3.0 * sn * delta
    }

    /// S_t = 8G* a.
    #[inline(always)]
    fn tangential_stiffness(k: &HertzMindlinCoeffs, a: f64, wall: bool) -> f64 {
        let g = if wall { k.g_gw } else { k.g_gg };
        8.0 * g * a
    }

    /// With a mass-proportional dashpot c_n = γ_n m* a, c_t = γ_t m* a; else Tsuji's
    /// c = 2√(5/6) ζ √(S m*) on each of S_n and S_t.
    #[inline(always)]
    fn dashpots(c: &LawConsts<Self>, sn: f64, st: f64, a: f64, mstar: f64) -> (f64, f64) {
        if c.gamma_n > 0.0 {
            (c.gamma_n * mstar * a, c.gamma_t * mstar * a)
        } else {
            (
                c.restitution_factor * (sn * mstar).sqrt(),
                c.restitution_factor * (st * mstar).sqrt(),
            )
        }
    }

    /// 8/15 E* √R* δ^{5/2}.
    fn normal_energy(k: &HertzMindlinCoeffs, delta: f64, rstar: f64, wall: bool) -> f64 {
        let e = if wall { k.e_gw } else { k.e_gg };
        8.0 / 15.0 * e * rstar.sqrt() * delta.powf(2.5)
    }
}

/// Rayleigh time step Δt_R = π R √(ρ/G) / (0.1631 ν + 0.8766).
pub fn rayleigh_time_step(r: f64, density: f64, shear_modulus: f64, poisson: f64) -> f64 {
    std::f64::consts::PI * r * (density / shear_modulus).sqrt() / (0.1631 * poisson + 0.8766)
}
