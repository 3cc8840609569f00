//! The jittered lattices of grains that the synthetic strain fields of the band tests are made
//! on, and their random numbers (a fixed linear congruential sequence per seed).
// Each test file uses its own part of this module.
#![allow(dead_code)]

use glam::{DVec2, DVec3};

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
