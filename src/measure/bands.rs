//! Shear-band detection on a γmax grid.
//!
//! 1. Threshold γmax at `mean + k σ` of the finite cells (`k = 2` by default).
//! 2. Label the 8-connected regions above the threshold; skip those too small to be long.
//! 3. Split each region into straight bands: the orientation that concentrates the region's
//!    cells most sharply along the normal (a Hough transform scored by `Σ h²` over the offset
//!    histogram `h`) gives a line and, from the half-maximum plateau of `h`, a half-width;
//!    the cells within it are refined by PCA (twice re-selected about the PCA axis). A line
//!    is a band when it is elongated (PCA aspect ratio ≥ 3) and long (≥ a third of the
//!    grid's shorter side) and solid (its cells fill ≥ 40 % of its strip); its cells and a
//!    corridor of ± one band width about it are then removed and the rest searched again. This
//!    separates conjugate bands that cross in an X, which form a single connected region.
//! 4. Each band's angle is the acute angle of its PCA major axis from the horizontal; its
//!    thickness is the full width at half maximum (above the profile's minimum) of the γmax
//!    profile across the band, averaged along its length, in mean grain diameters.
//!
//! The report gives the largest band's angle and thickness (bands are sorted by cell count);
//! [`find_bands`] returns all of them. In 3D, [`detect_bands_3d`] runs this on several vertical
//! slices and keeps a band only where parallel slices agree on it.

use std::f64::consts::PI;

use super::strain::{NEIGHBOURS_8, StrainGrid};

/// Tuning of [`detect_bands_with`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BandOptions {
    /// Threshold = mean + `k_sigma` × standard deviation of γmax.
    pub k_sigma: f64,
    /// Minimum PCA aspect ratio (major over minor standard deviation) of a band.
    pub min_aspect: f64,
    /// Minimum band length as a fraction of the grid's shorter side.
    pub min_length_fraction: f64,
    /// Minimum fraction of a band's strip (length × selection width) covered by cells above
    /// the threshold; rejects sparse lines of speckles.
    pub min_fill: f64,
    /// Most bands extracted from one connected region.
    pub max_per_region: usize,
}

impl Default for BandOptions {
    fn default() -> Self {
        Self {
            k_sigma: 2.0,
            min_aspect: 3.0,
            min_length_fraction: 1.0 / 3.0,
            min_fill: 0.4,
            max_per_region: 6,
        }
    }
}

/// One detected band.
#[derive(Clone, Debug, PartialEq)]
pub struct Band {
    /// Acute angle of the band from the horizontal (degrees, 0–90).
    pub angle_deg: f64,
    /// Full width at half maximum of the γmax profile across it, in mean grain diameters.
    pub thickness_grains: f64,
    /// Length along its axis (m).
    pub length: f64,
    /// Grid cells above the threshold assigned to it.
    pub cells: usize,
    /// Centroid of those cells (world coordinates along the grid's plane).
    pub centre: [f64; 2],
    /// Unit direction of its axis (grid x, grid y).
    pub direction: [f64; 2],
    /// World axes of the grid it was found in (`StrainGrid::plane`).
    pub plane: [usize; 2],
}

impl Band {
    /// The world axis, with its sign, along which the band rises: `"+x"` for a band rising to
    /// the right in an x–vertical plane, `"-y"` for one rising towards −y in a y–z slice.
    pub fn rises_towards(&self) -> String {
        let axis = ["x", "y", "z"].get(self.plane[0]).copied().unwrap_or("?");
        let sign = if self.direction[0] * self.direction[1] >= 0.0 {
            '+'
        } else {
            '-'
        };
        format!("{sign}{axis}")
    }
}

/// Summary of the shear bands in a strain grid.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct BandReport {
    /// At least one band was found.
    pub detected: bool,
    /// Acute angle of the largest band from the horizontal (degrees, 0–90; NaN if none).
    pub angle_deg: f64,
    /// Thickness of the largest band in mean grain diameters (NaN if none).
    pub thickness_grains: f64,
    /// Number of bands (3D, [`detect_bands_3d`]: the number of slices the detected plane
    /// crosses).
    pub bands: usize,
    /// The γmax threshold used.
    pub threshold: f64,
}

/// Detect bands with the default options (threshold at mean + 2σ).
pub fn detect_bands(grid: &StrainGrid, mean_diameter: f64) -> BandReport {
    detect_bands_with(grid, mean_diameter, &BandOptions::default())
}

