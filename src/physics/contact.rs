//! The single-pair force function shared by the step loop and the tests.
//!
//! Conventions: `n` is the unit normal from body *i* to body *j* (for a wall, from the grain
//! towards the wall), `delta > 0` the overlap, `vrel` the velocity of *j*'s surface relative to
//! *i*'s at the contact point. The tangential spring `ft` is the tangential force on *i*; it is
//! rotated into the current tangent plane (magnitude kept), incremented by `k_t v_t Δt`, and
//! capped at `μ F_n` (the capped value is kept as the new spring state, REFERENCE §2).

use super::{ContactLaw, Material, damping_ratio};
use crate::math::{Dim, VectorOps};

/// Constants of a material's contact law, precomputed once per step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LawConsts {
    /// Hertz–Mindlin (true) or linear (false).
    pub hertz: bool,
    /// Linear normal and tangential stiffness (N/m).
    pub kn: f64,
    /// Linear tangential stiffness (N/m).
    pub kt: f64,
    /// Hertz effective Young's modulus E* for grain–grain and grain–wall pairs (Pa).
    pub e_gg: f64,
    /// E* against a rigid wall.
    pub e_gw: f64,
    /// Hertz effective shear modulus G* grain–grain.
    pub g_gg: f64,
    /// G* against a rigid wall.
    pub g_gw: f64,
    /// Dashpot factor from the restitution: 2ζ (linear) or 2√(5/6)·ζ (Hertz, Tsuji's form).
    pub restitution_factor: f64,
    /// Mass-proportional normal dashpot γ_n (1/s), when set instead of a restitution.
    pub gamma_n: f64,
    /// Mass-proportional tangential dashpot γ_t (1/s).
    pub gamma_t: f64,
    /// Grain–grain friction.
    pub mu: f64,
    /// The time step (s).
    pub dt: f64,
    /// Whether any dashpot needs the pair's effective mass.
    pub needs_mass: bool,
}

impl LawConsts {
    /// Precompute from a material and the current time step.
    pub fn new(m: &Material, dt: f64) -> Self {
        let zeta = if m.damping.gamma_n > 0.0 {
            0.0
        } else {
            damping_ratio(m.damping.restitution)
        };
        let mut c = Self {
            hertz: false,
            kn: 0.0,
            kt: 0.0,
            e_gg: 0.0,
            e_gw: 0.0,
            g_gg: 0.0,
            g_gw: 0.0,
            restitution_factor: 2.0 * zeta,
            gamma_n: m.damping.gamma_n,
            gamma_t: m.damping.gamma_t,
            mu: m.friction,
            dt,
            needs_mass: m.damping.gamma_n > 0.0 || m.damping.gamma_t > 0.0 || zeta > 0.0,
        };
        match m.law {
            ContactLaw::Linear { kn, ks } => {
                c.kn = kn;
                c.kt = ks;
            }
            ContactLaw::HertzMindlin {
                shear_modulus: g,
                poisson: nu,
            } => {
                let e = 2.0 * g * (1.0 + nu);
                c.hertz = true;
                c.e_gg = e / (2.0 * (1.0 - nu * nu));
                c.e_gw = e / (1.0 - nu * nu);
                c.g_gg = g / (2.0 * (2.0 - nu));
                c.g_gw = g / (2.0 - nu);
                c.restitution_factor = 2.0 * (5.0f64 / 6.0).sqrt() * zeta;
            }
        }
        c
    }
}

/// What one contact needs to know.
#[derive(Clone, Copy, Debug)]
pub struct PairInput<D: Dim> {
    /// Unit normal from i to j.
    pub n: D::Vector,
    /// Overlap (m, > 0).
    pub delta: f64,
    /// Velocity of j's surface relative to i's at the contact point.
    pub vrel: D::Vector,
    /// Effective radius R* (R for a wall).
    pub rstar: f64,
    /// Effective mass m* (m for a wall).
    pub mstar: f64,
    /// Tangential spring force on i from the previous step.
    pub ft_old: D::Vector,
    /// Coulomb friction coefficient of this pair.
    pub mu: f64,
    /// Against a rigid wall (uses the grain-only Hertz moduli).
    pub wall: bool,
}

/// What one contact gives back.
#[derive(Clone, Copy, Debug)]
pub struct PairOutput<D: Dim> {
    /// Normal force (N, positive = repulsion; may be slightly negative while a dashpot pulls).
    pub fn_: f64,
    /// New tangential spring state (force on i).
    pub ft_spring: D::Vector,
    /// Total force on i (normal + tangential + dashpots).
    pub force_i: D::Vector,
    /// n × (tangential force on i): torque on i is R_i times this, on j R_j times this.
    pub cross: D::Angular,
    /// Current normal stiffness dF_n/dδ (N/m), for servo control and time steps.
    pub kn: f64,
}

