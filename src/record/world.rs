//! The spatial entities under `/world`: grains, force chains, walls, strain image, displacement
//! arrows and measurement circles, in 2D or 3D.
//!
//! Positions are converted to `f32` (µm-level precision in a 10 cm box is 10⁻⁸ m), colours to
//! RGBA bytes. The output archetypes differ between 2D and 3D, so these functions branch on
//! `D::DIM`; the physics never does.

use std::sync::Arc;

use rerun::components::{FillMode, Radius};
use rerun::{AsComponents, RecordingStream};

use super::colormap::{MAGMA, REDS, VIRIDIS, positive_quantile};
use super::recorder::{StageData, State};
use super::{ColorBy, RecordConfig, RecordError, Result, StrainGrid, paths};
use crate::math::Dim;

/// 2D draw orders (higher is on top): strain image below, then grains, chains, walls, circles.
const ORDER_GRAINS: f32 = 30.0;
const ORDER_CHAINS: f32 = 40.0;
const ORDER_WALLS: f32 = 45.0;
const ORDER_ARROWS: f32 = 50.0;
const ORDER_CIRCLES: f32 = 55.0;

const WALL_COLOR: [u8; 4] = [200, 200, 200, 255];
const CIRCLE_COLOR: [u8; 4] = [255, 255, 255, 255];
const ARROW_COLOR: [u8; 4] = [0, 200, 255, 255];
/// Colours of [`ColorBy::Blocked`].
pub(super) const BLOCKED_COLOR: [u8; 4] = [214, 39, 40, 255];
pub(super) const FREE_COLOR: [u8; 4] = [170, 170, 170, 255];

/// Half-width of a force chain carrying the reference force, as a fraction of the mean radius.
const CHAIN_WIDTH: f64 = 0.35;

fn p2<D: Dim>(v: D::Vector) -> [f32; 2] {
    let p = D::to_xyz(v);
    [p[0] as f32, p[1] as f32]
}

fn p3<D: Dim>(v: D::Vector) -> [f32; 3] {
    let p = D::to_xyz(v);
    [p[0] as f32, p[1] as f32, p[2] as f32]
}

fn mismatch(msg: String) -> RecordError {
    RecordError::Mismatch(msg)
}

/// The per-grain value that colours the grains.
fn grain_field<D: Dim>(s: &StageData<'_, D>, by: ColorBy) -> Result<Vec<f64>> {
    let g = s.grains;
    let n = g.len();
    Ok(match by {
        ColorBy::SumFn => g.sum_fn.clone(),
        ColorBy::RadiusChange => (0..n)
            .map(|k| {
                if g.radius0[k] > 0.0 {
                    1.0 - g.radius[k] / g.radius0[k]
                } else {
                    0.0
                }
            })
            .collect(),
        ColorBy::Blocked => g
            .rot_blocked
            .iter()
            .map(|&b| f64::from(u8::from(b)))
            .collect(),
        ColorBy::Coordination => {
            let mut z = vec![0.0; n];
            for c in s.contacts.iter().filter(|c| c.fn_ > 0.0) {
                check_slots(c.i, c.j, n)?;
                z[c.i] += 1.0;
                z[c.j] += 1.0;
            }
            z
        }
    })
}

fn check_slots(i: usize, j: usize, n: usize) -> Result<()> {
    if i >= n || j >= n {
        return Err(mismatch(format!(
            "contact ({i}, {j}) refers to a slot beyond the {n} grains"
        )));
    }
    Ok(())
}

