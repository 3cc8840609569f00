//! The single-pair force function shared by the step loop and the tests, generic over the
//! contact law's [`ContactStyle`].
//!
//! Conventions: `n` is the unit normal from body *i* to body *j* (for a wall, from the grain
//! towards the wall), `delta > 0` the overlap, `vrel` the velocity of *j*'s surface relative to
//! *i*'s at the contact point. The tangential spring `ft` is the tangential force on *i*; it is
//! first scaled by [`ContactStyle::spring_scale`] (Hertz–Mindlin: by a/a_old when the contact
//! radius shrank since the last step, see `law/hertz_mindlin.rs`), rotated into the current
//! tangent plane (magnitude kept), incremented by `S_t v_t Δt`, and capped at `μ F_n`, the
//! capped value being kept as the new spring state (|F_t| ≤ μ F_n, F_t = spring + c_t v_t).

use super::{ContactStyle, Material, damping_ratio};
use crate::math::{Dim, VectorOps};

/// Constants of a material's contact law `S`, precomputed once per step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LawConsts<S: ContactStyle> {
    /// The law's own coefficients (stiffnesses or moduli).
    pub law: S::Coeffs,
    /// Dashpot factor from the restitution, [`ContactStyle::dashpot_factor`] of ζ: 2ζ (linear)
    /// or 2√(5/6)·ζ (Hertz, Tsuji's form).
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