/// Detect bands with the given options and summarise them.
pub fn detect_bands_with(grid: &StrainGrid, mean_diameter: f64, opts: &BandOptions) -> BandReport {
    let (threshold, bands) = find_bands(grid, mean_diameter, opts);
    summarise(threshold, &bands)
}

/// The report of the bands [`find_bands`] found with threshold `threshold`.
pub fn summarise(threshold: f64, bands: &[Band]) -> BandReport {
    let largest = bands.first();
    BandReport {
        detected: largest.is_some(),
        angle_deg: largest.map_or(f64::NAN, |b| b.angle_deg),
        thickness_grains: largest.map_or(f64::NAN, |b| b.thickness_grains),
        bands: bands.len(),
        threshold,
    }
}

/// Angles within which bands in parallel slices are taken for the trace of one plane (deg).
pub const SLICE_ANGLE_TOLERANCE_DEG: f64 = 10.0;

/// Shear bands of a 3D packing from its vertical slices ([`strain_slices`]
/// (super::strain::strain_slices)). A band in one slice may be a section artefact; a band
/// *plane* crosses parallel slices with the same trace angle and dip direction. So:
///
/// 1. Bands are found in each slice as in 2D ([`find_bands`]); those thinner than one mean
///    grain diameter are dropped (no shear band is thinner than a grain).
/// 2. Slices are grouped by plane (x–z, y–z). A candidate is a band of one slice together
///    with, in each other slice of its group, the band closest to it in angle if within
///    [`SLICE_ANGLE_TOLERANCE_DEG`] and dipping the same way (the sign of the trace's
///    slope; not compared within 10° of horizontal or vertical, where it is ill-defined).
/// 3. A plane is detected when a candidate spans at least two slices. The report gives the
///    candidate spanning most slices: the median of its angles and thicknesses, and in
///    `bands` the number of slices it spans. Between candidates spanning as many slices the
///    steeper one wins: a plane's trace in a section parallel to its strike is horizontal,
///    and the other group of slices shows its dip. Also returned: the plane's traces, one per
///    slice it spans.
///
/// The angle is the trace's dip in its section: the plane's true dip when it strikes along a
/// wall (normal to one group of slices), a lower bound otherwise.
pub fn detect_bands_3d(slices: &[StrainGrid], mean_diameter: f64) -> (BandReport, Vec<Band>) {
    let opts = BandOptions::default();
    let found: Vec<(usize, [usize; 2], Vec<Band>)> = slices
        .iter()
        .enumerate()
        .map(|(k, g)| {
            let (_, bands) = find_bands(g, mean_diameter, &opts);
            let kept = bands
                .into_iter()
                .filter(|b| b.thickness_grains >= 1.0)
                .collect();
            (k, g.plane, kept)
        })
        .collect();
    let slope = |b: &Band| {
        let ill = b.angle_deg < 10.0 || b.angle_deg > 80.0;
        (!ill).then(|| (b.direction[0] * b.direction[1]).signum())
    };
    let mut best: Option<(usize, f64, Vec<&Band>)> = None;
    for (k, plane, bands) in &found {
        for b in bands {
            let mut members = vec![b];
            for (k2, plane2, others) in &found {
                if k2 == k || plane2 != plane {
                    continue;
                }
                let closest = others
                    .iter()
                    .filter(|o| {
                        let same = match (slope(b), slope(o)) {
                            (Some(x), Some(y)) => x == y,
                            _ => true,
                        };
                        same && (o.angle_deg - b.angle_deg).abs() <= SLICE_ANGLE_TOLERANCE_DEG
                    })
                    .min_by(|x, y| {
                        (x.angle_deg - b.angle_deg)
                            .abs()
                            .total_cmp(&(y.angle_deg - b.angle_deg).abs())
                    });
                members.extend(closest);
            }
            let angle = median(members.iter().map(|m| m.angle_deg));
            let better = best
                .as_ref()
                .is_none_or(|(n, a, _)| (members.len(), angle) > (*n, *a));
            if better {
                best = Some((members.len(), angle, members));
            }
        }
    }
    let threshold = slices.first().map_or(f64::NAN, |g| {
        threshold(&g.values, opts.k_sigma).unwrap_or(f64::NAN)
    });
    match best {
        Some((n, _, members)) if n >= 2 => (
            BandReport {
                detected: true,
                angle_deg: median(members.iter().map(|m| m.angle_deg)),
                thickness_grains: median(members.iter().map(|m| m.thickness_grains)),
                bands: n,
                threshold,
            },
            members.into_iter().cloned().collect(),
        ),
        _ => (
            BandReport {
                detected: false,
                angle_deg: f64::NAN,
                thickness_grains: f64::NAN,
                bands: 0,
                threshold,
            },
            Vec::new(),
        ),
    }
}

