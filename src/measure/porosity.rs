//! Porosity: of a measurement circle (2D) or sphere (3D), and of the wall box.
//!
//! The region porosity uses the exact area (volume) of each grain's intersection with the
//! measurement region (the lens of two circles, or of two balls), so grains cut by the region
//! boundary count in part.

use std::f64::consts::PI;

use crate::math::{Dim, VectorOps};

/// Area of the intersection of two circles of radii `r` and `big_r` whose centres are `d`
/// apart: 0 when disjoint, the smaller disk when one contains the other, the lens otherwise.
pub fn circle_overlap_area(d: f64, r: f64, big_r: f64) -> f64 {
    if r <= 0.0 || big_r <= 0.0 || d >= r + big_r {
        return 0.0;
    }
    if d <= (big_r - r).abs() {
        let m = r.min(big_r);
        return PI * m * m;
    }
    let c1 = ((d * d + r * r - big_r * big_r) / (2.0 * d * r)).clamp(-1.0, 1.0);
    let c2 = ((d * d + big_r * big_r - r * r) / (2.0 * d * big_r)).clamp(-1.0, 1.0);
    let k = (-d + r + big_r) * (d + r - big_r) * (d - r + big_r) * (d + r + big_r);
    r * r * c1.acos() + big_r * big_r * c2.acos() - 0.5 * k.max(0.0).sqrt()
}

/// Volume of the intersection of two spheres of radii `r` and `big_r` whose centres are `d`
/// apart: 0 when disjoint, the smaller ball when one contains the other, the lens otherwise.
pub fn sphere_overlap_volume(d: f64, r: f64, big_r: f64) -> f64 {
    if r <= 0.0 || big_r <= 0.0 || d >= r + big_r {
        return 0.0;
    }
    if d <= (big_r - r).abs() {
        let m = r.min(big_r);
        return 4.0 / 3.0 * PI * m * m * m;
    }
    let h = big_r + r - d;
    let poly =
        d * d + 2.0 * d * r - 3.0 * r * r + 2.0 * d * big_r + 6.0 * r * big_r - 3.0 * big_r * big_r;
    PI * h * h * poly / (12.0 * d)
}

/// Volume of the intersection of a grain (radius `r`) with a measurement region (radius
/// `rm`) at centre distance `d`, in dimension `D` (area × 1 m in 2D).
pub fn grain_region_overlap<D: Dim>(d: f64, r: f64, rm: f64) -> f64 {
    if D::DIM == 2 {
        circle_overlap_area(d, r, rm)
    } else {
        sphere_overlap_volume(d, r, rm)
    }
}

/// Porosity of the measurement circle (2D) or sphere (3D) of radius `rm` at `centre`:
/// `1 − Σ V(grain ∩ region) / V(region)`. Grains of radius ≤ 0 (removed) are skipped.
/// Keep the region several grain diameters from the walls, where the packing is undisturbed.
pub fn region_porosity<D: Dim>(
    pos: &[D::Vector],
    radius: &[f64],
    centre: D::Vector,
    rm: f64,
) -> f64 {
    let region = D::grain_volume(rm);
    if region <= 0.0 {
        return f64::NAN;
    }
    let solid: f64 = pos
        .iter()
        .zip(radius)
        .filter(|&(_, &r)| r > 0.0)
        .map(|(&p, &r)| grain_region_overlap::<D>((p - centre).length(), r, rm))
        .sum();
    1.0 - solid / region
}

