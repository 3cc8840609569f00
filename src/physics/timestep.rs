//! Critical time steps.

use super::{ContactStyle, Material, with_style};

/// The stable time step for the smallest grain, of mass `m_min` and radius `r_min`: the law's
/// [`ContactStyle::critical_time_step`], Δt = f √(m_min / k) for linear springs (the paper's
/// Δt = 0.6 √(m/K), k the larger of k_n and k_s) or f times the Rayleigh step
/// π R √(ρ/G) / (0.1631 ν + 0.8766) of the smallest grain for Hertz–Mindlin, with f =
/// `fraction`; a mass-proportional dashpot then caps it at 0.5 / max(γ_n, γ_t).
///
/// `m_min` and `r_min` must be positive; callers floor them so a vanishing grain cannot drive
/// the step to zero (see `protocol::dissolve`).
pub fn critical_time_step(material: &Material, m_min: f64, r_min: f64, fraction: f64) -> f64 {
    let mut dt = with_style!(material.law, s => s.critical_time_step(material.density, m_min, r_min, fraction));
    // A mass-proportional dashpot is explicit too: keep γ Δt well below 2.
    let gamma = material.damping.gamma_n.max(material.damping.gamma_t);
    if gamma > 0.0 {
        dt = dt.min(0.5 / gamma);
    }
    dt
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::rayleigh_time_step;

    #[test]
    fn paper_2d_step_is_point_six_root_m_over_k() {
        let m = Material::paper_2d();
        let mass = 2650.0 * std::f64::consts::PI * 0.4e-3f64.powi(2);
        let dt = critical_time_step(&m, mass, 0.4e-3, 0.6);
        assert!((dt - 0.6 * (mass / 1e8).sqrt()).abs() < 1e-18);
    }

    #[test]
    fn rayleigh_step_of_the_paper_spheres() {
        // 1 mm quartz-like sphere, G = 2.9 GPa, ν = 0.3: πR√(ρ/G)/0.9255 ≈ 3.2448e-6 s.
        let dt = rayleigh_time_step(1e-3, 2650.0, 2.9e9, 0.3);
        assert!((dt - 3.2448e-6).abs() < 1e-9, "{dt}");
    }
}
