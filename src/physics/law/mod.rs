//! Contact laws as styles: one file per law, each a [`ContactStyle`].
//!
//! A style is the struct of a law's scene parameters (`law = { style = "linear", kn = …, ks = … }`)
//! and knows everything that depends on the law: the validation of its parameters, the
//! coefficients it derives from them, its normal force and stiffness and its tangential
//! stiffness at an overlap, its dashpots, its elastic energy, its critical time step and its
//! default fraction of that step. What every law shares (the tangential spring's rotation and
//! Coulomb cap, the dashpots' use) is in [`super::contact`], generic over the style and
//! monomorphised, so the hot loop carries no branch on the law.
//!
//! The scene's [`ContactLaw`] names a style; `with_style!` is the one place that dispatches
//! on it. Adding a law means a file here (a struct implementing [`ContactStyle`]), a variant of
//! [`ContactLaw`] holding it and one arm in `with_style!`.

mod hertz_mindlin;
mod linear;

pub use hertz_mindlin::{HertzMindlin, HertzMindlinCoeffs, rayleigh_time_step};
pub use linear::Linear;

use std::fmt::Debug;

#[cfg(doc)]
use super::ContactLaw;
use super::LawConsts;

/// A law parameter out of range: its key under `material.law` and what is allowed.
#[derive(Clone, Debug, PartialEq)]
pub struct LawError {
    /// The parameter (`kn`, `poisson`, …).
    pub key: &'static str,
    /// What is wrong and what is allowed.
    pub message: String,
}

/// A contact law. The associated functions without `self` are the kernel's: they take the
/// coefficients precomputed once per step ([`ContactStyle::coeffs`], kept in [`LawConsts`]).
///
/// Conventions: `delta > 0` is the overlap, `rstar` the effective radius R* = RᵢRⱼ/(Rᵢ+Rⱼ) (the
/// grain's radius against a wall), `a` the contact radius from [`ContactStyle::contact_radius`],
/// `wall` whether the other body is a rigid wall.
pub trait ContactStyle: Copy + Debug + PartialEq + Send + Sync + 'static {
    /// The coefficients the law derives from its parameters.
    type Coeffs: Copy + Debug + PartialEq + Send + Sync;

    /// Check the parameters (the scene's validation).
    fn validate(&self) -> Result<(), LawError>;

    /// The coefficients of [`LawConsts::law`].
    fn coeffs(&self) -> Self::Coeffs;

    /// The factor of the restitution dashpot for damping ratio ζ (see [`ContactStyle::dashpots`]).
    fn dashpot_factor(zeta: f64) -> f64;

    /// The time-step fraction used when the scene sets none (see
    /// [`ContactStyle::critical_time_step`]).
    fn default_fraction(&self) -> f64;

    /// `fraction` of the critical time step of the smallest grain, of mass `m_min` and radius
    /// `r_min`, for grains of `density`.
    fn critical_time_step(&self, density: f64, m_min: f64, r_min: f64, fraction: f64) -> f64;

    /// The contact radius a = √(R* δ) that the stiffnesses depend on, or 0 for a law whose
    /// stiffnesses do not (the kernel computes it with the pair's geometry).
    fn contact_radius(rstar: f64, delta: f64) -> f64;

    /// Whether the kernel keeps each contact's radius of its last step in contact for
    /// [`ContactStyle::spring_scale`] (per pair, beside the tangential spring). A law that
    /// leaves this `false` has no such array read or written in its hot loop.
    const KEEPS_CONTACT_RADIUS: bool = false;

    /// The factor the stored tangential spring is scaled by before this step's increment,
    /// given the contact radius `a_old` of the contact's last step in contact (0 for a new
    /// contact) and `a` now. Read only when [`ContactStyle::KEEPS_CONTACT_RADIUS`].
    #[inline(always)]
    fn spring_scale(_k: &Self::Coeffs, _a_old: f64, _a: f64) -> f64 {
        1.0
    }

    /// Normal stiffness S_n = dF_n/dδ (N/m).
    fn normal_stiffness(k: &Self::Coeffs, a: f64, wall: bool) -> f64;

    /// Elastic normal force (N) at overlap `delta`, given the normal stiffness `sn` there.
    fn normal_force(sn: f64, delta: f64) -> f64;

    /// Tangential stiffness S_t (N/m) of the incremental tangential spring.
    fn tangential_stiffness(k: &Self::Coeffs, a: f64, wall: bool) -> f64;

    /// Normal and tangential dashpot coefficients (N s/m) given the stiffnesses `sn`, `st`, the
    /// contact radius and the effective mass m* (the grain's mass against a wall).
    fn dashpots(c: &LawConsts<Self>, sn: f64, st: f64, a: f64, mstar: f64) -> (f64, f64);

    /// Elastic energy of the normal spring (J).
    fn normal_energy(k: &Self::Coeffs, delta: f64, rstar: f64, wall: bool) -> f64;

    /// Elastic energy of a contact (J): the normal spring's plus the tangential spring's
    /// ½ |F_t|² / S_t, where `ft2` is |F_t|².
    #[inline]
    fn elastic_energy(k: &Self::Coeffs, delta: f64, rstar: f64, ft2: f64, wall: bool) -> f64 {
        let kt = Self::tangential_stiffness(k, Self::contact_radius(rstar, delta), wall);
        let tangential = if kt > 0.0 { 0.5 * ft2 / kt } else { 0.0 };
        Self::normal_energy(k, delta, rstar, wall) + tangential
    }
}

/// Evaluate `$body` with `$s` bound to the style of the [`ContactLaw`] `$law` (a
/// [`ContactStyle`] of its own concrete type in each arm, so that generic code called from
/// `$body` is monomorphised per law). The one dispatch on the law.
macro_rules! with_style {
    ($law:expr, $s:ident => $body:expr) => {
        match $law {
            $crate::physics::ContactLaw::Linear($s) => $body,
            $crate::physics::ContactLaw::HertzMindlin($s) => $body,
        }
    };
}
pub(crate) use with_style;

/// `v` must be a positive number.
pub(crate) fn positive(key: &'static str, v: f64) -> Result<(), LawError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(LawError {
            key,
            message: format!("must be a positive number, got {v}"),
        })
    }
}

/// `v` must lie in `[lo, hi]`.
pub(crate) fn in_range(key: &'static str, v: f64, lo: f64, hi: f64) -> Result<(), LawError> {
    if v.is_finite() && v >= lo && v <= hi {
        Ok(())
    } else {
        Err(LawError {
            key,
            message: format!("must lie in [{lo}, {hi}], got {v}"),
        })
    }
}
