//! Contact fabric: the fabric tensor `φij = ⟨ni nj⟩` and, in 2D, Rothenburg & Bathurst's
//! second-order Fourier description of contact orientations and normal forces.
//!
//! In 2D the contact density is fitted by `E(θ) = (1/2π)[1 + a cos 2(θ − θa)]`, which gives
//! `φ = ½ I + (a/4)[cos 2θa, sin 2θa; sin 2θa, −cos 2θa]`, hence `a = 2(φ1 − φ2)` from the
//! eigenvalues and `θa` the major eigenvector's direction. The mean normal force per
//! direction is fitted by `⟨fn⟩(θ) = f0[1 + an cos 2(θ − θn)]` by least squares over the
//! polar bins that hold contacts. Only real contacts (overlap > 0) enter; each contact is a
//! diameter, counted at `θ` and `θ + 180°`. Angles are measured from `+x`, anticlockwise.

use std::f64::consts::PI;

use crate::math::{D2, Dim};
use crate::world::GrainContact;

use super::stress::Tensor3;

/// The 2D fabric and force anisotropy of a contact set.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Fabric2 {
    /// Contact-orientation anisotropy `a = 2(φ1 − φ2)`.
    pub a: f64,
    /// Direction of the major principal fabric direction, degrees in `[0, 180)`.
    pub theta_a_deg: f64,
    /// Normal-force anisotropy `an`.
    pub an: f64,
    /// Direction of the largest mean normal force, degrees in `[0, 180)`.
    pub theta_n_deg: f64,
    /// Width of the polar bins (degrees); bin `k` covers `[k w, (k+1) w)`.
    pub bins_deg: f64,
    /// Contact density per bin over 0–360°, per radian: `count / (2 N Δθ)`, so it integrates
    /// to 1 and compares directly with `E(θ)`.
    pub contact_density: Vec<f64>,
    /// Mean normal force of the contacts in each bin (N; 0 for an empty bin).
    pub mean_force: Vec<f64>,
}

/// Fabric tensor `⟨n ⊗ n⟩` over the real contacts (trace 1; zero with no contact).
pub fn fabric_tensor<D: Dim>(contacts: &[GrainContact<D>]) -> Tensor3 {
    let mut phi = [[0.0; 3]; 3];
    let mut n = 0usize;
    for c in contacts.iter().filter(|c| c.overlap > 0.0) {
        let v = D::to_xyz(c.normal);
        for (a, row) in phi.iter_mut().enumerate() {
            for (b, x) in row.iter_mut().enumerate() {
                *x += v[a] * v[b];
            }
        }
        n += 1;
    }
    if n > 0 {
        phi.iter_mut().flatten().for_each(|x| *x /= n as f64);
    }
    phi
}

/// Scalar 3D fabric anisotropy `√(3/2 a'ij a'ij)` with `a' = (15/2) φ'` the deviatoric
/// fabric of the fit `E(n) = (1/4π)(1 + a'ij ni nj)`: 0 for isotropic contacts, 7.5 when
/// all contacts are aligned along one axis.
pub fn deviatoric_anisotropy_3d(phi: &Tensor3) -> f64 {
    let trace = phi[0][0] + phi[1][1] + phi[2][2];
    let mut sum = 0.0;
    for (a, row) in phi.iter().enumerate() {
        for (b, &x) in row.iter().enumerate() {
            let dev = x - if a == b { trace / 3.0 } else { 0.0 };
            sum += (7.5 * dev).powi(2);
        }
    }
    (1.5 * sum).sqrt()
}

/// Eigenvalues `(φ1 ≥ φ2)` of a symmetric 2×2 tensor and the major direction (radians,
/// `[0, π)`).
fn eigen_2x2(xx: f64, xy: f64, yy: f64) -> (f64, f64, f64) {
    let mean = 0.5 * (xx + yy);
    let radius = (0.25 * (xx - yy).powi(2) + xy * xy).sqrt();
    let angle = (0.5 * (2.0 * xy).atan2(xx - yy)).rem_euclid(PI);
    (mean + radius, mean - radius, angle)
}

/// Least-squares fit of `f(θ) = f0 + A cos 2θ + B sin 2θ` to `(θ, f)` samples; returns
/// `(an, θn)` with `an = √(A² + B²)/f0` and `θn = ½ atan2(B, A)` in `[0, π)`.
fn fit_second_harmonic(samples: &[(f64, f64)]) -> (f64, f64) {
    let mut m = glam::DMat3::ZERO;
    let mut rhs = glam::DVec3::ZERO;
    for &(theta, f) in samples {
        let basis = glam::DVec3::new(1.0, (2.0 * theta).cos(), (2.0 * theta).sin());
        m += glam::DMat3::from_cols(basis * basis.x, basis * basis.y, basis * basis.z);
        rhs += basis * f;
    }
    if m.determinant().abs() < 1e-12 * samples.len().max(1).pow(3) as f64 {
        return (0.0, 0.0);
    }
    let x = m.inverse() * rhs;
    if x.x <= 0.0 {
        return (0.0, 0.0);
    }
    let an = x.y.hypot(x.z) / x.x;
    (an, (0.5 * x.z.atan2(x.y)).rem_euclid(PI))
}