/// The force of one contact (grain–grain or grain–wall): a pure function.
#[inline(always)]
pub fn pair_force<D: Dim>(c: &LawConsts, p: &PairInput<D>) -> PairOutput<D> {
    if c.hertz {
        pair_force_law::<D, true>(c, p)
    } else {
        pair_force_law::<D, false>(c, p)
    }
}

/// [`pair_force`] with the law fixed at compile time (`HERTZ` must equal `c.hertz`), so the hot
/// loop carries no branch on it. `p.rstar` is read only for Hertz, `p.mstar` only when
/// `c.needs_mass`.
#[inline(always)]
pub fn pair_force_law<D: Dim, const HERTZ: bool>(c: &LawConsts, p: &PairInput<D>) -> PairOutput<D> {
    let a = if HERTZ {
        (p.rstar * p.delta).sqrt()
    } else {
        0.0
    };
    pair_force_law_a::<D, HERTZ>(c, p, a)
}

/// [`pair_force_law`] given the Hertz contact radius `a = √(R* δ)` (ignored for the linear
/// law), so that a caller can compute the geometry of several pairs first and overlap their
/// square roots.
#[inline(always)]
pub fn pair_force_law_a<D: Dim, const HERTZ: bool>(
    c: &LawConsts,
    p: &PairInput<D>,
    a: f64,
) -> PairOutput<D> {
    let vn = p.vrel.dot(p.n);
    let vt = p.vrel - p.n * vn;
    let (f_el, kt, cn, ct, kn) = if HERTZ {
        let (e, g) = if p.wall {
            (c.e_gw, c.g_gw)
        } else {
            (c.e_gg, c.g_gg)
        };
        let sn = 2.0 * e * a;
        let st = 8.0 * g * a;
        let (cn, ct) = if c.gamma_n > 0.0 {
            (c.gamma_n * p.mstar * a, c.gamma_t * p.mstar * a)
        } else {
            (
                c.restitution_factor * (sn * p.mstar).sqrt(),
                c.restitution_factor * (st * p.mstar).sqrt(),
            )
        };
        (2.0 / 3.0 * sn * p.delta, st, cn, ct, sn)
    } else {
        let cn = if c.gamma_n > 0.0 {
            c.gamma_n * p.mstar
        } else {
            c.restitution_factor * (p.mstar * c.kn).sqrt()
        };
        (c.kn * p.delta, c.kt, cn, c.gamma_t * p.mstar, c.kn)
    };
    // Approaching (vn < 0) the dashpot adds to the repulsion.
    let fn_ = f_el - cn * vn;

    // Rotate the spring into the current tangent plane, keeping its magnitude. The projection
    // shortens it by O(θ²) for a frame that turned by θ; the magnitude is restored only when that
    // is measurable (a relative 1e-12), which spares a square root in quasi-static contacts.
    let mut spring = p.ft_old;
    let along = p.ft_old.dot(p.n);
    if along != 0.0 {
        let old2 = p.ft_old.length_squared();
        spring -= p.n * along;
        let new2 = old2 - along * along;
        if new2 > 0.0 && along * along > 1e-12 * old2 {
            spring = spring * (old2 / spring.length_squared()).sqrt();
        }
    }
    spring += vt * (kt * c.dt);
    let damp = vt * ct;
    let mut ft = spring + damp;
    let fmax = p.mu * fn_.max(0.0);
    let ft2 = ft.length_squared();
    if ft2 > fmax * fmax {
        ft = if ft2 > 0.0 {
            ft * (fmax / ft2.sqrt())
        } else {
            ft
        };
        spring = ft - damp;
    }
    PairOutput {
        fn_,
        ft_spring: spring,
        force_i: ft - p.n * fn_,
        cross: D::cross(p.n, ft),
        kn,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::D3;
    use crate::physics::{Damping, Material};
    use glam::DVec3;

    fn linear(friction: f64) -> LawConsts {
        let m = Material {
            density: 1000.0,
            friction,
            law: ContactLaw::Linear { kn: 1e6, ks: 1e6 },
            damping: Damping::default(),
        };
        LawConsts::new(&m, 1e-6)
    }

    fn input(delta: f64, vrel: DVec3, ft_old: DVec3, mu: f64) -> PairInput<D3> {
        PairInput {
            n: DVec3::X,
            delta,
            vrel,
            rstar: 0.5,
            mstar: 1.0,
            ft_old,
            mu,
            wall: false,
        }
    }

    #[test]
    fn linear_normal_force_is_kn_delta_and_repels_i() {
        let c = linear(0.5);
        let out = pair_force::<D3>(&c, &input(1e-4, DVec3::ZERO, DVec3::ZERO, 0.5));
        assert!((out.fn_ - 100.0).abs() < 1e-9);
        assert_eq!(out.force_i, DVec3::new(-100.0, 0.0, 0.0));
    }

    #[test]
    fn tangential_spring_drags_i_along_j_and_caps_at_coulomb() {
        let c = linear(0.5);
        // j slides along +y relative to i: i is dragged along +y.
        let out = pair_force::<D3>(&c, &input(1e-4, DVec3::Y, DVec3::ZERO, 0.5));
        assert!((out.ft_spring.y - 1e6 * 1e-6).abs() < 1e-12);
        // A large slip is capped at μ F_n = 50 N and the spring keeps the capped value.
        let out = pair_force::<D3>(&c, &input(1e-4, DVec3::Y * 1e9, DVec3::ZERO, 0.5));
        assert!((out.ft_spring.length() - 50.0).abs() < 1e-9);
        assert!((out.cross - D3::cross(DVec3::X, out.ft_spring)).length() < 1e-12);
    }

    #[test]
    fn spring_is_rotated_into_the_tangent_plane_keeping_its_magnitude() {
        let c = linear(0.5);
        let old = DVec3::new(1.0, 1.0, 0.0); // has a normal component after the frame turned
        let out = pair_force::<D3>(&c, &input(1e-4, DVec3::ZERO, old, 0.5));
        assert!(out.ft_spring.dot(DVec3::X).abs() < 1e-12);
        assert!((out.ft_spring.length() - old.length()).abs() < 1e-12);
    }

    #[test]
    fn hertz_dashpots_follow_the_normal_and_tangential_stiffness() {
        let mut m = Material::paper_3d();
        m.damping.restitution = 0.5;
        let c = LawConsts::new(&m, 1e-7);
        let (delta, rstar, mstar): (f64, f64, f64) = (1e-6, 0.6e-3, 2e-5);
        let a = (rstar * delta).sqrt();
        for wall in [false, true] {
            let (e, g) = if wall {
                (c.e_gw, c.g_gw)
            } else {
                (c.e_gg, c.g_gg)
            };
            // Approaching at 1 m/s and sliding at 1 m/s with no spring yet: the forces are the
            // dashpots' (plus the elastic normal force), Tsuji's form on Sn = 2E*a, St = 8G*a.
            let mut p = input(delta, DVec3::new(-1.0, 1e-9, 0.0), DVec3::ZERO, 1e9);
            (p.rstar, p.mstar, p.wall) = (rstar, mstar, wall);
            let out = pair_force_law_a::<D3, true>(&c, &p, a);
            let cn = c.restitution_factor * (2.0 * e * a * mstar).sqrt();
            let ct = c.restitution_factor * (8.0 * g * a * mstar).sqrt();
            let f_el = 4.0 / 3.0 * e * a * delta;
            assert!(
                (out.fn_ - (f_el + cn)).abs() < 1e-12 * out.fn_,
                "wall {wall}"
            );
            let ft = out.force_i.y;
            let expect = 1e-9 * (ct + 8.0 * g * a * c.dt);
            assert!(
                (ft - expect).abs() < 1e-9 * expect,
                "wall {wall}: {ft} vs {expect}"
            );
        }
    }

    #[test]
    fn hertz_force_matches_the_closed_form() {
        let m = Material::paper_3d();
        let c = LawConsts::new(&m, 1e-7);
        let (delta, rstar) = (1e-6, 0.6e-3);
        let mut p = input(delta, DVec3::ZERO, DVec3::ZERO, 0.5);
        p.rstar = rstar;
        let out = pair_force::<D3>(&c, &p);
        let e = 2.0 * 2.9e9 * 1.3;
        let e_star = e / (2.0 * (1.0 - 0.09));
        let expect = 4.0 / 3.0 * e_star * rstar.sqrt() * delta.powf(1.5);
        assert!((out.fn_ - expect).abs() < 1e-9 * expect);
        // 4/3 E* for the paper's grains is the 5.524e9 Pa of the LAMMPS deck.
        assert!((4.0 / 3.0 * e_star - 5.524e9).abs() < 1e6);
    }
}
