//! Shear bands: zones of concentrated shear strain, measured on the per-grain strain itself.
//!
//! **Input.** The *non-affine* strain tensor of every grain
//! ([`grain_strains`](super::grain_strains)): the Green–Lagrange strain of its fitted map
//! relative to the packing's homogeneous deformation, so that the uniform one-dimensional
//! compaction of a zero-lateral-strain box (γmax ≈ ε_v/2 of the total strain) does not raise
//! the background a band must stand out of. The search runs on its maximum shear strain (in 2D
//! the in-plane γmax, in 3D (ε₁ − ε₃)/2 of the full tensor); the widths are read on the shear
//! strain resolved on the band, `tᵀ ε n` (linear in the strain, so a zone's edges sit at half
//! its excess, where γmax, a norm, puts them inside the zone), and a band must carry
//! [`BandOptions::min_resolved_fraction`] of its excess in that resolved shear.
//! Grains within [`BandOptions::wall_layer_grains`] mean diameters of a wall are left out:
//! their fit neighbourhood is one-sided.
//!
//! **Sections.** A band surface is a straight line in a vertical *section* `(u, v)` of the
//! points, `v` the height: in 2D `u = x`; in 3D a plane dipping towards the horizontal azimuth
//! φ is a line in `u = x cos φ + y sin φ` (every point projected along the strike), a cone
//! about the box's vertical axis a line in `u = r` (horizontal distance from the axis) and a
//! four-sided pyramid a line in `u = max(|x − x_c|, |y − y_c|)`. The search runs in each of
//! these sections ([`profile`]): per orientation, the mean strain along each line across the
//! section (a Radon transform of the field, not of a thresholded mask); the orientation
//! sharpest in that profile; its highest peak above the background (the profile's 25th
//! percentile). In 3D the section family and azimuth with the sharpest profile give the shape
//! ([`BandShape`]): plane, cone or pyramid.
//!
//! **A band** is a peak whose excess over the background is at least
//! [`BandOptions::min_contrast`] of the background and [`BandOptions::min_significance`]
//! times the scatter of the profile outside it, which falls to half its excess on both sides
//! (a zone along a wall is not a band), at least [`BandOptions::min_thickness_grains`] and at
//! most [`BandOptions::max_thickness_fraction`] of the box wide at half maximum, and whose
//! strain stays above half maximum along at least [`BandOptions::min_length_fraction`] of the
//! box. Its grains are then set aside (its visible width, over its length) and the search
//! repeated, so every band of every set is found, parallel bands and conjugates alike.
//!
//! **Reported** per band: the acute angle of the line from the horizontal (the dip), the full
//! width at half maximum and the full visible width (where the profile falls to a tenth of its
//! excess, i.e. to the background) in mean diameters, the length along the dip, the centre, the
//! direction it rises towards, its set (bands parallel within 15°), and in 3D the normal, the
//! azimuth it rises towards and the strike.

mod profile;
pub mod regions;

use crate::math::Dim;
use profile::{Line, Section};

use super::Tensor3;

/// Tuning of [`find_bands`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BandOptions {
    /// A peak's excess over the background, relative to the background (0.5: the band's mean
    /// strain is at least 1.5 times the background's).
    pub min_contrast: f64,
    /// A peak's excess over the standard deviation of the profile outside the band.
    pub min_significance: f64,
    /// The least excess of a band's strain over the background (absolute strain): a field
    /// with no displacement has no band, whatever its rounding noise.
    pub min_excess: f64,
    /// Lines holding less than this fraction of the points of a full line are not read.
    pub min_line_fraction: f64,
    /// A peak's excess in the shear resolved on the band (`tᵀ ε n`), relative to its excess in
    /// the maximum shear: a shear band shears along itself (simple shear parallel to it gives
    /// 1; a dilatant band with dilation angle ψ, cos ψ), a layer of normal strain does not (0).
    pub min_resolved_fraction: f64,
    /// Minimum length along the band, as a fraction of the box's shorter side.
    pub min_length_fraction: f64,
    /// Minimum full width at half maximum, in mean diameters.
    pub min_thickness_grains: f64,
    /// Maximum full width at half maximum, as a fraction of the box's shorter side.
    pub max_thickness_fraction: f64,
    /// Grains whose centre is within this many mean diameters of a wall are left out.
    pub wall_layer_grains: f64,
    /// Most bands reported.
    pub max_bands: usize,
    /// A band after the first needs at least this fraction of the first band's excess over
    /// its background.
    pub min_relative_excess: f64,
    /// A found band's grains are set aside over its visible width and this many mean
    /// diameters more on each side (the fit's reach), before the next band is sought.
    pub mask_margin_grains: f64,
}

