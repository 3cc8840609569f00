//! Analysis of a study: each run's curves on a common mass-loss grid, their errors against the
//! reference, the seed scatter, and the cheapest setting within it.

use std::path::PathBuf;

use anyhow::{Context, Result, ensure};

use super::ladder::{Factor, Setting};
use super::results::RunData;

/// The points `(x, y)` with both finite, sorted by `x` (stable, so equal `x` keep file order).
pub fn clean_curve(xs: &[f64], ys: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let mut pts: Vec<(f64, f64)> = xs
        .iter()
        .zip(ys)
        .map(|(&x, &y)| (x, y))
        .filter(|(x, y)| x.is_finite() && y.is_finite())
        .collect();
    pts.sort_by(|a, b| a.0.total_cmp(&b.0));
    pts.into_iter().unzip()
}

/// Linear interpolation of the sorted curve `(xs, ys)` at `q`; NaN outside `[xs[0], xs[last]]`
/// or for an empty curve. Where several points share `x = q`, the first is taken.
pub fn interpolate(xs: &[f64], ys: &[f64], q: f64) -> f64 {
    let n = xs.len().min(ys.len());
    if n == 0 || !(xs[0]..=xs[n - 1]).contains(&q) {
        return f64::NAN;
    }
    let i = xs[..n].partition_point(|&x| x < q);
    if xs[i] == q || i == 0 {
        return ys[i];
    }
    let t = (q - xs[i - 1]) / (xs[i] - xs[i - 1]);
    ys[i - 1] + t * (ys[i] - ys[i - 1])
}

/// `points` mass losses evenly spaced from 0 to `end`, both included.
pub fn mass_loss_grid(points: usize, end: f64) -> Vec<f64> {
    let n = points.max(2);
    (0..n)
        .map(|i| {
            if i + 1 == n {
                end
            } else {
                end * (i as f64 / (n - 1) as f64)
            }
        })
        .collect()
}

/// A run's quantity `ys` (against `xs` = its mass loss) on `grid`.
pub fn on_grid(xs: &[f64], ys: &[f64], grid: &[f64]) -> Vec<f64> {
    let (x, y) = clean_curve(xs, ys);
    grid.iter().map(|&q| interpolate(&x, &y, q)).collect()
}

/// Differences within this fraction of the values are rounding (interpolating one curve on
/// another's stages), not error.
pub const ROUNDING: f64 = 1e-9;

/// RMS and largest magnitude of `run − reference` over the points where both are finite
/// (NaN, NaN when there are none); differences within [`ROUNDING`] count as 0.
pub fn curve_errors(run: &[f64], reference: &[f64]) -> (f64, f64) {
    let diff = |a: f64, b: f64| {
        if (a - b).abs() <= ROUNDING * a.abs().max(b.abs()) {
            0.0
        } else {
            a - b
        }
    };
    let d: Vec<f64> = run
        .iter()
        .zip(reference)
        .map(|(&a, &b)| diff(a, b))
        .filter(|d| d.is_finite())
        .collect();
    if d.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let rms = (d.iter().map(|x| x * x).sum::<f64>() / d.len() as f64).sqrt();
    (rms, d.iter().fold(0.0, |m: f64, x| m.max(x.abs())))
}

/// |angle − reference| when both runs found a band, else NaN.
pub fn band_error(angle_deg: f64, reference_deg: f64) -> f64 {
    (angle_deg - reference_deg).abs()
}

/// The errors of one row (or the seed scatter).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ErrorSet {
    /// RMS error of K0(ΔM/M0).
    pub k0_rms: f64,
    /// Largest error of K0(ΔM/M0).
    pub k0_max: f64,
    /// RMS error of porosity(ΔM/M0).
    pub porosity_rms: f64,
    /// Largest error of porosity(ΔM/M0).
    pub porosity_max: f64,
    /// RMS error of settlement(ΔM/M0).
    pub settlement_rms: f64,
    /// Largest error of settlement(ΔM/M0).
    pub settlement_max: f64,
    /// Error of the final band angle (deg).
    pub band_angle_deg: f64,
}