/// The grain colour range: fixed for the run at the first stage that determines it (for ΣF_N,
/// the first with loaded contacts).
fn grain_range<D: Dim>(
    cfg: &RecordConfig,
    st: &mut State,
    field: &[f64],
    loaded: bool,
) -> (f64, f64) {
    if let Some(r) = st.grain_range {
        return r;
    }
    let fixed = match cfg.color_by {
        // Only a stage with loaded contacts fixes it (not a preview during formation).
        ColorBy::SumFn if !loaded => cfg.color_max,
        ColorBy::SumFn => cfg
            .color_max
            .or_else(|| positive_quantile(field.iter().copied(), 0.98)),
        ColorBy::RadiusChange => Some(cfg.color_max.unwrap_or(1.0)),
        ColorBy::Coordination => Some(cfg.color_max.unwrap_or((2 * D::DIM + 2) as f64)),
        ColorBy::Blocked => Some(1.0),
    };
    match fixed {
        Some(hi) => {
            st.grain_range = Some((0.0, hi));
            st.legend_dirty = true;
            (0.0, hi)
        }
        // No loaded contacts yet: a provisional range, not fixed.
        None => (
            0.0,
            positive_quantile(field.iter().copied(), 0.98).unwrap_or(1.0),
        ),
    }
}

/// `/world/grains`: points with true radii, coloured by the configured field.
pub(super) fn log_grains<D: Dim>(
    rec: &RecordingStream,
    cfg: &RecordConfig,
    st: &mut State,
    s: &StageData<'_, D>,
) -> Result<()> {
    let g = s.grains;
    let field = grain_field(s, cfg.color_by)?;
    let loaded = s.contacts.iter().any(|c| c.fn_ > 0.0);
    let (lo, hi) = grain_range::<D>(cfg, st, &field, loaded);
    let colors: Vec<[u8; 4]> = match cfg.color_by {
        ColorBy::Blocked => field
            .iter()
            .map(|&b| if b > 0.5 { BLOCKED_COLOR } else { FREE_COLOR })
            .collect(),
        _ => field.iter().map(|&v| VIRIDIS.map(v, lo, hi)).collect(),
    };
    let radii = g.radius.iter().map(|&r| r as f32);
    let values = cfg.grain_values.then(|| grain_values(g));
    let log = |pts: &dyn AsComponents| match &values {
        Some(v) => rec.log(paths::GRAINS, &[pts, v as &dyn AsComponents]),
        None => rec.log(paths::GRAINS, pts),
    };
    if D::DIM == 2 {
        let pts = rerun::Points2D::new(g.pos.iter().map(|&p| p2::<D>(p)))
            .with_radii(radii)
            .with_colors(colors)
            .with_draw_order(ORDER_GRAINS);
        log(&pts)?;
    } else {
        let slab = Slab::of(s);
        let keep: Vec<usize> = (0..g.len())
            .filter(|&k| g.radius[k] > 0.0 && slab.holds::<D>(g.pos[k]))
            .collect();
        rec.log(
            paths::SLAB_GRAINS,
            &rerun::Points3D::new(keep.iter().map(|&k| p3::<D>(g.pos[k])))
                .with_radii(keep.iter().map(|&k| g.radius[k] as f32))
                .with_colors(keep.iter().map(|&k| colors[k])),
        )?;
        let pts = rerun::Points3D::new(g.pos.iter().map(|&p| p3::<D>(p)))
            .with_radii(radii)
            .with_colors(colors);
        log(&pts)?;
    }
    Ok(())
}

/// Half the thickness of the 3D cut-away slab, in mean diameters: three grains thick, so that
/// its force chains run within it.
pub const SLAB_HALF_DIAMETERS: f64 = 1.5;

/// The 3D cut-away: the slab of grains whose centres lie within [`SLAB_HALF_DIAMETERS`] mean
/// diameters of the box's mid-plane `y = (lo.y + hi.y)/2` (an x–z section through the middle,
/// where the strain map's mid-plane slice is).
#[derive(Clone, Copy, Debug)]
pub(super) struct Slab {
    mid: f64,
    half: f64,
}

impl Slab {
    pub(super) fn of<D: Dim>(s: &StageData<'_, D>) -> Self {
        let (lo, hi) = (D::to_xyz(s.bounds.0), D::to_xyz(s.bounds.1));
        let r = &s.grains.radius;
        let present = r.iter().filter(|&&r| r > 0.0);
        let (sum, n) = present.fold((0.0, 0usize), |(a, n), &r| (a + r, n + 1));
        let mean_d = 2.0 * sum / n.max(1) as f64;
        Self {
            mid: 0.5 * (lo[1] + hi[1]),
            half: SLAB_HALF_DIAMETERS * mean_d,
        }
    }