impl Default for BandOptions {
    fn default() -> Self {
        Self {
            min_contrast: 0.5,
            min_significance: 4.0,
            min_excess: 1e-4,
            min_line_fraction: 0.2,
            min_resolved_fraction: 0.5,
            min_length_fraction: 1.0 / 3.0,
            min_thickness_grains: 2.0,
            max_thickness_fraction: 0.75,
            wall_layer_grains: 0.0,
            max_bands: 8,
            min_relative_excess: 0.25,
            mask_margin_grains: 2.0,
        }
    }
}

/// The shape of a band surface.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BandShape {
    /// 2D: a straight band.
    Line,
    /// 3D: a plane.
    Plane,
    /// 3D: a cone about the box's vertical axis.
    Cone,
    /// 3D: a four-sided pyramid about the box's vertical axis, its faces parallel to the walls.
    Pyramid,
}

/// The section a band was found in.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Family {
    /// `u` along the horizontal azimuth φ (rad): lines (2D, φ = 0) and planes.
    Plane(f64),
    Cone,
    Pyramid,
}

/// One band.
#[derive(Clone, Debug, PartialEq)]
pub struct Band {
    /// What surface it is.
    pub shape: BandShape,
    /// Acute angle of the band from the horizontal (deg, 0–90): its dip.
    pub angle_deg: f64,
    /// Full width at half maximum of the strain profile across it, in mean diameters.
    pub thickness_grains: f64,
    /// Full width where the profile falls to the background, in mean diameters.
    pub visible_thickness_grains: f64,
    /// Length along the dip where its strain stays above half maximum (m).
    pub length: f64,
    /// Centre: lines and planes, the mean position of its grains at half maximum; cones and
    /// pyramids, the apex (world coordinates; z = 0 in 2D).
    pub centre: [f64; 3],
    /// Unit normal (world coordinates, upward; cones and pyramids: of the section's line, in
    /// `(u, 0, v)`).
    pub normal: [f64; 3],
    /// Lines and planes: the horizontal azimuth it rises towards (deg from +x towards +y).
    pub rise_azimuth_deg: f64,
    /// Planes: strike (deg, 0–180, from +x towards +y); NaN otherwise.
    pub strike_deg: f64,
    /// Mean strain at its centre line and the background of its profile.
    pub peak_strain: f64,
    /// The background strain level.
    pub background_strain: f64,
    /// The set it belongs to: bands parallel within 15° share one; 0 is the set of the
    /// strongest band.
    pub set: usize,
    family: Family,
    axis: [f64; 2],
    line: Line,
}

impl Band {
    /// Where the band rises: `+x`/`-x` (2D, and 3D planes: the nearest of `±x`, `±y` to the
    /// rise azimuth); cones and pyramids `outward` (apex down, V-shaped sections) or `inward`.
    pub fn rises_towards(&self) -> String {
        match self.family {
            Family::Cone | Family::Pyramid => {
                if self.line.theta < std::f64::consts::FRAC_PI_2 {
                    "outward".into()
                } else {
                    "inward".into()
                }
            }
            Family::Plane(_) => {
                let a = self.rise_azimuth_deg.rem_euclid(360.0);
                let k = ((a / 90.0).round() as usize) % 4;
                ["+x", "+y", "-x", "-y"][k].into()
            }
        }
    }

    /// The section coordinates `(u, v)` of a world point `[x, y, z]` (2D: `[x, 0, y]`).
    fn section(&self, p: [f64; 3]) -> [f64; 2] {
        section_of(self.family, self.axis, p)
    }

