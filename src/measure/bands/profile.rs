//! The band search in one section: points `(u, v)` (v vertical) with a strain value each.
//!
//! For an orientation θ (the direction `t = (cos θ, sin θ)`, normal `n = (−sin θ, cos θ)`),
//! the *profile* is the mean strain along the lines `(u, v)·n = s`, binned in `s` every `h`
//! (each point shared linearly between its two nearest bins, so the profile varies smoothly
//! with θ): a Radon transform of the field itself, normalised by the number of points on each
//! line. A band along θ is a peak of that profile.
//!
//! The orientation is the one that makes the profile sharpest: the between-line sum of squares
//! `Σ_b w_b (P_b − P̄)²`, less the `(B − 1)` times the within-line mean square that noise alone
//! would give, is largest (a one-way analysis of variance of the strain by line). Then the
//! profile's peaks are read against its background, the 25th percentile of the profile (a band
//! up to half the box's width leaves at least half of the lines outside it).

use std::f64::consts::PI;

use rayon::prelude::*;

use super::BandOptions;

/// One line found in a section.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(super) struct Line {
    /// Direction of the line in the section (rad, 0 ≤ θ < π).
    pub theta: f64,
    /// Offset `s0` of its mid-line: `(u, v)·n = s0`.
    pub offset: f64,
    /// Full width at half maximum of the profile (section units).
    pub fwhm: f64,
    /// Full width where the profile falls to the background (to a tenth of the peak's excess).
    pub visible: f64,
    /// Extent along `t` where the strain along the band stays above the half level.
    pub along: [f64; 2],
    /// Profile value at the peak and the background.
    pub peak: f64,
    /// The profile's background level.
    pub background: f64,
    /// The orientation score (see the module docs).
    pub score: f64,
}

impl Line {
    /// The unit direction and normal.
    pub fn axes(&self) -> ([f64; 2], [f64; 2]) {
        let (s, c) = self.theta.sin_cos();
        ([c, s], [-s, c])
    }
}

/// The points of a section, their values and which of them are still searched.
pub(super) struct Section<'a> {
    /// Section coordinates.
    pub uv: Vec<[f64; 2]>,
    /// The maximum shear strain.
    pub value: &'a [f64],
    /// The strain tensor in world axes `[x, y, z]`.
    pub eps: &'a [[[f64; 3]; 3]],
    /// The world horizontal unit vector along `u` at each point.
    pub hdir: Vec<[f64; 2]>,
    /// Still searched.
    pub active: Vec<bool>,
    /// The active points in index order, packed for the profile loops (every profile of a
    /// section reads them; [`Section::pack`] refreshes them after `active` changes).
    packed: Packed,
}

/// The active points of a section, structure of arrays: their coordinates, γmax and index
/// (the profile loops stream `u`, `v` and one value array each).
#[derive(Debug, Default)]
struct Packed {
    u: Vec<f64>,
    v: Vec<f64>,
    value: Vec<f64>,
    k: Vec<usize>,
}

impl<'a> Section<'a> {
    /// A section of the points `uv` (their γmax `value`, tensors `eps`, horizontal directions
    /// `hdir`), of which the `active` ones are searched.
    pub fn new(
        uv: Vec<[f64; 2]>,
        value: &'a [f64],
        eps: &'a [[[f64; 3]; 3]],
        hdir: Vec<[f64; 2]>,
        active: Vec<bool>,
    ) -> Self {
        let mut sec = Self {
            uv,
            value,
            eps,
            hdir,
            active,
            packed: Packed::default(),
        };
        sec.pack();
        sec
    }

    /// Refresh the packed active points from `active`.
    fn pack(&mut self) {
        let mut p = Packed::default();
        for k in (0..self.uv.len()).filter(|&k| self.active[k]) {
            p.u.push(self.uv[k][0]);
            p.v.push(self.uv[k][1]);
            p.value.push(self.value[k]);
            p.k.push(k);
        }
        self.packed = p;
    }

