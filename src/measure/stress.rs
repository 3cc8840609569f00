//! The average (Love–Weber) stress tensor from contact forces, and the stress ratio K0.
//!
//! `σij = (1/V) Σc fi lj`, with `f` the force grain `i` exerts on grain `j` and `l = xj − xi`
//! the branch vector, so compression is positive: the normal force pushes `j` along `+n`
//! (`fn_ n`), and the tangential force on `j` is `−ft`. Only the symmetric part is returned
//! (contact torques make the raw sum slightly asymmetric). Tensors are 3×3 with the unused
//! row and column zero in 2D; in 2D `V` is an area × 1 m, so `σ` is force per metre of
//! thickness over length, like the wall stresses.

use crate::math::Dim;
use crate::world::GrainContact;

/// A symmetric 3×3 tensor (row-major).
pub type Tensor3 = [[f64; 3]; 3];

/// Force exerted by grain `i` on grain `j` at contact `c`.
#[inline]
pub fn force_on_j<D: Dim>(c: &GrainContact<D>) -> D::Vector {
    c.normal * c.fn_ - c.ft
}

/// Symmetric part of a 3×3 tensor.
pub fn symmetric(t: Tensor3) -> Tensor3 {
    let mut s = [[0.0; 3]; 3];
    for (a, row) in s.iter_mut().enumerate() {
        for (b, v) in row.iter_mut().enumerate() {
            *v = 0.5 * (t[a][b] + t[b][a]);
        }
    }
    s
}

/// Average stress over the volume `volume` (area × 1 m in 2D) from the contacts in it:
/// `σij = (1/V) Σ fi lj`, compression positive, symmetric part. Zero for `volume ≤ 0`.
pub fn contact_stress<D: Dim>(contacts: &[GrainContact<D>], volume: f64) -> Tensor3 {
    let mut sum = [[0.0; 3]; 3];
    if volume <= 0.0 {
        return sum;
    }
    for c in contacts {
        let f = D::to_xyz(force_on_j(c));
        let l = D::to_xyz(c.branch);
        for (a, row) in sum.iter_mut().enumerate() {
            for (b, v) in row.iter_mut().enumerate() {
                *v += f[a] * l[b];
            }
        }
    }
    let mut s = symmetric(sum);
    for row in &mut s {
        for v in row {
            *v /= volume;
        }
    }
    s
}

/// Stress ratio `K0 = σh / σv`: the mean of the horizontal diagonal components over the
/// vertical one (`D::VERTICAL`). NaN when the vertical stress is zero.
pub fn stress_ratio_from_tensor<D: Dim>(sigma: &Tensor3) -> f64 {
    let v = sigma[D::VERTICAL][D::VERTICAL];
    let horizontal = (0..D::DIM).filter(|&a| a != D::VERTICAL);
    let h = horizontal.map(|a| sigma[a][a]).sum::<f64>() / (D::DIM - 1) as f64;
    if v == 0.0 { f64::NAN } else { h / v }
}

/// Mean stress `tr σ / DIM` (the pressure, compression positive).
pub fn mean_stress<D: Dim>(sigma: &Tensor3) -> f64 {
    (0..D::DIM).map(|a| sigma[a][a]).sum::<f64>() / D::DIM as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::{D2, D3, VectorOps};
    use glam::DVec2;

    /// Contacts of an `m`^DIM simple cubic lattice of spacing `s`, with a normal force
    /// `force[axis]` on every contact along `axis`.
    fn lattice<D: Dim>(m: usize, s: f64, force: [f64; 3]) -> Vec<GrainContact<D>> {
        let n = m.pow(D::DIM as u32);
        let stride = |axis: usize| m.pow(axis as u32);
        let mut cs = Vec::new();
        for k in 0..n {
            for (axis, &f) in force.iter().enumerate().take(D::DIM) {
                if (k / stride(axis)) % m + 1 < m {
                    let normal = D::unit(axis);
                    cs.push(GrainContact {
                        i: k,
                        j: k + stride(axis),
                        normal,
                        branch: normal * s,
                        fn_: f,
                        ft: D::Vector::ZERO,
                        overlap: 1e-6,
                    });
                }
            }
        }
        cs
    }

    #[test]
    fn square_lattice_stress_is_force_over_spacing() {
        let (m, r) = (10, 0.5e-3);
        let s = 2.0 * r;
        let (fh, fv) = (30.0, 60.0);
        let cs = lattice::<D2>(m, s, [fh, fv, 0.0]);
        let area = (m as f64 * s).powi(2);
        let sigma = contact_stress::<D2>(&cs, area);
        // (m − 1) m contacts per direction, each contributing F s.
        let scale = ((m - 1) * m) as f64 * s / area;
        assert!((sigma[0][0] - fh * scale).abs() < 1e-9);
        assert!((sigma[1][1] - fv * scale).abs() < 1e-9);
        assert_eq!(sigma[0][1], 0.0);
        assert_eq!(sigma[2][2], 0.0);
        assert!((stress_ratio_from_tensor::<D2>(&sigma) - 0.5).abs() < 1e-12);
        // The bulk value F / (2R) (the wall stress), less the missing row of edge contacts.
        let bulk = fv / (2.0 * r);
        assert!((sigma[1][1] - bulk * (m - 1) as f64 / m as f64).abs() < 1e-6 * bulk);
    }

    #[test]
    fn cubic_lattice_stress_ratio() {
        let cs = lattice::<D3>(6, 1.0, [1.0, 3.0, 4.0]);
        let sigma = contact_stress::<D3>(&cs, 216.0);
        let scale = 30.0 / 216.0 * 6.0;
        assert!((sigma[0][0] - scale).abs() < 1e-12);
        assert!((sigma[2][2] - 4.0 * scale).abs() < 1e-12);
        assert!((stress_ratio_from_tensor::<D3>(&sigma) - 0.5).abs() < 1e-12);
        assert!((mean_stress::<D3>(&sigma) - 8.0 / 3.0 * scale).abs() < 1e-12);
    }

    #[test]
    fn tangential_forces_give_shear_stress_of_the_right_sign() {
        // Grain j above grain i, pushed by i towards +x: the top moves right relative to the
        // bottom, a positive σxy. The tangential force on i is then −x.
        let c = GrainContact::<D2> {
            i: 0,
            j: 1,
            normal: DVec2::Y,
            branch: DVec2::Y * 2.0,
            fn_: 10.0,
            ft: DVec2::new(-4.0, 0.0),
            overlap: 1e-6,
        };
        let sigma = contact_stress::<D2>(&[c], 4.0);
        assert!((sigma[1][1] - 5.0).abs() < 1e-12);
        assert!((sigma[0][1] - 1.0).abs() < 1e-12 && (sigma[1][0] - 1.0).abs() < 1e-12);
        assert_eq!(sigma[0][0], 0.0);
    }
}
