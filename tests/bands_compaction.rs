//! Shear bands on the fields a confined dissolution run makes late on: every field is the
//! zero-lateral-strain compaction to ΔM/M0 ≈ 25 % (ε_v = 0.25: each grain's height scaled by
//! 0.75), with grain-scale non-affine noise of 0.02 d̄ per grain, and with or without shear
//! zones on top. The strain is fitted per grain as in a run and the bands are sought on its
//! non-affine part, as a run does.
//!
//! Five of these fail on the band search that read the *total* strain (the measurement before
//! the non-affine strain; run against it with its 3 d̄ fit): there the compaction alone gives
//! γmax ≈ 0.125 everywhere, and a zone of simple shear γ = 0.12 at 56° *lowers* γmax inside it
//! (its shear partly cancels the compaction's: 0.073 against 0.125), so the single bands, the
//! conjugate pair, the band in the 20-grain box and the 3D planes were not found; and the
//! depth gradient under a free surface gave a flat false band. The uniform compaction and the
//! wall layers passed there too: they guard against a search that sees bands where there are
//! none.
//!
//! A zone of width `w` along the unit direction `t` (normal `n`) through `c` displaces a grain
//! at `p` (after the compaction) by `γ clamp((p − c)·n, −w/2, w/2) t`: simple shear γ inside
//! the zone, a rigid offset outside. Its edges are lines along `t`, which the slip maps onto
//! themselves, so the zone in the final positions is at the angle and width it was given.

// Test helpers may panic: a panic here is a failed test with its message.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod synthetic;

use glam::{DMat3, DVec2, DVec3};
use psdem::math::{D2, D3};
use psdem::measure::bands::{Band, BandOptions, BandShape, find_bands};
use psdem::measure::{non_affine_tensors, strain_fit_diameters};
use synthetic::{GAMMA, check, lattice_2d, lattice_3d, plane_zone, rng, zone_2d};

/// The height after the compaction, per unit of height before (ε_v = 0.25).
const HEIGHT: f64 = 0.75;
/// Amplitude of the random non-affine displacement of each grain (in grain diameters).
const NOISE: f64 = 0.02;

/// The reference compacted by `compact`, then displaced by `zones` (of the compacted
/// position), plus noise.
fn moved_2d(
    pos: &[DVec2],
    seed: u64,
    compact: impl Fn(DVec2) -> DVec2,
    zones: impl Fn(DVec2) -> DVec2,
) -> Vec<DVec2> {
    let mut r = rng(seed);
    pos.iter()
        .map(|&p| {
            let q = compact(p);
            let noise = DVec2::new(r() - 0.5, r() - 0.5) * 2.0 * NOISE;
            q + zones(q) + noise
        })
        .collect()
}

fn moved_3d(pos: &[DVec3], seed: u64, zones: impl Fn(DVec3) -> DVec3) -> Vec<DVec3> {
    let mut r = rng(seed);
    pos.iter()
        .map(|&p| {
            let q = DVec3::new(p.x, p.y, HEIGHT * p.z);
            let noise = DVec3::new(r() - 0.5, r() - 0.5, r() - 0.5) * 2.0 * NOISE;
            q + zones(q) + noise
        })
        .collect()
}

fn uniaxial(p: DVec2) -> DVec2 {
    DVec2::new(p.x, HEIGHT * p.y)
}

/// The bands of a 2D field in the box `[0, size]` (unit mean diameter), its strain taken
/// relative to the box's deformation `fh`.
fn bands_2d(pos: &[DVec2], moved: &[DVec2], size: DVec2, fh: DMat3) -> Vec<Band> {
    let radius = vec![0.5; pos.len()];
    let eps = non_affine_tensors::<D2>(pos, moved, &radius, strain_fit_diameters(2), fh);
    find_bands::<D2>(moved, &eps, DVec2::ZERO, size, 1.0, &BandOptions::default())
}

fn bands_3d(pos: &[DVec3], moved: &[DVec3], size: DVec3) -> Vec<Band> {
    let radius = vec![0.5; pos.len()];
    let fh = DMat3::from_diagonal(DVec3::new(1.0, 1.0, HEIGHT));
    let eps = non_affine_tensors::<D3>(pos, moved, &radius, strain_fit_diameters(3), fh);
    find_bands::<D3>(moved, &eps, DVec3::ZERO, size, 1.0, &BandOptions::default())
}

/// The box's deformation under the uniaxial compaction in 2D.
fn compacted() -> DMat3 {
    DMat3::from_diagonal(DVec3::new(1.0, HEIGHT, 1.0))
}

#[test]
fn a_band_on_the_compaction_in_the_paper_box_rising_either_way() {
    // 100 grains across, 75 high after the compaction (the 2D preset's box is about 100 grains
    // wide).
    let pos = lattice_2d(100, 100, 31);
    let size = DVec2::new(100.0, 75.0);
    for (angle, rises) in [(56.0, "+x"), (124.0, "-x")] {
        let c = DVec2::new(50.0, 37.5);
        let moved = moved_2d(&pos, 32, uniaxial, |q| zone_2d(q, c, angle, 8.0));
        let found = bands_2d(&pos, &moved, size, compacted());
        assert_eq!(found.len(), 1, "{angle}°: {found:#?}");
        check(&found[0], 56.0, 8.0, rises, &found);
        assert_eq!(found[0].shape, BandShape::Line);
    }
}

