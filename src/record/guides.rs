//! Guides for the reader of a run, logged beside the stage (every recording, headless or live):
//!
//! | path | archetype | content |
//! |---|---|---|
//! | `/guide` | `TextDocument` (markdown) | what is happening now and what it means (see `report::story`) |
//! | `/plots/k0/k_active` | `Scalars` | Rankine's active ratio K_active = (1 − sin φ)/(1 + sin φ), drawn on the K0 plot |
//! | `/world/bands/lines` | `LineStrips2D` | each detected band's mid-line over its length, labelled with its angle and the way it rises |
//! | `/world/bands/regions` | `Image` (RGBA) + `Transform3D` | the band (cyan) and wedge (pale green) regions, shaded over the strain map |
//! | `/world/bands/planes` | `Mesh3D` | 3D: each band plane where it cuts the box, translucent ([`super::planes`]) |
//! | `/world/bands/outlines` | `LineStrips3D` | 3D: their outlines, labelled with the dip and the way they rise |
//!
//! Lines and regions are 2D, planes 3D; a stage without a band clears `/world/bands`, so the
//! bands of an earlier stage do not linger.

use rerun::RecordingStream;
use rerun::components::Radius;

use super::{RecordError, Result, StrainGrid};
use crate::measure::Band;
use crate::measure::bands::regions::{Region, region_of};

/// Colour of the band mid-lines and their labels.
pub const BAND_LINE_COLOR: [u8; 4] = [0, 230, 255, 255];
/// Shade of a band region (RGBA, translucent).
pub const BAND_SHADE: [u8; 4] = [0, 200, 255, 55];
/// Shade of a wedge region (RGBA, translucent).
pub const WEDGE_SHADE: [u8; 4] = [140, 255, 140, 22];
/// Colour of the K_active level on the K0 plot.
const K_ACTIVE_COLOR: [u8; 4] = [255, 80, 80, 255];

/// Draw orders: the regions above the strain image (Rerun's default −10 for images), the lines
/// above everything else in the view.
const ORDER_REGIONS: f32 = -5.0;
const ORDER_LINES: f32 = 60.0;

/// Entity paths of the guides (without the leading `/`).
pub mod guide_paths {
    /// The markdown explanation.
    pub const STORY: &str = "guide";
    /// Parent of the band overlays.
    pub const BANDS: &str = "world/bands";
    /// Band mid-lines with their angle labels.
    pub const BAND_LINES: &str = "world/bands/lines";
    /// Band and wedge regions, an image over the strain map.
    pub const BAND_REGIONS: &str = "world/bands/regions";
    /// 3D: the band planes where they cut the box.
    pub const BAND_PLANES: &str = "world/bands/planes";
    /// 3D: their outlines, labelled.
    pub const BAND_OUTLINES: &str = "world/bands/outlines";
    /// K_active on the K0 plot.
    pub const K_ACTIVE: &str = "plots/k0/k_active";
}

/// Rankine's active earth-pressure ratio for a friction angle `phi_deg`:
/// K_active = (1 − sin φ)/(1 + sin φ).
pub fn k_active(phi_deg: f64) -> f64 {
    let s = phi_deg.to_radians().sin();
    (1.0 - s) / (1.0 + s)
}

/// The friction angle whose active ratio is `k` (the inverse of [`k_active`]):
/// sin φ = (1 − K)/(1 + K), in degrees; NaN outside 0 < K ≤ 1.
pub fn phi_from_k(k: f64) -> f64 {
    if !(k > 0.0 && k <= 1.0) {
        return f64::NAN;
    }
    ((1.0 - k) / (1.0 + k)).asin().to_degrees()
}

/// What the guides of one 2D stage draw.
#[derive(Clone, Copy, Debug)]
pub struct BandOverlay<'a> {
    /// The stage's bands (empty: the overlays are cleared).
    pub bands: &'a [Band],
    /// The strain grid the regions are sampled on (its cells; `None`: no region image).
    pub grid: Option<&'a StrainGrid>,
    /// Lower and upper corner of the sample, `[x, y]` (m): lines are clipped to it.
    pub lo: [f64; 2],
    /// Upper corner.
    pub hi: [f64; 2],
    /// Width of the layer along the walls that belongs to neither region (m; one mean
    /// diameter, as in the band/wedge porosity).
    pub wall_layer: f64,
}

/// Clip the segment `a`–`b` to the box `[lo, hi]` (Liang–Barsky); `None` when it misses it.
pub fn clip_segment(a: [f64; 2], b: [f64; 2], lo: [f64; 2], hi: [f64; 2]) -> Option<[[f64; 2]; 2]> {
    let d = [b[0] - a[0], b[1] - a[1]];
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for k in 0..2 {
        for (p, q) in [(-d[k], a[k] - lo[k]), (d[k], hi[k] - a[k])] {
            if p == 0.0 {
                if q < 0.0 {
                    return None;
                }
            } else {
                let r = q / p;
                if p < 0.0 {
                    t0 = t0.max(r);
                } else {
                    t1 = t1.min(r);
                }
            }
        }
    }
    (t0 <= t1).then(|| [t0, t1].map(|t| [a[0] + t * d[0], a[1] + t * d[1]]))
}