    /// The packed active points' projections on `dir`, in their order.
    fn projections(&self, dir: [f64; 2]) -> impl Iterator<Item = f64> + '_ {
        let p = &self.packed;
        p.u.iter()
            .zip(&p.v)
            .map(move |(&u, &v)| project([u, v], dir))
    }

    /// The shear strain of point `k` resolved on a band along `t` (normal `n`) of the
    /// section: `tᵀ ε n` with `t`, `n` mapped to the world at the point. It is linear in the
    /// strain, so a zone's edges are at half its excess exactly, where γmax (a norm) is not.
    fn resolved(&self, k: usize, t: [f64; 2], n: [f64; 2]) -> f64 {
        let h = self.hdir[k];
        let tw = [t[0] * h[0], t[0] * h[1], t[1]];
        let nw = [n[0] * h[0], n[0] * h[1], n[1]];
        let e = &self.eps[k];
        (0..3)
            .map(|a| tw[a] * (0..3).map(|b| e[a][b] * nw[b]).sum::<f64>())
            .sum()
    }
}

/// A binned profile: per bin the weight, Σ w v and Σ w v².
struct Profile {
    s_min: f64,
    /// Per bin `[Σ w, Σ w v, Σ w v²]`.
    bins: Vec<[f64; 3]>,
}

impl Profile {
    fn len(&self) -> usize {
        self.bins.len()
    }

    fn w(&self, b: usize) -> f64 {
        self.bins[b][0]
    }

    fn mean(&self, b: usize) -> f64 {
        self.bins[b][1] / self.bins[b][0]
    }
}

fn project(p: [f64; 2], dir: [f64; 2]) -> f64 {
    p[0] * dir[0] + p[1] * dir[1]
}

/// The profile of γmax across orientation θ, bins of width `h`.
fn profile(sec: &Section, theta: f64, h: f64) -> Profile {
    profile_of(sec, theta, h, &sec.packed.value)
}

/// The profile of `values` (one per packed active point) across orientation θ, bins of width
/// `h`. Each point's projection is computed once; its offset in bins, `(s − lo)/h`, in a
/// pass of its own (which the compiler runs two points at a time); its bin is the truncation
/// of that non-negative offset, which is its floor.
fn profile_of(sec: &Section, theta: f64, h: f64, values: &[f64]) -> Profile {
    let n = [-theta.sin(), theta.cos()];
    // Collected in one go (no growth check per point), then scanned for their range with the
    // bounds in registers.
    let mut f: Vec<f64> = sec.projections(n).collect();
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for &s in &f {
        // As `f64::min`/`max` (a NaN leaves them as they are), without their NaN fix-ups.
        if s < lo {
            lo = s;
        }
        if s > hi {
            hi = s;
        }
    }
    let bins = if hi >= lo {
        ((hi - lo) / h).ceil() as usize + 2
    } else {
        0
    };
    for x in f.iter_mut() {
        *x = (*x - lo) / h;
    }
    let mut acc = vec![[0.0f64; 3]; bins];
    let last = bins.saturating_sub(2);
    for (&f, &v) in f.iter().zip(values) {
        // f ≥ 0 (lo is the least projection): truncation is the floor.
        let b = (f as usize).min(last);
        let t = f - b as f64;
        let pair = &mut acc[b..b + 2];
        for (bin, w) in pair.iter_mut().zip([1.0 - t, t]) {
            bin[0] += w;
            bin[1] += w * v;
            bin[2] += w * v * v;
        }
    }
    Profile {
        s_min: lo,
        bins: acc,
    }
}

/// The bins holding enough points to be read: at least `min_fraction` of the weight of the
/// 90th-percentile bin (lines that cross the whole section).
fn valid_bins(pr: &Profile, min_fraction: f64) -> Vec<bool> {
    let mut w: Vec<f64> = pr.bins.iter().map(|b| b[0]).filter(|&w| w > 0.0).collect();
    if w.is_empty() {
        return vec![false; pr.len()];
    }
    w.sort_by(f64::total_cmp);
    let full = w[((w.len() - 1) as f64 * 0.9).round() as usize];
    pr.bins
        .iter()
        .map(|b| b[0] > 0.0 && b[0] >= min_fraction * full)
        .collect()
}