/// Porosity of the box `[lo, hi]`: `1 − Σ grain volume / box volume`, the box volume being
/// the product of its extents (an area × 1 m in 2D). Grains are counted whole; the small part
/// of a grain poking through a wall by its contact overlap is ignored.
pub fn box_porosity<D: Dim>(radius: &[f64], lo: D::Vector, hi: D::Vector) -> f64 {
    let volume = D::product(hi - lo);
    if volume <= 0.0 {
        return f64::NAN;
    }
    let solid: f64 = radius
        .iter()
        .filter(|&&r| r > 0.0)
        .map(|&r| D::grain_volume(r))
        .sum();
    1.0 - solid / volume
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::{D2, D3};
    use glam::{DVec2, DVec3};

    /// Area of the disk of radius `r` at distance `d` inside the disk `big_r`, by quadrature
    /// over chords of the first disk.
    fn numeric_circle_overlap(d: f64, r: f64, big_r: f64) -> f64 {
        let n = 200_000;
        let dx = 2.0 * r / n as f64;
        (0..n)
            .map(|k| {
                let x = -r + (k as f64 + 0.5) * dx;
                let half = (r * r - x * x).max(0.0).sqrt();
                // Chord of the big circle at abscissa x (centre at (d, 0)).
                let hb = (big_r * big_r - (x - d) * (x - d)).max(0.0).sqrt();
                2.0 * half.min(hb) * dx
            })
            .sum()
    }

    #[test]
    fn circle_overlap_matches_quadrature_and_limits() {
        for &(d, r, big_r) in &[
            (1.0, 0.8, 0.7),
            (0.3, 0.5, 1.0),
            (1.4, 1.0, 0.5),
            (0.9, 0.5, 0.5),
        ] {
            let exact = circle_overlap_area(d, r, big_r);
            let num = numeric_circle_overlap(d, r, big_r);
            assert!(
                (exact - num).abs() < 1e-6,
                "{d} {r} {big_r}: {exact} vs {num}"
            );
            assert!((exact - circle_overlap_area(d, big_r, r)).abs() < 1e-12);
        }
        assert_eq!(circle_overlap_area(2.0, 1.0, 1.0), 0.0);
        assert!((circle_overlap_area(0.2, 0.5, 2.0) - PI * 0.25).abs() < 1e-12);
        assert!((circle_overlap_area(0.2, 2.0, 0.5) - PI * 0.25).abs() < 1e-12);
        // Continuity at internal tangency.
        let t = circle_overlap_area(1.5 - 1e-9, 0.5, 2.0);
        assert!((t - PI * 0.25).abs() < 1e-6);
    }

    #[test]
    fn sphere_overlap_matches_equal_sphere_lens_and_limits() {
        let (r, d) = (1.0, 0.6);
        // Two equal spheres: V = π (4R + d)(2R − d)² / 12.
        let lens = PI * (4.0 * r + d) * (2.0 * r - d).powi(2) / 12.0;
        assert!((sphere_overlap_volume(d, r, r) - lens).abs() < 1e-12);
        assert_eq!(sphere_overlap_volume(3.0, 1.0, 2.0), 0.0);
        assert!((sphere_overlap_volume(0.5, 1.0, 2.0) - 4.0 / 3.0 * PI).abs() < 1e-12);
        let t = sphere_overlap_volume(1.0 - 1e-9, 1.0, 2.0);
        assert!((t - 4.0 / 3.0 * PI).abs() < 1e-6);
        let a = sphere_overlap_volume(1.7, 0.9, 1.2);
        assert!((a - sphere_overlap_volume(1.7, 1.2, 0.9)).abs() < 1e-12);
    }

    #[test]
    fn hexagonal_packing_porosity_in_a_circle() {
        // Triangular lattice of touching unit-diameter disks: n = 1 − π / (2√3).
        let r = 0.5;
        let mut pos = Vec::new();
        for row in -60..=60 {
            for col in -60..=60 {
                let x = col as f64 + 0.5 * (row & 1) as f64;
                pos.push(DVec2::new(x, row as f64 * 3f64.sqrt() / 2.0));
            }
        }
        let radius = vec![r; pos.len()];
        let n = region_porosity::<D2>(&pos, &radius, DVec2::new(0.1, 0.2), 40.0);
        let expected = 1.0 - PI / (2.0 * 3f64.sqrt());
        assert!((n - expected).abs() < 2e-3, "{n} vs {expected}");
    }

    #[test]
    fn single_grains_in_regions() {
        let pos = [DVec3::ZERO];
        let n = region_porosity::<D3>(&pos, &[1.0], DVec3::new(0.5, 0.0, 0.0), 3.0);
        assert!((n - (1.0 - 1.0 / 27.0)).abs() < 1e-12);
        // A removed grain (radius 0) contributes nothing.
        let n0 = region_porosity::<D3>(&pos, &[0.0], DVec3::ZERO, 3.0);
        assert_eq!(n0, 1.0);
    }

    #[test]
    fn box_porosity_of_a_square_lattice() {
        // One unit-diameter disk per unit cell: n = 1 − π/4.
        let radius = vec![0.5; 100];
        let n = box_porosity::<D2>(&radius, DVec2::ZERO, DVec2::splat(10.0));
        assert!((n - (1.0 - PI / 4.0)).abs() < 1e-12);
        let radius = vec![0.5; 1000];
        let n = box_porosity::<D3>(&radius, DVec3::ZERO, DVec3::splat(10.0));
        assert!((n - (1.0 - PI / 6.0)).abs() < 1e-12);
    }
}