    /// Signed distance (m) of a world point from the band's mid-surface, measured in its
    /// section, and whether the point lies within its length (widened by half its visible
    /// width at each end).
    pub fn distance(&self, p: [f64; 3]) -> (f64, bool) {
        let q = self.section(p);
        let (t, n) = self.line.axes();
        let s = q[0] * n[0] + q[1] * n[1] - self.line.offset;
        let a = q[0] * t[0] + q[1] * t[1];
        let pad = 0.5 * self.line.visible;
        (
            s,
            a >= self.line.along[0] - pad && a <= self.line.along[1] + pad,
        )
    }

    /// Half the full width at half maximum (m).
    pub fn half_fwhm(&self) -> f64 {
        0.5 * self.line.fwhm
    }

    /// Half the visible width (m).
    pub fn half_visible(&self) -> f64 {
        0.5 * self.line.visible
    }
}

fn section_of(family: Family, axis: [f64; 2], p: [f64; 3]) -> [f64; 2] {
    let (dx, dy) = (p[0] - axis[0], p[1] - axis[1]);
    let u = match family {
        Family::Plane(phi) => dx * phi.cos() + dy * phi.sin(),
        Family::Cone => dx.hypot(dy),
        Family::Pyramid => dx.abs().max(dy.abs()),
    };
    [u, p[2]]
}

/// World point `[x, y, z]` of a grain (2D: `[x, 0, y]`).
fn world<D: Dim>(p: D::Vector) -> [f64; 3] {
    let q = D::to_xyz(p);
    if D::DIM == 2 { [q[0], 0.0, q[1]] } else { q }
}

/// Every band in the strain field of the grains at `pos` in the box `[lo, hi]`, from their
/// strain tensors `eps` ([`strain_tensors`](super::strain_tensors); `None` where there is no
/// fit); strongest first, sets numbered.
pub fn find_bands<D: Dim>(
    pos: &[D::Vector],
    eps: &[Option<Tensor3>],
    lo: D::Vector,
    hi: D::Vector,
    mean_diameter: f64,
    opts: &BandOptions,
) -> Vec<Band> {
    bands_and_localisation::<D>(pos, eps, lo, hi, mean_diameter, opts).0
}

/// How far the strain has localised, whether or not a band passes [`find_bands`]' tests: the
/// excess of the highest line of the sharpest profile over the profile's background (its 25th
/// percentile), relative to the background. On the non-affine strain the background of a
/// uniform field is its noise floor, and a uniform field with grain-scale noise reads about 2
/// (its edge lines, of one-sided fits; `tests/bands.rs`); a band reads tens.
/// NaN with too few points.
pub fn localisation_index<D: Dim>(
    pos: &[D::Vector],
    eps: &[Option<Tensor3>],
    lo: D::Vector,
    hi: D::Vector,
    mean_diameter: f64,
    opts: &BandOptions,
) -> f64 {
    let Some(field) = Field::gather::<D>(pos, eps, lo, hi, mean_diameter, opts) else {
        return f64::NAN;
    };
    let search = field.search(mean_diameter, opts);
    let active = vec![true; field.pts.len()];
    search.localisation(&search.candidates(&active), &active)
}

/// [`find_bands`] and [`localisation_index`] of one field, sharing the first search.
pub fn bands_and_localisation<D: Dim>(
    pos: &[D::Vector],
    eps: &[Option<Tensor3>],
    lo: D::Vector,
    hi: D::Vector,
    mean_diameter: f64,
    opts: &BandOptions,
) -> (Vec<Band>, f64) {
    let Some(field) = Field::gather::<D>(pos, eps, lo, hi, mean_diameter, opts) else {
        return (Vec::new(), f64::NAN);
    };
    let search = field.search(mean_diameter, opts);
    let mut active = vec![true; field.pts.len()];
    let mut candidates = search.candidates(&active);
    let index = search.localisation(&candidates, &active);
    let mut bands = Vec::new();
    while bands.len() < opts.max_bands {
        let Some((family, line)) = search.next(&active, &candidates) else {
            break;
        };
        // A band after the first must carry a good part of the first's excess: what remains
        // once the bands are set aside is the matrix's own fluctuation.
        let excess = line.peak - line.background;
        if let Some(first) = bands
            .first()
            .map(|b: &Band| b.peak_strain - b.background_strain)
            && excess < opts.min_relative_excess * first
        {
            break;
        }
        let mut sec = search.section(family, &active);
        profile::mask(&mut sec, &line, opts.mask_margin_grains * mean_diameter);
        active = sec.active;
        bands.push(describe(&search, family, line, mean_diameter));
        if bands.len() < opts.max_bands {
            candidates = search.candidates(&active);
        }
    }
    number_sets(&mut bands);
    (bands, index)
}