/// The orientation score: between-line sum of squares less what noise would give.
///
/// Each line weighs by its number of points. Counting every line once instead (so that the
/// long diagonals of a square section would not outweigh the lines along a band) was tried and
/// dropped: in an X of conjugate bands it makes the broad hump of the crossing, seen nearly
/// vertically, outscore either band. The orientation bias of the weighting is taken out after
/// the scan instead, by [`refine_strip`] over ± [`STRIP_SPAN_DEG`].
fn score(pr: &Profile, valid: impl Fn(usize) -> bool) -> f64 {
    let (mut w, mut s, mut between, mut within, mut nb) = (0.0, 0.0, 0.0, 0.0, 0usize);
    for (b, &[bw, bwv, bwvv]) in pr.bins.iter().enumerate() {
        if !valid(b) {
            continue;
        }
        w += bw;
        s += bwv;
        between += bwv * bwv / bw;
        within += bwvv - bwv * bwv / bw;
        nb += 1;
    }
    if nb < 3 || w <= nb as f64 {
        return f64::NEG_INFINITY;
    }
    let between = between - s * s / w;
    between - (nb - 1) as f64 * within.max(0.0) / (w - nb as f64)
}

/// The score of orientation θ.
pub(super) fn orientation_score(sec: &Section, theta: f64, h: f64, opts: &BandOptions) -> f64 {
    let _ = opts;
    let pr = profile(sec, theta, h);
    score(&pr, |b| pr.w(b) > 0.0)
}

/// The local maxima of the score over θ sampled every `step` (rad) in [0, π), best first,
/// each refined to 0.1° by a finer scan about it. The orientations are scored in parallel on
/// the run's threads and chosen in order, so the result does not depend on their number.
pub(super) fn orientations(
    sec: &Section,
    h: f64,
    step: f64,
    opts: &BandOptions,
) -> Vec<(f64, f64)> {
    let n = (PI / step).round().max(4.0) as usize;
    let scores: Vec<f64> = (0..n)
        .into_par_iter()
        .map(|k| orientation_score(sec, k as f64 * PI / n as f64, h, opts))
        .collect();
    let peaks: Vec<usize> = (0..n)
        .filter(|&k| {
            let (a, b) = (scores[(k + n - 1) % n], scores[(k + 1) % n]);
            scores[k].is_finite() && scores[k] >= a && scores[k] > b
        })
        .collect();
    let mut maxima: Vec<(f64, f64)> = peaks
        .into_par_iter()
        .map(|k| {
            let theta = k as f64 * PI / n as f64;
            refine_scored(sec, (theta, scores[k]), PI / n as f64, h, opts)
        })
        .collect();
    maxima.sort_by(|a, b| b.1.total_cmp(&a.1));
    maxima
}

/// Refine a maximum of the score within ± `span` of θ: a scan at 0.1°.
pub(super) fn refine(
    sec: &Section,
    theta: f64,
    span: f64,
    h: f64,
    opts: &BandOptions,
) -> (f64, f64) {
    refine_scored(
        sec,
        (theta, orientation_score(sec, theta, h, opts)),
        span,
        h,
        opts,
    )
}

/// [`refine`] from θ (in [0, π)) whose score is known: the scan's middle sample, θ itself,
/// is not scored again (it could not replace itself).
fn refine_scored(
    sec: &Section,
    start: (f64, f64),
    span: f64,
    h: f64,
    opts: &BandOptions,
) -> (f64, f64) {
    let fine = 0.1f64.to_radians();
    let k = (span / fine).ceil() as i64;
    let theta = start.0;
    let scored: Vec<(f64, f64)> = (-k..=k)
        .into_par_iter()
        .filter(|&i| i != 0)
        .map(|i| {
            let t = (theta + i as f64 * fine).rem_euclid(PI);
            (t, orientation_score(sec, t, h, opts))
        })
        .collect();
    let mut best = start;
    for (t, s) in scored {
        if s > best.1 {
            best = (t, s);
        }
    }
    best
}