    pub(super) fn holds<D: Dim>(&self, p: D::Vector) -> bool {
        (D::to_xyz(p)[1] - self.mid).abs() <= self.half
    }
}

/// Each grain's stable `id` (UInt32), `sum_fn_n` (ΣF_N in N) and `r_over_r0` (R/R0), as extra
/// components of `/world/grains` (one value per point, shown when a grain is hovered; Float32,
/// the precision of the points themselves).
fn grain_values<D: Dim>(g: &crate::world::Grains<D>) -> rerun::AnyValues {
    use rerun::external::arrow::array::{Float32Array, UInt32Array};
    let ratio = (0..g.len()).map(|k| {
        if g.radius0[k] > 0.0 {
            (g.radius[k] / g.radius0[k]) as f32
        } else {
            1.0
        }
    });
    let sum_fn: Float32Array = g.sum_fn.iter().map(|&f| f as f32).collect();
    rerun::AnyValues::default()
        .with_component_from_data("id", Arc::new(UInt32Array::from(g.id.clone())))
        .with_component_from_data("sum_fn_n", Arc::new(sum_fn))
        .with_component_from_data("r_over_r0", Arc::new(ratio.collect::<Float32Array>()))
}

/// `/world/force_chains`: a segment between the centres of every contact above the threshold,
/// half-width ∝ F_N and colour by F_N, both against a reference force fixed at the first stage
/// with loaded contacts (its 95th percentile). An empty batch clears the previous stage's.
pub(super) fn log_chains<D: Dim>(
    rec: &RecordingStream,
    cfg: &RecordConfig,
    st: &mut State,
    s: &StageData<'_, D>,
) -> Result<()> {
    let g = s.grains;
    let n = g.len();
    let loaded: Vec<_> = s
        .contacts
        .iter()
        .filter(|c| c.fn_ > 0.0 && c.fn_.is_finite())
        .collect();
    if st.chain_scale.is_none()
        && let Some(f_ref) = positive_quantile(loaded.iter().map(|c| c.fn_), 0.95)
    {
        let radii: Vec<f64> = g.radius.iter().copied().filter(|&r| r > 0.0).collect();
        let mean_r = radii.iter().sum::<f64>() / radii.len().max(1) as f64;
        st.chain_scale = Some((f_ref, CHAIN_WIDTH * mean_r));
        st.legend_dirty = true;
    }
    let mean = loaded.iter().map(|c| c.fn_).sum::<f64>() / loaded.len().max(1) as f64;
    let threshold = cfg.chain_threshold.force(mean);
    let (f_ref, w_ref) = st.chain_scale.unwrap_or((1.0, 0.0));

    let mut ends = Vec::new();
    let mut radii = Vec::new();
    let mut colors = Vec::new();
    for c in loaded.into_iter().filter(|c| c.fn_ > threshold) {
        check_slots(c.i, c.j, n)?;
        ends.push((g.pos[c.i], g.pos[c.j]));
        radii.push((w_ref * (c.fn_ / f_ref).min(2.0)) as f32);
        colors.push(REDS.map(c.fn_, 0.0, f_ref));
    }
    if D::DIM == 2 {
        let strips = ends.iter().map(|&(a, b)| [p2::<D>(a), p2::<D>(b)]);
        let arch = rerun::LineStrips2D::new(strips)
            .with_radii(radii)
            .with_colors(colors)
            .with_draw_order(ORDER_CHAINS);
        rec.log(paths::FORCE_CHAINS, &arch)?;
    } else {
        let slab = Slab::of(s);
        let inside: Vec<usize> = (0..ends.len())
            .filter(|&k| slab.holds::<D>(ends[k].0) && slab.holds::<D>(ends[k].1))
            .collect();
        rec.log(
            paths::SLAB_CHAINS,
            &rerun::LineStrips3D::new(
                inside
                    .iter()
                    .map(|&k| [p3::<D>(ends[k].0), p3::<D>(ends[k].1)]),
            )
            .with_radii(inside.iter().map(|&k| radii[k]))
            .with_colors(inside.iter().map(|&k| colors[k])),
        )?;
        let strips = ends.iter().map(|&(a, b)| [p3::<D>(a), p3::<D>(b)]);
        let arch = rerun::LineStrips3D::new(strips)
            .with_radii(radii)
            .with_colors(colors);
        rec.log(paths::FORCE_CHAINS, &arch)?;
    }
    Ok(())
}

