//! Contact laws, damping and the time step.
//!
//! Each contact law is a named style chosen by the scene (`style = "linear"` or
//! `style = "hertz_mindlin"`): a [`ContactStyle`] in a file of its own under `law/`, with a pure
//! single-pair function, [`pair_force`], generic over the style, that the step loop and the tests
//! call alike (in the manner of LAMMPS's `pair_style` and `single()`).

pub mod contact;
pub mod law;
mod timestep;

pub use contact::{
    LawConsts, PairCoeffs, PairInput, PairOutput, contact_force, pair_coeffs, pair_force,
    pair_force_a, pair_force_rotated, pair_force_with, rotate_spring,
};
pub(crate) use law::with_style;
pub use law::{
    ContactStyle, HertzMindlin, HertzMindlinCoeffs, LawError, Linear, rayleigh_time_step,
};
pub use timestep::critical_time_step;

use serde::{Deserialize, Serialize};

/// The normal/tangential force law between grains (and between grains and walls): one
/// [`ContactStyle`] per variant, dispatched on by `with_style!` alone.
#[derive(Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "style", rename_all = "snake_case")]
pub enum ContactLaw {
    /// Linear springs: F_n = k_n δ, incremental tangential spring k_s.
    Linear(Linear),
    /// Hertz normal force F_n = 4/3 E* √R* δ^{3/2} with Mindlin's no-slip tangential stiffness
    /// S_t = 8G* √(R* δ).
    HertzMindlin(HertzMindlin),
}

/// Prints the style alone (`Linear { kn: …, ks: … }`), as the law printed before it was split
/// into styles: checkpoint keys hash this text.
impl std::fmt::Debug for ContactLaw {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        with_style!(self, s => std::fmt::Debug::fmt(s, f))
    }
}

/// Dissipation: viscous dashpots at contacts and local non-viscous (Cundall) damping.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Damping {
    /// Normal coefficient of restitution of a binary impact (0 < e ≤ 1; 1 = no dashpot). Sets
    /// the normal dashpot from the pair's mass and stiffness.
    pub restitution: f64,
    /// Alternative to `restitution`: a mass-proportional normal dashpot, F = −m* γ_n v_n
    /// (LAMMPS `gran/hooke` convention, 1/s). 0 = unused.
    pub gamma_n: f64,
    /// Mass-proportional tangential dashpot γ_t (1/s), used with `gamma_n`.
    pub gamma_t: f64,
    /// Local non-viscous damping coefficient c: F_damp,k = −c |F_k| sign(v_k) (PFC's 0.7;
    /// 0 = none). A relaxation device for quasi-static stages.
    pub local: f64,
}

impl Default for Damping {
    fn default() -> Self {
        Self {
            restitution: 1.0,
            gamma_n: 0.0,
            gamma_t: 0.0,
            local: 0.0,
        }
    }
}

/// Grain material and interaction parameters shared by all grains.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Material {
    /// Density (kg/m³).
    #[serde(default = "default_density")]
    pub density: f64,
    /// Grain–grain Coulomb friction coefficient μ.
    #[serde(default = "default_friction")]
    pub friction: f64,
    /// The contact law.
    pub law: ContactLaw,
    /// Dashpots and local damping.
    #[serde(default)]
    pub damping: Damping,
}

fn default_density() -> f64 {
    2650.0
}
fn default_friction() -> f64 {
    0.5
}

impl Material {
    /// The paper's 2D material: linear springs k_n = k_s = 1e8 N/m, μ = 0.5, ρ = 2650.
    pub fn paper_2d() -> Self {
        Self {
            density: 2650.0,
            friction: 0.5,
            law: ContactLaw::Linear(Linear { kn: 1e8, ks: 1e8 }),
            damping: Damping::default(),
        }
    }

    /// The paper's 3D material: Hertz–Mindlin, G = 2.9 GPa, ν = 0.3, μ = 0.5, ρ = 2650.
    pub fn paper_3d() -> Self {
        Self {
            density: 2650.0,
            friction: 0.5,
            law: ContactLaw::HertzMindlin(HertzMindlin {
                shear_modulus: 2.9e9,
                poisson: 0.3,
                tangential_rescale: true,
            }),
            damping: Damping::default(),
        }
    }
}

/// Damping ratio ζ of a linear spring–dashpot that gives restitution `e`:
/// ζ = −ln e / √(π² + ln² e).
pub fn damping_ratio(e: f64) -> f64 {
    if e >= 1.0 {
        return 0.0;
    }
    let l = e.max(1e-12).ln();
    -l / (std::f64::consts::PI.powi(2) + l * l).sqrt()
}