/// Median of the finite values (NaN if none).
fn median(values: impl Iterator<Item = f64>) -> f64 {
    let mut v: Vec<f64> = values.filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let m = v.len() / 2;
    if v.len() % 2 == 1 {
        v[m]
    } else {
        0.5 * (v[m - 1] + v[m])
    }
}

/// The threshold and every band found, largest (most cells) first.
pub fn find_bands(grid: &StrainGrid, mean_diameter: f64, opts: &BandOptions) -> (f64, Vec<Band>) {
    let Some(threshold) = threshold(&grid.values, opts.k_sigma) else {
        return (f64::NAN, Vec::new());
    };
    let mask: Vec<bool> = grid
        .values
        .iter()
        .map(|&v| v.is_finite() && v > threshold)
        .collect();
    let extent = grid.extent();
    let min_length = opts.min_length_fraction * extent[0].min(extent[1]);
    let mut bands = Vec::new();
    for region in regions(grid.nx, grid.ny, &mask) {
        let points: Vec<[f64; 2]> = region
            .iter()
            .map(|&k| grid.centre(k % grid.nx, k / grid.nx))
            .collect();
        if diagonal(&points) + grid.cell[0].max(grid.cell[1]) < min_length {
            continue;
        }
        for line in split_lines(grid, &points, opts, min_length) {
            bands.push(describe(&line, mean_diameter, grid.plane));
        }
    }
    bands.sort_by_key(|b| std::cmp::Reverse(b.cells));
    (threshold, bands)
}

/// `mean + k σ` of the finite values; `None` without finite values or with zero spread.
fn threshold(values: &[f64], k: f64) -> Option<f64> {
    let (mut n, mut sum, mut sq) = (0usize, 0.0, 0.0);
    for &v in values.iter().filter(|v| v.is_finite()) {
        n += 1;
        sum += v;
        sq += v * v;
    }
    if n == 0 {
        return None;
    }
    let mean = sum / n as f64;
    let sigma = (sq / n as f64 - mean * mean).max(0.0).sqrt();
    (sigma > 1e-12 * mean.abs().max(f64::MIN_POSITIVE)).then_some(mean + k * sigma)
}

/// 8-connected regions of the mask, as lists of cell indices.
fn regions(nx: usize, ny: usize, mask: &[bool]) -> Vec<Vec<usize>> {
    let mut seen = vec![false; mask.len()];
    let mut out = Vec::new();
    for start in 0..mask.len() {
        if !mask[start] || seen[start] {
            continue;
        }
        seen[start] = true;
        let mut region = vec![start];
        let mut next = 0;
        while next < region.len() {
            let k = region[next];
            next += 1;
            let (x, y) = ((k % nx) as isize, (k / nx) as isize);
            for (dx, dy) in NEIGHBOURS_8 {
                let (u, w) = (x + dx, y + dy);
                if u < 0 || w < 0 || u >= nx as isize || w >= ny as isize {
                    continue;
                }
                let m = w as usize * nx + u as usize;
                if mask[m] && !seen[m] {
                    seen[m] = true;
                    region.push(m);
                }
            }
        }
        out.push(region);
    }
    out
}