/// Refine θ within ± [`STRIP_SPAN_DEG`] by the sharpest two-level split: for each θ, the γmax of the points
/// within the band's half-maximum strip and those outside it are each replaced by their mean, and
/// the θ leaving the least squared residual wins. A free profile adapts to the short lines at
/// the corners of a small box (which biases the profile's variance towards the diagonal); a
/// strip with one level inside and one outside does not. Returns the θ chosen and its line
/// ([`line_at`] with a score of 0), or θ itself and `None` when no orientation had one. The
/// orientations are tried in parallel and chosen in order.
pub(super) fn refine_strip(
    sec: &Section,
    theta: f64,
    h: f64,
    opts: &BandOptions,
) -> (f64, Option<Line>) {
    let fine = 0.1f64.to_radians();
    let k = (STRIP_SPAN_DEG / 0.1).round() as i64;
    let tried: Vec<Option<(f64, f64, Line)>> = (-k..=k)
        .into_par_iter()
        .map(|i| {
            let t = (theta + i as f64 * fine).rem_euclid(PI);
            let line = line_at(sec, t, 0.0, h, opts)?;
            let (_, n) = line.axes();
            let mut acc = [(0.0, 0.0, 0.0); 2];
            for (s, &v) in sec.projections(n).zip(&sec.packed.value) {
                let inside = (s - line.offset).abs() <= 0.5 * line.fwhm;
                let a = &mut acc[usize::from(inside)];
                *a = (a.0 + 1.0, a.1 + v, a.2 + v * v);
            }
            let residual: f64 = acc
                .iter()
                .filter(|a| a.0 > 0.0)
                .map(|a| a.2 - a.1 * a.1 / a.0)
                .sum();
            Some((t, residual, line))
        })
        .collect();
    // The first least residual, in the order of the scan; θ itself if none is finite.
    let mut best = (theta, f64::INFINITY, None);
    for (t, residual, line) in tried.into_iter().flatten() {
        if residual < best.1 {
            best = (t, residual, Some(line));
        }
    }
    (best.0, best.2)
}

/// The half-span of [`refine_strip`]'s scan (deg). Widening it to 8° was tried and dropped:
/// it did not move the one orientation known to be off (a plane filling two thirds of a box 20
/// grains across, 51.4° for 56°), gave the same bands in the runs, and made the band
/// measurement of a recorded `demo-2d` 25 % of its run time instead of 18.5 %.
pub(super) const STRIP_SPAN_DEG: f64 = 3.0;