/// The points a search reads: grains with a fit, off the wall layer, in world coordinates.
struct Field {
    pts: Vec<[f64; 3]>,
    value: Vec<f64>,
    tensors: Vec<[[f64; 3]; 3]>,
    axis: [f64; 2],
    /// The box's shorter side (m).
    short: f64,
    three_d: bool,
}

impl Field {
    fn gather<D: Dim>(
        pos: &[D::Vector],
        eps: &[Option<Tensor3>],
        lo: D::Vector,
        hi: D::Vector,
        mean_diameter: f64,
        opts: &BandOptions,
    ) -> Option<Self> {
        let (wlo, whi) = (world::<D>(lo), world::<D>(hi));
        let layer = opts.wall_layer_grains * mean_diameter;
        let inside = |q: [f64; 3]| {
            (0..3).all(|a| {
                let horizontal_2d = D::DIM == 2 && a == 1;
                horizontal_2d || (q[a] >= wlo[a] + layer && q[a] <= whi[a] - layer)
            })
        };
        let mut pts = Vec::new();
        let (mut value, mut tensors) = (Vec::new(), Vec::new());
        for (&p, e) in pos.iter().zip(eps) {
            let q = world::<D>(p);
            let Some(e) = e.filter(|_| inside(q)) else {
                continue;
            };
            let w = world_tensor::<D>(&e);
            let g = if D::DIM == 2 {
                super::max_shear_strain(&e, [0, 1])
            } else {
                super::max_shear_3d(&e)
            };
            if g.is_finite() {
                pts.push(q);
                value.push(g);
                tensors.push(w);
            }
        }
        if pts.len() < 16 || mean_diameter.is_nan() || mean_diameter <= 0.0 {
            return None;
        }
        let axis = [0.5 * (wlo[0] + whi[0]), 0.5 * (wlo[1] + whi[1])];
        let mut sides = vec![whi[0] - wlo[0], whi[2] - wlo[2]];
        if D::DIM == 3 {
            sides.push(whi[1] - wlo[1]);
        }
        let short = sides.iter().copied().fold(f64::INFINITY, f64::min);
        Some(Self {
            pts,
            value,
            tensors,
            axis,
            short,
            three_d: D::DIM == 3,
        })
    }

    fn search<'a>(&'a self, mean_diameter: f64, opts: &'a BandOptions) -> Search<'a> {
        Search {
            pts: &self.pts,
            value: &self.value,
            eps: &self.tensors,
            axis: self.axis,
            h: 0.5 * mean_diameter,
            three_d: self.three_d,
            opts,
            min_length: opts.min_length_fraction * self.short,
            width: [
                opts.min_thickness_grains * mean_diameter,
                opts.max_thickness_fraction * self.short,
            ],
        }
    }
}

/// A strain tensor in world axes `[x, y, z]` (2D: `[x, 0, y]`).
fn world_tensor<D: Dim>(e: &Tensor3) -> [[f64; 3]; 3] {
    if D::DIM == 3 {
        return *e;
    }
    let mut w = [[0.0; 3]; 3];
    let map = [0, 2];
    for (r, &wr) in map.iter().enumerate() {
        for (c, &wc) in map.iter().enumerate() {
            w[wr][wc] = e[r][c];
        }
    }
    w
}

/// What one search needs.
struct Search<'a> {
    pts: &'a [[f64; 3]],
    value: &'a [f64],
    eps: &'a [[[f64; 3]; 3]],
    axis: [f64; 2],
    h: f64,
    three_d: bool,
    opts: &'a BandOptions,
    min_length: f64,
    width: [f64; 2],
}