impl<S: ContactStyle> LawConsts<S> {
    /// Precompute from the law's style, a material and the current time step.
    pub fn new(style: &S, m: &Material, dt: f64) -> Self {
        let zeta = if m.damping.gamma_n > 0.0 {
            0.0
        } else {
            damping_ratio(m.damping.restitution)
        };
        Self {
            law: style.coeffs(),
            restitution_factor: S::dashpot_factor(zeta),
            gamma_n: m.damping.gamma_n,
            gamma_t: m.damping.gamma_t,
            mu: m.friction,
            dt,
            needs_mass: m.damping.gamma_n > 0.0 || m.damping.gamma_t > 0.0 || zeta > 0.0,
        }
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
    /// Effective radius R* (R for a wall); read only by a law whose stiffness depends on it.
    pub rstar: f64,
    /// Effective mass m* (m for a wall); read only when [`LawConsts::needs_mass`].
    pub mstar: f64,
    /// Tangential spring force on i from the previous step.
    pub ft_old: D::Vector,
    /// Contact radius of the contact's last step in contact (0 for a new contact); read only
    /// by a law that [keeps it](ContactStyle::KEEPS_CONTACT_RADIUS).
    pub a_old: f64,
    /// Coulomb friction coefficient of this pair.
    pub mu: f64,
    /// Against a rigid wall (for Hertz–Mindlin, the moduli against a rigid body).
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

/// The force of one contact (grain–grain or grain–wall) under law `S`: a pure function.
#[inline(always)]
pub fn pair_force<S: ContactStyle, D: Dim>(c: &LawConsts<S>, p: &PairInput<D>) -> PairOutput<D> {
    pair_force_a(c, p, S::contact_radius(p.rstar, p.delta))
}

/// [`pair_force`] given the contact radius `a` ([`ContactStyle::contact_radius`] of `p.rstar`
/// and `p.delta`, which this does not read), so that a caller can compute the geometry of
/// several pairs first and overlap their square roots.
#[inline(always)]
pub fn pair_force_a<S: ContactStyle, D: Dim>(
    c: &LawConsts<S>,
    p: &PairInput<D>,
    a: f64,
) -> PairOutput<D> {
    let k = pair_coeffs(c, a, p.mstar, p.wall);
    let scale = if S::KEEPS_CONTACT_RADIUS {
        S::spring_scale(&c.law, p.a_old, a)
    } else {
        1.0
    };
    pair_force_with(c, p, k, scale)
}

/// The stiffnesses and dashpots of a contact: what [`pair_force_with`] needs of the law beyond
/// the overlap, a function of the contact radius and effective mass alone.
#[derive(Clone, Copy, Debug, Default)]
pub struct PairCoeffs {
    /// Normal stiffness S_n (N/m).
    pub kn: f64,
    /// Tangential stiffness S_t (N/m).
    pub kt: f64,
    /// Normal and tangential dashpots (N s/m).
    pub cn: f64,
    pub ct: f64,
}

/// [`PairCoeffs`] at contact radius `a` and effective mass `mstar`. Straight-line code, so the
/// kernel can compute it for a window of pairs at once (its square roots side by side).
#[inline(always)]
pub fn pair_coeffs<S: ContactStyle>(
    c: &LawConsts<S>,
    a: f64,
    mstar: f64,
    wall: bool,
) -> PairCoeffs {
    let kn = S::normal_stiffness(&c.law, a, wall);
    let kt = S::tangential_stiffness(&c.law, a, wall);
    let (cn, ct) = S::dashpots(c, kn, kt, a, mstar);
    PairCoeffs { kn, kt, cn, ct }
}

/// [`pair_force_a`] from the contact's [`PairCoeffs`] and the factor its stored spring is
/// scaled by first ([`ContactStyle::spring_scale`]; 1 for a law that does not keep the contact
/// radius). The same operations in the same order: the same bits.
#[inline(always)]
pub fn pair_force_with<S: ContactStyle, D: Dim>(
    c: &LawConsts<S>,
    p: &PairInput<D>,
    k: PairCoeffs,
    scale: f64,
) -> PairOutput<D> {
    let mut spring = p.ft_old;
    if S::KEEPS_CONTACT_RADIUS {
        spring = spring * scale;
    }
    pair_force_rotated(c, p, k, rotate_spring(spring, p.n))
}

/// The stored spring rotated into the tangent plane of the unit normal `n`, keeping its
/// magnitude. The projection shortens it by O(θ²) for a frame that turned by θ; the magnitude
/// is restored only when that is measurable (a relative 1e-12), which spares a square root in
/// quasi-static contacts.
#[inline(always)]
pub fn rotate_spring<V: VectorOps>(mut spring: V, n: V) -> V {
    let along = spring.dot(n);
    if along != 0.0 {
        let old2 = spring.length_squared();
        spring -= n * along;
        let new2 = old2 - along * along;
        if new2 > 0.0 && along * along > 1e-12 * old2 {
            spring = spring * (old2 / spring.length_squared()).sqrt();
        }
    }
    spring
}

/// [`pair_force_with`] from the stored spring already scaled and rotated ([`rotate_spring`]):
/// the increment, the dashpots and the Coulomb cap.
#[inline(always)]
pub fn pair_force_rotated<S: ContactStyle, D: Dim>(
    c: &LawConsts<S>,
    p: &PairInput<D>,
    k: PairCoeffs,
    spring: D::Vector,
) -> PairOutput<D> {
    contact_force::<S, D, false>(c, p.n, p.delta, p.vrel, p.mu, k, spring)
}

/// [`pair_force_rotated`] from the unit normal, overlap, relative surface velocity and
/// friction alone. `SELECT` computes both outcomes of the Coulomb cap and keeps one (a select
/// in place of the branch), so that a loop over several pairs has no branch and the compiler
/// runs it several pairs per instruction; either way the same operations give the same bits.
#[inline(always)]
pub fn contact_force<S: ContactStyle, D: Dim, const SELECT: bool>(
    c: &LawConsts<S>,
    n: D::Vector,
    delta: f64,
    vrel: D::Vector,
    mu: f64,
    k: PairCoeffs,
    mut spring: D::Vector,
) -> PairOutput<D> {
    let PairCoeffs { kn, kt, cn, ct } = k;
    let vn = vrel.dot(n);
    let vt = vrel - n * vn;
    let f_el = S::normal_force(kn, delta);
    // Approaching (vn < 0) the dashpot adds to the repulsion.
    let fn_ = f_el - cn * vn;
    spring += vt * (kt * c.dt);
    let damp = vt * ct;
    let mut ft = spring + damp;
    let fmax = mu * fn_.max(0.0);
    let ft2 = ft.length_squared();
    if SELECT {
        // ft2 > fmax² ≥ 0 implies ft2 > 0: the branch's inner test always holds there.
        let cap = ft2 > fmax * fmax;
        let capped = ft * (fmax / ft2.sqrt());
        spring = if cap { capped - damp } else { spring };
        ft = if cap { capped } else { ft };
    } else if ft2 > fmax * fmax {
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
        force_i: ft - n * fn_,
        cross: D::cross(n, ft),
        kn,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::D3;
    use crate::physics::{ContactLaw, Damping, HertzMindlin, Linear, Material};
    use glam::DVec3;

    fn linear(friction: f64) -> LawConsts<Linear> {
        let law = Linear { kn: 1e6, ks: 1e6 };
        let m = Material {
            density: 1000.0,
            friction,
            law: ContactLaw::Linear(law),
            damping: Damping::default(),
        };
        LawConsts::new(&law, &m, 1e-6)
    }

    /// The paper's 3D Hertz–Mindlin law and the material around it.
    fn paper_hertz() -> (HertzMindlin, Material) {
        let m = Material::paper_3d();
        match m.law {
            ContactLaw::HertzMindlin(h) => (h, m),
            ContactLaw::Linear(_) => unreachable!("the paper's 3D law is Hertz–Mindlin"),
        }
    }

    fn input(delta: f64, vrel: DVec3, ft_old: DVec3, mu: f64) -> PairInput<D3> {
        PairInput {
            n: DVec3::X,
            delta,
            vrel,
            rstar: 0.5,
            mstar: 1.0,
            ft_old,
            a_old: 0.0,
            mu,
            wall: false,
        }
    }

    #[test]
    fn linear_normal_force_is_kn_delta_and_repels_i() {
        let c = linear(0.5);
        let out = pair_force(&c, &input(1e-4, DVec3::ZERO, DVec3::ZERO, 0.5));
        assert!((out.fn_ - 100.0).abs() < 1e-9);
        assert_eq!(out.force_i, DVec3::new(-100.0, 0.0, 0.0));
    }

    #[test]
    fn tangential_spring_drags_i_along_j_and_caps_at_coulomb() {
        let c = linear(0.5);
        // j slides along +y relative to i: i is dragged along +y.
        let out = pair_force(&c, &input(1e-4, DVec3::Y, DVec3::ZERO, 0.5));
        assert!((out.ft_spring.y - 1e6 * 1e-6).abs() < 1e-12);
        // A large slip is capped at μ F_n = 50 N and the spring keeps the capped value.
        let out = pair_force(&c, &input(1e-4, DVec3::Y * 1e9, DVec3::ZERO, 0.5));
        assert!((out.ft_spring.length() - 50.0).abs() < 1e-9);
        assert!((out.cross - D3::cross(DVec3::X, out.ft_spring)).length() < 1e-12);
    }

    #[test]
    fn spring_is_rotated_into_the_tangent_plane_keeping_its_magnitude() {
        let c = linear(0.5);
        let old = DVec3::new(1.0, 1.0, 0.0); // has a normal component after the frame turned
        let out = pair_force(&c, &input(1e-4, DVec3::ZERO, old, 0.5));
        assert!(out.ft_spring.dot(DVec3::X).abs() < 1e-12);
        assert!((out.ft_spring.length() - old.length()).abs() < 1e-12);
    }

    #[test]
    fn hertz_dashpots_follow_the_normal_and_tangential_stiffness() {
        let (h, mut m) = paper_hertz();
        m.damping.restitution = 0.5;
        let c = LawConsts::new(&h, &m, 1e-7);
        let (delta, rstar, mstar): (f64, f64, f64) = (1e-6, 0.6e-3, 2e-5);
        let a = (rstar * delta).sqrt();
        for wall in [false, true] {
            let (e, g) = if wall {
                (c.law.e_gw, c.law.g_gw)
            } else {
                (c.law.e_gg, c.law.g_gg)
            };
            // Approaching at 1 m/s and sliding at 1 m/s with no spring yet: the forces are the
            // dashpots' (plus the elastic normal force), Tsuji's form on Sn = 2E*a, St = 8G*a.
            let mut p = input(delta, DVec3::new(-1.0, 1e-9, 0.0), DVec3::ZERO, 1e9);
            (p.rstar, p.mstar, p.wall) = (rstar, mstar, wall);
            let out = pair_force_a(&c, &p, a);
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
        let (h, m) = paper_hertz();
        let c = LawConsts::new(&h, &m, 1e-7);
        let (delta, rstar) = (1e-6, 0.6e-3);
        let mut p = input(delta, DVec3::ZERO, DVec3::ZERO, 0.5);
        p.rstar = rstar;
        let out = pair_force(&c, &p);
        let e = 2.0 * 2.9e9 * 1.3;
        let e_star = e / (2.0 * (1.0 - 0.09));
        let expect = 4.0 / 3.0 * e_star * rstar.sqrt() * delta.powf(1.5);
        assert!((out.fn_ - expect).abs() < 1e-9 * expect);
        // 4/3 E* for the paper's grains is the 5.524e9 Pa of the LAMMPS deck.
        assert!((4.0 / 3.0 * e_star - 5.524e9).abs() < 1e6);
    }
}
