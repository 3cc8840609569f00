//! The jittered lattices of grains that the synthetic strain fields of the band tests are made
//! on, their random numbers (a fixed linear congruential sequence per seed), the shear zones
//! laid on them and the check of a band found against its zone.
// Each test file uses its own part of this module.
#![allow(dead_code)]

use glam::{DVec2, DVec3};
use psdem::measure::Band;

/// Uniform numbers in [0, 1), the same sequence for the same seed.
pub fn rng(seed: u64) -> impl FnMut() -> f64 {
    let mut s = seed;
    move || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// A jittered square lattice of unit-diameter disks filling `[0, nx] × [0, ny]`.
pub fn lattice_2d(nx: usize, ny: usize, seed: u64) -> Vec<DVec2> {
    let mut r = rng(seed);
    (0..nx * ny)
        .map(|k| {
            let (x, y) = ((k % nx) as f64 + 0.5, (k / nx) as f64 + 0.5);
            DVec2::new(x + 0.3 * (r() - 0.5), y + 0.3 * (r() - 0.5))
        })
        .collect()
}

/// A jittered cubic lattice of unit-diameter spheres filling `[0, nx] × [0, ny] × [0, nz]`.
pub fn lattice_3d([nx, ny, nz]: [usize; 3], seed: u64) -> Vec<DVec3> {
    let mut r = rng(seed);
    (0..nx * ny * nz)
        .map(|k| {
            let c = DVec3::new(
                (k % nx) as f64,
                ((k / nx) % ny) as f64,
                (k / (nx * ny)) as f64,
            );
            c + DVec3::splat(0.5) + DVec3::new(r() - 0.5, r() - 0.5, r() - 0.5) * 0.3
        })
        .collect()
}

/// Slip per unit thickness inside a zone.
pub const GAMMA: f64 = 0.12;

/// The slip of a zone of width `w` at signed distance `d` from its mid-surface.
pub fn slip(d: f64, w: f64) -> f64 {
    GAMMA * d.clamp(-0.5 * w, 0.5 * w)
}

/// A 2D zone through `c` rising at `angle_deg` (0–180, from +x) of width `w`.
pub fn zone_2d(p: DVec2, c: DVec2, angle_deg: f64, w: f64) -> DVec2 {
    let (s, co) = angle_deg.to_radians().sin_cos();
    let (t, n) = (DVec2::new(co, s), DVec2::new(-s, co));
    t * slip((p - c).dot(n), w)
}

/// A 3D plane through `centre` dipping `dip` towards the horizontal azimuth `az_deg`.
pub fn plane_zone(p: DVec3, centre: DVec3, dip: f64, az_deg: f64, w: f64) -> DVec3 {
    let (s, c) = dip.to_radians().sin_cos();
    let (sa, ca) = az_deg.to_radians().sin_cos();
    // Up the dip: horizontal along the azimuth and up; the normal: its perpendicular in the
    // vertical plane of the azimuth.
    let t = DVec3::new(c * ca, c * sa, s);
    let n = DVec3::new(-s * ca, -s * sa, c);
    t * slip((p - centre).dot(n), w)
}

/// Asserts that `b` is a band at `angle` (acute, from the horizontal) of FWHM `width`, within
/// 2° and 1 grain, rising towards `rises`.
pub fn check(b: &Band, angle: f64, width: f64, rises: &str, all: &[Band]) {
    check_within(b, (angle, 2.0), width, rises, all);
}

/// [`check`] with the angle's tolerance given.
pub fn check_within(b: &Band, (angle, tol): (f64, f64), width: f64, rises: &str, all: &[Band]) {
    assert!(
        (b.angle_deg - angle).abs() <= tol,
        "angle {} against {angle}: {all:#?}",
        b.angle_deg
    );
    assert!(
        (b.thickness_grains - width).abs() <= 1.0,
        "FWHM {} against {width}: {all:#?}",
        b.thickness_grains
    );
    assert!(
        b.visible_thickness_grains >= b.thickness_grains,
        "the visible width includes the half-maximum width: {b:?}"
    );
    assert_eq!(b.rises_towards(), rises, "{all:#?}");
}
