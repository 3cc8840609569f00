//! Fixtures shared by the tests of the study: settings, synthetic runs and a small study.

use super::analysis::{ConvergeReport, analyse};
use super::ladder::{Factor, Setting};
use super::results::RunData;

/// A setting called `name` that varies `factor`, at fixed values and with no overrides.
pub(super) fn setting(name: &str, factor: Factor) -> Setting {
    Setting {
        name: name.into(),
        factor,
        alpha: 1e-5,
        tolerance: 1e-3,
        inertial_limit: 1e-3,
        time_step: 0.25,
        seed: 1,
        scheme: "staged",
        inertial_target: f64::NAN,
        sets: vec![],
    }
}

/// A run with K0 = 0.5 + a m, porosity = 0.2 − b m, settlement = c m at m = 0, 0.01, …, end.
pub(super) fn run(a: f64, b: f64, c: f64, end: f64, wall: f64) -> RunData {
    let n = (end / 0.01).round() as usize;
    let m: Vec<f64> = (0..=n).map(|i| i as f64 * 0.01).collect();
    RunData {
        k0: m.iter().map(|x| 0.5 + a * x).collect(),
        porosity: m.iter().map(|x| 0.2 - b * x).collect(),
        settlement: m.iter().map(|x| c * x).collect(),
        mass_loss: m,
        wall_time_s: wall,
        wall_time_total_s: wall + 1.0,
        particle_steps: (wall * 1000.0) as u64,
        particle_steps_total: (wall * 1000.0) as u64 + 10,
        band_angle_deg: 50.0,
        capped_stages: 0,
        reused: false,
    }
}

/// `a` equals `b` within 1e-9 relative to 1 + |b|.
pub(super) fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * (1.0 + b.abs())
}

/// A study of six synthetic rows: the reference, two α rows (one within the scatter), a
/// tolerance row and two seeds.
pub(super) fn study() -> ConvergeReport {
    let settings = vec![
        setting("reference", Factor::Reference),
        setting("alpha_x1", Factor::Alpha),
        setting("alpha_x2", Factor::Alpha),
        setting("tol_x10", Factor::Tolerance),
        setting("seed+1", Factor::Seed),
        setting("seed+2", Factor::Seed),
    ];
    let mut seed1 = run(1.02, 0.1, 0.5, 0.3, 95.0);
    seed1.band_angle_deg = f64::NAN;
    let runs = vec![
        run(1.0, 0.1, 0.5, 0.26, 100.0),
        run(1.01, 0.1, 0.5, 0.25, 30.0),  // within the scatter
        run(1.10, 0.1, 0.5, 0.27, 12.0),  // K0 error too large
        run(1.00, 0.1, 0.52, 0.25, 20.0), // settlement error too large
        seed1,
        run(0.99, 0.11, 0.49, 0.25, 90.0), // a cheap seed must not be picked
    ];
    analyse("synthetic", settings, runs, 40).expect("analysis")
}
