//! Scalar state measures: mass loss, the unbalanced-force ratio, the inertial and agitation
//! numbers.

use crate::math::{Dim, VectorOps};
use crate::world::{GrainContact, WallContact};

/// Normalised mass loss `ΔM/M0 = (ΣR0^k − ΣR^k)/ΣR0^k` (paper eqs. 1–2), `k = 2` in 2D and
/// 3 in 3D. `radius0` and `radius` are slot by slot; pass removed grains as radius 0.
/// 0 when the initial mass is zero.
pub fn mass_loss<D: Dim>(radius0: &[f64], radius: &[f64]) -> f64 {
    let k = D::DIM as i32;
    let m0: f64 = radius0.iter().map(|r| r.max(0.0).powi(k)).sum();
    let m: f64 = radius.iter().map(|r| r.max(0.0).powi(k)).sum();
    if m0 > 0.0 { (m0 - m) / m0 } else { 0.0 }
}

/// Magnitude of a contact's force, `√(fn² + |ft|²)`.
#[inline]
pub fn contact_force_magnitude<D: Dim>(c: &GrainContact<D>) -> f64 {
    (c.fn_ * c.fn_ + c.ft.length_squared()).sqrt()
}

/// Unbalanced-force ratio: mean |net force on a grain| over mean |contact force|, the latter
/// over real contacts (overlap > 0). `net_force` should hold the grains present (omit or
/// exclude removed ones). 0 when there is no real contact.
pub fn unbalanced_force_ratio<D: Dim>(
    net_force: &[D::Vector],
    contacts: &[GrainContact<D>],
) -> f64 {
    let (sum, n) = contacts
        .iter()
        .filter(|c| c.overlap > 0.0)
        .fold((0.0, 0usize), |(s, n), c| {
            (s + contact_force_magnitude(c), n + 1)
        });
    if n == 0 || sum <= 0.0 || net_force.is_empty() {
        return 0.0;
    }
    let net = net_force.iter().map(|f| f.length()).sum::<f64>() / net_force.len() as f64;
    net / (sum / n as f64)
}

/// The inertial number of granular physics, `I = γ̇ d̄ √(ρ/p)`: `strain_rate` γ̇ (1/s, from the
/// wall motion), `mean_diameter` d̄ (m), density ρ and mean stress p (Pa). It compares the
/// time a grain needs to rearrange under p, d̄ √(ρ/p), with the time 1/γ̇ the deformation
/// gives it: below 1e-3 the flow is quasi-static. Infinite for `p ≤ 0` with γ̇ ≠ 0, 0 at rest.
pub fn inertial_number(strain_rate: f64, mean_diameter: f64, density: f64, pressure: f64) -> f64 {
    let rate = strain_rate.abs() * mean_diameter;
    if rate == 0.0 {
        0.0
    } else if pressure <= 0.0 {
        f64::INFINITY
    } else {
        rate * (density / pressure).sqrt()
    }
}

/// Agitation number `v_rms √(ρ/p)` (`v_rms` the grains' root-mean-square speed): the grains'
/// own motion on the inertial number's scale, `I` with γ̇ replaced by `v_rms/d̄`. It is what
/// says a packing is at rest (the walls may be still while grains rattle), the equilibrium
/// criterion `protocol.inertial_limit`. Infinite for `p ≤ 0` with moving grains, 0 at rest.
pub fn agitation_number(v_rms: f64, density: f64, pressure: f64) -> f64 {
    if v_rms == 0.0 {
        0.0
    } else if pressure <= 0.0 {
        f64::INFINITY
    } else {
        v_rms * (density / pressure).sqrt()
    }
}

/// Sum of the normal forces on wall `wall` (N; per metre of thickness in 2D).
pub fn wall_normal_force(contacts: &[WallContact], wall: usize) -> f64 {
    contacts
        .iter()
        .filter(|c| c.wall == wall)
        .map(|c| c.fn_)
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::{D2, D3};
    use glam::DVec2;

    #[test]
    fn mass_loss_in_2d_and_3d() {
        let r0 = [1.0, 1.0];
        let r = [1.0, 0.0];
        assert!((mass_loss::<D2>(&r0, &r) - 0.5).abs() < 1e-12);
        let r = [0.5, 1.0];
        assert!((mass_loss::<D2>(&r0, &r) - 0.375).abs() < 1e-12);
        assert!((mass_loss::<D3>(&r0, &r) - 0.4375).abs() < 1e-12);
        assert_eq!(mass_loss::<D3>(&[], &[]), 0.0);
    }

    #[test]
    fn unbalanced_ratio_inertial_and_agitation_numbers() {
        let c = GrainContact::<D2> {
            i: 0,
            j: 1,
            normal: DVec2::X,
            branch: DVec2::X,
            fn_: 3.0,
            ft: DVec2::new(0.0, 4.0),
            overlap: 1e-6,
        };
        let gap = GrainContact {
            overlap: -1e-9,
            fn_: 100.0,
            ..c
        };
        let net = [DVec2::new(0.05, 0.0), DVec2::new(0.0, 0.15)];
        assert!((unbalanced_force_ratio::<D2>(&net, &[c, gap]) - 0.02).abs() < 1e-12);
        assert_eq!(unbalanced_force_ratio::<D2>(&net, &[gap]), 0.0);
        assert!((agitation_number(1e-3, 2650.0, 1e5) - 1e-3 * (0.0265f64).sqrt()).abs() < 1e-15);
        assert_eq!(agitation_number(0.0, 2650.0, 0.0), 0.0);
        // 1 mm grains at 100 kPa deformed at 6.14/s: I = 6.14 × 1e-3 × √0.0265 ≈ 1e-3.
        let i = inertial_number(6.14, 1e-3, 2650.0, 1e5);
        assert!((i - 6.14e-3 * (0.0265f64).sqrt()).abs() < 1e-15 && (i - 1e-3).abs() < 1e-5);
        assert!((inertial_number(-2.0, 1e-3, 2650.0, 1e5) - i * 2.0 / 6.14).abs() < 1e-15);
        assert_eq!(inertial_number(1.0, 1e-3, 2650.0, 0.0), f64::INFINITY);
        let w = [WallContact {
            grain: 0,
            wall: 3,
            fn_: 2.0,
            overlap: 1e-6,
        }; 3];
        assert_eq!(wall_normal_force(&w, 3), 6.0);
    }
}