/// Diagonal of the bounding box of the points.
fn diagonal(points: &[[f64; 2]]) -> f64 {
    let mut lo = [f64::INFINITY; 2];
    let mut hi = [f64::NEG_INFINITY; 2];
    for p in points {
        for a in 0..2 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    if points.is_empty() {
        0.0
    } else {
        (hi[0] - lo[0]).hypot(hi[1] - lo[1])
    }
}

/// Principal axes of a set of cell centres.
#[derive(Clone, Copy, Debug)]
struct Pca {
    mean: [f64; 2],
    /// Unit major axis.
    major: [f64; 2],
    /// Major over minor standard deviation.
    aspect: f64,
    /// Extent along the major axis, including one cell.
    length: f64,
}

/// PCA of the points; each cell adds its own spread `cell²/12` per axis, so a one-cell-wide
/// line still has a finite aspect ratio.
fn pca(points: &[[f64; 2]], cell: [f64; 2]) -> Pca {
    let n = points.len().max(1) as f64;
    let mean = points
        .iter()
        .fold([0.0; 2], |m, p| [m[0] + p[0] / n, m[1] + p[1] / n]);
    let (mut xx, mut xy, mut yy) = (cell[0].powi(2) / 12.0, 0.0, cell[1].powi(2) / 12.0);
    for p in points {
        let (dx, dy) = (p[0] - mean[0], p[1] - mean[1]);
        xx += dx * dx / n;
        xy += dx * dy / n;
        yy += dy * dy / n;
    }
    let half = (0.25 * (xx - yy).powi(2) + xy * xy).sqrt();
    let (l1, l2) = (
        0.5 * (xx + yy) + half,
        (0.5 * (xx + yy) - half).max(f64::MIN_POSITIVE),
    );
    let angle = 0.5 * (2.0 * xy).atan2(xx - yy);
    let major = [angle.cos(), angle.sin()];
    let proj = points
        .iter()
        .map(|p| (p[0] - mean[0]) * major[0] + (p[1] - mean[1]) * major[1]);
    let (lo, hi) = proj.fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), t| {
        (l.min(t), h.max(t))
    });
    let span = if points.is_empty() { 0.0 } else { hi - lo };
    let length = span + major[0].abs() * cell[0] + major[1].abs() * cell[1];
    Pca {
        mean,
        major,
        aspect: (l1 / l2).sqrt(),
        length,
    }
}

/// A straight band found in a region: its cells, their PCA and the band's FWHM (m).
struct Line {
    points: Vec<[f64; 2]>,
    pca: Pca,
    width: f64,
}

/// Split a region's cells into straight bands (see the module docs, step 3).
fn split_lines(
    grid: &StrainGrid,
    points: &[[f64; 2]],
    opts: &BandOptions,
    min_length: f64,
) -> Vec<Line> {
    let cell = grid.cell;
    let bin = cell[0].min(cell[1]);
    let mut rest = points.to_vec();
    let mut lines = Vec::new();
    while rest.len() >= 3 && lines.len() < opts.max_per_region {
        let Some((centre, normal, offset, half_width)) = strongest_line(&rest, bin) else {
            break;
        };
        let half = half_width + 0.5 * bin;
        let inside = select_band(&rest, cell, centre, normal, offset, half);
        let p = pca(&inside, cell);
        let fill = inside.len() as f64 * cell[0] * cell[1] / (p.length * 2.0 * half);
        if inside.len() < 3
            || p.aspect < opts.min_aspect
            || p.length < min_length
            || fill < opts.min_fill
        {
            break;
        }
        let width = fwhm_across(grid, &inside, &p);
        // Clear a corridor of ± one FWHM, so the band's ragged (noisy) edges are not taken
        // for bands of their own.
        let corridor = if width.is_finite() {
            half.max(width)
        } else {
            half
        };
        let n = [-p.major[1], p.major[0]];
        rest.retain(|q| ((q[0] - p.mean[0]) * n[0] + (q[1] - p.mean[1]) * n[1]).abs() > corridor);
        lines.push(Line {
            points: inside,
            pca: p,
            width,
        });
    }
    lines
}

/// Cells within `half` of the line `{(p − centre)·normal = offset}`, refined twice about
/// their own PCA axis.
fn select_band(
    points: &[[f64; 2]],
    cell: [f64; 2],
    centre: [f64; 2],
    normal: [f64; 2],
    offset: f64,
    half: f64,
) -> Vec<[f64; 2]> {
    let near = |c: [f64; 2], n: [f64; 2], o: f64| -> Vec<[f64; 2]> {
        let d = |p: &[f64; 2]| ((p[0] - c[0]) * n[0] + (p[1] - c[1]) * n[1] - o).abs();
        points.iter().filter(|p| d(p) <= half).copied().collect()
    };
    let mut inside = near(centre, normal, offset);
    for _ in 0..2 {
        if inside.len() < 3 {
            break;
        }
        let p = pca(&inside, cell);
        inside = near(p.mean, [-p.major[1], p.major[0]], 0.0);
    }
    inside
}