impl<'a> Search<'a> {
    fn section(&self, family: Family, active: &[bool]) -> Section<'a> {
        let hdir = |q: &[f64; 3]| {
            let (dx, dy) = (q[0] - self.axis[0], q[1] - self.axis[1]);
            match family {
                Family::Plane(phi) => [phi.cos(), phi.sin()],
                Family::Cone => {
                    let r = dx.hypot(dy);
                    if r > 0.0 {
                        [dx / r, dy / r]
                    } else {
                        [1.0, 0.0]
                    }
                }
                Family::Pyramid if dx.abs() >= dy.abs() => [dx.signum(), 0.0],
                Family::Pyramid => [0.0, dy.signum()],
            }
        };
        Section::new(
            self.pts
                .iter()
                .map(|q| section_of(family, self.axis, *q))
                .collect(),
            self.value,
            self.eps,
            self.pts.iter().map(hdir).collect(),
            active.to_vec(),
        )
    }
    /// The families and orientations to try, best first: `(family, θ, score)`.
    fn candidates(&self, active: &[bool]) -> Vec<(Family, f64, f64)> {
        let deg = 1f64.to_radians();
        let mut out = Vec::new();
        if !self.three_d {
            let sec = self.section(Family::Plane(0.0), active);
            for (t, s) in profile::orientations(&sec, self.h, deg, self.opts) {
                out.push((Family::Plane(0.0), t, s));
            }
            return out;
        }
        // Planes: azimuths every 6°, orientations every 2°; the best azimuths refined to 1°.
        let mut planes = Vec::new();
        for k in 0..30 {
            let phi = (k as f64 * 6.0).to_radians();
            let sec = self.section(Family::Plane(phi), active);
            let best = profile::orientations(&sec, self.h, 2.0 * deg, self.opts);
            planes.extend(best.into_iter().take(2).map(|(t, s)| (phi, t, s)));
        }
        planes.sort_by(|a, b| b.2.total_cmp(&a.2));
        for &(phi, theta, _) in planes.iter().take(3) {
            let mut best = (phi, theta, f64::NEG_INFINITY);
            for i in -5..=5 {
                let f = phi + i as f64 * deg;
                let sec = self.section(Family::Plane(f), active);
                let (t, s) = profile::refine(&sec, theta, 2.0 * deg, self.h, self.opts);
                if s > best.2 {
                    best = (f, t, s);
                }
            }
            out.push((Family::Plane(best.0), best.1, best.2));
        }
        for family in [Family::Cone, Family::Pyramid] {
            let sec = self.section(family, active);
            for (t, s) in profile::orientations(&sec, self.h, deg, self.opts)
                .into_iter()
                .take(2)
            {
                out.push((family, t, s));
            }
        }
        out.sort_by(|a, b| b.2.total_cmp(&a.2));
        out
    }

    /// The localisation index of the best of `candidates` (see [`localisation_index`]).
    fn localisation(&self, candidates: &[(Family, f64, f64)], active: &[bool]) -> f64 {
        let Some(&(family, theta, _)) = candidates.first() else {
            return f64::NAN;
        };
        let sec = self.section(family, active);
        profile::contrast(&sec, theta, self.h, self.opts)
    }

    /// The strongest band among the active points, if any, from their `candidates`.
    fn next(&self, active: &[bool], candidates: &[(Family, f64, f64)]) -> Option<(Family, Line)> {
        for &(family, theta, score) in candidates.iter().take(4) {
            let sec = self.section(family, active);
            // Lines and planes: the orientation refined by the two-level split (see
            // `refine_strip`); the section of a cone or pyramid is no box, so it is not.
            let (theta, refined) = match family {
                Family::Plane(_) => profile::refine_strip(&sec, theta, self.h, self.opts),
                Family::Cone | Family::Pyramid => (theta, None),
            };
            // The refinement's line at the chosen θ is the one `line_at` gives, but for the
            // score it carries.
            let line = match refined {
                Some(line) => Some(Line { score, ..line }),
                None => profile::line_at(&sec, theta, score, self.h, self.opts),
            };
            let Some(line) = line else {
                continue;
            };
            let long = line.along[1] - line.along[0] >= self.min_length;
            let wide = line.fwhm >= self.width[0] && line.fwhm <= self.width[1];
            if long && wide {
                return Some((family, line));
            }
        }
        None
    }
}