/// `/world/walls`: each present wall as a line across the sample (2D) or a rectangle (3D).
pub(super) fn log_walls<D: Dim>(rec: &RecordingStream, s: &StageData<'_, D>) -> Result<()> {
    let (lo, hi) = (D::to_xyz(s.bounds.0), D::to_xyz(s.bounds.1));
    let present = s.walls.iter().filter(|w| w.present() && w.axis < D::DIM);
    let width = Radius::new_ui_points(1.5);
    if D::DIM == 2 {
        let strips: Vec<[[f32; 2]; 2]> = present
            .map(|w| {
                let p = w.position;
                if w.axis == 0 {
                    [[p, lo[1]], [p, hi[1]]].map(|q| q.map(|x| x as f32))
                } else {
                    [[lo[0], p], [hi[0], p]].map(|q| q.map(|x| x as f32))
                }
            })
            .collect();
        let arch = rerun::LineStrips2D::new(strips)
            .with_radii([width])
            .with_colors([WALL_COLOR])
            .with_draw_order(ORDER_WALLS);
        rec.log(paths::WALLS, &arch)?;
    } else {
        let strips: Vec<[[f32; 3]; 5]> = present
            .map(|w| {
                let (b, c) = ((w.axis + 1) % 3, (w.axis + 2) % 3);
                let corner = |u: f64, v: f64| {
                    let mut q = [0.0f32; 3];
                    q[w.axis] = w.position as f32;
                    q[b] = u as f32;
                    q[c] = v as f32;
                    q
                };
                [
                    corner(lo[b], lo[c]),
                    corner(hi[b], lo[c]),
                    corner(hi[b], hi[c]),
                    corner(lo[b], hi[c]),
                    corner(lo[b], lo[c]),
                ]
            })
            .collect();
        let arch = rerun::LineStrips3D::new(strips)
            .with_radii([width])
            .with_colors([WALL_COLOR]);
        rec.log(paths::WALLS, &arch)?;
    }
    Ok(())
}

/// `/world/strain` (or `/world/strain_total`: `path`): the grid as an RGBA image (magma over `0..strain_range`, transparent where
/// no grain) with a `Transform3D` taking pixels to metres.
///
/// The image's top row is the grid's highest row (images run top-down), and the transform maps
/// pixel `(u, v)` to `origin + u·cell₀·e_{plane₀} + (ny − v)·cell₁·e_{plane₁}` (+ the slice
/// coordinate along the normal in 3D). So the image overlays the grains exactly in the world
/// frame, and also reads upright in a 2D view whose origin is `/world/strain` itself.
pub(super) fn log_strain<D: Dim>(
    rec: &RecordingStream,
    cfg: &RecordConfig,
    grid: &StrainGrid,
    path: &str,
) -> Result<()> {
    let (nx, ny) = (grid.nx, grid.ny);
    if nx == 0 || ny == 0 || grid.values.len() != nx * ny {
        return Err(mismatch(format!(
            "strain grid {nx}×{ny} has {} values",
            grid.values.len()
        )));
    }
    let [a0, a1] = grid.plane;
    if a0 >= D::DIM || a1 >= D::DIM || a0 == a1 || (D::DIM == 2 && grid.plane != [0, 1]) {
        return Err(mismatch(format!(
            "strain grid plane {:?} in a {}D scene",
            grid.plane,
            D::DIM
        )));
    }
    let normal = 3 - a0 - a1;
    let mut rgba = Vec::with_capacity(nx * ny * 4);
    for row in (0..ny).rev() {
        for &v in &grid.values[row * nx..(row + 1) * nx] {
            let c = if v.is_nan() {
                [0, 0, 0, 0]
            } else {
                MAGMA.map(v, 0.0, cfg.strain_range)
            };
            rgba.extend_from_slice(&c);
        }
    }
    let (w, h) = (u32::try_from(nx), u32::try_from(ny));
    let (Ok(w), Ok(h)) = (w, h) else {
        return Err(mismatch(format!(
            "strain grid {nx}×{ny} is too large for an image"
        )));
    };
    let axis = |k: usize, len: f64| {
        let mut v = glam::Vec3::ZERO;
        v[k] = len as f32;
        v
    };
    let mat = glam::Mat3::from_cols(
        axis(a0, grid.cell[0]),
        axis(a1, -grid.cell[1]),
        axis(normal, 1.0),
    );
    let translation = axis(a0, grid.origin[0])
        + axis(a1, grid.origin[1] + grid.cell[1] * ny as f64)
        + axis(normal, grid.slice_coord.unwrap_or(0.0));
    rec.log(
        path,
        &rerun::Transform3D::from_translation_mat3x3(translation, mat),
    )?;
    rec.log(path, &rerun::Image::from_rgba32(rgba, [w, h]))?;
    Ok(())
}