/// Quantile `q` of the values.
fn quantile(mut v: Vec<f64>, q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

/// Where the profile, walking from bin `peak` in direction `dir`, first falls below `level`
/// (interpolated, in bins); `None` if it reaches the end of the valid bins first.
fn crossing(p: &[Option<f64>], peak: usize, dir: isize, level: f64) -> Option<f64> {
    let mut k = peak as isize;
    let mut prev = p[peak]?;
    loop {
        let next = k + dir;
        let v = (next >= 0).then(|| p.get(next as usize).copied().flatten())??;
        if v < level {
            return Some(k as f64 + dir as f64 * (prev - level) / (prev - v));
        }
        prev = v;
        k = next;
    }
}

/// The excess of the highest line of the profile at θ over its background (25th
/// percentile), relative to the background; NaN without valid lines.
pub(super) fn contrast(sec: &Section, theta: f64, h: f64, opts: &BandOptions) -> f64 {
    let pr = profile(sec, theta, h);
    let valid = valid_bins(&pr, opts.min_line_fraction);
    let p: Vec<f64> = (0..pr.len())
        .filter(|&b| valid[b])
        .map(|b| pr.mean(b))
        .collect();
    if p.is_empty() {
        return f64::NAN;
    }
    let background = quantile(p.clone(), 0.25);
    let top = p.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    (top - background) / background.abs().max(f64::MIN_POSITIVE)
}

/// The band along θ: the highest peak of the profile that falls to half its excess on both
/// sides and stands out of the background (see [`BandOptions`]); `None` without one.
pub(super) fn line_at(
    sec: &Section,
    theta: f64,
    score: f64,
    h: f64,
    opts: &BandOptions,
) -> Option<Line> {
    let pr = profile(sec, theta, h);
    let valid = valid_bins(&pr, opts.min_line_fraction);
    let p: Vec<Option<f64>> = (0..pr.len())
        .map(|b| valid[b].then(|| pr.mean(b)))
        .collect();
    let background = quantile(p.iter().flatten().copied().collect(), 0.25);
    let mut peaks: Vec<usize> = (0..p.len())
        .filter(|&b| {
            let v = p[b];
            let before = b.checked_sub(1).and_then(|k| p[k]);
            let after = p.get(b + 1).copied().flatten();
            v.is_some_and(|v| before.is_none_or(|x| v >= x) && after.is_none_or(|x| v > x))
        })
        .collect();
    peaks.sort_by(|&a, &b| p[b].unwrap_or(0.0).total_cmp(&p[a].unwrap_or(0.0)));
    for &k in peaks.iter().take(4) {
        let top = p[k]?;
        let excess = top - background;
        if excess.is_nan()
            || excess <= opts.min_contrast * background.abs().max(f64::MIN_POSITIVE)
            || excess < opts.min_excess
        {
            return None;
        }
        let half = background + 0.5 * excess;
        let tenth = background + 0.1 * excess;
        let (Some(l), Some(r)) = (crossing(&p, k, -1, half), crossing(&p, k, 1, half)) else {
            continue;
        };
        let vl = crossing(&p, k, -1, tenth).unwrap_or(l);
        let vr = crossing(&p, k, 1, tenth).unwrap_or(r);
        // The background's own scatter, outside the band.
        let outside: Vec<f64> = (0..p.len())
            .filter(|&b| (b as f64) < vl - 1.0 || (b as f64) > vr + 1.0)
            .filter_map(|b| p[b])
            .collect();
        let mean = outside.iter().sum::<f64>() / outside.len().max(1) as f64;
        let var =
            outside.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / outside.len().max(1) as f64;
        if outside.len() >= 3 && excess < opts.min_significance * var.sqrt() {
            continue;
        }
        let (t, nrm) = Line {
            theta,
            ..Line::default()
        }
        .axes();
        let resolved: Vec<f64> = sec
            .packed
            .k
            .iter()
            .map(|&k| sec.resolved(k, t, nrm))
            .collect();
        let tau = profile_of(sec, theta, h, &resolved);
        // A shear band is shear along itself: its excess in the shear resolved on it must carry
        // a good part of its excess in the maximum shear. A layer of normal strain (a depth
        // gradient under a free surface, read along the horizontal) has none.
        let Some((l, r, vl, vr, tau_excess)) = resolved_widths(&tau, &valid, (l, r)) else {
            continue;
        };
        if tau_excess < opts.min_resolved_fraction * excess {
            continue;
        }
        let offset = pr.s_min + 0.5 * (l + r) * h;
        let mut line = Line {
            theta,
            offset,
            fwhm: (r - l) * h,
            visible: (vr - vl) * h,
            along: [0.0, 0.0],
            peak: top,
            background,
            score,
        };
        line.along = along_extent(sec, &line, half, h)?;
        return Some(line);
    }
    None
}

/// The half-maximum and background crossings `(l, r, vl, vr)` (in bins) of the resolved
/// shear profile `tau`, its sign chosen so the band's excess is positive, its peak the
/// highest bin within the γmax half-maximum bins `[l, r]`; and that peak's excess over the
/// resolved profile's background.
fn resolved_widths(
    tau: &Profile,
    valid: &[bool],
    (l, r): (f64, f64),
) -> Option<(f64, f64, f64, f64, f64)> {
    let raw: Vec<Option<f64>> = (0..tau.len())
        .map(|b| (valid.get(b) == Some(&true) && tau.w(b) > 0.0).then(|| tau.mean(b)))
        .collect();
    let median = quantile(raw.iter().flatten().copied().collect(), 0.5);
    let (lo, hi) = (
        l.ceil().max(0.0) as usize,
        (r.floor() as usize).min(raw.len() - 1),
    );
    let centre = 0.5 * (l + r);
    let mid = raw.get(centre.round() as usize).copied().flatten()?;
    let sign = if mid >= median { 1.0 } else { -1.0 };
    let p: Vec<Option<f64>> = raw.iter().map(|v| v.map(|v| sign * v)).collect();
    let background = quantile(p.iter().flatten().copied().collect(), 0.25);
    let peak = (lo..=hi)
        .filter(|&b| p[b].is_some())
        .max_by(|&a, &b| p[a].unwrap_or(0.0).total_cmp(&p[b].unwrap_or(0.0)))?;
    let excess = p[peak]? - background;
    if excess.is_nan() || excess <= 0.0 {
        return None;
    }
    let half = background + 0.5 * excess;
    let tenth = background + 0.1 * excess;
    let (l, r) = (crossing(&p, peak, -1, half)?, crossing(&p, peak, 1, half)?);
    let vl = crossing(&p, peak, -1, tenth).unwrap_or(l);
    let vr = crossing(&p, peak, 1, tenth).unwrap_or(r);
    Some((l, r, vl, vr, excess))
}

/// The longest run along the band (its half-maximum strip) where the strain, averaged over
/// windows of `6 h`, stays above `half`, gaps no longer than the band's FWHM bridged; `None`
/// if the strip holds no points.
fn along_extent(sec: &Section, line: &Line, half: f64, h: f64) -> Option<[f64; 2]> {
    let (t, n) = line.axes();
    let bin = 2.0 * h;
    let pk = &sec.packed;
    let strip: Vec<(f64, f64)> = (0..pk.u.len())
        .filter(|&i| (project([pk.u[i], pk.v[i]], n) - line.offset).abs() <= 0.5 * line.fwhm)
        .map(|i| (project([pk.u[i], pk.v[i]], t), pk.value[i]))
        .collect();
    let lo = strip.iter().map(|x| x.0).fold(f64::INFINITY, f64::min);
    let hi = strip.iter().map(|x| x.0).fold(f64::NEG_INFINITY, f64::max);
    if strip.is_empty() {
        return None;
    }
    let nb = ((hi - lo) / bin).floor() as usize + 1;
    let (mut w, mut s) = (vec![0.0; nb], vec![0.0; nb]);
    for &(a, v) in &strip {
        let b = (((a - lo) / bin).floor() as usize).min(nb - 1);
        w[b] += 1.0;
        s[b] += v;
    }
    // A window of three bins; a bin without points continues the run it is in.
    let above: Vec<bool> = (0..nb)
        .map(|b| {
            let r = b.saturating_sub(1)..=(b + 1).min(nb - 1);
            let (ww, ss) = r.fold((0.0, 0.0), |(x, y), k| (x + w[k], y + s[k]));
            ww == 0.0 || ss / ww > half
        })
        .collect();
    // The runs above half, a gap no longer than the band's width bridged: a band is continuous
    // at the scale of its width, and a dip along it shorter than that (a crossing with its
    // conjugate, a grain-scale fluctuation) does not end it.
    let bridge = (line.fwhm / bin).floor().max(1.0) as usize;
    let mut runs: Vec<(usize, usize)> = Vec::new();
    let mut start = None;
    for (b, up) in above.iter().copied().chain([false]).enumerate() {
        match (up, start) {
            (true, None) => start = Some(b),
            (false, Some(s0)) => {
                match runs.last_mut() {
                    Some(last) if s0 - last.1 <= bridge => last.1 = b,
                    _ => runs.push((s0, b)),
                }
                start = None;
            }
            _ => {}
        }
    }
    let best =
        runs.iter().copied().fold(
            (0, 0),
            |best, r| if r.1 - r.0 > best.1 - best.0 { r } else { best },
        );
    (best.1 > best.0).then_some([lo + best.0 as f64 * bin, lo + best.1 as f64 * bin])
}

/// Deactivate the points of a band: within its visible width widened by `margin` on each
/// side, over its extent widened as much at each end.
pub(super) fn mask(sec: &mut Section, line: &Line, margin: f64) {
    let (t, n) = line.axes();
    let pad = 0.5 * line.visible + margin;
    for (p, a) in sec.uv.iter().zip(sec.active.iter_mut()) {
        let s = (project(*p, n) - line.offset).abs();
        let along = project(*p, t);
        if s <= pad && along >= line.along[0] - pad && along <= line.along[1] + pad {
            *a = false;
        }
    }
    sec.pack();
}