/// The mid-line of a 2D band: through its centre along its direction, its length long,
/// clipped to the box.
pub fn band_segment(b: &Band, lo: [f64; 2], hi: [f64; 2]) -> Option<[[f64; 2]; 2]> {
    // 2D: centre [x, y, 0], normal [n_x, 0, n_y]; the direction is the normal turned by −90°.
    let (c, n) = ([b.centre[0], b.centre[1]], [b.normal[0], b.normal[2]]);
    let t = [n[1], -n[0]];
    let h = 0.5 * b.length;
    let a = [c[0] - h * t[0], c[1] - h * t[1]];
    let e = [c[0] + h * t[0], c[1] + h * t[1]];
    if !(a.iter().chain(&e).all(|v| v.is_finite())) {
        return None;
    }
    clip_segment(a, e, lo, hi)
}

/// The label of a band: its angle from the horizontal and the way it rises.
pub fn band_label(b: &Band) -> String {
    format!("{:.1}° ({})", b.angle_deg, b.rises_towards())
}

/// The region image: one RGBA pixel per strain-grid cell (row 0 at the top), shaded by the
/// region its centre lies in.
pub fn region_pixels(o: &BandOverlay<'_>, grid: &StrainGrid) -> Vec<u8> {
    let (nx, ny) = (grid.nx, grid.ny);
    let mut rgba = Vec::with_capacity(nx * ny * 4);
    for row in (0..ny).rev() {
        for ix in 0..nx {
            let [x, y] = grid.centre(ix, row);
            let layer = o.wall_layer;
            let inside = x >= o.lo[0] + layer
                && x <= o.hi[0] - layer
                && y >= o.lo[1] + layer
                && y <= o.hi[1] - layer;
            let shade = match region_of(o.bands, [x, 0.0, y]) {
                Region::Band if inside => BAND_SHADE,
                Region::Wedge if inside => WEDGE_SHADE,
                _ => [0, 0, 0, 0],
            };
            rgba.extend_from_slice(&shade);
        }
    }
    rgba
}

/// Log the band overlays of a 2D stage, or clear them when it has no band.
pub(super) fn log_bands(rec: &RecordingStream, o: &BandOverlay<'_>) -> Result<()> {
    if o.bands.is_empty() {
        rec.log(guide_paths::BANDS, &rerun::Clear::recursive())?;
        return Ok(());
    }
    let (mut strips, mut labels) = (Vec::new(), Vec::new());
    for b in o.bands {
        if let Some(seg) = band_segment(b, o.lo, o.hi) {
            strips.push(seg.map(|p| p.map(|v| v as f32)));
            labels.push(band_label(b));
        }
    }
    rec.log(
        guide_paths::BAND_LINES,
        &rerun::LineStrips2D::new(strips)
            .with_labels(labels)
            .with_colors([BAND_LINE_COLOR])
            .with_radii([Radius::new_ui_points(2.0)])
            .with_show_labels(true)
            .with_draw_order(ORDER_LINES),
    )?;
    let Some(grid) = o.grid else {
        return Ok(());
    };
    let (Ok(w), Ok(h)) = (u32::try_from(grid.nx), u32::try_from(grid.ny)) else {
        return Err(RecordError::Mismatch(format!(
            "strain grid {}×{} is too large for an image",
            grid.nx, grid.ny
        )));
    };
    // The strain image's placement: pixel (i, j) from the top-left corner of the grid.
    let mat = glam::Mat3::from_cols(
        glam::Vec3::new(grid.cell[0] as f32, 0.0, 0.0),
        glam::Vec3::new(0.0, -grid.cell[1] as f32, 0.0),
        glam::Vec3::Z,
    );
    let top = grid.origin[1] + grid.cell[1] * grid.ny as f64;
    let translation = glam::Vec3::new(grid.origin[0] as f32, top as f32, 0.0);
    rec.log(
        guide_paths::BAND_REGIONS,
        &rerun::Transform3D::from_translation_mat3x3(translation, mat),
    )?;
    rec.log(
        guide_paths::BAND_REGIONS,
        &rerun::Image::from_rgba32(region_pixels(o, grid), [w, h]).with_draw_order(ORDER_REGIONS),
    )?;
    Ok(())
}

/// Log the K_active level for this stage on the K0 plot (its name and colour once, static).
pub(super) fn log_k_active(rec: &RecordingStream, k: f64, first: bool) -> Result<()> {
    if first {
        rec.log_static(
            guide_paths::K_ACTIVE,
            &rerun::SeriesLines::new()
                .with_names(["K_active"])
                .with_colors([K_ACTIVE_COLOR])
                .with_widths([1.5f32]),
        )?;
    }
    rec.log(guide_paths::K_ACTIVE, &rerun::Scalars::single(k))?;
    Ok(())
}

/// What [`super::Recorder::log_guides`] logs for one stage.
#[derive(Clone, Copy, Debug, Default)]
pub struct Guides<'a> {
    /// The explanation (markdown), logged when it differs from the last one.
    pub story: &'a str,
    /// The K_active level for the K0 plot, if the boundary has one.
    pub k_active: Option<f64>,
    /// The band overlays of a 2D stage whose strain field was measured.
    pub bands: Option<BandOverlay<'a>>,
    /// The band planes of a 3D stage whose strain field was measured.
    pub planes: Option<super::planes::BandPlanes<'a>>,
}

/// Log the explanation (markdown) at the current time.
pub(super) fn log_story(rec: &RecordingStream, markdown: &str) -> Result<()> {
    rec.log(
        guide_paths::STORY,
        &rerun::TextDocument::from_markdown(markdown),
    )?;
    Ok(())
}