impl ErrorSet {
    fn fields(&self) -> [f64; 7] {
        [
            self.k0_rms,
            self.k0_max,
            self.porosity_rms,
            self.porosity_max,
            self.settlement_rms,
            self.settlement_max,
            self.band_angle_deg,
        ]
    }

    fn from_fields(f: [f64; 7]) -> Self {
        let [
            k0_rms,
            k0_max,
            porosity_rms,
            porosity_max,
            settlement_rms,
            settlement_max,
            band_angle_deg,
        ] = f;
        Self {
            k0_rms,
            k0_max,
            porosity_rms,
            porosity_max,
            settlement_rms,
            settlement_max,
            band_angle_deg,
        }
    }

    /// Errors of `run` against `reference` on `grid`.
    pub fn between(run: &RunData, reference: &RunData, grid: &[f64]) -> Self {
        let err = |r: &[f64], f: &[f64]| {
            curve_errors(
                &on_grid(&run.mass_loss, r, grid),
                &on_grid(&reference.mass_loss, f, grid),
            )
        };
        let (k0_rms, k0_max) = err(&run.k0, &reference.k0);
        let (porosity_rms, porosity_max) = err(&run.porosity, &reference.porosity);
        let (settlement_rms, settlement_max) = err(&run.settlement, &reference.settlement);
        let band_angle_deg = band_error(run.band_angle_deg, reference.band_angle_deg);
        Self {
            k0_rms,
            k0_max,
            porosity_rms,
            porosity_max,
            settlement_rms,
            settlement_max,
            band_angle_deg,
        }
    }
}