/// Rothenburg–Bathurst fabric of 2D contacts with polar bins of `bin_deg` degrees (10° in
/// the paper's plots; rounded so a whole number of bins fills 360°).
pub fn fabric_2d(contacts: &[GrainContact<D2>], bin_deg: f64) -> Fabric2 {
    let bins = (360.0 / bin_deg.max(1e-3)).round().max(1.0) as usize;
    let width = 2.0 * PI / bins as f64;
    let mut count = vec![0u64; bins];
    let mut force = vec![0.0; bins];
    let real: Vec<&GrainContact<D2>> = contacts.iter().filter(|c| c.overlap > 0.0).collect();
    for c in &real {
        let theta = c.normal.y.atan2(c.normal.x);
        for t in [theta, theta + PI] {
            let k = ((t.rem_euclid(2.0 * PI) / width) as usize).min(bins - 1);
            count[k] += 1;
            force[k] += c.fn_;
        }
    }
    let n = real.len();
    let density = count
        .iter()
        .map(|&k| k as f64 / (2.0 * n.max(1) as f64 * width))
        .collect();
    let mean_force: Vec<f64> = force
        .iter()
        .zip(&count)
        .map(|(&f, &k)| if k > 0 { f / k as f64 } else { 0.0 })
        .collect();
    let samples: Vec<(f64, f64)> = (0..bins)
        .filter(|&k| count[k] > 0)
        .map(|k| ((k as f64 + 0.5) * width, mean_force[k]))
        .collect();
    let phi = fabric_tensor(contacts);
    let (p1, p2, theta_a) = eigen_2x2(phi[0][0], phi[0][1], phi[1][1]);
    let (an, theta_n) = fit_second_harmonic(&samples);
    Fabric2 {
        a: if n > 0 { 2.0 * (p1 - p2) } else { 0.0 },
        theta_a_deg: theta_a.to_degrees(),
        an,
        theta_n_deg: theta_n.to_degrees(),
        bins_deg: width.to_degrees(),
        contact_density: density,
        mean_force,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::D3;
    use glam::{DVec2, DVec3};

    fn contact<D: Dim>(normal: D::Vector, fn_: f64) -> GrainContact<D> {
        GrainContact {
            i: 0,
            j: 1,
            normal,
            branch: normal,
            fn_,
            ft: normal * 0.0,
            overlap: 1e-6,
        }
    }

    /// Contacts whose orientations follow `E(θ) ∝ 1 + a cos 2(θ − θa)` exactly, by inverting
    /// the cumulative distribution at evenly spaced quantiles, carrying the forces
    /// `f0[1 + an cos 2(θ − θn)]`.
    fn synthetic(n: usize, a: f64, theta_a: f64, an: f64, theta_n: f64) -> Vec<GrainContact<D2>> {
        (0..n)
            .map(|k| {
                let u = (k as f64 + 0.5) / n as f64 * PI;
                // Solve φ + (a/2) sin 2(φ − θa) + (a/2) sin 2θa = u for φ ∈ [0, π) by Newton.
                let mut t = u;
                for _ in 0..50 {
                    let g = t + 0.5 * a * ((2.0 * (t - theta_a)).sin() + (2.0 * theta_a).sin()) - u;
                    t -= g / (1.0 + a * (2.0 * (t - theta_a)).cos());
                }
                let f = 100.0 * (1.0 + an * (2.0 * (t - theta_n)).cos());
                contact::<D2>(DVec2::new(t.cos(), t.sin()), f)
            })
            .collect()
    }

    #[test]
    fn recovers_known_fabric_and_force_anisotropy() {
        let cs = synthetic(20_000, 0.4, 80f64.to_radians(), 0.6, 95f64.to_radians());
        let f = fabric_2d(&cs, 10.0);
        assert!((f.a - 0.4).abs() < 2e-3, "a = {}", f.a);
        assert!((f.theta_a_deg - 80.0).abs() < 0.2, "θa = {}", f.theta_a_deg);
        assert!((f.an - 0.6).abs() < 0.01, "an = {}", f.an);
        assert!((f.theta_n_deg - 95.0).abs() < 0.5, "θn = {}", f.theta_n_deg);
        assert_eq!(f.contact_density.len(), 36);
        let total: f64 = f
            .contact_density
            .iter()
            .map(|d| d * 10f64.to_radians())
            .sum();
        assert!((total - 1.0).abs() < 1e-12);
        // Diametral symmetry of the polar data.
        assert!((f.mean_force[3] - f.mean_force[21]).abs() < 1e-9);
    }

    #[test]
    fn isotropic_set_has_no_anisotropy() {
        let cs = synthetic(3600, 0.0, 0.0, 0.0, 0.0);
        let f = fabric_2d(&cs, 10.0);
        assert!(f.a < 1e-9 && f.an < 1e-9);
        assert!(fabric_2d(&[], 10.0).a == 0.0);
    }

    #[test]
    fn three_d_fabric_tensor_and_anisotropy() {
        let vertical: Vec<GrainContact<D3>> =
            (0..10).map(|_| contact::<D3>(DVec3::Z, 1.0)).collect();
        let phi = fabric_tensor(&vertical);
        assert_eq!(phi[2][2], 1.0);
        assert!((deviatoric_anisotropy_3d(&phi) - 7.5).abs() < 1e-12);
        // Fibonacci sphere: nearly uniform directions.
        let n = 20_000;
        let golden = PI * (3.0 - 5f64.sqrt());
        let iso: Vec<GrainContact<D3>> = (0..n)
            .map(|k| {
                let z = 1.0 - 2.0 * (k as f64 + 0.5) / n as f64;
                let r = (1.0 - z * z).sqrt();
                let p = golden * k as f64;
                contact::<D3>(DVec3::new(r * p.cos(), r * p.sin(), z), 1.0)
            })
            .collect();
        let phi = fabric_tensor(&iso);
        assert!((phi[0][0] - 1.0 / 3.0).abs() < 1e-3);
        assert!(deviatoric_anisotropy_3d(&phi) < 1e-2);
    }
}