#[test]
fn a_conjugate_pair_on_the_compaction_gives_both_sets() {
    let pos = lattice_2d(100, 100, 33);
    let c = DVec2::new(50.0, 37.5);
    let moved = moved_2d(&pos, 34, uniaxial, |q| {
        zone_2d(q, c, 56.0, 8.0) + zone_2d(q, c, 124.0, 8.0)
    });
    let found = bands_2d(&pos, &moved, DVec2::new(100.0, 75.0), compacted());
    assert_eq!(found.len(), 2, "{found:#?}");
    let mut rises: Vec<String> = found.iter().map(Band::rises_towards).collect();
    rises.sort();
    assert_eq!(rises, ["+x", "-x"], "{found:#?}");
    for b in &found {
        let r = b.rises_towards();
        check(b, 56.0, 8.0, &r, &found);
    }
    assert_ne!(found[0].set, found[1].set, "{found:#?}");
}

#[test]
fn a_band_on_the_compaction_in_a_box_20_grains_across() {
    // The 2D control of the 3D box: 20 grains across, 20 high after the compaction.
    let pos = lattice_2d(20, 27, 35);
    let size = DVec2::new(20.0, 27.0 * HEIGHT);
    let c = 0.5 * size;
    let moved = moved_2d(&pos, 36, uniaxial, |q| zone_2d(q, c, 56.0, 5.0));
    let found = bands_2d(&pos, &moved, size, compacted());
    assert_eq!(found.len(), 1, "{found:#?}");
    check(&found[0], 56.0, 5.0, "+x", &found);
}

#[test]
fn a_3d_plane_on_the_compaction_of_four_strikes() {
    // The 3D preset's box: 20 grains across, 20 high after the compaction.
    let n = 20;
    let pos = lattice_3d([n, n, 27], 37);
    let size = DVec3::new(20.0, 20.0, 27.0 * HEIGHT);
    let centre = 0.5 * size;
    for (az, rises) in [(0.0, "+x"), (90.0, "+y"), (180.0, "-x"), (30.0, "+x")] {
        let moved = moved_3d(&pos, 38, |q| plane_zone(q, centre, 56.0, az, 6.0));
        let found = bands_3d(&pos, &moved, size);
        assert_eq!(found.len(), 1, "azimuth {az}: {found:#?}");
        let b = &found[0];
        assert_eq!(b.shape, BandShape::Plane, "azimuth {az}: {found:#?}");
        check(b, 56.0, 6.0, rises, &found);
        let daz = (b.rise_azimuth_deg - az).rem_euclid(360.0);
        assert!(daz.min(360.0 - daz) <= 3.0, "azimuth {az}: {b:?}");
    }
}

#[test]
fn uniform_compaction_to_a_quarter_has_no_band() {
    let pos = lattice_2d(100, 100, 39);
    let moved = moved_2d(&pos, 40, uniaxial, |_| DVec2::ZERO);
    let found = bands_2d(&pos, &moved, DVec2::new(100.0, 75.0), compacted());
    assert!(found.is_empty(), "{found:#?}");
    let pos = lattice_3d([20, 20, 27], 41);
    let moved = moved_3d(&pos, 42, |_| DVec3::ZERO);
    let found = bands_3d(&pos, &moved, DVec3::new(20.0, 20.0, 27.0 * HEIGHT));
    assert!(found.is_empty(), "{found:#?}");
}

#[test]
fn a_depth_gradient_under_a_free_surface_is_no_band() {
    // The compaction varies with depth, with a layer 12 grains thick at mid-height compacted
    // 10 % more than the rest (the settlement of a free surface is not uniform): a horizontal
    // layer of normal strain, no shear along it. The box's top is the free surface.
    let strain = |y: f64| 0.15 + 0.10 * (-((y - 50.0) / 6.0).powi(2)).exp() + 0.05 * y / 100.0;
    let settled = |y: f64| {
        // y − ∫₀^y ε, by the midpoint rule on steps of 0.05 grain.
        let k = (y / 0.05).ceil().max(1.0) as usize;
        let h = y / k as f64;
        y - (0..k)
            .map(|i| strain((i as f64 + 0.5) * h) * h)
            .sum::<f64>()
    };
    let pos = lattice_2d(100, 100, 43);
    let moved = moved_2d(&pos, 44, |p| DVec2::new(p.x, settled(p.y)), |_| DVec2::ZERO);
    // The box's top is the packing's: the highest grain, then and now.
    let top = |ps: &[DVec2]| ps.iter().map(|p| p.y).fold(0.0, f64::max);
    let (h0, h) = (top(&pos), top(&moved));
    let fh = DMat3::from_diagonal(DVec3::new(1.0, h / h0, 1.0));
    let found = bands_2d(&pos, &moved, DVec2::new(100.0, h), fh);
    assert!(found.is_empty(), "{found:#?}");
}

#[test]
fn a_shear_layer_along_frictionless_walls_is_no_band() {
    // Grains along the two side walls settle further than the rest, in layers 2.5 grains
    // thick: simple shear γ = 0.12 along each wall (as the non-affine field of a
    // zero-lateral-strain run shows), as strong as the bands above.
    let pos = lattice_2d(100, 100, 45);
    let layer = 2.5;
    let sink = |x: f64| {
        let near = |d: f64| GAMMA * (layer - d).max(0.0);
        near(x) + near(100.0 - x)
    };
    let moved = moved_2d(&pos, 46, uniaxial, |q| DVec2::new(0.0, -sink(q.x)));
    let found = bands_2d(&pos, &moved, DVec2::new(100.0, 75.0), compacted());
    assert!(
        found.iter().all(|b| b.angle_deg < 80.0),
        "a vertical band along a wall: {found:#?}"
    );
    assert!(found.is_empty(), "{found:#?}");
}