/// The Hough line concentrating the points most sharply: `(centroid, unit normal, offset of
/// the line from the centroid along the normal, half-width of the plateau)`.
fn strongest_line(points: &[[f64; 2]], bin: f64) -> Option<([f64; 2], [f64; 2], f64, f64)> {
    let n = points.len() as f64;
    let c = points
        .iter()
        .fold([0.0; 2], |m, p| [m[0] + p[0] / n, m[1] + p[1] / n]);
    let rmax = points
        .iter()
        .map(|p| (p[0] - c[0]).hypot(p[1] - c[1]))
        .fold(0.0, f64::max);
    let half_bins = (rmax / bin).ceil() as usize + 1;
    let mut best: Option<(f64, [f64; 2], Vec<u32>)> = None;
    let mut hist = vec![0u32; 2 * half_bins + 1];
    for step in 0..180 {
        let theta = step as f64 * PI / 180.0;
        let normal = [theta.cos(), theta.sin()];
        hist.iter_mut().for_each(|h| *h = 0);
        for p in points {
            let rho = (p[0] - c[0]) * normal[0] + (p[1] - c[1]) * normal[1];
            hist[((rho / bin).round() as isize + half_bins as isize) as usize] += 1;
        }
        let score: f64 = hist.iter().map(|&h| (h as f64).powi(2)).sum();
        if best.as_ref().is_none_or(|b| score > b.0) {
            best = Some((score, normal, hist.clone()));
        }
    }
    let (_, normal, hist) = best?;
    let (first, last) = plateau(&hist);
    let offset = (0.5 * (first + last) as f64 - half_bins as f64) * bin;
    Some((c, normal, offset, 0.5 * (last - first + 1) as f64 * bin))
}

/// The contiguous run of bins around the highest one that stay at or above half its count.
fn plateau(hist: &[u32]) -> (usize, usize) {
    let peak = (0..hist.len()).max_by_key(|&k| hist[k]).unwrap_or(0);
    let half = hist.get(peak).copied().unwrap_or(0) as f64 / 2.0;
    let mut first = peak;
    while first > 0 && hist[first - 1] as f64 >= half {
        first -= 1;
    }
    let mut last = peak;
    while last + 1 < hist.len() && hist[last + 1] as f64 >= half {
        last += 1;
    }
    (first, last)
}

/// Angle, thickness and extent of a band.
fn describe(line: &Line, mean_diameter: f64, plane: [usize; 2]) -> Band {
    let Pca {
        mean,
        major,
        length,
        ..
    } = line.pca;
    let angle_deg = major[1].abs().atan2(major[0].abs()).to_degrees();
    let thickness_grains = if mean_diameter > 0.0 {
        line.width / mean_diameter
    } else {
        f64::NAN
    };
    Band {
        angle_deg,
        thickness_grains,
        length,
        cells: line.points.len(),
        centre: mean,
        direction: major,
        plane,
    }
}

/// Full width at half maximum (m) of the γmax profile across the band, sampled on lines
/// perpendicular to it every cell along its length and averaged, over a window of ± a
/// quarter of the grid's shorter side (or 6 half-widths of the band's cells if wider);
/// NaN if it cannot be read.
fn fwhm_across(grid: &StrainGrid, points: &[[f64; 2]], pca: &Pca) -> f64 {
    let Pca { mean, major: u, .. } = *pca;
    let v = [-u[1], u[0]];
    let along = |p: &[f64; 2]| (p[0] - mean[0]) * u[0] + (p[1] - mean[1]) * u[1];
    let across = |p: &[f64; 2]| ((p[0] - mean[0]) * v[0] + (p[1] - mean[1]) * v[1]).abs();
    let (t0, t1) = points
        .iter()
        .map(along)
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), t| {
            (l.min(t), h.max(t))
        });
    let half_mask = points.iter().map(across).fold(0.0, f64::max);
    let step = 0.5 * grid.cell[0].min(grid.cell[1]);
    // The thresholded cells can be far narrower than the band (a high threshold), so the
    // window also spans a quarter of the grid's shorter side.
    let extent = grid.extent();
    let reach = (6.0 * half_mask)
        .max(0.25 * extent[0].min(extent[1]))
        .max(8.0 * step);
    let ns = (reach / step).ceil() as usize;
    let mut sum = vec![0.0; 2 * ns + 1];
    let mut count = vec![0u32; 2 * ns + 1];
    let nt = ((t1 - t0) / (2.0 * step)).floor() as usize + 1;
    for it in 0..nt {
        let t = t0 + it as f64 * 2.0 * step;
        for (k, (s, c)) in sum.iter_mut().zip(count.iter_mut()).enumerate() {
            let off = (k as f64 - ns as f64) * step;
            let p = [
                mean[0] + t * u[0] + off * v[0],
                mean[1] + t * u[1] + off * v[1],
            ];
            if let Some(g) = grid.sample(p) {
                *s += g;
                *c += 1;
            }
        }
    }
    let profile: Vec<Option<f64>> = sum
        .iter()
        .zip(&count)
        .map(|(&s, &c)| (c > 0).then(|| s / c as f64))
        .collect();
    let centre_bins = (half_mask / step).ceil() as usize + 1;
    fwhm(&profile, ns, centre_bins).map_or(f64::NAN, |bins| bins * step)
}