/// The seed scatter: each error's RMS over the seed rows where it is finite (NaN if nowhere).
pub fn seed_scatter(seed_errors: &[ErrorSet]) -> ErrorSet {
    let mut out = [f64::NAN; 7];
    for (k, o) in out.iter_mut().enumerate() {
        let v: Vec<f64> = seed_errors
            .iter()
            .map(|e| e.fields()[k])
            .filter(|x| x.is_finite())
            .collect();
        if !v.is_empty() {
            *o = (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
        }
    }
    ErrorSet::from_fields(out)
}

/// Whether `err` is within `scatter` for the RMS errors of K0, porosity and settlement, judged
/// on those whose scatter is finite; `None` when none is.
pub fn below_scatter(err: &ErrorSet, scatter: &ErrorSet) -> Option<bool> {
    let pairs = [
        (err.k0_rms, scatter.k0_rms),
        (err.porosity_rms, scatter.porosity_rms),
        (err.settlement_rms, scatter.settlement_rms),
    ];
    let judged: Vec<&(f64, f64)> = pairs.iter().filter(|(_, s)| s.is_finite()).collect();
    if judged.is_empty() {
        return None;
    }
    Some(judged.iter().all(|(e, s)| e.is_finite() && e <= s))
}

/// One row of the study.
#[derive(Clone, Debug, PartialEq)]
pub struct ConvergeRow {
    /// The setting it ran at.
    pub setting: Setting,
    /// Its run.
    pub run: RunData,
    /// Its errors against the reference.
    pub err: ErrorSet,
    /// Within the seed scatter (see [`below_scatter`]); `None` for seed rows or without seeds.
    pub below_scatter: Option<bool>,
}

/// The outcome of a study.
#[derive(Clone, Debug, PartialEq)]
pub struct ConvergeReport {
    /// Scene name.
    pub scene: String,
    /// Output folder.
    pub dir: PathBuf,
    /// End of the common mass-loss grid (the smallest final ΔM/M0).
    pub grid_end: f64,
    /// Points of the grid.
    pub grid_points: usize,
    /// The rows in ladder order, the reference first.
    pub rows: Vec<ConvergeRow>,
    /// The seed scatter.
    pub scatter: ErrorSet,
    /// Index in `rows` of the cheapest non-seed row within the seed scatter.
    pub cheapest: Option<usize>,
    /// Notes (capped rungs, capped stages, reused runs).
    pub notes: Vec<String>,
}

impl ConvergeReport {
    /// The cheapest row within the seed scatter.
    pub fn cheapest_row(&self) -> Option<&ConvergeRow> {
        self.cheapest.and_then(|i| self.rows.get(i))
    }
}

/// The lowest-wall-time non-seed row within the seed scatter.
pub fn cheapest(rows: &[ConvergeRow]) -> Option<usize> {
    rows.iter()
        .enumerate()
        .filter(|(_, r)| {
            r.setting.factor != Factor::Seed
                && r.below_scatter == Some(true)
                && r.run.wall_time_s.is_finite()
        })
        .min_by(|a, b| a.1.run.wall_time_s.total_cmp(&b.1.run.wall_time_s))
        .map(|(i, _)| i)
}

/// Errors, seed scatter and the cheapest choice from the runs (`settings[i]` ran as `runs[i]`;
/// the first [`Factor::Reference`] is the reference). Pure.
pub fn analyse(
    scene: &str,
    settings: Vec<Setting>,
    runs: Vec<RunData>,
    grid_points: usize,
) -> Result<ConvergeReport> {
    ensure!(
        settings.len() == runs.len(),
        "{} settings but {} runs",
        settings.len(),
        runs.len()
    );
    let r = settings
        .iter()
        .position(|s| s.factor == Factor::Reference)
        .context("the study has no reference run")?;
    let mut grid_end = f64::INFINITY;
    for (s, run) in settings.iter().zip(&runs) {
        let m = run.mass_loss_final();
        ensure!(
            m > 0.0,
            "setting `{}` lost no mass (final ΔM/M0 = {m}), so it has no curve to compare",
            s.name
        );
        grid_end = grid_end.min(m);
    }
    let grid = mass_loss_grid(grid_points, grid_end);
    let reference = runs[r].clone();
    let mut notes = Vec::new();
    let mut rows: Vec<ConvergeRow> = settings
        .into_iter()
        .zip(runs)
        .map(|(setting, run)| {
            if run.capped_stages > 0 {
                notes.push(format!(
                    "{}: {} stage(s) hit the equilibration step cap (protocol.max_steps) before the tolerance was met",
                    setting.name, run.capped_stages
                ));
            }
            let err = ErrorSet::between(&run, &reference, &grid);
            ConvergeRow { setting, run, err, below_scatter: None }
        })
        .collect();
    let seeds: Vec<ErrorSet> = rows
        .iter()
        .filter(|r| r.setting.factor == Factor::Seed)
        .map(|r| r.err)
        .collect();
    let scatter = seed_scatter(&seeds);
    for row in &mut rows {
        if row.setting.factor != Factor::Seed {
            row.below_scatter = below_scatter(&row.err, &scatter);
        }
    }
    if seeds.is_empty() {
        notes.push("no seed rows, so no seed scatter to judge the errors against".into());
    }
    let cheapest = cheapest(&rows);
    Ok(ConvergeReport {
        scene: scene.to_owned(),
        dir: PathBuf::new(),
        grid_end,
        grid_points: grid.len(),
        rows,
        scatter,
        cheapest,
        notes,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::converge::print_report;
    use crate::converge::test_support::{close, run, setting, study};

    #[test]
    fn interpolation_is_linear_exact_at_nodes_and_nan_outside() {
        let (x, y) = clean_curve(&[0.2, 0.0, f64::NAN, 0.1], &[4.0, 0.0, 9.0, 1.0]);
        assert_eq!(x, vec![0.0, 0.1, 0.2]);
        assert_eq!(y, vec![0.0, 1.0, 4.0]);
        assert_eq!(interpolate(&x, &y, 0.1), 1.0);
        assert!(close(interpolate(&x, &y, 0.05), 0.5));
        assert!(close(interpolate(&x, &y, 0.175), 3.25));
        assert_eq!(interpolate(&x, &y, 0.0), 0.0);
        assert_eq!(interpolate(&x, &y, 0.2), 4.0);
        assert!(interpolate(&x, &y, 0.2001).is_nan());
        assert!(interpolate(&x, &y, -0.1).is_nan());
        assert!(interpolate(&[], &[], 0.0).is_nan());
        // Repeated mass loss (a stage that dissolved nothing) must not divide by zero.
        let v = interpolate(&[0.0, 0.1, 0.1, 0.2], &[0.0, 1.0, 3.0, 5.0], 0.15);
        assert!(close(v, 4.0), "{v}");
    }

    #[test]
    fn nan_rows_are_skipped_per_quantity() {
        let grid = mass_loss_grid(3, 0.2);
        assert_eq!(grid, vec![0.0, 0.1, 0.2]);
        let g = on_grid(&[0.0, 0.1, 0.2], &[1.0, f64::NAN, 3.0], &grid);
        assert_eq!(g, vec![1.0, 2.0, 3.0]);
        let g = on_grid(&[0.0, 0.1, 0.2], &[1.0, 2.0, f64::NAN], &grid);
        assert!(g[2].is_nan() && g[1] == 2.0);
    }

    #[test]
    fn grid_has_the_points_and_ends_exactly() {
        let g = mass_loss_grid(40, 0.237);
        assert_eq!(g.len(), 40);
        assert_eq!(g[0], 0.0);
        assert_eq!(g[39], 0.237);
        assert!(g.windows(2).all(|w| close(w[1] - w[0], 0.237 / 39.0)));
    }

    #[test]
    fn curve_errors_are_rms_and_max_over_defined_points() {
        let (rms, max) = curve_errors(&[1.0, 2.0, 3.0, 5.0], &[1.0, 2.5, 2.0, f64::NAN]);
        assert!(close(rms, ((0.25 + 1.0) / 3.0f64).sqrt()), "{rms}");
        assert_eq!(max, 1.0);
        assert_eq!(
            curve_errors(&[0.1 + 3e-17, 0.3], &[0.1, 0.1 + 0.2]),
            (0.0, 0.0),
            "rounding is not error"
        );
        assert!(curve_errors(&[0.1 + 1e-8], &[0.1]).0 > 0.0);
        let (rms, max) = curve_errors(&[f64::NAN], &[1.0]);
        assert!(rms.is_nan() && max.is_nan());
        assert!(band_error(55.0, 50.0) == 5.0 && band_error(45.0, 50.0) == 5.0);
        assert!(band_error(f64::NAN, 50.0).is_nan() && band_error(50.0, f64::NAN).is_nan());
    }

    #[test]
    fn errors_against_the_reference_match_the_analytic_values() {
        let grid = mass_loss_grid(40, 0.2);
        let reference = run(1.0, 0.1, 0.5, 0.25, 100.0);
        // K0 off by a constant 0.01; porosity slope off by 0.02 (error 0.02 m); settlement exact.
        let mut r = run(1.0, 0.12, 0.5, 0.2, 10.0);
        r.k0.iter_mut().for_each(|k| *k += 0.01);
        r.band_angle_deg = 53.0;
        let e = ErrorSet::between(&r, &reference, &grid);
        assert!(close(e.k0_rms, 0.01) && close(e.k0_max, 0.01), "{e:?}");
        let rms = 0.02 * (grid.iter().map(|m| m * m).sum::<f64>() / 40.0).sqrt();
        assert!(close(e.porosity_rms, rms), "{} vs {rms}", e.porosity_rms);
        assert!(close(e.porosity_max, 0.02 * 0.2), "{e:?}");
        assert!(
            e.settlement_rms < 1e-12 && e.settlement_max < 1e-12,
            "{e:?}"
        );
        assert_eq!(e.band_angle_deg, 3.0);
        let own = ErrorSet::between(&reference, &reference, &grid);
        assert_eq!(own.fields()[..6], [0.0; 6]);
    }

    #[test]
    fn seed_scatter_is_the_rms_over_seeds() {
        let e = |v: f64| ErrorSet::from_fields([v, 2.0 * v, v, v, v, v, f64::NAN]);
        let mut b = e(0.03);
        b.band_angle_deg = 4.0;
        let s = seed_scatter(&[e(0.01), b]);
        assert!(close(s.k0_rms, (5e-4f64).sqrt()), "{s:?}");
        assert!(close(s.k0_max, 2.0 * (5e-4f64).sqrt()));
        assert_eq!(s.band_angle_deg, 4.0, "NaN seeds are left out");
        assert!(seed_scatter(&[]).k0_rms.is_nan());
    }

    #[test]
    fn below_scatter_judges_only_metrics_with_a_scatter() {
        let sc = ErrorSet::from_fields([0.01, 0.0, 0.02, 0.0, f64::NAN, 0.0, 1.0]);
        let mut e = ErrorSet::from_fields([0.01, 9.0, 0.015, 9.0, 5.0, 9.0, 9.0]);
        assert_eq!(
            below_scatter(&e, &sc),
            Some(true),
            "max and band errors do not count; settlement has no scatter"
        );
        e.k0_rms = 0.011;
        assert_eq!(below_scatter(&e, &sc), Some(false));
        e.k0_rms = f64::NAN;
        assert_eq!(
            below_scatter(&e, &sc),
            Some(false),
            "an undefined error is not below the scatter"
        );
        assert_eq!(
            below_scatter(&e, &ErrorSet::from_fields([f64::NAN; 7])),
            None
        );
    }

    #[test]
    fn the_cheapest_setting_within_the_scatter_is_chosen() {
        let r = study();
        assert!(close(r.grid_end, 0.25), "{}", r.grid_end);
        assert_eq!(r.rows.len(), 6);
        let names: Vec<_> = r.rows.iter().map(|x| x.below_scatter).collect();
        assert_eq!(
            names,
            vec![Some(true), Some(true), Some(false), Some(false), None, None]
        );
        assert_eq!(
            r.cheapest_row().map(|x| x.setting.name.as_str()),
            Some("alpha_x1")
        );
        assert_eq!(r.rows[0].err.k0_rms, 0.0);
        assert!(r.scatter.k0_rms > r.rows[1].err.k0_rms);
        assert_eq!(
            r.scatter.band_angle_deg, 0.0,
            "seed+2 agrees with the reference; seed+1 has no band"
        );
        assert!(r.rows[4].err.band_angle_deg.is_nan());
        let text = print_report(&r);
        assert!(
            text.contains("cheapest below seed scatter: alpha_x1 (30.0 s)"),
            "{text}"
        );
        let widths: Vec<usize> = text
            .lines()
            .skip(1)
            .take(8)
            .map(|l| l.chars().count())
            .collect();
        assert!(
            widths.iter().all(|&w| w == widths[0]),
            "columns not aligned: {widths:?}\n{text}"
        );
        assert!(
            text.lines().any(|l| l.starts_with("seed_scatter")),
            "{text}"
        );
    }

    #[test]
    fn without_seeds_there_is_no_cheapest_choice() {
        let settings = vec![
            setting("reference", Factor::Reference),
            setting("alpha_x1", Factor::Alpha),
        ];
        let runs = vec![run(1.0, 0.1, 0.5, 0.2, 10.0), run(1.0, 0.1, 0.5, 0.2, 1.0)];
        let r = analyse("s", settings, runs, 10).expect("analysis");
        assert_eq!(r.cheapest, None);
        assert!(
            print_report(&r).contains("none (no seed scatter"),
            "{}",
            print_report(&r)
        );
        let settings = vec![setting("alpha_x1", Factor::Alpha)];
        assert!(
            analyse("s", settings, vec![run(1.0, 0.1, 0.5, 0.2, 1.0)], 10).is_err(),
            "a study needs its reference"
        );
        let settings = vec![setting("reference", Factor::Reference)];
        let e = analyse("s", settings, vec![run(1.0, 0.1, 0.5, 0.0, 1.0)], 10)
            .expect_err("no mass loss");
        assert!(
            e.to_string().contains("reference") && e.to_string().contains("lost no mass"),
            "{e}"
        );
    }
}