/// `/world/displacement`: arrows from the position when dissolution began to the current one.
pub(super) fn log_displacement<D: Dim>(
    rec: &RecordingStream,
    cfg: &RecordConfig,
    s: &StageData<'_, D>,
    ref_pos: &[D::Vector],
) -> Result<()> {
    let pos = &s.grains.pos;
    if ref_pos.len() != pos.len() {
        return Err(mismatch(format!(
            "{} reference positions for {} grains",
            ref_pos.len(),
            pos.len()
        )));
    }
    let k = cfg.displacement_scale;
    // At most about MAX_ARROWS arrows: every stride-th grain (slots are spatially sorted, so the
    // sample covers the sample evenly) keeps the strain map readable under them.
    const MAX_ARROWS: usize = 400;
    let stride = pos.len().div_ceil(MAX_ARROWS).max(1);
    let picked: Vec<usize> = (0..pos.len()).step_by(stride).collect();
    let vectors = picked.iter().map(|&g| (pos[g] - ref_pos[g]) * k);
    let origins = picked.iter().map(|&g| ref_pos[g]);
    let width = Radius::new_ui_points(1.0);
    if D::DIM == 2 {
        let arch = rerun::Arrows2D::from_vectors(vectors.map(p2::<D>))
            .with_origins(origins.map(p2::<D>))
            .with_radii([width])
            .with_colors([ARROW_COLOR])
            .with_draw_order(ORDER_ARROWS);
        rec.log(paths::DISPLACEMENT, &arch)?;
    } else {
        let arch = rerun::Arrows3D::from_vectors(vectors.map(p3::<D>))
            .with_origins(origins.map(p3::<D>))
            .with_radii([width])
            .with_colors([ARROW_COLOR]);
        rec.log(paths::DISPLACEMENT, &arch)?;
    }
    Ok(())
}

/// `/world/circles`: measurement circles (2D) or wireframe spheres (3D).
pub(super) fn log_circles<D: Dim>(rec: &RecordingStream, s: &StageData<'_, D>) -> Result<()> {
    let width = Radius::new_ui_points(1.5);
    if D::DIM == 2 {
        let arch = rerun::Ellipses2D::from_centers_and_half_sizes(
            s.circles.iter().map(|&(c, _)| p2::<D>(c)),
            s.circles.iter().map(|&(_, r)| [r as f32, r as f32]),
        )
        .with_line_radii([width])
        .with_colors([CIRCLE_COLOR])
        .with_draw_order(ORDER_CIRCLES);
        rec.log(paths::CIRCLES, &arch)?;
    } else {
        let arch = rerun::Ellipsoids3D::from_centers_and_radii(
            s.circles.iter().map(|&(c, _)| p3::<D>(c)),
            s.circles.iter().map(|&(_, r)| r as f32),
        )
        .with_line_radii([width])
        .with_fill_mode(FillMode::MajorWireframe)
        .with_colors([CIRCLE_COLOR]);
        rec.log(paths::CIRCLES, &arch)?;
    }
    Ok(())
}
