//! Critical time steps (REFERENCE §3).

use super::{ContactLaw, Material};

/// The stable time step for the smallest grain: `fraction · √(m_min / k)` for linear springs
/// (the paper's Δt = 0.6√(m/K), with k the larger of k_n and k_s), or `fraction` times the
/// Rayleigh step of the smallest grain for Hertz–Mindlin.
///
/// `m_min` and `r_min` must be positive; callers floor them so a vanishing grain cannot drive
/// the step to zero (see `protocol::dissolve`).
pub fn critical_time_step(material: &Material, m_min: f64, r_min: f64, fraction: f64) -> f64 {
    let mut dt = match material.law {
        ContactLaw::Linear { kn, ks } => fraction * (m_min / kn.max(ks)).sqrt(),
        ContactLaw::HertzMindlin {
            shear_modulus,
            poisson,
        } => fraction * rayleigh_time_step(r_min, material.density, shear_modulus, poisson),
    };
    // A mass-proportional dashpot is explicit too: keep γ Δt well below 2.
    let gamma = material.damping.gamma_n.max(material.damping.gamma_t);
    if gamma > 0.0 {
        dt = dt.min(0.5 / gamma);
    }
    dt
}

/// Rayleigh time step Δt_R = πR√(ρ/G) / (0.1631ν + 0.8766).
pub fn rayleigh_time_step(r: f64, density: f64, shear_modulus: f64, poisson: f64) -> f64 {
    std::f64::consts::PI * r * (density / shear_modulus).sqrt() / (0.1631 * poisson + 0.8766)
}

#[cfg(test)]
mod tests {
    use super::*;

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