/// FWHM (in samples) of a profile whose peak lies within `reach` samples of `centre`, the
/// half level taken between the peak and the profile's minimum.
fn fwhm(profile: &[Option<f64>], centre: usize, reach: usize) -> Option<f64> {
    let value = |k: usize| profile.get(k).copied().flatten();
    let lo_k = centre.saturating_sub(reach);
    let hi_k = (centre + reach).min(profile.len().saturating_sub(1));
    let peak = (lo_k..=hi_k)
        .filter(|&k| value(k).is_some())
        .max_by(|&a, &b| value(a).unwrap_or(0.0).total_cmp(&value(b).unwrap_or(0.0)))?;
    let top = value(peak)?;
    let base = profile
        .iter()
        .flatten()
        .copied()
        .fold(f64::INFINITY, f64::min);
    if top.partial_cmp(&base) != Some(std::cmp::Ordering::Greater) {
        return None;
    }
    let half = base + 0.5 * (top - base);
    let crossing = |dir: isize| -> f64 {
        let mut k = peak as isize;
        let mut prev = top;
        loop {
            let next = k + dir;
            let Some(v) = (next >= 0).then(|| value(next as usize)).flatten() else {
                return k as f64;
            };
            if v < half {
                return k as f64 + dir as f64 * (prev - half) / (prev - v);
            }
            prev = v;
            k = next;
        }
    };
    Some(crossing(1) - crossing(-1))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 200 × 200 grid of 0.5 mm cells (10 cm square) with `f` evaluated at cell centres.
    fn grid_from(mut f: impl FnMut(f64, f64) -> f64) -> StrainGrid {
        let (n, cell) = (200, 0.5e-3);
        let mut values = Vec::with_capacity(n * n);
        for iy in 0..n {
            for ix in 0..n {
                values.push(f((ix as f64 + 0.5) * cell, (iy as f64 + 0.5) * cell));
            }
        }
        StrainGrid {
            nx: n,
            ny: n,
            origin: [0.0, 0.0],
            cell: [cell, cell],
            values,
            plane: [0, 1],
            slice_coord: None,
        }
    }

    /// A Gaussian ridge through `(cx, cy)` at `angle_deg` from the horizontal with full width
    /// at half maximum `fwhm` (m), on a background `base`.
    fn stripe(x: f64, y: f64, cx: f64, cy: f64, angle_deg: f64, fwhm: f64) -> f64 {
        let a = angle_deg.to_radians();
        let d = -(x - cx) * a.sin() + (y - cy) * a.cos();
        let sigma = fwhm / (8.0 * 2f64.ln()).sqrt();
        0.05 * (-d * d / (2.0 * sigma * sigma)).exp()
    }

    fn rng(seed: u64) -> impl FnMut() -> f64 {
        let mut s = seed;
        move || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    #[test]
    fn gaussian_stripe_angle_and_width() {
        let d = 1e-3; // mean diameter
        for &(angle, width_grains) in &[(56.0, 13.0), (56.0, 6.0), (124.0, 10.0), (30.0, 13.0)] {
            let grid =
                grid_from(|x, y| 0.002 + stripe(x, y, 0.052, 0.047, angle, width_grains * d));
            let r = detect_bands(&grid, d);
            let acute = if angle > 90.0 { 180.0 - angle } else { angle };
            assert!(r.detected && r.bands == 1, "{angle}: {r:?}");
            assert!((r.angle_deg - acute).abs() < 2.0, "{angle}: {r:?}");
            assert!(
                (r.thickness_grains / width_grains - 1.0).abs() < 0.15,
                "{angle}: {r:?}"
            );
        }
    }

    #[test]
    fn noisy_off_centre_stripe_and_x() {
        let d = 1e-3;
        let mut r = rng(5);
        let grid = grid_from(|x, y| 0.01 * r() + stripe(x, y, 0.03, 0.06, 60.0, 14.0 * d));
        let rep = detect_bands(&grid, d);
        assert!(rep.detected && rep.bands == 1, "{rep:?}");
        assert!((rep.angle_deg - 60.0).abs() < 2.0, "{rep:?}");
        assert!((rep.thickness_grains / 14.0 - 1.0).abs() < 0.15, "{rep:?}");
        let grid = grid_from(|x, y| {
            let a = stripe(x, y, 0.04, 0.05, 50.0, 12.0 * d);
            let b = 0.85 * stripe(x, y, 0.06, 0.05, 130.0, 10.0 * d);
            0.008 * r() + a + b
        });
        // Two bands spanning much of the grid raise mean + 2σ above the weaker one's peak;
        // a lower threshold finds both.
        let opts = BandOptions {
            k_sigma: 1.0,
            ..BandOptions::default()
        };
        let (_, bands) = find_bands(&grid, d, &opts);
        assert_eq!(bands.len(), 2, "{bands:?}");
        assert!((bands[0].angle_deg - 50.0).abs() < 2.0 && (bands[1].angle_deg - 50.0).abs() < 2.0);
        assert!(
            (bands[0].thickness_grains / 12.0 - 1.0).abs() < 0.15,
            "{bands:?}"
        );
        assert!(
            (bands[1].thickness_grains / 10.0 - 1.0).abs() < 0.15,
            "{bands:?}"
        );
    }

    #[test]
    fn white_noise_has_no_band() {
        let mut r = rng(11);
        let grid = grid_from(|_, _| (0..4).map(|_| r()).sum::<f64>() * 0.01);
        let report = detect_bands(&grid, 1e-3);
        assert!(!report.detected && report.bands == 0, "{report:?}");
        assert!(report.threshold > 0.02);
    }

    #[test]
    fn conjugate_x_gives_two_bands() {
        let d = 1e-3;
        let grid = grid_from(|x, y| {
            let a = stripe(x, y, 0.05, 0.05, 56.0, 12.0 * d);
            let b = stripe(x, y, 0.05, 0.05, 124.0, 12.0 * d);
            0.001 + a.max(b)
        });
        let (_, bands) = find_bands(&grid, d, &BandOptions::default());
        assert_eq!(bands.len(), 2, "{bands:?}");
        for b in &bands {
            assert!((b.angle_deg - 56.0).abs() < 2.0, "{bands:?}");
            assert!((b.thickness_grains / 12.0 - 1.0).abs() < 0.15, "{bands:?}");
        }
        // One rises to the right, the other to the left.
        assert!(
            bands[0].direction[0]
                * bands[0].direction[1]
                * bands[1].direction[0]
                * bands[1].direction[1]
                < 0.0
        );
        assert_eq!(detect_bands(&grid, d).bands, 2);
    }

    #[test]
    fn uniform_and_empty_grids_have_no_band() {
        let grid = grid_from(|_, _| 0.01);
        assert!(!detect_bands(&grid, 1e-3).detected);
        let mut nan = grid_from(|_, _| f64::NAN);
        assert!(!detect_bands(&nan, 1e-3).detected);
        nan.values.clear();
        nan.nx = 0;
        nan.ny = 0;
        assert!(!detect_bands(&nan, 1e-3).detected);
    }

    #[test]
    fn fwhm_of_a_triangle() {
        let profile: Vec<Option<f64>> = (0..21)
            .map(|k| Some(10.0 - (k as f64 - 10.0).abs()))
            .collect();
        assert!((fwhm(&profile, 10, 3).unwrap_or(0.0) - 10.0).abs() < 1e-12);
    }

    /// A jittered cubic packing of unit-diameter grains filling `[0, n]³`.
    fn lattice_3d(n: usize, seed: u64) -> Vec<glam::DVec3> {
        let mut r = rng(seed);
        (0..n * n * n)
            .map(|k| {
                let c =
                    glam::DVec3::new((k % n) as f64, ((k / n) % n) as f64, (k / (n * n)) as f64);
                c + glam::DVec3::splat(0.5)
                    + glam::DVec3::new(r() - 0.5, r() - 0.5, r() - 0.5) * 0.2
            })
            .collect()
    }

    /// A shear zone `width` thick through the box centre, dipping `dip_deg` towards `+axis`
    /// (0 = x, 1 = y), slip `gamma` per unit thickness along the dip, and a uniform vertical
    /// shortening of 2 % on top.
    fn sheared(
        pos: &[glam::DVec3],
        n: usize,
        axis: usize,
        dip_deg: f64,
        width: f64,
        gamma: f64,
    ) -> Vec<glam::DVec3> {
        let (s, c) = dip_deg.to_radians().sin_cos();
        let mut dip = glam::DVec3::new(0.0, 0.0, s);
        dip[axis] = c;
        let mut normal = glam::DVec3::new(0.0, 0.0, c);
        normal[axis] = -s;
        let centre = glam::DVec3::splat(0.5 * n as f64);
        pos.iter()
            .map(|&p| {
                let d = (p - centre).dot(normal);
                let slip = gamma * d.clamp(-0.5 * width, 0.5 * width);
                p + dip * slip - glam::DVec3::new(0.0, 0.0, 0.02 * p.z)
            })
            .collect()
    }

    fn slices(pos: &[glam::DVec3], moved: &[glam::DVec3], n: usize) -> Vec<StrainGrid> {
        use crate::math::D3;
        let radius = vec![0.5; pos.len()];
        let hi = glam::DVec3::splat(n as f64);
        crate::measure::strain_slices::<D3>(pos, moved, &radius, glam::DVec3::ZERO, hi, 2 * n, 3.0)
    }

    #[test]
    fn a_3d_shear_plane_is_found_across_slices_for_either_strike() {
        let n = 24;
        let pos = lattice_3d(n, 9);
        for axis in [0, 1] {
            let moved = sheared(&pos, n, axis, 60.0, 6.0, 0.1);
            let grids = slices(&pos, &moved, n);
            assert_eq!(grids.len(), 6);
            let (r, traces) = detect_bands_3d(&grids, 1.0);
            assert!(r.detected && r.bands >= 2, "strike normal to {axis}: {r:?}");
            assert_eq!(traces.len(), r.bands);
            // The plane rises towards +x (or +y): its traces say so in their own slices.
            let want = if axis == 0 { "+x" } else { "+y" };
            assert!(
                traces.iter().all(|t| t.rises_towards() == want),
                "{traces:?}"
            );
            assert!(
                (r.angle_deg - 60.0).abs() < 4.0,
                "strike normal to {axis}: {r:?}"
            );
            assert!(
                (r.thickness_grains / 6.0 - 1.0).abs() < 0.3,
                "strike normal to {axis}: {r:?}"
            );
        }
    }

    #[test]
    fn a_3d_packing_without_a_plane_has_no_band() {
        let n = 24;
        let pos = lattice_3d(n, 4);
        let mut r = rng(21);
        // Uniform shortening plus grain-scale jitter: no plane.
        let moved: Vec<glam::DVec3> = pos
            .iter()
            .map(|&p| {
                p - glam::DVec3::new(0.0, 0.0, 0.02 * p.z)
                    + glam::DVec3::new(r() - 0.5, r() - 0.5, r() - 0.5) * 0.02
            })
            .collect();
        let (report, _) = detect_bands_3d(&slices(&pos, &moved, n), 1.0);
        assert!(!report.detected, "{report:?}");
        // A 60° band in one slice only (a patch confined to the mid-plane slab) is no plane.
        let moved: Vec<glam::DVec3> = sheared(&pos, n, 0, 60.0, 6.0, 0.1)
            .into_iter()
            .zip(&pos)
            .map(|(m, &p)| {
                if (p.y - 12.0).abs() < 4.0 {
                    m
                } else {
                    p - glam::DVec3::new(0.0, 0.0, 0.02 * p.z)
                }
            })
            .collect();
        let grids = slices(&pos, &moved, n);
        assert!(
            detect_bands(&grids[0], 1.0).detected,
            "the mid-plane alone shows it"
        );
        let (report, _) = detect_bands_3d(&grids, 1.0);
        // (The patch's edges at y = 8 and 16 are vertical shear planes that the y–z slices
        // may show; the 60° trace itself must not be reported.)
        let plane_at_60 = report.detected && (report.angle_deg - 60.0).abs() < 10.0;
        assert!(!plane_at_60, "{report:?}");
    }
}