/// Fill in a band's reported values from its line.
fn describe(search: &Search, family: Family, line: Line, mean_diameter: f64) -> Band {
    let (t, n) = line.axes();
    let theta_deg = line.theta.to_degrees();
    let angle_deg = theta_deg.min(180.0 - theta_deg);
    let (shape, phi) = match family {
        Family::Plane(phi) if search.three_d => (BandShape::Plane, phi),
        Family::Plane(phi) => (BandShape::Line, phi),
        Family::Cone => (BandShape::Cone, 0.0),
        Family::Pyramid => (BandShape::Pyramid, 0.0),
    };
    let mut band = Band {
        shape,
        angle_deg,
        thickness_grains: line.fwhm / mean_diameter,
        visible_thickness_grains: line.visible / mean_diameter,
        length: line.along[1] - line.along[0],
        centre: [f64::NAN; 3],
        normal: [n[0], 0.0, n[1]],
        rise_azimuth_deg: f64::NAN,
        strike_deg: f64::NAN,
        peak_strain: line.peak,
        background_strain: line.background,
        set: 0,
        family,
        axis: search.axis,
        line,
    };
    if let Family::Plane(_) = family {
        // The section's u is along φ: the normal (−sin θ, cos θ) in (u, v) is, in the world,
        // (−sin θ cos φ, −sin θ sin φ, cos θ); it rises towards φ when θ < 90°.
        band.normal = [n[0] * phi.cos(), n[0] * phi.sin(), n[1]];
        let rise = if t[0] >= 0.0 {
            phi
        } else {
            phi + std::f64::consts::PI
        };
        band.rise_azimuth_deg = rise.to_degrees().rem_euclid(360.0);
        if search.three_d {
            band.strike_deg = (band.rise_azimuth_deg + 90.0).rem_euclid(180.0);
        }
        let (mut sum, mut k) = ([0.0; 3], 0usize);
        for q in search.pts {
            let (s, within) = band.distance(*q);
            if within && s.abs() <= 0.5 * line.fwhm {
                (0..3).for_each(|a| sum[a] += q[a]);
                k += 1;
            }
        }
        band.centre = sum.map(|s| s / k.max(1) as f64);
        if !search.three_d {
            band.centre = [band.centre[0], band.centre[2], 0.0];
        }
    } else {
        // The apex: where the section's mid-line meets u = 0.
        let v = if n[1].abs() > 1e-12 {
            line.offset / n[1]
        } else {
            f64::NAN
        };
        band.centre = [search.axis[0], search.axis[1], v];
    }
    band
}

/// Number the sets: bands whose normals are within 15° of each other share a set, numbered
/// in the order of their strongest band.
fn number_sets(bands: &mut [Band]) {
    let cos15 = 15f64.to_radians().cos();
    let mut leaders: Vec<usize> = Vec::new();
    for k in 0..bands.len() {
        let nk = bands[k].normal;
        let same = leaders.iter().position(|&l| {
            let nl = bands[l].normal;
            let dot: f64 = (0..3).map(|a| nk[a] * nl[a]).sum();
            bands[l].family == bands[k].family && dot.abs() >= cos15
        });
        bands[k].set = match same {
            Some(s) => s,
            None => {
                leaders.push(k);
                leaders.len() - 1
            }
        };
    }
}

/// The bands of one stage in brief: the strongest band and how many there are.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct BandReport {
    /// At least one band was found.
    pub detected: bool,
    /// Acute angle of the strongest band from the horizontal (deg; NaN if none).
    pub angle_deg: f64,
    /// Its FWHM thickness in mean diameters (NaN if none).
    pub thickness_grains: f64,
    /// Its visible thickness in mean diameters (NaN if none).
    pub visible_thickness_grains: f64,
    /// Number of bands.
    pub bands: usize,
    /// Number of sets (2 for a conjugate pair).
    pub sets: usize,
}

impl BandReport {
    /// The report of a list of bands, strongest first.
    pub fn of(bands: &[Band]) -> Self {
        let first = bands.first();
        Self {
            detected: first.is_some(),
            angle_deg: first.map_or(f64::NAN, |b| b.angle_deg),
            thickness_grains: first.map_or(f64::NAN, |b| b.thickness_grains),
            visible_thickness_grains: first.map_or(f64::NAN, |b| b.visible_thickness_grains),
            bands: bands.len(),
            sets: bands.iter().map(|b| b.set + 1).max().unwrap_or(0),
        }
    }
}

#[cfg(test)]
mod tests;
